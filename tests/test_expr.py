"""Tests for flexarm.inputs.expr (safe expressions of t)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from flexarm.inputs.expr import Expression, ExpressionError, as_function, parse

T = np.linspace(-2.0, 3.0, 41)
TPOS = np.linspace(0.1, 3.0, 30)


# --------------------------------------------------------------------------
# Evaluation
# --------------------------------------------------------------------------

EVAL_CASES = [
    ("1", lambda t: np.ones_like(t)),
    ("t", lambda t: t),
    ("0.5*t + 1e-3", lambda t: 0.5 * t + 1e-3),
    (".5 - 2E+1*t", lambda t: 0.5 - 20.0 * t),
    ("1. / 4", lambda t: np.full_like(t, 0.25)),
    ("pi*t", lambda t: np.pi * t),
    ("e^t", lambda t: np.e**t),
    ("1 - 2 - 3*t", lambda t: 1 - 2 - 3 * t),
    ("8 / 4 / 2 * t", lambda t: (8 / 4 / 2) * t),
    ("2*t^2", lambda t: 2 * t**2),
    ("-t^2", lambda t: -(t**2)),
    ("-t**2", lambda t: -(t**2)),
    ("(-t)^2", lambda t: t**2),
    ("2^3^t", lambda t: 2.0 ** (3.0**t)),
    ("2**t**2", lambda t: 2.0 ** (t**2)),
    ("(2^t)^2", lambda t: (2.0**t) ** 2),
    ("2^-t", lambda t: 2.0 ** (-t)),
    ("t*-2", lambda t: -2 * t),
    ("--t", lambda t: t),
    ("+t - +1", lambda t: t - 1),
    ("-(t + 1)*3", lambda t: -(t + 1) * 3),
    ("sin(t)*cos(2*t) + tan(t/3)", lambda t: np.sin(t) * np.cos(2 * t) + np.tan(t / 3)),
    ("exp(-t^2/2)", lambda t: np.exp(-(t**2) / 2)),
    ("abs(t - 1)", lambda t: np.abs(t - 1)),
    ("tanh(t) + sinh(t) - cosh(t)", lambda t: np.tanh(t) + np.sinh(t) - np.cosh(t)),
    ("sqrt(abs(t)) + log(1 + t^2)", lambda t: np.sqrt(np.abs(t)) + np.log(1 + t**2)),
    ("step(t)", lambda t: (t >= 0).astype(float)),
    ("0.412*step(1 - t)", lambda t: 0.412 * (1 - t >= 0)),
    ("ramp(t - 1)", lambda t: np.maximum(t - 1, 0)),
    ("sign(t - 0.5)", lambda t: np.sign(t - 0.5)),
    ("min(t, 1)", lambda t: np.minimum(t, 1)),
    ("max(t, -1, 2*t - 3)", lambda t: np.maximum(np.maximum(t, -1), 2 * t - 3)),
    ("min(t^2, 1, 2 - t)", lambda t: np.minimum(np.minimum(t**2, 1), 2 - t)),
    ("  sin ( t )  ", lambda t: np.sin(t)),
]


@pytest.mark.parametrize(("text", "ref"), EVAL_CASES)
def test_evaluate_matches_numpy(text, ref):
    f = parse(text)
    np.testing.assert_allclose(f(T), ref(T), rtol=1e-14, atol=1e-14)
    # scalar evaluation gives Python floats with the same values
    for t in (-1.25, 0.0, 0.7, 2.5):
        y = f(t)
        assert isinstance(y, float)
        assert y == pytest.approx(float(ref(np.array([t]))[0]), rel=1e-14, abs=1e-14)


@pytest.mark.parametrize(
    ("text", "value"),
    [
        ("-3^2", -9.0),
        ("2^3^2", 512.0),
        ("2**3**2", 512.0),
        ("(2^3)^2", 64.0),
        ("2^-1", 0.5),
        ("-2^-2", -0.25),
        ("2*3^2", 18.0),
        ("1 - 2 - 3", -4.0),
        ("12 / 3 / 2", 2.0),
        ("2 + 3*4", 14.0),
        ("(2 + 3)*4", 20.0),
        ("step(0)", 1.0),
        ("step(-1e-12)", 0.0),
        ("ramp(-3) + ramp(2)", 2.0),
        ("sign(-4) + sign(0) + sign(9)", 0.0),
        ("min(3, 1, 2)", 1.0),
        ("max(3, 1, 2)", 3.0),
        ("sqrt(16)", 4.0),
        ("log(e)", 1.0),
        ("cos(pi)", -1.0),
    ],
)
def test_constant_values(text, value):
    f = parse(text)
    assert f.is_constant()
    assert f(0.0) == pytest.approx(value, rel=1e-15, abs=1e-15)


def test_array_shapes_and_constant_broadcast():
    grid = np.arange(6.0).reshape(2, 3)
    assert parse("t^2")(grid).shape == (2, 3)
    c = parse("2*pi")(grid)
    assert c.shape == (2, 3) and c.dtype == float
    np.testing.assert_array_equal(c, np.full((2, 3), 2 * np.pi))
    assert isinstance(parse("t")(np.float64(2.0)), float)
    np.testing.assert_array_equal(parse("t + 1")([1, 2]), [2.0, 3.0])


def test_invalid_math_is_nan_quietly():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert math.isnan(parse("log(t)")(-1.0))
        assert math.isnan(parse("sqrt(t)")(-1.0))
        assert math.isinf(parse("1/t")(0.0))
        assert math.isinf(parse("1/0")(0.0))
        assert math.isnan(parse("t^0.5")(-4.0))
        y = parse("sqrt(t)")(np.array([-1.0, 4.0]))
        assert math.isnan(y[0]) and y[1] == 2.0


def test_is_constant():
    assert parse("3").is_constant()
    assert parse("sin(pi/2)*e").is_constant()
    assert not parse("t").is_constant()
    assert not parse("1 + 0*cos(t)").is_constant()


# --------------------------------------------------------------------------
# Derivatives
# --------------------------------------------------------------------------

DERIV_CASES = [
    # (expression, analytic derivative, grid)
    ("3", lambda t: 0 * t, T),
    ("t", lambda t: 1 + 0 * t, T),
    ("5*t^3 - 2*t", lambda t: 15 * t**2 - 2, T),
    ("-t^2", lambda t: -2 * t, T),
    ("sin(2*pi*t/0.5)", lambda t: 4 * np.pi * np.cos(4 * np.pi * t), T),
    ("cos(3*t)", lambda t: -3 * np.sin(3 * t), T),
    ("tan(t/2)", lambda t: 0.5 / np.cos(t / 2) ** 2, T),
    ("exp(-t^2)", lambda t: -2 * t * np.exp(-(t**2)), T),
    ("log(t)", lambda t: 1 / t, TPOS),
    ("log(1 + t^2)", lambda t: 2 * t / (1 + t**2), T),
    ("sqrt(t)", lambda t: 0.5 / np.sqrt(t), TPOS),
    ("t^(1/2)", lambda t: 0.5 / np.sqrt(t), TPOS),
    ("t^-2", lambda t: -2 * t**-3.0, TPOS),
    ("2^t", lambda t: np.log(2) * 2.0**t, T),
    ("e^(2*t)", lambda t: 2 * np.exp(2 * t), T),
    ("t^t", lambda t: t**t * (np.log(t) + 1), TPOS),
    ("(1 + t^2)^sin(t)", lambda t: (1 + t**2) ** np.sin(t) * (np.cos(t) * np.log(1 + t**2) + np.sin(t) * 2 * t / (1 + t**2)), T),
    ("1/t", lambda t: -1 / t**2, TPOS),
    ("(t + 1)/(t^2 + 1)", lambda t: ((t**2 + 1) - (t + 1) * 2 * t) / (t**2 + 1) ** 2, T),
    ("tanh(2*t)", lambda t: 2 / np.cosh(2 * t) ** 2, T),
    ("sinh(t)*cosh(t)", lambda t: np.cosh(2 * t), T),
    ("abs(t - 0.55)", lambda t: np.sign(t - 0.55), T),
    ("0.412*step(5 - t)", lambda t: 0 * t, T),
    ("sign(t - 0.55)", lambda t: 0 * t, T),
    ("3*ramp(t - 1.05)", lambda t: 3.0 * (t > 1.05), T),
    ("min(t, 1.05)", lambda t: (t < 1.05).astype(float), T),
    ("max(t^2, 1.1)", lambda t: np.where(t**2 > 1.1, 2 * t, 0.0), T),
    ("min(t^2, 1.1, 2.15 - t)", lambda t: np.where(t**2 < np.minimum(1.1, 2.15 - t), 2 * t, np.where(2.15 - t < 1.1, -1.0, 0.0)), T),
]


@pytest.mark.parametrize(("text", "ref", "grid"), DERIV_CASES)
def test_derivative_analytic(text, ref, grid):
    d = parse(text).derivative()
    np.testing.assert_allclose(d(grid), ref(grid), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(("text", "ref", "grid"), DERIV_CASES)
def test_derivative_finite_difference(text, ref, grid):
    f = parse(text)
    h = 1e-6
    fd = (f(grid + h) - f(grid - h)) / (2 * h)
    scale = 1 + np.abs(f.derivative()(grid))
    assert np.all(np.abs(f.derivative()(grid) - fd) <= 1e-6 * scale)


@pytest.mark.parametrize(("text", "ref", "grid"), DERIV_CASES)
def test_derivative_text_reparses(text, ref, grid):
    d = parse(text).derivative()
    again = parse(d.text)
    np.testing.assert_allclose(again(grid), d(grid), rtol=1e-13, atol=1e-13)
    dd = d.derivative()
    np.testing.assert_allclose(parse(dd.text)(grid), dd(grid), rtol=1e-13, atol=1e-13)


def test_second_derivative_of_sine():
    f = parse("sin(2*pi*t/0.5)")
    dd = f.derivative().derivative()
    w = 4 * np.pi
    np.testing.assert_allclose(dd(T), -(w**2) * np.sin(w * T), rtol=1e-12, atol=1e-10)
    # and it stays small: a single folded coefficient times sin(...)
    assert dd.text.count("sin") == 1 and len(dd.text) < 60


def test_second_derivatives_finite_difference():
    h = 1e-4
    for text in ["t^3*exp(-t)", "sin(t)^2", "log(2 + cos(t))", "t^t"]:
        f = parse(text)
        dd = f.derivative().derivative()
        fd = (f(TPOS + h) - 2 * f(TPOS) + f(TPOS - h)) / h**2
        np.testing.assert_allclose(dd(TPOS), fd, rtol=1e-5, atol=1e-5)


def test_derivatives_are_simplified():
    assert parse("t").derivative().text == "1"
    assert parse("7.5").derivative().text == "0"
    assert parse("3*t + 2").derivative().text == "3"
    assert parse("t^2").derivative().text == "2*t"
    assert parse("0.412*step(5 - t)").derivative().is_constant()
    assert parse("2*pi*t").derivative().text == repr(2 * math.pi)
    assert parse("t^3").derivative().derivative().derivative().text == "6"


def test_expression_constructor_and_repr():
    f = Expression("t + 1")
    assert f.text == "t + 1"
    assert repr(f) == "Expression('t + 1')"
    assert str(f) == "t + 1"


# --------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("0.4*stp(t)", "unknown function 'stp' (did you mean 'step'?) at column 5; allowed: abs, cos"),
        ("x + 1", "unknown name 'x' at column 1"),
        ("T", "unknown name 'T'"),
        ("sin", "function 'sin' must be called with parentheses at column 1"),
        ("sin()", "function 'sin' takes exactly 1 argument, got 0"),
        ("cos(t, 1)", "function 'cos' takes exactly 1 argument, got 2"),
        ("min(t)", "function 'min' takes at least 2 arguments, got 1"),
        ("max()", "function 'max' takes at least 2 arguments, got 0"),
        ("(t + 1", "missing ')' for the '(' at column 1"),
        ("sin(t", "missing ')' for the '(' at column 4"),
        ("t + 1)", "unbalanced ')' at column 6"),
        ("((t)))", "unbalanced ')' at column 6"),
        ("1 2", "unexpected number '2' at column 3"),
        ("2pi", "unexpected name 'pi' at column 2"),
        ("t(2)", "'t' is not a function"),
        ("", "empty expression"),
        ("   ", "empty expression"),
        ("1 +", "found end of expression"),
        ("*t", "found '*' at column 1"),
        ("t ** ", "found end of expression"),
        ("min(1,)", "found ')' at column 7"),
        ("1e999", "too large"),
        ("t @ 2", "unexpected character '@' at column 3"),
        ("t = 1", "unexpected character '='"),
        # malicious / Python-isms
        ("__import__('os')", "unknown function '__import__'"),
        ("__import__('os').system('ls')", "unknown function '__import__'"),
        ("t.__class__", "unexpected character '.' at column 2"),
        ("lambda: 1", "unknown name 'lambda'"),
        ("1;2", "unexpected character ';' at column 2"),
        ("eval('1')", "unknown function 'eval'"),
        ("open('x')", "unknown function 'open'"),
        ("[t]", "unexpected character '['"),
        ("t if t else 1", "unexpected name 'if'"),
        ("sin.__call__(t)", "function 'sin' must be called with parentheses"),
        ("1\n2", "unexpected number '2'"),
    ],
)
def test_parse_errors(text, fragment):
    with pytest.raises(ExpressionError) as info:
        parse(text)
    msg = str(info.value)
    assert fragment in msg
    assert msg.startswith(f"expression {text!r}: ")
    assert "\n" not in msg
    assert isinstance(info.value, ValueError)


def test_deep_nesting_is_rejected_cleanly():
    with pytest.raises(ExpressionError, match="nested too deeply"):
        parse("(" * 500 + "t" + ")" * 500)
    with pytest.raises(ExpressionError, match="nested too deeply"):
        parse("-" * 500 + "t")
    with pytest.raises(ExpressionError, match="too long or too deeply nested"):
        parse("+".join(["t"] * 1000))
    # moderate sizes are fine
    assert parse("+".join(["t"] * 100))(1.0) == 100.0
    assert parse("(" * 50 + "t" + ")" * 50)(2.0) == 2.0


def test_parse_rejects_non_strings():
    with pytest.raises(ExpressionError, match="must be a string"):
        parse(3)  # type: ignore[arg-type]


# --------------------------------------------------------------------------
# as_function
# --------------------------------------------------------------------------


def test_as_function():
    c = as_function(2)
    assert c.is_constant() and c(5.0) == 2.0
    np.testing.assert_array_equal(c(np.zeros(3)), [2.0, 2.0, 2.0])
    assert as_function(-0.25)(0.0) == -0.25
    assert as_function(np.float64(1.5))(0.0) == 1.5
    f = as_function("t^2")
    assert f(3.0) == 9.0
    assert as_function(f) is f
    assert as_function(3).derivative()(1.0) == 0.0


@pytest.mark.parametrize("value", [True, False, np.bool_(True), float("nan"), float("inf"), 10**400, None, [1.0], {"t": 1}])
def test_as_function_rejects(value):
    with pytest.raises(ExpressionError):
        as_function(value)


def test_scalar_and_array_evaluations_are_numpys_ufuncs_bit_for_bit():
    """An expression is built once into a function of t; at a float and on an array it gives what numpy's ufuncs
    give, bit for bit, inf and nan included."""
    t = np.linspace(-2.0, 3.0, 41)  # (holds t = 0)
    cases = {
        "2*sin(3*t)^2 - t/7": lambda x: np.subtract(np.multiply(2.0, np.power(np.sin(np.multiply(3.0, x)), 2.0)),
                                                   np.true_divide(x, 7.0)),
        "1/t + log(t)": lambda x: np.add(np.true_divide(1.0, x), np.log(x)),
        "-exp(-t^2)*step(t - 0.5) + max(t, 0.3, -t)": lambda x: np.add(
            np.multiply(np.negative(np.exp(np.negative(np.power(x, 2.0)))), np.heaviside(np.subtract(x, 0.5), 1.0)),
            np.maximum(np.maximum(x, 0.3), np.negative(x))),
        "(-8)^(1/3) + t*0": lambda x: np.add(np.power(-8.0, np.true_divide(1.0, 3.0)), np.multiply(x, 0.0)),
    }
    with np.errstate(all="ignore"):
        for text, ufuncs in cases.items():
            e = Expression(text)
            ref = ufuncs(t)
            np.testing.assert_array_equal(e(t), ref, err_msg=text)
            np.testing.assert_array_equal([e(float(x)) for x in t], ref, err_msg=text)
            np.testing.assert_array_equal(e.derivative()(t), [e.derivative()(x) for x in t.tolist()])
    assert Expression("1/t")(0.0) == np.inf and np.isnan(Expression("log(t)")(-1.0))
