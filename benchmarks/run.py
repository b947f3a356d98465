"""flexarm benchmarks: `make bench` (or `python benchmarks/run.py [--t-end T] [--repeats R]`).

Every ratio is measured side by side in one run on this machine; medians of the repeats. Prints
Markdown tables and writes out/bench.json. Compilation (numba, cached on disk) is triggered before
timing and reported separately.

1. one right-hand-side evaluation, NumPy reference vs compiled, seed 000 arm with 1, 3, 10 modes and
   2/4/8 links × 5 modes;
2. seed 000 constant torque (0.412 N m on both joints, output every 0.01 s): TGM(1), TGM(3), TGM(10),
   AIM(1 of 3), AIM(2 of 10) with RK45 and Radau (scipy driving the compiled equations; Radau with the
   complex-step Jacobian) and the compiled RK45 loop: wall time, RHS evaluations, real-time factor,
   tip-deflection error against TGM(14) at rtol 1e-10;
3. the plain SciPy baseline (NumPy right-hand side, finite-difference Jacobian) for TGM(3) and TGM(10);
4. scaling: time per simulated second vs links × modes, with the fitted exponent.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from flexarm import AIM, TGM, Arm, FlexibleLink, Model, RigidLink, simulate  # noqa: E402
from flexarm.io import atomic_path  # noqa: E402
from flexarm.simulation.compiled import simulate_compiled  # noqa: E402

SEED = ROOT / "examples" / "seed000_rigid_flexible.toml"
TAU = [0.412, 0.412]


def median_time(fn, repeats: int, budget: float = 60.0) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
        if sum(times) > budget and len(times) >= 1:
            break
    return statistics.median(times)


def chain(n_links: int, modes: int) -> Arm:
    links = []
    for i in range(n_links):
        links.append(FlexibleLink(length=0.4, mass_per_length=0.5, EI=30.0, modes=modes, hub_inertia=1e-3,
                                  tip_mass=0.2 if i < n_links - 1 else 0.1, tip_inertia=1e-4)
                     if i % 2 == 1 or n_links == 1 else
                     RigidLink(length=0.3, mass=0.4, com=0.15, inertia=0.012, hub_inertia=1e-3, tip_mass=0.2))
    return Arm(links=tuple(links))


def bench_rhs(repeats: int) -> list[dict]:
    rows = []
    cases = [("seed000", Arm.from_toml(SEED).with_modes(n)) for n in (1, 3, 10)]
    cases += [(f"{n} links", chain(n, 5)) for n in (2, 4, 8)]
    for name, arm in cases:
        out = {}
        for backend in ("numpy", "numba"):
            m = Model(arm, backend=backend)
            rng = np.random.default_rng(0)
            y = np.concatenate([rng.normal(size=m.n_q) * 0.01, rng.normal(size=m.n_q)])
            tau = np.zeros(m.n_joints)
            m.rhs(0.0, y, tau)
            calls = 2000 if backend == "numba" else 200
            out[backend] = median_time(lambda: [m.rhs(0.0, y, tau) for _ in range(calls)], repeats) / calls
        rows.append({"case": name, "n_q": m.n_q, "numpy_us": 1e6 * out["numpy"], "compiled_us": 1e6 * out["numba"],
                     "speedup": out["numpy"] / out["numba"]})
    return rows


def bench_seed(t_end: float, repeats: int) -> tuple[list[dict], float]:
    arm = Arm.from_toml(SEED)
    t_eval = np.linspace(0, t_end, int(round(t_end / 0.01)) + 1)
    t = time.perf_counter()
    ref = simulate(Model(arm.with_modes(14)), (0, t_end), TAU, method="DOP853", rtol=1e-10, atol=1e-13,
                   t_eval=t_eval, deflection_limit=np.inf)
    ref_wall = time.perf_counter() - t
    w_ref = ref.tip_deflection(2)
    full3, full10 = Model(arm.with_modes(3)), Model(arm.with_modes(10))
    models = {
        "TGM(1)": TGM(1).reduce(full3), "TGM(3)": full3, "TGM(10)": full10,
        "AIM(1 of 3)": AIM(1).reduce(full3), "AIM(2 of 10)": AIM(2).reduce(full10),
    }
    rows = []
    for label, model in models.items():
        for method in ("RK45", "Radau", "RK45-compiled"):
            holder = {}

            def run():
                if method == "RK45-compiled":
                    holder["r"] = simulate_compiled(model, (0, t_end), TAU, t_eval=t_eval, rtol=1e-6, atol=1e-9)
                else:
                    holder["r"] = simulate(model, (0, t_end), TAU, method=method, rtol=1e-6, atol=1e-9,
                                           t_eval=t_eval, deflection_limit=np.inf)

            if method == "RK45-compiled":
                simulate_compiled(model, (0, 0.01), TAU)  # compile outside the timing
            wall = median_time(run, repeats)
            r = holder["r"]
            err = float(np.sqrt(np.mean((r.tip_deflection(2) - w_ref) ** 2)) / np.ptp(w_ref)) if r.success else float("nan")
            rows.append({"model": label, "method": method, "states": model.n_state, "wall_s": wall, "nfev": r.nfev,
                         "real_time_factor": t_end / wall, "tip_rms_error": err, "success": r.success})
    # plain SciPy baseline: NumPy right-hand side, scipy's finite-difference Jacobian
    for label, n in (("TGM(3)", 3), ("TGM(10)", 10)):
        model = Model(arm.with_modes(n), backend="numpy")
        for method in ("RK45", "Radau"):
            holder = {}

            def run():
                holder["r"] = simulate(model, (0, t_end), TAU, method=method, rtol=1e-6, atol=1e-9,
                                       t_eval=t_eval, jacobian="fd", deflection_limit=np.inf)

            wall = median_time(run, max(1, repeats // 2))
            r = holder["r"]
            err = float(np.sqrt(np.mean((r.tip_deflection(2) - w_ref) ** 2)) / np.ptp(w_ref)) if r.success else float("nan")
            rows.append({"model": label, "method": f"{method} (plain SciPy)", "states": model.n_state, "wall_s": wall,
                         "nfev": r.nfev, "real_time_factor": t_end / wall, "tip_rms_error": err, "success": r.success})
    return rows, ref_wall


def bench_scaling(repeats: int) -> tuple[list[dict], float]:
    rows = []
    for n_links in (1, 2, 4, 6, 8, 10):
        for modes in (1, 3, 5, 10):
            arm = chain(n_links, modes)
            m = Model(arm)
            rng = np.random.default_rng(1)
            y = np.concatenate([rng.normal(size=m.n_q) * 0.01, rng.normal(size=m.n_q)])
            tau = np.zeros(m.n_joints)
            m.rhs(0.0, y, tau)
            calls = 300
            per = median_time(lambda: [m.rhs(0.0, y, tau) for _ in range(calls)], repeats) / calls
            rows.append({"links": n_links, "modes": modes, "n_q": m.n_q,
                         "dof": n_links * modes, "rhs_us": 1e6 * per})
    x = np.log([r["n_q"] for r in rows])
    yv = np.log([r["rhs_us"] for r in rows])
    slope = float(np.polyfit(x, yv, 1)[0])
    return rows, slope


def table(rows: list[dict], cols: list[str], fmt: dict[str, str]) -> str:
    head = "| " + " | ".join(cols) + " |\n|" + "---|" * len(cols) + "\n"
    body = "".join("| " + " | ".join(format(r[c], fmt.get(c, "")) for c in cols) + " |\n" for r in rows)
    return head + body


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=20.0, help="simulated time of benchmark 2 (s)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench.json")
    args = ap.parse_args()

    t = time.perf_counter()
    m = Model(Arm.from_toml(SEED))
    m.rhs(0.0, np.zeros(m.n_state), np.zeros(2))
    simulate_compiled(m, (0, 0.001), TAU)
    compile_s = time.perf_counter() - t
    print(f"compilation / cache load (not in the timings): {compile_s:.2f} s\n")

    rhs = bench_rhs(args.repeats)
    print("## 1. one right-hand-side evaluation\n")
    print(table(rhs, ["case", "n_q", "numpy_us", "compiled_us", "speedup"],
                {"numpy_us": ".1f", "compiled_us": ".2f", "speedup": ".1f"}))
    seed, ref_wall = bench_seed(args.t_end, args.repeats)
    print(f"## 2–3. seed 000 constant torque, {args.t_end:g} s (reference TGM(14) DOP853: {ref_wall:.1f} s)\n")
    print(table(seed, ["model", "method", "states", "wall_s", "nfev", "real_time_factor", "tip_rms_error"],
                {"wall_s": ".4g", "real_time_factor": ".3g", "tip_rms_error": ".2e"}))
    scaling, slope = bench_scaling(args.repeats)
    print("## 4. scaling of one right-hand side (compiled)\n")
    print(table(scaling, ["links", "modes", "n_q", "rhs_us"], {"rhs_us": ".2f"}))
    print(f"fitted exponent: cost ∝ n_q^{slope:.2f}\n")
    result = {"compile_s": compile_s, "rhs": rhs, "seed000": seed, "reference_wall_s": ref_wall,
              "t_end": args.t_end, "scaling": scaling, "scaling_exponent": slope}
    with atomic_path(args.out) as tmp:
        tmp.write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
