"""flexarm benchmarks: `make bench` (or `python benchmarks/run.py [--repeats R] [--baseline REV] [--quick]`).

Every ratio is measured side by side in one run on this machine (medians of the repeats); what is
timed is the default path — ``simulate()`` and ``flexarm simulate`` with no method given ("auto").
Compilation (numba, cached on disk) happens before the timing. Prints Markdown tables and writes
``out/bench.json``.

1. cost of one evaluation inside the compiled loop (integration wall / evaluations) for TGM(1),
   TGM(3), AIM(1 of 3), TGM(10), AIM(2 of 10) of the seed arm; with ``--baseline REV`` the same
   measured on flexarm at git revision REV (its own compiled loop, a subprocess) side by side;
2. P1: the seed experiment as a real-time benchmark (examples/seed000_pulse_realtime.toml: 5 s pulse,
   15 s free decay, Kelvin–Voigt 1e-3 s), AIM(1 of 3) and TGM(1), rtol 1e-8, through ``simulate()``
   and through ``flexarm simulate`` (process time minus a ``flexarm modes`` process), tip error against
   a TGM(10) reference at rtol 1e-10;
3. P2: AIM(2 of 10) against TGM(10) over 2 s at rtol 1e-6, damped and undamped, every flexarm method,
   errors against the TGM(10) reference;
4. the full 10-mode model over 2 s through ``flexarm simulate`` (auto);
5. scaling: one evaluation and time per simulated second against links × modes (chains of 1–10
   links, 1/3/5 modes), with the fitted exponent.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from flexarm import AIM, TGM, Arm, FlexibleLink, Model, RigidLink, Scenario, simulate  # noqa: E402
from flexarm.equations import dynamics as dy  # noqa: E402
from flexarm.io import atomic_path  # noqa: E402

REALTIME = ROOT / "examples" / "seed000_pulse_realtime.toml"
OUT = ROOT / "out"


def median_time(fn, repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def scenario() -> Scenario:
    return Scenario.from_toml(REALTIME)


def seed_models(sc: Scenario, kelvin_voigt: float | None = None) -> dict[str, object]:
    arm = sc.arm
    if kelvin_voigt is not None:
        arm = arm.replace(links=(arm.links[0], dataclasses.replace(arm.links[1], kelvin_voigt=kelvin_voigt)))
    full3, full10 = Model(arm.with_modes(3)), Model(arm.with_modes(10))
    return {"TGM(1)": TGM(1).reduce(full3), "TGM(3)": full3, "AIM(1 of 3)": AIM(1).reduce(full3),
            "TGM(10)": full10, "AIM(2 of 10)": AIM(2).reduce(full10), "TGM(2)": TGM(2).reduce(full10)}


def run(model, sc: Scenario, t_end: float, method: str = "auto", rtol: float = 1e-8, atol: float | None = None,
        t_eval=None):
    law = sc.torque_law()
    y0 = model.restrict(sc.initial_state(model.full))
    te = np.round(np.arange(0.0, t_end + 1e-9, 0.01), 12) if t_eval is None else t_eval
    return simulate(model, (0.0, t_end), law, y0=y0, method=method, rtol=rtol,
                    atol=rtol * 1e-2 if atol is None else atol, t_eval=te)


def tip_errors(res, ref) -> tuple[float, float]:
    w, w_ref = res.tip_deflection(2), ref.tip_deflection(2)
    k = min(w.size, w_ref.size)
    rng = np.ptp(w_ref)
    d = w[:k] - w_ref[:k]
    return float(np.abs(d).max() / rng), float(np.sqrt(np.mean(d**2)) / rng)


# ---------------------------------------------------------------------------------------------- 1
def per_evaluation(sc: Scenario, repeats: int) -> list[dict]:
    rows = []
    for name, model in seed_models(sc).items():
        if name == "TGM(2)":
            continue
        stiff = name == "TGM(10)"
        method = "RK45-compiled" if stiff else "DOP853-compiled"
        t_end = 0.2 if stiff else 20.0
        run(model, sc, 0.01, method)  # compile
        wall, res = median_time(lambda: run(model, sc, t_end, method), repeats)
        rows.append({"model": name, "method": method, "t_end": t_end, "nfev": res.nfev,
                     "us_per_eval": 1e6 * res.wall_time / res.nfev, "wall_s": res.wall_time})
    return rows


BASELINE_SCRIPT = r"""
import json, sys, time, numpy as np
from flexarm import AIM, TGM, Model, Scenario
sc = Scenario.from_toml(sys.argv[1])
arm = sc.arm
full3, full10 = Model(arm.with_modes(3)), Model(arm.with_modes(10))
models = {"TGM(1)": TGM(1).reduce(full3), "TGM(3)": full3, "AIM(1 of 3)": AIM(1).reduce(full3),
          "TGM(10)": full10, "AIM(2 of 10)": AIM(2).reduce(full10)}
try:  # a revision with the compiled methods behind simulate(): the same runs as per_evaluation()
    from flexarm.simulation.compiled import simulate_compiled
except ImportError:
    simulate_compiled = None
    from flexarm import simulate
    law = sc.torque_law()
else:  # the earliest compiled loop, which took tables: the 0.412 N m step of the scenario as one
    from flexarm import TabulatedTorque
    law = TabulatedTorque([0.0, 5.0, 5.0 + 1e-9, 20.0], [[0.412, 0.412], [0.412, 0.412], [0, 0], [0, 0]])
out = []
for name, m in models.items():
    t_end = 0.2 if name == "TGM(10)" else float(sys.argv[2])
    method = "RK45-compiled" if name == "TGM(10)" else "DOP853-compiled"
    y0 = m.restrict(sc.initial_state(m.full)) if m is not m.full else sc.initial_state(m)
    te = np.round(np.arange(0, t_end + 1e-9, 0.01), 12)
    if simulate_compiled is None:
        go = lambda t1, te: simulate(m, (0, t1), law, y0=y0, method=method, rtol=1e-8, atol=1e-10, t_eval=te)
    else:
        go = lambda t1, te: simulate_compiled(m, (0, t1), law, y0=y0, rtol=1e-8, atol=1e-10, t_eval=te)
    go(0.01, None)
    walls = []
    for _ in range(int(sys.argv[3])):
        r = go(t_end, te)
        walls.append(r.wall_time)
    w = sorted(walls)[len(walls) // 2]
    out.append({"model": name, "t_end": t_end, "nfev": r.nfev, "us_per_eval": 1e6 * w / r.nfev, "wall_s": w})
print("JSON" + json.dumps(out))
"""


def baseline(rev: str, repeats: int, t_end: float) -> list[dict]:
    """Per-evaluation costs of flexarm at git revision ``rev`` (its compiled RK45 loop), in a subprocess."""
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "src/flexarm"], check=True,
                                 capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        env = dict(os.environ, PYTHONPATH=str(Path(tmp) / "src"))
        scenario_file = Path(tmp) / "scenario.toml"  # that revision knows no method "auto"
        scenario_file.write_text(REALTIME.read_text().replace('method = "auto"', 'method = "RK45"'))
        out = subprocess.run([sys.executable, "-c", BASELINE_SCRIPT, str(scenario_file), str(t_end), str(repeats)],
                             env=env, capture_output=True, text=True, timeout=3600)
        if out.returncode != 0:
            raise RuntimeError(f"baseline {rev} failed: {out.stderr[-2000:]}")
        line = [ln for ln in out.stdout.splitlines() if ln.startswith("JSON")][-1]
        return json.loads(line[4:])


# ---------------------------------------------------------------------------------------------- 2
def cli_seconds(args: list[str], repeats: int) -> float:
    def once():
        t = time.perf_counter()
        subprocess.run([str(Path(sys.executable).parent / "flexarm"), *args], check=True, capture_output=True)
        return time.perf_counter() - t
    once()
    return statistics.median(once() for _ in range(repeats))


def p1(sc: Scenario, repeats: int) -> dict:
    models = seed_models(sc)
    ref = run(models["TGM(10)"], sc, 20.0, "auto", rtol=1e-10, atol=1e-13)
    rows = []
    for name in ("AIM(1 of 3)", "TGM(1)"):
        m = models[name]
        run(m, sc, 0.01)
        runs = [run(m, sc, 20.0) for _ in range(repeats)]
        walls = sorted(r.wall_time for r in runs)
        res = runs[0]
        e_max, e_rms = tip_errors(res, ref)
        rows.append({"model": name, "method": res.method, "nfev": res.nfev, "integration_s": walls[len(walls) // 2],
                     "real_time_factor": 20.0 / walls[len(walls) // 2], "tip_err_max": e_max, "tip_err_rms": e_rms})
    # through the command line: process time minus a `flexarm modes` process of the same file
    t_sim = cli_seconds(["simulate", str(REALTIME), "--quiet"], repeats)
    t_modes = cli_seconds(["modes", str(REALTIME)], repeats)
    return {"reference": {"model": "TGM(10)", "method": ref.method, "rtol": 1e-10, "wall_s": ref.wall_time},
            "rows": rows, "cli_simulate_s": t_sim, "cli_modes_s": t_modes, "cli_net_s": t_sim - t_modes}


# ---------------------------------------------------------------------------------------------- 3
def p2(sc: Scenario, repeats: int) -> list[dict]:
    """Explicit runs of TGM(10) are bound by stability (a constant step): they cover the first 0.2 s and
    their wall time and evaluations are scaled ×10 (marked)."""
    out = []
    for label, kv in (("Kelvin–Voigt 1e-3 s", None), ("undamped link (joint friction only)", 0.0)):
        models = seed_models(sc, kv)
        ref = run(models["TGM(10)"], sc, 2.0, "DOP853-compiled" if kv == 0.0 else "auto", rtol=1e-10, atol=1e-13)
        cases = [("AIM(2 of 10)", m) for m in ("auto", "RK45-compiled", "DOP853-compiled")]
        cases += [("TGM(10)", m) for m in ("auto", "Rodas4", "Radau", "RK45-compiled", "DOP853-compiled")]
        cases += [("TGM(2)", "auto")]
        for name, method in cases:
            m = models[name]
            short = name == "TGM(10)" and method.endswith("-compiled") and kv is None
            t_end = 0.2 if short else 2.0
            run(m, sc, 0.002, method, rtol=1e-6)
            n_rep = 1 if (method == "Radau" or short) else repeats
            wall, res = median_time(lambda: run(m, sc, t_end, method, rtol=1e-6), n_rep)
            e_max, e_rms = tip_errors(res, ref) if res.success else (np.nan, np.nan)
            scale = 2.0 / t_end
            out.append({"arm": label, "model": name, "method": method, "ran": res.method,
                        "nfev": int(res.nfev * scale), "wall_s": res.wall_time * scale, "scaled": short,
                        "tip_err_max": e_max, "tip_err_rms": e_rms})
    return out


# ---------------------------------------------------------------------------------------------- 4
def full10_cli(repeats: int) -> dict:
    text = REALTIME.read_text().replace("t_end = 20.0", "t_end = 2.0").replace("modes = 3", "modes = 10")
    text = text.split("[reduction]")[0] + "[[gauges]]" + text.split("[[gauges]]")[1]
    path = OUT / "bench_full10.toml"
    path.write_text(text)
    t_sim = cli_seconds(["simulate", str(path), "--quiet"], repeats)
    t_modes = cli_seconds(["modes", str(path)], repeats)
    sc = Scenario.from_toml(path)
    m = sc.model()
    res = sc.run()
    return {"cli_simulate_s": t_sim, "cli_modes_s": t_modes, "cli_net_s": t_sim - t_modes, "method": res.method,
            "nfev": res.nfev, "njev": res.njev, "integration_s": res.wall_time, "n_state": m.n_state}


# ---------------------------------------------------------------------------------------------- 5
def chain(n_links: int, modes: int) -> Arm:
    links = []
    for i in range(n_links):
        if i % 2 == 1 or n_links == 1:
            links.append(FlexibleLink(length=0.4, mass_per_length=0.5, EI=30.0, modes=modes, hub_inertia=1e-3,
                                      tip_mass=0.2 if i < n_links - 1 else 0.1, tip_inertia=1e-4,
                                      kelvin_voigt=1e-3, joint_damping=0.05))
        else:
            links.append(RigidLink(length=0.3, mass=0.4, com=0.15, inertia=0.012, hub_inertia=1e-3, tip_mass=0.2,
                                   joint_damping=0.05))
    return Arm(links=tuple(links))


def scaling(repeats: int, quick: bool) -> list[dict]:
    from numba import njit

    @njit(cache=False)
    def loop(y, tau, out, form, ws, n):
        for _ in range(n):
            dy.dynamics(y, tau, out, form, ws)

    rows = []
    links = (1, 2, 4, 6, 8, 10) if not quick else (1, 2, 4)
    for L in links:
        for N in (1, 3, 5):
            arm = chain(L, N)
            m = Model(arm)
            rng = np.random.default_rng(0)
            y = np.concatenate([rng.normal(size=m.n_q) * 0.01, rng.normal(size=m.n_q) * 0.1])
            tau = np.full(m.n_joints, 0.05)
            out = np.zeros(m.n_state)
            ws = dy.scratch(m.form)
            loop(y, tau, out, m.form, ws, 10)
            n = max(200, int(2e5 / m.n_q**2))
            wall, _ = median_time(lambda: loop(y, tau, out, m.form, ws, n), repeats)
            t_end = 0.2
            simulate(m, (0, 0.001), tau)
            sim_wall, res = median_time(lambda: simulate(m, (0, t_end), tau), 1)
            n_flex = sum(1 for ln in arm.links if isinstance(ln, FlexibleLink))
            rows.append({"links": L, "modes": N, "n_q": m.n_q, "links_x_modes": L * max(N, 1),
                         "flexible_links": n_flex, "us_per_eval": 1e6 * wall / n, "method": res.method,
                         "s_per_sim_s": res.wall_time / t_end, "nfev": res.nfev})
    return rows


def fit_exponent(rows: list[dict], key: str) -> float:
    x = np.log([r["links_x_modes"] for r in rows if r["links_x_modes"] > 1])
    y = np.log([r[key] for r in rows if r["links_x_modes"] > 1])
    return float(np.polyfit(x, y, 1)[0])


# ---------------------------------------------------------------------------------------------- output
def tables(res: dict) -> str:
    out = []
    pe = res["per_evaluation"]
    base = {r["model"]: r for r in res.get("baseline") or []}
    out.append("### 1. One evaluation inside the compiled loop (integration wall / evaluations, µs)\n")
    head = "| model | method | evaluations | after (µs) |"
    if base:
        head += f" before, {res['baseline_rev']} (µs) | speed-up |"
    out.append(head)
    out.append("|---|---|---:|---:|" + ("---:|---:|" if base else ""))
    for r in pe:
        line = f"| {r['model']} | {r['method']} | {r['nfev']:,} | {r['us_per_eval']:.3f} |"
        if base:
            b = base[r["model"]]
            line += f" {b['us_per_eval']:.2f} | {b['us_per_eval'] / r['us_per_eval']:.1f}× |"
        out.append(line)
    p = res["p1"]
    out.append("\n### 2. P1: seed experiment, 20 s, rtol 1e-8 (integration wall, median)\n")
    out.append(f"Reference TGM(10), {p['reference']['method']}, rtol 1e-10 ({p['reference']['wall_s']:.1f} s).\n")
    out.append("| model | method (auto) | evaluations | integration (ms) | real-time factor | tip max err / range | tip RMS err / range |")
    out.append("|---|---|---:|---:|---:|---:|---:|")
    for r in p["rows"]:
        out.append(f"| {r['model']} | {r['method']} | {r['nfev']:,} | {1e3 * r['integration_s']:.2f} | "
                   f"{r['real_time_factor']:.0f}× | {r['tip_err_max']:.2e} | {r['tip_err_rms']:.2e} |")
    out.append(f"\n`flexarm simulate examples/seed000_pulse_realtime.toml --quiet`: {p['cli_simulate_s']:.2f} s; "
               f"`flexarm modes` of the same file: {p['cli_modes_s']:.2f} s; difference "
               f"{1e3 * p['cli_net_s']:.0f} ms (20 s simulated: {20.0 / max(p['cli_net_s'], 1e-9):.0f}× real time).")
    out.append("\n### 3. P2: AIM(2 of 10) vs TGM(10), 2 s, rtol 1e-6 (errors against TGM(10) at rtol 1e-10)\n")
    out.append("| arm | model | method | ran | evaluations | wall (ms) | tip max err / range | tip RMS err / range |")
    out.append("|---|---|---|---|---:|---:|---:|---:|")
    for r in res["p2"]:
        mark = " (first 0.2 s ×10)" if r.get("scaled") else ""
        out.append(f"| {r['arm']} | {r['model']} | {r['method']}{mark} | {r['ran']} | {r['nfev']:,} | {1e3 * r['wall_s']:.1f} | "
                   f"{r['tip_err_max']:.2e} | {r['tip_err_rms']:.2e} |")
    f = res["full10"]
    out.append(f"\n### 4. Full 10-mode model, 2 s, `flexarm simulate` (auto = {f['method']})\n")
    out.append(f"process {f['cli_simulate_s']:.2f} s − `flexarm modes` {f['cli_modes_s']:.2f} s = "
               f"**{f['cli_net_s']:.2f} s**; integration {f['integration_s']:.3f} s, {f['nfev']:,} evaluations, "
               f"{f['njev']:,} Jacobians.")
    sc = res["scaling"]
    out.append("\n### 5. Scaling with links × modes (chains, every other link flexible)\n")
    out.append("| links | modes | n_q | one evaluation (µs) | method (auto) | s per simulated s |")
    out.append("|---:|---:|---:|---:|---|---:|")
    for r in sc:
        out.append(f"| {r['links']} | {r['modes']} | {r['n_q']} | {r['us_per_eval']:.2f} | {r['method']} | "
                   f"{r['s_per_sim_s']:.3g} |")
    out.append(f"\nFitted exponents against links × modes: one evaluation {res['exp_eval']:.2f}, time per "
               f"simulated second {res['exp_sim']:.2f} (target ≤ 2).")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--baseline", default=None, help="git revision to measure side by side (table 1)")
    ap.add_argument("--quick", action="store_true", help="fewer scaling cases")
    ap.add_argument("--from-json", type=Path, default=None, help="re-print a saved run")
    ap.add_argument("--reuse", type=Path, default=None, help="keep the sections already in this saved run")
    args = ap.parse_args()
    if args.from_json:
        print(tables(json.loads(args.from_json.read_text())))
        return
    OUT.mkdir(exist_ok=True)
    sc = scenario()
    res: dict = json.loads(args.reuse.read_text()) if args.reuse else {}
    res["repeats"] = args.repeats
    t = time.perf_counter()

    def section(key, fn):
        if key not in res:
            res[key] = fn()
            with atomic_path(OUT / "bench.json") as tmp:  # what is measured is kept, section by section
                Path(tmp).write_text(json.dumps(res, indent=1))

    section("per_evaluation", lambda: per_evaluation(sc, args.repeats))
    if args.baseline:
        res["baseline_rev"] = args.baseline
        section("baseline", lambda: baseline(args.baseline, args.repeats, 20.0))
    section("p1", lambda: p1(sc, args.repeats))
    section("p2", lambda: p2(sc, args.repeats))
    section("full10", lambda: full10_cli(args.repeats))
    section("scaling", lambda: scaling(args.repeats, args.quick))
    res["exp_eval"] = fit_exponent(res["scaling"], "us_per_eval")
    res["exp_sim"] = fit_exponent(res["scaling"], "s_per_sim_s")
    res["total_s"] = time.perf_counter() - t
    with atomic_path(OUT / "bench.json") as tmp:
        Path(tmp).write_text(json.dumps(res, indent=1))
    print(tables(res))
    print(f"\n(benchmarks took {res['total_s']:.0f} s; saved out/bench.json)")


if __name__ == "__main__":
    main()
