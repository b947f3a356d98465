"""Compile flexarm's numba kernels into the on-disk cache: ``python -m flexarm.precompile``.

Run once after installing (``make install`` does): it integrates a tiny arm through every compiled
path — the one integration loop (explicit pairs, Rodas4 and its complex-step Jacobian, the switch of
``auto``), the AIM manifold, the output reconstruction, the geometry and energy series — so that the
first real run does not pay the compilation; loading the cache afterwards takes well under a second.
"""

from __future__ import annotations

import time

import numpy as np

from .description import Arm, FlexibleLink, RigidLink
from .equations.model import Model
from .inputs.torques import ExpressionTorque
from .reduction import AIM
from .simulation.simulate import simulate


def precompile() -> float:
    """Run every compiled path once on a two-link arm; returns the seconds it took."""
    start = time.perf_counter()
    arm = Arm(links=(RigidLink(length=0.3, mass=0.5, com=0.15, inertia=0.02, tip_mass=0.2),
                     FlexibleLink(length=0.3, mass_per_length=0.5, EI=20.0, modes=3, tip_mass=0.1,
                                  kelvin_voigt=1e-3)))
    model = Model(arm)
    law = ExpressionTorque(["0.1*step(0.005 - t)", "0.05"])
    t = np.linspace(0.0, 0.01, 3)
    for m, method in ((model, "auto"), (AIM(1).reduce(model), "auto")):
        simulate(m, (0.0, 0.01), law, method=method, t_eval=t)
    model.mass_matrix(np.zeros(model.n_q))
    from .analysis import linearize

    linearize(model, [0.0, 0.0])  # the complex-step kernel of the linearization and the output map
    return time.perf_counter() - start


if __name__ == "__main__":
    print(f"flexarm: compiled kernels cached in {precompile():.1f} s")
