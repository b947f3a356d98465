"""The output map against independent computations: beam statics, closed-form kinematics, energy balance."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexarm import AIM, TGM, Arm, ExpressionTorque, FlexibleLink, Model, RigidLink, simulate
from flexarm.outputs import OutputMap, Sensor, SensorError, outputs_markdown, sensors_from_list
from flexarm.scenario import Scenario, ScenarioError

ROOT = Path(__file__).resolve().parents[1]
G, L, RHO, MT, EI, YC = 9.81, 0.3, 0.05, 0.5, 26.0, 0.0075


def _static_cantilever(n_modes: int):
    """A clamped beam (joint held at θ = 0) under gravity with a tip mass: K e = −g_e (no stiffening)."""
    arm = Arm(links=(FlexibleLink(length=L, mass_per_length=RHO, EI=EI, modes=n_modes, tip_mass=MT),), gravity=G,
              geometric_stiffening=False)
    m = Model(arm)
    q = np.zeros(m.n_q)
    q[1:] = np.linalg.solve(m.K[1:, 1:], -m.gravity_terms(q)[1:])
    return m, q


def _bending_moment(x):
    """Load moment at x of the tip weight and the distributed weight (N m); EI w'' = −M."""
    return MT * G * (L - x) + RHO * G * (L - x) ** 2 / 2


def test_strain_and_moment_equal_beam_statics():
    m, q = _static_cantilever(12)
    xs = [0.0, 0.1, 0.2]
    sensors = [Sensor(f"sg{k}", "strain", link=1, x=x, y=YC) for k, x in enumerate(xs)]
    sensors += [Sensor("m1", "moment", link=1, x=0.2), Sensor("tip", "tip_deflection", link=1)]
    out = OutputMap(m, sensors).evaluate(np.zeros(1), q[None], np.zeros((1, m.n_q)), np.zeros((1, 1)))
    for k, x in enumerate(xs):
        exact = YC * _bending_moment(x) / EI  # ε = −y w'' = y M / EI: tension on the upper face
        tol = 2e-5 if x == 0.0 else 2e-6  # the curvature of a truncated modal series converges as N⁻² at the root
        assert out[f"sg{k}"][0] == pytest.approx(exact, rel=tol)
    assert out["M_root_1"][0] == pytest.approx(-_bending_moment(0.0), rel=2e-5)
    assert out["m1"][0] == pytest.approx(-_bending_moment(0.2), rel=2e-6)
    w_exact = -(MT * G * L**3 / (3 * EI) + RHO * G * L**4 / (8 * EI))
    assert out["w_tip_1"][0] == pytest.approx(w_exact, rel=1e-9)
    assert out["tip"][0] == out["w_tip_1"][0]


def test_root_strain_converges_in_modes():
    errors = []
    for n in (4, 8, 16):
        m, q = _static_cantilever(n)
        out = OutputMap(m, [Sensor("sg", "strain", link=1, x=0.0, y=YC)]).evaluate(
            np.zeros(1), q[None], np.zeros((1, m.n_q)), np.zeros((1, 1)))
        errors.append(abs(out["sg"][0] / (YC * _bending_moment(0.0) / EI) - 1))
    assert errors[0] > errors[1] > errors[2]
    assert errors[0] / errors[1] > 3 and errors[1] / errors[2] > 3  # about N⁻²


def test_tip_positions_equal_closed_form_rigid_kinematics():
    arm = Arm(links=(RigidLink(length=0.4, mass=1.0), RigidLink(length=0.25, mass=0.5)))
    m = Model(arm)
    rng = np.random.default_rng(1)
    q = rng.uniform(-np.pi, np.pi, size=(7, 2))
    out = OutputMap(m).evaluate(np.arange(7.0), q, np.zeros_like(q), np.zeros((2, 7)))
    np.testing.assert_allclose(out["x_tip_1"], 0.4 * np.cos(q[:, 0]), atol=1e-15)
    np.testing.assert_allclose(out["y_tip_2"], 0.4 * np.sin(q[:, 0]) + 0.25 * np.sin(q[:, 0] + q[:, 1]), atol=1e-15)


@pytest.mark.parametrize("kinematics", ["linear", "second-order", "exact"])
@pytest.mark.parametrize("slope", [False, True])
def test_the_one_geometry_against_an_independent_chain(kinematics, slope):
    """The kernel's frames (every output position) against a numpy chain of the links' centrelines (the tests'
    oracle), and the frames that the kernel writes while it assembles M against its own frames()."""
    from oracle import link_origins

    arm = Arm(links=(FlexibleLink(length=0.5, mass_per_length=0.8, EI=30.0, modes=3, tip_mass=0.3),
                     RigidLink(length=0.2, mass=0.4),
                     FlexibleLink(length=0.4, mass_per_length=0.5, EI=15.0, modes=2, tip_mass=0.2)),
              geometric_stiffening=kinematics != "linear", tip_slope_coupling=slope,
              beam_kinematics="exact" if kinematics == "exact" else "second-order")
    m = Model(arm)
    rng = np.random.default_rng(2)
    q = rng.normal(size=(5, m.n_q)) * 0.05
    q[:, :3] = rng.uniform(-3, 3, size=(5, 3))
    out = OutputMap(m).evaluate(np.arange(5.0), q, np.zeros_like(q), np.zeros((3, 5)))
    ref = np.array([link_origins(m, qk) for qk in q])
    for i in range(3):
        np.testing.assert_allclose(out[f"x_tip_{i + 1}"], ref[:, i + 1, 0], atol=1e-14)
        np.testing.assert_allclose(out[f"y_tip_{i + 1}"], ref[:, i + 1, 1], atol=1e-14)
    fr = m.frames(q)
    for k in range(5):  # the frames terms() writes during an evaluation are the frames of frames()
        w = m._terms(q[k], None)[0]
        np.testing.assert_allclose(w.frame[:, :2], fr.origins[k], atol=1e-15)
        np.testing.assert_allclose(w.frame[:-1, 3:], fr.tips[k], atol=1e-15)
    # a flexible link's tip in its base frame is (L + u(L), w(L)): the distance from its base
    tip = np.column_stack([out["x_tip_3"], out["y_tip_3"]])
    base = ref[:, 2]
    e = q[:, m.links[2].modal]
    u = {"linear": 0.0, "second-order": -0.5 * np.einsum("ti,ij,tj->t", e, m.links[2].modes.integrals.slope_gram, e)}
    if kinematics != "exact":
        np.testing.assert_allclose(out["w_tip_3"], e @ m.links[2].tip_value, atol=1e-15)  # w(L) = φ(L)·e
        np.testing.assert_allclose(np.linalg.norm(tip - base, axis=1), np.hypot(0.4 + u[kinematics], out["w_tip_3"]),
                                   rtol=1e-13)


def test_encoder_quantization():
    arm = Arm(links=(RigidLink(length=0.4, mass=1.0),))
    m = Model(arm)
    theta = np.linspace(-1.0, 1.0, 101)[:, None]
    out = OutputMap(m, [Sensor("enc", "encoder", joint=1, counts_per_rev=500)]).evaluate(
        theta[:, 0], theta, np.zeros_like(theta), np.zeros((1, 101)))
    step = 2 * np.pi / 500
    counts = out["enc"] / step
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
    assert np.max(np.abs(out["enc"] - theta[:, 0])) <= step / 2 + 1e-15


def test_energy_outputs_balance_the_work():
    arm = Arm(links=(RigidLink(length=0.3, mass=1.0, joint_damping=0.05),
                     FlexibleLink(length=0.3, mass_per_length=0.5, EI=26.0, modes=3, tip_mass=0.5,
                                  kelvin_voigt=1e-4)), gravity=9.81)
    res = simulate(Model(arm), (0.0, 0.5), ExpressionTorque(["0.5*step(0.2 - t)", "0.3"]), rtol=1e-10, atol=1e-12,
                   t_eval=np.linspace(0, 0.5, 51))
    E = res.outputs["energy_total"]
    balance = E - E[0] - (res.outputs["work_in"] - res.outputs["dissipated"])
    assert np.max(np.abs(balance)) < 1e-7 * np.max(np.abs(res.outputs["work_in"]))
    assert res.outputs["dissipated"][-1] > 0
    assert res.units["energy_total"] == "J" and res.units["M_root_2"] == "N m"


def test_reduced_models_report_through_the_same_map():
    sc = Scenario.from_toml(ROOT / "examples" / "seed000_pulse_short.toml")
    full = Model(sc.arm)
    sensors = (Sensor("sg", "strain", link=2, x=0.05, y=0.0015), Sensor("ee", "tip_position", link=2))
    for model in (full, TGM(2).reduce(full), AIM(1).reduce(full)):
        res = simulate(model, (0.0, 0.05), sc.torque_law(), t_eval=np.linspace(0, 0.05, 6),
                       outputs=OutputMap(full, sensors))
        assert res.output_labels[-3:] == ["sg", "ee_x", "ee_y"] and res.sensor_labels == ["sg", "ee_x", "ee_y"]
        np.testing.assert_allclose(res.outputs["sg"], res.strain(2, [0.05], 0.0015)[:, 0], rtol=1e-14)
        np.testing.assert_allclose(np.column_stack([res.outputs["ee_x"], res.outputs["ee_y"]]),
                                   [full.tip_position(qk) for qk in res.q], atol=1e-14)
        assert res.q.shape == (6, full.n_q)


def test_output_map_of_another_model_is_refused():
    sc = Scenario.from_toml(ROOT / "examples" / "seed000_pulse_short.toml")
    with pytest.raises(ValueError, match="outputs must be an OutputMap of the simulated model's full model"):
        simulate(Model(sc.arm), (0, 0.01), [0, 0], outputs=OutputMap(Model(sc.arm)))


@pytest.mark.parametrize("entry, message", [
    ({"name": "a", "type": "gyro", "link": 2}, r"sensors\[0\].type = 'gyro' is not allowed; expected one of strain"),
    ({"name": "a", "type": "strain", "link": 2, "x": 0.1}, r"a strain sensor needs 'y'"),
    ({"name": "a", "type": "strain", "link": 1, "y": 0.001}, r"link = 1 is not allowed; a strain sensor sits on a "
                                                             r"flexible link: \[2\]"),
    ({"name": "a", "type": "strain", "link": 2, "y": 0.001, "x": 0.31}, r"x = 0.31 is not allowed; expected 0.0 <= x"),
    # a gauge on the neutral axis reads nothing; 7.5 (mm typed as m) is no Euler–Bernoulli link's half-thickness
    ({"name": "a", "type": "strain", "link": 2, "y": 0.0}, r"y = 0.0 is not allowed; expected 0 < \|y\| <= 0.03 \(m\)"),
    ({"name": "a", "type": "strain", "link": 2, "y": 7.5}, r"y = 7.5 is not allowed; expected 0 < \|y\| <= 0.03 \(m\)"),
    ({"name": "a", "type": "encoder", "joint": 3}, r"joint = 3 is not allowed; expected an integer 1..2"),
    ({"name": "a", "type": "encoder", "joint": 1, "y": 0.1}, r"'y' does not apply to an encoder sensor"),
    ({"name": "w_tip_2", "type": "tip_deflection", "link": 2}, r"'w_tip_2' is already an output"),
    ({"name": "2x", "type": "encoder", "joint": 1}, r"name = '2x' is not allowed"),
    ({"name": "a", "type": "encoder", "joint": 1, "gain": 2}, r"unknown key 'gain'"),
    ({"name": "a", "type": "strain", "link": 2, "y": 0.001, "bridge": {"type": "half", "gauge_factor": 2.1}},
     r"a bridge needs 'excitation'"),
    ({"name": "a", "type": "strain", "link": 2, "y": 0.001, "bridge": {"type": "third", "gauge_factor": 2.1}},
     r"bridge.type = 'third' is not allowed; expected one of quarter, half, full"),
])
def test_bad_sensor_entries_name_the_field(entry, message):
    sc = Scenario.from_toml(ROOT / "examples" / "seed000_pulse_short.toml")
    from flexarm.outputs import builtin_names

    with pytest.raises(SensorError, match=message):
        sensors_from_list([entry], sc.arm, frozenset(builtin_names(sc.arm)))


def test_scenario_sensors_become_columns(tmp_path):
    text = (ROOT / "examples" / "seed000_pulse_short.toml").read_text()
    text = text.replace("t_end = 1.5", "t_end = 0.1")
    text += '\n[[sensors]]\nname = "sg1"\ntype = "strain"\nlink = 2\nx = 0.05\ny = 0.0015\n'
    text += '\n[[sensors]]\nname = "enc2"\ntype = "encoder"\njoint = 2\ncounts_per_rev = 4096\n'
    (tmp_path / "s.toml").write_text(text)
    res = Scenario.from_toml(tmp_path / "s.toml").run()
    assert res.sensor_labels == ["strain_2_0", "sg1", "enc2"]
    np.testing.assert_allclose(res.outputs["strain_2_0"], res.strain(2, [0.0], 0.0075)[:, 0], rtol=1e-14)
    assert res.units["enc2"] == "rad"
    (tmp_path / "dup.toml").write_text(text + '\n[[sensors]]\nname = "sg1"\ntype = "encoder"\njoint = 1\n')
    # the file's fourth [[sensors]] entry (its root gauge strain_2_0 is the first)
    with pytest.raises(ScenarioError, match=r"sensors\[3\] \(sg1\).name = 'sg1' is not allowed; 'sg1' is already"):
        Scenario.from_toml(tmp_path / "dup.toml")


def test_pd_runs_carry_their_setpoint():
    sc = Scenario.from_dict({
        "arm": {"links": [{"type": "rigid", "length": 0.3, "mass": 1.0}]},
        "input": {"pd": {"target": ["0.5*min(t, 1)"], "kp": 5.0, "kd": 1.0}},
        "simulation": {"t_end": 0.5, "dt_output": 0.1},
    })
    res = sc.run()
    np.testing.assert_allclose(res.outputs["theta_ref_1"], 0.5 * np.minimum(res.t, 1.0), atol=1e-15)
    assert res.units["theta_ref_1"] == "rad"


def test_outputs_reference_page_is_generated():
    page = (ROOT / "docs" / "outputs.md").read_text()
    assert page == outputs_markdown(), "regenerate with: python -m flexarm.outputs.signals > docs/outputs.md"


@pytest.mark.parametrize("sensor, message", [
    (Sensor("enc3", "encoder", joint=3), r"sensors\[0\] \(enc3\).joint = 3 is not allowed; expected an integer 1..2"),
    (Sensor("enc0", "encoder", joint=0), r"sensors\[0\] \(enc0\).joint = 0 is not allowed"),
    (Sensor("td1", "tip_deflection", link=1), r"a tip_deflection sensor sits on a flexible link: \[2\]"),
    (Sensor("sg", "strain", link=2, x=0.5, y=0.0015), r"\(sg\).x = 0.5 is not allowed; expected 0.0 <= x <= 0.3"),
    (Sensor("p", "tip_position", link=3), r"\(p\).link = 3 is not allowed"),
    (Sensor("a", "encoder"), r"an encoder sensor needs 'joint'"),
    (Sensor("a", "foo", link=2), r"sensors\[0\].type = 'foo' is not allowed"),
    (Sensor("e", "encoder", joint=1, counts_per_rev=0), r"counts_per_rev = 0 is not allowed; expected an integer >= 1"),
])
def test_a_sensor_made_in_python_is_checked_as_a_scenarios_is_before_any_run(sensor, message):
    """An encoder on joint 3 of a 2-joint arm had read the modal coordinate e_2_1 (joint 0: e_2_3), labelled rad."""
    m = Model(Arm.from_toml(ROOT / "examples" / "seed000_rigid_flexible.toml"))
    with pytest.raises(SensorError, match=message):
        OutputMap(m, [sensor])
