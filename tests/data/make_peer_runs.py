"""Write the Exudyn runs that tests/test_peer.py reads instead of running them each time (about a minute and a
half of finite elements on a quiet machine): ``python tests/data/make_peer_runs.py``.

- De Luca & Siciliano's bang-bang (``deluca_bang_bang``): 16 ANCF elements, steps 1.25e-4 and 6.25e-5 s,
  output every 5 ms over 3 s;
- seed 002's two flexible links (``seed002_forward``): 16 elements, steps 6.25e-5 and 3.125e-5 s, output every
  1 ms over 0.5 s.

The tests rebuild each reference from its two runs with :func:`richardson`, and check that this Exudyn still
gives the stored coarse run by running its first part again (:data:`CHECKED`).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

#: case → (output times, elements, the two steps (coarse, fine))
CASES = {
    "deluca_bang_bang": (np.round(np.arange(0.0, 3.0 + 1e-9, 0.005), 12), 16, (1.25e-4, 6.25e-5)),
    "seed002_forward": (np.round(np.arange(0.0, 0.5 + 1e-9, 0.001), 12), 16, (6.25e-5, 3.125e-5)),
}
#: case → the seconds of the coarse run the test runs again
CHECKED = {"deluca_bang_bang": 0.5, "seed002_forward": 0.1}


def path(case: str, step: float) -> Path:
    return HERE / f"{case}_h{step:g}.npz"


def main() -> None:
    from flexarm.validation.exudyn_peer import peer_from_scenario
    from test_peer import scenario

    for case, (t, n_elements, steps) in CASES.items():
        for h in steps:
            run = peer_from_scenario(scenario(case), t_eval=t, n_elements=n_elements, step=h)
            run.save(path(case, h))
            print(f"{path(case, h).name}: {run.wall_time:.1f} s of Exudyn, |w|/L up to {run.max_deflection_ratio:.4g}")


if __name__ == "__main__":
    main()
