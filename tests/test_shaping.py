"""Tests for flexarm.control.shaping (ZV, ZVD and EI input shapers)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import minimize_scalar

from flexarm.control.shaping import KINDS, Shaper, ei, insensitivity, make, shape_expression, zv, zvd
from flexarm.inputs.expr import ExpressionError, parse

W0 = 2.0  # design natural frequency (rad/s)


def _k(zeta):
    return math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))


# --------------------------------------------------------------------------
# Textbook amplitudes and times
# --------------------------------------------------------------------------


def test_zv_undamped_textbook():
    s = zv(W0)
    assert s.amplitudes.tolist() == [0.5, 0.5]
    assert s.times.tolist() == [0.0, math.pi / W0]
    assert (s.kind, s.omega, s.zeta, s.duration) == ("zv", W0, 0.0, math.pi / W0)


def test_zvd_undamped_textbook():
    s = zvd(W0)
    assert s.amplitudes.tolist() == [0.25, 0.5, 0.25]
    assert s.times.tolist() == [0.0, math.pi / W0, 2 * math.pi / W0]


@pytest.mark.parametrize("zeta", [0.02, 0.05, 0.3])
def test_zv_zvd_damped_textbook(zeta):
    k = _k(zeta)
    wd = W0 * math.sqrt(1 - zeta**2)
    s = zv(W0, zeta)
    np.testing.assert_allclose(s.amplitudes, [1 / (1 + k), k / (1 + k)], rtol=1e-15)
    np.testing.assert_allclose(s.times, [0.0, math.pi / wd], rtol=1e-15)
    d = zvd(W0, zeta)
    np.testing.assert_allclose(d.amplitudes, np.array([1, 2 * k, k * k]) / (1 + k) ** 2, rtol=1e-15)
    np.testing.assert_allclose(d.times, [0.0, math.pi / wd, 2 * math.pi / wd], rtol=1e-15)
    for sh in (s, d):
        assert abs(sh.amplitudes.sum() - 1) <= 1e-15
        assert np.all(sh.amplitudes > 0)


def test_ei_undamped_closed_form():
    v = 0.05
    s = ei(W0, 0.0, v)
    assert s.amplitudes.tolist() == [(1 + v) / 4, (1 - v) / 2, (1 + v) / 4]
    assert s.times.tolist() == [0.0, math.pi / W0, 2 * math.pi / W0]


@pytest.mark.parametrize("zeta", [0.02, 0.05, 0.1])
def test_ei_damped_close_to_singhose_curve_fit(zeta):
    # Curve fits of Singhose et al. (1996) for vtol = 0.05 (t in damped periods, t3 = T_d):
    # an approximation of the exact solution. Measured: |dA| <= 4.3e-4, |dt|/T_d <= 4.1e-3.
    v = 0.05
    a1 = 0.24968 + 0.24961 * v + (0.80008 + 1.23328 * v) * zeta + (0.49599 + 3.17316 * v) * zeta**2
    a3 = 0.25149 + 0.21474 * v + (-0.83249 + 1.41498 * v) * zeta + (0.85181 - 4.90094 * v) * zeta**2
    t2 = 0.4999 + (0.46159 + 8.57843 * v) * v * zeta + (4.26169 - 108.644 * v) * v * zeta**2
    s = ei(W0, zeta, v)
    td = 2 * math.pi / (W0 * math.sqrt(1 - zeta**2))
    assert np.max(np.abs(s.amplitudes - [a1, 1 - a1 - a3, a3])) < 5e-4
    assert np.max(np.abs(s.times / td - [0.0, t2, 1.0])) < 5e-3
    assert abs(s.amplitudes.sum() - 1) <= 1e-15 and np.all(s.amplitudes > 0)


def test_make_dispatches():
    assert make("zv", W0, 0.05) == zv(W0, 0.05)
    assert make("ZVD", W0) == zvd(W0)
    assert make("ei", W0, 0.05, vtol=0.1) == ei(W0, 0.05, 0.1)
    assert KINDS == ("zv", "zvd", "ei")


# --------------------------------------------------------------------------
# Residual vibration V(omega, zeta)
# --------------------------------------------------------------------------


@pytest.mark.parametrize("zeta", [0.0, 0.05])
@pytest.mark.parametrize("design", [zv, zvd])
def test_zero_vibration_at_design(design, zeta):
    assert design(W0, zeta).residual(W0, zeta) <= 1e-12


def test_single_impulse_has_unit_vibration():
    one = Shaper(np.array([1.0]), np.array([0.0]), "none", W0, 0.05)
    assert one.residual(1.7, 0.05) == 1.0


@pytest.mark.parametrize("zeta", [0.0, 0.05])
def test_zvd_has_zero_slope_at_design(zeta):
    # One-sided differences: V of ZV has a |ω − ω0| kink (central differences would cancel).
    h = 1e-4

    def slopes(s):
        v0 = s.residual(W0, zeta)
        return (s.residual(W0 * (1 + h), zeta) - v0) / h, (v0 - s.residual(W0 * (1 - h), zeta)) / h

    zv_up, zv_down = slopes(zv(W0, zeta))
    zvd_up, zvd_down = slopes(zvd(W0, zeta))
    # measured dV/d(ω/ω0): ZV ±1.5708 (ζ = 0), ±1.4493 (ζ = 0.05); ZVD ±2.5e-4 = (π²/4) h, ±2.1e-4
    assert zv_up > 1.4 and zv_down < -1.4
    assert abs(zvd_up) < 3e-4 and abs(zvd_down) < 3e-4
    assert abs(zvd_up) < 2e-4 * abs(zv_up)


@pytest.mark.parametrize("zeta", [0.0, 0.05, 0.1, 0.2])
@pytest.mark.parametrize("vtol", [0.05, 0.1])
def test_ei_defining_properties(zeta, vtol):
    s = ei(W0, zeta, vtol)
    assert abs(s.residual(W0, zeta) - vtol) <= 1e-9
    # the design frequency is a local maximum: zero slope, V below vtol on either side
    h = 1e-4
    up, down = s.residual(W0 * (1 + h), zeta), s.residual(W0 * (1 - h), zeta)
    assert up < vtol and down < vtol
    assert abs(up - vtol) / h < 5e-4 and abs(down - vtol) / h < 5e-4
    # V vanishes at one frequency below and one above the design frequency: start at the minimum
    # of V on each side, then polish with Newton on V = |Z(ω)|, Z(ω) = Σ A_i exp(c_i ω) an entire
    # function of complex ω; a real zero of V is a zero of Z with Im ω = 0.
    c = -zeta * (s.times[-1] - s.times) + 1j * math.sqrt(1 - zeta**2) * s.times
    zeros = []
    for lo, hi in ((0.5 * W0, W0 * (1 - h)), (W0 * (1 + h), 1.6 * W0)):
        res = minimize_scalar(lambda w: s.residual(w, zeta), bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-12})
        w = complex(res.x)
        for _ in range(30):
            w -= np.sum(s.amplitudes * np.exp(c * w)) / np.sum(s.amplitudes * c * np.exp(c * w))
        assert abs(w.imag) < 1e-12 * W0
        assert lo < w.real < hi
        assert s.residual(w.real, zeta) < 1e-12
        assert abs(w.real - res.x) < 1e-6 * W0  # the minimum the search found
        zeros.append(w.real)
    if zeta == 0.0:  # cos(π ω/ω0) = −(1 − vtol)/(1 + vtol)
        r = math.acos(-(1 - vtol) / (1 + vtol)) / math.pi
        np.testing.assert_allclose(np.array(zeros) / W0, [r, 2 - r], rtol=1e-6)


def test_insensitivity_matches_residual():
    s = zvd(W0, 0.05)
    ws = np.array([[0.0, 1.0], [2.0, 3.5]])
    v = insensitivity(s, ws, 0.05)
    assert v.shape == (2, 2)
    assert v[0, 0] == pytest.approx(1.0, abs=1e-15)  # unit gain: no shaping of a static load
    for w, vi in zip(ws.ravel(), v.ravel()):
        assert vi == s.residual(w, 0.05)
    # the design damping is the default
    np.testing.assert_array_equal(insensitivity(s, ws), v)


def test_robustness_zvd_vs_zv():
    zeta = 0.02
    ws = W0 * np.linspace(0.8, 1.2, 4001)
    v_zvd = insensitivity(zvd(W0, zeta), ws, zeta)
    v_zv = insensitivity(zv(W0, zeta), ws, zeta)
    # measured: ZVD max 0.09076 (at 0.8 ω0); ZV 0.2975 at 1.2 ω0, 0.3013 at 0.8 ω0
    assert v_zvd.max() == pytest.approx(0.090757, abs=1e-6)
    assert v_zvd.max() <= 0.1
    assert zv(W0, zeta).residual(1.2 * W0, zeta) == pytest.approx(0.297497, abs=1e-6)
    assert v_zv.max() == pytest.approx(0.301259, abs=1e-6)
    assert v_zv.max() > 0.29


def test_ei_band_wider_than_zvd():
    # contiguous band around ω0 with V <= 5 %: ZVD 0.8524..1.1490, EI(0.05) 0.7952..1.2075 (×ω0)
    zeta = 0.02
    r = np.linspace(0.5, 1.5, 100001)

    def band(s):
        ok = insensitivity(s, W0 * r, zeta) <= 0.05 + 1e-12
        i = j = int(np.argmin(np.abs(r - 1)))
        while ok[i - 1]:
            i -= 1
        while ok[j + 1]:
            j += 1
        return r[i], r[j]

    lo_d, hi_d = band(zvd(W0, zeta))
    lo_e, hi_e = band(ei(W0, zeta, 0.05))
    assert (lo_d, hi_d) == pytest.approx((0.85243, 1.14898), abs=2e-5)
    assert (lo_e, hi_e) == pytest.approx((0.79515, 1.20753), abs=2e-5)
    assert lo_e < lo_d and hi_e > hi_d


# --------------------------------------------------------------------------
# Simulated damped oscillator x'' + 2ζω x' + ω² x = ω² u
# --------------------------------------------------------------------------


def _amplitude_after(shaper, omega, zeta):
    """Oscillation amplitude about the final value 1 right after the last impulse of a shaped unit step."""
    def rhs(_t, y, u):
        return [y[1], omega**2 * (u - y[0]) - 2 * zeta * omega * y[1]]

    y = np.zeros(2)
    level = 0.0
    for k in range(len(shaper.times) - 1):
        level += shaper.amplitudes[k]
        sol = solve_ivp(rhs, (shaper.times[k], shaper.times[k + 1]), y, method="DOP853",
                        rtol=1e-13, atol=1e-15, args=(level,))
        assert sol.success
        y = sol.y[:, -1]
    wd = omega * math.sqrt(1 - zeta**2)
    e, de = y[0] - 1.0, y[1]
    return math.hypot(e, (de + zeta * omega * e) / wd)


def _unshaped_amplitude(zeta):
    # step at t = 0 from rest: e = −1, e' = 0
    return 1.0 / math.sqrt(1 - zeta**2)


@pytest.mark.parametrize("zeta", [0.0, 0.05])
@pytest.mark.parametrize("design", [zv, zvd])
def test_simulated_step_has_no_residual(design, zeta):
    s = design(W0, zeta)
    ratio = _amplitude_after(s, W0, zeta) / _unshaped_amplitude(zeta)
    assert ratio < 1e-12  # required < 1e-8; measured 1.4e-15 .. 1.1e-14


@pytest.mark.parametrize("zeta", [0.0, 0.05])
@pytest.mark.parametrize("design", [zv, zvd, ei])
def test_simulated_residual_equals_v_when_frequency_is_off(design, zeta):
    s = design(W0, zeta)
    w_true = 1.2 * W0
    ratio = _amplitude_after(s, w_true, zeta) / _unshaped_amplitude(zeta)
    v = s.residual(w_true, zeta)
    assert v > 0.03  # the mismatch is real
    assert ratio == pytest.approx(v, rel=1e-10)  # required 1e-6; measured 3e-14 .. 2e-13


# --------------------------------------------------------------------------
# Convolution (several modes)
# --------------------------------------------------------------------------


def test_convolve_cancels_both_modes():
    w1, w2, zeta = 2.0, 7.0, 0.03
    s = zv(w1, zeta).convolve(zv(w2, zeta))
    assert s.kind == "zv*zv" and math.isnan(s.omega) and math.isnan(s.zeta)
    assert len(s.times) == 4 and s.times[0] == 0.0 and np.all(np.diff(s.times) > 0)
    assert abs(s.amplitudes.sum() - 1) <= 1e-15
    assert s.duration == pytest.approx(zv(w1, zeta).duration + zv(w2, zeta).duration, rel=1e-15)
    assert s.residual(w1, zeta) <= 1e-12 and s.residual(w2, zeta) <= 1e-12
    ws = np.linspace(0.5, 10, 50)
    np.testing.assert_allclose(
        insensitivity(s, ws, zeta),
        insensitivity(zv(w1, zeta), ws, zeta) * insensitivity(zv(w2, zeta), ws, zeta),
        rtol=1e-12, atol=1e-15,
    )
    assert _amplitude_after(s, w1, zeta) < 1e-9 and _amplitude_after(s, w2, zeta) < 1e-9
    with pytest.raises(ValueError, match="zeta = None"):
        s.residual(w1)


def test_zv_convolved_with_itself_is_zvd():
    s = zv(W0, 0.05).convolve(zv(W0, 0.05))
    d = zvd(W0, 0.05)
    assert (s.kind, s.omega, s.zeta) == ("zv*zv", W0, 0.05)
    np.testing.assert_array_equal(s.times, d.times)  # equal times merged
    np.testing.assert_allclose(s.amplitudes, d.amplitudes, rtol=1e-15)


# --------------------------------------------------------------------------
# apply (sampled signals)
# --------------------------------------------------------------------------


def test_apply_ramp_is_exact():
    s = zvd(W0, 0.05)
    t = np.linspace(0.0, 6.0, 601)  # contains the kink of min(t, 1)
    u = np.minimum(t, 1.0)
    out = s.apply(t, u)
    ref = sum(a * np.minimum(np.maximum(t - ti, 0.0), 1.0) for a, ti in zip(s.amplitudes, s.times))
    assert np.max(np.abs(out - ref)) < 1e-15
    assert out[0] == 0.0 and out[-1] == pytest.approx(1.0, abs=1e-15)


def test_apply_initial_and_columns():
    s = zv(W0)
    t = np.linspace(0.0, 4.0, 401)
    u = np.column_stack([np.ones_like(t), 2.0 + t])
    out = s.apply(t, u, initial=[0.0, 2.0])
    step = sum(a * (t >= ti) for a, ti in zip(s.amplitudes, s.times))
    np.testing.assert_array_equal(out[:, 0], step)
    ramp = sum(a * (2.0 + np.maximum(t - ti, 0.0)) for a, ti in zip(s.amplitudes, s.times))
    assert np.max(np.abs(out[:, 1] - ramp)) < 1e-14
    # default: held at u[0] before t[0], so a constant is unchanged
    np.testing.assert_allclose(s.apply(t, np.full_like(t, 3.0)), 3.0, rtol=1e-15)


# --------------------------------------------------------------------------
# shape_expression
# --------------------------------------------------------------------------

QUINTIC = "0.5*(10*min(t,1)^3 - 15*min(t,1)^4 + 6*min(t,1)^5)"
HOLD = "0.412*step(5 - t)"
GRID = np.linspace(-1.0, 8.0, 9001)


@pytest.mark.parametrize("text", [QUINTIC, HOLD])
@pytest.mark.parametrize("shaper", [zv(W0, 0.05), zvd(6.0, 0.02), ei(W0, 0.05), zv(W0).convolve(zvd(5.0))])
def test_shape_expression_reference(text, shaper):
    out = shape_expression(text, shaper)
    f, g = parse(text), parse(out)
    direct = sum(a * f(np.maximum(GRID - ti, 0.0)) for a, ti in zip(shaper.amplitudes, shaper.times))
    assert np.max(np.abs(g(GRID) - direct)) <= 1e-14
    assert g(-0.5) == pytest.approx(f(0.0), abs=1e-15)  # starts at f(0)


@pytest.mark.parametrize("text", [QUINTIC, HOLD])
@pytest.mark.parametrize("shaper", [zv(W0, 0.05), zvd(6.0, 0.02), ei(W0, 0.05)])
def test_shape_expression_torque(text, shaper):
    out = shape_expression(text, shaper, kind="torque")
    f, g = parse(text), parse(out)
    direct = sum(a * np.heaviside(GRID - ti, 1.0) * f(GRID - ti) for a, ti in zip(shaper.amplitudes, shaper.times))
    assert np.max(np.abs(g(GRID) - direct)) <= 1e-14
    assert np.all(g(GRID[GRID < 0]) == 0.0)  # no torque before t = 0


def test_shape_expression_text_and_names():
    s = zv(W0)
    out = shape_expression(HOLD, s)
    assert out == f"0.5*(0.412*step(5 - max(t, 0))) + 0.5*(0.412*step(5 - max(t - {math.pi / W0!r}, 0)))"
    # the language's names: t, pi, e and functions such as tan/tanh; only the variable t changes
    text = "tan(t/4) + tanh(t) + e^(-t) + exp(-t)*pi + 2.5e-1*t"
    out = shape_expression(text, s, kind="torque")
    d = f"(t - {format(s.times[1], '.17g')})"
    second = f"tan({d}/4) + tanh({d}) + e^(-{d}) + exp(-{d})*pi + 2.5e-1*{d}"
    assert out == f"0.5*step(t)*({text}) + 0.5*step(t - {format(s.times[1], '.17g')})*({second})"
    parse(out)
    with pytest.raises(ExpressionError, match="unknown name 'theta'"):
        shape_expression("theta*t", s)


def test_shape_expression_numbers_read_back_exactly():
    s = ei(W0, 0.07, 0.05)  # amplitudes and delays with all 17 digits
    out = shape_expression("t", s, kind="torque")
    for a, ti in zip(s.amplitudes[1:], s.times[1:]):
        assert f"{format(a, '.17g')}*step(t - {format(ti, '.17g')})" in out
        assert float(format(a, ".17g")) == a and float(format(ti, ".17g")) == ti


# --------------------------------------------------------------------------
# Bad arguments
# --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: zv(0.0), r"omega = 0.0 is not allowed; expected a finite natural frequency > 0 \(rad/s\)"),
        (lambda: zvd(-2.0), r"omega = -2.0 is not allowed"),
        (lambda: ei(math.inf), r"omega = inf is not allowed"),
        (lambda: zv(math.nan), r"omega = nan is not allowed"),
        (lambda: zv("fast"), r"omega = 'fast' is not allowed"),
        (lambda: zv(True), r"omega = True is not allowed"),
        (lambda: zv(W0, 1.0), r"zeta = 1.0 is not allowed; expected a damping ratio 0 <= zeta < 1"),
        (lambda: zvd(W0, -0.1), r"zeta = -0.1 is not allowed"),
        (lambda: ei(W0, math.nan), r"zeta = nan is not allowed"),
        (lambda: ei(W0, 0.05, 0.0), r"vtol = 0.0 is not allowed; expected a vibration tolerance 0 < vtol < 1"),
        (lambda: ei(W0, 0.05, 1.0), r"vtol = 1.0 is not allowed"),
        (lambda: ei(W0, 0.5, 0.5), r"zeta = 0.5 with vtol = 0.5 is not allowed for 'ei'"),
        (lambda: make("zvdd", W0), r"kind = 'zvdd' is not allowed; expected one of 'zv', 'zvd', 'ei'"),
        (lambda: make(None, W0), r"kind = None is not allowed"),
        (lambda: zv(W0).residual(-1.0), r"omega = -1.0 is not allowed"),
        (lambda: zv(W0).residual(W0, 1.2), r"zeta = 1.2 is not allowed"),
        (lambda: insensitivity(zv(W0), [1.0, -1.0]), r"omegas = .* is not allowed"),
        (lambda: shape_expression("t", zv(W0), kind="force"), r"kind = 'force' is not allowed; expected 'reference'"),
        (lambda: shape_expression("t +", zv(W0)), r"expression 't \+'"),
        (lambda: Shaper([0.5, 0.4], [0.0, 1.0], "x", 1.0, 0.0), r"amplitudes sum to 0.9"),
        (lambda: Shaper([0.5, 0.5], [0.1, 1.0], "x", 1.0, 0.0), r"times = \[0.1, 1.0\] are not allowed"),
        (lambda: Shaper([0.5, 0.5], [0.0, 0.0], "x", 1.0, 0.0), r"expected 0 first, then increasing"),
        (lambda: Shaper([1.0], [0.0, 1.0], "x", 1.0, 0.0), r"amplitudes \(1\) and times \(2\)"),
        (lambda: zv(W0).apply([0.0, 1.0, 0.5], [1, 2, 3]), r"t is not allowed; expected a 1-D array"),
        (lambda: zv(W0).apply([0.0, 1.0], [1, 2, 3]), r"u has shape \(3,\); expected \(2, ...\)"),
    ],
)
def test_bad_arguments(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_shaper_is_immutable():
    s = zv(W0)
    with pytest.raises(ValueError):
        s.amplitudes[0] = 1.0
    with pytest.raises(AttributeError):
        s.kind = "other"
    assert s == zv(W0) and hash(s) == hash(zv(W0)) and s != zvd(W0)
