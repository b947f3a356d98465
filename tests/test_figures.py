"""The publication figures: what the reduction-study and Exudyn-comparison plots actually draw.

Every plot is saved through :func:`flexarm.plots.save_figure`; the tests wrap it to capture the
:class:`~matplotlib.figure.Figure` and check the plotted data against values computed here from the
results (the PNG is still written).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import flexarm.plots
from flexarm.scenario import Scenario
from flexarm.studies.reduction import reduction_study
from flexarm.validation.exudyn_peer import Comparison, PeerResult, plot_comparison

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture
def captured(monkeypatch):
    """The figures passed to ``flexarm.plots.save_figure`` during the test (saved as usual)."""
    figs = []
    original = flexarm.plots.save_figure

    def capture(fig, path, *args, **kw):
        figs.append(fig)
        return original(fig, path, *args, **kw)

    monkeypatch.setattr(flexarm.plots, "save_figure", capture)
    return figs


@pytest.fixture(scope="module")
def study():
    sc = Scenario.from_toml(EXAMPLES / "seed000_pulse_short.toml")
    return reduction_study(sc, modes=[3], keep=[1], methods=["auto"], reference_modes=5, repeats=1, t_end=0.2)


def _log_axes(fig):
    return [ax for ax in fig.axes if ax.get_yscale() == "log"]


def _error_lines(ax):
    return {ln.get_label(): ln for ln in ax.get_lines()}


class _Resampled:
    """A result seen at every other output time (only the accessors the plots use)."""

    def __init__(self, res):
        self._res = res
        self.t = res.t[::2]

    def tip_deflection(self, link):
        return self._res.tip_deflection(link)[::2]


def test_seed_figure_error_panel_is_log_and_plots_the_pointwise_error(study, captured, tmp_path):
    out = study.plot_seed_figure(tmp_path / "tip.png")
    assert out.read_bytes()[:8] == PNG
    (fig,) = captured
    overlay = [ax for ax in fig.axes if ax.get_yscale() == "linear"]
    (err_ax,) = _log_axes(fig)
    assert len(overlay) == 1
    assert overlay[0].get_shared_x_axes().joined(overlay[0], err_ax)
    # the overlay keeps the reference, drawn wider than every model
    ref_line = [ln for ln in overlay[0].get_lines() if ln.get_label().startswith("reference")]
    assert len(ref_line) == 1
    assert all(ref_line[0].get_linewidth() > ln.get_linewidth() for ln in overlay[0].get_lines()
               if ln is not ref_line[0])
    # one error line per successful case sharing the reference's output times, labelled, in the legend
    cases = [c for c in study.cases if c.success and np.array_equal(c.result.t, study.reference.t)]
    assert len(cases) == len(study.cases) == 5
    lines = _error_lines(err_ax)
    assert sorted(lines) == sorted(c.label for c in cases)
    assert [t.get_text() for t in err_ax.get_legend().get_texts()] == [c.label for c in cases]
    assert "(mm)" in err_ax.get_ylabel() and "w_ref" in err_ax.get_ylabel()
    w_ref = study.reference.tip_deflection(study.link)
    for c in cases:
        expected = 1e3 * np.abs(c.result.tip_deflection(study.link) - w_ref)  # mm
        x, y = lines[c.label].get_data()
        np.testing.assert_array_equal(x, study.reference.t)
        finite = np.isfinite(y)
        # masked only where the error is not resolved (exact zero at t = 0), never plotted as <= 0
        assert finite.sum() >= expected.size - 1
        assert np.all(expected[~finite] <= 1e-16 * 1e3 * np.ptp(w_ref))
        # equal up to the round-off of differencing mm-scaled signals (1e-17 mm here)
        np.testing.assert_allclose(y[finite], expected[finite], rtol=1e-9, atol=1e-12 * np.max(np.abs(1e3 * w_ref)))
        assert np.all(y[finite] > 0)
        # the overlay draws the same case in the same colour
        same = [ln for ln in overlay[0].get_lines() if ln.get_color() == lines[c.label].get_color()
                and ln.get_linestyle() == lines[c.label].get_linestyle()]
        assert same and np.allclose(same[0].get_ydata(), 1e3 * c.result.tip_deflection(study.link))
    # the full TGM(3) is orders of magnitude closer to TGM(5) than the 1-mode models
    assert np.nanmax(lines["TGM(3)"].get_ydata()) < 0.1 * np.nanmin(
        [np.nanmax(lines[c.label].get_ydata()) for c in cases if c.k == 1])


def test_seed_figure_leaves_out_failed_and_resampled_cases(study, captured, tmp_path):
    cases = list(study.cases)
    cases[1] = dataclasses.replace(cases[1], success=False, message="failed on purpose")
    cases[2] = dataclasses.replace(cases[2], result=_Resampled(cases[2].result))
    other = dataclasses.replace(study, cases=cases)
    other.plot_seed_figure(tmp_path / "tip.png")
    (err_ax,) = _log_axes(captured[-1])
    assert sorted(_error_lines(err_ax)) == sorted(c.label for i, c in enumerate(cases) if i not in (1, 2))


def test_error_cost_has_one_legend_entry_per_case_and_log_axes(study, captured, tmp_path):
    out = study.plot_error_cost(tmp_path / "ec.png")
    assert out.read_bytes()[:8] == PNG
    (fig,) = captured
    axes = [ax for ax in fig.axes if ax.get_xscale() == "log" and ax.get_yscale() == "log"]
    assert len(axes) == 2
    ax_tip, ax_strain = axes
    legends = [ax.get_legend() for ax in axes if ax.get_legend() is not None]
    assert len(legends) == 1
    texts = [t.get_text() for t in legends[0].get_texts()]
    assert texts == [c.label for c in study.cases]  # one entry per case, no piled-up text labels
    assert not any(ax.texts for ax in axes)
    markers = {h.get_marker() for h in legends[0].legend_handles}
    assert len(markers) == len({c.kind for c in study.cases}) == 5  # a marker per kind of model
    for ax in axes:
        assert ax.get_xlabel() == "wall time per run (s)"
        assert "RMS error" in ax.get_ylabel()
    for ax, attr in ((ax_tip, "tip_rms"), (ax_strain, "strain_rms")):
        points = sorted((float(ln.get_xdata()[0]), float(ln.get_ydata()[0])) for ln in ax.get_lines())
        expected = sorted((max(c.wall, 1e-5), getattr(c, attr)) for c in study.cases)
        np.testing.assert_allclose(points, expected, rtol=1e-12)


def test_error_cost_lists_cases_without_an_error(study, captured, tmp_path):
    cases = list(study.cases)
    cases[3] = dataclasses.replace(cases[3], success=False, tip_rms=np.nan, strain_rms=np.nan,
                                   message="stopped after 1 s of wall time at t = 0.1 s")
    dataclasses.replace(study, cases=cases).plot_error_cost(tmp_path / "ec.png")
    fig = captured[-1]
    legend = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None][0]
    assert [t.get_text() for t in legend.get_texts()] == [c.label for i, c in enumerate(cases) if i != 3]
    assert f"not shown (failed, stopped or no error): {cases[3].label}" in fig.get_suptitle()


# ------------------------------------------------------------------------------------ Exudyn comparison


class _FakeRun:
    """The accessors of a flexarm result that the comparison plot reads."""

    def __init__(self, t, theta, tip):
        self.t, self.theta, self._tip = t, theta, tip

    def tip_deflection(self, link):
        assert link == 2
        return self._tip


@pytest.fixture
def comparison():
    t = np.linspace(0.0, 0.5, 51)
    theta = np.vstack([0.3 * t**2, 0.1 * np.sin(4 * t)])
    tip = 1e-3 * np.sin(20 * t)
    peer = PeerResult(t=t, theta=theta, tip_deflection=tip[None, :], flexible_links=[2], wall_time=0.1,
                      settings={"n_elements": 4, "step": 1e-3})
    runs = {1: _FakeRun(t, theta + 1e-4 * t, tip * 1.05),
            3: _FakeRun(t[::2], theta[:, ::2] - 2e-5 * np.cos(t[::2]), tip[::2] + 1e-6)}
    return Comparison(scenario="synthetic", peer=peer, flexarm=runs)


def test_comparison_plot_has_a_difference_panel_below_each_overlay(comparison, captured, tmp_path):
    out = plot_comparison(comparison, tmp_path / "cmp.png")
    assert out.read_bytes()[:8] == PNG
    (fig,) = captured
    axes = fig.axes[:6]  # w_tip 2, θ1, θ2: overlay and difference each
    assert len(fig.axes) == 6
    p = comparison.peer
    # largest differences: w 5e-5 m (reads 0.05 mm: shown in µm), θ 5e-5 rad (shown in µrad)
    signals = [(p.tip(2), lambda r: r.tip_deflection(2), 1e3, "(mm)", "(µm)"),
               (p.theta[0], lambda r: r.theta[0], 1.0, "(rad)", "(µrad)"),
               (p.theta[1], lambda r: r.theta[1], 1.0, "(rad)", "(µrad)")]
    for n, (ref, get, scale, unit, dunit) in enumerate(signals):
        over, diff = axes[2 * n], axes[2 * n + 1]
        assert over.get_shared_x_axes().joined(over, diff)
        assert over.get_ylabel().endswith(unit)
        assert "flexarm − Exudyn" in diff.get_ylabel() and diff.get_ylabel().endswith(dunit)
        dscale = 1e6
        lines = {ln.get_label(): ln for ln in diff.get_lines() if not ln.get_label().startswith("_")}
        assert sorted(lines) == ["1 mode", "3 modes"]  # one per mode count compared
        for m, run in comparison.flexarm.items():
            name = "1 mode" if m == 1 else f"{m} modes"
            x, y = lines[name].get_data()
            np.testing.assert_array_equal(x, run.t)
            expected = dscale * (get(run) - np.interp(run.t, p.t, ref))
            np.testing.assert_allclose(y, expected, rtol=1e-12, atol=1e-15)
            # the overlay's flexarm curve has the difference panel's colour
            over_line = [ln for ln in over.get_lines() if ln.get_label() == f"flexarm, {name}"][0]
            assert over_line.get_color() == lines[name].get_color()
            np.testing.assert_allclose(over_line.get_ydata(), scale * get(run))
    assert axes[-1].get_xlabel() == "t (s)"


# --------------------------------------------------------------------------- simulation figures


def test_envelope_bounds_every_sample_of_its_bin():
    t = np.linspace(0.0, 10.0, 5001)
    y = np.sin(2 * np.pi * 7 * t) * t
    tm, lo, hi = flexarm.plots.envelope(t, y, bins=50)
    edges = np.linspace(0, t.size, 51).astype(int)
    for b in range(50):
        seg = y[edges[b]:edges[b + 1]]
        assert lo[b] == seg.min() and hi[b] == seg.max()
        assert t[edges[b]] <= tm[b] <= t[edges[b + 1] - 1]


def test_long_runs_are_drawn_as_an_envelope_with_the_limit_marked(captured, tmp_path):
    sc = Scenario.from_toml(EXAMPLES / "seed000_constant_torque.toml")  # 20 s, grows past |w|/L = 0.05
    with pytest.warns(RuntimeWarning, match="small-deflection limit"):
        res = sc.run()
    flexarm.plots.plot_tip_deflection(res, tmp_path / "tip.png")
    ax = captured[-1].axes[0]
    assert len(ax.collections) == 1  # the min–max band instead of ~100 overlaid cycles
    band = ax.collections[0].get_paths()[0].vertices
    w = 1e3 * res.tip_deflection(2)
    assert band[:, 1].max() == pytest.approx(w.max()) and band[:, 1].min() == pytest.approx(w.min())
    limit = 1e3 * 0.05 * 0.30
    levels = sorted(ln.get_ydata()[0] for ln in ax.get_lines() if ln.get_linestyle() == ":")
    assert levels == pytest.approx([-limit, limit])
    first = float(res.t[np.argmax(np.abs(w) > limit)])
    crossing = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
    assert len(crossing) == 1 and crossing[0].get_xdata()[0] == pytest.approx(first)


def test_a_short_run_is_drawn_as_it_is(captured, tmp_path):
    sc = Scenario.from_toml(EXAMPLES / "seed000_pulse_short.toml")
    res = sc.run()
    flexarm.plots.plot_tip_deflection(res, tmp_path / "tip.png")
    ax = captured[-1].axes[0]
    assert not ax.collections and len(ax.get_lines()) == 1  # within the limit: no limit lines
    np.testing.assert_array_equal(ax.get_lines()[0].get_ydata(), 1e3 * res.tip_deflection(2))


def test_pd_runs_draw_the_setpoint(captured, tmp_path):
    sc = Scenario.from_toml(EXAMPLES / "seed000_pd_move.toml")
    res = sc.run()
    flexarm.plots.plot_joints(res, tmp_path / "joints.png")
    lines = {ln.get_label(): ln for ln in captured[-1].axes[0].get_lines()}
    for i in (1, 2):
        np.testing.assert_array_equal(lines[f"θ{i} setpoint"].get_ydata(), res.outputs[f"theta_ref_{i}"])
        assert lines[f"θ{i} setpoint"].get_color() == lines[f"θ{i}"].get_color()
    assert res.outputs["theta_ref_2"][-1] == pytest.approx(0.8)


def test_snapshots_are_one_stroboscopic_panel_with_the_peak_deflection(captured, tmp_path):
    res = Scenario.from_toml(EXAMPLES / "seed000_pulse_short.toml").run()
    flexarm.plots.plot_snapshots(res, tmp_path / "snap.png", count=8)
    (ax,) = captured[-1].axes
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)" and "deflection ×" in ax.get_title()
    idx = flexarm.plots.motion_instants(res, 8)
    w = np.abs(res.tip_deflection(2))
    assert int(np.argmax(w)) in idx and idx[0] == 0 and idx[-1] == res.t.size - 1
    assert np.ptp(np.diff(res.t[idx])) > 0.1 * (res.t[-1] - res.t[0]) / len(idx)  # not evenly spaced in time
    red = [ln for ln in ax.get_lines() if ln.get_color() == "tab:red" and len(ln.get_xdata()) > 2]
    assert red and "peak deflection" in ax.get_legend().get_texts()[0].get_text()


def test_the_pendulum_snapshots_catch_its_sag(captured, tmp_path):
    """The exact-beam pendulum swings with a 10 % sag: an even spacing that equals the vibration period
    would catch w ≈ 0 every time; instants along the motion include the peak."""
    res = Scenario.from_toml(EXAMPLES / "flexible_pendulum.toml").run()
    idx = flexarm.plots.motion_instants(res, 8)
    w = np.abs(res.tip_deflection(res.flexible_links[-1]))
    assert w[idx].max() == pytest.approx(w.max())
    assert np.count_nonzero(w[idx] > 0.3 * w.max()) >= 3


def test_the_exact_beam_draws_no_small_deflection_limit(captured, tmp_path):
    sc = Scenario.from_toml(EXAMPLES / "flexible_pendulum.toml")  # exact beam, sags well past |w|/L = 0.05
    res = sc.run()
    assert res.max_deflection_ratio > 0.05 and res.physical.arm.beam_kinematics == "exact"
    flexarm.plots.plot_tip_deflection(res, tmp_path / "tip.png")
    ax = captured[-1].axes[0]
    assert not [ln for ln in ax.get_lines() if ln.get_linestyle() in (":", "--")]
    assert all("limit" not in t.get_text() for t in ax.get_legend().get_texts())


def test_torques_keep_equal_joints_visible_and_an_unforced_run_says_so(captured, tmp_path):
    res = Scenario.from_toml(EXAMPLES / "seed000_pulse_short.toml").run()  # τ1 = τ2 = 0.412 N m pulses
    np.testing.assert_array_equal(res.tau[0], res.tau[1])
    flexarm.plots.plot_torques(res, tmp_path / "tau.png")
    lines = captured[-1].axes[0].get_lines()
    assert [ln.get_linestyle() for ln in lines] == ["-", "--"]
    np.testing.assert_array_equal(lines[1].get_ydata(), res.tau[1])
    from flexarm import Model, simulate

    free = simulate(Model(res.physical.arm), (0.0, 0.05), None)
    flexarm.plots.plot_torques(free, tmp_path / "none.png")
    ax = captured[-1].axes[0]
    assert not ax.get_lines() and "no input" in ax.texts[0].get_text()


def test_linear_figures_show_units_readable_models_and_every_retained_mode(captured, tmp_path):
    from flexarm.analysis import linearize
    from flexarm.studies.linear import linear_plots

    sc = Scenario.from_toml(EXAMPLES / "seed000_pulse_realtime.toml")  # AIM(1 of 3)
    model = sc.model()
    lm = linearize(model, [0.0, 0.0], outputs=sc.output_map(model))
    linear_plots(sc, model, lm, tmp_path)
    theta, payload, bode = captured[-3:]
    # a panel per mode, linear axes: the first mode's 15.4 → 13.6 Hz change spans the panel
    assert len(theta.axes) == 3 and all(a.get_yscale() == "linear" for a in theta.axes)
    first = {ln.get_label(): ln.get_ydata() for ln in theta.axes[0].get_lines()}
    assert set(first) == {"AIM 1 of 3", "full, 3 modes", "clamped link"}
    full0 = linearize(model.full, [0.0, 0.0]).frequencies_hz
    assert first["full, 3 modes"][0] == pytest.approx(full0[0], rel=1e-9)
    assert first["full, 3 modes"].max() - first["full, 3 modes"].min() > 1.5  # Hz, over θ2 ∈ [0, π]
    # the payload curves: smooth, both models
    assert {ln.get_label() for ln in payload.axes[0].get_lines()} == {"AIM 1 of 3", "full, 3 modes"}
    assert len(payload.axes[0].get_lines()[0].get_xdata()) >= 41
    # Bode: |H| with units, up to beyond the highest retained mode (650 Hz)
    mag = bode.axes[0]
    assert mag.get_ylabel() == "|H| (m/(N m))" and bode.axes[1].get_ylabel() == "|H| (rad/(N m))"
    assert mag.get_lines()[0].get_xdata().max() >= 1.5 * full0[-1] * 0.999
    assert [t.get_text() for t in mag.get_legend().get_texts()] == ["AIM 1 of 3", "full, 3 modes"]


def test_control_figure_has_the_reference_the_torques_and_the_unshaped_move(captured, tmp_path):
    from flexarm.control.experiment import run_controller

    rep = run_controller(Scenario.from_toml(EXAMPLES / "seed000_shaped_move.toml"))
    flexarm.plots.plot_control(rep, tmp_path / "control.png")
    fig = captured[-1]
    lines = {ln.get_label(): ln for ax in fig.axes for ln in ax.get_lines()}
    np.testing.assert_array_equal(lines["τ1 PD"].get_ydata(), rep.result.tau[0])
    ref, plain = lines["θ1 reference"].get_ydata(), lines["θ1 reference before shaping"].get_ydata()
    assert ref[-1] == pytest.approx(0.5) and plain[-1] == pytest.approx(0.5)
    # the shaped move lags the unshaped one by about half the shaper's length, and both end at the target
    t = rep.result.t
    half = lambda y: t[np.argmax(y >= 0.25)]  # noqa: E731
    assert half(ref) - half(plain) == pytest.approx(rep.info["shaper"]["times"][-1] / 2, rel=0.3)
    assert fig.axes[1].get_ylabel() == "torque (N m)"


def test_simulate_plots_the_scenarios_sensors_in_their_units(captured, tmp_path):
    res = Scenario.from_toml(EXAMPLES / "seed000_pd_move.toml").run()
    assert res.sensor_labels
    written = flexarm.plots.plot_simulation(res, tmp_path)
    assert written[-1].name == "sensors.png"
    fig = captured[-1]
    labels = {ln.get_label(): (ax.get_ylabel(), ln) for ax in fig.axes for ln in ax.get_lines()}
    assert set(labels) == set(res.sensor_labels)
    for name, (unit, line) in labels.items():
        assert unit == (res.units[name] or "—")
        np.testing.assert_array_equal(line.get_ydata(), res.outputs[name])


def _grid_dataset(extra: bool = False):
    import json as _json

    import xarray as xr

    mass, ei = np.array([0.3, 0.5, 0.7]), np.array([20.0, 26.0])
    coords = {"link2.tip_mass": mass, "link2.EI": ei}
    dims = ["link2.tip_mass", "link2.EI"]
    shape = (3, 2)
    if extra:
        coords["initial.theta_2"] = np.array([0.0, 0.5])
        dims.append("initial.theta_2")
        shape = (3, 2, 2)
    peak = np.arange(np.prod(shape), dtype=float).reshape(shape) * 1e-4 + 1e-4
    status = np.zeros(shape, dtype=np.int8)
    status[1, 0, ...] = 1
    peak[1, 0, ...] = np.nan
    return xr.Dataset({"peak_tip": (dims, peak, {"units": "m"}), "status": (dims, status)}, coords=coords,
                      attrs={"parameters": _json.dumps(dims)})


def test_sweep_heat_map_has_units_mm_failed_cells_and_grid_cells(captured, tmp_path):
    ds = _grid_dataset()
    flexarm.plots.plot_sweep(ds, "peak_tip", tmp_path / "s.png")
    fig = captured[-1]
    ax = fig.axes[0]
    assert ax.get_xlabel() == "link2.tip_mass (kg)" and ax.get_ylabel() == "link2.EI (N m^2)"
    assert fig.axes[1].get_ylabel() == "peak_tip (mm)"
    mesh = ax.collections[0]
    np.testing.assert_allclose(np.ma.filled(mesh.get_array(), np.nan).reshape(2, 3), 1e3 * ds["peak_tip"].values.T)
    failed = [ln for ln in ax.get_lines() if ln.get_label() == "failed"][0]
    assert list(failed.get_xdata()) == [0.5] and list(failed.get_ydata()) == [20.0]
    assert list(ax.get_xticks()) == [0.3, 0.5, 0.7]
    assert "sweep of link2.tip_mass × link2.EI" in ax.get_title()


def test_a_three_parameter_sweep_names_its_slice(captured, tmp_path):
    flexarm.plots.plot_sweep(_grid_dataset(extra=True), "peak_tip", tmp_path / "s.png")
    assert "at initial.theta_2 = 0 (1 of 2)" in captured[-1].axes[0].get_title()
