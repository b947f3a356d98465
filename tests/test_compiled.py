"""The compiled Dormand–Prince loop gives scipy's RK45 answer within the tolerance asked."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexarm import AIM, TGM, Arm, Model, PDController, TabulatedTorque, simulate
from flexarm.simulation.compiled import simulate_compiled
from flexarm.simulation.inputs import ExpressionTorque
from flexarm.simulation.simulate import SimulationError

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="module")
def model() -> Model:
    return Model(Arm.from_toml(EXAMPLES / "seed000_rigid_flexible.toml").with_modes(4))


@pytest.mark.parametrize("reduce", [None, TGM(2), AIM(1), AIM(2, variant="euler")], ids=["full", "tgm", "aim", "euler"])
@pytest.mark.parametrize("law", ["constant", "pd", "table"])
def test_compiled_rk45_matches_scipy(model, reduce, law):
    m = model if reduce is None else reduce.reduce(model)
    if law == "constant":
        u = [0.412, 0.412]
    elif law == "pd":
        u = PDController(target=[0.5, -0.2], kp=5.0, kd=1.0)
    else:
        tt = np.linspace(0, 0.3, 31)
        u = TabulatedTorque(tt, np.column_stack([0.4 * np.sin(10 * tt), 0.2 * np.cos(7 * tt)]))
    t = np.linspace(0, 0.3, 31)
    ref = simulate(m, (0, 0.3), u, method="DOP853", rtol=1e-10, atol=1e-13, t_eval=t)

    def outputs(r):
        return np.vstack([r.theta, r.tip_deflection(2)])

    scale = np.ptp(outputs(ref), axis=1, keepdims=True)
    for rtol in (1e-5, 1e-7):
        a = simulate(m, (0, 0.3), u, method="RK45", rtol=rtol, atol=rtol * 1e-3, t_eval=t)
        b = simulate_compiled(m, (0, 0.3), u, rtol=rtol, atol=rtol * 1e-3, t_eval=t)
        assert b.success and b.t.size == t.size
        err_a = np.abs((outputs(a) - outputs(ref)) / scale).max()
        err_b = np.abs((outputs(b) - outputs(ref)) / scale).max()
        # as accurate as scipy's RK45 at the same tolerance
        assert err_b <= 3 * err_a + 10 * rtol
        np.testing.assert_allclose(b.tau, a.tau, rtol=1e-6, atol=1e-6 * np.abs(a.tau).max())
        assert abs(b.nfev - a.nfev) <= 0.25 * a.nfev  # the same step control


def test_compiled_rejects_what_it_cannot_compile(model):
    with pytest.raises(SimulationError, match="cannot run compiled"):
        simulate_compiled(model, (0, 0.1), ExpressionTorque(["sin(t)", "0"]))
    with pytest.raises(SimulationError, match="no compiled integration"):
        simulate_compiled(AIM(1, variant="postprocessed").reduce(model), (0, 0.1), [0.1, 0.1])


ALLOCATION_PROBE = """
import numpy as np
from numba.core.runtime import rtsys
from flexarm import Arm, Model, AIM
from flexarm.simulation.compiled import simulate_compiled
arm = Arm.from_toml({path!r})
for model in (Model(arm.with_modes(3)), AIM(1).reduce(Model(arm.with_modes(3)))):
    simulate_compiled(model, (0, 0.01), [0.4, 0.4], t_eval=np.array([0.0, 0.01]))
    counts = []
    for t1 in (0.05, 0.5):
        a0 = rtsys.get_allocation_stats().alloc
        r = simulate_compiled(model, (0, t1), [0.4, 0.4], t_eval=np.array([0.0, t1]))
        counts.append((r.nfev, rtsys.get_allocation_stats().alloc - a0))
    print(counts)
"""


def test_compiled_loop_allocates_nothing_per_step():
    """The number of heap allocations of a compiled run does not grow with its steps (numba NRT stats)."""
    import ast
    import os
    import subprocess
    import sys

    path = str(Path(__file__).resolve().parents[1] / "examples" / "seed000_rigid_flexible.toml")
    env = dict(os.environ, NUMBA_NRT_STATS="1")
    out = subprocess.run([sys.executable, "-c", ALLOCATION_PROBE.format(path=path)], env=env, check=True,
                         capture_output=True, text=True, timeout=600).stdout.strip().splitlines()
    for line in out:
        (n_short, a_short), (n_long, a_long) = ast.literal_eval(line)
        assert n_long > 5 * n_short  # ten times the span, many more evaluations ...
        assert a_long == a_short      # ... and not one more allocation
