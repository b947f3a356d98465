"""Equations of motion and simulation, tested by physics: energy, textbook limits, frequencies."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from flexarm.description import Arm, FlexibleLink, RigidLink
from flexarm.equations.model import Model
from flexarm.modes.beam import frequency_roots
from flexarm.inputs.torques import ExpressionTorque, PDController, PrescribedMotion
from flexarm.simulation.inverse import inverse_dynamics
from flexarm.simulation.simulate import initial_state, simulate

from oracle import node_sum_terms

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def seed000(**kw) -> Arm:
    return Arm.from_toml(EXAMPLES / "seed000_rigid_flexible.toml").replace(**kw)


def seed002(**kw) -> Arm:
    return Arm.from_toml(EXAMPLES / "seed002_two_flexible.toml").replace(**kw)


def mixed_arm(n_links: int, modes: int, rng) -> Arm:
    links = []
    for i in range(n_links):
        if i % 2 == 1 or n_links == 1:
            links.append(FlexibleLink(length=0.3 + 0.2 * rng.random(), mass_per_length=0.5 + rng.random(),
                                      EI=10 + 40 * rng.random(), modes=modes, hub_inertia=1e-3,
                                      tip_mass=0.2 * rng.random(), tip_inertia=1e-4,
                                      mode_shapes=("clamped-mass", "clamped-body", "clamped-free")[i % 3]))
        else:
            links.append(RigidLink(length=0.3, mass=0.5, com=0.12, inertia=0.02, hub_inertia=2e-3,
                                   tip_mass=0.3, tip_inertia=2e-4))
    return Arm(links=tuple(links), gravity=9.81)


def random_state(model: Model, rng, defl: float = 0.01):
    q = rng.uniform(-np.pi, np.pi, model.n_q)
    q[model.n_joints:] = defl * rng.normal(size=model.n_q - model.n_joints)
    qd = rng.normal(size=model.n_q)
    return q, qd


@pytest.mark.parametrize("n_links,modes", [(1, 1), (2, 3), (3, 2), (4, 5)])
def test_mass_matrix_symmetric_positive_definite(n_links, modes):
    rng = np.random.default_rng(n_links * 10 + modes)
    model = Model(mixed_arm(n_links, modes, rng))
    for _ in range(20):
        q, _ = random_state(model, rng, defl=0.05)
        M = model.mass_matrix(q)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0


@pytest.mark.parametrize("n_links,modes", [(1, 1), (1, 10), (2, 4), (3, 7), (4, 10), (6, 3), (10, 1), (10, 5)])
@pytest.mark.parametrize("stiffening", [True, False])
@pytest.mark.parametrize("slope", [True, False])
def test_kernel_equals_node_sum_oracle(n_links, modes, stiffening, slope):
    """The modal-tensor kernel equals the Gauss-node sums (tests/oracle.py) to round-off."""
    rng = np.random.default_rng(n_links + modes)
    arm = mixed_arm(n_links, modes, rng).replace(geometric_stiffening=stiffening, tip_slope_coupling=slope)
    model = Model(arm)
    for _ in range(3):
        q, qd = random_state(model, rng)
        ref = node_sum_terms(model, q, qd)
        M, h = model.forces(q, qd)
        h_ref = ref.c + model.D @ qd + model.K @ q + ref.g
        assert np.abs(M - ref.M).max() <= 1e-13 * np.abs(ref.M).max()
        assert np.abs(h - h_ref).max() <= 1e-13 * np.abs(h_ref).max()
        assert np.abs(model.velocity_terms(q, qd) - ref.c).max() <= 1e-13 * np.abs(ref.c).max()
        assert np.abs(model.gravity_terms(q) - ref.g).max() <= 1e-13 * np.abs(ref.g).max()
        assert abs(model.energy(q, qd)["gravity"] - ref.V_gravity) <= 1e-13 * abs(ref.V_gravity)
        np.testing.assert_allclose(model.tip_position(q), ref.tip, rtol=0, atol=1e-14 * np.abs(ref.tip).max())
        tau = rng.normal(size=model.n_joints)
        a_ref = np.linalg.solve(ref.M, model.generalized_force(tau) - h_ref)
        assert np.abs(model.accelerations(q, qd, tau) - a_ref).max() <= 1e-9 * np.abs(a_ref).max()



@pytest.mark.parametrize("n", [1, 3, 10])
def test_packed_foreshortening_tensor_holds_each_entry_once(n):
    """T_kalb = ∫G_ka G_lb dμ is stored once per pair k ≤ a (kernel.pack_t), every entry where t_index says."""
    from flexarm.equations import kernel as kn

    rng = np.random.default_rng(n)
    G = rng.normal(size=(7, n, n))
    G = G + G.transpose(0, 2, 1)  # the cumulative slope Gram at 7 nodes: symmetric
    T = np.einsum("k,kab,kcd->abcd", rng.uniform(0.1, 1.0, 7), G, G)
    packed, index = kn.pack_t(T), kn.t_index(n)
    assert packed.size == index.shape[0] == n * n * (n + 1) // 2 * n
    np.testing.assert_array_equal(packed, T[tuple(index.T)])
    assert np.all(index[:, 0] <= index[:, 1])  # k ≤ a only; T[a, k, l, b] is the same entry
    assert len({tuple(r) for r in index}) == packed.size


def test_rigid_two_link_matches_textbook():
    m1, l1, lc1, I1 = 1.2, 0.5, 0.2, 0.08  # I about the joint
    m2, l2, lc2, I2 = 0.7, 0.4, 0.15, 0.03
    mt, g = 0.3, 9.81  # motor at the end of link 1
    arm = Arm(links=(RigidLink(length=l1, mass=m1, com=lc1, inertia=I1, tip_mass=mt),
                     RigidLink(length=l2, mass=m2, com=lc2, inertia=I2)), gravity=g)
    model = Model(arm)
    rng = np.random.default_rng(3)
    for _ in range(10):
        th = rng.uniform(-3, 3, 2)
        w = rng.normal(size=2)
        c2, s2 = np.cos(th[1]), np.sin(th[1])
        Mref = np.array([[I1 + I2 + (m2 + mt) * l1**2 + 2 * m2 * l1 * lc2 * c2, I2 + m2 * l1 * lc2 * c2],
                         [I2 + m2 * l1 * lc2 * c2, I2]])
        hh = m2 * l1 * lc2 * s2
        cref = np.array([-hh * (2 * w[0] * w[1] + w[1] ** 2), hh * w[0] ** 2])
        gref = np.array([(m1 * lc1 + (m2 + mt) * l1) * g * np.cos(th[0]) + m2 * lc2 * g * np.cos(th[0] + th[1]),
                         m2 * lc2 * g * np.cos(th[0] + th[1])])
        M, h = model.forces(th, w)
        np.testing.assert_allclose(M, Mref, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(h, cref + gref, rtol=1e-12, atol=1e-13)


def _energy(res):
    E = res.energy()["total"]
    return E


def test_energy_conserved_without_damping_or_input():
    model = Model(seed000().with_modes(2))
    y0 = initial_state(model, omega=[1.0, -2.0], modal={2: [2e-3, -1e-4]})
    res = simulate(model, (0, 2), None, y0=y0, method="DOP853-compiled", rtol=1e-12, atol=1e-14,
                   t_eval=np.linspace(0, 2, 41))
    assert res.success
    E = _energy(res)
    assert np.abs(E - E[0]).max() <= 1e-8 * E[0]
    assert np.abs(res.work_in).max() == 0.0


def test_work_equals_energy_gained_with_torques_and_damping():
    arm = seed002(gravity=9.81)
    links = list(arm.links)
    links[1] = links[1].__class__(**{**{f: getattr(links[1], f) for f in
                                       ("length", "mass_per_length", "EI", "modes", "hub_inertia", "tip_mass")},
                                    "kelvin_voigt": 1e-3, "damping_ratio": 0.02})
    links[0] = dataclasses.replace(links[0], joint_damping=0.05)  # viscous friction at joint 1
    model = Model(arm.replace(links=tuple(links)))
    assert model.D[0, 0] == 0.05
    law = ExpressionTorque(["2*sin(3*t)", "0.5*step(t - 0.2)"])
    res = simulate(model, (0, 1), law, method="DOP853-compiled", rtol=1e-12, atol=1e-14, t_eval=np.linspace(0, 1, 21))
    assert res.success
    E = _energy(res)
    gained = E - E[0]
    balance = res.work_in - res.dissipated
    assert res.dissipated[-1] > 1e-6  # damping did work
    assert np.abs(gained - balance).max() <= 1e-8 * np.abs(res.work_in).max()


def test_fixed_hub_link_vibrates_at_its_natural_frequencies():
    link = FlexibleLink(length=0.3, mass_per_length=0.4865, EI=26.055, modes=4, tip_mass=0.5, hub_inertia=0.138)
    model = Model(Arm(links=(link,)))
    bm = model.links[0].modes
    # linear elastic block at rest: M_ee = I (mass-normalized modes), K = diag(ω²)
    M = model.mass_matrix(np.zeros(model.n_q))
    np.testing.assert_allclose(M[1:, 1:], np.eye(4), atol=1e-12)
    lam = np.sqrt(np.linalg.eigvals(np.linalg.solve(M[1:, 1:], model.K[1:, 1:])).real)
    np.testing.assert_allclose(np.sort(lam), bm.omega, rtol=1e-12)
    a = 0.5 / (0.4865 * 0.3)
    np.testing.assert_allclose(bm.lam, frequency_roots(4, a), rtol=1e-14)
    # and in time: hub held still, released from mode-1 shape, period 2π/ω1
    motion = PrescribedMotion([0.0])
    y0 = initial_state(model, modal={1: [1e-4]})
    T1 = 2 * np.pi / bm.omega[0]
    t = np.linspace(0, 5 * T1, 2001)
    res = inverse_dynamics(model, (0, t[-1]), motion, y0=y0, method="DOP853", rtol=1e-11, atol=1e-15, t_eval=t)
    w = res.tip_deflection(1)
    np.testing.assert_allclose(w, 1e-4 * bm.tip_value[0] * np.cos(bm.omega[0] * t), atol=1e-9 * bm.tip_value[0])
    # the joint torque holding the hub balances the root bending moment: τ = −EI w''(0)
    np.testing.assert_allclose(res.tau[0], -model.root_moment(res.q, 1), rtol=1e-6, atol=1e-9)


def test_static_gravity_deflection_converges_to_cantilever_formula():
    rho, EI, L, P, g = 0.4865, 26.055, 0.3, 0.5, 9.81
    exact = P * g * L**3 / (3 * EI) + rho * g * L**4 / (8 * EI)
    errors = []
    for n in (1, 2, 4, 8):
        link = FlexibleLink(length=L, mass_per_length=rho, EI=EI, modes=n, tip_mass=P)
        model = Model(Arm(links=(link,), gravity=g))
        q = np.zeros(model.n_q)
        # static equilibrium of the elastic rows at θ = 0: K e + g_e(e) = 0 (gravity is linear in e here)
        ge = model.gravity_terms(q)[1:]
        e = np.linalg.solve(model.K[1:, 1:], -ge)
        q[1:] = e
        np.testing.assert_allclose(model.K[1:, 1:] @ e + model.gravity_terms(q)[1:], 0, atol=1e-12)
        errors.append(abs(-model.tip_deflection(q, 1) - exact) / exact)
    assert errors[0] < 2e-3
    assert all(b < a for a, b in zip(errors, errors[1:]))
    assert errors[-1] < 1e-5


# ---------------------------------------------------------------- centrifugal stiffening
# shared/reference: first flapwise frequency of a rotating uniform cantilever (Hamza-Cherif & Houmat)
FLAP = {2: 4.1373, 4: 5.5850, 6: 7.3603, 8: 9.2568, 10: 11.2023}
OMEGA0 = 3.516015


def spinning_frequency_squared(model: Model, rate: float) -> float:
    """Lowest in-plane ω² of the link spun at constant rate (hub prescribed), linearized at e = 0."""
    n = model.n_q
    q = np.zeros(n)
    qd = np.zeros(n)
    qd[0] = rate
    M, _ = model.forces(q, qd)
    h = 1e-6
    Kc = np.zeros((n - 1, n - 1))
    Cc = np.zeros((n - 1, n - 1))
    for j in range(1, n):
        dq = np.zeros(n)
        dq[j] = h
        Kc[:, j - 1] = (model.forces(q + dq, qd)[1] - model.forces(q - dq, qd)[1])[1:] / (2 * h)
        Cc[:, j - 1] = (model.forces(q, qd + dq)[1] - model.forces(q, qd - dq)[1])[1:] / (2 * h)
    assert np.abs(Cc).max() < 1e-6  # no gyroscopic coupling at linear order for in-plane bending
    w2 = np.linalg.eigvals(np.linalg.solve(M[1:, 1:], Kc)).real
    return float(np.min(w2))


@pytest.mark.parametrize("mu", sorted(FLAP))
def test_in_plane_frequency_follows_southwell_with_published_stiffening(mu):
    rho, EI, L = 1.0, 1.0, 1.0  # dimensionless: ω* = ω, μ = Ω
    errors = []
    for n in (4, 8, 12):
        link = FlexibleLink(length=L, mass_per_length=rho, EI=EI, modes=n, mode_shapes="clamped-free")
        w2 = spinning_frequency_squared(Model(Arm(links=(link,))), float(mu))
        # inextensible in-plane bending: ω_in*² = ω_flap*² − μ², so ω_flap* = sqrt(ω_in*² + μ²)
        errors.append(abs(np.sqrt(w2 + mu**2) - FLAP[mu]) / FLAP[mu])
    assert errors[-1] < 2e-5  # the table has 5 significant digits
    assert errors[0] >= errors[-1]
    # Southwell: ω_in² = ω0² + (κ − 1) Ω² with κ = (ω_flap² − ω0²)/Ω²; κ − 1 > 0 means no spin softening
    kappa = (w2 + mu**2 - OMEGA0**2) / mu**2
    assert kappa - 1 == pytest.approx((FLAP[mu] ** 2 - OMEGA0**2) / mu**2 - 1, abs=1e-3)
    assert w2 > OMEGA0**2
    # the plain linear model (no foreshortening) spin-softens: ω² = ω0² − Ω² (unstable beyond μ = ω0)
    plain = Model(Arm(links=(link,), geometric_stiffening=False))
    assert spinning_frequency_squared(plain, float(mu)) == pytest.approx(OMEGA0**2 - mu**2, abs=2e-5 * OMEGA0**2)


def test_inverse_dynamics_torques_reproduce_the_motion():
    model = Model(seed002())
    motion = PrescribedMotion(["1*sin(2*pi*t/1)", "1*sin(2*pi*t/0.5)"])
    t = np.linspace(0, 0.5, 1001)
    inv = inverse_dynamics(model, (0, 0.5), motion, method="DOP853", rtol=1e-11, atol=1e-13, t_eval=t)
    assert inv.success
    spline = CubicSpline(inv.t, inv.tau, axis=1)
    fwd = simulate(model, (0, 0.5), lambda tt, th, om: spline(tt), y0=inv.y[:, 0], method="DOP853",
                   rtol=1e-11, atol=1e-13, t_eval=t)
    assert fwd.success
    np.testing.assert_allclose(fwd.theta, motion.theta(t), atol=2e-7)
    for j in (1, 2):
        np.testing.assert_allclose(fwd.tip_deflection(j), inv.tip_deflection(j), atol=2e-8)


def test_pd_controller_settles_at_target():
    model = Model(seed000(gravity=0.0).with_modes(2))
    arm_d = seed000()
    law = PDController(target=[0.5, -0.3], kp=[20.0, 10.0], kd=[5.0, 3.0])
    res = simulate(Model(arm_d.with_modes(2).replace(links=(arm_d.links[0], FlexibleLink(
        **{**{f: getattr(arm_d.links[1], f) for f in ("length", "mass_per_length", "EI", "hub_inertia", "tip_mass")},
           "modes": 2, "kelvin_voigt": 1e-3})))), (0, 8), law, method="Radau", rtol=1e-8, atol=1e-10,
        t_eval=np.linspace(0, 8, 81))
    assert res.success and model.n_q == 4
    np.testing.assert_allclose(res.theta[:, -1], [0.5, -0.3], atol=1e-4)
    assert abs(res.tip_deflection(2)[-1]) < 1e-6


def test_physical_initial_deflection_is_projected_on_the_modes():
    model = Model(seed000().with_modes(4))
    bm = model.links[1].modes
    c = np.array([2e-3, -4e-4, 1e-4, 0.0])
    w0 = lambda x: c @ bm.shape(x)  # noqa: E731 - a deflection inside the modal space
    y0 = initial_state(model, deflection={2: w0})
    np.testing.assert_allclose(y0[2:6], c, rtol=1e-10, atol=1e-15)
    # a uniform offset (seed 002 eq. 13) is fitted in the mass inner product: the residual is
    # orthogonal to every mode (beam and tip body)
    y1 = initial_state(model, deflection={2: 1e-3})
    x, w = bm.quadrature.x, bm.quadrature.w
    resid = 1e-3 - y1[2:6] @ bm.shape(x)
    resid_tip = 1e-3 - y1[2:6] @ bm.tip_value
    inner = bm.shape(x) @ (bm.mass_per_length * w * resid) + bm.tip.mass * bm.tip_value * resid_tip
    assert np.abs(inner).max() < 1e-12 * 1e-3


def test_divergence_and_large_deflection_are_reported():
    floppy = FlexibleLink(length=1.0, mass_per_length=0.1, EI=0.05, modes=2, tip_mass=0.05)
    model = Model(Arm(links=(floppy,)))
    with pytest.warns(RuntimeWarning, match="small-deflection"):
        res = simulate(model, (0, 5), [2.0], method="RK45", t_eval=np.linspace(0, 5, 501))
    assert not res.success
    assert "diverged at t =" in res.message
    assert 0 < res.t[-1] < 5 and res.y.shape[1] == res.t.size  # what was computed is kept
    assert res.max_deflection_ratio > 0.05 and res.warnings


@pytest.mark.parametrize("stiffening", [True, False])
def test_complex_step_jacobian_matches_finite_differences(stiffening):
    rng = np.random.default_rng(7)
    model = Model(mixed_arm(3, 3, rng).replace(geometric_stiffening=stiffening))
    q, qd = random_state(model, rng)
    tau = rng.normal(size=model.n_joints)
    y = np.concatenate([q, qd])
    Jy, Atau = model.state_jacobian(y, tau)
    h = 1e-6
    fd = np.array([(model.rhs(0, y + h * e, tau) - model.rhs(0, y - h * e, tau)) / (2 * h)
                   for e in np.eye(y.size)]).T
    assert np.abs(Jy - fd).max() <= 1e-6 * np.abs(fd).max()
    fd_tau = np.array([(model.accelerations(q, qd, tau + h * e) - model.accelerations(q, qd, tau - h * e)) / (2 * h)
                       for e in np.eye(model.n_joints)]).T
    assert np.abs(Atau - fd_tau).max() <= 1e-6 * np.abs(fd_tau).max()


@pytest.mark.parametrize("kinematics", ["second-order", "exact"])
def test_the_torque_jacobian_is_the_inverse_mass_matrix_on_the_joints(kinematics):
    """∂q̈/∂τ = M⁻¹ S exactly (the torques enter linearly, S the joints' columns of the identity): the state
    Jacobian's torque columns (the accelerations' rows) against numpy's solve with the kernel's mass matrix."""
    rng = np.random.default_rng(11)
    arm = mixed_arm(3, 3, rng)
    links = tuple(dataclasses.replace(ln, kelvin_voigt=1e-3) if isinstance(ln, FlexibleLink) else ln for ln in arm.links)
    model = Model(arm.replace(links=links, beam_kinematics=kinematics))
    nq, nj = model.n_q, model.n_joints
    for _ in range(4):
        q, qd = random_state(model, rng, defl=0.05)
        Jy, Jtau = model.state_jacobian(np.concatenate([q, qd]), rng.normal(size=nj))
        exact = np.linalg.solve(model.mass_matrix(q), np.eye(nq)[:, :nj])
        assert Jtau.shape == (nq, nj) and np.abs(Jtau - exact).max() <= 1e-12 * np.abs(exact).max()


def test_stiff_solver_with_analytic_jacobian_agrees_with_differences():
    model = Model(seed000().with_modes(3))
    law = PDController(target=[0.5, 0.2], kp=5.0, kd=1.0)
    t = np.linspace(0, 0.15, 16)
    a = simulate(model, (0, 0.15), law, method="Radau", rtol=1e-8, atol=1e-11, t_eval=t, jacobian="analytic")
    b = simulate(model, (0, 0.15), law, method="Radau", rtol=1e-8, atol=1e-11, t_eval=t, jacobian="fd")
    assert a.success and b.success
    np.testing.assert_allclose(a.y, b.y, rtol=0, atol=1e-7 * np.abs(b.y).max())


@pytest.mark.parametrize("method", ["DOP853", "Radau"])
def test_non_finite_torque_is_reported_not_raised(method):
    model = Model(seed000())
    res = simulate(model, (0, 0.05), lambda t, th, om: [np.nan, 0.0], method=method, t_eval=np.linspace(0, 0.05, 6))
    assert not res.success
    assert "torque law returned [nan, 0.0] at t = 0 s" in res.message


@pytest.mark.parametrize("kwargs,match", [
    ({"t_eval": []}, "t_eval"),
    ({"max_step": 0}, "max_step"),
    ({"inputs": lambda t, a, b: [1.0]}, "returned 1 values"),
    ({"method": "Euler"}, "method"),
    ({"rtol": 2.0}, "rtol"),
    ({"y0": [0.0] * 3}, r"y0 has shape \(3,\); expected 10 finite numbers"),
    ({"y0": [0.0] * 4 + [np.nan] + [0.0] * 5}, r"y0 has non-finite entries at \[4\]; expected 10 finite numbers"),
])
def test_bad_simulation_settings_name_the_field(kwargs, match):
    from flexarm.simulation.simulate import SimulationError

    model = Model(seed000())
    args = {"inputs": [0.1, 0.1], **kwargs}
    with pytest.raises(SimulationError, match=match):
        simulate(model, (0, 0.01), **args)


def test_states_of_the_wrong_size_are_refused_before_the_compiled_code_reads_them():
    """The compiled evaluation checks no bounds: a short state read memory past its end, a long one was cut."""
    from flexarm import AIM, TGM
    from flexarm.equations.model import ModelError

    m = Model(Arm.from_toml(EXAMPLES / "seed000_rigid_flexible.toml"))
    for model in (m, TGM(1).reduce(m), AIM(1).reduce(m)):
        n = model.n_state
        for y, tau in ((np.ones(3), [1.0, 1.0]), (np.zeros(n + 4), [1.0, 1.0]), (np.zeros(n), [1.0])):
            with pytest.raises(ModelError, match=rf"y must have shape \({n},\) and tau \(2,\)"):
                model.rhs(0.0, y, tau)
            with pytest.raises(ModelError, match="y must have shape"):
                model.state_jacobian(y, tau)
        assert np.all(np.isfinite(model.rhs(0.0, np.zeros(n), [1.0, 1.0])))
    with pytest.raises(ModelError, match=r"^q must have shape \(5,\) \(the coordinates of .*\); got \(3,\)$"):
        m.mass_matrix(np.zeros(3))  # (it takes no qd: the message names q alone)


def test_the_stiffness_and_damping_a_model_shows_cannot_be_changed():
    from flexarm import TGM

    m = Model(Arm.from_toml(EXAMPLES / "seed000_pulse.toml"))
    K0, D0 = m.K.copy(), m.D.copy()
    for a in (m.K, m.D):
        with pytest.raises(ValueError, match="read-only"):
            a /= 2.0
    assert np.array_equal(m.K, K0) and np.array_equal(m.D, D0)
    assert np.array_equal(TGM(2).reduce(m).K, K0[:4, :4])  # the reductions see the model's own


def test_modes_of_another_beam_are_refused_naming_what_differs():
    """Modes given to Model are the link's own: those of a 1 m, EI = 1 beam on the seed's 0.3 m link had made an arm
    of 0.35 Hz instead of 11.7 Hz, without a word."""
    from flexarm import beam_modes
    from flexarm.equations.model import ModelError

    arm = Arm.from_toml(EXAMPLES / "seed000_rigid_flexible.toml")
    link = arm.links[1]
    with pytest.raises(ModelError, match=r"modes\[1\]: the modes are of a beam with length = 1; link 2 has length = 0.3"):
        Model(arm, modes={1: beam_modes(1.0, link.mass_per_length, link.EI, 3)})
    with pytest.raises(ModelError, match=r"with EI = 20; link 2 has EI = 26.055"):
        Model(arm, modes={1: beam_modes(link.length, link.mass_per_length, 20.0, 3)})


def test_python_calls_with_bad_arguments_get_one_line_naming_them():
    from flexarm import inverse_dynamics, simulate
    from flexarm.equations.model import ModelError
    from flexarm.simulation.simulate import SimulationError

    m = Model(Arm.from_toml(EXAMPLES / "seed000_rigid_flexible.toml"))
    with pytest.raises(SimulationError, match=r"inputs = \{'tau_1': 1.0\} is not allowed; expected 2 finite constant "
                                              r"torques \(N m\), 2 expressions of t"):
        simulate(m, (0.0, 0.1), {"tau_1": 1.0})
    with pytest.raises(SimulationError, match=r"deflection_limit = -1 is not allowed; expected \|w\|/L > 0"):
        simulate(m, (0.0, 0.1), deflection_limit=-1)
    with pytest.raises(ModelError, match=r"arm = 'arm.toml' is not allowed; expected an Arm \(Arm.from_toml"):
        Model("arm.toml")
    # NumPy scalars are numbers; a list of angle expressions is a prescribed motion, as in a scenario
    assert simulate(m, (0.0, 0.01), rtol=np.float32(1e-6)).success
    a = inverse_dynamics(m, (0.0, 0.1), ["0.1*t^3", "0"], t_eval=[0.0, 0.05, 0.1])
    b = inverse_dynamics(m, (0.0, 0.1), PrescribedMotion(["0.1*t^3", "0"]), t_eval=[0.0, 0.05, 0.1])
    assert a.success and np.array_equal(a.tau, b.tau)


def test_a_run_whose_energy_balance_does_not_close_is_warned_about():
    """ode45's tolerances (RK45, rtol 1e-3) on the seed arm pass the run's own error test and miss the energy
    balance by a third of the work done: the run says so; at rtol 1e-8 it closes to round-off and says nothing."""
    from flexarm import simulate

    model = Model(Arm.from_toml(EXAMPLES / "seed000_rigid_flexible.toml"))
    t = np.linspace(0.0, 2.0, 201)
    with pytest.warns(RuntimeWarning, match=r"the energy balance misses by .* of the .* J the run exchanged") as caught:
        loose = simulate(model, (0.0, 2.0), [0.412, 0.412], method="RK45", rtol=1e-3, atol=1e-4, t_eval=t)
    assert loose.success and any("energy balance misses" in w for w in loose.warnings)
    assert caught[0].filename == __file__  # (the warning points at the caller's line, not inside flexarm)
    tight = simulate(model, (0.0, 2.0), [0.412, 0.412], rtol=1e-8, atol=1e-11, t_eval=t)
    o = tight.outputs
    gap = o["energy_total"] - o["energy_total"][0] - o["work_in"] + o["dissipated"]
    assert np.max(np.abs(gap)) < 1e-9 * np.max(o["work_in"]) and not tight.warnings
    # a run that exchanges next to no energy (the pulse's torque acts at its first instant only: 5e-19 J) is at rest
    # for the test (below 1e-12 J): no warning; loose tolerances on a run exchanging 0.04 J are still told
    idle = simulate(model, (5.0, 6.0), ["step(5 - t)", "step(5 - t)"], rtol=1e-8, atol=1e-10,
                    t_eval=np.linspace(5.0, 6.0, 11))
    assert idle.success and np.max(np.abs(idle.outputs["work_in"])) < 1e-12 and not idle.warnings
    with pytest.warns(RuntimeWarning, match=r"the energy balance misses by .* of the .* J the run exchanged"):
        small = simulate(model, (0.0, 3.0), [0.0412, 0.0412], rtol=1e-3, atol=1e-3, t_eval=np.linspace(0.0, 3.0, 31))
    assert 0.01 < np.max(small.outputs["work_in"]) < 0.1 and small.warnings
