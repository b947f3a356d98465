"""Linear models: exact derivatives, published frequencies, condensation of the AIM, and exports."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from flexarm import AIM, TGM, Arm, FlexibleLink, Model, RigidLink
from flexarm.analysis import LinearizationError, linearize, operating_point
from flexarm.cli import app
from flexarm.modes.loads import link_modes
from flexarm.outputs import OutputMap, Sensor
from flexarm.scenario import Scenario

ROOT = Path(__file__).resolve().parents[1]
SEED = ROOT / "examples" / "seed000_pulse.toml"


def _seed(n_modes=3, gravity=0.0):
    arm = Scenario.from_toml(SEED).arm.with_modes(n_modes)
    return Model(arm.replace(gravity=gravity))


def _fd_jacobian(model, y, tau, h=1e-6):
    ev = model.evaluator()
    cols = []
    for j in range(y.size):
        yp, ym = y.copy(), y.copy()
        yp[j] += h
        ym[j] -= h
        cols.append((ev.rhs(yp, tau)[0] - ev.rhs(ym, tau)[0]) / (2 * h))
    return np.array(cols).T


def test_clamped_frequencies_are_the_roots_of_the_frequency_equation():
    model = _seed()
    lm = linearize(model, [0.0, 0.0], joints="clamped")
    roots = link_modes(model.arm)[1].frequency_hz  # the frequency equation of the clamped link with its tip
    np.testing.assert_allclose(lm.frequencies_hz, roots, rtol=1e-10)
    assert (round(lm.frequencies_hz[0], 4), round(lm.frequencies_hz[1], 3)) == (11.7134, 202.969)  # published
    assert lm.rigid_modes == 0 and lm.input_labels == ()


def test_the_euler_manifold_clamped_and_under_pd_joints_is_the_arm_held_by_its_torques():
    """The implicit-Euler AIM is linearized in its accelerations' form (M = I, by differences): clamped joints need
    the torques that hold θ̈ = 0 (their reaction reaches the flexible rows), PD gains act through B."""
    model = Model(_seed(6).arm)
    roots = link_modes(model.arm)[1].frequency_hz[:2]  # the clamped link with its tip: the frequency equation
    euler = AIM(2, variant="euler").reduce(model)
    clamped = linearize(euler, [0.0, 0.5], joints="clamped")
    np.testing.assert_allclose(clamped.frequencies_hz, roots, rtol=1e-7)  # (differences: 2e-8)
    kp, kd = np.array([20.0, 8.0]), np.array([5.0, 2.0])
    free = linearize(euler, [0.0, 0.5])
    pd = linearize(euler, [0.0, 0.5], joints={"kp": list(kp), "kd": list(kd)})
    n = free.A.shape[0] // 2
    gain = np.zeros((2, 2 * n))  # τ = −kp θ − kd θ̇ closed by hand on the free linear model
    gain[[0, 1], [0, 1]], gain[[0, 1], [n, n + 1]] = kp, kd
    by_hand = np.sort_complex(np.linalg.eigvals(free.A - free.B @ gain))
    np.testing.assert_allclose(np.sort_complex(pd.poles()), by_hand, rtol=1e-9, atol=1e-9)
    dc = pd.D - pd.C @ np.linalg.solve(pd.A, pd.B)
    assert dc[pd.output_labels.index("theta_2"), 1] == pytest.approx(1 / kp[1], rel=1e-9)  # a static torque / kp


def test_rotating_cantilever_matches_the_published_in_plane_frequencies():
    """Hamza-Cherif & Houmat's flapwise ω1*(μ), in plane ω*² = ω_flap*² − μ² (shared/reference)."""
    arm = Arm(links=(FlexibleLink(length=1.0, mass_per_length=1.0, EI=1.0, modes=8),))
    model = Model(arm)
    for mu, flap in ((2, 4.1373), (4, 5.5850), (6, 7.3603)):
        w = 2 * np.pi * linearize(model, [0.0], omega=[mu], joints="clamped").frequencies_hz[0]
        assert w == pytest.approx(np.sqrt(flap**2 - mu**2), rel=2e-4)
    assert 2 * np.pi * linearize(model, [0.0], joints="clamped").frequencies_hz[0] == pytest.approx(3.516015, 1e-6)


@pytest.mark.parametrize("kind", ["full", "tgm", "aim", "postprocessed"])
def test_linearization_equals_differences_of_the_nonlinear_model(kind):
    """(The post-processed AIM integrates TGM(2): its A is TGM(2)'s, whose slaved modes are rebuilt only for the
    outputs.)"""
    full = _seed(4, gravity=9.81)
    model = {"full": full, "tgm": TGM(2).reduce(full), "aim": AIM(2).reduce(full),
             "postprocessed": AIM(2, variant="postprocessed").reduce(full)}[kind]
    theta = [0.4, -0.9]
    y, tau = operating_point(model, theta)
    np.testing.assert_allclose(model.rhs(0.0, y, tau)[model.n_q:], 0.0, atol=1e-10)  # an equilibrium
    assert np.any(y[2:model.n_q] != 0)  # gravity bends the link
    lm = linearize(model, theta)
    errors = [np.max(np.abs(lm.A - J)) / np.max(np.abs(J)) for J in (_fd_jacobian(model, y, tau, h) for h in (1e-6, 1e-7))]
    assert errors[1] < 1e-6
    if kind != "aim":  # the difference is the O(h²) truncation of the central differences, not the linearization
        assert 80 < errors[0] / errors[1] < 120
    Bfd = np.array([(model.rhs(0.0, y, tau + h) - model.rhs(0.0, y, tau - h)) / 2e-6
                    for h in 1e-6 * np.eye(2)]).T
    assert np.max(np.abs(lm.B - Bfd)) < 1e-6 * np.max(np.abs(Bfd))


def test_a_steady_manifold_linearizes_to_the_static_condensation():
    full = _seed(4, gravity=9.81)
    theta = [0.4, -0.9]
    aim = AIM(1).reduce(full)
    lm = linearize(aim, theta)
    # the full model's linearization at the same point (the steady manifold holds the full equilibrium)
    lf = linearize(full, theta)
    np.testing.assert_allclose(lf.q0[aim.slow], lm.q0, atol=1e-13)
    a, r = aim.slow, aim.fast
    M, E, K = lf.M, lf.E, lf.K
    S = lambda X: K[np.ix_(a, r)] @ np.linalg.solve(K[np.ix_(r, r)], X[np.ix_(r, a)])  # noqa: E731
    np.testing.assert_allclose(lm.K, K[np.ix_(a, a)] - S(K), rtol=1e-10, atol=1e-10 * np.abs(lm.K).max())
    np.testing.assert_allclose(lm.M, M[np.ix_(a, a)] - S(M), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(lm.E, E[np.ix_(a, a)] - S(E), rtol=1e-10, atol=1e-12)
    assert np.max(np.abs(S(K))) > 1e3 * 1e-10 * np.abs(lm.K).max()  # gravity couples slow and fast modes
    # its slaved mode in the outputs: δr = −K_rr⁻¹(K_ra δa + E_ra δȧ + M_ra δä)
    assert np.any(lm.C[lm.output_labels.index("e_2_2")] != 0)


def test_free_joints_keep_and_label_their_rigid_modes():
    model = _seed()
    free = linearize(model, [0.0, 0.5])
    assert free.rigid_modes == 2 and len(free.frequencies_hz) == 3
    assert free.frequencies_hz[0] > 11.7134  # the hub counter-rotates: above the clamped frequency
    pd = linearize(model, [0.0, 0.5], joints={"kp": [20.0, 8.0], "kd": [5.0, 2.0]})
    assert pd.rigid_modes == 0 and len(pd.frequencies_hz) == 5
    assert np.all(np.linalg.eigvals(pd.A).real < 0)


def test_first_frequency_over_configuration_is_converged_in_modes():
    arm = Scenario.from_toml(SEED).arm
    table = {n: [linearize(Model(arm.with_modes(n)), [0.0, t2]).frequencies_hz[0]
                 for t2 in (0, np.pi / 6, np.pi / 3, np.pi / 2)] for n in (3, 6, 10)}
    np.testing.assert_allclose(table[6], table[10], rtol=1e-5)
    np.testing.assert_allclose(table[10], [15.38206, 14.85586, 13.99482, 13.63721], rtol=2e-6)  # measured
    assert np.all(np.diff(table[10]) < 0) and min(table[10]) > 11.7134


def test_exports_have_the_same_transfer_functions():
    import control
    from scipy import signal

    model = _seed()
    omap = OutputMap(model, [Sensor("sg", "strain", link=2, x=0.0, y=0.0075)])
    lm = linearize(model, [0.0, 0.3], joints={"kp": [20.0, 8.0], "kd": [5.0, 2.0]}, outputs=omap)
    f = np.array([0.5, 3.0, 11.0, 40.0, 210.0])
    H = lm.frequency_response(f)
    sys = lm.to_control()
    assert list(sys.input_labels) == ["tau_1", "tau_2"] and "sg" in sys.output_labels
    Hc = np.array([sys(2j * np.pi * fk) for fk in f])
    np.testing.assert_allclose(Hc, H, rtol=1e-10, atol=1e-10 * np.abs(H).max())
    ss = lm.to_scipy()
    assert isinstance(ss, signal.StateSpace)
    Hs = np.array([ss.C @ np.linalg.solve(2j * np.pi * fk * np.eye(ss.A.shape[0]) - ss.A, ss.B) + ss.D for fk in f])
    np.testing.assert_allclose(Hs, H, rtol=1e-10, atol=1e-10 * np.abs(H).max())
    so = lm.to_pymor()
    lti = lm.to_pymor(second_order=False)
    for k, fk in enumerate(f):
        np.testing.assert_allclose(so.transfer_function.eval_tf(2j * np.pi * fk), H[k], rtol=1e-10,
                                   atol=1e-10 * np.abs(H).max())
        np.testing.assert_allclose(lti.transfer_function.eval_tf(2j * np.pi * fk), H[k], rtol=1e-10,
                                   atol=1e-10 * np.abs(H).max())


def test_output_rows_equal_the_output_map_derivatives():
    model = _seed()
    lm = linearize(model, [0.2, 0.7])
    omap = OutputMap(model)
    q0, dq = lm.q0, np.zeros(model.n_q)
    dq[3] = 1e-6
    plus = omap.evaluate(np.zeros(1), (q0 + dq)[None], np.zeros((1, model.n_q)), np.zeros((2, 1)))
    minus = omap.evaluate(np.zeros(1), (q0 - dq)[None], np.zeros((1, model.n_q)), np.zeros((2, 1)))
    for name in ("x_tip_2", "y_tip_2", "w_tip_2", "M_root_2"):
        fd = (plus[name][0] - minus[name][0]) / 2e-6
        assert lm.C[lm.output_labels.index(name), 3] == pytest.approx(fd, rel=1e-7, abs=1e-12)


def test_chosen_signals_are_rows_of_the_whole_linearization_and_none_leaves_a_and_b():
    model = AIM(1).reduce(_seed(3))
    whole = linearize(model, [0.2, 0.7])
    some = linearize(model, [0.2, 0.7], signals=["w_tip_2", "theta_1"])
    bare = linearize(model, [0.2, 0.7], signals=[])
    assert some.output_labels == ("w_tip_2", "theta_1") and bare.output_labels == ()
    rows = [whole.output_labels.index(k) for k in some.output_labels]
    np.testing.assert_array_equal(some.C, whole.C[rows])
    np.testing.assert_array_equal(some.D, whole.D[rows])
    assert bare.C.shape == (0, whole.A.shape[0]) and bare.D.shape == (0, whole.B.shape[1])
    for lm in (some, bare):  # the dynamics do not depend on the outputs asked for
        np.testing.assert_array_equal(lm.A, whole.A)
        np.testing.assert_array_equal(lm.B, whole.B)
    w = whole.C[whole.output_labels.index("theta_1")]
    assert w[whole.state_labels.index("theta_1")] == 1.0 and np.count_nonzero(w) == 1  # θ1 reads itself
    with pytest.raises(LinearizationError, match="signals: 'w_tip_3' is not a linearizable output"):
        linearize(model, [0.2, 0.7], signals=["w_tip_3"])


def test_bad_operating_points_are_refused():
    model = _seed()
    with pytest.raises(LinearizationError, match="theta = .* expected 2 finite joint angles"):
        linearize(model, [0.0])
    with pytest.raises(LinearizationError, match="a steady spin turns joint 1 only"):
        linearize(model, [0, 0], omega=[0, 1.0])
    with pytest.raises(LinearizationError, match="joints = 'loose' is not allowed"):
        linearize(model, [0, 0], joints="loose")
    with pytest.raises(LinearizationError, match="with gravity"):
        linearize(_seed(gravity=9.81), [0, 0], omega=[1.0, 0])


def test_cli_linearize_json():
    res = CliRunner().invoke(app, ["linearize", str(SEED), "--joints", "clamped", "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert data["joints"] == "clamped" and data["theta"] == [0.0, 0.0]
    assert data["frequencies_hz"][:2] == pytest.approx([11.713431039, 202.969485532], rel=1e-9)
    assert len(data["damping_ratios"]) == len(data["frequencies_hz"])
    free = json.loads(CliRunner().invoke(app, ["linearize", str(SEED), "--theta", "0,pi/2", "--json"]).output)
    assert free["frequencies_hz"][0] == pytest.approx(13.6372, abs=1e-3) and free["rigid_modes"] == 2


def test_the_tip_output_is_non_minimum_phase_and_the_collocated_one_is_not():
    import control

    lm = linearize(_seed(), [0.0, 0.0])
    tip = lm.zeros("y_tip_2", "tau_2")
    joint = lm.zeros("theta_2", "tau_2")
    first = 2 * np.pi * lm.frequencies_hz[0]
    rhp = tip[tip.real > 1e-9 * np.abs(tip).max()]
    assert rhp.size >= 2 and np.min(np.abs(rhp)) < 2 * first  # a right-half-plane pair near the first mode
    assert np.all(joint.real <= 1e-9 * np.abs(joint).max())  # collocated: minimum phase
    sys = lm.to_control()[lm.output_labels.index("y_tip_2"), lm.input_labels.index("tau_2")]
    ref = control.zeros(sys)
    for z in rhp[:2]:
        assert np.min(np.abs(ref - z)) < 1e-6 * abs(z)


def test_cli_linearize_tables_zeros_and_figures(tmp_path):
    res = CliRunner().invoke(app, ["linearize", str(ROOT / "examples" / "seed000_pulse_realtime.toml"),
                                   "--plot", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert "rigid-body" in res.output and "non-minimum phase" in res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bode.png", "frequencies_vs_payload.png",
                                                          "frequencies_vs_theta.png"]
    data = json.loads(CliRunner().invoke(app, ["linearize", str(SEED), "--json"]).output)
    zeros = np.array(data["tip_zeros"]["zeros"])
    assert data["tip_zeros"]["path"] == "tau_2 → y_tip_2" and np.any(zeros[:, 0] > 0)


def test_cli_linearize_names_zeros_at_the_origin_and_lists_all(tmp_path):
    """A double zero at the origin, split by rounding to ±9e-7, is at the origin, not in the right
    half-plane: the seed arm's tip path at θ = (0, π/2) is minimum phase. The list says how many it leaves
    out, and clamped joints give "tip_zeros": null."""
    pulse = ROOT / "examples" / "seed000_pulse.toml"
    res = CliRunner().invoke(app, ["linearize", str(pulse), "--theta", "0,pi/2"])
    assert res.exit_code == 0, res.output
    text = " ".join(res.output.split())
    assert "2 at the origin" in text and "non-minimum phase" not in text and "minimum phase" in text
    assert "… (2 more)" in text
    data = json.loads(CliRunner().invoke(app, ["linearize", str(pulse), "--theta", "0,pi/2", "--json"]).output)
    z = data["tip_zeros"]
    assert z["at_origin"] == 2 and z["right_half_plane"] == [] and z["minimum_phase"] is True
    assert len(z["zeros"]) == 8
    clamped = json.loads(CliRunner().invoke(app, ["linearize", str(pulse), "--joints", "clamped", "--json"]).output)
    assert "tip_zeros" in clamped and clamped["tip_zeros"] is None


def test_an_inverted_link_is_a_divergent_mode_with_the_pendulums_growth_rate():
    """A uniform rod (m = 1 kg, L = 1 m, J = mL²/3 about the joint) hangs with ω² = m g L/2 / J = 3g/2L and, upright,
    diverges at that rate σ: a divergent mode has no frequency (it had been listed as σ/2π with ζ = 1)."""
    from flexarm.analysis.linear import natural_frequencies

    g, L = 9.81, 1.0
    model = Model(Arm(links=(RigidLink(length=L, mass=1.0, com=L / 2, inertia=L**2 / 3),), gravity=g))
    rate = np.sqrt(3 * g / (2 * L))
    hanging = linearize(model, theta=[-np.pi / 2])
    assert hanging.frequencies_hz == pytest.approx([rate / (2 * np.pi)], rel=1e-12)
    assert not hanging.modes()[0].divergent
    upright = linearize(model, theta=[np.pi / 2])
    (mode,) = upright.modes()
    assert mode.divergent and mode.growth_rate == pytest.approx(rate, rel=1e-12)
    assert np.isnan(mode.frequency_hz) and np.isnan(mode.damping_ratio)
    assert np.max(upright.poles().real) == pytest.approx(rate, rel=1e-12)
    assert upright.to_json()["divergent_growth_rates"] == [pytest.approx(rate, rel=1e-12)]
    assert np.isnan(natural_frequencies(model, [np.pi / 2])).all()
    from rich.console import Console

    from flexarm.report import linear_table

    console = Console(width=120, record=True)
    console.print(linear_table(upright))  # the table names it, with σ (it had shown "nan  nan")
    assert f"divergent, σ = {rate:.4g} 1/s" in console.export_text() and "nan" not in console.export_text()


def test_unknown_signal_names_and_gains_of_the_wrong_size_are_named():
    model = Model(Arm.from_toml(ROOT / "examples" / "seed000_rigid_flexible.toml"))
    lm = linearize(model, [0.0, 0.0])
    with pytest.raises(LinearizationError, match=r"output 'w_tip' is not an output of this linear model; its outputs "
                                                 r"are theta_1, theta_2, omega_1, omega_2, w_tip_2"):
        lm.zeros("w_tip", "tau_2")
    with pytest.raises(LinearizationError, match=r"output 'wtip_2' is not an output"):
        lm.select(["wtip_2"])
    with pytest.raises(LinearizationError, match=r"input 'tau_9' is not an input of this linear model; its inputs are "
                                                 r"tau_1, tau_2"):
        lm.frequency_response([1.0], "w_tip_2", "tau_9")
    with pytest.raises(LinearizationError, match=r"its inputs are none \(its joints are clamped\)"):
        linearize(model, [0.0, 0.0], joints="clamped").zeros("w_tip_2", "tau_1")
    with pytest.raises(LinearizationError, match=r"joints.kp = \[1.0, 2.0, 3.0\] is not allowed; expected one gain "
                                                 r">= 0 for every joint, or 2"):
        linearize(model, [0.0, 0.0], joints={"kp": [1.0, 2.0, 3.0], "kd": [1.0, 1.0]})
