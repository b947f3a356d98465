"""Exudyn validation study behind docs/validation.md (a few minutes on 2 cores).

For each case: the Exudyn convergence in elements and step (refined together, then each alone),
the effect of EA (the bar's value vs 100x stiffer) and of the generalized-alpha spectral radius,
then flexarm with 1, 2, 3, 5 modes against the finest Exudyn level. Writes out/peer_study.md.

    PYTHONPATH=src python benchmarks/peer_study.py [case ...]
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path


from flexarm.io import atomic_path
from flexarm.scenario import Scenario
from flexarm.validation.exudyn_peer import (
    axial_stiffness_for,
    compare_scenario,
    convergence_markdown,
    convergence_study,
    peer_from_scenario,
    rms_max,
)

ROOT = Path(__file__).resolve().parents[1]

CASES = {
    "seed000_constant_torque": dict(file="examples/seed000_constant_torque.toml", t_end=2.0, dt=0.01),
    "seed000_pulse_short": dict(file="examples/seed000_pulse_short.toml", t_end=1.5, dt=0.01),
    "seed002_forward": dict(file="examples/seed002_forward.toml", t_end=2.0, dt=0.01),
    "spinning_beam": dict(file="examples/spinning_beam.toml", t_end=1.0, dt=0.002),
}


def diff_line(label, a, b):
    cells = []
    for j in b.flexible_links:
        rms, mx, rg = rms_max(a.tip(j), b.tip(j))
        cells.append(f"w_tip_{j} {100 * rms / rg:.3f} % / {100 * mx / rg:.3f} %")
    for i in range(b.theta.shape[0]):
        rms, mx, rg = rms_max(a.theta[i], b.theta[i])
        cells.append(f"theta_{i + 1} {100 * rms / rg:.4f} % / {100 * mx / rg:.4f} %")
    return f"| {label} | " + " | ".join(cells) + " |"


def study(name: str, spec: dict) -> str:
    sc = Scenario.from_toml(ROOT / spec["file"])
    t_end, dt = spec["t_end"], spec["dt"]
    log = lambda m: print(m, flush=True)  # noqa: E731
    out = [f"## {name} ({t_end:g} s)", ""]
    ea = axial_stiffness_for(sc)
    out.append(f"EA (N): {ea}" if ea else "EA: default EA/EI ratio")
    out.append("")
    levels = convergence_study(sc, elements=(4, 8, 16, 32), steps=(1e-3, 5e-4, 2.5e-4, 1.25e-4), t_end=t_end,
                               dt_output=dt, log=log)
    out.append(convergence_markdown(f"{name}, elements and step refined together", levels))
    ref = levels[-1]["result"]
    el = convergence_study(sc, elements=(4, 8, 16, 32), steps=(1.25e-4,) * 4, t_end=t_end, dt_output=dt, log=log)
    out.append(convergence_markdown(f"{name}, elements refined at h = 1.25e-4 s", el))
    st = convergence_study(sc, elements=(16,) * 3, steps=(1e-3, 5e-4, 2.5e-4), t_end=t_end, dt_output=dt, log=log)
    out.append(convergence_markdown(f"{name}, step refined at 16 elements", st))
    # EA and spectral radius, each against the finest level
    t_eval = ref.t
    out += [f"### {name}: sensitivity at 32 elements, h = 1.25e-4 s (difference from the reference run, RMS / max of range)", "",
            "| variant | signals |", "|:---|:---|"]
    stiff = {j: 100.0 * v for j, v in (ea or {}).items()} or None
    if stiff is None:
        from flexarm.validation.exudyn_peer import DEFAULT_EA_OVER_EI
        stiff = {j + 1: 100.0 * DEFAULT_EA_OVER_EI * sc.arm.links[j].EI for j in sc.arm.flexible_indices}
    try:
        v = peer_from_scenario(sc, t_end=t_end, t_eval=t_eval, n_elements=32, step=1.25e-4, axial_stiffness=stiff)
        out.append(diff_line("EA x 100", v, ref))
    except RuntimeError as exc:  # Newton's round-off floor of a 100x stiffer bar
        out.append(f"| EA x 100 | {exc} |")
    for rho in (0.8, 1.0):
        try:
            v = peer_from_scenario(sc, t_end=t_end, t_eval=t_eval, n_elements=32, step=1.25e-4, spectral_radius=rho)
            out.append(diff_line(f"spectral radius {rho:g} (reference 0.95)", v, ref))
        except RuntimeError as exc:
            out.append(f"| spectral radius {rho:g} | {exc} |")
    out.append("")
    cmp = compare_scenario(sc, modes=(1, 2, 3, 5), t_end=t_end, dt_output=dt, peer=ref)
    out.append(cmp.to_markdown())
    out.append(f"largest |w_tip|/L in Exudyn: {ref.max_deflection_ratio:.4f}\n")
    if name == "spinning_beam":
        off = dataclasses.replace(sc, arm=dataclasses.replace(sc.arm, geometric_stiffening=False))
        c2 = compare_scenario(off, modes=(1, 2, 3, 5), t_end=t_end, dt_output=dt, peer=ref)
        c2.scenario = "spinning_beam with geometric_stiffening = false"
        out.append(c2.to_markdown())
    return "\n".join(out) + "\n"


def main(names):
    parts = ["# Exudyn validation study (benchmarks/peer_study.py)\n"]
    for n in names or list(CASES):
        t0 = time.perf_counter()
        parts.append(study(n, CASES[n]))
        parts.append(f"(case wall time {time.perf_counter() - t0:.0f} s)\n")
        path = ROOT / "out" / ("peer_study.md" if not names else f"peer_study_{'_'.join(names)}.md")
        with atomic_path(path) as tmp:
            tmp.write_text("\n".join(parts))
        print(parts[-2], flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
