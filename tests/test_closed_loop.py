"""Closed loops on the compiled integrators: continuous and sampled controllers, observers, limits, designs that
travel.

The oracle is the closed loop written out in Python on scipy's LSODA (tests/oracle.py): the compiled feedback
must reproduce it; a sampled controller must converge to the continuous one at first order in its sample time
and apply exactly the discrete law at its sample instants.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from oracle import closed_loop_lsoda

from flexarm import Model
from flexarm.analysis import linearize
from flexarm.cli import app
from flexarm.control.closed_loop import closed_loop_feedback, simulate_closed_loop, step_metrics
from flexarm.control.design import ControlError, Design, kalman, lqr
from flexarm.control.experiment import run_controller
from flexarm.inputs.feedback import sample_times
from flexarm.scenario import Scenario, ScenarioError

ROOT = Path(__file__).resolve().parents[1]
LQG = ROOT / "examples" / "seed000_lqg.toml"


@pytest.fixture(scope="module")
def setup():
    sc = Scenario.from_toml(LQG)
    cs = sc.controller
    design = sc.model()
    lm = linearize(design, [0.3, 0.3], outputs=sc.output_map(design))
    fb = lqr(lm, cs.weights, cs.r)
    ob = kalman(lm, cs.measurements, cs.noise, cs.process_noise)
    plant = Model(sc.arm.with_modes(4))
    return sc, fb, ob, plant, sc.output_map(plant)


@pytest.mark.parametrize("with_observer", [False, True])
def test_compiled_closed_loop_equals_the_python_loop(setup, with_observer):
    sc, fb, ob, plant, omap = setup
    obs = ob if with_observer else None
    t = np.linspace(0.0, 1.0, 501)
    y0 = np.zeros(plant.n_state)
    tt, Y, X = closed_loop_lsoda(plant, (0.0, 1.0), fb, lambda _: fb.x0, observer=obs, y0=y0, t_eval=t,
                                 outputs=omap, rtol=1e-10, atol=1e-13)
    res = simulate_closed_loop(plant, (0.0, 1.0), fb, ["0.3", "0.3"], observer=obs, y0=y0, t_eval=t, outputs=omap,
                               rtol=1e-10, atol=1e-13)
    assert res.success
    assert np.max(np.abs(res.theta - Y[:2])) < 1e-8  # measured 1.1e-10 (LQR), 1.3e-10 (LQG) rad
    assert np.max(np.abs(res.y - Y)) < 1e-7
    if with_observer:
        assert np.max(np.abs(res.attrs["observer"].T - X)) < 1e-7  # the observer's own states
        stored = json.loads(res.to_xarray().attrs["observer"])  # (a file keeps the estimate, every row)
        assert np.array_equal(np.array(stored), res.attrs["observer"])


def test_closed_loop_energy_balance(setup):
    """W_in − W_dissipated = ΔE along the closed loop: the controller's torques do the work the arm stores."""
    sc, fb, ob, plant, omap = setup
    t = np.linspace(0.0, 1.0, 201)
    res = simulate_closed_loop(plant, (0.0, 1.0), fb, ["0.3", "0.3"], observer=ob, y0=np.zeros(plant.n_state),
                               t_eval=t, outputs=omap, rtol=1e-10, atol=1e-13)
    e = res.outputs["energy_total"] - res.outputs["energy_total"][0]
    balance = res.outputs["work_in"] - res.outputs["dissipated"] - e
    assert np.max(np.abs(balance)) < 1e-8 * np.max(np.abs(res.outputs["work_in"]))


def _sampled(setup, Ts, **kw):
    sc, fb, ob, plant, omap = setup
    t = sample_times(Ts, 0.0, 0.6) if kw.pop("on_samples", False) else np.linspace(0, 0.6, 301)
    return simulate_closed_loop(plant, (0.0, 0.6), fb, ["0.3", "0.3"], observer=kw.pop("observer", ob),
                                y0=np.zeros(plant.n_state), t_eval=t, outputs=omap, rtol=1e-9, atol=1e-12,
                                sample_time=Ts, **kw)


def test_sampled_controller_converges_to_the_continuous_one_at_first_order(setup):
    sc, fb, ob, plant, omap = setup
    cont = simulate_closed_loop(plant, (0.0, 0.6), fb, ["0.3", "0.3"], observer=ob, y0=np.zeros(plant.n_state),
                                t_eval=np.linspace(0, 0.6, 301), outputs=omap, rtol=1e-9, atol=1e-12)
    errs = [np.max(np.abs(_sampled(setup, Ts).theta - cont.theta)) for Ts in (2e-3, 1e-3, 5e-4)]
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    assert all(1.7 < r < 2.3 for r in ratios), (errs, ratios)  # zero-order hold: O(T)


def test_sampled_lqg_applies_the_discrete_law_at_its_samples_with_quantized_encoders(setup):
    """u_k = C x_k + D m_k + F r_k, x_k+1 = A x_k + B m_k + E r_k, re-run in NumPy from the plant's states at the
    sample instants, with the encoders rounded to their counts; the torque is held between samples."""
    sc, fb, ob, plant, omap = setup
    Ts = 2e-3
    res = _sampled(setup, Ts, on_samples=True, quantize=True)
    lf = closed_loop_feedback(plant, fb, ["0.3", "0.3"], ob, np.zeros(plant.n_state), omap, sample_time=Ts,
                              quantize=True)
    assert np.count_nonzero(lf.qstep) == 2 and lf.qstep[0] == pytest.approx(2 * np.pi / 4096)
    assert res.attrs["samples"] == res.t.size - 1  # a sample at every output time t = k Ts but the run's end
    x = lf.x0.copy()
    for k in range(res.t.size):
        m = lf.G @ res.y[:, k]
        m = np.where(lf.qstep > 0, np.rint(m / np.where(lf.qstep > 0, lf.qstep, 1)) * lf.qstep, m) - lf.m0
        r = np.array([0.3, 0.3]) - lf.r0
        u = lf.C @ x + lf.D @ m + lf.F @ r
        x = lf.A @ x + lf.B @ m + lf.E @ r
        if k + 1 < res.t.size:  # the output at t_k+1 = the end of the held interval: still u_k (left limit)
            assert res.tau[:, k + 1] == pytest.approx(fb.tau0 + u, abs=1e-9)


def test_torque_limits_clip_the_applied_torque(setup):
    res = _sampled(setup, 1e-3, torque_limit=[0.4, 0.2])
    assert np.all(np.abs(res.tau[0]) <= 0.4 + 1e-12) and np.all(np.abs(res.tau[1]) <= 0.2 + 1e-12)
    assert np.isclose(np.abs(res.tau[0]).max(), 0.4)  # the limit was reached (the unlimited loop asks for more)
    assert np.abs(_sampled(setup, 1e-3).tau[0]).max() > 0.4


def test_continuous_loop_settles_the_lqg_example():
    rep = run_controller(dataclasses.replace(Scenario.from_toml(LQG), controller=dataclasses.replace(
        Scenario.from_toml(LQG).controller, compare_pd=False, plant_modes=5, t_end=2.5)))
    assert rep.result.success and "compiled" in rep.result.method
    for i in (1, 2):
        assert abs(rep.metrics[f"final_theta_{i}"] - 0.3) < 1e-3
    assert rep.info["K_states"] == list(rep.design.state_labels)
    assert rep.info["K_units"][rep.info["K_states"].index("theta_1")] == "N m/rad"


@pytest.mark.parametrize("y0, yf, t0", [(0.0, 0.3, 0.0), (1.0, 1.3, 0.0), (0.3, 0.0, 0.0), (0.5, 0.3, 0.0),
                                         (0.0, 0.3, 1.0)])
def test_step_metrics_measure_the_move_from_any_angle_either_way_at_any_start(y0, yf, t0):
    """A second-order step y0 → yf starting at t0: overshoot exp(−πζ/√(1−ζ²)), the 2 % settling time after t0 from
    the response's own envelope crossing, the same for a move from 0 to 0.3 at t = 0."""
    zeta, wn = 0.2, 10.0
    wd = wn * np.sqrt(1 - zeta**2)
    s = np.linspace(0.0, 3.0, 30001)
    unit = 1 - np.exp(-zeta * wn * s) * (np.cos(wd * s) + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * s))
    m = step_metrics(s + t0, y0 + (yf - y0) * unit, final=yf)
    assert m["overshoot_percent"] == pytest.approx(100 * np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2)), rel=1e-4)
    outside = np.flatnonzero(np.abs(unit - 1) > 0.02)
    assert m["settling_time"] == pytest.approx(s[outside[-1] + 1], abs=2e-4)  # after the start, not a clock time
    rise = s[np.argmax(unit >= 0.9)] - s[np.argmax(unit >= 0.1)]
    assert m["rise_time"] == pytest.approx(rise, abs=2e-4)
    assert m["peak"] == pytest.approx(np.max(np.abs(y0 + (yf - y0) * unit)))


def test_a_run_too_short_to_settle_reports_null_metrics_with_a_reason():
    sc = Scenario.from_toml(LQG)
    sc = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, compare_pd=False, t_end=0.1,
                                                                plant_modes=3))
    rep = run_controller(sc)
    m = rep.metrics["joint_1"]
    assert m["settling_time"] is None and m["rise_time"] is None and "90 %" in m["reason"]
    tip = rep.metrics["tip_2"]  # 0.1 s: the tip still bending and vibrating
    assert tip["settling_time_s"] is None and tip["vibration_settling_time_s"] is None
    assert tip["reason"] == ("the tip deflection is outside 2 % of its peak at the run's end (t = 0.1 s); the tip "
                             "vibration is outside 2 % of its peak half a period before the run's end")
    short = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, t_end=0.05))
    tip = run_controller(short).metrics["tip_2"]  # shorter than one period of the first mode: no vibration
    assert tip["vibration_peak_m"] is None and "shorter than one period of the first mode" in tip["reason"]
    lqr = Scenario.from_toml(ROOT / "examples" / "seed000_lqr.toml")
    lqr = dataclasses.replace(lqr, controller=dataclasses.replace(lqr.controller, compare_pd=False, t_end=0.1,
                                                                  plant_modes=3))
    tip = run_controller(lqr).metrics["tip_2"]  # 0.1 s: the vibration inside its band over too short a time
    assert tip["vibration_peak_m"] > 0 and tip["vibration_settling_time_s"] is None
    assert "inside 2 % of its peak for less than one period of the first mode" in tip["reason"]
    t = np.linspace(0, 1, 101)
    assert step_metrics(t, 1 - np.exp(-t), final=1.0)["settling_time"] is None  # 37 % short at the end
    short = step_metrics(t, 1 - np.exp(-3 * t), final=1.0)  # past 90 %, still 5 % short at the end
    assert short["settling_time"] is None and short["rise_time"] > 0
    assert short["reason"] == "not settled within 2% of the step (1) around the target (1) by the run's end (t = 1 s)"
    assert step_metrics(t, 1 - np.exp(-20 * t), final=1.0)["settling_time"] == pytest.approx(np.log(50) / 20, abs=0.01)


def test_a_settling_time_needs_the_signal_seen_inside_its_band_for_the_hold():
    from flexarm.control.closed_loop import settling_time

    t = np.linspace(0.0, 1.0, 1001)
    w = np.exp(-10 * t) * np.cos(60 * t)  # inside ±0.02 for good from the last excursion near t = 0.37 s
    last = t[np.flatnonzero(np.abs(w) > 0.02)[-1]]
    assert settling_time(t, w, 0.02) == pytest.approx(last)
    assert 0.35 < last < 0.45
    assert settling_time(t, w, 0.02, hold=0.5) == pytest.approx(last)  # seen inside for the 1 − last s after it
    assert settling_time(t, w, 0.02, hold=0.7) is None  # not seen inside that long: too short to tell
    w[-300:] = np.nan  # the signal defined only to t = 0.7 s (a vibration's ends)
    assert settling_time(t, w, 0.02, hold=0.7 - last + 0.01) is None
    assert settling_time(t, w, 0.02, hold=0.7 - last - 0.01) == pytest.approx(last)
    assert settling_time(t, np.full(t.size, 0.01), 0.02, hold=0.5) == 0.0  # never outside, seen for 1 s


def test_missing_measurements_are_all_named(tmp_path):
    text = LQG.read_text().replace('measurements = ["enc1", "enc2", "sg_0"]',
                                   'measurements = ["enc9", "enc1", "sg_9"]')
    text = text.replace("noise = { enc1 = 2e-7, enc2 = 2e-7, sg_0 = 1e-12 }", "noise = { enc9 = 2e-7, enc1 = 2e-7, "
                        "sg_9 = 1e-12 }")
    assert "sg_9 = 1e-12" in text
    (tmp_path / "m.toml").write_text(text)
    with pytest.raises(ScenarioError, match=r"controller.measurements: 'enc9' and 'sg_9' are not signals of this "
                                            r"scenario an observer can read; available: .*enc1"):
        Scenario.from_toml(tmp_path / "m.toml")
    (tmp_path / "y.toml").write_text(text.replace('"enc9", "enc1", "sg_9"', '"y_tip_2", "enc1", "sg_9"')
                                     .replace("enc9 = 2e-7", "y_tip_2 = 2e-7"))
    with pytest.raises(ScenarioError, match=r"controller.measurements: 'y_tip_2' \(an output of this scenario, but "
                                            r"not linear in the state\) and 'sg_9' are not signals"):
        Scenario.from_toml(tmp_path / "y.toml")


def test_design_save_load_round_trip_and_another_arm(tmp_path, setup):
    sc = Scenario.from_toml(LQG)
    sc = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, compare_pd=False, plant_modes=3,
                                                                t_end=2.5))
    rep = run_controller(sc)
    path = rep.saved.save(tmp_path / "lqg.json")
    back = Design.load(path)
    assert np.array_equal(back.feedback.K, rep.saved.feedback.K)
    assert np.array_equal(back.observer.L, rep.saved.observer.L)
    assert back.digest() == rep.saved.digest() and back.kind == "lqg"
    data = json.loads(path.read_text())
    assert data["K_units"][data["state_labels"].index("omega_2")] == "N m s/rad"
    assert data["linear_model"]["linear_outputs"] == list(rep.saved.feedback.design.linear_outputs)
    # a file written before the linear outputs were kept (no such key, its digest over the rest) still loads
    lm0 = dataclasses.replace(rep.saved.feedback.design, linear_outputs=None)
    before = dataclasses.replace(rep.saved, feedback=dataclasses.replace(rep.saved.feedback, design=lm0),
                                 observer=dataclasses.replace(rep.saved.observer, design=lm0))
    old_path = before.save(tmp_path / "before.json")
    assert "linear_outputs" not in json.loads(old_path.read_text())["linear_model"]
    loaded = Design.load(old_path)
    assert loaded.feedback.design.linear_outputs is None and loaded.digest() == before.digest()
    assert np.array_equal(loaded.observer.L, rep.saved.observer.L)
    again = run_controller(sc, design=back)  # the saved design reproduces the run
    assert np.max(np.abs(again.result.theta - rep.result.theta)) < 1e-12
    # NetCDF: the gains under their states' and inputs' names, the observer's under its measurements'; the same
    # design read back
    import xarray as xr

    nc = rep.saved.save(tmp_path / "lqg.nc")
    with xr.open_dataset(nc, engine="scipy") as ds:
        assert list(ds["state"].values) == list(rep.saved.feedback.state_labels)
        assert list(ds["input"].values) == ["tau_1", "tau_2"]
        np.testing.assert_array_equal(ds["K"].values, rep.saved.feedback.K)
        np.testing.assert_array_equal(ds["L"].sel(measurement=rep.saved.observer.measurements[0]).values,
                                      rep.saved.observer.L[:, 0])
        assert ds.attrs["type"] == "lqg" and ds.attrs["digest"] == rep.saved.digest()
        assert dict(zip(ds["state"].values, ds["state_units"].values))["omega_1"] == "rad/s"
    assert Design.load(nc).digest() == rep.saved.digest()
    sampled = back.to_discrete(0.005, "tustin")  # the same gains, sampled; the observer by c2d when it runs
    assert np.array_equal(sampled.feedback.K, back.feedback.K) and Design.load(sampled.save(tmp_path / "d.json")).method \
        == "tustin"
    with pytest.raises(ControlError, match="method = 'matched' is not allowed; expected a python-control c2d method "
                                           "of a state-space system: zoh, foh, tustin"):
        back.to_discrete(0.005, "matched")  # (python-control's 'matched' is for transfer functions)
    # on an arm with another payload: runs, and says what differs
    links = list(sc.arm.links)
    links[1] = dataclasses.replace(links[1], tip_mass=0.6)
    other = dataclasses.replace(sc, arm=sc.arm.replace(links=tuple(links)))
    rep2 = run_controller(other, design=back)
    assert rep2.info["design_file"]["arm_differs"] == ["link2.tip_mass: 0.5 → 0.6"]
    assert rep2.result.success and abs(rep2.metrics["final_theta_2"] - 0.3) < 1e-3
    from flexarm.report import control_tables

    head = dict(zip(*(list(c.cells) for c in control_tables(rep2)[0].columns)))
    assert head["design file"] == f"made on {sc.name}; this arm differs in link2.tip_mass: 0.5 → 0.6"
    assert head["final θ (rad)"] == ", ".join(f"{rep2.metrics[f'final_theta_{j}']:.6g}" for j in (1, 2))
    # on the rig that `flexarm identify` fits (its root gauge has the design's name), with a fitted EI: reported
    # under the name --fit uses
    rig = Scenario.from_toml(ROOT / "examples" / "seed000_rig.toml")
    rig_links = list(rig.arm.links)
    rig_links[1] = dataclasses.replace(rig_links[1], EI=26.8)
    rep3 = run_controller(dataclasses.replace(rig, arm=rig.arm.replace(links=tuple(rig_links))), design=back)
    assert rep3.info["design_file"]["arm_differs"] == ["link2.EI: 26.055 → 26.8"]
    assert rep3.result.success and max(abs(rep3.metrics[f"final_theta_{j}"] - 0.3) for j in (1, 2)) < 1e-2
    # the loop's end: the design's controller.t_end (the rig has no [controller]), or flexarm control --t-end
    assert rep3.result.t[-1] == 2.5
    rep4 = run_controller(dataclasses.replace(rig, arm=rig.arm.replace(links=tuple(rig_links))), design=back, t_end=3.0)
    assert rep4.result.t[-1] == 3.0 and 0.0 < rep4.metrics["joint_1"]["settling_time"] < 3.0
    assert np.array_equal(rep4.result.t[: rep3.result.t.size], rep3.result.t)  # the same output rows, and more
    assert max(abs(rep4.metrics[f"final_theta_{j}"] - 0.3) for j in (1, 2)) < 1e-3
    short = run_controller(dataclasses.replace(rig, arm=rig.arm.replace(links=tuple(rig_links))), design=back,
                           t_end=1.2345)
    t = short.result.t  # the loop's end is a row, after the scenario's last one before it
    assert t[-1] == 1.2345 and t[-2] < 1.2345 < t[-2] + rig.simulation.dt_output
    # on a scenario without the observer's sensors: refused, saying the design reads them
    with pytest.raises(ControlError, match="--design: the saved design's observer reads the measurements enc1, "
                                           "enc2, sg_0: 'enc1', 'enc2' and 'sg_0' are not signals of this scenario "
                                           "an observer can read; available: theta_1, "):
        run_controller(Scenario.from_toml(ROOT / "examples" / "seed000_pulse.toml"), design=back)
    # on an arm of other links: refused, naming them
    rigid = dataclasses.replace(sc, arm=sc.arm.replace(links=(links[0], links[0])))
    with pytest.raises(ControlError, match=r"links \['rigid', 'flexible'\]; this arm has links \['rigid', 'rigid'\]"):
        run_controller(rigid, design=back)
    # a damaged file
    data["K"][0][0] += 1.0
    (tmp_path / "bad.json").write_text(json.dumps(data))
    with pytest.raises(ControlError, match="digest does not match"):
        Design.load(tmp_path / "bad.json")


@pytest.mark.parametrize("name", ["d.json", "d.nc"])
def test_cli_control_saves_and_runs_a_design(tmp_path, name):
    text = LQG.read_text().replace("plant_modes = 10", "plant_modes = 3\ncompare_pd = false\nt_end = 0.5")
    (tmp_path / "a.toml").write_text(text)
    runner = CliRunner()
    out = runner.invoke(app, ["control", str(tmp_path / "a.toml"), "-q", "--json", "--save-design",
                              str(tmp_path / name)])
    assert out.exit_code == 0, out.output
    first = json.loads(out.output)
    assert first["K_states"][0] == "theta_1" and first["K_units"][0] == "N m/rad"
    # the design on a scenario without [controller]: the design's table sets the run
    (tmp_path / "b.toml").write_text(text[: text.index("[controller]")] + text[text.index("[[sensors]]"):])
    out = runner.invoke(app, ["control", str(tmp_path / "b.toml"), "-q", "--json", "--design", str(tmp_path / name)])
    assert out.exit_code == 0, out.output
    second = json.loads(out.output)
    assert second["metrics"]["final_theta_1"] == pytest.approx(first["metrics"]["final_theta_1"], abs=1e-12)
    out = runner.invoke(app, ["control", str(tmp_path / "a.toml"), "--save-design", str(tmp_path / "d.txt")])
    assert out.exit_code == 2 and "--save-design" in out.output and ".json" in out.output


@pytest.mark.parametrize("change, message", [
    ('measurements = ["enc1", "enc2", "sg_0"]', None),
    ('measurements = ["enc1", "enc3", "sg_0"]', "controller.measurements: 'enc3' is not a signal of this scenario"),
    ("sample_time = 0.0", "controller.sample_time = 0.0 is not allowed; expected a finite number > 0"),
    ("torque_limit = [1.0, -0.5]", "controller.torque_limit = [1.0, -0.5] is not allowed"),
    ("t_end = 5.0", "controller.t_end = 5.0 is not allowed; expected at most [simulation] t_end = 3 s"),
    ("sample_time = 10.0", "controller.sample_time = 10.0 is not allowed; expected at most the closed loop's "
                           "length, 3 s"),
    ("t_end = 0.5\nsample_time = 0.6", "controller.sample_time = 0.6 is not allowed; expected at most the closed "
                                       "loop's length, 0.5 s"),
])
def test_bad_closed_loop_settings_are_refused_when_read(tmp_path, change, message):
    text = LQG.read_text()
    key = change.split(" = ")[0]
    if key == "measurements":
        text = text.replace('measurements = ["enc1", "enc2", "sg_0"]', change)
        text = text.replace("noise = { enc1 = 2e-7, enc2 = 2e-7, sg_0 = 1e-12 }",
                            "noise = { " + ", ".join(f"{n} = 1e-7" for n in json.loads(change.split(" = ")[1])) + " }")
    else:
        text = text.replace("plant_modes = 10", f"plant_modes = 10\n{change}")
    (tmp_path / "c.toml").write_text(text)
    if message is None:
        Scenario.from_toml(tmp_path / "c.toml")
        return
    with pytest.raises(ScenarioError) as info:
        Scenario.from_toml(tmp_path / "c.toml")
    assert message in str(info.value)
    if key == "measurements":
        assert "available: theta_1, theta_2" in str(info.value) and "enc1" in str(info.value)


def test_a_measurement_listed_twice_is_named(tmp_path):
    text = LQG.read_text().replace('measurements = ["enc1", "enc2", "sg_0"]', 'measurements = ["enc1", "enc1", "sg_0"]')
    (tmp_path / "twice.toml").write_text(text)
    with pytest.raises(ScenarioError, match=r"controller.measurements = \['enc1', 'enc1', 'sg_0'\] is not allowed: "
                                            r"'enc1' is listed twice"):
        Scenario.from_toml(tmp_path / "twice.toml")


def test_an_observer_that_cannot_see_the_arm_says_what_failed(tmp_path):
    # one joint's encoder alone: the other joint's rigid motion is not observable, so the Kalman Riccati equation
    # has no stabilizing solution
    text = LQG.read_text().replace('measurements = ["enc1", "enc2", "sg_0"]', 'measurements = ["enc1"]')
    text = text.replace("noise = { enc1 = 2e-7, enc2 = 2e-7, sg_0 = 1e-12 }", "noise = { enc1 = 2e-7 }")
    (tmp_path / "one.toml").write_text(text)
    with pytest.raises(ControlError) as info:
        run_controller(Scenario.from_toml(tmp_path / "one.toml"))
    assert str(info.value).startswith("controller.measurements ['enc1']: the Kalman observer's Riccati equation has "
                                      "no stabilizing solution")


def test_ctrl_c_stops_flexarm_control_with_a_line_and_status_130(tmp_path):
    import signal
    import subprocess
    import sys

    text = LQG.read_text().replace("plant_modes = 10", "plant_modes = 3\ncompare_pd = false")
    text = text.replace("t_end = 3.0", "t_end = 1e4").replace("dt_output = 0.001", "dt_output = 0.1")
    (tmp_path / "long.toml").write_text(text)
    proc = subprocess.Popen([sys.executable, "-m", "flexarm.cli", "control", str(tmp_path / "long.toml"), "--json",
                             "--save-design", str(tmp_path / "d.json")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    for _ in range(200):  # until the closed loop runs (its first progress line)
        line = proc.stderr.readline()
        if not line or "simulating" in line:
            break
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "stopped: the lqg's closed loop was interrupted at t = " in err and "Traceback" not in err
    # what was computed is kept: the metrics of the run up to there, and the design (made before the loop)
    got = json.loads(out)
    assert got["metrics"]["success"] is False and got["metrics"]["message"].startswith("interrupted at t = ")
    assert got["metrics"]["message"].endswith("(SIGINT)") and 0.0 <= got["metrics"]["final_theta_1"] <= 0.31
    assert Design.load(tmp_path / "d.json").feedback.K.shape == (2, 6)


def test_a_library_run_stopped_by_a_signal_raises_or_returns_what_it_computed(monkeypatch):
    """run_controller follows simulate's on_signal: a Ctrl-C during the closed loop raises Interrupted with the
    run up to there ("raise"), or returns the report of that run, marked interrupted, its PD baseline not run
    ("return"). The signal is the handler's effect (stop_signal set) once the loop has passed 0.5 s."""
    import flexarm.simulation.simulate as simulation
    from flexarm.simulation.monitor import Interrupted, RunMonitor

    update = RunMonitor.update

    def signalled(self, t):
        if t >= 0.5:
            self.stop_signal = "SIGINT"
        update(self, t)

    monkeypatch.setattr(RunMonitor, "update", signalled)
    monkeypatch.setattr(simulation, "CHUNK_STEPS", 20)  # (the run checks for a stop between chunks of steps)
    sc = Scenario.from_toml(LQG)
    sc = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, plant_modes=3))
    with pytest.raises(Interrupted) as info:
        run_controller(sc, energies=False)
    res = info.value.result
    assert res.interrupted and res.message.startswith("interrupted at t = ") and 0.5 <= res.t[-1] < 3.0
    rep = run_controller(sc, energies=False, on_signal="return")
    assert rep.interrupted == "SIGINT" and rep.result.interrupted and rep.baseline is None
    assert rep.metrics["success"] is False and rep.metrics["message"] == rep.result.message
    assert rep.metrics["final_theta_1"] == rep.result.theta[0][-1] and 0.5 <= rep.result.t[-1] < 3.0
    assert rep.info["pd_equal_bandwidth"].startswith("not run: the lqg's closed loop was interrupted at t = ")
    with pytest.raises(ValueError, match="on_signal = 'ignore' is not allowed; expected one of raise, return"):
        run_controller(sc, on_signal="ignore")

def test_a_controller_period_or_end_outside_the_run_is_refused_when_read(tmp_path):
    mpc = (ROOT / "examples" / "seed000_mpc.toml").read_text()
    (tmp_path / "m.toml").write_text(mpc.replace("dt = 0.01 ", "dt = 5.0 "))
    with pytest.raises(ScenarioError, match=r"controller.dt = 5.0 is not allowed; expected at most the closed "
                                            r"loop's length, 3 s"):
        Scenario.from_toml(tmp_path / "m.toml")
    text = LQG.read_text().replace("t_end = 3.0", "t_start = 1.0\nt_end = 3.0")
    (tmp_path / "c.toml").write_text(text.replace("plant_modes = 10", "plant_modes = 10\nt_end = 0.5"))
    with pytest.raises(ScenarioError, match=r"controller.t_end = 0.5 is not allowed; expected after \[simulation\] "
                                            r"t_start = 1 s, where the closed loop starts"):
        Scenario.from_toml(tmp_path / "c.toml")


def _lqg_design_and_plant(modes: int):
    """The LQG example's design at (0.3, 0.3) (its linear model, LQR and Kalman observer), and a plant of ``modes``
    modes with the scenario's output map."""
    from flexarm import Model
    from flexarm.analysis import linearize

    sc = Scenario.from_toml(LQG)
    cs = sc.controller
    dm = sc.model()
    lm = linearize(dm, [0.3, 0.3], outputs=sc.output_map(dm))
    fb, ob = lqr(lm, cs.weights, cs.r), kalman(lm, cs.measurements, cs.noise, cs.process_noise)
    plant = Model(sc.arm.with_modes(modes))
    return lm, fb, ob, plant, sc.output_map(plant)


def test_a_sampled_loop_started_late_samples_from_its_start():
    """The arm and a constant reference are time-invariant: a sampled LQG run from t = 1 s equals the one from 0
    (its controller had caught up the 500 samples between 0 and 1 s at the first instant)."""
    lm, fb, ob, plant, omap = _lqg_design_and_plant(4)
    runs = [simulate_closed_loop(plant, (s, s + 0.1), fb, ["0.3", "0.3"], observer=ob, y0=np.zeros(plant.n_state),
                                 t_eval=s + np.linspace(0.0, 0.1, 51), outputs=omap, sample_time=2e-3)
            for s in (0.0, 1.0, 1.001)]
    assert [r.attrs["samples"] for r in runs] == [50, 50, 50]  # (it had been 550 from t = 1 s)
    for r in runs[1:]:
        assert np.max(np.abs(r.theta - runs[0].theta)) < 1e-9 and np.max(np.abs(r.tau - runs[0].tau)) < 1e-6


def test_a_kalman_observer_is_designed_under_gravity():
    """Under gravity python-control had refused B Q Bᵀ left 2e-16 unsymmetric by rounding ("QN must be a symmetric
    matrix", reported as unobservable) at 4 of these 5 targets; and at θ = (0, 0), where the design model has an
    eigenvalue at 0, the Schur reordering of the unscaled problem (R from 1e-12 to 2e-7) fails or not by the
    rounding of W. At every target the observer equals the dual Riccati solution of scipy's unbalanced
    solve_continuous_are, and lqe's on the unscaled problem where lqe solves it."""
    import control
    import scipy.linalg

    from flexarm import AIM, Model
    from flexarm.analysis import linearize

    sc = Scenario.from_toml(LQG)
    cs = sc.controller
    arm = sc.arm.replace(gravity=9.81)
    scg = dataclasses.replace(sc, arm=arm)
    d = AIM(1).reduce(Model(arm))
    for target in ([0.3, 0.3], [0.5, -0.2], [1.5707963, 0.0], [0.0, 0.0], [1.0, 0.5]):
        lm = linearize(d, target, outputs=scg.output_map(d))
        ob = kalman(lm, cs.measurements, cs.noise, cs.process_noise)
        assert np.max(ob.poles.real) < -5.0
        idx = [lm.output_labels.index(m) for m in cs.measurements]
        W = cs.process_noise * lm.B @ lm.B.T
        W, C, R = 0.5 * (W + W.T), lm.C[idx], np.diag([cs.noise[m] for m in cs.measurements])
        P = scipy.linalg.solve_continuous_are(lm.A.T, C.T, W, R, balanced=False)
        gains = [np.linalg.solve(R, C @ P).T]
        try:
            gains.append(control.lqe(lm.A, np.eye(lm.A.shape[0]), C, W, R)[0])
        except Exception:  # noqa: BLE001 - (the reordering, at (0, 0), by the rounding of W)
            assert target == [0.0, 0.0]
        # (the W differ by rounding, which the Riccati solve amplifies: measured up to 1e-10 of the largest gain)
        for L in gains:
            assert np.max(np.abs(ob.L - L)) < 1e-7 * np.max(np.abs(L))
    with pytest.raises(ControlError, match=r"are not allowed; expected variances > 0"):
        kalman(lm, cs.measurements, {**cs.noise, "enc1": -1e-7}, cs.process_noise)
    with pytest.raises(ControlError, match=r"noise: no variance for 'enc2'"):
        kalman(lm, ["enc1", "enc2"], {"enc1": 1e-7}, 1e-2)


def test_a_kalman_observer_measures_only_outputs_linear_in_the_state():
    """A tip's position is linear in the state only about the design point: the closed loop, which reads the
    measurements through one matrix, cannot run an observer of it, so the design refuses it as the closed loop
    does; the outputs linear in (q, q̇) are kept with the linear model and travel with a saved design."""
    from flexarm import AIM, Model
    from flexarm.analysis import linearize
    from flexarm.control.design import _linear_from_dict, _linear_to_dict

    sc = Scenario.from_toml(LQG)
    cs = sc.controller
    d = AIM(1).reduce(Model(sc.arm))
    lm = linearize(d, [0.3, 0.3], outputs=sc.output_map(d))
    assert "x_tip_2" in lm.output_labels and "x_tip_2" not in lm.linear_outputs
    assert {"theta_1", "omega_2", "w_tip_2", "M_root_2", *cs.measurements} <= set(lm.linear_outputs)
    for name in ("x_tip_2", "y_tip_1"):
        with pytest.raises(ControlError, match=rf"measurement '{name}' is not allowed; expected joint angles"):
            kalman(lm, [*cs.measurements, name], {**cs.noise, name: 1e-6}, cs.process_noise)
    # without gravity, a joint's rigid motion that no measurement sees keeps its pole at 0: refused, not returned as
    # an observer that never converges (the solve can return one, with a gain of 1e6)
    for target in ([-0.7, 1.2], [0.3, 0.3]):
        lm2 = linearize(d, target, outputs=sc.output_map(d))
        with pytest.raises(ControlError, match=r"not all observable from these measurements"):
            kalman(lm2, ["enc1", "sg_0"], cs.noise, cs.process_noise)
    back = _linear_from_dict(json.loads(json.dumps(_linear_to_dict(lm))))
    assert back.linear_outputs == lm.linear_outputs
    old = {k: v for k, v in _linear_to_dict(lm).items() if k != "linear_outputs"}  # a file from before
    assert _linear_from_dict(old).linear_outputs is None


@pytest.mark.parametrize("target", [[1.0, 0.5], [0.3, 0.3]])
def test_an_lqg_holds_a_plant_at_rest_in_its_equilibrium_under_gravity(target):
    """The observer's measurement offset is the plant's own at rest at the target (its sag included): the LQG then
    leaves a plant in equilibrium there (it had drifted 1 mrad off at (1.0, 0.5) and 8.4 mrad at (0.3, 0.3))."""
    from flexarm import AIM, Model
    from flexarm.analysis import linearize

    sc = Scenario.from_toml(LQG)
    cs = sc.controller
    arm = sc.arm.replace(gravity=9.81)
    scg = dataclasses.replace(sc, arm=arm)
    d = AIM(1).reduce(Model(arm))
    lm = linearize(d, target, outputs=scg.output_map(d))
    fb, ob = lqr(lm, cs.weights, cs.r), kalman(lm, cs.measurements, cs.noise, cs.process_noise)
    plant = Model(arm.with_modes(4))
    omap = scg.output_map(plant)
    rest = linearize(plant, target, outputs=omap)
    res = simulate_closed_loop(plant, (0.0, 5.0), fb, [repr(v) for v in target], observer=ob,
                               y0=np.r_[rest.q0, 0 * rest.q0], outputs=omap)
    assert np.max(np.abs(res.theta[:, -1] - target)) < 1e-8


def test_closed_loop_arguments_are_named_when_wrong():
    lm, fb, ob, plant, omap = _lqg_design_and_plant(3)
    run = functools.partial(simulate_closed_loop, plant, (0.0, 0.02), fb, outputs=omap)
    with pytest.raises(ControlError, match=r"discretization = 'bogus' is not allowed; expected one of zoh"):
        run(["0.3", "0.3"], observer=ob, sample_time=1e-3, discretization="bogus")
    with pytest.raises(ControlError, match=r"reference = '0.3' is not allowed; expected 2 joint-angle expressions"):
        run("0.3")
    with pytest.raises(ControlError, match=r"sample_time = True is not allowed"):
        run(["0.3", "0.3"], sample_time=True)
    with pytest.raises(ControlError, match=r"torque_limit = \[1, 1, 1\] is not allowed; expected one limit > 0"):
        run(["0.3", "0.3"], torque_limit=[1, 1, 1])
    assert run(["0.3", "0.3"], sample_time=np.float32(1e-3)).success  # a NumPy number is a number
    with pytest.raises(ControlError, match=r"r = \[1, 1, 1\] is not allowed; expected one torque weight > 0"):
        lqr(lm, Scenario.from_toml(LQG).controller.weights, [1, 1, 1])
    with pytest.raises(ControlError, match=r"r = nan is not allowed"):
        lqr(lm, Scenario.from_toml(LQG).controller.weights, float("nan"))
    with pytest.raises(ControlError, match=r"^reference\[1\] \(joint 2\): expression 'foo': unknown name 'foo'"):
        run(["0.3", "foo"])
    from flexarm.analysis import linearize as _linearize

    clamped = _linearize(plant, [0.0, 0.0], joints="clamped")  # (no torque acts on its states)
    assert clamped.B.shape[1] == 0
    with pytest.raises(ControlError, match=r"the design model has no inputs \(joints = 'clamped'"):
        lqr(clamped, {"w_tip_2": 1.0})
