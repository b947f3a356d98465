"""Cost of one evaluation of the equations: the exact beam kernel against the second-order one.

    PYTHONPATH=src python benchmarks/exact_kernel.py [--repeats R]

For 1–10 modes per flexible link, the median time of one ẏ evaluation (M, h, Cholesky solve) inside a
compiled loop, side by side in one run, for one flexible link (De Luca's link 2) and for De Luca's two
flexible links; the state is deflected (|w|/L ≈ 3 %) and moving. Prints a Markdown table and writes
out/exact_kernel.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from flexarm import Arm, FlexibleLink, Model  # noqa: E402
from flexarm.equations import dynamics as dy  # noqa: E402
from flexarm.io import atomic_path  # noqa: E402

FLEX = dict(length=0.5, mass_per_length=0.2, EI=1.0, hub_inertia=0.1)


@njit  # (not cached: its entry would be keyed by this file alone, and it calls flexarm's compiled evaluation)
def _loop(y, tau, out, form, ws, n):
    s = 0
    for _ in range(n):
        s += dy.dynamics(y, tau, out, form, ws)
    return s


def arms(modes: int, kinematics: str) -> dict[str, Arm]:
    one = Arm(links=(FlexibleLink(**FLEX, modes=modes, tip_mass=0.1, tip_inertia=5e-4),), beam_kinematics=kinematics)
    two = Arm(links=(FlexibleLink(**FLEX, modes=modes, tip_mass=1.0),
                     FlexibleLink(**FLEX, modes=modes, tip_mass=0.1, tip_inertia=5e-4)), beam_kinematics=kinematics)
    return {"one flexible link": one, "two flexible links": two}


def per_eval(model: Model, repeats: int) -> float:
    rng = np.random.default_rng(0)
    y = np.zeros(model.n_state)
    for ld in model.flexible:
        e = rng.normal(size=ld.n_modes) / np.arange(1, ld.n_modes + 1) ** 2
        y[ld.modal] = e * 0.03 * ld.link.length / abs(ld.tip_value @ e)
        y[model.n_q + ld.offset: model.n_q + ld.offset + ld.n_modes] = 0.1 * rng.normal(size=ld.n_modes)
    y[model.n_q: model.n_q + model.n_joints] = 1.0
    tau = np.full(model.n_joints, 0.05)
    out = np.empty(model.n_state)
    form, ws = model.form, dy.scratch(model.form)
    _loop(y, tau, out, form, ws, 10)
    n = 2000
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        _loop(y, tau, out, form, ws, n)
        times.append((time.perf_counter() - t0) / n)
    return statistics.median(times)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    rows = []
    for modes in range(1, 11):
        cells = {}
        for kin in ("second-order", "exact"):
            for name, arm in arms(modes, kin).items():
                cells[(name, kin)] = per_eval(Model(arm), args.repeats)
        rows.append((modes, cells))
        print(f"modes {modes}: " + ", ".join(f"{k[0]} {k[1]} {1e6 * v:.2f} µs" for k, v in cells.items()), flush=True)
    names = list(arms(1, "exact"))
    lines = ["| modes per link | " + " | ".join(f"{n}: second-order (µs) | exact (µs) | ratio" for n in names) + " |",
             "|---:|" + "---:|---:|---:|" * len(names)]
    for modes, cells in rows:
        parts = []
        for n in names:
            a, b = cells[(n, "second-order")], cells[(n, "exact")]
            parts.append(f"{1e6 * a:.2f} | {1e6 * b:.2f} | {b / a:.1f}")
        lines.append(f"| {modes} | " + " | ".join(parts) + " |")
    table = "\n".join(lines)
    print("\nOne evaluation of ẏ (median of the repeats, compiled loop):\n\n" + table)
    path = ROOT / "out" / "exact_kernel.json"
    path.parent.mkdir(exist_ok=True)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps([{"modes": m, **{f"{k[0]}|{k[1]}": v for k, v in c.items()}} for m, c in rows],
                                  indent=1))


if __name__ == "__main__":
    main()
