"""The user's cases at their defaults: what a new user runs first, timed side by side in one run.

    python benchmarks/defaults.py [--repeats 3] [--quick] [--compile]

1. the seed arm as published (examples/seed000_pulse_free.toml: Table 1, no joint friction, the 5 s pulse
   then free joints, Kelvin–Voigt 1e-3 s, AIM(1 of 3), rtol 1e-8, 20 s): evaluations of AIM(1 of 3) and
   TGM(1); ``flexarm simulate`` process time minus that of the same scenario over 0.01 s with the same
   output rows (the real-time factor; the two processes alternate, and the difference is taken pair by pair); the tip's error against a converged TGM(10) (rtol 1e-10);
2. ``auto`` against the compiled DOP853, Rodas4 and ROS34PW2 (the fastest of 5 interleaved runs each) on:
   AIM(2 of 10) and the full 10-mode model of that arm (2 s, rtol 1e-6), De Luca and Siciliano's undamped
   arm with the bang-bang torque (0.3 s; second-order and exact beam), the flexible pendulum (0.3 s); and
   AIM(2 of 10) against the full model's fastest;
3. the command line's start-up: ``--help``, ``--version``, refusals of a missing file and a bad ``--out``;
4. the README's sweep command over 40 × 40 cases (``--quick``: 5 × 5), 2 workers: cases per second;
5. ``gym.make("flexarm/FlexibleArm-v0")`` with its default wrappers, one process: steps per second;
6. with ``--compile``: ``python -m flexarm.precompile`` into an empty ``NUMBA_CACHE_DIR``.

Prints Markdown tables and writes ``out/bench_defaults.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from flexarm import Scenario  # noqa: E402
from flexarm.io import atomic_path  # noqa: E402

EXAMPLES = ROOT / "examples"
FREE = EXAMPLES / "seed000_pulse_free.toml"
FLEXARM = str(Path(sys.executable).parent / "flexarm")
TMP = Path(tempfile.mkdtemp(prefix="flexarm_bench_"))
#: a run whose first integration (compile or load included) takes longer than this (s) is measured by it alone
SLOW_S = 2.0


def edited(path: Path, name: str, *edits: tuple[str, str]) -> Path:
    """A copy of a scenario file with text replacements (each must apply)."""
    text = path.read_text()
    for old, new in edits:
        if old not in text:
            raise RuntimeError(f"{path.name}: {old!r} not found")
        text = text.replace(old, new)
    out = TMP / f"{name}.toml"
    out.write_text(text)
    return out


def method(path: Path, name: str) -> Path:
    """The scenario with ``[simulation] method = name``."""
    lines, table = [], ""
    for ln in path.read_text().splitlines():
        if ln.strip().startswith("["):
            table = ln.strip()
        if table == "[simulation]" and ln.strip().startswith("method ="):
            ln = f'method = "{name}"'
        lines.append(ln)
    out = TMP / f"{path.stem}_{name}.toml"
    out.write_text("\n".join(lines) + "\n")
    return out


def integration(path: Path, repeats: int) -> tuple[float, object]:
    """Median integration wall time (s) of the scenario's run, and the last result."""
    sc = Scenario.from_toml(path)
    res = sc.run(energies=False)  # compile, load
    if res.wall_time > SLOW_S:  # a slow case: its first run is the measurement
        return res.wall_time, res
    walls = []
    for _ in range(repeats):
        res = sc.run(energies=False)
        walls.append(res.wall_time)
    return statistics.median(walls), res


def process(args: list[str], repeats: int) -> float:
    """Median wall time (s) of a ``flexarm`` process."""
    def once() -> float:
        t = time.perf_counter()
        subprocess.run([FLEXARM, *args], capture_output=True)
        return time.perf_counter() - t
    once()
    return statistics.median(once() for _ in range(repeats))


def process_pair(a: list[str], b: list[str], pairs: int) -> dict:
    """Two ``flexarm`` commands run alternately ``pairs`` times: the medians of each one's wall time and of the
    differences a − b, in wall time and in process (CPU) time. A process's start varies by ±0.2 s on this machine,
    more than the difference measured, so the difference is taken pair by pair."""
    def once(args: list[str]) -> tuple[float, float]:
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        subprocess.run([FLEXARM, *args], capture_output=True)
        wall = time.perf_counter() - t
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    once(a), once(b)
    runs = [(once(a), once(b)) for _ in range(pairs)]
    med = statistics.median
    return {"a_s": med(x[0] for x, _ in runs), "b_s": med(y[0] for _, y in runs),
            "wall_difference_s": med(x[0] - y[0] for x, y in runs),
            "cpu_difference_s": med(x[1] - y[1] for x, y in runs),
            "wall_difference_quartiles_s": [float(q) for q in np.quantile([x[0] - y[0] for x, y in runs], [0.25, 0.75])],
            "cpu_difference_quartiles_s": [float(q) for q in np.quantile([x[1] - y[1] for x, y in runs], [0.25, 0.75])],
            "pairs": pairs}


def tip_error(res, ref) -> float:
    """max |w_tip − w_ref| over the range of w_ref, on the common output times."""
    j = res.flexible_links[-1]
    w, w_ref = res.tip_deflection(j), ref.tip_deflection(j)
    k = min(w.size, w_ref.size)
    return float(np.abs(w[:k] - w_ref[:k]).max() / np.ptp(w_ref[:k]))


# ---------------------------------------------------------------------------------------------- 1
def free_arm(repeats: int) -> dict:
    aim_wall, aim = integration(FREE, repeats)
    tgm1 = edited(FREE, "free_tgm1", ('method = "aim"', 'method = "tgm"'))
    tgm_wall, tgm = integration(tgm1, repeats)
    ref_file = edited(FREE, "free_tgm10", ('method = "aim"\nkeep = 1\nof = 3', 'method = "full"'),
                      ("modes = 3", "modes = 10"), ("rtol = 1e-8", "rtol = 1e-10"), ("atol = 1e-10", "atol = 1e-13"))
    ref = Scenario.from_toml(ref_file).run(energies=False)
    # the same output rows over 0.01 s: the process's start-up, model building and output, without the 20 s
    short = edited(FREE, "free_short", ("t_end = 20.0\ndt_output = 0.01", "t_end = 0.01\ndt_output = 0.000005"))
    cli = process_pair(["simulate", str(FREE), "--quiet"], ["simulate", str(short), "--quiet"], max(9, 3 * repeats))
    full_s, short_s, diff = cli["a_s"], cli["b_s"], cli["cpu_difference_s"]
    return {"aim_nfev": aim.nfev, "tgm1_nfev": tgm.nfev, "aim_method": aim.method, "aim_wall_s": aim_wall,
            "tgm1_wall_s": tgm_wall, "aim_us_per_eval": 1e6 * aim_wall / aim.nfev,
            "tgm1_us_per_eval": 1e6 * tgm_wall / tgm.nfev, "aim_tip_error": tip_error(aim, ref),
            "tgm1_tip_error": tip_error(tgm, ref), "ref_nfev": ref.nfev,
            "cli_s": full_s, "cli_short_s": short_s,
            "cli_pairs": cli,
            # resolved only where the middle half of the pairs' differences lies above zero
            "real_time_factor": 20.0 / diff if diff > 0.005 and cli["cpu_difference_quartiles_s"][0] > 0 else None,
            "integration_real_time_factor": 20.0 / aim_wall,
            "omega_final": [float(v) for v in aim.omega[:, -1]]}


# ---------------------------------------------------------------------------------------------- 2
def auto_cases(quick: bool) -> dict[str, tuple[Path, tuple[str, ...]]]:
    ten = [("modes = 3", "modes = 10"), ("t_end = 20.0", "t_end = 2.0"), ("rtol = 1e-8", "rtol = 1e-6"),
           ("atol = 1e-10", "atol = 1e-8")]
    aim = edited(FREE, "aim2of10", *ten, ("keep = 1\nof = 3", "keep = 2\nof = 10"))
    full = edited(FREE, "full10", *ten, ('method = "aim"\nkeep = 1\nof = 3', 'method = "full"'))
    t = "0.3"
    deluca_exact = edited(EXAMPLES / "deluca_bang_bang.toml", "deluca_exact", ("t_end = 3.0", f"t_end = {t}"))
    deluca_second = edited(deluca_exact, "deluca_second", ('beam_kinematics = "exact"', 'beam_kinematics = "second-order"'))
    pendulum = edited(EXAMPLES / "flexible_pendulum.toml", "pendulum", ("t_end = 2.0", f"t_end = {t}"))
    cases = {"AIM(2 of 10), free seed arm, 2 s": (aim, ("auto", "DOP853-compiled", "RK45-compiled")),
             "TGM(10), free seed arm, KV 1e-3, 2 s": (full, ("auto", "DOP853-compiled", "Rodas4", "ROS34PW2")),
             f"De Luca bang-bang, second-order, {t} s": (deluca_second, ("auto", "DOP853-compiled", "Rodas4", "ROS34PW2")),
             f"De Luca bang-bang, exact, {t} s": (deluca_exact, ("auto", "DOP853-compiled", "Rodas4", "ROS34PW2")),
             f"flexible pendulum, exact, {t} s": (pendulum, ("auto", "DOP853-compiled", "Rodas4", "ROS34PW2"))}
    return cases


def interleaved(paths: dict[str, Path], repeats: int) -> dict[str, tuple[float, object]]:
    """The fastest integration wall time (s) of each scenario over ``repeats`` rounds that run every scenario
    once in turn, so that all of them see the same machine (its speed here drifts by 2× within minutes);
    a scenario whose first run takes over ``SLOW_S`` is measured by that run alone."""
    scs = {k: Scenario.from_toml(p) for k, p in paths.items()}
    best: dict[str, tuple[float, object]] = {}
    for k, sc in scs.items():
        r = sc.run(energies=False)
        best[k] = (r.wall_time, r)
    fast = [k for k in scs if best[k][0] <= SLOW_S]
    for _ in range(repeats):
        for k in fast:
            r = scs[k].run(energies=False)
            if r.wall_time < best[k][0]:
                best[k] = (r.wall_time, r)
    return best


def auto(repeats: int, quick: bool) -> list[dict]:
    rows, results = [], []
    for case, (path, methods) in auto_cases(quick).items():
        runs, res = {}, {}
        for m, (wall, r) in interleaved({m: method(path, m) for m in methods}, max(repeats, 5)).items():
            runs[m] = {"wall_s": wall, "nfev": r.nfev, "method": r.method, "success": bool(r.success)}
            res[m] = r
        best = min((m for m in methods if m != "auto" and runs[m]["success"]), key=lambda m: runs[m]["wall_s"])
        row = {"case": case, "runs": runs, "best": best, "auto_over_best": runs["auto"]["wall_s"] / runs[best]["wall_s"]}
        print(_auto_row(row), flush=True)
        rows.append(row)
        results.append(res)
    aim, full = rows[0], rows[1]
    aim["vs_full"] = {"full_method": full["best"], "aim_method": aim["best"],
                      "speedup": full["runs"][full["best"]]["wall_s"] / aim["runs"][aim["best"]]["wall_s"],
                      "tip_error": tip_error(results[0][aim["best"]], results[1][full["best"]])}
    return rows


def _auto_row(row: dict) -> str:
    cells = []
    for m, run in row["runs"].items():
        text = f"{1e3 * run['wall_s']:.1f} ms, {run['nfev']:,} ev" + ("" if run["success"] else ", failed")
        cells.append(f"{m}: {text}" + (f" ({run['method']})" if m == "auto" else ""))
    return f"| {row['case']} | " + " | ".join(cells) + f" | {row['auto_over_best']:.2f} |"


# ---------------------------------------------------------------------------------------------- 3
def startup(repeats: int) -> dict:
    return {"--help": process(["--help"], repeats), "--version": process(["--version"], repeats),
            "missing scenario": process(["simulate", str(TMP / "missing.toml")], repeats),
            "bad --out": process(["simulate", str(FREE), "--out", "/nonexistent/dir/x.nc"], repeats)}


# ---------------------------------------------------------------------------------------------- 4
def sweep(quick: bool) -> dict:
    n = 5 if quick else 40  # 1,600 cases: Dask's start-up (a few seconds) is a small part of the rate
    out = TMP / "sweep.zarr"
    args = ["sweep", str(EXAMPLES / "seed000_pulse_realtime.toml"), "--vary", f"link2.tip_mass=0.3:0.7:{n}",
            "--vary", f"link2.EI=22:30:{n}", "--metrics", "peak_tip,f1", "--out", str(out), "--workers", "2", "--quiet"]
    shutil.rmtree(out, ignore_errors=True)
    t = time.perf_counter()
    res = subprocess.run([FLEXARM, *args], capture_output=True, text=True)
    wall = time.perf_counter() - t
    if res.returncode != 0:
        raise RuntimeError(res.stderr[-2000:])
    return {"cases": n * n, "wall_s": wall, "cases_per_s": n * n / wall}


# ---------------------------------------------------------------------------------------------- 5
def gym_steps(steps: int) -> dict:
    import gymnasium as gym

    import flexarm.envs  # noqa: F401

    out = {}
    for label in ("gym.make (default wrappers)", "unwrapped"):
        env = gym.make("flexarm/FlexibleArm-v0")
        env = env.unwrapped if label == "unwrapped" else env
        env.reset(seed=0)
        acts = np.random.default_rng(0).uniform(-1, 1, (steps, env.action_space.shape[0])).astype(np.float32)
        for a in acts[:200]:
            env.step(a)
        env.reset(seed=0)
        t = time.perf_counter()
        for a in acts:
            _, _, te, tr, _ = env.step(a)
            if te or tr:
                env.reset()
        out[label] = steps / (time.perf_counter() - t)
        out[label + " wrappers"] = str(gym.make("flexarm/FlexibleArm-v0")) if label != "unwrapped" else ""
    return out


# ---------------------------------------------------------------------------------------------- 6
def precompile() -> dict:
    cache = TMP / "numba_cache"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "flexarm.precompile"], env=env, check=True, capture_output=True)
    return {"precompile_s": time.perf_counter() - t}


def tables(r: dict) -> str:
    out = []
    if "free" in r:
        f = r["free"]
        out += ["## The seed arm as published (free joints after the pulse), 20 s, rtol 1e-8", "",
                "| model | evaluations | integration (ms) | µs per evaluation | tip error / range |", "|---|---:|---:|---:|---:|",
                f"| AIM(1 of 3), {f['aim_method']} | {f['aim_nfev']:,} | {1e3 * f['aim_wall_s']:.1f} | "
                f"{f['aim_us_per_eval']:.2f} | {f['aim_tip_error']:.2e} |",
                f"| TGM(1) | {f['tgm1_nfev']:,} | {1e3 * f['tgm1_wall_s']:.1f} | {f['tgm1_us_per_eval']:.2f} | "
                f"{f['tgm1_tip_error']:.2e} |", "",
                f"`flexarm simulate examples/seed000_pulse_free.toml --quiet`: {f['cli_s']:.3f} s; over 0.01 s with the "
                f"same 2001 output rows: {f['cli_short_s']:.3f} s (medians of {f['cli_pairs']['pairs']} alternating "
                f"pairs); the difference, pair by pair: {f['cli_pairs']['cpu_difference_s']:.3f} s of process time, "
                f"{f['cli_pairs']['wall_difference_s']:.3f} s of wall time (quartiles of process time "
                + ", ".join(f"{v:.3f}" for v in f["cli_pairs"]["cpu_difference_quartiles_s"]) + "); real-time factor "
                + (f"{f['real_time_factor']:.0f}×" if f["real_time_factor"] else "not resolved (the difference is "
                   "below 5 ms, or the middle half of the pairs reaches below zero: the processes' spread is larger)")
                + f"; of the integration alone {f['integration_real_time_factor']:.0f}×. "
                f"Joint rates at 20 s: {', '.join(f'{v:.3f}' for v in f['omega_final'])} rad/s.", ""]
    if "auto" in r:
        out += ["## `auto` against the compiled methods (integration wall time; evaluations)", "",
                "| case | runs | | | auto / best |", "|---|---|---|---|---:|"]
        out += [_auto_row(row) for row in r["auto"]]
        v = r["auto"][0]["vs_full"]
        out += ["", f"AIM(2 of 10) with {v['aim_method']} against the full 10-mode model with {v['full_method']}: "
                f"{v['speedup']:.1f}× less time; tip error {v['tip_error']:.2e} of range.", ""]
    if "startup" in r:
        out += ["## Command-line start-up (process wall time, s)", "", "| command | s |", "|---|---:|"]
        out += [f"| `flexarm {k}` | {v:.3f} |" for k, v in r["startup"].items()] + [""]
    if "sweep" in r:
        s = r["sweep"]
        out += [f"Sweep (README's command, {s['cases']} cases, 2 workers, Dask start-up included): {s['wall_s']:.1f} s, "
                f"{s['cases_per_s']:.1f} cases/s.", ""]
    if "gym" in r:
        out += ["Gymnasium, one process: " + ", ".join(f"{k} {v:,.0f} steps/s" for k, v in r["gym"].items()
                                                       if not k.endswith("wrappers")) + ".", ""]
    if "precompile" in r:
        out += [f"`python -m flexarm.precompile` into an empty cache: {r['precompile']['precompile_s']:.0f} s.", ""]
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="fewer sweep cases and environment steps")
    ap.add_argument("--compile", action="store_true", help="also time the precompile into an empty cache")
    ap.add_argument("--only", default="free,auto,startup,sweep,gym", help="comma-separated parts")
    ap.add_argument("--baseline", default=None, help="(for benchmarks/run.py; these cases compare methods, not revisions)")
    args = ap.parse_args()
    parts = set(args.only.split(","))
    r: dict = {"python": sys.version.split()[0], "cpus": os.cpu_count()}
    steps = {"free": lambda: free_arm(args.repeats), "auto": lambda: auto(args.repeats, args.quick),
             "startup": lambda: startup(max(3, args.repeats)), "sweep": lambda: sweep(args.quick),
             "gym": lambda: gym_steps(5_000 if args.quick else 30_000), "precompile": precompile}
    for name in ("free", "auto", "startup", "sweep", "gym", "precompile"):
        if name in parts or (name == "precompile" and args.compile):
            r[name] = steps[name]()
            print(tables({name: r[name]}), flush=True)  # each part as soon as it is measured
    (ROOT / "out").mkdir(exist_ok=True)
    with atomic_path(ROOT / "out" / "bench_defaults.json") as tmp:
        tmp.write_text(json.dumps(r, indent=2, default=str))
    shutil.rmtree(TMP, ignore_errors=True)


if __name__ == "__main__":
    main()
