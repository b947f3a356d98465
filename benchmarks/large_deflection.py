"""Large deflections: flexarm's second-order and exact beams against converged Exudyn ANCF (docs/validation.md).

For each case: Exudyn at refined element counts and steps (Richardson-extrapolated in the step at each
element count), the change between the two finest levels as the reference's own uncertainty, then
flexarm with both beam kinematics and several mode counts against the finest level. Writes
out/large_deflection.md; the Exudyn runs are kept in out/large_deflection/ and reused.

    PYTHONPATH=src python benchmarks/large_deflection.py [case ...]
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from flexarm.io import atomic_path
from flexarm.scenario import Scenario
from flexarm.validation.exudyn_peer import (
    PeerResult,
    axial_stiffness_for,
    compare,
    flexarm_runner,
    peer_from_scenario,
    richardson,
    rms_max,
)

ROOT = Path(__file__).resolve().parents[1]
STORE = ROOT / "out" / "large_deflection"

CASES = {
    # name: scenario file, output step, Exudyn (elements, coarse step) levels, flexarm mode counts
    # the torque steps make generalized-α first order in h here (measured: ×2.03 per halving), so the
    # extrapolation in h is of order 1
    "deluca_bang_bang": dict(file="examples/deluca_bang_bang.toml", dt=0.005, order=1,
                             levels=((8, 6.25e-5), (16, 1.25e-4), (16, 6.25e-5)), modes=(2, 4, 6, 8)),
    "spinning_beam": dict(file="examples/spinning_beam.toml", dt=0.002, order=2,
                          levels=((8, 2.5e-4), (16, 2.5e-4), (32, 2.5e-4)), modes=(2, 3, 4, 6)),
    "flexible_pendulum": dict(file="examples/flexible_pendulum.toml", dt=0.005, order=2,
                              levels=((8, 5e-4), (16, 2.5e-4), (32, 2.5e-4)), modes=(2, 4, 6, 8)),
}


def peer(sc: Scenario, t: np.ndarray, n_elements: int, step: float) -> PeerResult:
    """One Exudyn run, cached in out/large_deflection/ (keyed by elements, step and the bars' EA)."""
    ea = axial_stiffness_for(sc) or {}
    key = "_".join(f"{v:.6g}" for _, v in sorted(ea.items())) or "default-EA"
    path = STORE / f"{sc.name}_{n_elements}_{step:g}_{key}.npz"
    if path.exists():
        d = np.load(path, allow_pickle=False)
        return PeerResult(t=d["t"], theta=d["theta"], tip_deflection=d["tip"], flexible_links=list(d["links"]),
                          wall_time=float(d["wall"]), settings=json.loads(str(d["settings"])),
                          max_deflection_ratio=float(d["ratio"]))
    r = peer_from_scenario(sc, t_eval=t, n_elements=n_elements, step=step)
    STORE.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, t=r.t, theta=r.theta, tip=r.tip_deflection, links=np.array(r.flexible_links),
                     wall=r.wall_time, settings=json.dumps(r.settings, default=str), ratio=r.max_deflection_ratio)
    return r


def reference(sc: Scenario, t: np.ndarray, n_elements: int, step: float, log, order: int = 2) -> PeerResult:
    coarse, fine = peer(sc, t, n_elements, step), peer(sc, t, n_elements, step / 2)
    log(f"  Exudyn {n_elements} elements, h = {step:g}/{step / 2:g} s: {coarse.wall_time + fine.wall_time:.1f} s")
    return richardson(coarse, fine, order=order)


def cells(a: PeerResult | object, b: PeerResult) -> str:
    out = []
    for i in range(b.theta.shape[0]):
        rms, _, rg = rms_max(a.theta[i], b.theta[i])
        out.append(f"{rms / rg:.2e}")
    for j in b.flexible_links:
        rms, _, rg = rms_max(a.tip(j) if isinstance(a, PeerResult) else a.tip_deflection(j), b.tip(j))
        out.append(f"{rms / rg:.2e}")
    return " | ".join(out)


def study(name: str, spec: dict, log) -> str:
    sc = Scenario.from_toml(ROOT / spec["file"])
    t_end = sc.simulation.t_end
    t = np.round(np.arange(0.0, t_end + 0.5 * spec["dt"], spec["dt"]), 12).clip(max=t_end)
    refs = [(n, h, reference(sc, t, n, h, log, spec["order"])) for n, h in spec["levels"]]
    ref = refs[-1][2]
    sig = [f"θ{i + 1}" for i in range(ref.theta.shape[0])] + [f"w{j}" for j in ref.flexible_links]
    head = "| " + " | ".join(sig) + " |"
    out = [f"## {name} ({t_end:g} s, largest |w|/L {ref.max_deflection_ratio:.3f})", "",
           f"EA (N): {axial_stiffness_for(sc)}", "",
           f"Exudyn levels (each extrapolated from h and h/2, order {spec['order']}) against the finest, RMS / range:",
           "",
           "| elements | steps (s) | " + " | ".join(sig) + " |", "|---:|---:|" + "---:|" * len(sig)]
    for n, h, r in refs[:-1]:
        out.append(f"| {n} | {h:g}, {h / 2:g} | {cells(r, ref)} |")
    out += ["", f"flexarm against Exudyn {refs[-1][0]} elements, RMS / range:", "",
            "| beam | modes | " + " | ".join(sig) + " | flexarm wall (s) |", "|:---|---:|" + "---:|" * (len(sig) + 1)]
    for kin in ("second-order", "exact"):
        arm = dataclasses.replace(sc.arm, beam_kinematics=kin)
        s2 = dataclasses.replace(sc, arm=arm)
        run = flexarm_runner(s2, t_end, ref.t)
        cmp = compare(arm, ref, run, spec["modes"], name=name)
        for m, res in cmp.flexarm.items():
            out.append(f"| {kin} | {m} | {cells(res, ref)} | {res.wall_time:.2f} |")
            log(out[-1])
    return "\n".join(out) + "\n"


def main(names):
    parts = ["# Large deflections: flexarm against converged Exudyn ANCF (benchmarks/large_deflection.py)\n"]
    log = lambda m: print(m, flush=True)  # noqa: E731
    for n in names or list(CASES):
        t0 = time.perf_counter()
        log(f"{n}:")
        parts.append(study(n, CASES[n], log))
        parts.append(f"(case wall time {time.perf_counter() - t0:.0f} s)\n")
        path = ROOT / "out" / ("large_deflection.md" if not names else f"large_deflection_{'_'.join(names)}.md")
        with atomic_path(path) as tmp:
            tmp.write_text("\n".join(parts))
        print(parts[-2], flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
