"""flexarm benchmarks: `make bench` (or `python benchmarks/run.py [--t-end T] [--repeats R]`).

Every ratio is measured side by side in one run on this machine; medians of the repeats. Prints
Markdown tables and writes out/bench.json. Compilation (numba, cached on disk) is triggered before
timing and reported separately.

1. one right-hand-side evaluation, NumPy reference vs compiled, seed 000 arm with 1, 3, 10 modes and
   2/4/8 links × 5 modes;
2. seed 000 constant torque (0.412 N m on both joints, 20 s, output every 0.01 s): TGM(1), TGM(3),
   TGM(10), AIM(1 of 3), AIM(2 of 10) with RK45 and Radau (scipy driving the compiled equations; Radau
   with the complex-step Jacobian) and the compiled RK45 loop: wall time, RHS evaluations, real-time
   factor, tip-deflection error against TGM(8) at rtol 1e-10 (itself checked against TGM(6)); explicit
   runs of the stiff TGM(10) cover the first second (their step is bound by stability and constant)
   and are scaled to 20 s, flagged in the table; tolerance sweeps find the cheapest run at a given
   accuracy for the targets;
3. the plain SciPy baseline (NumPy right-hand side, finite-difference Jacobian) for TGM(3) and TGM(10);
4. scaling: wall time per simulated second (Radau) and one right-hand side vs links × modes, chains of
   1–10 flexible links with 1–10 modes each, with the fitted exponents;
5. the Exudyn peer (benchmarks/peer.py, when exudyn is installed): its wall time at the accuracy
   reached against flexarm's fastest run within 1 % tip-deflection difference.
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


def tip_error(r, w_ref) -> float:
    """RMS tip-deflection error relative to the reference's range, over the times the run covered."""
    if not r.success:
        return float("nan")
    w = r.tip_deflection(2)
    ref = w_ref[: w.size]
    return float(np.sqrt(np.mean((w - ref) ** 2)) / np.ptp(w_ref))


def run_case(model, method: str, t_end: float, t_eval, rtol: float, jacobian: str = "analytic"):
    if method == "RK45-compiled":
        return simulate_compiled(model, (0, t_end), TAU, t_eval=t_eval[t_eval <= t_end + 1e-12], rtol=rtol,
                                 atol=rtol * 1e-3)
    return simulate(model, (0, t_end), TAU, method=method, rtol=rtol, atol=rtol * 1e-3,
                    t_eval=t_eval[t_eval <= t_end + 1e-12], deflection_limit=np.inf, jacobian=jacobian)


def bench_reference(t_end: float) -> tuple[np.ndarray, dict]:
    """TGM(8) by the compiled RK45 loop at rtol 1e-10, checked against TGM(6) (its tip difference)."""
    arm = Arm.from_toml(SEED)
    t_eval = np.linspace(0, t_end, int(round(t_end / 0.01)) + 1)
    info = {}
    w = {}
    for n in (6, 8):
        m = Model(arm.with_modes(n))
        simulate_compiled(m, (0, 0.001), TAU)
        t = time.perf_counter()
        r = simulate_compiled(m, (0, t_end), TAU, t_eval=t_eval, rtol=1e-10, atol=1e-13)
        info[f"TGM({n})_wall_s"] = time.perf_counter() - t
        info[f"TGM({n})_nfev"] = r.nfev
        if not r.success:
            raise RuntimeError(f"reference TGM({n}) failed: {r.message}")
        w[n] = r.tip_deflection(2)
    info["tgm6_vs_tgm8"] = float(np.sqrt(np.mean((w[6] - w[8]) ** 2)) / np.ptp(w[8]))
    info["tip_range_m"] = float(np.ptp(w[8]))
    return w[8], info


def bench_seed(t_end: float, repeats: int, w_ref: np.ndarray, stiff_window: float) -> list[dict]:
    """Benchmark 2 and 3. Explicit methods on TGM(10) (stiff: step bound by stability, ~constant) run over
    the first ``stiff_window`` seconds; their wall time and evaluations are scaled to t_end and flagged."""
    arm = Arm.from_toml(SEED)
    t_eval = np.linspace(0, t_end, int(round(t_end / 0.01)) + 1)
    full3, full10 = Model(arm.with_modes(3)), Model(arm.with_modes(10))
    models = {
        "TGM(1)": TGM(1).reduce(full3), "TGM(3)": full3, "TGM(10)": full10,
        "AIM(1 of 3)": AIM(1).reduce(full3), "AIM(2 of 10)": AIM(2).reduce(full10),
    }
    rows = []

    def record(label, model, method, rtol, jacobian="analytic", reps=repeats):
        stiff = label == "TGM(10)" and method.startswith("RK45")
        span = min(stiff_window, t_end) if stiff else t_end
        holder = {}
        if method == "RK45-compiled":
            simulate_compiled(model, (0, 0.01), TAU)  # compile outside the timing

        def run():
            holder["r"] = run_case(model, method, span, t_eval, rtol, jacobian)

        wall = median_time(run, reps)
        r = holder["r"]
        scale = t_end / span
        rows.append({"model": label, "method": method + (" (plain SciPy)" if jacobian == "fd" else ""),
                     "rtol": rtol, "states": model.n_state, "wall_s": wall * scale, "nfev": int(r.nfev * scale),
                     "real_time_factor": t_end / (wall * scale), "tip_rms_error": tip_error(r, w_ref),
                     "success": bool(r.success), "simulated_s": span,
                     "note": f"first {span:g} s, x{scale:g}" if scale != 1 else ""})
        return rows[-1]

    for label, model in models.items():
        for method in ("RK45", "Radau", "RK45-compiled"):
            record(label, model, method, 1e-6)
    # plain SciPy baseline: NumPy right-hand side, scipy's finite-difference Jacobian
    for label, n in (("TGM(3)", 3), ("TGM(10)", 10)):
        model = Model(arm.with_modes(n), backend="numpy")
        for method in ("RK45", "Radau"):
            record(label, model, method, 1e-6, jacobian="fd", reps=max(1, repeats // 2))
    # tolerance sweeps for the targets: cheapest run at a given tip accuracy
    for rtol in (1e-3, 1e-4, 1e-5):
        record("AIM(1 of 3)", models["AIM(1 of 3)"], "RK45-compiled", rtol)
        record("AIM(2 of 10)", models["AIM(2 of 10)"], "RK45-compiled", rtol)
        record("TGM(10)", full10, "Radau", rtol)
    return rows


def cheapest(rows: list[dict], model: str, max_error: float) -> dict | None:
    ok = [r for r in rows if r["model"] == model and r["success"] and r["tip_rms_error"] <= max_error
          and "plain" not in r["method"]]
    return min(ok, key=lambda r: r["wall_s"]) if ok else None


def seed_targets(seed: list[dict], t_end: float) -> dict:
    """Print and return the targets of benchmarks 2–3 (also when an accuracy is never reached)."""
    targets: dict = {}
    floor = {m: min((r for r in seed if r["model"] == m and r["success"]), key=lambda r: r["tip_rms_error"],
                    default=None) for m in ("AIM(1 of 3)", "AIM(2 of 10)")}
    a13 = cheapest(seed, "AIM(1 of 3)", 1e-3)
    if a13:
        targets["aim13_real_time_factor"] = a13["real_time_factor"]
        print(f"AIM(1 of 3) at ≤ 0.1 % tip error: {1e3 * a13['wall_s']:.1f} ms for {t_end:g} s, "
              f"{a13['real_time_factor']:.0f}× real time ({a13['method']}, rtol {a13['rtol']:g}; target ≥ 1000×)")
    elif floor["AIM(1 of 3)"]:
        f = floor["AIM(1 of 3)"]
        fast = cheapest(seed, "AIM(1 of 3)", 1.5 * f["tip_rms_error"])
        targets["aim13_error_floor"] = f["tip_rms_error"]
        targets["aim13_real_time_factor_at_floor"] = fast["real_time_factor"]
        print(f"AIM(1 of 3) never reaches 0.1 % tip error over {t_end:g} s: its model error is "
              f"{100 * f['tip_rms_error']:.2g} %; within 1.5× of it, the fastest run ({fast['method']}, rtol "
              f"{fast['rtol']:g}) takes {1e3 * fast['wall_s']:.0f} ms, {fast['real_time_factor']:.0f}× real time "
              "(target ≥ 1000× at ≤ 0.1 %)")
    f = floor["AIM(2 of 10)"]
    if f:
        level = max(1e-4, 1.1 * f["tip_rms_error"])
        a210, t10 = cheapest(seed, "AIM(2 of 10)", level), cheapest(seed, "TGM(10)", level)
        if a210 and t10:
            targets["aim210_vs_tgm10"] = t10["wall_s"] / a210["wall_s"]
            targets["aim210_vs_tgm10_level"] = level
            print(f"at ≤ {level:.2g} tip error (AIM(2 of 10)'s best is {f['tip_rms_error']:.2g}): AIM(2 of 10) "
                  f"{a210['wall_s']:.3g} s ({a210['method']}, rtol {a210['rtol']:g}) vs fastest TGM(10) "
                  f"{t10['wall_s']:.3g} s ({t10['method']}, rtol {t10['rtol']:g}): TGM(10) / AIM = "
                  f"{targets['aim210_vs_tgm10']:.2f} (target ≥ 10)")
    plain = [r for r in seed if r["model"] == "TGM(10)" and "plain" in r["method"]]
    fast10 = [r for r in seed if r["model"] == "TGM(10)" and "plain" not in r["method"] and r["rtol"] == 1e-6]
    if plain and fast10:
        best_plain = min(plain, key=lambda r: r["wall_s"])
        best = min(fast10, key=lambda r: r["wall_s"])
        targets["compiled_vs_plain_tgm10"] = best_plain["wall_s"] / best["wall_s"]
        same = {r["method"].split(" ")[0]: r["wall_s"] for r in plain}
        ratios = {k: same[k] / next(r["wall_s"] for r in fast10 if r["method"] == k) for k in same}
        loop = next((r["wall_s"] for r in fast10 if r["method"] == "RK45-compiled"), None)
        if loop and "RK45" in same:
            ratios["RK45 compiled loop vs plain RK45"] = same["RK45"] / loop
        targets["compiled_vs_plain_tgm10_same_method"] = ratios
        print(f"TGM(10), rtol 1e-6: fastest compiled ({best['method']}, {best['wall_s']:.3g} s) vs fastest plain "
              f"SciPy ({best_plain['method']}, {best_plain['wall_s']:.3g} s): {targets['compiled_vs_plain_tgm10']:.1f}× "
              "(target ≥ 20×); " + ", ".join(f"{k} {v:.1f}×" for k, v in ratios.items()))
    return targets


def flexible_chain(n_links: int, modes: int) -> Arm:
    """n identical flexible links (0.4 m aluminium-like bars), hub and tip bodies at every joint."""
    return Arm(links=tuple(
        FlexibleLink(length=0.4, mass_per_length=0.5, EI=30.0, modes=modes, hub_inertia=1e-3,
                     tip_mass=0.2 if i < n_links - 1 else 0.1, tip_inertia=1e-4)
        for i in range(n_links)))


def bench_scaling(window: float, links=(1, 2, 4, 6, 8, 10), modes=(1, 3, 5, 10)) -> tuple[list[dict], float, float]:
    """Wall time per simulated second (Radau, complex-step Jacobian, rtol 1e-6) vs links × modes, and
    the cost of one right-hand side; 0.1 N m on every joint from rest, over the first ``window`` s."""
    rows = []
    for n_links in links:
        for m in modes:
            model = Model(flexible_chain(n_links, m))
            tau = np.full(n_links, 0.1)
            rng = np.random.default_rng(1)
            y = np.concatenate([rng.normal(size=model.n_q) * 0.01, rng.normal(size=model.n_q)])
            model.rhs(0.0, y, tau)
            calls = 200
            per = median_time(lambda: [model.rhs(0.0, y, tau) for _ in range(calls)], 3) / calls
            t = time.perf_counter()
            r = simulate(model, (0, window), tau, method="Radau", rtol=1e-6, atol=1e-9,
                         t_eval=np.linspace(0, window, 11), deflection_limit=np.inf)
            wall = time.perf_counter() - t
            rows.append({"links": n_links, "modes": m, "dof": n_links * m, "n_q": model.n_q, "rhs_us": 1e6 * per,
                         "s_per_simulated_s": wall / window, "nfev": r.nfev, "njev": r.njev, "success": bool(r.success)})
    x = np.log([r["dof"] for r in rows])
    slope_time = float(np.polyfit(x, np.log([r["s_per_simulated_s"] for r in rows]), 1)[0])
    slope_rhs = float(np.polyfit(np.log([r["n_q"] for r in rows]), np.log([r["rhs_us"] for r in rows]), 1)[0])
    return rows, slope_time, slope_rhs


def table(rows: list[dict], cols: list[str], fmt: dict[str, str]) -> str:
    head = "| " + " | ".join(cols) + " |\n|" + "---|" * len(cols) + "\n"
    body = "".join("| " + " | ".join(format(r[c], fmt.get(c, "")) for c in cols) + " |\n" for r in rows)
    return head + body


def print_rhs(rows: list[dict]) -> None:
    print("## 1. one right-hand-side evaluation\n")
    print(table(rows, ["case", "n_q", "numpy_us", "compiled_us", "speedup"],
                {"numpy_us": ".1f", "compiled_us": ".2f", "speedup": ".1f"}))


def print_reference(ref: dict) -> None:
    print(f"reference: TGM(8), compiled RK45 at rtol 1e-10 ({ref['TGM(8)_wall_s']:.1f} s, "
          f"{ref['TGM(8)_nfev']} evaluations); TGM(6) differs from it by {ref['tgm6_vs_tgm8']:.1e} of the "
          f"tip range ({1e3 * ref['tip_range_m']:.1f} mm)\n")


def print_seed(rows: list[dict], t_end: float) -> None:
    print(f"## 2–3. seed 000 constant torque, {t_end:g} s, output every 0.01 s\n")
    print(table(rows, ["model", "method", "rtol", "states", "wall_s", "nfev", "real_time_factor", "tip_rms_error",
                       "note"], {"rtol": ".0e", "wall_s": ".4g", "real_time_factor": ".3g", "tip_rms_error": ".2e"}))


def print_scaling(rows: list[dict], window: float, slope_time: float, slope_rhs: float) -> None:
    print(f"## 4. scaling: chains of 1–10 flexible links × 1–10 modes, Radau over {window:g} s\n")
    print(table(rows, ["links", "modes", "n_q", "rhs_us", "nfev", "njev", "s_per_simulated_s"],
                {"rhs_us": ".1f", "s_per_simulated_s": ".3g"}))
    print(f"fitted: time per simulated second ∝ (links·modes)^{slope_time:.2f} (target ≤ 2.5); "
          f"one right-hand side ∝ n_q^{slope_rhs:.2f}\n")


def print_peer(rows: list[dict]) -> None:
    from peer import markdown as peer_markdown, speedup

    print("## 5. Exudyn peer vs flexarm, seed 000 constant torque, 2 s\n")
    print(peer_markdown(rows))
    print(f"\nflexarm (fastest within 1 % tip difference) vs Exudyn's solver: {speedup(rows):.0f}× (target ≥ 100×)\n")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=20.0, help="simulated time of benchmarks 2–3 (s)")
    ap.add_argument("--stiff-window", type=float, default=1.0,
                    help="explicit runs of the stiff TGM(10) cover this many seconds, scaled to t_end")
    ap.add_argument("--scaling-window", type=float, default=0.05, help="simulated time of benchmark 4 (s)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench.json")
    ap.add_argument("--from-json", type=Path, default=None,
                    help="print the tables and targets of a saved run (its bench.json) without measuring")
    args = ap.parse_args()
    if args.from_json is not None:
        return report(json.loads(args.from_json.read_text()))

    t = time.perf_counter()
    m = Model(Arm.from_toml(SEED))
    m.rhs(0.0, np.zeros(m.n_state), np.zeros(2))
    m.state_jacobian(np.zeros(m.n_state), np.zeros(2))
    simulate_compiled(m, (0, 0.001), TAU)
    simulate_compiled(AIM(1).reduce(m), (0, 0.001), TAU)
    compile_s = time.perf_counter() - t
    print(f"compilation / cache load (not in the timings): {compile_s:.2f} s\n")

    rhs = bench_rhs(args.repeats)
    print_rhs(rhs)
    w_ref, ref = bench_reference(args.t_end)
    print_reference(ref)
    seed = bench_seed(args.t_end, args.repeats, w_ref, args.stiff_window)
    print_seed(seed, args.t_end)
    targets = seed_targets(seed, args.t_end)
    print()
    scaling, slope_time, slope_rhs = bench_scaling(args.scaling_window)
    print_scaling(scaling, args.scaling_window, slope_time, slope_rhs)
    peer_rows = None
    try:
        import exudyn  # noqa: F401
    except ImportError:
        print("## 5. Exudyn peer: skipped (the 'exudyn' package is not installed)\n")
    else:
        from peer import peer_benchmark, speedup

        peer_rows = peer_benchmark(max(1, min(args.repeats, 3)))
        targets["flexarm_vs_exudyn"] = speedup(peer_rows)
        print_peer(peer_rows)
    result = {"compile_s": compile_s, "rhs": rhs, "reference": ref, "seed000": seed, "targets": targets,
              "peer": peer_rows,
              "t_end": args.t_end, "stiff_window": args.stiff_window, "scaling": scaling,
              "scaling_window": args.scaling_window,
              "scaling_exponent_time": slope_time, "scaling_exponent_rhs": slope_rhs}
    with atomic_path(args.out) as tmp:
        tmp.write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out}")
    return 0


def report(result: dict) -> int:
    """Re-print a saved run."""
    print(f"compilation / cache load (not in the timings): {result['compile_s']:.2f} s\n")
    print_rhs(result["rhs"])
    print_reference(result["reference"])
    print_seed(result["seed000"], result["t_end"])
    seed_targets(result["seed000"], result["t_end"])
    print()
    print_scaling(result["scaling"], result.get("scaling_window", 0.05),
                  result.get("scaling_exponent_time", float("nan")), result.get("scaling_exponent_rhs", float("nan")))
    if result.get("peer"):
        print_peer(result["peer"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
