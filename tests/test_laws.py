"""Compiled torque laws (flexarm.inputs.laws) reproduce the Python laws exactly, as data."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from numba import njit, typeof, types
from numba.core.runtime import _nrt_python, rtsys

from flexarm.inputs.expr import Expression
from flexarm.inputs.torques import ExpressionTorque, PDController, TabulatedTorque, ZeroTorque
from flexarm.inputs.laws import (
    LawData,
    LawError,
    breakpoints,
    compile_law,
    stack_size,
    torque,
    torque_rate,
    torque_ref,
)

RTOL = 1e-14  # transcendental functions: libm (numba) vs numpy's SIMD kernels differ by ~1 ulp

# arithmetic and the piecewise functions only: IEEE-exact, so compiled == Python bit for bit
EXACT = [
    "0.412*step(5 - t)",
    "min(t, 2 - t, 0.5)",
    "max(-t, t/3 - 1, 0.25*t*t - 1, -0.75)",
    "ramp(t - 1)*sign(3 - t) - abs(t - 2)/(1 + t*t)",
    "-(-t) - 3/(t - 2.5) + 0.5*(t - 1)*(t + 2)*(t - 4)",
    "step(-abs(t - 1)) + 2*step(t - 3) - sign(t - 4)",
]
# nested transcendental functions
SMOOTH = [
    "sin(2*pi*t)*exp(-t/3) + cos(t)^2",
    "sqrt(1 + t^2) + log(1 + t^2) - tan(t/7)/(1 + t)",
    "tanh(sinh(t/4)) - cosh(t/5) + 2^t - (1 + t)^1.5",
    "e^(-t)*sin(3*cos(t))",
    "(1 + t*t)^(t/3)",
]


def _states(rng: np.random.Generator, n: int, k: int) -> list[tuple[float, np.ndarray, np.ndarray]]:
    ts = np.concatenate([rng.uniform(-2.0, 8.0, k), [0.0, 1.0, 2.0, 2.5, 3.0, 4.0, 5.0]])
    return [(float(t), rng.normal(size=n), rng.normal(size=n)) for t in ts]


def _compiled(fn, law: LawData, t: float, theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
    out = np.full(law.tau0.size, np.nan)
    fn(float(t), theta, omega, law, np.empty(stack_size(law)), out)
    return out


def _laws() -> dict[str, object]:
    tt = np.array([0.0, 0.5, 1.25, 3.0, 4.0])
    table = np.column_stack([np.sin(3 * tt), tt**2, -tt])
    return {
        "zero": ZeroTorque(3),
        "none": None,
        "constants": [0.4, -1.2, 3.0],
        "exact_expr": ExpressionTorque(EXACT[:3]),
        "exact_expr_2": ExpressionTorque(EXACT[3:]),
        "smooth_expr": ExpressionTorque(SMOOTH[:3]),
        "mixed_expr": ExpressionTorque([0.3, SMOOTH[3], "pi"]),
        "table": TabulatedTorque(tt, table),
        "pd_constant": PDController(target=[0.5, -0.2, 0.0], kp=[5.0, 2.0, 0.0], kd=[1.0, 0.5, 3.0]),
        "pd_expression": PDController(
            target=["0.5*sin(t)", "min(t, 1, 2 - t/2)", 0.1],
            kp=4.0,
            kd=[0.3, 0.0, 1.5],
            feedforward=["0.2*step(t - 1)", 0.7, "exp(-t)*cos(2*t)"],
        ),
    }


LAWS = _laws()


# --------------------------------------------------------------------------
# torque
# --------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(LAWS))
def test_torque_matches_python_law(name):
    law = LAWS[name]
    data = compile_law(law, 3)
    ref_law = ZeroTorque(3) if law is None else ExpressionTorque(law) if isinstance(law, list) else law
    rng = np.random.default_rng(1)
    exact = name in ("zero", "none", "constants", "exact_expr", "exact_expr_2", "table", "pd_constant")
    for t, theta, omega in _states(rng, 3, 150):
        ref = ref_law.torque(t, theta, omega)
        got = _compiled(torque, data, t, theta, omega)
        if exact:
            np.testing.assert_array_equal(got, ref, err_msg=f"{name} at t={t!r}")
        else:
            np.testing.assert_allclose(got, ref, rtol=RTOL, atol=1e-15, err_msg=f"{name} at t={t!r}")


@pytest.mark.parametrize("text", EXACT + SMOOTH)
def test_single_expression_matches_expression_call(text):
    f = Expression(text)
    data = compile_law([text], 1)
    z = np.zeros(1)
    for t in np.linspace(-3.0, 7.0, 401):
        got = _compiled(torque, data, t, z, z)[0]
        ref = f(float(t))
        if text in EXACT:
            assert got == ref or (math.isnan(got) and math.isnan(ref)), (text, t, got, ref)
        else:
            assert got == pytest.approx(ref, rel=RTOL, abs=1e-15, nan_ok=True), (text, t)


def test_every_opcode_is_exercised():
    """The expressions above use every instruction of the stack machine (so all are checked)."""
    used = set(compile_law(EXACT + SMOOTH, len(EXACT + SMOOTH)).ops.tolist())
    assert used == set(range(31))


def test_step_at_the_boundary_and_known_values():
    data = compile_law(["0.412*step(5 - t)", "max(0, sin(2*pi*t))", "min(t, 2 - t, 0.5)"], 3)
    z = np.zeros(3)
    assert _compiled(torque, data, 5.0, z, z)[0] == 0.412  # step(0) = 1
    assert _compiled(torque, data, np.nextafter(5.0, 6.0), z, z)[0] == 0.0
    assert _compiled(torque, data, 4.999, z, z)[0] == 0.412
    np.testing.assert_array_equal(_compiled(torque, data, 0.25, z, z), [0.412, 1.0, 0.25])
    np.testing.assert_array_equal(_compiled(torque, data, 0.75, z, z), [0.412, 0.0, 0.5])
    np.testing.assert_array_equal(_compiled(torque, data, 1.75, z, z), [0.412, 0.0, 0.25])


def test_numpy_edge_semantics():
    """Division by zero, log/sqrt of negatives, nan propagation through min/max/step/sign: as numpy."""
    texts = ["1/(t - 1)", "log(t - 1)", "sqrt(t - 2)", "(t - 2)^0.5", "0^(t - 1)", "min(log(t - 1), 0, 1)",
             "max(0, sqrt(t - 2))", "step(sqrt(t - 2))", "sign(t - 1)", "sign(log(t - 1))",
             "ramp(sqrt(t - 2))"]  # fmt: skip
    data = compile_law(texts, len(texts))
    z = np.zeros(len(texts))
    for t in (0.0, 0.5, 1.0, 1.5, 2.0, 3.0):
        ref = ExpressionTorque(texts).torque(t, z, z)
        got = _compiled(torque, data, t, z, z)
        np.testing.assert_array_equal(got, ref, err_msg=f"t={t}")  # nan == nan here
    assert np.isinf(_compiled(torque, data, 1.0, z, z)[0])


def test_table_inside_at_knots_and_outside():
    tt = np.array([1.0, 2.0, 4.0])
    vv = np.array([[1.0, -2.0], [3.0, 0.0], [-1.0, 5.0]])
    law = TabulatedTorque(tt, vv)
    data = compile_law(law, 2)
    z = np.zeros(2)
    expected = {0.0: [1.0, -2.0], 1.0: [1.0, -2.0], 1.5: [2.0, -1.0], 2.0: [3.0, 0.0], 3.0: [1.0, 2.5],
                4.0: [-1.0, 5.0], 9.0: [-1.0, 5.0]}  # fmt: skip
    for t, tau in expected.items():
        np.testing.assert_array_equal(_compiled(torque, data, t, z, z), tau)
    assert np.all(np.isnan(_compiled(torque, data, math.nan, z, z)))
    # slope of the segment holding t (right derivative at knots), zero outside
    rates = {0.5: [0, 0], 1.0: [2, 2], 1.5: [2, 2], 2.0: [-2, 2.5], 3.9: [-2, 2.5], 4.0: [0, 0], 5.0: [0, 0]}
    for t, rate in rates.items():
        np.testing.assert_array_equal(_compiled(torque_rate, data, t, z, z), rate)


def test_pd_gains_and_linearity():
    law = LAWS["pd_expression"]
    data = compile_law(law, 3)
    np.testing.assert_array_equal(data.kp, [4.0, 4.0, 4.0])
    np.testing.assert_array_equal(data.kd, [0.3, 0.0, 1.5])
    for key in ("zero", "constants", "table", "exact_expr"):
        d = compile_law(LAWS[key], 3)
        assert not d.kp.any() and not d.kd.any()
    rng = np.random.default_rng(5)
    theta, omega, dtheta, domega = rng.normal(size=(4, 3))
    base = _compiled(torque, data, 0.7, theta, omega)
    moved = _compiled(torque, data, 0.7, theta + dtheta, omega + domega)
    np.testing.assert_allclose(moved - base, -data.kp * dtheta - data.kd * domega, rtol=1e-12, atol=1e-14)


# --------------------------------------------------------------------------
# torque_rate
# --------------------------------------------------------------------------


def _near(t: float, points: np.ndarray, margin: float) -> bool:
    return bool(points.size) and float(np.min(np.abs(points - t))) < margin


@pytest.mark.parametrize("name", ["exact_expr", "exact_expr_2", "smooth_expr", "mixed_expr", "table", "pd_constant",
                                  "pd_expression", "zero", "constants"])  # fmt: skip
def test_torque_rate_matches_finite_difference(name):
    law = LAWS[name]
    ref_law = ExpressionTorque(law) if isinstance(law, list) else law
    data = compile_law(law, 3)
    known = np.array([-1.0, 0.0, 0.5, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 4 / 3])  # all kinks/jumps/poles above
    rng = np.random.default_rng(2)
    h = 1e-5
    checked = 0
    for t, theta, omega in _states(rng, 3, 120):
        if _near(t, known, 0.03):
            continue
        fd = (ref_law.torque(t + h, theta, omega) - ref_law.torque(t - h, theta, omega)) / (2 * h)
        got = _compiled(torque_rate, data, t, theta, omega)
        np.testing.assert_allclose(got, fd, rtol=1e-7, atol=1e-7, err_msg=f"{name} at t={t!r}")
        checked += 1
    assert checked > 80


EXACT_RATE = EXACT[:3]  # derivatives of these use only arithmetic, step and min/max


@pytest.mark.parametrize("texts", [EXACT_RATE, EXACT[3:], SMOOTH[:3], SMOOTH[3:] + ["t", "2.5"]], ids=str)
def test_torque_rate_equals_symbolic_derivative(texts):
    data = compile_law(texts, len(texts))
    derivs = [Expression(s).derivative() for s in texts]
    z = np.zeros(len(texts))
    exact = texts is EXACT_RATE
    if exact:  # the derivatives need neither powers nor transcendental functions: IEEE-exact
        assert not any(c in d.text for d in derivs for c in ("^", "sin", "cos", "exp", "log", "sqrt"))
    for t in np.linspace(-2.0, 7.0, 301):
        got = _compiled(torque_rate, data, t, z, z)
        ref = np.array([d(float(t)) for d in derivs])
        if exact:
            np.testing.assert_array_equal(got, ref, err_msg=f"t={t}")
        else:
            np.testing.assert_allclose(got, ref, rtol=RTOL, atol=1e-15, err_msg=f"t={t}")


def test_pd_rate_is_kp_times_target_rate_plus_feedforward_rate():
    law = LAWS["pd_expression"]
    data = compile_law(law, 3)
    rng = np.random.default_rng(3)
    for t, theta, omega in _states(rng, 3, 50):
        ref = law.kp * np.array([f.derivative()(t) for f in law.target]) + np.array(
            [f.derivative()(t) for f in law.feedforward]
        )
        np.testing.assert_allclose(_compiled(torque_rate, data, t, theta, omega), ref, rtol=RTOL, atol=1e-15)


# --------------------------------------------------------------------------
# breakpoints
# --------------------------------------------------------------------------


def test_breakpoints_of_expressions():
    assert breakpoints(ExpressionTorque(["0.412*step(5 - t)"]), 0.0, 10.0).tolist() == [5.0]
    assert breakpoints(ExpressionTorque(["0.412*step(5 - t)"]), 5.0, 10.0).size == 0  # strictly inside only
    np.testing.assert_allclose(
        breakpoints(ExpressionTorque(["max(0, sin(2*pi*t))"]), 0.0, 2.0), [0.5, 1.0, 1.5], rtol=1e-12, atol=0
    )
    np.testing.assert_allclose(breakpoints(["abs(t - 1/3)"], 0.0, 1.0), [1 / 3], rtol=1e-15)
    np.testing.assert_allclose(breakpoints(["sign(sin(t))"], 0.1, 10.0), [math.pi, 2 * math.pi, 3 * math.pi],
                               rtol=1e-13)  # fmt: skip
    np.testing.assert_allclose(breakpoints(["ramp(t^2 - 2)", 0.4], 0.0, 3.0), [math.sqrt(2)], rtol=1e-13)
    # min of 3: the kinks at 0.5 and 1.5 (and the inner switch t = 2 - t at 1)
    np.testing.assert_allclose(breakpoints(["min(t, 2 - t, 0.5)"], 0.0, 2.0), [0.5, 1.0, 1.5], rtol=1e-13)
    # the edge of an interval where the argument vanishes; an argument that vanishes everywhere
    assert breakpoints(["step(ramp(t - 1))"], 0.0, 3.0).tolist() == [1.0]
    assert breakpoints(["step(t - t)", "sign(0*t)"], 0.0, 3.0).size == 0
    # joints merged and sorted
    got = breakpoints(ExpressionTorque(["step(t - 2.5)", "max(0, sin(2*pi*t))"]), 0.0, 3.0)
    np.testing.assert_allclose(got, [0.5, 1.0, 1.5, 2.0, 2.5], rtol=1e-12)


def test_breakpoints_of_tables_pd_and_smooth_laws():
    tt = np.array([0.0, 0.5, 1.25, 3.0, 4.0])
    table = TabulatedTorque(tt, np.ones((5, 2)))
    assert breakpoints(table, 0.0, 4.0).tolist() == [0.5, 1.25, 3.0]
    assert breakpoints(table, -1.0, 10.0).tolist() == tt.tolist()
    pd = PDController(target=["step(t - 1)", 0.0], kp=1.0, kd=1.0, feedforward=[0.0, "ramp(t - 2)"])
    np.testing.assert_allclose(breakpoints(pd, 0.0, 3.0), [1.0, 2.0], rtol=1e-14)
    for law in (ExpressionTorque(SMOOTH), None, ZeroTorque(2), [0.1, 0.2], LAWS["pd_constant"]):
        got = breakpoints(law, 0.0, 6.0)
        assert got.dtype == float and got.size == 0


# --------------------------------------------------------------------------
# errors, compilation, allocation
# --------------------------------------------------------------------------


def test_non_compilable_laws_raise_law_error():
    with pytest.raises(LawError, match=r"^cannot compile torque law function <lambda>: use None, "):
        compile_law(lambda t, theta, omega: np.zeros(2), 2)

    class Custom:
        n = 2

        def torque(self, t, theta, omega):
            return np.zeros(2)

    with pytest.raises(LawError, match="cannot compile torque law Custom"):
        compile_law(Custom(), 2)
    with pytest.raises(LawError, match="has 3 joints, expected 2"):
        compile_law(ZeroTorque(3), 2)
    with pytest.raises(LawError, match="expected 2 values"):
        compile_law([1.0, 2.0, 3.0], 2)
    with pytest.raises(LawError, match="cannot compile"):
        breakpoints(lambda t: t, 0.0, 1.0)
    with pytest.raises(LawError, match="not its LawData"):
        breakpoints(compile_law(None, 2), 0.0, 1.0)
    assert issubclass(LawError, ValueError)


def test_one_compiled_torque_for_all_laws():
    z = np.zeros(3)
    _compiled(torque, compile_law(LAWS["exact_expr"], 3), 0.5, z, z)
    _compiled(torque_rate, compile_law(LAWS["exact_expr"], 3), 0.5, z, z)
    before = (len(torque.signatures), len(torque_rate.signatures))
    for text in ("t^3 - cos(t)", "max(t, 1, sin(t), 2*t - 4)", "step(2 - t)*log(1 + t)"):
        data = compile_law([text, 0.0, "t"], 3)
        _compiled(torque, data, 1.5, z, z)
        _compiled(torque_rate, data, 1.5, z, z)
    for law in LAWS.values():
        data = compile_law(law, 3)
        _compiled(torque, data, 1.5, z, z)
        _compiled(torque_rate, data, 1.5, z, z)
    assert (len(torque.signatures), len(torque_rate.signatures)) == before == (1, 1)


@njit  # (not cached: numba's cache of a test's function is keyed by this file alone, and its machine code calls
#        the laws' compiled code, which an edit of flexarm's sources recompiles: a stale entry would call the old code)
def _loop(calls, law, theta, omega, stack, out):
    acc = 0.0
    for k in range(calls):
        torque(0.01 * k, theta, omega, law, stack, out)
        acc += out[0]
        torque_rate(0.01 * k, theta, omega, law, stack, out)
        acc += out[1]
    return acc


def test_torque_does_not_allocate():
    was_enabled = _nrt_python.memsys_stats_enabled()
    _nrt_python.memsys_enable_stats()
    try:
        for name in ("pd_expression", "smooth_expr", "table"):
            data = compile_law(LAWS[name], 3)
            theta, omega = np.full(3, 0.1), np.full(3, -0.2)
            stack, out = np.empty(stack_size(data)), np.empty(3)
            _loop(2, data, theta, omega, stack, out)  # compile
            counts = []
            for calls in (10, 1000):
                a = rtsys.get_allocation_stats()
                _loop(calls, data, theta, omega, stack, out)
                b = rtsys.get_allocation_stats()
                counts.append((b.alloc - a.alloc, b.mi_alloc - a.mi_alloc))
            assert counts[0] == counts[1], (name, counts)
    finally:
        if not was_enabled:
            _nrt_python.memsys_disable_stats()


def test_law_data_is_plain_read_only_arrays():
    data = compile_law(LAWS["pd_expression"], 3)
    for name, value in data._asdict().items():
        if name == "depth":
            assert isinstance(value, int) and stack_size(data) == max(1, value)
            continue
        if name == "held":  # the one flag: the law adds the run's held input (an environment's action)
            assert value is False
            continue
        assert isinstance(value, np.ndarray) and value.dtype in (np.float64, np.int64), name
        assert value.flags.c_contiguous and not value.flags.writeable, name
    assert stack_size(compile_law(None, 2)) == 1
    assert compile_law(data, 3) is data  # already compiled


def test_bad_arrays_give_nan_not_garbage():
    data = compile_law(LAWS["pd_expression"], 3)
    z, out = np.zeros(3), np.zeros(3)
    for fn in (torque, torque_rate):
        fn(0.5, z, z, data, np.empty(stack_size(data) - 1), out)  # stack too short
        assert np.all(np.isnan(out))
        fn(0.5, z, np.zeros(2), data, np.empty(stack_size(data)), out)  # omega of the wrong size
        assert np.all(np.isnan(out))
        fn(0.5, z, z, data, np.empty(stack_size(data)), out)
        assert np.all(np.isfinite(out))


@pytest.mark.parametrize("fn", [torque, torque_ref, torque_rate], ids=["torque", "torque_ref", "torque_rate"])
def test_no_reference_counting_per_call(fn):
    """Numba's atomic refcount ops on the law's arrays must be pruned away (they cost ~150 ns a call): the function
    compiled as flexarm compiles it (its own options), uncached, so that its LLVM IR can be inspected."""
    options = {k: v for k, v in fn.targetoptions.items() if k not in ("cache", "nopython")}
    fresh = njit(**options)(fn.py_func)
    data = compile_law(LAWS["pd_expression"], 3)
    z = np.zeros(3)
    args = (0.5, z, z, data, np.empty(stack_size(data)), np.empty(3))
    if fn is torque_ref:  # the law by reference (flexarm.compiled.by_ref), as the integration loops pass it
        fresh.compile(tuple(types.CPointer(typeof((a,))) if a is data else typeof(a) for a in args))
    else:
        fresh(*args)
    ir = next(iter(fresh.inspect_llvm().values()))
    name = fn.py_func.__name__
    body = re.search(rf"define [^\n]*laws\d*{len(name)}{name}B[^\n]*\{{\n(.*?)\n\}}\n", ir, re.S)
    assert body is not None
    assert "NRT_incref" not in body.group(1) and "NRT_decref" not in body.group(1)


def test_breakpoints_snap_to_the_switch_and_steps_do_not_hunt_at_an_upward_jump():
    """step(t - c) switches at c itself (step(0) = 1): the breakpoint is c exactly, and a compiled run stops
    there and reads the left limit, so it needs no more steps than the downward step(c - t) pulse."""
    from flexarm import Arm, FlexibleLink, Model, simulate
    from flexarm.inputs.torques import ExpressionTorque
    from flexarm.inputs.laws import breakpoints

    times = [float(i * 0.002) for i in range(1, 60)]
    law = ExpressionTorque(["0.1" + "".join(f" + 0.1*step(t - {c!r})" for c in times)])
    assert breakpoints(law, 0.0, 0.12).tolist() == times
    model = Model(Arm(links=(FlexibleLink(length=0.3, mass_per_length=0.5, EI=20.0, modes=2, tip_mass=0.1),)))
    up = simulate(model, (0.0, 1.0), ExpressionTorque(["0.2*step(t - 0.5)"]), method="RK45-compiled")
    down = simulate(model, (0.0, 1.0), ExpressionTorque(["0.2 - 0.2*step(0.5 - t)"]), method="RK45-compiled")
    assert up.success and down.success
    assert up.attrs["steps"] <= down.attrs["steps"] + 2
