"""Tests of the command line (flexarm.cli), the plots, the animation and the main job's helpers."""

from __future__ import annotations

import csv
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from flexarm.cli import app, parse_theta

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SEED000 = EXAMPLES / "seed000_rigid_flexible.toml"
SEED002 = EXAMPLES / "seed002_two_flexible.toml"
FORWARD = EXAMPLES / "seed002_forward.toml"
PNG = b"\x89PNG\r\n\x1a\n"
COLUMNS = ["t", "theta_1", "theta_2", "omega_1", "omega_2", "tau_1", "tau_2", "w_tip_1", "w_tip_2",
           "e_1_1", "e_1_2", "e_2_1", "e_2_2", "x_tip_1", "x_tip_2", "y_tip_1", "y_tip_2", "M_root_1", "M_root_2",
           "energy_kinetic", "energy_elastic", "energy_gravity", "energy_total", "work_in", "dissipated"]

runner = CliRunner()


def invoke(*args: str):
    return runner.invoke(app, [str(a) for a in args])


def assert_user_error(res, *fragments: str) -> str:
    """Exit status 2, exactly one line ``error: ...`` on stderr, no traceback anywhere."""
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("error: ")
    assert "Traceback" not in res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)
    for frag in fragments:
        assert frag in lines[0], lines[0]
    return lines[0]


def short_scenario(tmp_path: Path, t_end: float = 0.2, torque: str | None = None) -> Path:
    text = FORWARD.read_text()
    text, n = re.subn(r"(?m)^t_end = .*$", f"t_end = {t_end}", text)
    assert n == 1
    if torque is not None:
        text = re.sub(r"(?m)^torque = .*$", f"torque = {torque}", text)
    path = tmp_path / "forward.toml"
    path.write_text(text)
    return path


# =========================================================================== modes


def test_modes_json_seed000_four_modes():
    res = invoke("modes", SEED000, "--modes", "4", "--json")
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert list(data) == ["links"]
    assert len(data["links"]) == 1
    link = data["links"][0]
    assert list(link) == ["index", "lambda", "omega", "frequency_hz"]
    assert link["index"] == 2
    lam, omega, f = (np.array(link[k]) for k in ("lambda", "omega", "frequency_hz"))
    assert lam.size == omega.size == f.size == 4
    assert np.all(np.diff(lam) > 0)
    np.testing.assert_allclose(f, omega / (2 * np.pi), rtol=1e-14)
    np.testing.assert_allclose(omega, lam**2 * np.sqrt(26.055 / (0.4865 * 0.30**4)), rtol=1e-13)
    a = 0.5 / (0.4865 * 0.30)  # clamped-mass: M = payload 0.5 kg, no tip inertia
    c, s, ch, sh = np.cos(lam), np.sin(lam), np.cosh(lam), np.sinh(lam)
    residual = 1 + c * ch + a * lam * (c * sh - s * ch)
    assert np.all(np.abs(residual) / ch < 1e-9), residual / ch


def test_modes_table_shows_frequencies_and_tip_load():
    res = invoke("modes", SEED000)
    assert res.exit_code == 0, res.output
    out = res.stdout
    assert "link 2 (clamped-mass)" in out
    assert "11.7134" in out  # f1 (Hz) of the seed-000 flexible link with its 0.5 kg payload
    assert re.search(r"tip load: M = 0\.5 kg, S = 0 kg m, J = 0 kg m", out)


def test_modes_theta_changes_configuration_dependent_link():
    flat = json.loads(invoke("modes", SEED002, "--json").stdout)
    folded = json.loads(invoke("modes", SEED002, "--theta", "0,pi", "--json").stdout)
    same = json.loads(invoke("modes", SEED002, "--theta", "0.3, 0", "--json").stdout)
    assert [x["index"] for x in flat["links"]] == [1, 2]
    f0, f1 = flat["links"][0]["frequency_hz"], folded["links"][0]["frequency_hz"]
    assert not np.allclose(f0, f1)  # link 1 is "clamped-body": depends on θ2
    assert flat["links"][1] == folded["links"][1]  # link 2 is "clamped-mass"
    assert same == flat  # θ1 does not enter any tip load


def test_modes_plot_writes_png(tmp_path):
    res = invoke("modes", SEED002, "--plot", tmp_path / "plots")
    assert res.exit_code == 0, res.output
    for j in (1, 2):
        path = tmp_path / "plots" / f"modes_link{j}.png"
        assert path.read_bytes()[:8] == PNG
        assert f"wrote {path}" in res.stdout  # (each file named, as the other commands name theirs)
    assert not list((tmp_path / "plots").glob(".*tmp"))  # atomic writes leave no temporaries


def test_modes_payload_json_and_plot(tmp_path):
    res = invoke("modes", "--payload", "0:0.5:3", SEED002, "--json", "--plot", tmp_path)
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert data["payloads"] == [0.0, 0.25, 0.5]
    link1, link2 = data["links"]
    assert link1["index"] == 1 and link1["configuration_dependent"] is True
    assert link2["index"] == 2 and link2["f_min_hz"] == link2["f_max_hz"]
    lo, hi = np.array(link1["f_min_hz"]), np.array(link1["f_max_hz"])
    assert lo.shape == (3, 2) and np.all(lo < hi)
    assert (tmp_path / "payload.png").read_bytes()[:8] == PNG


def test_modes_payload_table():
    res = invoke("modes", "--payload", "0:1:3", SEED000)
    assert res.exit_code == 0, res.output
    assert "payload" in res.stdout and "link 2 mode 1" in res.stdout
    assert "11.71" in res.stdout  # 0.5 kg: the Table-1 payload


# =========================================================================== errors


def test_error_missing_file(tmp_path):
    assert_user_error(invoke("modes", tmp_path / "nope.toml"), "nope.toml", "no such file")
    assert_user_error(invoke("simulate", tmp_path / "nope.toml"), "no such file")


def test_error_bad_toml_has_line_number(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[arm]\ngravity = 0.0\nlinks = [ {type = "rigid", length = } ]\n')
    line = assert_user_error(invoke("modes", bad), "invalid TOML")
    assert f"{bad}:3:" in line
    bad.write_text('[arm]\n[[arm.links]]\ntype = "flexible"\nlength = 0.3\nmass_per_length = 1\nEI = -3\nmodes = 2\n')
    line = assert_user_error(invoke("modes", bad), "'EI'")
    assert f"{bad}:6:" in line
    assert_user_error(invoke("simulate", bad), f"{bad}:6:")


def test_error_bad_theta():
    assert_user_error(invoke("modes", SEED002, "--theta", "0"), "--theta", "expected 2")
    assert_user_error(invoke("modes", SEED002, "--theta", "0,1,2"), "--theta")
    assert_user_error(invoke("modes", SEED002, "--theta", "0,foo"), "--theta")
    assert_user_error(invoke("modes", SEED002, "--theta", "0,t"), "--theta")
    # linearize's --omega is named as itself, with its unit
    assert_user_error(invoke("linearize", SEED002, "--omega", "30"), "--omega '30'", "2 comma-separated joint rates (rad/s)")


def test_modes_plot_folder_is_checked_like_simulates(tmp_path):
    assert_user_error(invoke("modes", SEED002, "--plot", tmp_path / "no" / "x"), "--plot",
                      f"the directory '{tmp_path / 'no'}' does not exist")
    assert not (tmp_path / "no").exists()


def test_error_bad_payload_spec():
    for spec in ("0:1", "1:0:5", "0:1:1", "-1:1:3", "0:x:3"):
        assert_user_error(invoke("modes", "--payload", spec, SEED002), "--payload", spec)
    assert_user_error(invoke("modes", "--payload", "0:1:3", "--theta", "0,0", SEED002), "--theta")


def test_error_bad_modes():
    assert_user_error(invoke("modes", SEED002, "--modes", "0"), "modes")
    assert_user_error(invoke("modes", SEED002, "--modes", "41"), "modes")


def test_error_bad_scenario_value(tmp_path):
    path = short_scenario(tmp_path)
    path.write_text(path.read_text().replace('method = "auto"', 'method = "Euler"'))
    assert_user_error(invoke("simulate", path, "-q"), "simulation.method", "Euler")
    path.write_text(short_scenario(tmp_path).read_text().replace("torque = [0.011, 0.007]", 'torque = ["0.1*", 0]'))
    assert_user_error(invoke("simulate", path, "-q"), str(path))
    assert_user_error(invoke("simulate", short_scenario(tmp_path), "-q", "--frames", "0"), "--frames")
    assert_user_error(invoke("simulate", short_scenario(tmp_path), "-q", "--frames", "5"),
                      "--frames 5: it sets the frames of --animate, which is not given")
    assert_user_error(invoke("simulate", short_scenario(tmp_path), "-q", "--frames", "0", "--animate",
                             tmp_path / "a.gif"), "--frames 0 is not allowed; expected an integer from 1 to 100")


# =========================================================================== simulate


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sim")
    scenario = short_scenario(tmp)
    res = invoke("simulate", scenario, "--out", tmp / "r.nc", "--csv", tmp / "r.csv", "--plot", tmp / "plots",
                 "--animate", tmp / "arm.gif", "--frames", "5", "--quiet")
    return tmp, res


def test_simulate_exit_and_summary(simulated):
    _, res = simulated
    assert res.exit_code == 0, res.output
    out = res.stdout
    assert "seed002_forward" in out and "DOP853" in out
    assert "peak |w_tip| (mm)" in out and "peak |τ| (N m)" in out
    # the summary's largest deflection is the run record's (output rows and integration steps), the links' at the rows
    tmp, _ = simulated
    record = json.loads((tmp / "r.csv.json").read_text())
    shown = float(re.search(r"max \|w\|/L\s+(\S+) \(output rows and integration steps\)", out).group(1))
    assert shown == pytest.approx(record["max_deflection_ratio"], rel=5e-4) and "max |w|/L at the rows" in out


def test_simulate_csv_columns(simulated):
    tmp, _ = simulated
    with open(tmp / "r.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == COLUMNS
    data = np.array(rows[1:], dtype=float)
    assert data.shape == (201, len(COLUMNS))
    np.testing.assert_allclose(data[[0, -1], 0], [0.0, 0.2])
    np.testing.assert_allclose(data[:, COLUMNS.index("tau_1")], 0.011)
    assert np.max(np.abs(data[:, COLUMNS.index("w_tip_2")])) > 0


def test_simulate_netcdf_matches_csv(simulated):
    import xarray as xr

    tmp, _ = simulated
    data = np.genfromtxt(tmp / "r.csv", delimiter=",", names=True)
    with xr.open_dataset(tmp / "r.nc") as ds:
        assert set(COLUMNS[1:]) <= set(ds.data_vars)
        assert "t" in ds.coords
        np.testing.assert_allclose(ds["t"].values, data["t"], rtol=1e-10, atol=1e-14)
        for name in COLUMNS[1:]:
            np.testing.assert_allclose(ds[name].values, data[name], rtol=1e-9, atol=1e-15)
        assert ds.attrs["scenario"] == "seed002_forward"


def test_simulate_plots_and_animation(simulated):
    tmp, _ = simulated
    for name in ("joints", "tip_deflection", "torques", "snapshots"):
        assert (tmp / "plots" / f"{name}.png").read_bytes()[:8] == PNG
    from PIL import Image

    gif = tmp / "arm.gif"
    assert gif.read_bytes()[:4] == b"GIF8"
    with Image.open(gif) as im:
        assert im.n_frames == 5


def test_simulate_failure_writes_files_and_exits_1(tmp_path):
    scenario = short_scenario(tmp_path, t_end=0.2, torque="[50, 50]")
    res = invoke("simulate", scenario, "--csv", tmp_path / "r.csv", "-q")
    assert res.exit_code == 1, res.output
    assert "diverged" in res.stderr
    assert "Traceback" not in res.output
    rows = list(csv.reader(open(tmp_path / "r.csv")))
    assert rows[0] == COLUMNS and 2 < len(rows) < 202  # stopped early, what was computed is kept


# =========================================================================== helpers


def test_arm_points_match_model_kinematics():
    from flexarm.equations.model import Model
    from flexarm.plots import arm_points
    from flexarm.scenario import Scenario

    model = Model(Scenario.from_toml(FORWARD).arm)
    rng = np.random.default_rng(1)
    q = np.concatenate([rng.uniform(-2, 2, model.n_joints), 0.02 * rng.normal(size=model.n_q - model.n_joints)])
    pts = arm_points(model, q, magnify=1.0, n=25)
    assert [p[0].size for p in pts] == [25, 25]
    np.testing.assert_allclose([pts[-1][0][-1], pts[-1][1][-1]], model.tip_position(q), atol=1e-13)
    np.testing.assert_allclose([pts[0][0][0], pts[0][1][0]], [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose([pts[1][0][0], pts[1][1][0]], [pts[0][0][-1], pts[0][1][-1]], atol=1e-12)  # links join
    rigid = arm_points(model, np.concatenate([q[:2], np.zeros(model.n_q - 2)]), magnify=50.0)
    np.testing.assert_allclose(rigid[0][0][-1], 0.4 * math.cos(q[0]), atol=1e-14)  # undeformed: straight


def test_parse_theta():
    np.testing.assert_allclose(parse_theta("0, pi/2", 2), [0.0, math.pi / 2])
    with pytest.raises(ValueError, match="expected 3"):
        parse_theta("0,0", 3)
    for bad in ("0,t", "0,foo", "0,sqrt(-1)"):  # an angle is constant: t is not among the names it offers
        with pytest.raises(ValueError, match="is not a number or a constant expression") as err:
            parse_theta(bad, 2)
        assert " t," not in str(err.value) and "allowed names" not in str(err.value)


def test_dominant_frequency():
    from flexarm.main import dominant_frequency

    t = np.arange(0, 20, 0.01)
    y = 0.3 * t + 0.01 * np.sin(2 * np.pi * 11.7 * t) + 0.002 * np.sin(2 * np.pi * 40 * t)
    assert dominant_frequency(t, y) == pytest.approx(11.7, abs=0.01)
    assert math.isnan(dominant_frequency(t[:4], y[:4]))
    swing = 5e-3 * np.sin(2 * np.pi * 0.26 * t) + 1e-4 * np.sin(2 * np.pi * 11.7 * t)  # a slow swing, a small ring
    assert dominant_frequency(t, swing) == pytest.approx(0.26, abs=0.01)
    assert dominant_frequency(t, swing, f_min=1.0) == pytest.approx(11.7, abs=0.01)


def test_python_dash_m_cli():
    res = subprocess.run([sys.executable, "-m", "flexarm.cli", "modes", str(SEED000), "--json"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["links"][0]["index"] == 2
    res = subprocess.run([sys.executable, "-m", "flexarm.cli", "modes", "missing.toml"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and res.stderr.strip() == "error: missing.toml: no such file"


def test_tables_are_plain_full_width_columns_when_piped():
    """Not a terminal (CliRunner, a pipe): no box drawing and no cell cut to '…', whatever the width."""
    res = CliRunner().invoke(app, ["control", str(EXAMPLES / "seed000_shaped_move.toml"), "-q"])
    assert res.exit_code == 0, res.output
    assert "tip_2 vibration_settling_time_s" in res.output and "…" not in res.output
    assert not any(c in res.output for c in "│┃┏┡╇")
    row = next(line for line in res.output.splitlines() if "joint_1 settling_time" in line)
    assert float(row.split()[-1]) > 0
