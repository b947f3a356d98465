"""The exact (slope-angle) beam kinematics: kernel against an independent Lagrangian, invariants, limits.

The comparison with converged Exudyn ANCF at large deflection is in tests/test_peer.py.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import quad

from flexarm.analysis.linear import linearize
from flexarm.description import Arm, DescriptionError, FlexibleLink, RigidLink
from flexarm.equations.model import Model
from flexarm.reduction.reductors import AIM, TGM
from flexarm.inputs.torques import ExpressionTorque, PrescribedMotion
from flexarm.simulation.inverse import inverse_dynamics
from flexarm.simulation.simulate import initial_state, simulate

from oracle import centreline, lagrangian_terms

FLEX = dict(length=0.5, mass_per_length=0.2, EI=1.0, hub_inertia=0.1)


def deluca(kinematics: str = "exact", modes: int = 3, gravity: float = 0.0, slope: bool = True) -> Arm:
    """De Luca & Siciliano's two flexible links (shared reference values)."""
    return Arm(links=(FlexibleLink(**FLEX, modes=modes, tip_mass=1.0),
                      FlexibleLink(**FLEX, modes=modes, tip_mass=0.1, tip_inertia=5e-4)),
               gravity=gravity, tip_slope_coupling=slope, beam_kinematics=kinematics)


ARMS = {
    "two flexible, gravity": lambda: deluca(gravity=9.81),
    "two flexible, no slope coupling": lambda: deluca(slope=False, modes=2),
    "flexible-rigid-flexible": lambda: Arm(links=(
        FlexibleLink(**FLEX, modes=4, tip_mass=0.5), RigidLink(length=0.3, mass=0.5, com=0.1, tip_mass=0.2,
                                                               tip_inertia=1e-3),
        FlexibleLink(**FLEX, modes=1, tip_mass=0.1, tip_inertia=5e-4)), gravity=9.81, beam_kinematics="exact"),
    "one link, 8 modes": lambda: Arm(links=(FlexibleLink(**FLEX, modes=8, tip_mass=0.2),), gravity=9.81,
                                     beam_kinematics="exact"),
}


def large_state(model: Model, rng, slope: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """A random moving state whose flexible links bend to a largest slope angle |ψ| = ``slope`` (rad)."""
    q = rng.normal(size=model.n_q)
    qd = rng.normal(size=model.n_q)
    x = np.linspace(0.0, 1.0, 201)
    for ld in model.flexible:
        e = q[ld.modal] / np.arange(1, ld.n_modes + 1) ** 2
        psi = e @ ld.modes.shape(x * ld.link.length, 1)
        q[ld.modal] = e * slope / np.abs(psi).max()
        qd[ld.modal] /= np.arange(1, ld.n_modes + 1)
    return q, qd


@pytest.mark.parametrize("name", list(ARMS))
def test_kernel_equals_the_lagrangian_of_the_mass_points(name):
    """M, c, g of the compiled kernel against differentiating the positions of the mass points, with the links
    bent to slope angles of 0.3 and 1 rad (|w|/L up to about 0.6)."""
    model = Model(ARMS[name]())
    rng = np.random.default_rng(7)
    for slope in (0.3, 1.0):
        q, qd = large_state(model, rng, slope)
        ref = lagrangian_terms(model, q, qd)
        M = model.mass_matrix(q)
        np.testing.assert_allclose(M, ref.M, atol=1e-13 * np.abs(M).max())
        c = model.velocity_terms(q, qd)
        np.testing.assert_allclose(c, ref.c, atol=1e-9 * np.abs(c).max())
        if model.arm.gravity:
            g = model.gravity_terms(q)
            np.testing.assert_allclose(g, ref.g, atol=1e-13 * np.abs(g).max())
            assert model.energy(q, qd)["gravity"] == pytest.approx(ref.V_gravity, abs=1e-13)
        np.testing.assert_allclose(model.tip_position(q), ref.tip, atol=1e-14)
        assert np.all(np.linalg.eigvalsh(M) > 0)


def test_second_order_kernel_equals_its_lagrangian_too():
    """The same oracle with the second-order centreline checks the modal-tensor kernel."""
    model = Model(deluca("second-order", gravity=9.81))
    q, qd = large_state(model, np.random.default_rng(3), 0.2)
    ref = lagrangian_terms(model, q, qd)
    np.testing.assert_allclose(model.mass_matrix(q), ref.M, atol=1e-13)
    c = model.velocity_terms(q, qd)
    np.testing.assert_allclose(c, ref.c, atol=1e-10 * np.abs(c).max())


def test_centreline_is_the_integral_of_the_slope_angle():
    """Tip position and deflection outputs: ∫₀ᴸ (cos ψ, sin ψ) by adaptive quadrature; the output map's
    kinematics equals the kernel's end effector."""
    model = Model(deluca())
    q, _ = large_state(model, np.random.default_rng(11), 0.8)
    ld = model.flexible[1]
    e = q[ld.modal]

    def psi(x):
        return float(e @ ld.modes.shape([x], 1)[:, 0])

    ux = quad(lambda x: np.cos(psi(x)), 0, 0.5, epsabs=1e-14, epsrel=1e-14, limit=200)[0]
    wy = quad(lambda x: np.sin(psi(x)), 0, 0.5, epsabs=1e-14, epsrel=1e-14, limit=200)[0]
    assert model.tip_deflection(q, 2) == pytest.approx(wy, abs=1e-14)
    assert abs(model.tip_deflection(q, 2) / 0.5) > 0.2  # a large deflection
    # the tip is exactly one arc length of centreline from the root: a chord shorter than L
    assert ux**2 + wy**2 < 0.5**2
    np.testing.assert_allclose(model.points(q, [(2, 0.5)])[1][0], model.tip_position(q), atol=1e-15)
    # inextensible: the points of a link are one arc length apart along the centreline
    x = np.linspace(0, 0.5, 2001)
    p = model.points(q, [(1, xk) for xk in x])[1]
    assert np.sum(np.hypot(*np.diff(p, axis=0).T)) == pytest.approx(0.5, rel=1e-6)
    # strain is the exact curvature ψ' = Σ φ'' e
    strain = model.strain(q, 2, [0.1], 1e-3)
    assert strain[0] == pytest.approx(-1e-3 * float(e @ ld.modes.shape([0.1], 2)[:, 0]), rel=1e-14)


def test_at_rest_the_exact_model_is_the_linear_model():
    """M(0) is the linear model's to round-off; so is the linearization at rest without gravity; with
    gravity the second-order and exact linearizations agree to second order in the sag."""
    ex = Model(deluca())
    lin = Model(dataclasses.replace(deluca("second-order"), geometric_stiffening=False))
    q0 = np.zeros(ex.n_q)
    q0[:2] = (0.4, -0.7)
    np.testing.assert_allclose(ex.mass_matrix(q0), lin.mass_matrix(q0), atol=1e-15)
    a, b = linearize(ex, [0.4, -0.7]), linearize(lin, [0.4, -0.7])
    np.testing.assert_allclose(a.A, b.A, atol=1e-12 * np.abs(b.A).max())
    np.testing.assert_allclose(a.B, b.B, atol=1e-12 * np.abs(b.B).max())
    # under gravity or a spin the operating point is deflected: the two beams' linear models differ by
    # the square of that deflection (De Luca's links, EI = 1 N m², sag by 1.6 % of L at g = 0.2 m/s²)
    diff = []
    for g in (0.2, 0.1):
        a, b = linearize(Model(deluca(gravity=g)), [0.4, -0.7]), linearize(Model(deluca("second-order", gravity=g)),
                                                                              [0.4, -0.7])
        diff.append(np.abs(a.A - b.A).max() / np.abs(b.A).max())
    assert diff[0] / diff[1] == pytest.approx(4.0, rel=0.05), diff
    with_g = linearize(Model(deluca(gravity=0.2)), [0.4, -0.7])
    assert np.abs(with_g.A - linearize(lin, [0.4, -0.7]).A).max() > 1e-3  # gravity does stiffen


def test_energy_is_conserved_at_large_deflection():
    """No damping, no input, gravity on, released bent to |w|/L ≈ 0.25: total energy constant to 1e-8."""
    model = Model(deluca(gravity=2.0, modes=2))
    y0 = initial_state(model, theta=[0.3, -0.5], omega=[1.0, -2.0], modal={1: [0.05, 0.0], 2: [0.04, 0.0]})
    assert max(abs(float(model.tip_deflection(y0[: model.n_q], j))) for j in (1, 2)) / 0.5 > 0.2
    res = simulate(model, (0, 1.5), None, y0=y0, method="DOP853", rtol=1e-12, atol=1e-14,
                   t_eval=np.linspace(0, 1.5, 31))
    assert res.success
    E = res.energy()["total"]
    scale = res.energy()["kinetic"].max()
    assert np.abs(E - E[0]).max() <= 1e-8 * scale
    assert res.max_deflection_ratio > 0.2
    assert not res.warnings  # the exact beam has no small-deflection limit


def _bang_bang(scale: float, kinematics: str) -> np.ndarray:
    law = ExpressionTorque([f"{0.06 * scale}*(1 - 2*step(t - 0.5) + step(t - 1))",
                            f"{0.02 * scale}*(1 - 2*step(t - 0.5) + step(t - 1))"])
    res = simulate(Model(deluca(kinematics, modes=3)), (0, 2.0), law, method="DOP853-compiled", rtol=1e-11,
                   atol=1e-14, t_eval=np.linspace(0, 2.0, 401))
    assert res.success
    return np.vstack([res.theta[0], res.tip_deflection(1), res.tip_deflection(2)])


def test_exact_and_second_order_differ_by_the_square_of_the_amplitude():
    """The two beams agree to second order: their difference relative to the signal's range falls as the
    amplitude squared (×¼ per halving of the torques)."""
    rel = []
    for scale in (1.0, 0.5, 0.25):
        a, b = _bang_bang(scale, "exact"), _bang_bang(scale, "second-order")
        rel.append(np.sqrt(np.mean((a - b) ** 2, axis=1)) / np.ptp(a, axis=1))
    rel = np.array(rel)
    ratios = rel[:-1] / rel[1:]
    assert np.all((ratios > 3.6) & (ratios < 4.4)), ratios
    assert rel[0, 0] > 1e-4  # visible at the full torques (|w|/L = 3.5 %)


def test_reductions_and_inverse_dynamics_of_the_exact_model():
    """TGM(2) and AIM(2 of 3) of the exact model follow the 3-mode exact model more closely than the same
    reductions of the second-order model do (they carry the exact geometry); prescribed motion returns
    torques that reproduce it in forward simulation."""
    law = ExpressionTorque(["0.06*(1 - 2*step(t - 0.5) + step(t - 1))", "0.02*(1 - 2*step(t - 0.5) + step(t - 1))"])
    t = np.linspace(0, 1.2, 241)

    def signals(model):
        r = simulate(model, (0, 1.2), law, method="DOP853-compiled", rtol=1e-8, atol=1e-11, t_eval=t)
        assert r.success
        return r, np.vstack([r.theta[0], r.tip_deflection(1)])

    full = Model(deluca(modes=3))
    ref, s_ref = signals(full)
    assert ref.max_deflection_ratio > 0.03
    for reductor in (TGM(2), AIM(2, 3)):
        err = {}
        for kin in ("exact", "second-order"):
            res, s = signals(reductor.reduce(Model(deluca(kin, modes=3))))
            err[kin] = np.sqrt(np.mean((s - s_ref) ** 2, axis=1)) / np.ptp(s_ref, axis=1)
        assert np.all(err["exact"] < err["second-order"]) and np.all(err["exact"] < 2e-3), (reductor, err)
    # a reduced model's tip deflection is ∫ sin ψ of its own modes
    tgm = TGM(2).reduce(full)
    res, _ = signals(tgm)
    q_t, _ = tgm.coordinates(res.y[:, 100])
    assert res.tip_deflection(1)[100] == pytest.approx(float(full.tip_deflection(q_t, 1)), abs=1e-15)
    motion = PrescribedMotion(["0.5*sin(2*pi*t)", "0.8*sin(4*pi*t)"])
    model = Model(deluca(modes=2))
    t = np.linspace(0, 0.5, 501)
    inv = inverse_dynamics(model, (0, 0.5), motion, method="DOP853", rtol=1e-11, atol=1e-13, t_eval=t)
    assert inv.success and inv.max_deflection_ratio > 0.02
    from scipy.interpolate import CubicSpline

    spline = CubicSpline(inv.t, inv.tau, axis=1)
    fwd = simulate(model, (0, 0.5), lambda tt, th, om: spline(tt), y0=inv.y[:, 0], method="DOP853", rtol=1e-11,
                   atol=1e-13, t_eval=t)
    np.testing.assert_allclose(fwd.theta, motion.theta(t), atol=2e-6)


def test_beam_kinematics_is_checked():
    with pytest.raises(DescriptionError, match="beam_kinematics.*expected one of 'second-order', 'exact'"):
        deluca("third-order")
    with pytest.raises(DescriptionError, match="beam_kinematics.*needs geometric_stiffening = true"):
        dataclasses.replace(deluca("second-order"), beam_kinematics="exact", geometric_stiffening=False)
    arm = Arm.from_dict({"beam_kinematics": "exact", "links": [{"type": "flexible", **FLEX, "modes": 2}]})
    assert arm.centreline == "exact" and Arm.from_dict(arm.to_dict()) == arm
    assert dataclasses.replace(arm, beam_kinematics="second-order", geometric_stiffening=False).centreline == "linear"


def test_compiled_and_scipy_paths_share_one_divergence_test():
    """A very flexible exact-beam link bent to |w|/L ≈ 0.6 is inside the exact model's range on both paths (they
    agree to the tolerance); a second-order link driven as hard leaves its range, and both paths stop there at
    the same time with the same message (kernel.divergence_margin)."""
    flex = dict(length=0.5, mass_per_length=0.2, EI=0.05, modes=3, hub_inertia=0.1, tip_mass=0.1)
    exact = Model(Arm(links=(FlexibleLink(**flex),), beam_kinematics="exact"))
    runs = [simulate(exact, (0, 1.0), [0.5], method=m, rtol=1e-8, atol=1e-10, t_eval=np.linspace(0, 1, 11))
            for m in ("auto", "DOP853")]
    assert all(r.success for r in runs) and runs[0].max_deflection_ratio > 0.5
    np.testing.assert_allclose(runs[0].y, runs[1].y, atol=1e-6 * np.abs(runs[1].y).max())
    second = Model(Arm(links=(FlexibleLink(**flex),), beam_kinematics="second-order"))
    stops = [simulate(second, (0, 5.0), [5.0], method=m, rtol=1e-8, atol=1e-10) for m in ("auto", "DOP853")]
    for r in stops:
        assert not r.success and r.message.startswith("diverged at t = ") and "1×L" in r.message
    assert stops[0].t[-1] == pytest.approx(stops[1].t[-1], rel=0.02)
    assert abs(float(second.tip_deflection(stops[0].q[-1], 1))) / 0.5 >= 0.99


@pytest.mark.parametrize("kinematics", ["second-order", "exact"])
def test_deflection_is_the_centreline_and_the_kernels_points(kinematics):
    """model.deflection (the kernel's transverse-only pass) equals the independent centreline of tests/oracle.py,
    and bit for bit the transverse coordinate of model.points; one state and many give the same values."""
    model = Model(deluca(kinematics, modes=4))
    rng = np.random.default_rng(3)
    Q = np.zeros((50, model.n_q))
    Q[:, model.n_joints:] = 0.02 * rng.normal(size=(50, model.n_q - model.n_joints))
    for ld in model.flexible:
        x = np.linspace(0.0, ld.link.length, 9)
        w = model.deflection(Q, ld.index + 1, x)
        _, w_ref = centreline(ld.modes, Q[:, ld.modal], x, kinematics)
        assert np.abs(w_ref).max() > 1e-3  # deflected
        np.testing.assert_allclose(w, w_ref, rtol=0, atol=1e-13 * np.abs(w_ref).max())
        local, _ = model.points(Q, [(ld.index + 1, xk) for xk in x])
        np.testing.assert_array_equal(w, local[..., 1])
        np.testing.assert_array_equal(model.deflection(Q[7], ld.index + 1, x), w[7])
        np.testing.assert_array_equal(w[:, -1], model.tip_deflection(Q, ld.index + 1))

