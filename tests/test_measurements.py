"""Logs, comparison with the model, and identification against logs of an independent code."""

from __future__ import annotations

import dataclasses

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from flexarm.cli import app
from flexarm.measurements import (Log, LogError, bridge_strain, compare, dominant_mode, identify, parse_parameters,
                                  read_log, scenario_with, to_strain, write_log)
from flexarm.measurements.identify import IdentificationError, noise_level
from flexarm.scenario import Scenario

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
SENSORS = """
[[sensors]]
name = "enc1"
type = "encoder"
joint = 1
counts_per_rev = 4096

[[sensors]]
name = "enc2"
type = "encoder"
joint = 2
counts_per_rev = 4096

[[sensors]]
name = "tip"
type = "tip_deflection"
link = 2
"""
TRUTH = {"link2.EI": 26.055 * 1.03, "link2.tip_mass": 0.55, "link2.kelvin_voigt": 3e-4}


def _scenario(tmp_path: Path, modes: int = 3, extra: str = "", name: str = "rig") -> Path:
    text = (EXAMPLES / "seed000_pulse_short.toml").read_text().replace("dt_output = 0.01", "dt_output = 0.001")
    text = text.replace("modes = 3", f"modes = {modes}").replace("kelvin_voigt = 2e-4", "kelvin_voigt = 2e-4" + extra)
    path = tmp_path / f"{name}.toml"
    path.write_text(text + SENSORS)
    return path


def _write_log(path: Path, t, cols: dict) -> Path:
    return write_log(path, Log(path=str(path), t=np.asarray(t, dtype=float),
                               columns={n: np.asarray(v, dtype=float) for n, v in cols.items()}))


@pytest.fixture(scope="module")
def peer_log(tmp_path_factory):
    """An Exudyn (ANCF, 32 elements) run of the rig at known parameters: quantized encoders, a noisy tip sensor."""
    pytest.importorskip("exudyn")
    from flexarm.validation.exudyn_peer import peer_from_scenario

    tmp = tmp_path_factory.mktemp("peer")
    sc = Scenario.from_toml(_scenario(tmp, modes=6))
    params = parse_parameters(list(TRUTH), sc.arm)
    t = sc.simulation.t_eval()
    peer = peer_from_scenario(scenario_with(sc, params, list(TRUTH.values())), t_eval=t, n_elements=32, step=1.25e-4)
    h = 2 * np.pi / 4096
    rng = np.random.default_rng(7)
    cols = {"enc1": np.round(peer.theta[0] / h) * h, "enc2": np.round(peer.theta[1] / h) * h,
            "tip": peer.tip(2) + rng.normal(0.0, 1e-5, t.size)}
    return sc, _write_log(tmp / "peer.csv", peer.t, cols)


def test_identification_recovers_the_independent_codes_parameters(peer_log):
    sc, path = peer_log
    res = identify(sc, read_log(path), list(TRUTH))
    assert res.success
    tol = {"link2.EI": 0.01, "link2.tip_mass": 0.02, "link2.kelvin_voigt": 0.15}
    for p, v, (lo, hi) in zip(res.parameters, res.values, res.ci95):
        truth = TRUTH[p.name]
        assert abs(v / truth - 1) < tol[p.name], (p.name, v, truth)
        assert lo <= truth <= hi, (p.name, lo, truth, hi)
    for name in ("enc1", "enc2", "tip"):  # the scenario's values miss by several noise levels, the fit leaves the noise
        assert res.residual_rms_before[name] > 3 * res.noise[name]
        assert res.residual_rms_after[name] < 1.1 * res.noise[name]
    # the model explains the log; EI and the payload are told apart only through the encoders' rounding
    assert [w for w in res.warnings if "not identifiable separately" not in w] == []


def test_an_unidentifiable_pair_is_flagged(peer_log):
    """Kelvin–Voigt damping and a modal damping ratio both damp the one mode the pulse excites."""
    sc, path = peer_log
    pair = _scenario(Path(sc.base_dir), modes=3, extra="\ndamping_ratio = 0.005", name="pair")
    res = identify(Scenario.from_toml(pair), read_log(path), ["link2.kelvin_voigt", "link2.damping_ratio"])
    assert abs(res.correlation[0, 1]) > 0.95
    assert any("not identifiable separately" in w for w in res.warnings)


def test_the_model_against_its_own_log_fits_to_round_off(tmp_path):
    sc = Scenario.from_toml(_scenario(tmp_path))
    res = sc.run()
    path = _write_log(tmp_path / "own.csv", res.t, {n: res.outputs[n] for n in ("theta_1", "theta_2", "w_tip_2", "tip")})
    cmp = compare(sc.run(), read_log(path))
    for name, m in cmp.metrics.items():
        assert m["fit_percent"] == pytest.approx(100.0, abs=1e-9), name
        assert m["frequency_hz"] == pytest.approx(m["model_frequency_hz"], rel=1e-9)


def test_offset_jitter_and_gaps_are_resampled_and_reported(tmp_path):
    sc = Scenario.from_toml(_scenario(tmp_path))
    res = sc.run()
    rng = np.random.default_rng(3)
    t_log = np.arange(-0.2, 1.7, 5e-4) + rng.uniform(-1e-5, 1e-5, 3800)  # a log that starts earlier, jittered
    w = np.interp(t_log - (-0.2) - 0.2, res.t, res.outputs["w_tip_2"])  # the model's signal, 0.2 s later in the log
    w[1000:1010] = np.nan
    path = _write_log(tmp_path / "jit.csv", t_log + 0.2, {"w_tip_2": w})
    log = read_log(path)
    assert log.dropped["w_tip_2"] == 10
    cmp = compare(res, log, offset=0.2)
    m = cmp.metrics["w_tip_2"]
    assert m["fit_percent"] > 99.99  # linear interpolation of a 2 kHz log
    hole = res.t[~cmp.masks["w_tip_2"]]  # the model times inside the 5 ms gap are left out, no others
    gap = (log.t[999] - 0.2, log.t[1010] - 0.2)
    assert 0 < hole.size == res.t.size - m["samples"] and np.all((hole > gap[0]) & (hole < gap[1]))


@pytest.mark.parametrize("content, message", [
    ("time,a\n0,1\n", "no time column 't'"),
    ("t,a\n" + "".join(f"{k},1\n" for k in range(5)), "5 samples; a log needs at least 10"),
    ("t,a\n" + "".join(f"{k},1\n" for k in (0, 1, 2, 3, 2, 5, 6, 7, 8, 9, 10)), "the time column is not increasing at line 6"),
    ("# two comment lines\n#\nt,a\n" + "".join(f"{k},1\n" for k in (0, 1, 2, 3, 2, 5, 6, 7, 8, 9, 10)),
     "the time column is not increasing at line 8 (t = 2 after 3 s)"),  # the file's own line, comments counted
    ("t,a\n" + "".join(f"{k},x\n" for k in range(12)), "line 2, column 'a': 'x' is not a number"),
    ("t,a\n" + "".join(f"{k},{'-inf' if k == 3 else 1}\n" for k in range(12)),
     "line 5, column 'a': -inf is not a finite number (an empty cell or nan marks a missing sample)"),
    ("t,a,b\n" + "".join(f"{k},1,2\n" for k in range(5)) + "5,1\n", "line 7 has 2 fields; the header has 3"),
    ("t,a\n" + "".join(f"{'nan' if k == 4 else k},1\n" for k in range(12)),
     "column 't' has 1 missing or non-finite times, the first at line 6"),
    ("t,a,a\n" + "".join(f"{k},1,2\n" for k in range(12)), "the column 'a' appears 2 times in the header"),
])
def test_bad_logs_get_one_line_errors(tmp_path, content, message):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(LogError) as info:
        read_log(path)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_a_byte_order_mark_is_not_part_of_the_first_name_and_a_dead_channel_is_named(tmp_path):
    """A spreadsheet's CSV may begin with a UTF-8 byte-order mark; a column with too few samples is refused by name
    when it is used (every cell empty had given numpy's "array of sample points is empty")."""
    rows = "".join(f"{0.001 * k},{np.sin(k)},{'' if k > 4 else 1.0}\n" for k in range(50))
    path = tmp_path / "bom.csv"
    path.write_bytes(("\ufefft,a,dead\n" + rows).encode("utf-8"))
    log = read_log(path, required=["a"])
    assert log.names[:1] == ["a"] and log.t.size == 50
    with pytest.raises(LogError, match=r"bom.csv: column 'dead' has 5 valid samples; at least 10 are needed"):
        log.resample(log.t, ["a", "dead"])


def test_a_log_outside_the_run_or_in_ms_is_refused_before_any_run(tmp_path):
    from flexarm.measurements import check_time_span

    path = tmp_path / "log.csv"
    path.write_text("t,a\n" + "".join(f"{0.0005 * k},{k}\n" for k in range(3001)))  # 1.5 s at 2 kHz
    log = read_log(path)
    check_time_span(log, 0.0, 1.5)
    with pytest.raises(LogError, match=r"with the offset 5 s is the model's -5 … -3.5 s: outside the run's 0 … 1.5 s"):
        check_time_span(log, 0.0, 1.5, offset=5.0)
    with pytest.raises(LogError, match=r"--offset nan is not allowed"):
        check_time_span(log, 0.0, 1.5, offset=float("nan"))
    path.write_text("t,a\n" + "".join(f"{0.5 * k},{k}\n" for k in range(3001)))  # the same log in ms
    with pytest.raises(LogError, match=r"the log spans 1500 \(s\), 1000 times the run's 1.5 s: is its time column in "
                                       r"ms\?"):
        check_time_span(read_log(path), 0.0, 1.5)


@pytest.mark.parametrize("content", [b"", b"t,a\n0,1\n"])
def test_a_file_that_is_not_netcdf_is_named_in_one_line(tmp_path, content):
    path = tmp_path / "log.nc"
    path.write_bytes(content)
    with pytest.raises(LogError) as info:
        read_log(path)
    assert str(info.value).startswith(f"{path}: not a NetCDF log that can be read (") and "\n" not in str(info.value)


def test_missing_column_and_missing_file(tmp_path):
    path = _write_log(tmp_path / "a.csv", np.arange(20.0), {"a": np.ones(20)})
    with pytest.raises(LogError, match="no column 'sg1'"):
        read_log(path, required=["sg1"])
    with pytest.raises(LogError, match="no such file"):
        read_log(tmp_path / "none.csv")


def test_bridge_voltages_become_strain():
    eps = np.array([0.0, 1e-4, -2e-4])
    for bridge, k in (("quarter", 0.25), ("half", 0.5), ("full", 1.0)):
        volts = 1000.0 * 5.0 * k * 2.1 * eps + 0.01
        np.testing.assert_allclose(bridge_strain(volts, bridge, 2.1, 5.0, 1000.0, 0.01), eps, atol=1e-15)


def test_scenario_bridge_converts_the_log(tmp_path):
    text = _scenario(tmp_path).read_text() + ('\n[[sensors]]\nname = "sg"\ntype = "strain"\nlink = 2\ny = 0.0075\n'
                                             'bridge = { type = "half", gauge_factor = 2.1, excitation = 5.0, gain = 500.0 }\n')
    (tmp_path / "b.toml").write_text(text)
    sc = Scenario.from_toml(tmp_path / "b.toml")
    res = sc.run()
    volts = 500.0 * 5.0 * 0.5 * 2.1 * res.outputs["sg"]
    log = to_strain(read_log(_write_log(tmp_path / "v.csv", res.t, {"sg": volts})), sc.sensors)
    np.testing.assert_allclose(log.columns["sg"], res.outputs["sg"], rtol=1e-14, atol=1e-20)


def test_dominant_mode_of_a_damped_sine():
    t = np.linspace(0.0, 2.0, 4001)
    zeta, f = 0.02, 12.5
    w = 2 * np.pi * f
    y = 0.3 + 1e-3 * np.exp(-zeta * w * t) * np.sin(w * np.sqrt(1 - zeta**2) * t + 0.4)
    f_est, z_est = dominant_mode(t, y)
    assert f_est == pytest.approx(f, rel=1e-6) and z_est == pytest.approx(zeta, rel=1e-4)


def test_noise_level_of_white_noise_on_a_smooth_signal():
    t = np.linspace(0.0, 1.0, 20001)
    rng = np.random.default_rng(0)
    y = 1e-3 * np.sin(2 * np.pi * 3 * t) + rng.normal(0.0, 2e-6, t.size)
    assert noise_level(t, y) == pytest.approx(2e-6, rel=0.03)
    assert noise_level(t, y, step=1e-3) == pytest.approx(1e-3 / np.sqrt(12))


def test_bad_parameter_names(tmp_path):
    sc = Scenario.from_toml(_scenario(tmp_path))
    with pytest.raises(IdentificationError, match=r"expected link<i>.<field> \(e.g. link2.EI\) or arm.gravity$"):
        parse_parameters(["EI"], sc.arm)
    with pytest.raises(IdentificationError, match="the arm has links 1..2"):
        parse_parameters(["link3.EI"], sc.arm)
    with pytest.raises(IdentificationError, match="link 2 has no numeric field 'stiffness'.*EI, kelvin_voigt, "
                                                  "damping_ratio, hub_inertia"):  # (damping_ratio is fitted too)
        parse_parameters(["link2.stiffness"], sc.arm)
    with pytest.raises(IdentificationError, match="link 1 has no numeric field 'damping_ratio'"):  # (a rigid link)
        parse_parameters(["link1.damping_ratio"], sc.arm, start_required=False)
    links = list(sc.arm.links)
    links[1] = dataclasses.replace(links[1], damping_ratio=(0.01, 0.02, 0.03)[: links[1].modes])
    with pytest.raises(IdentificationError, match="link 2's damping_ratio is set per mode"):
        parse_parameters(["link2.damping_ratio"], sc.arm.replace(links=tuple(links)))
    lo = parse_parameters(["link2.EI"], sc.arm)[0]
    assert lo.lo > 0 and lo.hi == np.inf  # the schema's range: EI > 0


def test_cli_compare_and_identify(tmp_path):
    path = _scenario(tmp_path)
    sc = Scenario.from_toml(path)
    truth = scenario_with(sc, parse_parameters(["link2.EI"], sc.arm), [27.0]).run()
    log = _write_log(tmp_path / "log.csv", truth.t, {"tip": truth.outputs["tip"], "theta_2": truth.outputs["theta_2"]})
    res = CliRunner().invoke(app, ["compare", str(path), str(log), "--json", "--plot", str(tmp_path / "p")])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert data["sensors"]["tip"]["fit_percent"] < 99.9 and (tmp_path / "p" / "compare.png").exists()
    res = CliRunner().invoke(app, ["identify", str(path), str(log), "--fit", "link2.EI", "--json",
                                   "--out", str(tmp_path / "fitted.toml")])
    assert res.exit_code == 0, res.output
    fit = json.loads(res.stdout)["parameters"]["link2.EI"]
    assert fit["value"] == pytest.approx(27.0, rel=1e-6)
    fitted = Scenario.from_toml(tmp_path / "fitted.toml")
    assert fitted.arm.links[1].EI == pytest.approx(27.0, rel=1e-6)
    assert "EI = 26.055" not in (tmp_path / "fitted.toml").read_text()  # written over, not added beside
    line = next(ln for ln in (tmp_path / "fitted.toml").read_text().splitlines() if ln.strip().startswith("EI ="))
    lo, hi = fit["ci95"]
    assert f"# fitted; 95 % interval [" in line and lo <= fitted.arm.links[1].EI <= hi
    assert fitted.arm.links[1].EI == fit["value"]  # every digit: the file reproduces the fit
    assert fitted.arm.links[1].mass_per_length == sc.arm.links[1].mass_per_length  # the rest untouched
    table = CliRunner().invoke(app, ["identify", str(path), str(log), "--fit", "link2.EI"])
    row = next(ln for ln in table.output.splitlines() if ln.strip().startswith("link2.EI"))
    assert row.split()[1:3] == ["N", "m^2"]  # the parameter's unit (piped: plain columns)
    tip = next(ln for ln in table.output.splitlines() if ln.strip().startswith("tip ") and "m" in ln.split())
    cells = tip.split()  # sensor, unit, σ, RMS before, RMS after, max after, χ²/dof, Ljung–Box p
    assert cells[1] == "m" and float(cells[5]) >= float(cells[4]) and len(cells) == 8  # max >= RMS
    bad = CliRunner().invoke(app, ["identify", str(path), str(log), "--fit", "link2.EI", "--out", str(tmp_path / "f.txt")])
    assert bad.exit_code == 2 and "--out" in bad.output
    nodir = str(tmp_path / "nodir" / "fitted.toml")  # the message names the path the user gave
    bad = CliRunner().invoke(app, ["identify", str(path), str(log), "--fit", "link2.EI", "--out", nodir])
    assert bad.exit_code == 2 and f"--out {nodir!r}" in " ".join(bad.output.split()) and "fitted.csv" not in bad.output
    bad = CliRunner().invoke(app, ["identify", str(path), str(log), "--fit", "link2.EI", "--encoders", "steps"])
    assert bad.exit_code == 2 and "--encoders 'steps' is not allowed; expected one of crossings, samples" in bad.output


def test_compare_defaults_to_the_scenarios_sensors_and_takes_signals(tmp_path):
    """A full CSV of a run holds every output (energies, modal coordinates …): compare takes the scenario's
    sensors by default, --signals chooses, and an unknown name is refused naming --signals. The model compared
    with its own run's CSV agrees to the CSV's 12 digits."""
    path = tmp_path / "s.toml"
    path.write_text((EXAMPLES / "seed000_pulse_short.toml").read_text().replace("t_end = 1.5", "t_end = 0.2"))
    log = tmp_path / "run.csv"
    assert CliRunner().invoke(app, ["simulate", str(path), "--csv", str(log), "--quiet"]).exit_code == 0
    data = json.loads(CliRunner().invoke(app, ["compare", str(path), str(log), "--json"]).output)
    assert list(data["sensors"]) == ["strain_2_0"]
    m = data["sensors"]["strain_2_0"]
    assert m["max"] <= 1e-10 * max(abs(m["rms"]), 1e-3) + 1e-15
    two = json.loads(CliRunner().invoke(app, ["compare", str(path), str(log), "--json", "--signals",
                                              "theta_2,strain_2_0"]).output)
    assert list(two["sensors"]) == ["theta_2", "strain_2_0"]
    import flexarm.scenario

    def no_run(self, *args, **kwargs):
        raise AssertionError("a bad --signals ran the model")

    with pytest.MonkeyPatch.context() as mp:  # refused before the run, listing the outputs it could have named
        mp.setattr(flexarm.scenario.Scenario, "run", no_run)
        bad = CliRunner().invoke(app, ["compare", str(path), str(log), "--signals", "bogus"])
        assert bad.exit_code == 2 and "--signals 'bogus' is not allowed: bogus is not an output" in bad.output
        assert "its other outputs theta_1, theta_2" in " ".join(bad.output.split())
        empty = CliRunner().invoke(app, ["compare", str(path), str(log), "--signals", ""])
        assert empty.exit_code == 2 and "name at least one signal" in empty.output
    table = CliRunner().invoke(app, ["compare", str(path), str(log)])
    assert table.exit_code == 0 and "unit" in table.output


def test_a_fitted_value_is_written_to_the_digits_its_interval_supports():
    from flexarm.measurements.identify import _supported

    assert _supported(23.91234567, 23.82, 23.99) == ("23.912", "23.82", "23.99")  # half-width 0.085 → 3 decimals
    assert _supported(3.195e-4, 3.11e-4, 3.28e-4) == ("0.0003195", "0.000311", "0.000328")
    assert _supported(26.0, 20.0, 32.0) == ("26.0", "20.0", "32.0")  # TOML floats keep their point
    assert _supported(1.5, float("nan"), float("nan"))[0] == "1.5"  # no interval: every digit


def test_compare_json_is_strict_json_with_undefined_values_null(tmp_path):
    from flexarm.measurements.synthetic import synthetic_log, write_log

    rig = EXAMPLES / "seed000_rig.toml"
    log = write_log(tmp_path / "log.csv", synthetic_log(Scenario.from_toml(rig), noise={"strain": 0.2e-6}, rng=1))
    res = CliRunner().invoke(app, ["compare", str(rig), str(log), "--json"])
    assert res.exit_code == 0, res.output

    def refuse(constant):
        raise AssertionError(f"{constant} is not JSON")

    data = json.loads(res.output, parse_constant=refuse)
    # joint 1's encoder holds no decaying oscillation to fit a damping ratio to: null, not NaN
    assert data["sensors"]["enc1"]["damping_ratio"] is None and data["sensors"]["sg_0"]["damping_ratio"] > 0


def test_a_log_outside_the_run_says_where_each_lies_and_t_is_no_torque(tmp_path):
    from flexarm.measurements import scenario_with_log_input
    from flexarm.measurements.synthetic import synthetic_log, write_log

    rig = Scenario.from_toml(EXAMPLES / "seed000_rig.toml")
    log = read_log(write_log(tmp_path / "log.csv", synthetic_log(rig, rng=1)))
    with pytest.raises(ValueError) as info:
        compare(rig.run(), log, offset=100.0)
    assert ("covers fewer than 2 model times (with the offset 100 s the model's 0 … 1.5 s are the log's 100 … "
            "101.5 s; the log holds 0 … 1.5 s)") in str(info.value)
    with pytest.raises(LogError, match="'t' is the log's time column; name the torque columns"):
        scenario_with_log_input(rig, log, "t, tau_1")


def test_an_encoder_is_compared_with_the_unquantized_angle(tmp_path):
    """At the scenario's own parameters an encoder's log differs from the model's angle by its rounding alone: within
    a count h, and at most h/√3 RMS for any phase of its grid (against the model's angle rounded on a grid of its
    own phase it had been 0.67 counts RMS)."""
    from typer.testing import CliRunner

    from flexarm.cli import app
    from flexarm.measurements.synthetic import synthetic_log

    rig = ROOT / "examples" / "seed000_rig.toml"
    sc = Scenario.from_toml(rig)
    synthetic_log(sc, rng=3, path=tmp_path / "self.csv")
    res = CliRunner().invoke(app, ["compare", str(rig), str(tmp_path / "self.csv"), "--json"])
    assert res.exit_code == 0, res.output
    sensors = json.loads(res.stdout)["sensors"]
    for s in sc.sensors:
        if s.type == "encoder":
            h = 2 * np.pi / s.counts_per_rev
            assert sensors[s.name]["max"] <= h * (1 + 1e-9) and sensors[s.name]["rms"] <= h / np.sqrt(3)


def test_the_fit_of_a_signal_that_does_not_vary_is_not_a_number():
    """‖y − ȳ‖ of a constant torque is round-off: its fit had read −6e17 %."""
    from flexarm.measurements.compare import fit_percent

    y = np.full(1000, 0.412) + np.ldexp(1.0, -54) * np.sin(np.arange(1000))  # 0.412 N m, rounding in the last bit
    assert np.isnan(fit_percent(y, y + 1e-9))
    t = np.linspace(0.0, 1.0, 1000)
    assert fit_percent(np.sin(7 * t), np.sin(7 * t) + 0.01) == pytest.approx(
        100 * (1 - 0.01 * np.sqrt(1000) / np.linalg.norm(np.sin(7 * t) - np.sin(7 * t).mean())), rel=1e-12)


def test_a_gap_leaves_out_only_the_model_times_inside_it():
    """A gap of k empty rows longer than 5 sample intervals masks the k model times inside it, and keeps the
    valid samples on both of its edges (the first one after it had been left out too)."""
    t = np.round(np.arange(0, 1.0005, 0.001), 12)
    for k in (5, 6, 20):
        y = np.sin(7 * t)
        y[300 : 300 + k] = np.nan
        log = Log(path="gappy.csv", t=t, columns={"sg_0": y})
        values, masks = log.resample(t, ["sg_0"])
        assert np.flatnonzero(~masks["sg_0"]).tolist() == list(range(300, 300 + k))
        assert values["sg_0"][299] == y[299] and values["sg_0"][300 + k] == y[300 + k]
    epoch = 1.7e9 + t  # a logger's epoch-second clock, read with the offset: its times round by up to ~1e-7 s
    y = np.sin(7 * t)
    y[302:308] = np.nan
    assert (epoch - 1.7e9)[308] > t[308]  # (the sample after the gap reads a little late: the rounding meant)
    shifted = Log(path="epoch.csv", t=epoch, columns={"sg_0": y}).resample(t, ["sg_0"], offset=1.7e9)[1]["sg_0"]
    assert np.flatnonzero(~shifted).tolist() == list(range(302, 308))
    y = np.sin(7 * t)
    y[300:304] = np.nan  # 4 rows: a span of 5 intervals, within the default 5, interpolated
    assert Log(path="g.csv", t=t, columns={"sg_0": y}).resample(t, ["sg_0"])[1]["sg_0"].all()
