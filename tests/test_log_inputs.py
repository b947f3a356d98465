"""Logs that drive the model (measured torques), and the checks of a log against the model: columns that match
nothing, missing sensors, a time column in the wrong unit, --noise names, --out over the inputs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from flexarm.cli import app
from flexarm.inputs.torques import ExpressionTorque, InputError, TabulatedTorque, input_from_dict
from flexarm.measurements import (LogError, check_time_step, column_warnings, parse_parameters, read_log,
                                  scenario_with, scenario_with_log_input)
from flexarm.scenario import Scenario

from test_measurements import _scenario, _write_log

PULSE = 'torque = ["0.412*step(0.5 - t)", "0.412*step(0.5 - t)"]'
SMOOTH = 'torque = ["0.4*sin(6*t)", "-0.3*sin(9*t + 0.5)"]'  # smooth: a 1 kHz table reproduces it to ~1e-6


def _driven(tmp_path: Path) -> tuple[Path, Path, Path]:
    """(the scenario driven by an expression torque, a copy at zero torque, the run's log with its torques)."""
    path = _scenario(tmp_path, name="driven")
    text = path.read_text()
    assert PULSE in text
    path.write_text(text.replace(PULSE, SMOOTH))
    zero = tmp_path / "zero.toml"
    zero.write_text(text.replace(PULSE, "torque = [0.0, 0.0]"))
    res = Scenario.from_toml(path).run()
    law = ExpressionTorque(["0.4*sin(6*t)", "-0.3*sin(9*t + 0.5)"])
    tau = np.array([law.torque(float(t), None, None) for t in res.t])
    np.testing.assert_allclose(tau[:, 0], res.outputs["tau_1"], rtol=0, atol=1e-15)  # flexarm's own torque columns
    cols = {n: res.outputs[n] for n in ("theta_1", "theta_2", "tip")}
    log = _write_log(tmp_path / "driven.csv", res.t, {**cols, "tau_1": tau[:, 0], "tau_2": tau[:, 1]})
    return path, zero, log


@pytest.fixture(scope="module")
def driven(tmp_path_factory):
    return _driven(tmp_path_factory.mktemp("driven"))


def test_measured_torques_replay_the_run(driven):
    _, zero, log = driven
    args = ["compare", str(zero), str(log), "--json", "--signals", "theta_1,theta_2,tip"]
    res = CliRunner().invoke(app, args + ["--input-from-log", "tau_1,tau_2"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert list(data["sensors"]) == ["theta_1", "theta_2", "tip"]  # the torque columns are not compared
    for name in ("theta_1", "theta_2"):
        assert data["sensors"][name]["fit_percent"] > 99.99, (name, data["sensors"][name])
    assert data["sensors"]["tip"]["fit_percent"] > 99.9
    assert data["warnings"] == []  # tau_1, tau_2 drive the model: no "matches nothing" for them
    without = json.loads(CliRunner().invoke(app, args).output)  # the zero torque of the file: the arm stays at rest
    for name in ("theta_1", "theta_2"):
        assert without["sensors"][name]["fit_percent"] < 1.0
    bad = CliRunner().invoke(app, args[:-1] + ["tau_1", "--input-from-log", "tau_1,tau_2"])
    assert bad.exit_code == 2 and "tau_1 drives the model (--input-from-log)" in bad.output


def test_identify_with_the_measured_torques(driven, tmp_path):
    """A log of the driven arm at EI = 27: the zero-torque scenario driven by the log's torques recovers it."""
    path, zero, _ = driven
    stiff = tmp_path / "stiff.toml"
    stiff.write_text(path.read_text().replace("EI = 26.055", "EI = 27.0"))
    res = Scenario.from_toml(stiff).run()
    log = _write_log(tmp_path / "stiff.csv", res.t, {n: res.outputs[n] for n in ("tip", "theta_2", "tau_1", "tau_2")})
    fit = CliRunner().invoke(app, ["identify", str(zero), str(log), "--fit", "link2.EI", "--json",
                                   "--input-from-log", "tau_1,tau_2", "--noise", "tip=1e-6,theta_2=1e-5"])
    assert fit.exit_code == 0, fit.output
    out = json.loads(fit.stdout)
    assert out["parameters"]["link2.EI"]["value"] == pytest.approx(27.0, rel=2e-5)  # to interpolation error
    assert list(out["residual_rms"]) == ["tip", "theta_2"]  # the torques drive the model, are not fitted
    assert [w.split("'")[1] for w in out["warnings"][:3]] == ["strain_2_0", "enc1", "enc2"]


def test_the_log_input_is_a_table_of_a_new_scenario(driven):
    _, zero, log_path = driven
    sc = Scenario.from_toml(zero)
    log = read_log(log_path)
    new = scenario_with_log_input(sc, log, "tau_1, tau_2", offset=0.25)
    assert isinstance(sc.law, ExpressionTorque) and sc.input == {"torque": [0.0, 0.0]}  # the scenario is unchanged
    assert isinstance(new.law, TabulatedTorque) and new.law is new.input["table"]
    np.testing.assert_array_equal(new.law.t, log.t - 0.25)  # log time = model time + offset
    np.testing.assert_array_equal(new.law.values[:, 1], log.columns["tau_2"])
    assert not new.law.values.flags.writeable
    k = 700
    assert new.law.torque(log.t[k] - 0.25, None, None)[0] == log.columns["tau_1"][k]
    refit = scenario_with(new, parse_parameters(["link2.EI"], new.arm), [27.0])  # identify's copies keep the table
    assert refit.law is new.law and refit.arm.links[1].EI == 27.0
    holes = dict(log.columns)
    holes["tau_2"] = holes["tau_2"].copy()
    holes["tau_2"][10:20] = np.nan  # rows with a missing torque are left out
    gappy = scenario_with_log_input(sc, type(log)(path=log.path, t=log.t, columns=holes), ["tau_1", "tau_2"])
    assert gappy.law.t.size == log.t.size - 10
    assert input_from_dict({"table": new.law}, 2) is new.law  # [input] table given as a table already read
    with pytest.raises(InputError, match="input.table: the table has 2 torque columns but the arm has 3 joints"):
        input_from_dict({"table": new.law}, 3)


def test_bad_log_inputs_are_refused(driven, tmp_path):
    _, zero, log_path = driven
    sc = Scenario.from_toml(zero)
    log = read_log(log_path)
    with pytest.raises(LogError) as info:
        scenario_with_log_input(sc, log, "tau_1,torque_2")
    msg = str(info.value)
    assert "no column 'torque_2'" in msg and "(columns: theta_1, theta_2, tip, tau_1, tau_2)" in msg
    with pytest.raises(LogError, match="1 column given, but the arm has 2 joints"):
        scenario_with_log_input(sc, log, "tau_1")
    with pytest.raises(LogError, match="named twice"):
        scenario_with_log_input(sc, log, "tau_1,tau_1")
    inverse = tmp_path / "inv.toml"
    inverse.write_text(zero.read_text().replace("torque = [0.0, 0.0]", 'prescribed = { theta = ["0.1*t", "0"] }'))
    with pytest.raises(LogError, match=r"prescribes the joint motion \(\[input.prescribed\]"):
        scenario_with_log_input(Scenario.from_toml(inverse), log, "tau_1,tau_2")
    for cmd in (["compare", str(zero), str(log_path)], ["identify", str(zero), str(log_path), "--fit", "link2.EI"]):
        res = CliRunner().invoke(app, cmd + ["--input-from-log", "tau_1,tau_3"])
        assert res.exit_code == 2 and "--input-from-log 'tau_1,tau_3'" in res.output and "'tau_3'" in res.output
        assert len(res.output.strip().splitlines()) == 1


def test_column_warnings_name_unknown_columns_and_missing_sensors(tmp_path):
    path = _scenario(tmp_path)
    sc = Scenario.from_toml(path)
    t = np.arange(0.0, 1.5005, 1e-3)
    log = read_log(_write_log(tmp_path / "w.csv", t, {"tpi": np.zeros(t.size), "enc1": np.zeros(t.size),
                                                      "tau_1": np.zeros(t.size), "xyzzy": np.zeros(t.size)}))
    outputs = sc.output_map(sc.model()).names
    expected = [c for s in sc.sensors for c in s.columns]
    assert expected == ["strain_2_0", "enc1", "enc2", "tip"]
    w = column_warnings(log, expected, outputs, used_as_input=["tau_1"])
    assert w == ["log column 'tpi' matches no sensor or output of the model; did you mean 'tip'?",
                 "log column 'xyzzy' matches no sensor or output of the model",
                 f"sensor 'strain_2_0' of the scenario has no column in the log {log.path}",
                 f"sensor 'enc2' of the scenario has no column in the log {log.path}",
                 f"sensor 'tip' of the scenario has no column in the log {log.path}"]
    assert column_warnings(log, [], outputs + ["xyzzy", "tpi"]) == []  # tau_1 is an output: not warned about


def test_compare_and_identify_report_the_warnings(tmp_path):
    path = _scenario(tmp_path)
    res = Scenario.from_toml(path).run()
    log = _write_log(tmp_path / "typo.csv", res.t, {"tpi": res.outputs["tip"], "theta_2": res.outputs["theta_2"],
                                                    "tip": res.outputs["tip"]})
    data = json.loads(CliRunner().invoke(app, ["compare", str(path), str(log), "--json"]).output)
    assert list(data["sensors"]) == ["tip"]
    assert data["warnings"][0] == "log column 'tpi' matches no sensor or output of the model; did you mean 'tip'?"
    assert [w.split("'")[1] for w in data["warnings"][1:]] == ["strain_2_0", "enc1", "enc2"]
    table = CliRunner().invoke(app, ["compare", str(path), str(log)])
    lines = [ln for ln in table.output.splitlines() if ln.startswith("warning: ")]
    assert table.exit_code == 0 and lines[0] == "warning: " + data["warnings"][0] and len(lines) == 4
    fit = CliRunner().invoke(app, ["identify", str(path), str(log), "--fit", "link2.EI", "--json"])
    assert fit.exit_code == 0, fit.output
    out = json.loads(fit.stdout)
    assert out["warnings"][:4] == data["warnings"]  # the column warnings first, then the fit's own
    assert out["parameters"]["link2.EI"]["value"] == pytest.approx(26.055, rel=1e-6)  # its own run: the start


def test_a_time_column_in_ms_is_refused_before_any_run(tmp_path, monkeypatch):
    path = _scenario(tmp_path)  # dt_output = 0.001 s
    t = np.arange(0.0, 1.5005, 1e-3)
    log = _write_log(tmp_path / "ms.csv", 1000 * t, {"tip": np.zeros(t.size), "theta_2": np.zeros(t.size)})

    def no_run(self, *a, **k):
        raise AssertionError("a run started")

    monkeypatch.setattr(Scenario, "run", no_run)
    for cmd in (["compare", str(path), str(log)], ["identify", str(path), str(log), "--fit", "link2.EI"]):
        res = CliRunner().invoke(app, cmd)
        assert res.exit_code == 2, res.output
        assert " ".join(res.output.split()) == (
            f"error: {log}: the log's time step is 1 (s) against the model's output step 0.001 s: is its time "
            "column in ms? flexarm's logs are in seconds")
    short = read_log(_write_log(tmp_path / "us.csv", 1e-3 * t, {"tip": np.zeros(t.size)}))
    with pytest.raises(LogError, match=r"time step is 1e-06 \(s\) against the model's output step 0.001 s"):
        check_time_step(short, 1e-3)
    check_time_step(read_log(_write_log(tmp_path / "ok.csv", 0.999 * t, {"tip": np.zeros(t.size)})), 1e-6)
    check_time_step(short, None)  # no output step: nothing to compare with


def test_noise_names_must_be_sensors_the_fit_uses(tmp_path, monkeypatch):
    path = _scenario(tmp_path)
    t = np.arange(0.0, 1.5005, 1e-3)
    log = _write_log(tmp_path / "n.csv", t, {"tip": np.zeros(t.size), "theta_2": np.zeros(t.size),
                                             "tau_1": np.zeros(t.size), "tau_2": np.zeros(t.size)})
    monkeypatch.setattr(Scenario, "run", lambda self, *a, **k: (_ for _ in ()).throw(AssertionError("a run")))
    base = ["identify", str(path), str(log), "--fit", "link2.EI"]
    res = CliRunner().invoke(app, base + ["--noise", "tip=1e-5,enc1=1e-3"])
    assert res.exit_code == 2 and " ".join(res.output.split()) == (
        "error: --noise 'tip=1e-5,enc1=1e-3': 'enc1' is not a sensor the fit uses; expected one of tip, theta_2, "
        "tau_1, tau_2 (the log's sensors and outputs of the model)")
    res = CliRunner().invoke(app, base + ["--noise", "tau_1=1e-3", "--input-from-log", "tau_1,tau_2"])
    assert res.exit_code == 2 and "'tau_1' is not a sensor the fit uses; expected one of tip, theta_2 " in res.output


def test_out_never_overwrites_the_scenario_or_the_log(tmp_path, monkeypatch):
    path = _scenario(tmp_path)
    sc = Scenario.from_toml(path)
    truth = scenario_with(sc, parse_parameters(["link2.EI"], sc.arm), [27.0]).run()
    log = _write_log(tmp_path / "log.csv", truth.t, {"tip": truth.outputs["tip"]})
    (tmp_path / "link.toml").symlink_to(path)
    (tmp_path / "loglink.toml").symlink_to(log)
    text = path.read_text()
    run = Scenario.run
    monkeypatch.setattr(Scenario, "run", lambda self, *a, **k: (_ for _ in ()).throw(AssertionError("a run")))
    base = ["identify", str(path), str(log), "--fit", "link2.EI", "--out"]
    for out, what, target in ((path, "the scenario file", path), (tmp_path / "link.toml", "the scenario file", path),
                              (tmp_path / "sub" / ".." / "rig.toml", "the scenario file", path),
                              (tmp_path / "loglink.toml", "the log", log)):
        (tmp_path / "sub").mkdir(exist_ok=True)
        res = CliRunner().invoke(app, base + [str(out)])
        assert res.exit_code == 2, res.output
        assert " ".join(res.output.split()) == (f"error: --out {str(out)!r} would overwrite {what} {str(target)!r}; "
                                                "give another path (or --force)")
    assert path.read_text() == text and (tmp_path / "link.toml").is_symlink()
    monkeypatch.setattr(Scenario, "run", run)
    res = CliRunner().invoke(app, base + [str(path), "--force", "--json"])
    assert res.exit_code == 0, res.output
    fitted = Scenario.from_toml(path)
    assert fitted.arm.links[1].EI == pytest.approx(27.0, rel=1e-5) and "# fitted; 95 % interval" in path.read_text()
