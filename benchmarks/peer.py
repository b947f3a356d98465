"""Exudyn peer vs flexarm wall time, side by side in one run (seed 000 constant torque, 2 s).

``peer_benchmark(repeats=3)`` times Exudyn at its converged level (16 ANCF elements, h = 2.5e-4 s,
docs/validation.md) and flexarm with each candidate (mode count × method), measures each
candidate's tip-deflection RMS difference from that Exudyn run (relative to the range), and marks
the fastest candidate within 1 %. Medians of ``repeats`` runs. Exudyn's "wall" includes building
and assembling its model, "solver" only its time integration; flexarm's compilation (numba, cached)
is done before the timing.

    PYTHONPATH=src python benchmarks/peer.py [--repeats R]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from flexarm import Model, simulate  # noqa: E402
from flexarm.scenario import Scenario  # noqa: E402
from flexarm.validation.exudyn_peer import peer_from_scenario  # noqa: E402

SCENARIO = ROOT / "examples" / "seed000_constant_torque.toml"
T_END = 2.0
ELEMENTS, STEP = 16, 2.5e-4
CANDIDATES = ([(m, "auto", rtol) for m in (1, 2, 3, 5) for rtol in (1e-8, 1e-6, 1e-4)]
              + [(m, "Radau", 1e-6) for m in (1, 3)])


def _median(fn, repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def peer_benchmark(repeats: int = 3) -> list[dict]:
    """Rows: one for Exudyn, one per flexarm candidate; ``best`` marks the fastest within 1 %."""
    sc = Scenario.from_toml(SCENARIO)
    t_eval = np.round(np.arange(0.0, T_END + 0.005, 0.01), 12)
    solver_walls = []

    def exudyn_run():
        p = peer_from_scenario(sc, t_end=T_END, t_eval=t_eval, n_elements=ELEMENTS, step=STEP)
        solver_walls.append(p.wall_time)
        return p

    wall_total, peer = _median(exudyn_run, repeats)
    solver = statistics.median(solver_walls)
    w_ref = peer.tip(2)
    rows = [{"code": "Exudyn", "model": f"{ELEMENTS} ANCF elements", "method": f"generalized-α, h = {STEP:g} s",
             "wall_s": wall_total, "solver_s": solver, "tip_rms_rel": 0.0, "best": False}]
    law = sc.torque_law()
    for m, meth, rtol in CANDIDATES:
        model = Model(sc.arm.with_modes(m))
        y0 = sc.initial_state(model)
        simulate(model, (0, 0.01), law, y0=y0, method=meth, rtol=rtol)  # compile outside the timing

        def run():
            return simulate(model, (0, T_END), law, y0=y0, method=meth, rtol=rtol, atol=rtol * 1e-3, t_eval=t_eval)
        wall, res = _median(run, repeats)
        meth = res.method if meth == "auto" else meth
        err = float(np.sqrt(np.mean((res.tip_deflection(2) - w_ref) ** 2)) / np.ptp(w_ref)) if res.success else np.nan
        rows.append({"code": "flexarm", "model": f"{m} modes", "method": f"{meth}, rtol {rtol:g}", "wall_s": wall,
                     "solver_s": wall, "tip_rms_rel": err, "best": False})
    ok = [r for r in rows[1:] if r["tip_rms_rel"] <= 0.01]
    if ok:
        min(ok, key=lambda r: r["wall_s"])["best"] = True
    closest = min(rows[1:], key=lambda r: r["tip_rms_rel"])
    closest["closest"] = True
    return rows


def speedup(rows: list[dict]) -> float:
    """Exudyn solver time over the fastest flexarm run within 1 % tip-deflection difference."""
    best = [r for r in rows if r["best"]]
    return rows[0]["solver_s"] / best[0]["wall_s"] if best else float("nan")


def markdown(rows: list[dict]) -> str:
    out = ["| code | model | method | wall (s) | solver (s) | tip RMS diff / range | |",
           "|:---|:---|:---|---:|---:|---:|:---|"]
    for r in rows:
        out.append(f"| {r['code']} | {r['model']} | {r['method']} | {r['wall_s']:.3f} | {r['solver_s']:.3f} | "
                   f"{100 * r['tip_rms_rel']:.4f} % | {'fastest within 1 %' if r['best'] else ''}"
                   f"{' closest' if r.get('closest') else ''} |")
    return "\n".join(out)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    rows = peer_benchmark(args.repeats)
    print(markdown(rows))
    print(f"\nflexarm (fastest within 1 %) is {speedup(rows):.0f}x faster than Exudyn's solver (target >= 100x)")
