"""Coverage of the identification's 95 % intervals, on logs made by flexarm at known parameters.

    python benchmarks/ident_coverage.py [--logs 200] [--encoders samples|crossings] [--other 40] [--workers 2]
                                        [--t-end 1.5]

Each log is ``examples/seed000_rig.toml`` (the seed arm's 0.5 s pulse, 1.5 s at 1 kHz, 3 modes) run at the
truth EI = 26.837 N m² (1.03 × Table 1), payload 0.55 kg, Kelvin–Voigt 3e-4 s, logged by two 4096-count
encoders, each zeroed at t = 0 with its count grid at a random phase, and three strain gauges with white
noise of 0.2 µε (:func:`flexarm.measurements.synthetic.synthetic_log`, one seed per log). Each fit starts
from the scenario's values (26.055, 0.5, 2e-4) and fits the three.

For every parameter it counts the logs whose 95 % interval holds the truth (with the Wilson 95 % interval of
that fraction: 200 logs tell a coverage to about ±3 %), with the encoders fitted as ``--encoders`` says (sample
by sample against the model's unquantized angle, the default, or at their crossings, the instants their counts
change) and, on the first ``--other`` logs, also the other way. It also gives the spread of the estimates
against the mean reported standard error, and the fits' time.

Prints a Markdown table and writes ``out/bench_ident_coverage.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from flexarm.io import atomic_path  # noqa: E402

RIG = ROOT / "examples" / "seed000_rig.toml"
TRUTH = {"link2.EI": 26.055 * 1.03, "link2.tip_mass": 0.55, "link2.kelvin_voigt": 3e-4}
GAUGE_NOISE = 0.2e-6  # strain


def rig(t_end: float):
    """The rig's scenario, over ``t_end`` seconds, and the same at the truth."""
    import dataclasses

    from flexarm.measurements import parse_parameters, scenario_with
    from flexarm.scenario import Scenario

    sc = Scenario.from_toml(RIG)
    sc = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, t_end=t_end))
    return sc, scenario_with(sc, parse_parameters(list(TRUTH), sc.arm), list(TRUTH.values()))


def one(seed: int, t_end: float, encoders: str, other: str | None) -> dict:
    """Fit the log of ``seed``: per parameter the value, its standard error and whether each interval holds the
    truth."""
    from flexarm.measurements import identify
    from flexarm.measurements.synthetic import synthetic_log

    sc, truth = rig(t_end)
    log = synthetic_log(truth, noise={"strain": GAUGE_NOISE}, rng=seed)
    start = time.perf_counter()
    res = identify(sc, log, list(TRUTH), encoders=encoders)
    out = {"seed": seed, "success": res.success, "time_s": time.perf_counter() - start,
           "evaluations": res.evaluations, "warnings": res.warnings,
           "chi2_per_dof": res.goodness_of_fit.get("chi2_per_dof")}
    for p, v, s, (lo, hi) in zip(res.parameters, res.values, res.stderr, res.ci95):
        out[p.name] = {"value": float(v), "stderr": float(s), "holds": bool(lo <= TRUTH[p.name] <= hi)}
    if other:
        w = identify(sc, log, list(TRUTH), encoders=other)
        for p, v, s, (lo, hi) in zip(w.parameters, w.values, w.stderr, w.ci95):
            out[p.name]["other"] = {"value": float(v), "stderr": float(s), "holds": bool(lo <= TRUTH[p.name] <= hi)}
    return out


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a binomial fraction k/n."""
    p = k / n
    mid = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return mid - half, mid + half


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=int, default=200)
    ap.add_argument("--encoders", default="samples", choices=("samples", "crossings"))
    ap.add_argument("--other", type=int, default=40, help="logs also fitted with the encoders the other way")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--t-end", type=float, default=1.5)
    args = ap.parse_args(argv)
    start = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(args.workers) as pool:
        other = "crossings" if args.encoders == "samples" else "samples"
        jobs = [pool.submit(one, seed, args.t_end, args.encoders, other if seed < args.other else None)
                for seed in range(args.logs)]
        for k, job in enumerate(jobs):
            rows.append(job.result())
            print(f"log {k + 1} of {args.logs}: {rows[-1]['time_s']:.1f} s", file=sys.stderr, flush=True)
    wall = time.perf_counter() - start
    table = {}
    for name, truth in TRUTH.items():
        vals = np.array([r[name]["value"] for r in rows])
        se = np.array([r[name]["stderr"] for r in rows])
        holds = [r[name]["holds"] for r in rows]
        both = [r for r in rows if "other" in r[name]]
        smp = {"logs": len(both), "encoders": other}
        if len(both) > 1:
            sv = np.array([r[name]["other"]["value"] for r in both])
            smp.update(spread=float(sv.std(ddof=1)),
                       mean_stderr=float(np.mean([r[name]["other"]["stderr"] for r in both])),
                       coverage=float(np.mean([r[name]["other"]["holds"] for r in both])),
                       this_spread=float(np.std([r[name]["value"] for r in both], ddof=1)))
        table[name] = {"truth": truth, "mean": float(vals.mean()), "spread": float(vals.std(ddof=1)),
                       "mean_stderr": float(se.mean()), "coverage": float(np.mean(holds)), "logs": len(holds),
                       "coverage_wilson95": wilson(int(np.sum(holds)), len(holds)), "other": smp,
                       "bias_in_stderr": float((vals.mean() - truth) / se.mean())}
    print(f"\n### 95 % intervals on {args.logs} flexarm logs ({args.t_end:g} s at 1 kHz, 4096-count encoders at "
          f"random phases fitted by {args.encoders}, 0.2 µε gauges); {wall:.0f} s on {args.workers} workers\n")
    print("| parameter | truth | spread of the estimates | mean stderr | holds the truth (Wilson 95 %) | "
          f"by {other}: spread, mean stderr, holds the truth (the same logs' spread by {args.encoders}) |")
    print("|---|---:|---:|---:|---:|---|")
    for name, r in table.items():
        s = r["other"]
        sm = (f"{s['spread']:.4g}, {s['mean_stderr']:.4g}, {100 * s['coverage']:.0f} % of {s['logs']} "
              f"({s['this_spread']:.4g})" if "spread" in s else "-")
        print(f"| {name} | {r['truth']:.6g} | {r['spread']:.4g} | {r['mean_stderr']:.4g} | "
              f"{100 * r['coverage']:.1f} % of {r['logs']} ({100 * r['coverage_wilson95'][0]:.0f}–"
              f"{100 * r['coverage_wilson95'][1]:.0f} %) | {sm} |")
    times = [r["time_s"] for r in rows]
    print(f"\nfits: median {np.median(times):.1f} s, {int(np.median([r['evaluations'] for r in rows]))} simulations; "
          f"{sum(r['success'] for r in rows)} of {len(rows)} converged")
    out = {"logs": args.logs, "t_end": args.t_end, "wall_s": wall, "table": table, "rows": rows}
    path = ROOT / "out" / "bench_ident_coverage.json"
    path.parent.mkdir(exist_ok=True)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
