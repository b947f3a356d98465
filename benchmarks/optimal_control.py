"""Optimal motion and nonlinear MPC on the seed arm, at the examples' defaults, measured in one run.

    python benchmarks/optimal_control.py [--repeats 2]

1. ``flexarm plan examples/seed000_plan.toml``: the time-optimal plan's move time against the rigid arm's
   minimum time and against the ZVD-shaped PD move of the same target within the same limits (each settled
   within the residual on the 10-mode plant, side by side in one run), its residual vibration, and the solve
   time (the rigid start, the model's build and ipopt);
2. ``flexarm control examples/seed000_mpc.toml``: the MPC's solve times (median, p95, max, in ms) against its
   10 ms period, its failures, torques, tip peak and final angles on the 10-mode plant. flexible_arm's
   acados SQP-RTI figure (about 42 ms per step, nx = 18, N = 125) is the published one, not measured here.

Prints Markdown tables and writes ``out/bench_optimal_control.json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from flexarm.io import atomic_path  # noqa: E402

EXAMPLES = ROOT / "examples"
#: flexible_arm's reported SQP-RTI time per step (acados, nx = 18, N = 125, dt = 5 ms): a published figure
FLEXIBLE_ARM_MS = 42.0


def plan(repeats: int) -> dict:
    from flexarm.control.plan import plan_motion
    from flexarm.scenario import Scenario

    sc = Scenario.from_toml(EXAMPLES / "seed000_plan.toml")
    runs = [plan_motion(sc) for _ in range(repeats)]
    info = runs[-1].info
    pd = info["zvd_pd"]
    return {"success": all(r.success for r in runs), "move_time_s": info["move_time_s"],
            "rigid_min_time_s": info["rigid_min_time_s"], "time_over_rigid": info["time_over_rigid"],
            "settled_s": info["settled_s"], "zvd_pd_settled_s": pd["settled_s"],
            "settled_over_zvd_pd": info.get("time_over_zvd_pd"),
            "residual_vibration_m": info["residual_vibration_m"],
            "solve_time_s": [r.info["solve_time_s"] for r in runs],
            "ipopt_iterations": [r.info["ipopt"]["iterations"] for r in runs]}


def mpc(repeats: int) -> dict:
    from flexarm.control.experiment import run_controller
    from flexarm.scenario import Scenario

    sc = Scenario.from_toml(EXAMPLES / "seed000_mpc.toml")
    runs = [run_controller(sc) for _ in range(repeats)]
    m, mp = runs[-1].metrics, runs[-1].info["mpc"]
    return {"solve_ms": [r.info["mpc"]["solve_ms"] for r in runs], "failures": [r.info["mpc"]["failures"] for r in runs],
            "over_period": [r.info["mpc"]["over_period"] for r in runs], "dt_s": mp["dt_s"],
            "peak_tau": m["peak_tau"], "tip_peak_m": m["tip_2"]["peak_m"],
            "final_theta": [m["final_theta_1"], m["final_theta_2"]], "target": runs[-1].info["target"]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args(argv)
    p = plan(args.repeats)
    print("| plan (seed arm to (0.5, 0.3) rad, 1.0/0.5 N m, 10-mode plant) | value |\n|---|---:|")
    print(f"| move time (s) | {p['move_time_s']:.4f} |")
    print(f"| ÷ rigid arm's minimum time ({p['rigid_min_time_s']:.4f} s) | {p['time_over_rigid']:.3f} |")
    print(f"| settled within 50 µm and 1e-3 rad: plan / ZVD-shaped PD (s) | {p['settled_s']:.3f} / "
          f"{p['zvd_pd_settled_s']:.3f} = {p['settled_over_zvd_pd']:.2f} |")
    print(f"| residual vibration on the plant (µm) | {1e6 * p['residual_vibration_m']:.2f} |")
    print(f"| solve time (s), {args.repeats} runs | {', '.join(f'{v:.2f}' for v in p['solve_time_s'])} |")
    q = mpc(args.repeats)
    med = statistics.median(r["median"] for r in q["solve_ms"])
    print("\n| MPC (AIM(1 of 3), dt = 10 ms, horizon 40, 10-mode plant, 3 s) | value |\n|---|---:|")
    for k, r in enumerate(q["solve_ms"]):
        print(f"| run {k + 1}: solve median / p95 / max (ms) | {r['median']:.2f} / {r['p95']:.2f} / {r['max']:.2f} |")
    print(f"| solves over the period, failures | {sum(q['over_period'])}, {sum(q['failures'])} |")
    print(f"| flexible_arm's 42 ms (published) ÷ this median | {FLEXIBLE_ARM_MS / med:.0f} |")
    print(f"| peak torque (N m), tip peak (mm) | {q['peak_tau']}, {1e3 * q['tip_peak_m']:.3f} |")
    print(f"| final angles (rad) | {q['final_theta'][0]:.5f}, {q['final_theta'][1]:.5f} |")
    out = ROOT / "out" / "bench_optimal_control.json"
    out.parent.mkdir(exist_ok=True)
    with atomic_path(out) as tmp:
        tmp.write_text(json.dumps({"plan": p, "mpc": q}, indent=1))
    print(f"\nwrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
