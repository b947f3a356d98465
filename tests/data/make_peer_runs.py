"""Write the Exudyn runs that tests/test_peer.py reads instead of running them each time (about a minute of
finite elements): ``python tests/data/make_peer_runs.py``.

De Luca & Siciliano's bang-bang (``deluca_bang_bang``), 16 ANCF elements, steps 1.25e-4 and 6.25e-5 s, output
every 5 ms over 3 s. The test rebuilds the reference from the two runs with :func:`richardson`, and checks that
this Exudyn still gives the stored coarse run by running its first 0.5 s again.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

#: (file, step) of each stored run
RUNS = {"deluca_bang_bang_h1.25e-4.npz": 1.25e-4, "deluca_bang_bang_h6.25e-5.npz": 6.25e-5}
T_EVAL = np.round(np.arange(0.0, 3.0 + 1e-9, 0.005), 12)
N_ELEMENTS = 16


def main() -> None:
    from flexarm.validation.exudyn_peer import peer_from_scenario
    from test_peer import scenario

    sc = scenario("deluca_bang_bang")
    for name, h in RUNS.items():
        run = peer_from_scenario(sc, t_eval=T_EVAL, n_elements=N_ELEMENTS, step=h)
        run.save(HERE / name)
        print(f"{name}: {run.wall_time:.1f} s of Exudyn, |w|/L up to {run.max_deflection_ratio:.4f}")


if __name__ == "__main__":
    main()
