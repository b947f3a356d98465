"""Write the Exudyn runs that the tests read instead of running them each time (about two minutes of finite
elements on a quiet machine): ``python tests/data/make_peer_runs.py [CASE ...]`` (default: every case).

- De Luca & Siciliano's bang-bang (``deluca_bang_bang``, tests/test_peer.py): 16 ANCF elements, steps 1.25e-4
  and 6.25e-5 s, output every 5 ms over 3 s;
- seed 002's two flexible links (``seed002_forward``, tests/test_peer.py): 16 elements, steps 6.25e-5 and
  3.125e-5 s, output every 1 ms over 0.5 s;
- the rig of examples/seed000_rig.toml at known parameters (``seed000_rig_truth``, tests/test_identify_peer.py):
  32 elements, steps 1.25e-4 and 6.25e-5 s, the curvature at its three gauges, output every 1 ms over 1.5 s.

The tests rebuild each reference from its runs (:func:`richardson` where there are two), and check that this
Exudyn still gives the stored coarse run by running its first part again (:data:`CHECKED`, :func:`stored`).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

#: every 1 ms over 1.5 s, as the scenarios' own output times (SimulationSettings.t_eval)
_MS = (0.0 + 0.001 * np.arange(1501)).clip(max=1.5)
#: case → (output times, elements, the steps (coarse first))
CASES = {
    "deluca_bang_bang": (np.round(np.arange(0.0, 3.0 + 1e-9, 0.005), 12), 16, (1.25e-4, 6.25e-5)),
    "seed002_forward": (np.round(np.arange(0.0, 0.5 + 1e-9, 0.001), 12), 16, (6.25e-5, 3.125e-5)),
    "seed000_rig_truth": (_MS, 32, (1.25e-4, 6.25e-5)),
}
#: case → the seconds of the coarse run the test runs again
CHECKED = {"deluca_bang_bang": 0.5, "seed002_forward": 0.1, "seed000_rig_truth": 0.1}


def path(case: str, step: float) -> Path:
    return HERE / f"{case}_h{step:g}.npz"


def case_scenario(case: str):
    """(scenario, curvature_at) of the peer runs of ``case``."""
    if case in ("deluca_bang_bang", "seed002_forward"):
        from test_peer import scenario

        return scenario(case), None
    if case == "seed000_rig_truth":
        from test_identify_peer import rig_truth

        return rig_truth()
    raise ValueError(f"case = {case!r} is not allowed; expected one of {', '.join(CASES)}")


def stored(case: str) -> list:
    """The stored runs of ``case`` (coarse first), after this Exudyn has given the first :data:`CHECKED` seconds
    of the coarse run again, to 1e-9 of each signal's range."""
    from flexarm.validation.exudyn_peer import PeerResult, peer_from_scenario

    t, n_elements, steps = CASES[case]
    runs = [PeerResult.load(path(case, h)) for h in steps]
    for run, h in zip(runs, steps):
        assert run.settings["step"] == h and run.settings["n_elements"] == n_elements and run.success
        np.testing.assert_array_equal(run.t, t)
    sc, curvature_at = case_scenario(case)
    head = t[t <= CHECKED[case] + 1e-12]
    again = peer_from_scenario(sc, t_eval=head, n_elements=n_elements, step=steps[0], curvature_at=curvature_at)
    assert again.settings["t_end"] == head[-1]  # (a run ends at its last output time)
    pairs = [(runs[0].theta, again.theta), (runs[0].tip_deflection, again.tip_deflection)]
    pairs += [([runs[0].curvature[k]], [again.curvature[k]]) for k in again.curvature]
    for stored_rows, live_rows in pairs:
        for a, b in zip(stored_rows, live_rows):
            assert np.max(np.abs(a[: head.size] - b)) <= 1e-9 * np.ptp(a), (np.max(np.abs(a[: head.size] - b)),
                                                                            np.ptp(a))
    return runs


def main(cases) -> None:
    from flexarm.validation.exudyn_peer import peer_from_scenario

    for case in cases:
        t, n_elements, steps = CASES[case]
        sc, curvature_at = case_scenario(case)
        for h in steps:
            run = peer_from_scenario(sc, t_eval=t, n_elements=n_elements, step=h, curvature_at=curvature_at)
            run.save(path(case, h))
            print(f"{path(case, h).name}: {run.wall_time:.1f} s of Exudyn, |w|/L up to {run.max_deflection_ratio:.4g}")


if __name__ == "__main__":
    main(sys.argv[1:] or list(CASES))
