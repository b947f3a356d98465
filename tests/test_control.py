"""Controllers designed on reduced models and checked on the full nonlinear arm."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from flexarm import AIM, Model, simulate
from flexarm.analysis import linearize
from flexarm.cli import app
from flexarm.control import make, shape_expression, vibration
from flexarm.control.design import bandwidth, closed_loop_poles, lqr, lqr_joint_bandwidth
from flexarm.control.experiment import run_controller
from flexarm.scenario import Scenario, ScenarioError
from flexarm.inputs.torques import PDController

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
WEIGHTS = {"w_tip_2": 1e6, "theta_1": 100.0, "theta_2": 100.0, "edot_2_1": 1e4}


@pytest.fixture(scope="module")
def lqr_report():
    return run_controller(Scenario.from_toml(EXAMPLES / "seed000_lqr.toml"))


def test_lqr_on_aim_is_stable_on_the_ten_mode_arm():
    arm = Scenario.from_toml(EXAMPLES / "seed000_pulse.toml").arm
    design = AIM(1).reduce(Model(arm))
    target = [0.3, 0.3]
    fb = lqr(linearize(design, target), WEIGHTS)
    assert np.all(fb.poles.real < 0)
    for n in (3, 5, 10):  # the modes the design never saw stay stable (no spillover instability)
        poles = closed_loop_poles(linearize(Model(arm.with_modes(n)), target), fb)
        assert poles.real.max() < -2.0, (n, poles.real.max())


def test_lqr_damps_the_tip_vibration_faster_than_pd_of_equal_bandwidth(lqr_report):
    rep = lqr_report
    m, pd = rep.metrics, rep.baseline_metrics
    assert m["success"] and pd["success"]
    for i in (1, 2):
        assert m[f"final_theta_{i}"] == pytest.approx(0.3, abs=2e-4)
    # the PD really has the LQR's joint bandwidth (the linear closed loops of the plant)
    plant = Model(rep.settings and Scenario.from_toml(EXAMPLES / "seed000_lqr.toml").arm.with_modes(10))
    lpd = linearize(plant, [0.3, 0.3], joints={"kp": pd["kp"], "kd": pd["kd"]})
    n = lpd.A.shape[0] // 2
    for j, target in enumerate(rep.info["joint_bandwidth_hz"]):
        C = np.zeros((1, 2 * n))
        C[0, j] = 1.0
        assert bandwidth(lpd.A, lpd.B[:, j:j + 1] * pd["kp"][j], C) == pytest.approx(target, rel=1e-3)
    lqr_v, pd_v = m["tip_2"]["vibration_settling_time_s"], pd["tip_2"]["vibration_settling_time_s"]
    assert pd_v / lqr_v > 5  # measured 15×: 0.099 s against 1.45 s
    assert m["tip_2"]["vibration_peak_m"] < pd["tip_2"]["vibration_peak_m"] / 3
    assert m["tip_2"]["peak_m"] < pd["tip_2"]["peak_m"]


def test_lqg_reads_encoders_and_a_strain_gauge_and_settles_the_ten_mode_arm():
    sc = Scenario.from_toml(EXAMPLES / "seed000_lqg.toml")
    sc = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, compare_pd=False))
    rep = run_controller(sc)
    assert rep.result.success
    assert np.all(np.array(rep.info["observer_poles"]).real < 0)
    for i in (1, 2):
        assert rep.metrics[f"final_theta_{i}"] == pytest.approx(0.3, abs=2e-4)
    assert rep.metrics["tip_2"]["vibration_settling_time_s"] < 0.3  # measured 0.256 s (the PD of equal bandwidth: 1.45 s)
    # the observer's estimate of the first mode follows the plant's
    est = np.array(rep.result.attrs["observer"])[:, rep.design.state_labels.index("e_2_1")]
    true = rep.result.q[:, rep.result.physical.links[1].offset]
    assert np.max(np.abs(est[len(est) // 4:] - true[len(est) // 4:])) < 0.05 * np.max(np.abs(true))


def _payload_plant(arm, payload):
    links = list(arm.links)
    links[1] = dataclasses.replace(links[1], tip_mass=payload)
    return Model(arm.replace(links=tuple(links)).with_modes(5))


def test_shapers_remove_the_residual_vibration_of_a_fast_move():
    arm = Scenario.from_toml(EXAMPLES / "seed000_pulse.toml").arm
    kp, kd = [20.0, 8.0], [5.0, 2.0]
    target = [0.5, 0.0]
    lm = linearize(_payload_plant(arm, 0.5), target, joints={"kp": kp, "kd": kd})
    mode = min((m for m in lm.modes() if m.frequency_hz > 5), key=lambda m: m.frequency_hz)
    reference = ["0.5*min(t/0.02, 1)", "0"]
    t = np.linspace(0.0, 2.0, 4001)

    def residual(payload, texts):
        res = simulate(_payload_plant(arm, payload), (0.0, 2.0), PDController(texts, kp, kd), t_eval=t,
                       rtol=1e-9, atol=1e-12)
        return np.nanmax(np.abs(vibration(t, res.tip_deflection(2), 1 / mode.frequency_hz)[t >= 1.0]))

    shaped = {k: [shape_expression(r, make(k, 2 * np.pi * mode.frequency_hz, mode.damping_ratio)) for r in reference]
              for k in ("zv", "zvd")}
    base = residual(0.5, reference)
    assert 1 - residual(0.5, shaped["zv"]) / base >= 0.95  # measured 97.7 %
    for payload in (0.4, 0.45, 0.55, 0.6):  # ±20 % payload error, shaper designed at 0.5 kg
        assert 1 - residual(payload, shaped["zvd"]) / residual(payload, reference) >= 0.90  # measured >= 97.7 %


def test_lqr_joint_bandwidth_is_the_closed_loop_one():
    arm = Scenario.from_toml(EXAMPLES / "seed000_pulse.toml").arm
    lm = linearize(AIM(1).reduce(Model(arm)), [0.3, 0.3])
    fb = lqr(lm, WEIGHTS)
    bw = lqr_joint_bandwidth(fb, 2)
    j = fb.state_labels.index("theta_2")
    Acl = lm.A - lm.B @ fb.K
    H = lambda f: (np.linalg.solve(2j * np.pi * f * np.eye(Acl.shape[0]) - Acl, lm.B @ fb.K[:, j]))[j]  # noqa: E731
    assert abs(H(bw)) == pytest.approx(abs(H(1e-4)) / np.sqrt(2), rel=1e-3)
    assert fb.joint_bandwidth_hz == (lqr_joint_bandwidth(fb, 1), bw)  # (the feedback's own, computed once)


@pytest.mark.parametrize("change, message", [
    ({"type": "hinf"}, "controller.type = 'hinf' is not allowed; expected one of pd, lqr, lqg, mpc"),
    ({"type": "mpc", "horizon": 1}, "controller.horizon = 1 is not allowed; expected an integer 2..400"),
    ({"type": "mpc", "shaper": "zvd"}, "controller.shaper does not apply to type = 'mpc'"),
    ({"type": "mpc", "dt": 0.0}, "controller.dt = 0.0 is not allowed"),
    ({"dt": 0.01}, "controller.dt does not apply to type = 'lqr' (only mpc)"),
    ({"kp": [1.0, 1.0]}, "controller.kp does not apply to type = 'lqr'"),
    ({"weights": {"w_tip_9": 1.0}}, "controller.weights: 'w_tip_9' is neither an output nor a state of this "
                                    "scenario; expected one of theta_1,"),
    ({"weights": {"w_tip_2": 0.0, "theta_1": 0}}, "every weight is 0, so the lqr would apply no feedback"),
    ({"type": "pd", "weights": None, "kp": [2.0, 0.0], "kd": [0.1, 0.1]},
     "controller.kp = [2.0, 0.0] is not allowed; expected numbers > 0"),
    ({"weights": {"edot_2_3": 1.0}}, "controller.weights: 'edot_2_3' is neither an output nor a state of this "
                                     "scenario; expected one of theta_1,"),  # (the AIM(1 of 3) design keeps edot_2_1)
    ({"target": [0.3]}, "controller.target = [0.3] is not allowed; expected 2 finite numbers"),
    ({"shaper": "zvdd"}, "controller.shaper = 'zvdd' is not allowed"),
    ({"plant_modes": 0}, "controller.plant_modes = 0 is not allowed; expected an integer 1..40"),
])
def test_bad_controller_settings_name_the_key_(tmp_path, change, message):
    _check_bad_setting(tmp_path, change, message)


def _toml(v):
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return f'"{v}"' if isinstance(v, str) else repr(v)


def _check_bad_setting(tmp_path, change, message):
    text = (EXAMPLES / "seed000_lqr.toml").read_text()
    data = {"type": "lqr", "target": [0.3, 0.3], "weights": {"w_tip_2": 1e6}, **change}
    data = {k: v for k, v in data.items() if v is not None}
    body = "[controller]\n" + "\n".join(f"{k} = {_toml(v)}" for k, v in data.items())
    (tmp_path / "c.toml").write_text(text[: text.index("[controller]")] + body + "\n")
    with pytest.raises(ScenarioError) as info:
        Scenario.from_toml(tmp_path / "c.toml")
    assert message in str(info.value)


def test_cli_control_json():
    res = CliRunner().invoke(app, ["control", str(EXAMPLES / "seed000_shaped_move.toml"), "--json", "-q"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert data["type"] == "pd" and data["shaper"]["kind"] == "zvd" and len(data["shaper"]["times"]) == 3
    assert sum(data["shaper"]["amplitudes"]) == pytest.approx(1.0)
    assert data["metrics"]["final_theta_1"] == pytest.approx(0.5, abs=1e-3)


@pytest.mark.parametrize("w_tip", [1e6, 1e8, 1e10])
def test_the_lqr_is_python_controls_for_the_documented_weights(w_tip):
    """K is python-control's lqr on the exported linear model with Q = Σ w cᵀc exactly (no added weight, which had
    changed K by 152 % at w = 1e10), until a mode neither decays nor is weighted: then every state gets 1e-9 of Q's
    largest diagonal, and the design says so."""
    import control

    arm = Scenario.from_toml(EXAMPLES / "seed000_pulse.toml").arm
    lm = linearize(AIM(1).reduce(Model(arm)), [0.3, 0.3])
    weights = {**WEIGHTS, "w_tip_2": w_tip}
    sys = lm.to_control()
    C = np.asarray(sys.C)
    Q = sum(w * np.outer(C[list(sys.output_labels).index(k)], C[list(sys.output_labels).index(k)]) if k in
            sys.output_labels else w * np.outer(np.eye(6)[list(sys.state_labels).index(k)],
                                                np.eye(6)[list(sys.state_labels).index(k)]) for k, w in weights.items())
    K, _, _ = control.lqr(sys, Q, np.eye(2))
    fb = lqr(lm, weights)
    assert not fb.regularized
    assert np.allclose(fb.K, K, rtol=1e-9, atol=1e-9 * np.max(np.abs(K)))
    only_tip = lqr(lm, {"w_tip_2": 1e6})  # the joints' rigid motion unweighted: no solution without the addition
    assert only_tip.regularized and np.max(only_tip.poles.real) < 0
    with pytest.raises(ValueError, match="'edot_2_3' is neither an output nor a state"):  # not a Riccati failure
        lqr(lm, {**WEIGHTS, "edot_2_3": 1.0})


def test_ctrl_c_during_the_pd_baseline_keeps_the_designs_complete_run(tmp_path, monkeypatch):
    """The LQR's closed loop has run: a Ctrl-C while its PD baseline is being made keeps its metrics and the
    saved design, says what was stopped, and exits 130 (it had said 'nothing more was computed')."""
    import flexarm.control.design as design

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    text = (EXAMPLES / "seed000_lqr.toml").read_text().replace("plant_modes = 10", "plant_modes = 3\nt_end = 1.0")
    (tmp_path / "lqr.toml").write_text(text)
    monkeypatch.setattr(design, "pd_equal_bandwidth", interrupted)
    with pytest.raises(KeyboardInterrupt):  # the library's default: the signal goes on to its caller
        run_controller(Scenario.from_toml(tmp_path / "lqr.toml"), energies=False)
    rep = run_controller(Scenario.from_toml(tmp_path / "lqr.toml"), energies=False, on_signal="return")
    assert rep.interrupted == "SIGINT" and rep.baseline_metrics is None and rep.result.success
    assert rep.metrics["final_theta_1"] == pytest.approx(0.3, abs=0.05)
    assert rep.info["pd_equal_bandwidth"] == "the PD baseline was interrupted (SIGINT) before its run, not compared"
    out = CliRunner().invoke(app, ["control", str(tmp_path / "lqr.toml"), "-q", "--save-design",
                                   str(tmp_path / "d.json")])
    assert out.exit_code == 130 and (tmp_path / "d.json").exists()
    assert "stopped: the PD baseline was interrupted (SIGINT) before its run, not compared; the lqr's closed loop " \
           "above is complete" in out.output


def test_ctrl_c_before_any_run_says_so(tmp_path, monkeypatch):
    import flexarm.control.experiment as experiment

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(experiment, "make_design", interrupted)
    out = CliRunner().invoke(app, ["control", str(EXAMPLES / "seed000_lqr.toml"), "-q"])
    assert out.exit_code == 130 and "stopped: interrupted (SIGINT); nothing more written" in out.output


def test_a_regularized_design_says_so_after_a_round_trip(tmp_path):
    from flexarm.control.design import Design

    arm = Scenario.from_toml(EXAMPLES / "seed000_pulse.toml").arm
    lm = linearize(AIM(1).reduce(Model(arm)), [0.3, 0.3])
    for weights, regularized in (({"w_tip_2": 1e6}, True), (WEIGHTS, False)):
        fb = lqr(lm, weights)
        back = Design.load(Design(fb).save(tmp_path / "d.json"))
        assert fb.regularized is regularized and back.feedback.regularized is regularized
        assert np.array_equal(back.feedback.K, fb.K)


def test_a_missing_design_file_is_refused_before_the_scenario_is_read(tmp_path):
    missing = tmp_path / "none.json"
    res = CliRunner().invoke(app, ["control", str(tmp_path / "no_scenario.toml"), "--design", str(missing)])
    assert res.exit_code == 2 and f"--design '{missing}': no such file" in res.output and "Traceback" not in res.output


def test_a_saved_lqg_runs_again_where_its_weights_name_a_mode_beyond_the_arms():
    """A design's weights made its gains, which it keeps: running it again checks its observer's measurements, not
    the weights (edot_2_4 is a state of the AIM(4 of 6) design model, not of the arm's own three modes)."""
    import tomllib

    d = tomllib.loads((EXAMPLES / "seed000_lqg.toml").read_text())
    d["reduction"] = {"method": "aim", "keep": 4, "of": 6}
    d["controller"]["weights"] = {**d["controller"]["weights"], "edot_2_4": 1.0}
    d["controller"]["t_end"] = d["simulation"]["t_end"] = 0.2
    sc = Scenario.from_dict(d, base_dir=EXAMPLES, name="lqg_4_of_6")
    first = run_controller(sc, energies=False)
    again = run_controller(sc, design=first.saved, energies=False)
    assert "edot_2_4" in first.saved.feedback.state_labels and again.result.success
    assert np.array_equal(again.result.theta, first.result.theta)  # the same design on the same plant


def test_a_pd_baseline_that_ends_as_a_signal_comes_is_kept(tmp_path, monkeypatch):
    """A Ctrl-C in the last stretch of the PD baseline's run: its run is complete, so with on_signal="return" the
    comparison is kept and the report marked interrupted; the default raises with that complete run."""
    from flexarm.simulation.monitor import Interrupted, RunMonitor

    update = RunMonitor.update
    monitors: list[int] = []

    def at_the_baselines_end(self, t):
        if id(self) not in monitors:
            monitors.append(id(self))
        if monitors.index(id(self)) == 1 and t >= self.t1:  # the second run: the PD baseline
            self.stop_signal = "SIGINT"
        update(self, t)

    monkeypatch.setattr(RunMonitor, "update", at_the_baselines_end)
    text = (EXAMPLES / "seed000_lqr.toml").read_text().replace("plant_modes = 10", "plant_modes = 3\nt_end = 1.0")
    (tmp_path / "lqr.toml").write_text(text)
    sc = Scenario.from_toml(tmp_path / "lqr.toml")
    rep = run_controller(sc, energies=False, on_signal="return")
    assert rep.interrupted == "SIGINT" and rep.result.success and rep.baseline.success
    assert rep.baseline_metrics["final_theta_1"] == rep.baseline.theta[0][-1] and "kp" in rep.baseline_metrics
    monitors.clear()
    with pytest.raises(Interrupted) as info:
        run_controller(sc, energies=False)
    assert info.value.result.success and info.value.result.t[-1] == 1.0
