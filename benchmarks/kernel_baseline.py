"""One evaluation of the equations (M, h, ½q̇ᵀMq̇) against the kernel of another revision, in one process.

    python benchmarks/kernel_baseline.py --baseline REV [--modes 1,3,10] [--rounds 7]

The baseline's ``equations/kernel.py`` (``git show REV:…``) is imported as a module of its own next to
the current one, so both kernels run on the same model data, in the same process, alternating round by
round: the figure is the fastest round of each, per row of ``energy_series`` over 20,000 copies of one
deflected, moving state. Also prints the largest difference of M and h between the two kernels (relative
to each array's largest entry) on 20 random states per case. Arms: the seed 000 arm (a rigid and a
flexible link) and the seed 002 arm (two flexible links), with 1–10 modes per flexible link. Prints a
Markdown table and writes out/kernel_baseline.json.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from flexarm import Model, Scenario  # noqa: E402
from flexarm.equations import kernel as kn  # noqa: E402
from flexarm.io import atomic_path  # noqa: E402

ARMS = {"seed 000 (rigid + flexible)": ROOT / "examples" / "seed000_pulse.toml",
        "seed 002 (two flexible)": ROOT / "examples" / "seed002_two_flexible.toml"}


def baseline_kernel(rev: str, folder: Path):
    """The kernel module of revision ``rev``, imported under its own name."""
    text = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:src/flexarm/equations/kernel.py"], check=True,
                          capture_output=True, text=True).stdout
    path = folder / "kernel_baseline_rev.py"
    path.write_text(text)
    # a module of flexarm.equations, so that its relative imports resolve to this revision's flexarm
    spec = importlib.util.spec_from_file_location("flexarm.equations.kernel_baseline_rev", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def difference(m: Model, old, kd_old, rng) -> float:
    worst = 0.0
    for _ in range(20):
        q = rng.normal(size=m.n_q) * 0.1
        qd = rng.normal(size=m.n_q) * 3
        wn, wo = kn.work(m._kd), old.work(kd_old)
        kn.forces(q, qd, m._kd, wn)
        old.forces(q, qd, kd_old, wo)
        for a, b in ((wn.M, wo.M), (wn.vq, wo.vq)):
            worst = max(worst, float(np.max(np.abs(a - b)) / np.max(np.abs(b))))
    return worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", required=True, help="git revision whose kernel is measured side by side")
    ap.add_argument("--modes", default="1,2,3,4,5,6,7,8,9,10")
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args()
    rng = np.random.default_rng(1)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        old = baseline_kernel(args.baseline, Path(tmp))
        arms = {name: Scenario.from_toml(path).arm for name, path in ARMS.items()}
        for nm in [int(v) for v in args.modes.split(",")]:
            row = {"modes": nm}
            for name, arm in arms.items():
                m = Model(arm.with_modes(nm))
                kd_old = old.kernel_data(m.arm, m.links, m._K, m._D, m.n_q)
                kernels = {"now": (kn, m._kd), "before": (old, kd_old)}
                q = rng.normal(size=m.n_q) * 0.05
                qd = rng.normal(size=m.n_q)
                n = 20_000
                Q, QD = np.tile(q, (n, 1)), np.tile(qd, (n, 1))
                best = {}
                for _ in range(args.rounds):
                    for key, (mod, kd) in kernels.items():
                        w, T, V = mod.work(kd), np.zeros(n), np.zeros(n)
                        mod.energy_series(Q[:2], QD[:2], kd, w, T[:2], V[:2])
                        t0 = time.perf_counter()
                        mod.energy_series(Q, QD, kd, w, T, V)
                        best[key] = min(best.get(key, np.inf), (time.perf_counter() - t0) / n * 1e6)
                row[name] = {"before_us": best["before"], "now_us": best["now"],
                             "difference": difference(m, old, kd_old, rng)}
            rows.append(row)
            print(f"modes {nm}: " + ", ".join(f"{k} {row[k]['before_us']:.2f} → {row[k]['now_us']:.2f} µs"
                                               for k in arms), flush=True)
    print(f"\nOne evaluation (M, h and ½q̇ᵀMq̇), fastest of {args.rounds} alternating rounds; before = {args.baseline}:\n")
    print("| modes per link | " + " | ".join(f"{a}: before (µs) | now (µs) | speed-up" for a in ARMS) + " |")
    print("|---:|" + "---:|---:|---:|" * len(ARMS))
    for row in rows:
        cells = [f"{row[a]['before_us']:.2f} | {row[a]['now_us']:.2f} | {row[a]['before_us'] / row[a]['now_us']:.2f}×"
                 for a in ARMS]
        print(f"| {row['modes']} | " + " | ".join(cells) + " |")
    worst = max(row[a]["difference"] for row in rows for a in ARMS)
    print(f"\nlargest difference of M and h between the two kernels: {worst:.1e} of their largest entry")
    out = ROOT / "out" / "kernel_baseline.json"
    out.parent.mkdir(exist_ok=True)
    with atomic_path(out) as tmp:
        Path(tmp).write_text(json.dumps({"baseline": args.baseline, "rows": rows}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
