"""Identification against logs of an independent code: the table "Recovery from logs of an independent code" of
docs/measurements.md.

    python benchmarks/ident_peer.py [--encoders crossings,samples]

The logs come from the Exudyn ANCF peer (``flexarm.validation``, 32 elements) at known parameters, EI = 26.837 N m²
(1.03 × Table 1), tip mass 0.55 kg, Kelvin–Voigt 3e-4 s, and every fit starts from the scenario's values (26.055,
0.5, 2e-4) and fits the three:

1. ``seed000_pulse_short`` at 1 kHz, 1.5 s, flexarm at 6 modes: two 4096-count encoders (each zeroed at t = 0, its
   grid at phase 0) and a tip-deflection sensor with 10 µm of white noise (``tests/test_measurements.py``'s log);
2. the same over 3 s, flexarm at 3 modes, with 10 µm and with 2 µm of tip noise;
3. the rig (``examples/seed000_rig.toml``, 1.5 s, flexarm at 6 modes): encoders at random grid phases, three strain
   gauges with 0.2 µε (``tests/test_identify_peer.py``'s log, from the stored Exudyn runs).

Each log is fitted with each of ``--encoders`` (how quantized encoders enter the fit). Prints a Markdown table.
Needs Exudyn (``pip install flexarm[peer]``); several minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "tests"))


def logs(tmp: Path):
    """(label, scenario, log path) of each case."""
    from test_identify_peer import peer_rig_log
    from test_measurements import TRUTH, _scenario, _write_log

    from flexarm.measurements import parse_parameters, scenario_with
    from flexarm.scenario import Scenario
    from flexarm.validation.exudyn_peer import peer_from_scenario

    h = 2 * np.pi / 4096
    out = []
    for t_end, modes, noises in ((1.5, 6, (1e-5,)), (3.0, 3, (1e-5, 2e-6))):
        path = _scenario(tmp, modes=modes, name=f"short_{t_end:g}_{modes}")
        path.write_text(path.read_text().replace("t_end = 1.5", f"t_end = {t_end}"))
        sc = Scenario.from_toml(path)
        truth = scenario_with(sc, parse_parameters(list(TRUTH), sc.arm), list(TRUTH.values()))
        peer = peer_from_scenario(truth, t_eval=sc.simulation.t_eval(), n_elements=32, step=1.25e-4)
        for sigma in noises:
            rng = np.random.default_rng(7)
            cols = {"enc1": np.round(peer.theta[0] / h) * h, "enc2": np.round(peer.theta[1] / h) * h,
                    "tip": peer.tip(2) + rng.normal(0.0, sigma, peer.t.size)}
            log = _write_log(tmp / f"peer_{t_end:g}_{modes}_{sigma:g}.csv", peer.t, cols)
            out.append((f"{t_end:g} s, σ_tip = {sigma * 1e6:g} µm, {modes} modes", sc, log))

    class Factory:
        def mktemp(self, name):
            return Path(tempfile.mkdtemp(dir=tmp))

    sc, log = peer_rig_log.__wrapped__(Factory())
    out.append(("rig, 1.5 s, 2 encoders + 3 gauges, 6 modes", sc, log))
    return out, TRUTH


def main() -> None:
    from flexarm.measurements import identify, read_log

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--encoders", default="crossings,samples")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        cases, truth = logs(Path(tmp))
        print("| log, flexarm model | encoders | parameter | truth | fitted | error | 95 % interval | "
              "contains the truth |")
        print("|---|---|---|---:|---:|---:|---|---|")
        for label, sc, path in cases:
            for enc in args.encoders.split(","):
                start = time.perf_counter()
                res = identify(sc, read_log(path), list(truth), encoders=enc)
                wall = time.perf_counter() - start
                for i, (p, v, (lo, hi)) in enumerate(zip(res.parameters, res.values, res.ci95)):
                    t = truth[p.name]
                    print(f"| {label if i == 0 else ''} | {enc if i == 0 else ''} | {p.name} | {t:.6g} | {v:.6g} | "
                          f"{100 * (v / t - 1):+.3f} % | [{lo:.6g}, {hi:.6g}] | {'yes' if lo <= t <= hi else 'no'} |")
                gof = res.goodness_of_fit
                print(f"|  |  | ({res.evaluations} simulations, {wall:.0f} s; χ²/dof "
                      + ", ".join(f"{n} {e['chi2_per_dof']:.2f}" for n, e in gof["sensors"].items())
                      + f"; correlation of EI and the tip mass {res.correlation[0, 1]:+.3f}) | | | | | | |",
                      flush=True)


if __name__ == "__main__":
    main()
