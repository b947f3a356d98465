"""Closed loops at their defaults, timed side by side in one run.

    python benchmarks/closed_loop.py [--repeats 3] [--quick]

1. ``flexarm control examples/seed000_lqg.toml`` (LQG on AIM(1 of 3), two 4096-count encoders and the root
   strain gauge, the 10-mode plant) over 10 s against the same over 1 s: the real-time factor of the closed
   loop, 9 s / (T₁₀ − T₁), the two run alternately and the difference taken pair by pair in process time, with
   and without the PD baseline the command also runs; the final angles; and the
   same command's work in one process (``run_controller``, the fastest of 5), free of a process's start;
2. the same closed loop (10 s) in one process: the compiled loop (``simulate_closed_loop``) against the loop
   written in Python on scipy's LSODA (``tests/oracle.py``), and sampled every 1 ms (zero-order hold,
   quantized encoders);
3. the robustness sweep ``flexarm sweep examples/seed000_lqr.toml`` over payload 0.1–1.5 kg × EI ±20 %
   (40 × 25 = 1,000 cases; ``--quick``: 8 × 5), metrics stable, settling_time, overshoot, peak_tip and
   vibration_settling, 2 workers: cases per second.

Prints Markdown tables and writes ``out/bench_closed_loop.json``.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "tests"))

from flexarm.io import atomic_path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from defaults import edited  # noqa: E402  (a copy of a scenario file with text replacements)

EXAMPLES = ROOT / "examples"
FLEXARM = str(Path(sys.executable).parent / "flexarm")
TMP = Path(tempfile.mkdtemp(prefix="flexarm_bench_"))  # the robustness sweep's store


def timed(cmd: list[str], repeats: int) -> tuple[float, str]:
    """Median wall time of a command (the first run not counted: it loads numba's cache into the OS's)."""
    subprocess.run(cmd, check=True, capture_output=True)
    times, out = [], ""
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def _once(cmd: list[str]) -> tuple[float, float, str]:
    """(wall time, process time, stdout) of one run of a command."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime), out


def control_cli(repeats: int) -> list[dict]:
    """``flexarm control`` over 1 s and over 10 s, run alternately (a process's start varies by ±0.3 s here, more
    than the 9 s of motion cost): the medians of each, and of the differences pair by pair, in wall and process
    time."""
    rows = []
    pairs = max(9, 3 * repeats)
    for pd in (False, True):
        cmds = {}
        for T in (1, 10):
            path = edited(EXAMPLES / "seed000_lqg.toml", f"lqg_{T}_{pd}",
                          ("plant_modes = 10", f"plant_modes = 10\nt_end = {T}.0\ncompare_pd = {str(pd).lower()}"),
                          ("t_end = 3.0", "t_end = 10.0"))
            cmds[T] = [FLEXARM, "control", str(path), "--json", "-q"]
            _once(cmds[T])  # (loads numba's cache into the OS's)
        runs = [(_once(cmds[1]), _once(cmds[10])) for _ in range(pairs)]
        m = json.loads(runs[-1][1][2])["metrics"]
        diffs = [b[1] - a[1] for a, b in runs]
        cpu = statistics.median(diffs)
        q1, q3 = (float(v) for v in np.quantile(diffs, [0.25, 0.75]))
        rows.append({"pd_baseline": pd, "t_1s": statistics.median(a[0] for a, _ in runs),
                     "t_10s": statistics.median(b[0] for _, b in runs),
                     "wall_difference_s": statistics.median(b[0] - a[0] for a, b in runs), "cpu_difference_s": cpu,
                     "cpu_difference_quartiles_s": [q1, q3],
                     # resolved only where the middle half of the differences lies above zero
                     "real_time": 9.0 / cpu if q1 > 0.005 else None, "pairs": pairs,
                     "final_theta": [m["final_theta_1"], m["final_theta_2"]]})
    return rows


def control_work(repeats: int) -> dict:
    """The same ``flexarm control`` run (no PD baseline) in one process, the fastest of ``repeats``: the command's
    own work over 10 s against 1 s, without a process's start (±0.3 s here, more than the 9 s of motion cost)."""
    from flexarm.control.experiment import run_controller
    from flexarm.scenario import Scenario

    t = {}
    for T in (1, 10):
        path = edited(EXAMPLES / "seed000_lqg.toml", f"lqg_work_{T}",
                      ("plant_modes = 10", f"plant_modes = 10\nt_end = {T}.0\ncompare_pd = false"),
                      ("t_end = 3.0", "t_end = 10.0"))
        sc = Scenario.from_toml(path)
        run_controller(sc, energies=False)  # (loads the compiled loop)
        times = []
        for _ in range(max(repeats, 5)):
            t0 = time.perf_counter()
            rep = run_controller(sc, energies=False)  # as `flexarm control` runs it: no energy outputs
            times.append(time.perf_counter() - t0)
        t[T] = (min(times), rep.result.wall_time)
    return {"t_1s": t[1][0], "t_10s": t[10][0], "loop_1s": t[1][1], "loop_10s": t[10][1],
            "real_time": 9.0 / (t[10][0] - t[1][0])}


def in_process(repeats: int) -> dict:
    from oracle import closed_loop_lsoda

    from flexarm import Model
    from flexarm.analysis import linearize
    from flexarm.control import kalman, lqr, simulate_closed_loop
    from flexarm.scenario import Scenario

    sc = Scenario.from_toml(EXAMPLES / "seed000_lqg.toml")
    cs = sc.controller
    design = sc.model()
    lm = linearize(design, cs.target, outputs=sc.output_map(design))
    fb = lqr(lm, cs.weights, cs.r)
    ob = kalman(lm, cs.measurements, cs.noise, cs.process_noise)
    plant = Model(sc.arm.with_modes(10))
    omap = sc.output_map(plant)
    t = np.linspace(0.0, 10.0, 10001)
    y0 = np.zeros(plant.n_state)
    ref = ["0.3*step(t)", "0.3*step(t)"]
    kw = dict(observer=ob, y0=y0, t_eval=t, outputs=omap, rtol=1e-7, atol=1e-10)
    out = {}

    def best(f):
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            r = f()
            ts.append(time.perf_counter() - t0)
        return min(ts), r

    simulate_closed_loop(plant, (0.0, 0.1), fb, ref, **{**kw, "t_eval": None})  # load the compiled loop
    out["compiled_s"], res = best(lambda: simulate_closed_loop(plant, (0.0, 10.0), fb, ref, **kw))
    out["compiled_nfev"] = res.nfev
    out["compiled_loop_s"] = res.wall_time
    out["lsoda_s"], (tt, Y, X) = best(lambda: closed_loop_lsoda(plant, (0.0, 10.0), fb, lambda _: fb.x0, **kw))
    out["max_theta_difference"] = float(np.max(np.abs(res.theta - Y[: plant.n_joints])))
    simulate_closed_loop(plant, (0.0, 0.1), fb, ref, sample_time=1e-3, quantize=True, **{**kw, "t_eval": None})
    out["sampled_1ms_s"], rs = best(lambda: simulate_closed_loop(plant, (0.0, 10.0), fb, ref, sample_time=1e-3,
                                                                 quantize=True, **kw))
    out["sampled_nfev"] = rs.nfev
    out["sampled_final_theta"] = rs.theta[:, -1].tolist()
    return out


def robustness(quick: bool) -> dict:
    n_m, n_e = (8, 5) if quick else (40, 25)
    ei = 26.055
    store = TMP / "robust.zarr"
    cmd = [FLEXARM, "sweep", str(EXAMPLES / "seed000_lqr.toml"), "--vary", f"link2.tip_mass=0.1:1.5:{n_m}",
           "--vary", f"link2.EI={0.8 * ei}:{1.2 * ei}:{n_e}", "--metrics",
           "stable,settling_time,overshoot,peak_tip,vibration_settling", "--workers", "2", "--out", str(store), "-q"]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    wall = time.perf_counter() - t0
    import xarray as xr

    ds = xr.open_zarr(store)
    stable = ds["stable"].values
    return {"cases": n_m * n_e, "wall_s": wall, "cases_per_s": n_m * n_e / wall,
            "stable_fraction": float(np.nanmean(stable)), "failed": int(np.count_nonzero(ds["status"].values)),
            "command": " ".join(cmd[1:])}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    results = {"control_cli": control_cli(args.repeats), "control_work": control_work(args.repeats),
               "in_process": in_process(args.repeats),
               "robustness": robustness(args.quick)}
    print("| flexarm control seed000_lqg.toml | 1 s | 10 s | difference, pair by pair (process; wall) | real time "
          "(9 s / process difference) | final θ |")
    print("|---|---:|---:|---:|---:|---|")
    for r in results["control_cli"]:
        q1, q3 = r["cpu_difference_quartiles_s"]
        rt = (f"{r['real_time']:.0f}×" if r["real_time"] else
              "not resolved: the processes' spread is larger (the in-process row below measures it)")
        print(f"| {'with' if r['pd_baseline'] else 'without'} the PD baseline ({r['pairs']} alternating pairs) | "
              f"{r['t_1s']:.2f} s | {r['t_10s']:.2f} s | {r['cpu_difference_s']:.3f} s (quartiles {q1:.3f}, {q3:.3f}); "
              f"{r['wall_difference_s']:.3f} s | {rt} | {', '.join(f'{v:.6f}' for v in r['final_theta'])} |")
    w = results["control_work"]
    print(f"| the same without the PD baseline, in one process (fastest of {max(args.repeats, 5)}) | {w['t_1s']:.3f} s "
          f"| {w['t_10s']:.3f} s | {w['real_time']:.0f}× (loop {w['loop_1s']:.3f} s, {w['loop_10s']:.3f} s) | |")
    p = results["in_process"]
    print("\n| the LQG closed loop, 10 s, 10-mode plant | wall | evaluations |")
    print("|---|---:|---:|")
    print(f"| compiled (continuous observer) | {p['compiled_s']:.3f} s (loop {p['compiled_loop_s']:.3f} s) "
          f"| {p['compiled_nfev']} |")
    print(f"| Python controller on LSODA | {p['lsoda_s']:.3f} s | |")
    print(f"| compiled, sampled every 1 ms, quantized encoders | {p['sampled_1ms_s']:.3f} s | {p['sampled_nfev']} |")
    print(f"\ncompiled/LSODA: {p['lsoda_s'] / p['compiled_s']:.1f}× faster; largest θ difference "
          f"{p['max_theta_difference']:.2e} rad")
    r = results["robustness"]
    print(f"\nrobustness sweep: {r['cases']} cases in {r['wall_s']:.1f} s ({r['cases_per_s']:.1f} cases/s), "
          f"{100 * r['stable_fraction']:.0f} % stable, {r['failed']} failed")
    out = ROOT / "out" / "bench_closed_loop.json"
    with atomic_path(out) as tmp:
        tmp.write_text(json.dumps(results, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
