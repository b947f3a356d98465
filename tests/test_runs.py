"""Runs that never lose work: interrupts, failures, output paths, and the matrix of scenario features."""

from __future__ import annotations

import json
import re
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from flexarm import AIM, TGM, Model
from flexarm.cli import app
from flexarm.scenario import Scenario, ScenarioError
from flexarm.inputs.torques import PrescribedMotion
from flexarm.simulation.inverse import inverse_dynamics
from flexarm.simulation.simulate import METHODS

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
runner = CliRunner()


def _long_scenario(tmp_path: Path, method: str = "auto") -> Path:
    """The seed arm driven by a torque that never stops (the pulse's arm comes to rest, and then a run of any
    length takes a few long steps), 10⁴ s long: it runs far longer than any test waits."""
    text = (EXAMPLES / "seed000_pulse.toml").read_text()
    text = text.replace("t_end = 10.0", "t_end = 1e4").replace('method = "auto"', f'method = "{method}"')
    text = text.replace("dt_output = 0.01", "dt_output = 0.1")
    text = text.replace('torque = ["0.412*step(5 - t)", "0.412*step(5 - t)"]', 'torque = ["0.2*sin(3*t)", "0.2*cos(5*t)"]')
    assert "t_end = 1e4" in text and "dt_output = 0.1" in text and "sin(3*t)" in text
    path = tmp_path / "long.toml"
    path.write_text(text)
    return path


def _start(args: list[str]) -> subprocess.Popen:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.Popen([sys.executable, "-m", "flexarm.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)


def _wait_running(proc: subprocess.Popen, timeout: float = 120.0) -> list[str]:
    """Read stderr until the first progress line says the integration has started."""
    lines = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            break
        lines.append(line)
        if "simulating" in line:
            return lines
    proc.kill()
    raise AssertionError(f"the run did not start: {''.join(lines)}")


@pytest.mark.parametrize("sig, method, code", [(signal.SIGINT, "auto", 130), (signal.SIGTERM, "RK45", 143)])
def test_a_signal_stops_a_run_and_keeps_its_results(tmp_path, sig, method, code):
    import xarray as xr

    scenario = _long_scenario(tmp_path, method)
    nc, csv = tmp_path / "r.nc", tmp_path / "r.csv"
    proc = _start(["simulate", str(scenario), "--out", str(nc), "--csv", str(csv), "--progress"])
    _wait_running(proc)
    time.sleep(1.0)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    assert "interrupted at t = " in err and "written to" in err and str(csv) in err
    with xr.open_dataset(nc, engine="scipy") as ds:
        assert ds.attrs["success"] == 0 and ds.attrs["message"].startswith("interrupted at t = ")
        t = ds["t"].values
        assert t.size > 2 and 0 < t[-1] < 1e4
        assert np.all(np.isfinite(ds["w_tip_2"].values))
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert data.shape[0] == t.size and np.allclose(data[:, 0], t, rtol=1e-11)
    record = json.loads((tmp_path / "r.csv.json").read_text())
    assert record["success"] is False and record["interrupted"] is True
    assert record["message"].startswith(f"interrupted at t = ") and signal.Signals(sig).name in record["message"]
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary debris


LIBRARY_SCRIPT = """
import sys
from flexarm import Scenario
from flexarm.simulation.monitor import Terminated
sc = Scenario.from_toml(sys.argv[1])
print("first run", flush=True)
if sys.argv[2] == "catch":
    try:
        sc.run(progress="lines")
    except Terminated as exc:
        print("partial result to", exc.result.t[-1], exc.result.message, flush=True)
        raise
else:
    sc.run(progress="lines")
print("second run", flush=True)
sc.run()
"""


@pytest.mark.parametrize("mode", ["plain", "catch"])
def test_the_library_hands_sigterm_back_to_the_script(tmp_path, mode):
    """A script's run stopped by SIGTERM does not carry on with its next run: the library raises Terminated
    (a SystemExit, status 143) once the partial result is built, and a script may catch it to keep that result."""
    scenario = _long_scenario(tmp_path)
    proc = subprocess.Popen([sys.executable, "-c", LIBRARY_SCRIPT, str(scenario), mode], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "MPLBACKEND": "Agg"}, cwd=ROOT)
    _wait_running(proc)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "first run" in out and "second run" not in out
    if mode == "catch":
        assert "partial result to" in out and "interrupted at t = " in out and "SIGTERM" in out


def test_progress_lines_when_not_a_terminal_and_quiet_silences_them(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text((EXAMPLES / "seed000_pulse_short.toml").read_text().replace("t_end = 1.5", "t_end = 0.2"))
    res = subprocess.run([sys.executable, "-m", "flexarm.cli", "simulate", str(path)], capture_output=True, text=True,
                         cwd=ROOT)
    assert res.returncode == 0 and "simulating" in res.stderr  # stderr is a pipe: lines, not a bar
    quiet = subprocess.run([sys.executable, "-m", "flexarm.cli", "simulate", str(path), "--quiet"],
                           capture_output=True, text=True, cwd=ROOT)
    assert quiet.returncode == 0 and "simulating" not in quiet.stderr


@pytest.mark.parametrize("option, value, message", [
    ("--out", "{tmp}/missing/r.nc", "--out '{tmp}/missing/r.nc': the directory '{tmp}/missing' does not exist"),
    ("--out", "{tmp}/r.txt", "--out '{tmp}/r.txt': the extension must be .nc"),
    ("--csv", "{tmp}/r.nc", "--csv '{tmp}/r.nc': the extension must be .csv"),
    ("--animate", "{tmp}/a.avi", "--animate '{tmp}/a.avi': the extension must be .gif or .mp4"),
    ("--plot", "{tmp}/file.txt", "--plot '{tmp}/file.txt': exists and is not a directory"),
    ("--out", "{tmp}/dir.nc", "--out '{tmp}/dir.nc': exists and is a directory; give a file's name"),
    ("--csv", "{tmp}/ro/r.csv", "--csv '{tmp}/ro/r.csv': the directory '{tmp}/ro' is not writable"),
])
def test_bad_output_paths_fail_at_once_naming_the_path(tmp_path, option, value, message):
    (tmp_path / "file.txt").write_text("x")
    (tmp_path / "dir.nc").mkdir()
    (tmp_path / "ro").mkdir()
    os.chmod(tmp_path / "ro", 0o500)
    if os.access(tmp_path / "ro", os.W_OK) and "ro/" in value:
        pytest.skip("running as a user who may write anywhere")
    start = time.perf_counter()
    res = runner.invoke(app, ["simulate", str(_long_scenario(tmp_path)), option, value.format(tmp=tmp_path)])
    elapsed = time.perf_counter() - start
    assert res.exit_code == 2
    assert res.output.strip() == "error: " + message.format(tmp=tmp_path)
    assert elapsed < 1.0  # before the 10⁴ s run
    os.chmod(tmp_path / "ro", 0o700)


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="a directory that takes no files: Linux's /proc")
def test_an_output_directory_that_takes_no_files_is_refused_before_the_run_even_for_root(tmp_path):
    start = time.perf_counter()
    res = runner.invoke(app, ["simulate", str(_long_scenario(tmp_path)), "--out", "/proc/r.nc"])
    elapsed = time.perf_counter() - start
    assert res.exit_code == 2
    # the permission bits refuse a user; root passes them, and the file it cannot make there is what refuses it
    assert res.output.strip() in ("error: --out '/proc/r.nc': the directory '/proc' is not writable",
                                  "error: --out '/proc/r.nc': no file can be written in '/proc' "
                                  "(No such file or directory)")
    assert elapsed < 1.0  # before the 10⁴ s run
    assert not [p for p in Path("/proc").iterdir() if p.name.startswith(".flexarm-check-")]


def test_a_failure_at_the_start_writes_nothing_and_shows_the_value(tmp_path):
    text = (EXAMPLES / "seed000_pulse_short.toml").read_text()
    text = text.replace('torque = ["0.412*step(0.5 - t)", "0.412*step(0.5 - t)"]', 'torque = ["1/t", "0"]')
    (tmp_path / "bad.toml").write_text(text)
    res = runner.invoke(app, ["simulate", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "r.nc"),
                              "--csv", str(tmp_path / "r.csv"), "-q"])
    assert res.exit_code == 1
    assert "the torque law returned [inf, 0.0] at t = 0 s" in res.output
    assert "nothing written" in res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_a_failed_run_is_marked_failed_in_every_format(tmp_path):
    import xarray as xr

    text = (EXAMPLES / "seed000_pulse_short.toml").read_text()
    text = text.replace('torque = ["0.412*step(0.5 - t)", "0.412*step(0.5 - t)"]',
                        'torque = ["0.412", "0.412/(0.2 - t)"]')
    (tmp_path / "bad.toml").write_text(text)
    res = runner.invoke(app, ["simulate", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "r.nc"),
                              "--csv", str(tmp_path / "r.csv"), "-q"])
    assert res.exit_code == 1 and "simulation failed" in res.output
    record = json.loads((tmp_path / "r.csv.json").read_text())
    assert record["success"] is False and record["status"] == -1
    assert 0.1 < record["t_reached"] < 0.2 + 1e-9
    with xr.open_dataset(tmp_path / "r.nc", engine="scipy") as ds:
        assert ds.attrs["success"] == 0 and ds.attrs["message"] == record["message"]
        assert ds["t"].values[-1] == pytest.approx(record["t_reached"])


def test_help_and_messages_keep_their_brackets():
    res = runner.invoke(app, ["modes", "--help"])
    assert "TOML file with an [arm] table" in res.output
    version = runner.invoke(app, ["--version"])
    from flexarm import __version__

    assert version.exit_code == 0 and version.output.strip() == f"flexarm {__version__}"


def test_animate_refuses_mp4_without_ffmpeg(tmp_path, monkeypatch):
    from matplotlib import animation

    monkeypatch.setattr(animation.writers, "is_available", lambda name: False)
    res = runner.invoke(app, ["simulate", str(_long_scenario(tmp_path)), "--animate", str(tmp_path / "a.mp4")])
    assert res.exit_code == 2 and "writing MP4 needs ffmpeg" in res.output


# =========================================================================== the feature matrix

ARM = {
    "geometric_stiffening": True, "tip_slope_coupling": True,
    "links": [
        {"type": "rigid", "length": 0.33, "inertia": 0.0812, "joint_damping": 0.2, "tip_mass": 0.721},
        {"type": "flexible", "length": 0.3, "mass_per_length": 0.4865, "EI": 26.055, "modes": 3,
         "hub_inertia": 0.138, "tip_mass": 0.5, "kelvin_voigt": 2e-4},
    ],
}
INPUTS = {
    "constant": {"torque": [0.2, 0.1]},
    "expression": {"torque": ["0.4*step(0.01 - t)", "0.1*sin(200*t)"]},
    "table": {"table": "torques.csv"},
    "pd": {"pd": {"target": ["0.1", "0.2*t"], "kp": 20.0, "kd": 1.0, "feedforward": ["0", "0.01"]}},
    "prescribed": {"prescribed": {"theta": ["0.5*t^2", "sin(20*t)"]}},
}
REDUCTIONS = {
    "full": {},
    "tgm": {"method": "tgm", "keep": 2},
    "aim-steady": {"method": "aim", "keep": 1, "variant": "steady"},
    "aim-postprocessed": {"method": "aim", "keep": 1, "variant": "postprocessed"},
    "aim-euler": {"method": "aim", "keep": 1, "variant": "euler"},
}
COMPILED = ("RK45-compiled", "DOP853-compiled", "Rodas4")


def _refusal(inp: str, red: str, method: str) -> str | None:
    """The one-line refusal a combination gets, or None when it must run."""
    if inp == "prescribed" and method in COMPILED:
        return "is not allowed with [input.prescribed]"
    if red in ("aim-steady", "aim-euler") and method == "Rodas4":
        return "is not allowed with [reduction] method = 'aim'"
    return None


@pytest.mark.parametrize("method", ["auto", "RK45-compiled", "DOP853-compiled", "Rodas4", "RK45", "Radau"])
@pytest.mark.parametrize("red", list(REDUCTIONS))
@pytest.mark.parametrize("inp", list(INPUTS))
def test_every_feature_combination_runs_or_is_refused_in_one_line(tmp_path, inp, red, method):
    (tmp_path / "torques.csv").write_text("t,tau_1,tau_2\n0,0.2,0.1\n0.01,0.0,0.1\n0.02,0.1,-0.1\n")
    data = {"arm": ARM, "input": INPUTS[inp], "reduction": REDUCTIONS[red],
            "simulation": {"t_end": 0.02, "dt_output": 0.005, "method": method, "rtol": 1e-7, "atol": 1e-10},
            "sensors": [{"name": "sg", "type": "strain", "link": 2, "x": 0.05, "y": 0.0075},
                        {"name": "enc1", "type": "encoder", "joint": 1, "counts_per_rev": 10000}]}
    refusal = _refusal(inp, red, method)
    if refusal:
        with pytest.raises(ScenarioError, match=re.escape(refusal)) as info:
            Scenario.from_dict(data, base_dir=tmp_path)
        assert "\n" not in str(info.value)
        return
    res = Scenario.from_dict(data, base_dir=tmp_path).run()
    assert res.success, res.message
    np.testing.assert_allclose(res.t, [0.0, 0.005, 0.01, 0.015, 0.02], atol=1e-15)
    assert res.sensor_labels == ["sg", "enc1"] and np.all(np.isfinite(res.outputs["sg"]))
    assert np.all(np.isfinite(res.tau)) and res.q.shape == (5, 5)
    if inp == "prescribed":  # the motion is followed exactly, whatever the model
        np.testing.assert_allclose(res.theta[0], 0.5 * res.t**2, atol=1e-12)
        np.testing.assert_allclose(res.theta[1], np.sin(20 * res.t), atol=1e-12)
    assert "theta_ref_1" in res.outputs if inp == "pd" else "theta_ref_1" not in res.outputs


def test_the_matrix_covers_every_method():
    assert set(METHODS) >= {"auto", "RK45-compiled", "DOP853-compiled", "Rodas4", "RK45", "Radau"}


# =========================================================================== inverse dynamics on every model


def _inverse_setup():
    sc = Scenario.from_toml(EXAMPLES / "seed002_inverse.toml")
    return sc, Model(sc.arm.with_modes(3)), PrescribedMotion(["0.3*sin(2*pi*t)", "0.5*sin(4*pi*t)"])


def test_inverse_torques_equal_the_joint_rows_of_the_equations():
    """τ from Newton on the forward dynamics equals M_θθ θ̈ + M_θe ë + h_θ with ë from the elastic rows."""
    _, model, motion = _inverse_setup()
    t = np.linspace(0, 0.3, 7)
    res = inverse_dynamics(model, (0.0, 0.3), motion, t_eval=t, rtol=1e-9, atol=1e-12)
    assert res.success
    nj = model.n_joints
    for k in range(t.size):
        M, h = model.forces(res.q[k], res.qd[k])
        thdd = motion.alpha(t[k])
        edd = np.linalg.solve(M[nj:, nj:], -M[nj:, :nj] @ thdd - h[nj:])
        tau = M[:nj, :nj] @ thdd + M[:nj, nj:] @ edd + h[:nj]
        np.testing.assert_allclose(res.tau[:, k], tau, rtol=1e-10, atol=1e-12)


def test_inverse_dynamics_with_aim_slaves_the_fast_modes_and_approaches_the_full_torques():
    _, model, motion = _inverse_setup()
    t = np.linspace(0, 0.5, 11)
    kw = dict(t_eval=t, rtol=1e-9, atol=1e-12)
    full = inverse_dynamics(model, (0.0, 0.5), motion, **kw)
    tgm = inverse_dynamics(TGM(1).reduce(model), (0.0, 0.5), motion, **kw)
    aim = inverse_dynamics(AIM(1).reduce(model), (0.0, 0.5), motion, **kw)
    assert full.success and tgm.success and aim.success
    for j in full.flexible_links:  # the slaved mode's quasi-static share of the deflection is recovered
        ref = full.tip_deflection(j)
        err_tgm = np.max(np.abs(tgm.tip_deflection(j) - ref)) / np.ptp(ref)
        err_aim = np.max(np.abs(aim.tip_deflection(j) - ref)) / np.ptp(ref)
        assert err_aim < err_tgm / 9 if j == 1 else err_aim < err_tgm
    # the torques are set by the retained dynamics: both reduced models are within 0.2 % of the full ones
    scale = np.ptp(full.tau, axis=1)
    for r in (tgm, aim):
        assert np.all(np.max(np.abs(r.tau - full.tau), axis=1) < 2e-3 * scale)
    assert np.any(aim.q[:, 4] != 0) and np.all(tgm.q[:, 4] == 0)  # the slaved mode is reconstructed
    np.testing.assert_allclose(aim.theta[1], 0.5 * np.sin(4 * np.pi * t), atol=1e-12)


@pytest.mark.parametrize("change, message", [
    ({"reduction": {"method": "aim"}}, "[reduction]: reduction.keep is required for method = 'aim'"),
    ({"reduction": {"method": "tgm", "keep": 4}}, "[reduction]: keep = 4 is not allowed for link 2; expected 1..3"),
    ({"reduction": {"method": "aim", "keep": [1, 1]}}, "keep = (1, 1) is not allowed; expected one number (link 2 is the only flexible link)"),
    ({"initial": {"modal": {"2": [0, 0, 0, 1e-4]}}}, "initial.modal.2 = [0, 0, 0, 0.0001] is not allowed; "
                                                     "expected at most 3 numbers"),
])
def test_settings_checked_against_the_arm_when_the_scenario_is_read(change, message):
    data = {"arm": ARM, "input": INPUTS["constant"], "simulation": {"t_end": 0.02}, **change}
    with pytest.raises(ScenarioError) as info:
        Scenario.from_dict(data)
    assert message in str(info.value)


def test_an_output_that_cannot_be_written_leaves_the_others_written(tmp_path, monkeypatch):
    import flexarm.io

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(flexarm.io, "write_netcdf", full_disk)
    scenario = tmp_path / "short.toml"
    scenario.write_text((EXAMPLES / "seed000_pulse_short.toml").read_text())
    res = runner.invoke(app, ["simulate", str(scenario), "--out", str(tmp_path / "r.nc"), "--csv",
                              str(tmp_path / "r.csv"), "-q"])
    assert res.exit_code == 1
    assert f"error: not written: --out '{tmp_path / 'r.nc'}': No space left on device" in res.stderr
    assert (tmp_path / "r.csv").exists() and f"wrote {tmp_path / 'r.csv'}" in " ".join(res.stdout.split())


JUMPS = "no finite torque makes θ or ω jump"
UNBOUNDED = "needs a finite angle, rate and acceleration"


@pytest.mark.parametrize("theta, message, reason", [
    (["0", "step(t - 0.2)"], "joint 2's angle jumps by 1 rad at t = 0.2 s ('step(t - 0.2)')", JUMPS),
    (["abs(t - 0.3)", "0"], "joint 1's rate jumps by 2 rad/s at t = 0.3 s", JUMPS),
    # a kink no switch function shows, off the check's grid (the zero of sqrt's argument at 0.30001): had run,
    # its energy balance off by 9 %
    (["0", "0.2*sqrt((t - 0.30001)^2)"], "joint 2's rate jumps by 0.4 rad/s at t = 0.30001 s", JUMPS),
    (["1e-3/(t - 0.30001)", "0"], "joint 1's angle is unbounded at t = 0.30001 s", JUMPS),  # a pole (had passed)
    # no finite acceleration (an infinite torque at one output row had cut the result there, with "the state
    # became non-finite")
    (["abs(t - 0.3)^1.5", "0"], "joint 1's acceleration is nan rad/s² at t = 0.3 s", UNBOUNDED),
    (["0", "sqrt(t)"], "joint 2's rate is inf rad/s at t = 0 s", UNBOUNDED),
])
def test_a_prescribed_motion_that_jumps_or_is_unbounded_is_refused_before_the_run(theta, message, reason):
    from flexarm.simulation.inverse import _check_continuous
    from flexarm.simulation.simulate import SimulationError

    model = Scenario.from_toml(EXAMPLES / "seed002_inverse.toml").model()
    with pytest.raises(SimulationError) as info:
        inverse_dynamics(model, (0.0, 0.5), PrescribedMotion(theta))
    assert message in str(info.value) and reason in str(info.value)
    # continuous in angle and rate, its acceleration jumping at 0.2 s: accepted
    _check_continuous(PrescribedMotion(["0", "step(t - 0.2)*(t - 0.2)^2"]), 0.0, 0.5)


def test_a_table_that_ends_moving_inside_the_run_is_refused_and_one_that_ends_at_rest_runs():
    """A table is held at rest outside its times: ending it at 1 rad/s inside the run had removed 0.27 J of
    kinetic energy with no work done."""
    from flexarm.simulation.simulate import SimulationError

    model = Scenario.from_toml(EXAMPLES / "seed002_inverse.toml").model()
    tt = np.linspace(0.0, 0.5, 51)
    ramp = PrescribedMotion(table_t=tt, table_theta=np.column_stack([tt, 0 * tt]))
    with pytest.raises(SimulationError, match=r"the table ends at t = 0.5 s with joint 1 moving at 1 rad/s, and is "
                                              r"held at rest after it"):
        inverse_dynamics(model, (0.0, 1.0), ramp)
    with pytest.raises(SimulationError, match=r"the table starts at t = 0.5 s"):
        inverse_dynamics(model, (0.0, 1.0), PrescribedMotion(table_t=tt + 0.5, table_theta=np.column_stack([tt, 0 * tt])))
    s = tt / 0.5
    rest = PrescribedMotion(table_t=tt, table_theta=np.column_stack([0.3 * (10 * s**3 - 15 * s**4 + 6 * s**5), 0 * tt]))
    res = inverse_dynamics(model, (0.0, 1.0), rest, t_eval=np.linspace(0.0, 1.0, 101))
    assert res.success
    balance = res.outputs["energy_total"] - res.outputs["energy_total"][0] - res.outputs["work_in"] + res.outputs["dissipated"]
    # (measured 2.0e-6: the spline of the table's 51 points ends at 4e-5 rad/s, not exactly at rest)
    assert np.max(np.abs(balance)) < 1e-5 * np.max(res.outputs["energy_kinetic"])
    assert inverse_dynamics(model, (0.0, 0.5), ramp, t_eval=[0.0, 0.25, 0.5]).success  # the table over the whole run


def test_the_deflection_limit_is_tested_between_sparse_output_rows(tmp_path):
    """A peak of |w|/L between output rows counts: the compiled loop tests the tips at every accepted step (with
    rows every 0.25 s a 6 % peak of a spun beam had read 6e-6, without a warning)."""
    text = (EXAMPLES / "spinning_beam.toml").read_text()
    text = text.replace("[[arm.links]]", "[[arm.links]]\ndamping_ratio = 0.3", 1)
    text = re.sub(r'torque = \[.*\]', 'torque = ["4.0*sin(pi*t/0.05)*step(0.05 - t)"]', text)
    ratios = {}
    for dt in (0.0005, 0.25):
        path = tmp_path / f"spin_{dt}.toml"
        path.write_text(re.sub(r"dt_output = .*", f"dt_output = {dt}", re.sub(r"t_end = .*", "t_end = 1.0", text)))
        with pytest.warns(RuntimeWarning, match="small-deflection limit") as caught:
            res = Scenario.from_toml(path).run(energies=False)
        ratios[dt] = (res.max_deflection_ratio, float(np.max(np.abs(res.tip_deflection(1)))) / 0.5, str(caught[0].message))
        assert caught[0].filename == __file__  # (Scenario.run's caller: the warning points outside flexarm)
    dense, sparse = ratios[0.0005], ratios[0.25]
    assert dense[1] > 0.05 and sparse[1] < 1e-4  # the rows: 5.9 % densely, nothing at 0.25 s
    assert sparse[0] == pytest.approx(dense[1], rel=2e-3)  # the steps' peak is the dense rows' (0.5 ms apart)
    assert "reached between output rows" in sparse[2] and "between output rows" not in dense[2]


@pytest.mark.parametrize("method, limit", [("auto", 1e-3), ("RK45", 0.05)])  # (the full runs: 0.15 s, 2–5 s)
def test_a_time_limit_stops_a_run_with_what_it_computed(method, limit):
    """time_limit (s of wall time): past it the run stops at the step in progress, failed, keeping its rows."""
    from flexarm.simulation.simulate import SimulationError, simulate

    sc = Scenario.from_toml(EXAMPLES / "seed000_pulse.toml")
    model = sc.model()
    t = np.linspace(0.0, 10.0, 1001)
    res = simulate(model, (0.0, 10.0), [0.412, 0.412], method=method, t_eval=t, time_limit=limit)
    assert not res.success and f"its time limit of {limit:g} s of wall time ran out" in res.message
    assert 0.0 < res.t[-1] < 10.0 and np.array_equal(res.t, t[: res.t.size])
    full = simulate(model, (0.0, 10.0), [0.412, 0.412], method=method, t_eval=t)
    assert full.success and np.allclose(res.y, full.y[:, : res.t.size], rtol=0, atol=1e-6)
    with pytest.raises(SimulationError, match=r"time_limit = 0 is not allowed; expected seconds of wall time > 0"):
        simulate(model, (0.0, 1.0), [0.0, 0.0], time_limit=0)
    # inverse dynamics alike: failed, with no signal recorded
    inv = Scenario.from_toml(EXAMPLES / "seed002_inverse.toml")
    got = inverse_dynamics(inv.model(), (0.0, 2.0), inv.torque_law(), time_limit=0.02)
    assert not got.success and "its time limit of 0.02 s" in got.message and "stop_signal" not in got.attrs


def test_nested_stop_requests_keep_a_signal_that_falls_between_or_after_runs():
    """A run's monitor inside a command's StopSignals: a signal caught before the run starts stops it at once, and
    one the run catches is the command's too after it (through the real handler, in this process)."""
    from flexarm.simulation.monitor import StopSignals

    with StopSignals() as outer:
        os.kill(os.getpid(), signal.SIGINT)  # between two runs: the outer handler sets the request, no exception
        with StopSignals() as inner:
            assert inner.stopped and inner.stop_signal == "SIGINT"
    assert outer.stop_signal == "SIGINT"
    with StopSignals() as outer:
        with StopSignals() as inner:
            assert not inner.stopped
            os.kill(os.getpid(), signal.SIGTERM)
            assert inner.stop_signal == "SIGTERM"
        assert outer.stop_signal == "SIGTERM"
        with pytest.raises(SystemExit) as info:  # a second SIGTERM (a supervisor insisting): exit now, 143
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.01)
        assert info.value.code == 143
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the handlers are given back


def test_a_signal_in_a_runs_last_stretch_is_not_lost(tmp_path, monkeypatch):
    """The signal lands while the last chunk of steps runs, so the run reaches its end: the result is complete,
    and the signal still goes on to the caller (Interrupted by default; attrs['stop_signal'] with "return"), and
    `flexarm simulate` writes the results, then exits 130 saying so."""
    from flexarm.simulation.monitor import Interrupted, RunMonitor

    update = RunMonitor.update

    def at_the_end(self, t):
        if t >= self.t1:
            self.stop_signal = "SIGINT"  # what the handler does for a Ctrl-C during the last chunk
        update(self, t)

    monkeypatch.setattr(RunMonitor, "update", at_the_end)
    path = tmp_path / "s.toml"
    path.write_text((EXAMPLES / "seed000_pulse_short.toml").read_text().replace("t_end = 1.5", "t_end = 0.2"))
    sc = Scenario.from_toml(path)
    with pytest.raises(Interrupted) as info:
        sc.run()
    assert info.value.result.success and info.value.result.t[-1] == 0.2
    res = sc.run(on_signal="return")
    assert res.success and res.attrs["stop_signal"] == "SIGINT" and res.t[-1] == 0.2
    out = runner.invoke(app, ["simulate", str(path), "-q", "--csv", str(tmp_path / "r.csv")])
    assert out.exit_code == 130, out.output
    assert f"stopped (SIGINT) after the run had reached its end; its results are written to {tmp_path / 'r.csv'}" in out.output
    assert (tmp_path / "r.csv").exists()


def test_a_signal_while_the_results_are_written_stops_the_command_after_them(tmp_path, monkeypatch):
    """Ctrl-C after the run, while its files are written: they are all written, then the command exits 130
    (before, the KeyboardInterrupt lost the whole run: 'nothing written')."""
    import flexarm.io as io

    write = io.write_netcdf

    def interrupted(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)  # through the command's handler
        return write(*args, **kwargs)

    monkeypatch.setattr(io, "write_netcdf", interrupted)
    path = tmp_path / "s.toml"
    path.write_text((EXAMPLES / "seed000_pulse_short.toml").read_text().replace("t_end = 1.5", "t_end = 0.2"))
    out = runner.invoke(app, ["simulate", str(path), "-q", "--out", str(tmp_path / "r.nc"), "--csv",
                              str(tmp_path / "r.csv")])
    assert out.exit_code == 130, out.output
    assert (tmp_path / "r.nc").exists() and (tmp_path / "r.csv").exists()
    assert "stopped (SIGINT) after the run had reached its end; its results are written to" in out.output
    import xarray as xr

    with xr.open_dataset(tmp_path / "r.nc") as ds:
        assert ds.attrs["success"] == 1 and float(ds["t"][-1]) == 0.2
