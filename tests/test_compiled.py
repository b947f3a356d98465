"""The compiled integrators: scipy's answers at the same tolerance, the stiff method, breakpoints, auto."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from flexarm import AIM, TGM, Arm, Model, PDController, TabulatedTorque, simulate
from flexarm.inputs.torques import ExpressionTorque
from flexarm.simulation.simulate import SimulationError

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def seed_arm(modes: int, kelvin_voigt: float = 0.0) -> Arm:
    arm = Arm.from_toml(EXAMPLES / "seed000_rigid_flexible.toml").with_modes(modes)
    return arm.replace(links=(arm.links[0], dataclasses.replace(arm.links[1], kelvin_voigt=kelvin_voigt)))


@pytest.fixture(scope="module")
def model() -> Model:
    return Model(seed_arm(4))


def law_of(kind: str):
    if kind == "constant":
        return [0.412, 0.412]
    if kind == "pd":
        return PDController(target=["0.5*sin(3*t)", -0.2], kp=5.0, kd=1.0, feedforward=["0.1*t", 0])
    if kind == "table":
        tt = np.linspace(0, 0.3, 31)
        return TabulatedTorque(tt, np.column_stack([0.4 * np.sin(10 * tt), 0.2 * np.cos(7 * tt)]))
    return ExpressionTorque(["0.412*step(0.13 - t)", "0.3*exp(-t)*sin(20*t)"])


def outputs(r):
    return np.vstack([r.theta, r.tip_deflection(2)])


REDUCTIONS = {"full": None, "tgm": TGM(2), "aim": AIM(1), "euler": AIM(2, variant="euler")}


@pytest.fixture(scope="module")
def references(model):
    """scipy's DOP853 at rtol 1e-11 per (model, law), shared by the two explicit pairs compared against it."""
    cache: dict = {}

    def reference(reduce: str, kind: str):
        if (reduce, kind) not in cache:
            m = model if REDUCTIONS[reduce] is None else REDUCTIONS[reduce].reduce(model)
            cache[reduce, kind] = (m, simulate(m, (0, 0.3), law_of(kind), method="DOP853", rtol=1e-11, atol=1e-14,
                                               t_eval=np.linspace(0, 0.3, 31)))
        return cache[reduce, kind]

    return reference


@pytest.mark.parametrize("reduce", list(REDUCTIONS))
@pytest.mark.parametrize("kind", ["constant", "pd", "table", "expression"])
@pytest.mark.parametrize("method", ["RK45", "DOP853"])
def test_compiled_explicit_matches_scipy(references, reduce, kind, method):
    m, ref = references(reduce, kind)
    u = law_of(kind)
    t = np.linspace(0, 0.3, 31)
    scale = np.ptp(outputs(ref), axis=1, keepdims=True)
    for rtol in (1e-5, 1e-8):
        a = simulate(m, (0, 0.3), u, method=method, rtol=rtol, atol=rtol * 1e-3, t_eval=t)
        b = simulate(m, (0, 0.3), u, method=f"{method}-compiled", rtol=rtol, atol=rtol * 1e-3, t_eval=t)
        assert b.success and b.t.size == t.size and b.method == f"{method}-compiled"
        err_a = np.abs((outputs(a) - outputs(ref)) / scale).max()
        err_b = np.abs((outputs(b) - outputs(ref)) / scale).max()
        assert err_b <= 3 * err_a + 10 * rtol  # as accurate as scipy's at the same tolerance
        # the torques the loop applied are the law's at its own states; the two runs' states differ by their
        # integration errors, and so do a state feedback's torques (a PD: by kp and kd times those errors)
        near = 1e-6
        if hasattr(u, "torque"):  # scipy's path runs the compiled program of the law too: the Python evaluation's
            own_a = np.array([u.torque(tk, *a.model.joints(a.y[:, k])) for k, tk in enumerate(a.t)]).T
            np.testing.assert_allclose(a.tau, own_a, rtol=1e-12, atol=1e-12 * np.abs(own_a).max())
        if kind == "pd":
            own = np.array([u.torque(tk, *b.model.joints(b.y[:, k])) for k, tk in enumerate(b.t)]).T
            np.testing.assert_allclose(b.tau, own, rtol=1e-12, atol=1e-12 * np.abs(own).max())
            near = 50 * rtol  # kp = 5 N m/rad and kd = 1 N m s/rad on state errors of order 10 rtol
        np.testing.assert_allclose(b.tau, a.tau, rtol=near, atol=near * np.abs(a.tau).max())
        # the same energy integrals on both paths
        np.testing.assert_allclose(b.work_in, a.work_in, rtol=0, atol=1e-4 * np.abs(a.work_in).max() + 1e-14)
        if kind in ("constant", "pd"):  # (steps and table knots are breakpoints of the compiled loops only)
            assert abs(b.nfev - a.nfev) <= 0.3 * a.nfev  # the same step control


def test_rodas4_is_fourth_order_and_l_stable():
    """Full 5-mode model with Kelvin–Voigt damping: eigenvalues down to −c ω₅² ≈ −2.6e5 s⁻¹."""
    m = Model(seed_arm(5, kelvin_voigt=1e-3))
    assert m.stiffness_ratio > 1e3
    t = np.linspace(0, 0.2, 21)
    u = law_of("expression")
    ref = simulate(m, (0, 0.2), u, method="Radau", rtol=1e-12, atol=1e-15, t_eval=t)
    scale = np.ptp(outputs(ref), axis=1, keepdims=True)
    errs, evals = [], []
    for rtol in (1e-4, 1e-6, 1e-8):
        r = simulate(m, (0, 0.2), u, method="Rodas4", rtol=rtol, atol=rtol * 1e-3, t_eval=t)
        assert r.success and r.njev > 0 and r.nlu >= r.njev
        errs.append(np.abs((outputs(r) - outputs(ref)) / scale).max())
        evals.append(r.nfev)
        assert errs[-1] < 50 * rtol
    assert errs[0] > errs[1] > errs[2]
    # explicit methods are bound by stability (|h λ| ≲ 3): many times the evaluations
    ex = simulate(m, (0, 0.02), u, method="RK45-compiled", rtol=1e-6, atol=1e-9)
    assert ex.nfev * 10 > 20 * evals[1]


def test_ros34pw2_is_third_order_with_a_kept_jacobian_and_l_stable():
    """The W-method on the stiff 5-mode arm: errors fall with the tolerance (order 3: about 10× per decade of
    rtol with the step controller), one Jacobian serves many steps, and the energy balance holds."""
    from flexarm.simulation.integrators import JACOBIAN_AGE

    m = Model(seed_arm(5, kelvin_voigt=1e-3))
    t = np.linspace(0, 0.2, 21)
    u = law_of("expression")
    ref = simulate(m, (0, 0.2), u, method="Radau", rtol=1e-12, atol=1e-15, t_eval=t)
    scale = np.ptp(outputs(ref), axis=1, keepdims=True)
    errs = []
    for rtol in (1e-5, 1e-7, 1e-9):
        r = simulate(m, (0, 0.2), u, method="ROS34PW2", rtol=rtol, atol=rtol * 1e-3, t_eval=t)
        assert r.success and r.method == "ROS34PW2"
        assert r.attrs["steps"] > 3 * r.njev  # Jacobians kept (at most JACOBIAN_AGE steps each)
        assert r.attrs["steps"] <= JACOBIAN_AGE * r.njev
        errs.append(np.abs((outputs(r) - outputs(ref)) / scale).max())
        assert errs[-1] < 50 * rtol
        balance = r.outputs["work_in"] - r.outputs["dissipated"] - (r.outputs["energy_total"] - r.outputs["energy_total"][0])
        assert np.abs(balance).max() < 100 * rtol * np.abs(r.outputs["work_in"]).max()
    assert errs[0] / errs[1] > 20 and errs[1] / errs[2] > 20
    # L-stable: the overdamped modes (−2.6e5 s⁻¹) do not limit the step
    ex = simulate(m, (0, 0.02), u, method="RK45-compiled", rtol=1e-7, atol=1e-10)
    w = simulate(m, (0, 0.2), u, method="ROS34PW2", rtol=1e-7, atol=1e-10)
    assert ex.nfev * 10 > 5 * w.nfev


@pytest.mark.parametrize("modes, kv", [(1, 0.0), (10, 1e-3)])
def test_the_w_methods_difference_jacobian_is_the_complex_step_one_within_1e_5_of_scale(modes, kv):
    """ROS34PW2 takes ∂ẏ/∂y and ∂ẏ/∂τ by forward differences (any Jacobian keeps a W-method's order); they
    equal the complex-step Jacobian that RODAS4 takes to about 1e-6 of their row's or column's scale (2.2e-6 at
    the worst of these states, every mode bent by about 1e-3 kg½ m)."""
    from flexarm.equations import dynamics as dy

    m = Model(seed_arm(modes, kelvin_voigt=kv))
    ev = m.evaluator()
    rng = np.random.default_rng(modes)
    ns, nj = m.n_state // 2, m.n_joints
    for _ in range(3):
        y = np.concatenate([rng.uniform(-1, 1, nj), rng.normal(0, 1e-3, ns - nj), rng.uniform(-5, 5, nj),
                            rng.normal(0, 0.1, ns - nj)])
        tau = rng.uniform(-1, 1, nj)
        Jy, Jtau, status = ev.jacobian(y, tau)
        assert status == 0
        Fy, Ftau = np.zeros_like(Jy), np.zeros_like(Jtau)
        assert dy.state_jacobian_fd(y, tau, Fy, Ftau, ev.form, dy.scratch(ev.form)) == 0
        rows = np.abs(np.hstack([Jy, Jtau])).max(axis=1, keepdims=True)  # a difference's round-off scales with
        for J, F in ((Jy, Fy), (Jtau, Ftau)):                          # its row, its truncation with its column
            scale = np.maximum(rows, np.abs(J).max(axis=0, keepdims=True))
            assert np.all(np.abs(F - J) <= 1e-5 * scale)
        assert np.array_equal(Fy[:ns], Jy[:ns])  # the rows q̇ = v exactly


@pytest.mark.parametrize("ns, nc", [(1, 0), (12, 0), (5, 6)])
def test_the_reduced_stage_solve_is_the_dense_one(ns, nc):
    """The Rosenbrock stage (I/(hγ) − J) x = b solved with q eliminated equals numpy's dense solve, for a
    Jacobian of the system's shape: z = (q, v, x_c, p), rows q̇ = v, columns of p zero."""
    from flexarm.simulation.integrators import _stage_matrix, _stage_solve

    rng = np.random.default_rng(ns + 7 * nc)
    n2 = 2 * ns + nc
    n = n2 + 2
    J = np.zeros((n, n))
    J[:ns, ns:2 * ns] = np.eye(ns)
    J[ns:, :n2] = rng.standard_normal((n - ns, n2)) * 10.0 ** rng.uniform(-2, 5, (n - ns, n2))
    hg = 3e-4
    G, piv = np.zeros((ns + nc, ns + nc)), np.zeros(ns + nc, np.int64)
    assert _stage_matrix(J, G, piv, hg)
    for _ in range(3):
        b = rng.standard_normal(n)
        x = b.copy()
        _stage_solve(J, G, piv, x, np.zeros(ns + nc), hg)
        dense = np.linalg.solve(np.eye(n) / hg - J, b)
        assert np.abs(x - dense).max() < 1e-12 * np.abs(dense).max()


def test_auto_takes_ros34pw2_where_the_jacobian_is_costly():
    from flexarm.simulation.simulate import stiff_method

    small, big = Model(seed_arm(3, kelvin_voigt=1e-3)), Model(seed_arm(10, kelvin_voigt=1e-3))
    assert stiff_method(small) == "Rodas4" and stiff_method(big) == "ROS34PW2"
    u = law_of("expression")
    t = np.linspace(0, 0.05, 11)
    auto = simulate(big, (0, 0.05), u, rtol=1e-6, atol=1e-9, t_eval=t)
    w = simulate(big, (0, 0.05), u, method="ROS34PW2", rtol=1e-8, atol=1e-11, t_eval=t)
    assert auto.method.endswith("+ ROS34PW2") and auto.attrs["method_switches"] >= 1
    assert np.abs(auto.tip_deflection(2) - w.tip_deflection(2)).max() < 5e-5 * np.ptp(w.tip_deflection(2))


def test_the_step_lands_on_the_breakpoint(model):
    """A torque step at t = 0.13 s: the compiled loop cuts the step there; the result equals a run split there."""
    u = ExpressionTorque(["0.412*step(0.13 - t)", "0.412*step(0.13 - t)"])
    t = np.linspace(0, 0.3, 31)
    r = simulate(model, (0, 0.3), u, method="DOP853-compiled", rtol=1e-10, atol=1e-13, t_eval=t)
    first = simulate(model, (0, 0.13), [0.412, 0.412], method="DOP853", rtol=1e-12, atol=1e-15,
                     t_eval=t[t <= 0.13])
    second = simulate(model, (0.13, 0.3), None, y0=first.y[:, -1], method="DOP853", rtol=1e-12, atol=1e-15,
                      t_eval=t[t >= 0.13])
    ref = np.hstack([first.y, second.y[:, 1:]])
    assert np.abs(r.y - ref).max() <= 1e-7 * np.abs(ref).max()
    # without the breakpoint, scipy's error control hunts for the jump
    s = simulate(model, (0, 0.3), u, method="DOP853", rtol=1e-10, atol=1e-13, t_eval=t)
    assert r.nfev < s.nfev


def test_auto_switches_by_cost_and_falls_back_for_python_callables(model):
    aim = AIM(1).reduce(model)
    r = simulate(aim, (0, 0.05), [0.4, 0.4])
    assert r.method == "RK45-compiled" and r.attrs["method_requested"] == "auto"
    r = simulate(aim, (0, 0.05), [0.4, 0.4], rtol=1e-8, atol=1e-11)
    assert r.method == "DOP853-compiled" and r.attrs["method_switches"] == 0
    fn = lambda t, th, om: [0.4 * np.cos(t), 0.0]  # noqa: E731
    r = simulate(aim, (0, 0.05), fn)
    assert r.success and r.method == "RK45"  # a Python function cannot run compiled
    with pytest.raises(SimulationError, match="cannot"):
        simulate(aim, (0, 0.05), fn, method="RK45-compiled")
    # a slaved model is integrated explicitly even when its kept modes are far apart
    aim3 = AIM(3).reduce(Model(seed_arm(5, kelvin_voigt=1e-3)))
    assert aim3.stiffness_ratio > 200
    r = simulate(aim3, (0, 0.01), [0.4, 0.4])
    assert r.method == "RK45-compiled" and r.attrs["method_switches"] == 0
    with pytest.raises(SimulationError, match="Rodas4"):
        simulate(aim3, (0, 0.01), [0.4, 0.4], method="Rodas4")


def test_auto_goes_implicit_on_a_stiff_arm_and_matches_rodas4():
    """Kelvin–Voigt damping over-damps the high modes of a full 5-mode model (eigenvalues to −2.6e5 s⁻¹): the
    explicit pair detects it from its own stages and hands over to Rodas4, which then takes nearly all steps."""
    m = Model(seed_arm(5, kelvin_voigt=1e-3))
    u = law_of("expression")
    t = np.linspace(0, 0.2, 21)
    auto = simulate(m, (0, 0.2), u, rtol=1e-6, atol=1e-9, t_eval=t)
    ro = simulate(m, (0, 0.2), u, method="Rodas4", rtol=1e-6, atol=1e-9, t_eval=t)
    ref = simulate(m, (0, 0.2), u, method="Radau", rtol=1e-12, atol=1e-15, t_eval=t)
    assert auto.success and auto.method == "RK45-compiled + Rodas4" and auto.attrs["method_switches"] >= 1
    from flexarm.simulation.integrators import STIFF_STEPS

    assert auto.attrs["steps"] - auto.attrs["rodas_steps"] <= 3 * STIFF_STEPS  # detected within a few tiny steps
    assert auto.nfev <= 1.5 * ro.nfev  # explicit detection costs a few tiny steps, then the same method
    scale = np.ptp(outputs(ref), axis=1, keepdims=True)
    assert np.abs((outputs(auto) - outputs(ref)) / scale).max() < 50e-6


def test_auto_stays_explicit_where_rodas4_would_resolve_the_same_oscillations():
    """Undamped: the high modes are oscillations an implicit method must resolve too; auto keeps the explicit
    pair (any trial of Rodas4 is short) and costs about what DOP853 costs."""
    m = Model(seed_arm(4))
    u = ExpressionTorque(["0.412*step(0.05 - t)", "-0.2*step(0.05 - t)"])
    auto = simulate(m, (0, 0.1), u, rtol=1e-8, atol=1e-11)
    ex = simulate(m, (0, 0.1), u, method="DOP853-compiled", rtol=1e-8, atol=1e-11)
    assert auto.success and auto.attrs["rodas_steps"] <= 0.1 * auto.attrs["steps"]
    assert auto.nfev <= 1.5 * ex.nfev + 200


def test_aim_newton_reuses_its_jacobian(model):
    aim = AIM(1).reduce(Model(seed_arm(3, kelvin_voigt=1e-3)))
    r = simulate(aim, (0, 1.0), law_of("expression"), method="DOP853-compiled", rtol=1e-8, atol=1e-11)
    assert r.success
    evals = r.nfev
    assert r.attrs["newton_iterations"] <= 1.5 * evals  # about one Newton step per evaluation
    assert r.attrs["newton_jacobians"] <= 0.01 * evals  # the exact Jacobian is rarely refreshed
    for k in range(0, r.t.size, max(1, r.t.size // 10)):
        resid = aim.residual(r.y[:, k], r.tau[:, k])
        q = r.q[k]
        scale = np.abs(aim.full.K[np.ix_(aim.fast, aim.fast)] @ q[aim.fast]).max()
        assert np.abs(resid).max() <= 1e-9 * scale


ALLOCATION_PROBE = """
import numpy as np
from numba.core.runtime import rtsys
from flexarm import Arm, Model, AIM, simulate
arm = Arm.from_toml({path!r})
for model, method in ((Model(arm.with_modes(3)), "RK45-compiled"), (AIM(1).reduce(Model(arm.with_modes(3))),
                      "DOP853-compiled"), (Model(arm.with_modes(3)), "Rodas4")):
    simulate(model, (0, 0.01), [0.4, 0.4], t_eval=np.array([0.0, 0.01]), method=method)
    counts = []
    for t1 in (0.05, 0.5):
        a0 = rtsys.get_allocation_stats().alloc
        r = simulate(model, (0, t1), [0.4, 0.4], t_eval=np.array([0.0, t1]), method=method)
        counts.append((r.nfev, rtsys.get_allocation_stats().alloc - a0))
    print(counts)
"""


def test_compiled_loop_allocates_nothing_per_step():
    """The number of heap allocations of a compiled run does not grow with its steps (numba NRT stats)."""
    import ast
    import os
    import subprocess
    import sys

    path = str(EXAMPLES / "seed000_rigid_flexible.toml")
    env = dict(os.environ, NUMBA_NRT_STATS="1")
    out = subprocess.run([sys.executable, "-c", ALLOCATION_PROBE.format(path=path)], env=env, check=True,
                         capture_output=True, text=True, timeout=900).stdout.strip().splitlines()
    assert len(out) == 3
    for line in out:
        (n_short, a_short), (n_long, a_long) = ast.literal_eval(line)
        assert n_long > 3 * n_short  # ten times the span, many more evaluations ...
        assert a_long == a_short      # ... and not one more allocation


def test_the_precompiled_loop_callees_have_the_loops_types():
    """``flexarm.precompile`` compiles the loop's last-met callees in a second process, for the argument types it
    expects the loop to pass (``precompile._loop_helpers``), and the AIM's kernel solve for those the model's
    evaluation passes (``precompile._compile_like``), and the batched loop without running it. Had it guessed a
    type wrong, the caller would have compiled a second specialization, and the cache index would hold two: one
    each, the loop's and the batched loop's included (simulate, the environments and the tests run the same)."""
    from flexarm.equations import dynamics as dy
    from flexarm.equations import kernel as kn
    from flexarm.inputs import laws
    from flexarm.simulation import integrators as ig

    for fn in (ig._system_jacobian, ig._time_derivative, ig._locate_divergence, dy.end_step, ig._measure,
               ig._explicit_trial, ig._dense_explicit, ig._rodas_trial, dy._slow_and_fast, dy.dynamics_ref,
               kn.forces_ref, kn.forces_c_ref, kn._stiffening, kn._stiffening_c, laws.torque_ref, ig.advance,
               ig._advance, ig.advance_batch):
        index = fn._cache._cache_file._load_index()  # numba's on-disk index: {(signature, target, flags): file}
        if not index:
            pytest.skip("numba's cache is not on disk here (no precompile)")
        assert len(index) == 1, f"{fn.__name__}: {len(index)} specializations cached: {[k[0] for k in index]}"


def test_the_batched_loop_calls_the_loop_through_its_address():
    """The batched loop calls the compiled loop through the address of its native function (no link of its
    code), each run by reference where the typed list holds it: two arms advanced by it, each under its own held torque, end bit for bit where the loop called from
    Python takes a copy of each, and the arm it leaves inactive does not move."""
    from flexarm.equations import dynamics as dy
    from flexarm.inputs import laws
    from flexarm.inputs.torques import HeldTorque
    from flexarm.simulation import integrators as ig

    aim = AIM(1).reduce(Model(seed_arm(3, kelvin_voigt=1e-3)))
    law = laws.compile_law(HeldTorque(2), 2)

    def run():
        return ig.CompiledRun(aim.form, dy.scratch(aim.form), law, "RK45-compiled", np.zeros(aim.n_state + 2), 0.0,
                              rtol=1e-6, atol=1e-9, t_eval=np.zeros(1))

    hold = np.array([[0.3, -0.1], [0.0, 0.0], [-0.2, 0.4]])
    active = np.array([True, False, True])
    batch, alone = [run() for _ in range(3)], [run() for _ in range(3)]
    runs = ig.new_runs(batch[0].parts, 3)
    for i, r in enumerate(batch):
        ig.set_run(runs, i, r.parts)
    r0 = batch[0]
    loop = ig.loop_address(runs, r0.method, r0.tol, r0.law)
    status, z, frame = np.full(3, -99, dtype=np.int64), np.zeros((3, r0.carry.z.size)), np.zeros((3, 3, 5))
    for t1 in (0.05, 0.1):
        ig.advance_batch(0, 3, loop, active, np.full(3, t1), hold, runs, r0.method, r0.tol, r0.law, status, z,
                         frame)
        for i in np.flatnonzero(active):
            a = alone[i]
            a.buf.hold[:] = hold[i]
            a.restart()
            a.reset_outputs()
            a.buf.t_eval[0] = t1
            assert a.advance(t1, 1_000_000) == 0 and status[i] == 0
            np.testing.assert_array_equal(z[i], a.carry.z)
            np.testing.assert_array_equal(batch[i].carry.z, a.carry.z)
    assert status[1] == -99 and not np.any(batch[1].carry.z)  # the inactive arm: not advanced
    with pytest.raises(ValueError, match="address is 0"):  # no address: refused, not called
        ig.advance_batch(0, 3, 0, active, np.full(3, 0.2), hold, runs, r0.method, r0.tol, r0.law, status, z, frame)
    with pytest.raises(ValueError, match="outside the list"):  # the runs are read where the list holds them
        ig.advance_batch(0, 4, loop, np.ones(4, dtype=bool), np.full(4, 0.2), np.zeros((4, 2)), runs, r0.method,
                         r0.tol, r0.law, np.zeros(4, dtype=np.int64), np.zeros((4, z.shape[1])), np.zeros((4, 3, 5)))
    assert abs(z[0, 0]) > 1e-4 and z[0, 0] * z[2, 0] < 0  # the torques moved the two arms, each its own way


NATIVE_MODULE = """
import numpy as np
from numba import njit
from flexarm.compiled import native

@njit(cache=True)
def callee(x, a):
    if a < 0.0:
        raise ValueError("a must be at least 0")
    s = 0.0
    for i in range(x.size):
        s += x[i] * a
    return s

@njit(cache=True)
def caller(x, a):
    return native(callee, x, a) + 1.0
"""

NATIVE_PROBE = """
import sys, numpy as np
sys.path.insert(0, sys.argv[1])
import native_probe as m
value = m.caller(np.arange(4.0), 2.0)
(sig, cres), = m.caller.overloads.items()
try:
    m.caller(np.arange(4.0), -1.0)
    raised = ""
except ValueError as exc:
    raised = str(exc)
print(repr((value, m.caller.stats.cache_hits[sig], [lib.name for lib in cres.library._linking_libraries], raised)))
"""


def test_a_native_call_links_nothing_and_loads_from_the_cache(tmp_path):
    """A compiled function calling another through :func:`flexarm.compiled.native`: the caller's library links no
    code of the callee, a second process loads the caller from numba's cache (registering the callee's symbol
    before it loads) and gets the same value, and the callee's exception reaches Python from either."""
    import ast
    import os
    import subprocess
    import sys

    (tmp_path / "native_probe.py").write_text(NATIVE_MODULE)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    runs = [ast.literal_eval(subprocess.run([sys.executable, "-c", NATIVE_PROBE, str(tmp_path)], env=env, check=True,
                                            capture_output=True, text=True, timeout=300).stdout.strip())
            for _ in range(2)]
    (v1, hits1, links1, err1), (v2, hits2, links2, err2) = runs
    assert v1 == v2 == 2.0 * (0 + 1 + 2 + 3) + 1.0
    assert (hits1, hits2) == (0, 1)  # compiled, then loaded
    assert "callee" not in links1  # (numba's runtime library only)
    assert err1 == err2 == "a must be at least 0"


def test_a_stale_native_callee_is_refused_by_name():
    """The registration that runs before a cached caller loads refuses a callee that now returns another type
    than the one the caller was compiled against, and says how to rebuild the cache."""
    from numba import types

    from flexarm.compiled import _register

    args = (types.Array(types.float64, 2, "C"), types.Array(types.int64, 1, "C"), types.Array(types.float64, 1, "C"))
    with pytest.raises(RuntimeError, match="stale.*lu_solve now returns none.*expects float64.*make clean"):
        _register("flexarm.equations.kernel", "lu_solve", args, "a_symbol", types.float64)


def test_a_native_callee_must_be_a_module_level_function():
    """A compiled function made inside another cannot be found again by a later process before its cached callers
    load, so calling it natively is refused when the caller is typed, by name."""
    from numba import njit
    from numba.core.errors import TypingError

    from flexarm.compiled import native

    def make():
        @njit
        def inner(x):
            return 2.0 * x

        return inner

    inner = make()

    @njit
    def caller(x):
        return native(inner, x)

    with pytest.raises(TypingError, match="does not name this compiled function"):
        caller(1.0)


def test_a_native_callee_with_other_parameters_is_refused_as_a_stale_cache():
    """The registration before a cached caller loads names a callee that no longer takes the caller's arguments as a
    stale cache, with how to rebuild it (not numba's bare signature error)."""
    from numba import types

    from flexarm.compiled import _register

    with pytest.raises(RuntimeError, match="stale.*lu_solve no longer takes.*make clean"):
        _register("flexarm.equations.kernel", "lu_solve", (types.Array(types.float64, 2, "C"),), "a_symbol",
                  types.none)


def test_the_pure_twin_of_a_native_call_runs_the_callees_twin():
    """``symbolic.pure`` of a function whose native calls name their callee as a module attribute runs the callee's
    pure twin too (the compiled callee would be handed the values a twin passes for references, and refuse them):
    the AIM's stage solve run as Python gives the compiled s̈ and residual."""
    from numba import njit

    from flexarm.compiled import by_ref
    from flexarm.equations import dynamics as dy
    from flexarm.equations.symbolic import pure

    aim = AIM(1).reduce(Model(seed_arm(3)))
    ws = dy.scratch(aim.form)
    rng = np.random.default_rng(5)
    ws.y3[0] = rng.normal(size=ws.y3.shape[1]) * 0.01
    ws.y3[1] = rng.normal(size=ws.y3.shape[1])
    ws.y3[2, :2] = [0.3, -0.2]
    sdd, F = np.zeros(ws.sv.shape[1]), np.zeros(ws.rv.shape[1])
    twin = pure(dy._slow_and_fast)
    assert twin((aim.form, ws), sdd, F)

    @njit(_nrt=False)
    def compiled(form, ws, sdd, F):
        return dy._slow_and_fast(by_ref((form, ws)), sdd, F)

    sdd2, F2 = np.zeros_like(sdd), np.zeros_like(F)
    assert compiled(aim.form, ws, sdd2, F2)
    assert np.allclose(sdd, sdd2, rtol=1e-12, atol=1e-12 * np.abs(sdd2).max())
    assert np.allclose(F, F2, rtol=1e-12, atol=1e-12 * np.abs(F2).max())
