"""Identification: the rounding error's covariance, the whiteness test, sensitivities, coverage of the intervals on
logs made at known parameters, goodness of fit, the start, and a fit stopped by Ctrl-C."""

from __future__ import annotations

import dataclasses
import logging
import re
from pathlib import Path

import numpy as np
import pytest

from flexarm.measurements import identify, parse_parameters, scenario_with
from flexarm.measurements.identify import _central_jacobian, ljung_box, quantization_product
from flexarm.measurements.synthetic import synthetic_log
from flexarm.scenario import Scenario

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / "examples" / "seed000_rig.toml"
TRUTH = {"link2.EI": 26.055 * 1.03, "link2.tip_mass": 0.55, "link2.kelvin_voigt": 3e-4}


def _rig(t_end: float = 1.5, **sim):
    sc = Scenario.from_toml(RIG)
    return dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, t_end=t_end, **sim))


def _truth(sc, truth=TRUTH):
    return scenario_with(sc, parse_parameters(list(truth), sc.arm, start_required=False), list(truth.values()))


def _c(x):
    """E s(V) s(V + x) of the sawtooth s(x) = x − round(x), V ~ U(−½, ½), in closed form."""
    f = np.mod(x, 1.0)
    return 1.0 / 12.0 - f * (1.0 - f) / 2.0


def test_rounding_error_covariance_equals_its_closed_form_and_monte_carlo():
    rng = np.random.default_rng(0)
    n = 400
    t = np.linspace(0.0, 1.0, n)
    u = 40.0 * (1 - np.cos(np.pi * t)) + 0.3 * np.sin(40 * t)  # counts: a move, a vibration, a rest at the end
    u[300:] = u[299]
    J = np.column_stack([np.sin(3 * t), t**2, np.ones(n)])
    C = _c(0.0) - _c(u)[:, None] - _c(u)[None, :] + _c(u[:, None] - u[None, :])
    exact = J.T @ C @ J
    np.testing.assert_allclose(quantization_product(J, u), exact, rtol=2e-3, atol=2e-3 * np.abs(exact).max())
    # the rounding error itself, over random phases of the count grid: e = round(u + V) − round(V) − u
    V = rng.uniform(-0.5, 0.5, 20000)
    e = np.round(u[None, :] + V[:, None]) - np.round(V)[:, None] - u[None, :]
    g = e @ J  # Jᵀe for each phase
    np.testing.assert_allclose(np.cov(g.T), exact, rtol=0.05, atol=0.05 * np.abs(exact).max())
    # at rest the error is one number: all its samples together weigh as one, not as n white ones
    rest = np.full(n, 7.3)
    one = np.ones((n, 1))
    assert quantization_product(one, rest)[0, 0] == pytest.approx(n**2 * (2 * _c(0.0) - 2 * _c(7.3)), rel=3e-3)


def test_ljung_box_accepts_white_noise_and_rejects_correlated():
    rng = np.random.default_rng(1)
    p = np.array([ljung_box(rng.normal(size=1500)) for _ in range(300)])
    assert 0.02 <= np.mean(p < 0.05) <= 0.09  # uniform under the null
    e = rng.normal(size=1500)
    ar = np.empty_like(e)
    ar[0] = e[0]
    for k in range(1, e.size):
        ar[k] = 0.3 * ar[k - 1] + e[k]
    assert ljung_box(ar) < 1e-10


def test_central_sensitivities_equal_a_converged_difference_of_the_whole_run():
    """The fit's sensitivities (rtol 1e-11, step rtol^(1/3)) against a Richardson-extrapolated central difference at
    rtol 1e-12, on the strain gauges; the search's forward differences (step 1e-5, rtol 1e-9) are far noisier."""
    sc = _rig(0.8)
    params = parse_parameters(list(TRUTH), sc.arm)
    p0 = np.array([p.scale for p in params])
    x = np.array(list(TRUTH.values())) / p0

    def outputs(rtol):
        def r(xx):
            s = scenario_with(sc, params, xx * p0)
            res = dataclasses.replace(s, simulation=dataclasses.replace(s.simulation, rtol=rtol, atol=rtol * 1e-3)).run()
            return np.concatenate([res.outputs[n] for n in ("sg_0", "sg_100", "sg_200")]) / 0.2e-6
        return r

    r9, r11, r12 = outputs(1e-9), outputs(1e-11), outputs(1e-12)
    lo, hi = np.full(3, 1e-6), np.full(3, np.inf)
    J = _central_jacobian(r11, x, lo, hi, 1e-11)
    ref = []
    for i in range(3):
        d = []
        for h in (4e-3, 2e-3):
            e = np.zeros(3)
            e[i] = h
            d.append((r12(x + e) - r12(x - e)) / (2 * h))
        ref.append((4 * d[1] - d[0]) / 3)
    ref = np.column_stack(ref)
    err = np.linalg.norm(J - ref, axis=0) / np.linalg.norm(ref, axis=0)
    assert np.all(err < 3e-4), err  # measured 4e-6, 3e-6, 7e-5
    fwd = np.column_stack([(r9(x + e) - r9(x)) / 1e-5 for e in np.eye(3) * 1e-5])
    assert np.linalg.norm(fwd[:, 2] - ref[:, 2]) / np.linalg.norm(ref[:, 2]) > 0.02  # measured 0.10


def _fit(seed, t_end=0.8, encoders="samples"):
    sc = _rig(t_end)
    log = synthetic_log(_truth(sc), noise={"strain": 0.2e-6}, rng=seed)
    return identify(sc, log, list(TRUTH), encoders=encoders)


def _assert_honest(fits):
    """Each 95 % interval holds the truth in at least 9 of the 12 fits, and the intervals are honest, not merely wide:
    the reported error is the estimates' own spread within 0.5–1.6."""
    for k, (name, truth) in enumerate(TRUTH.items()):
        holds = sum(f.ci95[k, 0] <= truth <= f.ci95[k, 1] for f in fits)
        assert holds >= 9, (name, holds)
        spread = np.std([f.values[k] for f in fits], ddof=1)
        se = np.mean([f.stderr[k] for f in fits])
        assert 0.5 < spread / se < 1.6, (name, spread, se)


def test_intervals_hold_the_truth_on_logs_made_at_known_parameters():
    """12 short logs of the rig (0.8 s at 1 kHz, 4096-count encoders at random phases, 0.2 µε gauges): each 95 %
    interval must hold the truth in at least 9 of them (benchmarks/ident_coverage.py runs 100)."""
    fits = [_fit(seed) for seed in range(100, 112)]
    assert all(f.success for f in fits)
    _assert_honest(fits)
    gof = fits[0].goodness_of_fit
    for name in ("sg_0", "sg_100", "sg_200"):  # a model that explains the log leaves the gauges' white noise
        assert 0.8 < gof["sensors"][name]["chi2_per_dof"] < 1.2
        assert gof["sensors"][name]["ljung_box_p"] is not None
    assert gof["sensors"]["enc1"]["noise"] == "quantized" and gof["sensors"]["enc1"]["beyond_count_limit"] == 0.0
    assert not any("does not explain" in w for f in fits for w in f.warnings)


def test_crossings_intervals_hold_the_truth_on_the_rigs_pulse():
    """The same 12 logs with the encoders at their crossings: each 95 % interval holds the truth in at least 9, the
    spread is within 0.5–1.6 of the reported error, each encoder's χ²/dof at its crossings is near 1, and EI and the
    payload come out over 10 times more precisely than sample by sample (test above: spread about 0.06 N m²)."""
    fits = [_fit(seed, encoders="crossings") for seed in range(100, 112)]
    assert all(f.success and f.encoders == "crossings" for f in fits)
    _assert_honest(fits)
    assert np.std([f.values[0] for f in fits], ddof=1) < 0.006  # EI, N m²
    gof = fits[0].goodness_of_fit
    for name in ("enc1", "enc2"):  # fitted at their crossings, which leave the rounding's own uniform error
        enc = gof["sensors"][name]
        assert enc["noise"] == "crossings" and enc["beyond_count_limit"] == 0.0 and enc["crossings"] >= 20
        assert 0.6 < enc["chi2_per_dof"] < 1.4 and enc["chi2_p"] > 1e-3, enc
    assert not any("does not explain" in w for f in fits for w in f.warnings)


def test_white_encoder_noise_gives_intervals_too_narrow():
    """Encoders fitted sample by sample, with the rounding error taken as white noise: the intervals of EI and the
    payload shrink several times below those of the rounding's own covariance (the textbook assumption that this
    covariance replaces)."""
    sc = _rig(0.8)
    log = synthetic_log(_truth(sc), noise={"strain": 0.2e-6}, rng=100)
    q = identify(sc, log, list(TRUTH), encoders="samples")
    w = identify(sc, log, list(TRUTH), encoders="samples", encoder_noise="white")
    np.testing.assert_allclose(w.values, q.values, rtol=1e-12)
    assert w.stderr[0] < q.stderr[0] / 3 and w.stderr[1] < q.stderr[1] / 3


def test_encoders_at_their_crossings_pin_ei_and_the_payload():
    """The same log fitted with the encoders at their crossings and sample by sample: the crossings' standard errors
    of EI and the payload are over 10× smaller, and that fit is within 3 of them of the truth."""
    sc = _rig(0.8)
    log = synthetic_log(_truth(sc), noise={"strain": 0.2e-6}, rng=101)
    c = identify(sc, log, list(TRUTH), encoders="crossings")
    s = identify(sc, log, list(TRUTH))
    truth = np.array(list(TRUTH.values()))
    assert c.success and s.success
    assert c.stderr[0] < s.stderr[0] / 10 and c.stderr[1] < s.stderr[1] / 10, (c.stderr, s.stderr)
    assert np.all(np.abs(c.values - truth) < 3 * c.stderr), (c.values, c.stderr)


def test_a_log_off_the_models_times_fits_its_encoders_sample_by_sample():
    """Samples between the model's output times (interpolated onto them) do not say when a count changed: the
    encoders are fitted sample by sample there, and a warning says why; on the model's times, at their crossings."""
    sc = _rig(0.4)
    log = synthetic_log(_truth(sc, {"link2.EI": TRUTH["link2.EI"]}), noise={"strain": 0.2e-6}, rng=12)
    on = identify(sc, log, ["link2.EI"], encoders="crossings")
    off = identify(sc, dataclasses.replace(log, t=log.t + 2e-4), ["link2.EI"], encoders="crossings")
    assert on.encoders == "crossings" and not any("sample by sample" in w for w in on.warnings)
    assert off.encoders == "samples" and any("enc1, enc2 are fitted sample by sample" in w for w in off.warnings)
    assert off.goodness_of_fit["sensors"]["enc1"]["noise"] == "quantized"
    assert abs(on.values[0] / TRUTH["link2.EI"] - 1) < 1e-3 and abs(off.values[0] / TRUTH["link2.EI"] - 1) < 1e-2


def test_a_crossing_holds_the_angle_within_its_window():
    """The error model of an encoder's crossings, on a known motion: rounded at a known grid phase,
    the mean of the angle's two ends at every interval in which the count changes lies within the window the
    crossing gives it (centre ± width/2: exactly, for any motion), so each residual at the true phase is within ±√3
    of its σ = width/√12; over 200 phases their variance is 1 (a uniform error); and the profiled phase is the true
    one to a small part of a count."""
    from flexarm.measurements.identify import crossing_residuals, crossing_widths, encoder_crossings

    t = np.linspace(0.0, 2.0, 2001)
    w0 = 2 * np.pi
    theta = 1.0 - np.cos(w0 * t) + 0.05 * t  # up to 6.3 rad/s: up to 4 counts in a sample
    h = 2 * np.pi / 4096
    rng = np.random.default_rng(3)
    sq, n, passed = 0.0, 0, 0
    for v in rng.uniform(-0.5, 0.5, 200):
        y = theta[0] + h * (np.round((theta - theta[0]) / h + v) - np.round(v))
        cr = encoder_crossings(y, np.ones(t.size, bool), h)
        wd = crossing_widths(theta, cr, h)
        r = crossing_residuals(theta, cr, h, wd, phase=v - np.round(v))
        assert np.all(np.abs(r) <= np.sqrt(3.0) * (1.0 + 1e-12)), np.abs(r).max()
        sq += float(r @ r)
        n += r.size
        passed = max(passed, int(np.abs(cr.change).max()))
        prof = crossing_residuals(theta, cr, h, wd)
        phi = float(np.mean((prof - r) * wd / np.sqrt(12.0)))  # the profiled phase less the true one (counts)
        assert abs(phi) < 0.01, phi
    assert passed >= 3 and n > 100_000
    assert 0.95 < sq / n < 1.02, sq / n


def test_a_wrong_payload_is_named_by_the_goodness_of_fit():
    sc = _rig(0.8)
    log = synthetic_log(_truth(sc, {"link2.EI": 26.055 * 1.03, "link2.tip_mass": 0.7}), noise={"strain": 0.2e-6},
                        rng=3)
    res = identify(sc, log, ["link2.EI"])
    gof = res.goodness_of_fit["sensors"]
    assert gof["sg_0"]["chi2_per_dof"] > 2 and gof["enc1"]["largest_counts"] > 5  # measured 4.4 and 15.8
    assert all(gof[n]["ljung_box_p"] < 1e-20 for n in ("sg_0", "sg_100", "sg_200"))
    warning = next(w for w in res.warnings if "does not explain" in w)
    assert all(n in warning for n in ("enc1", "enc2", "sg_0", "sg_100", "sg_200")) and "not to be trusted" in warning


def test_the_start_is_reported_and_a_misfiring_frequency_start_is_skipped():
    sc = _rig(0.8)
    log = synthetic_log(_truth(sc, {"link2.EI": TRUTH["link2.EI"]}), noise={"strain": 0.2e-6}, rng=4)
    res = identify(sc, log, ["link2.EI"])
    start = res.to_json()["parameters"]["link2.EI"]
    assert start["scenario"] == 26.055 and start["start"] != 26.055  # scaled to the log's frequency
    assert abs(start["start"] / TRUTH["link2.EI"] - 1) < 0.02
    # a scenario whose EI is 30 times off: the log and the model oscillate in different modes' bands
    far = scenario_with(sc, parse_parameters(["link2.EI"], sc.arm), [26.055 * 30])
    res = identify(far, log, ["link2.EI"], max_evaluations=5)
    assert res.to_json()["parameters"]["link2.EI"]["start"] == pytest.approx(26.055 * 30)
    assert any("frequency start was skipped" in w for w in res.warnings)


def test_a_damping_ratio_is_fitted_from_zero():
    sc = _rig(0.8)
    plain = scenario_with(sc, parse_parameters(["link2.kelvin_voigt"], sc.arm), [0.0])
    truth = scenario_with(plain, parse_parameters(["link2.damping_ratio"], plain.arm, start_required=False), [0.01])
    log = synthetic_log(truth, noise={"strain": 0.2e-6}, rng=5)
    res = identify(plain, log, ["link2.damping_ratio"])
    assert res.parameters[0].start == 0.0 and res.success
    assert res.ci95[0, 0] <= 0.01 <= res.ci95[0, 1] and abs(res.values[0] / 0.01 - 1) < 0.01


def _ctrl_c_at(monkeypatch, n: int) -> None:
    """Ctrl-C during the ``n``-th simulation from now on."""
    runs = [0]
    real = Scenario.run

    def run(self, *a, **k):
        runs[0] += 1
        if runs[0] == n:
            raise KeyboardInterrupt
        return real(self, *a, **k)

    monkeypatch.setattr(Scenario, "run", run)


def test_ctrl_c_keeps_the_best_point_so_far(monkeypatch, caplog):
    sc = _rig(0.8)
    log = synthetic_log(_truth(sc), noise={"strain": 0.2e-6}, rng=6)
    _ctrl_c_at(monkeypatch, 30)
    monkeypatch.setattr("flexarm.simulation.monitor.LINE_EVERY", 0.0)
    with caplog.at_level(logging.INFO, logger="flexarm"):
        res = identify(sc, log, list(TRUTH), progress=True)
    assert res.interrupted and not res.success and "interrupted after" in res.message
    assert np.all(np.isnan(res.stderr))
    assert res.residual_rms_after["sg_0"] < res.residual_rms_before["sg_0"]  # the best point, not the start
    lines = [r.getMessage() for r in caplog.records if "simulations, cost" in r.getMessage()]
    assert len(lines) >= 20 and re.fullmatch(r"fitting link2.EI, link2.tip_mass, link2.kelvin_voigt: \d+ simulations, "
                                             r"cost [0-9.e+]+, \d+ s elapsed", lines[0])


def test_ctrl_c_after_the_search_keeps_the_point_it_ended_at(monkeypatch):
    """A Ctrl-C while the intervals are computed (the search has ended) keeps the search's point, not nothing."""
    import sys

    ident = sys.modules["flexarm.measurements.identify"]  # (the package's name `identify` is the function)
    sc = _rig(0.8)
    log = synthetic_log(_truth(sc), noise={"strain": 0.2e-6}, rng=6)
    full = identify(sc, log, ["link2.EI"])

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(ident, "_central_jacobian", interrupted)
    res = identify(sc, log, ["link2.EI"])
    assert res.interrupted and not res.success and np.all(np.isnan(res.stderr))
    assert "while the intervals were computed: the point the search ended at" in res.message
    assert res.values[0] == full.values[0] and res.evaluations < full.evaluations


def test_cli_reports_the_goodness_of_fit_and_a_stopped_fit_exits_130(tmp_path, monkeypatch):
    import json

    from typer.testing import CliRunner

    from flexarm.cli import app
    from flexarm.measurements.synthetic import write_log

    text = RIG.read_text().replace("t_end = 1.5", "t_end = 0.8")
    scenario = tmp_path / "rig.toml"
    scenario.write_text(text)
    sc = Scenario.from_toml(scenario)
    two = {"link2.EI": TRUTH["link2.EI"], "link2.tip_mass": TRUTH["link2.tip_mass"]}
    log = write_log(tmp_path / "log.csv", synthetic_log(_truth(sc, two), noise={"strain": 0.2e-6}, rng=8))
    res = CliRunner().invoke(app, ["identify", str(scenario), str(log), "--fit", "link2.EI,link2.tip_mass", "--json",
                                   "--quiet"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    gof = out["goodness_of_fit"]
    assert set(gof["sensors"]) == {"enc1", "enc2", "sg_0", "sg_100", "sg_200"} and gof["chi2_per_dof"] > 0
    assert gof["sensors"]["enc1"]["ljung_box_p"] is None and 0 <= gof["sensors"]["sg_0"]["ljung_box_p"] <= 1
    # EI and the payload are the truth's only differences from the scenario: their fit leaves the noise
    assert all(0.8 < gof["sensors"][n]["chi2_per_dof"] < 1.2 for n in ("sg_0", "sg_100", "sg_200"))
    _ctrl_c_at(monkeypatch, 12)
    fitted = tmp_path / "fitted.toml"
    res = CliRunner().invoke(app, ["identify", str(scenario), str(log), "--fit", "link2.EI", "--out", str(fitted),
                                   "--quiet"])
    assert res.exit_code == 130, res.output
    assert "interrupted after" in res.output and "fit interrupted: the best point after" in fitted.read_text()
    assert Scenario.from_toml(fitted).arm.links[1].EI != sc.arm.links[1].EI


def test_a_log_of_every_output_fits_the_sensors_and_a_fit_that_fails_writes_no_scenario(tmp_path, monkeypatch):
    import functools
    import json

    from typer.testing import CliRunner

    import flexarm.measurements as measurements
    from flexarm.cli import app

    text = RIG.read_text().replace("t_end = 1.5", "t_end = 0.8")
    (tmp_path / "rig.toml").write_text(text)
    (tmp_path / "truth.toml").write_text(text.replace("EI = 26.055", f"EI = {TRUTH['link2.EI']!r}"))
    # the truth's run as `flexarm simulate --csv` writes it: every output, the energies and rates included
    res = CliRunner().invoke(app, ["simulate", str(tmp_path / "truth.toml"), "--csv", str(tmp_path / "log.csv"), "-q"])
    assert res.exit_code == 0, res.output
    assert "energy_total" in (tmp_path / "log.csv").read_text().splitlines()[0]
    args = ["identify", str(tmp_path / "rig.toml"), str(tmp_path / "log.csv"), "--fit", "link2.EI", "--quiet"]
    empty = CliRunner().invoke(app, [*args[:3], "--fit", "link2.EI,", "--quiet"])  # refused before any work
    assert empty.exit_code == 2 and "--fit 'link2.EI,' is not allowed: an empty name" in empty.output
    res = CliRunner().invoke(app, [*args, "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    used = set(out["goodness_of_fit"]["sensors"])
    assert {"enc1", "enc2", "sg_0", "sg_100", "sg_200", "theta_2", "w_tip_2"} <= used  # sensors and responses
    assert not used & {"energy_total", "energy_gravity", "work_in", "dissipated"}  # the energy balance: not fitted
    assert {"tau_1", "tau_2"}.isdisjoint(used)  # the held pulse is exact: no noise to weigh it by, left out
    assert any("left out of the fit" in w and "tau_1" in w for w in out["warnings"])
    assert abs(out["parameters"]["link2.EI"]["value"] / TRUTH["link2.EI"] - 1) < 1e-3
    # a fit stopped by its budget before it converged: exit 1, and no fitted scenario written
    monkeypatch.setattr(measurements, "identify", functools.partial(measurements.identify, max_evaluations=1))
    fitted = tmp_path / "fitted.toml"
    res = CliRunner().invoke(app, [*args, "--out", str(fitted)])
    assert res.exit_code == 1 and not fitted.exists()
    assert "not written: the fit did not converge" in " ".join(res.output.split())


def test_the_fitted_scenario_keeps_the_fitted_line_s_own_comment():
    from flexarm.measurements import write_fitted

    p = parse_parameters(["link2.tip_mass"], Scenario.from_toml(RIG).arm)
    text = write_fitted(RIG.read_text(), p, [0.55123], [[0.54, 0.56]])
    lines = [ln for ln in text.splitlines() if ln.startswith("tip_mass")]
    assert lines == ["tip_mass = 0.721        # joint-2 motor (kg)",  # link 1's, untouched
                     "tip_mass = 0.55123  # fitted; 95 % interval [0.54, 0.56]; payload (kg)"]


def test_a_parameter_the_data_do_not_see_gets_no_interval_and_leaves_the_others_theirs(tmp_path):
    """Link 1's mass has no effect at zero gravity (its inertia is given): fitted with EI it gets no interval, and EI
    the one it has when fitted alone (every interval had been blank)."""
    text = RIG.read_text().replace("inertia = 0.0812", "inertia = 0.0812\nmass = 1.0", 1)
    (tmp_path / "rig.toml").write_text(text)
    sc = dataclasses.replace(Scenario.from_toml(tmp_path / "rig.toml"))
    sc = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, t_end=0.8))
    log = synthetic_log(_truth(sc, {"link2.EI": TRUTH["link2.EI"]}), noise={"strain": 0.2e-6}, rng=9)
    alone = identify(sc, log, ["link2.EI"])
    both = identify(sc, log, ["link2.EI", "link1.mass"])
    assert abs(both.values[0] - alone.values[0]) < 0.05 * alone.stderr[0]  # (measured 0.014: the searches stop at xtol)
    assert both.stderr[0] == pytest.approx(alone.stderr[0], rel=1e-2) and np.isfinite(both.stderr[0])
    assert np.isinf(both.stderr[1]) and both.values[1] == 1.0
    assert any(w.startswith("link1.mass: no effect on these data") for w in both.warnings)


def test_an_interval_ends_at_the_fields_bound():
    """Two dampings the data cannot tell apart (correlated −1) have linearized intervals wider than their values:
    those of fields that are >= 0 end at 0, and the fit says so (they had run to −0.28 and −0.0077)."""
    sc = _rig(0.8)
    log = synthetic_log(_truth(sc), noise={"strain": 0.2e-6}, rng=6)
    res = identify(sc, log, ["link2.damping_ratio", "link2.kelvin_voigt"])
    assert np.all(res.ci95[:, 0] >= 0.0) and np.all(res.ci95[:, 0] <= res.values)
    assert any("reached past the field's allowed range and ends at its bound" in w for w in res.warnings)


def test_an_encoder_whose_count_never_changes_is_nothing_to_fit_to():
    """A log of a resting arm read by encoders alone: no crossing, so no residual; refused before the search."""
    from flexarm.measurements import Log
    from flexarm.measurements.identify import IdentificationError

    sc = _rig(0.2)
    log = synthetic_log(_truth(sc), noise={"strain": 0.2e-6}, rng=1)
    still = Log(path="still.csv", t=log.t, columns={"enc2": np.zeros(log.t.size)}, dropped={"enc2": 0})
    with pytest.raises(IdentificationError, match="the counts of enc2 never change"):
        identify(sc, still, ["link2.EI"], sensors=["enc2"], encoders="crossings")


def test_a_missing_encoder_sample_is_no_reading_for_a_crossing():
    """The resampled column fills a missing sample between its neighbours (the mask keeps it); a crossing must not
    use it: only the log's own finite samples count as read."""
    from flexarm.measurements.identify import _read_at

    sc = _rig(0.2)
    log = synthetic_log(_truth(sc), noise={"strain": 0.2e-6}, rng=2)
    y = log.columns["enc2"].copy()
    y[[50, 51, 120]] = np.nan
    gappy = dataclasses.replace(log, columns={**log.columns, "enc2": y})
    t = sc.simulation.t_eval()
    meas, masks = gappy.resample(t, ["enc2"])
    assert masks["enc2"][[50, 51, 120]].all()  # resample interpolates across the gap
    raw, read = _read_at(gappy, t, 0.0, masks, "enc2")
    assert not read[[50, 51, 120]].any() and read.sum() == t.size - 3
    np.testing.assert_array_equal(raw[read], log.columns["enc2"][read])


def test_an_encoder_read_only_late_and_a_small_model_error_at_the_crossings():
    """An encoder first read after the first stage's window (the search's first quarter) fits at its crossings as
    sample by sample does; and a model whose fixed joint friction is 1 % off, which the crossings see, is named by
    their χ² (p < CROSSING_LEVEL)."""
    from flexarm.measurements.identify import CROSSING_LEVEL

    sc = _rig(0.8)
    log = synthetic_log(_truth(sc, {"link2.EI": TRUTH["link2.EI"]}), noise={"strain": 0.2e-6}, rng=21)
    y = log.columns["enc2"].copy()
    y[log.t < 0.5] = np.nan
    late = dataclasses.replace(log, columns={**log.columns, "enc2": y})
    c = identify(sc, late, ["link2.EI"], encoders="crossings")
    s = identify(sc, late, ["link2.EI"])
    assert c.success and c.goodness_of_fit["sensors"]["enc2"]["crossings"] > 20
    assert abs(c.values[0] - s.values[0]) < 3 * s.stderr[0]
    off = _truth(sc, {"link2.EI": TRUTH["link2.EI"], "link2.joint_damping": 0.202})
    log = synthetic_log(off, noise={"strain": 0.2e-6}, rng=22)
    c = identify(sc, log, ["link2.EI"], encoders="crossings")
    p = min(e["chi2_p"] for e in c.goodness_of_fit["sensors"].values() if "chi2_p" in e)
    assert p < CROSSING_LEVEL and any("crossings, p =" in w for w in c.warnings), c.goodness_of_fit
