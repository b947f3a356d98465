"""Sweeps on Dask: equal to single runs, failures recorded, kill -9 and resume, the payload study."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from flexarm.scenario import Scenario
from flexarm.studies.payload import payload_study
from flexarm.sweep.run import SweepError, SweepSpec, _evaluate_closed_loop, case_values, open as open_sweep, run_sweep

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
REALTIME = EXAMPLES / "seed000_pulse_realtime.toml"


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    c = LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=":0")
    yield c
    c.close()


def _spec(axes, names, metrics=("peak_tip", "f1"), batch=3):
    values, sampling = case_values(axes)
    return SweepSpec(names=tuple(names), values=values, metrics=tuple(metrics), grid=tuple(axes), sampling=sampling,
                     batch=batch)


def _short(tmp_path: Path, t_end: float = 2.0) -> Path:
    path = tmp_path / "short.toml"
    path.write_text(REALTIME.read_text().replace("t_end = 20.0", f"t_end = {t_end}"))
    assert f"t_end = {t_end}" in path.read_text()
    return path


def test_cases_equal_single_runs_and_failures_are_recorded(tmp_path, cluster):
    scenario = _short(tmp_path)
    # a value outside its field's range is refused before any case runs (the CLI's check, in the library too)
    with pytest.raises(ValueError, match=r"link2.EI = -1 is not allowed; expected > 0"):
        run_sweep(scenario, _spec([np.array([0.3]), np.array([-1.0, 24.0])], ["link2.tip_mass", "link2.EI"]),
                  tmp_path / "bad.zarr", scheduler=cluster.scheduler_address)
    assert not (tmp_path / "bad.zarr").exists() and not (tmp_path / "bad.zarr.partial").exists()
    # a case whose run fails (a link so soft that it diverges) is recorded, and the others go on
    axes = [np.array([0.3, 0.5]), np.array([0.0005, 24.0, 28.0])]
    summary = run_sweep(scenario, _spec(axes, ["link2.tip_mass", "link2.EI"]), tmp_path / "run.zarr",
                        scheduler=cluster.scheduler_address)
    ds = open_sweep(tmp_path / "run.zarr")
    assert summary["failed"] == 2 and ds["status"].sum() == 2
    failures = json.loads(ds.attrs["failures"])
    assert len(failures) == 2 and all(m for m in failures.values())
    assert np.all(np.isnan(ds["peak_tip"].sel({"link2.EI": 0.0005}).values))
    for mass, ei in ((0.3, 24.0), (0.5, 28.0)):  # a single run of the same parameters, its file edited by hand
        text = scenario.read_text().replace("tip_mass = 0.5          # payload (kg)", f"tip_mass = {mass}")
        text = text.replace("EI = 26.055", f"EI = {ei}")
        (tmp_path / "one.toml").write_text(text)
        res = Scenario.from_toml(tmp_path / "one.toml").run()
        peak = float(np.max(np.abs(res.tip_deflection(2))))
        assert ds["peak_tip"].sel({"link2.tip_mass": mass, "link2.EI": ei}).item() == peak
    assert ds.attrs["scenario_toml"] == scenario.read_text() and ds["peak_tip"].attrs["units"] == "m"
    assert (ds["link2.tip_mass"].attrs["units"], ds["link2.EI"].attrs["units"]) == ("kg", "N m^2")


def test_a_changed_scenario_does_not_resume_into_the_old_store(tmp_path, cluster):
    scenario = _short(tmp_path)
    spec = _spec([np.array([0.3, 0.4])], ["link2.tip_mass"])
    run_sweep(scenario, spec, tmp_path / "run.zarr", scheduler=cluster.scheduler_address)
    assert run_sweep(scenario, spec, tmp_path / "run.zarr", scheduler=cluster.scheduler_address)["computed"] == 0
    scenario.write_text(scenario.read_text().replace("kelvin_voigt = 1e-3", "kelvin_voigt = 2e-3"))
    with pytest.raises(SweepError, match="holds another sweep"):
        run_sweep(scenario, spec, tmp_path / "run.zarr", scheduler=cluster.scheduler_address)


def test_kill_9_then_the_same_command_resumes_to_the_same_dataset(tmp_path, cluster):
    import xarray as xr

    scenario = _short(tmp_path, t_end=20.0)
    out = tmp_path / "run.zarr"
    cmd = [sys.executable, "-m", "flexarm.cli", "sweep", str(scenario), "--vary", "link2.tip_mass=0.3:0.6:40",
           "--vary", "link2.EI=24,28", "--metrics", "peak_tip,final_tip", "--out", str(out), "--batch", "1",
           "--workers", "2", "-q"]
    proc = subprocess.Popen(cmd, cwd=ROOT, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    batches = Path(str(out) + ".partial") / "batches"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(batches.glob("*.npz"))) < 15:
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done_before = len(list(batches.glob("*.npz")))
    assert 15 <= done_before < 80 and not out.exists()
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "resumed" in res.stdout and f"{80 - done_before} computed now" in res.stdout.replace("\n", " ")
    again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)  # a finished sweep: nothing to do
    text = " ".join(again.stdout.split())
    assert again.returncode == 0 and "80 cases: already complete" in text and "0 failed" in text, again.stdout
    assert "None" not in text
    whole = tmp_path / "whole.zarr"
    axes = [np.linspace(0.3, 0.6, 40), np.array([24.0, 28.0])]
    run_sweep(scenario, _spec(axes, ["link2.tip_mass", "link2.EI"], ("peak_tip", "final_tip"), batch=7), whole,
              scheduler=cluster.scheduler_address)
    xr.testing.assert_identical(open_sweep(out), open_sweep(whole))


def test_the_payload_study_as_a_sweep(tmp_path, cluster):
    arm_file = EXAMPLES / "seed002_two_flexible.toml"
    payloads = np.linspace(0.0, 0.5, 6)
    angles = np.linspace(0.0, 2 * np.pi, 9)
    run_sweep(arm_file, _spec([payloads, angles], ["link2.tip_mass", "initial.theta_2"], ("modes",), batch=6),
              tmp_path / "payload.zarr", scheduler=cluster.scheduler_address)
    ds = open_sweep(tmp_path / "payload.zarr")
    study = payload_study(Scenario.from_toml(arm_file).arm, payloads, n_angles=9)
    for j in study.links:
        for k in range(study.f_min[j].shape[1]):
            f = ds[f"f_{j}_{k + 1}"]
            np.testing.assert_allclose(f.min("initial.theta_2").values, study.f_min[j][:, k], rtol=1e-12)
            np.testing.assert_allclose(f.max("initial.theta_2").values, study.f_max[j][:, k], rtol=1e-12)


def test_a_local_process_cluster_gives_the_same_results(tmp_path, cluster):
    import xarray as xr

    scenario = _short(tmp_path)
    spec = _spec([np.array([0.35, 0.45]), np.array([25.0])], ["link2.tip_mass", "link2.EI"])
    run_sweep(scenario, spec, tmp_path / "a.zarr", workers=2)  # its own LocalCluster of 2 processes
    run_sweep(scenario, spec, tmp_path / "b.zarr", scheduler=cluster.scheduler_address)
    xr.testing.assert_identical(open_sweep(tmp_path / "a.zarr"), open_sweep(tmp_path / "b.zarr"))


def test_the_sweeps_own_workers_keep_one_blas_thread_and_glibcs_adaptive_malloc():
    """Dask's nannies set MALLOC_TRIM_THRESHOLD_, which turns off glibc's adaptive mmap threshold (every array
    above 128 kB is then mapped afresh); the sweep's own cluster leaves it out and keeps the rest."""
    from flexarm.sweep.run import _worker_environ

    env = _worker_environ()
    assert "MALLOC_TRIM_THRESHOLD_" not in env
    assert str(env["OPENBLAS_NUM_THREADS"]) == "1" and str(env["OMP_NUM_THREADS"]) == "1"


def test_sweep_refuses_a_misspelled_field_and_values_out_of_range_before_it_starts(tmp_path):
    """The messages name --vary (not --fit) and the value given; every value is checked against the registry's
    range before a worker starts, so nothing is written."""
    from typer.testing import CliRunner

    from flexarm.cli import app

    out = tmp_path / "s.zarr"
    res = CliRunner().invoke(app, ["sweep", str(REALTIME), "--vary", "link2.ei=22:30:3", "--out", str(out)])
    assert res.exit_code == 2 and "--vary 'link2.ei'" in res.output and "--fit" not in res.output
    res = CliRunner().invoke(app, ["sweep", str(REALTIME), "--vary", "link2.EI=-1,0,26", "--out", str(out)])
    assert res.exit_code == 2 and "--vary link2.EI = -1 is not allowed; expected > 0 (N m^2)" in " ".join(res.output.split())
    res = CliRunner().invoke(app, ["sweep", str(REALTIME), "--vary", "link2.tip_mass=0.5,-0.1", "--out", str(out)])
    assert res.exit_code == 2 and "link2.tip_mass = -0.1 is not allowed; expected >= 0 (kg)" in " ".join(res.output.split())
    res = CliRunner().invoke(app, ["sweep", str(REALTIME), "--vary", "tip_mass=0.3:0.7:5", "--out", str(out)])
    assert res.exit_code == 2 and ("expected link<i>.<field> (e.g. link2.EI), arm.gravity or initial.theta_<joint>"
                                   in " ".join(res.output.split()))
    import warnings

    from flexarm.sweep.run import parse_vary

    for text in ("link2.EI=inf:30:3", "link2.EI=1e400:1e401:2", "link2.EI=22,nan", "link2.EI=-1e308:1e308:3"):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with pytest.raises(SweepError, match=r"the values must be finite"):
                parse_vary(text)
    # a sweep of more cases than flexarm takes (sweep.MAX_CASES, 10⁷) is refused at once, whole or per parameter
    res = CliRunner().invoke(app, ["sweep", str(REALTIME), "--vary", "link2.EI=20:30:100000000", "--out", str(out)])
    assert res.exit_code == 2 and "(1 <= count <= 10,000,000)" in res.output
    res = CliRunner().invoke(app, ["sweep", str(REALTIME), "--vary", "link2.EI=20:30:10000", "--vary",
                                   "link2.tip_mass=0.1:1:10000", "--out", str(out)])
    assert res.exit_code == 2 and "the grid has 100,000,000 cases; at most 10,000,000" in " ".join(res.output.split())
    # the help lists every metric the sweep takes (it had left the closed loop's out)
    from flexarm.sweep.run import METRICS

    text = " ".join(CliRunner().invoke(app, ["sweep", "--help"], terminal_width=200).output.split())
    assert all(m in text for m in METRICS)
    # ranges whose values repeat, or of one value between two; a parameter given twice
    for vary, message in (("link2.EI=22:22:3", "the values repeat (22, 22, 22)"),
                          ("link2.EI=22:22:100000", "the values repeat (22, 22, 22, 22, 22, 22, …)"),
                          ("link2.EI=22:30:1", "a range of count 1 between two values is ambiguous"),
                          ("link2.EI=22,24,22", "the values repeat")):
        res = CliRunner().invoke(app, ["sweep", str(REALTIME), "--vary", vary, "--out", str(out)])
        assert res.exit_code == 2 and message in " ".join(res.output.split()), vary
    res = CliRunner().invoke(app, ["sweep", str(REALTIME), "--vary", "initial.theta_2=0,1", "--vary",
                                   "initial.theta_2=0.5,1.5", "--metrics", "f1", "--out", str(out)])
    assert res.exit_code == 2 and "a parameter is named twice (initial.theta_2)" in " ".join(res.output.split())
    # a controller a sweep does not run (it had given the arm without torques: every metric 0)
    res = CliRunner().invoke(app, ["sweep", str(EXAMPLES / "seed000_shaped_move.toml"), "--vary",
                                   "link2.tip_mass=0.4,0.6", "--metrics", "peak_tip", "--out", str(out)])
    assert res.exit_code == 2 and "[controller] type = 'pd': a sweep runs an lqr or lqg design" in \
        " ".join(res.output.split())
    from flexarm.sweep.run import check_spec  # (its frequencies need no run: those it gives)

    check_spec(Scenario.from_toml(EXAMPLES / "seed000_shaped_move.toml"),
               _spec([np.array([0.4, 0.6])], ["link2.tip_mass"], ("f1", "modes")))
    # a Latin hypercube samples ranges, not lists; a seed without a sample seeds nothing
    res = CliRunner().invoke(app, ["sweep", str(REALTIME), "--vary", "link2.EI=20,30", "--sample", "lhs:4", "--out",
                                   str(out)])
    assert res.exit_code == 2 and "--vary 'link2.EI=20,30': --sample lhs:N samples each parameter's range" in \
        " ".join(res.output.split())
    res = CliRunner().invoke(app, ["sweep", str(REALTIME), "--vary", "link2.EI=20:30:3", "--seed", "5", "--out",
                                   str(out)])
    assert res.exit_code == 2 and "--seed 5: it seeds --sample, which is not given" in " ".join(res.output.split())
    # a scheduler that is not one: named, and no partial store left behind; --workers beside it is contradictory
    res = CliRunner().invoke(app, ["sweep", str(REALTIME), "--vary", "link2.EI=20:30:3", "--scheduler", "notanaddr",
                                   "--out", str(out)])
    assert res.exit_code == 2 and "--scheduler 'notanaddr': no Dask scheduler to connect to" in res.output
    assert not Path(str(out) + ".partial").exists()
    res = CliRunner().invoke(app, ["sweep", str(REALTIME), "--vary", "link2.EI=20:30:3", "--scheduler",
                                   "tcp://127.0.0.1:8786", "--workers", "2", "--out", str(out)])
    assert res.exit_code == 2 and "--workers sets the workers of the sweep's own local cluster" in res.output
    assert not out.exists()


def test_a_robustness_sweep_runs_the_nominal_design_on_each_plant(tmp_path, cluster):
    """With an lqr [controller] every case runs the design made on the nominal arm: a case at the nominal
    parameters equals `flexarm control` on the file, the others differ, and the linear stability agrees with the
    closed-loop poles of the case's plant."""
    from flexarm.control.experiment import linear_stability_margin, make_design, run_controller

    text = (EXAMPLES / "seed000_lqr.toml").read_text().replace("plant_modes = 10", "plant_modes = 3\nt_end = 2.0")
    path = tmp_path / "lqr.toml"
    path.write_text(text)
    axes = [np.array([0.5, 1.2]), np.array([26.055, 20.0])]
    metrics = ("stable", "settling_time", "overshoot", "peak_tip", "vibration_settling")
    run_sweep(path, _spec(axes, ["link2.tip_mass", "link2.EI"], metrics, batch=2), tmp_path / "r.zarr",
              scheduler=cluster.scheduler_address)
    ds = open_sweep(tmp_path / "r.zarr")
    assert int(ds["status"].sum()) == 0 and np.all(ds["stable"].values == 1.0)
    sc = Scenario.from_toml(path)
    nominal = run_controller(sc)
    cell = {m: ds[m].sel({"link2.tip_mass": 0.5, "link2.EI": 26.055}).item() for m in metrics}
    assert cell["peak_tip"] == nominal.metrics["tip_2"]["peak_m"]
    assert cell["overshoot"] == max(nominal.metrics[f"joint_{i}"]["overshoot_percent"] for i in (1, 2))
    assert cell["vibration_settling"] == nominal.metrics["tip_2"]["vibration_settling_time_s"]
    heavy = ds["peak_tip"].sel({"link2.tip_mass": 1.2, "link2.EI": 20.0}).item()
    assert heavy > 1.2 * cell["peak_tip"]  # a heavier payload on a softer link bends more under the same design
    # the design is the nominal one: far off the nominal arm it stays the same matrices
    design = make_design(sc)
    from flexarm import Model

    margin = linear_stability_margin(Model(sc.arm.with_modes(3)), design, [0.3, 0.3])
    assert margin < 0 and margin == pytest.approx(max(p.real for p in nominal.info["design_poles"]), rel=0.5)


@pytest.mark.parametrize("example", ["seed000_lqr.toml", "seed000_lqg.toml"])
def test_a_sampled_design_is_stable_as_its_sampled_loop_is(example):
    """`stable` of a sampled design is the discrete loop's: the plant under a zero-order hold and the controller's
    c2d, against python-control's own discrete feedback of the same systems; at 20 ms the seed LQR's sampled loop
    is unstable although its continuous loop is not, and the simulated loop diverges."""
    import control

    from flexarm import Model
    from flexarm.analysis import linearize
    from flexarm.control.experiment import linear_stability_margin, make_design

    sc = Scenario.from_toml(EXAMPLES / example)
    design = make_design(sc)
    plant = Model(sc.arm.with_modes(3))
    fb, ob = design.feedback, design.observer
    om = sc.output_map(plant)
    lp = linearize(plant, sc.controller.target, outputs=om, signals=[] if ob is None else list(ob.measurements))
    sel = [lp.state_labels.index(x) for x in fb.state_labels]
    Kp = np.zeros((fb.K.shape[0], lp.A.shape[0]))
    Kp[:, sel] = fb.K
    n = lp.A.shape[0]
    for T in (0.002, 0.01, 0.02):
        margin = linear_stability_margin(plant, design, sc.controller.target, outputs=om, sample_time=T)
        if ob is None:  # u = −K x: the plant's measured state
            loop = control.feedback(control.c2d(control.ss(lp.A, lp.B, np.eye(n), 0), T), control.ss([], [], [], -Kp, T),
                                    sign=1)
        else:
            Gp = lp.C[[lp.output_labels.index(m) for m in ob.measurements]]
            Ao = ob.design.A - ob.design.B @ fb.K - ob.L @ ob.Cm
            ctrl = control.c2d(control.ss(Ao, ob.L, -fb.K, 0), T, method=design.method)
            loop = control.feedback(control.c2d(control.ss(lp.A, lp.B, Gp, 0), T), ctrl, sign=1)
        assert margin == pytest.approx(np.log(np.max(np.abs(control.poles(loop)))) / T, rel=1e-9, abs=1e-9)
    continuous = linear_stability_margin(plant, design, sc.controller.target, outputs=om)
    assert continuous < 0
    assert linear_stability_margin(plant, design, sc.controller.target, outputs=om, sample_time=0.002) == pytest.approx(
        continuous, abs=0.05 * abs(continuous))  # fast sampling: the continuous loop's slowest pole
    if ob is None:
        assert linear_stability_margin(plant, design, sc.controller.target, outputs=om, sample_time=0.02) > 0
        cs = dataclasses.replace(sc.controller, sample_time=0.02, compare_pd=False, plant_modes=3)
        got = _evaluate_closed_loop(dataclasses.replace(sc, controller=cs), ["stable"], design)
        assert got == {"stable": 0.0}
        from flexarm.control.experiment import run_controller

        res = run_controller(dataclasses.replace(sc, controller=cs), design=design.to_discrete(0.02),
                             energies=False).result
        assert not res.success or np.max(np.abs(res.theta[0] - 0.3)) > 1.0  # the sampled loop does not hold the arm


def test_closed_loop_metrics_need_a_controller(tmp_path):
    from typer.testing import CliRunner

    from flexarm.cli import app

    res = CliRunner().invoke(app, ["sweep", str(REALTIME), "--vary", "link2.EI=20,30", "--metrics", "stable",
                                   "--out", str(tmp_path / "s.zarr")])
    assert res.exit_code == 2 and "closed-loop metrics need a scenario with an lqr or lqg [controller]" in res.output


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_stopped_sweep_says_what_it_kept_and_dask_stays_quiet(tmp_path, sig, code):
    """The signal goes to the process group, as a terminal's Ctrl-C does: the workers, started with SIGINT ignored,
    leave the stop to the sweep (each had printed a KeyboardInterrupt traceback)."""
    scenario = _short(tmp_path, t_end=2.0)
    out = tmp_path / "s.zarr"
    cmd = [sys.executable, "-m", "flexarm.cli", "sweep", str(scenario), "--vary", "link2.EI=20:30:200", "--metrics",
           "peak_tip", "--batch", "1", "--workers", "1", "--out", str(out), "-q"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            start_new_session=True)
    batches = out.with_name(out.name + ".partial") / "batches"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (batches.exists() and any(batches.glob("batch_*.npz"))):
        time.sleep(0.2)
    os.killpg(proc.pid, sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    kept = len(list(batches.glob("batch_*.npz")))
    assert kept >= 1 and f"stopped: interrupted: {kept} of 200 cases are kept in" in err
    assert "the same command resumes" in err
    assert "WARNING" not in err and "Traceback" not in err and "leaked" not in err, err


def test_ctrl_c_stops_a_library_sweep_at_a_landing_and_gives_its_handler_back(tmp_path, cluster):
    """In the main thread, run_sweep takes Ctrl-C as a stop between landings: the finished batches are kept, it raises
    SweepInterrupted, and the caller's handler is back afterwards; the same sweep then resumes to the end."""
    import threading

    from flexarm.sweep.run import SweepInterrupted

    scenario = _short(tmp_path, t_end=2.0)
    spec = _spec([np.linspace(20.0, 30.0, 60)], ["link2.EI"], ("peak_tip",), batch=1)
    out = tmp_path / "lib.zarr"
    batches = out.with_name(out.name + ".partial") / "batches"

    def interrupt():
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (batches.exists() and any(batches.glob("batch_*.npz"))):
            time.sleep(0.05)
        os.kill(os.getpid(), signal.SIGINT)

    before = signal.getsignal(signal.SIGINT)
    threading.Thread(target=interrupt, daemon=True).start()
    with pytest.raises(SweepInterrupted) as stopped:
        run_sweep(scenario, spec, out, scheduler=cluster.scheduler_address)
    assert signal.getsignal(signal.SIGINT) is before
    kept = len(list(batches.glob("batch_*.npz")))
    assert 1 <= stopped.value.kept == kept < 60 and not out.exists()
    part = open_sweep(out, partial=True)  # a look at what it kept: the rest NaN, status −1
    ran = part["status"].values == 0
    assert ran.sum() == kept and np.all(part["status"].values[~ran] == -1)
    assert np.all(np.isnan(part["peak_tip"].values[~ran])) and np.all(part["peak_tip"].values[ran] > 0)
    summary = run_sweep(scenario, spec, out, scheduler=cluster.scheduler_address)
    assert summary["resumed"] and summary["computed"] == 60 - kept and summary["failed"] == 0
    whole = open_sweep(out)
    assert np.array_equal(whole["peak_tip"].values[ran], part["peak_tip"].values[ran]) and np.all(whole["status"] == 0)


def test_a_library_sweep_is_checked_before_any_case_runs(tmp_path):
    """run_sweep checks its spec as the command line does: an unknown metric had been computed, written and then
    failed at assembly (KeyError), leaving a partial store; values of the wrong shape gave an IndexError."""
    scenario = _short(tmp_path)
    cases = [
        (SweepSpec(("link2.EI",), np.array([[26.0]]), ("peak_tipp",)), r"metrics \['peak_tipp'\] are not allowed"),
        (SweepSpec(("link2.EI", "link2.tip_mass"), np.array([[26.0]]), ("peak_tip",)),
         r"values of shape \(1, 1\) are not allowed; expected \(cases, 2\)"),
        (SweepSpec(("link2.EJ",), np.array([[26.0]]), ("peak_tip",)), r"link2.EJ"),
        (SweepSpec(("link2.EI",), np.array([[26.0]]), ("stable",)), r"closed-loop metrics need"),
    ]
    # a grid whose values are not its C-order points (here in F order): the store would label the cases wrongly
    m, e = np.array([0.3, 0.7]), np.array([22.0, 30.0])
    f_order = np.column_stack([v.ravel(order="F") for v in np.meshgrid(m, e, indexing="ij")])
    for values in (f_order, case_values([m, e])[0][:3]):
        cases.append((SweepSpec(("link2.tip_mass", "link2.EI"), values, ("f1",), grid=(m, e)),
                      r"grid: the values are not the C-order points of the grid's axes"))
    for spec, message in cases:
        with pytest.raises(ValueError, match=message):
            run_sweep(scenario, spec, tmp_path / "s.zarr", workers=1)
        assert not (tmp_path / "s.zarr.partial").exists()


def test_open_loop_settling_time_counts_from_the_start_and_is_nan_until_the_tip_settles(tmp_path):
    from flexarm.sweep.run import evaluate

    def settling(t_start: float, t_end: float) -> tuple[float, object]:
        text = (EXAMPLES / "seed000_pd_move.toml").read_text().replace("t_end = 3.0", f"t_start = {t_start}\nt_end = {t_end}")
        text = text.replace("min(t,1)", f"min(t-{t_start},1)")  # the same move, started at t_start
        (tmp_path / "s.toml").write_text(text)
        sc = Scenario.from_toml(tmp_path / "s.toml")
        return evaluate(sc, ["settling_time"])["settling_time"], sc.run(energies=False)

    value, res = settling(0.0, 3.0)
    w = np.abs(res.tip_deflection(2))
    last = np.flatnonzero(w > 0.02 * w.max())[-1]
    # the PD move's vibration rings down within the run, after the 1 s move
    assert last < w.size - 1 and 1.0 < value < 3.0 and value == res.t[last] - res.t[0]
    later, _ = settling(1.0, 4.0)  # the same move one second later: the same settling time from the start
    assert later == pytest.approx(value, abs=0.006)
    unsettled, res = settling(0.0, 1.2)  # 0.2 s after the move, still ringing
    w = np.abs(res.tip_deflection(2))
    assert w[-1] > 0.02 * w.max() and np.isnan(unsettled)


def test_ctrl_c_while_the_local_cluster_starts_stops_the_sweep(tmp_path, monkeypatch):
    """A Ctrl-C in the cluster's start (3–10 s, its workers started with SIGINT blocked) waits for the start and
    then stops the sweep; it had been ignored, and the sweep ran to its end."""
    import threading

    import distributed

    from flexarm.sweep.run import SweepInterrupted

    real = distributed.LocalCluster

    def starting(*args, **kwargs):
        # a Ctrl-C as the cluster starts, to this (main) thread: the command line's only one then (here other tests'
        # clusters leave threads that a signal to the process could reach)
        signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
        return real(*args, **kwargs)

    monkeypatch.setattr(distributed, "LocalCluster", starting)
    scenario = _short(tmp_path, t_end=2.0)
    out = tmp_path / "s.zarr"
    with pytest.raises(SweepInterrupted):
        run_sweep(scenario, _spec([np.linspace(20.0, 30.0, 6)], ["link2.EI"], ("peak_tip",), batch=1), out, workers=1)
    assert not out.exists() and len(list((tmp_path / "s.zarr.partial" / "batches").glob("batch_*.npz"))) < 6


def test_a_sweep_reports_progress_while_a_batch_runs(tmp_path, cluster, monkeypatch):
    """Without a terminal a line comes every LINE_EVERY seconds, also before any batch has landed (it had come only
    when one landed: nothing for a long batch or a stuck case)."""
    import flexarm.sweep.run as sweep_run

    lines: list[str] = []
    monkeypatch.setattr(sweep_run, "LINE_EVERY", 0.05)
    monkeypatch.setattr(sweep_run, "progress_line", lines.append)
    scenario = _short(tmp_path, t_end=2.0)
    run_sweep(scenario, _spec([np.linspace(20.0, 30.0, 12)], ["link2.EI"], ("peak_tip",), batch=12),
              tmp_path / "s.zarr", scheduler=cluster.scheduler_address, progress=True)
    assert any(line.startswith("sweep: 0/12 cases, 0.0 cases/s, no case landed yet") for line in lines), lines
    assert lines[-1].startswith("sweep: 12/12 cases")


def test_a_case_past_its_time_limit_is_a_failed_case(tmp_path, cluster):
    """--case-time-limit: a case whose run takes longer is recorded as failed, with the reason, and the sweep goes on
    (a stiff or stuck case had held its batch, and the sweep, without end)."""
    from typer.testing import CliRunner

    from flexarm.cli import app

    scenario = REALTIME  # 20 s: 730 steps, past the first 500-step chunk, after which the limit is looked at
    spec = dataclasses.replace(_spec([np.array([20.0, 26.0])], ["link2.EI"], ("peak_tip", "f1")), case_time_limit=1e-4)
    summary = run_sweep(scenario, spec, tmp_path / "s.zarr", scheduler=cluster.scheduler_address)
    ds = open_sweep(tmp_path / "s.zarr")
    assert summary["failed"] == 2 and np.all(ds["status"].values == 1)
    assert all("its time limit of 0.0001 s of wall time ran out" in m for m in json.loads(ds.attrs["failures"]).values())
    assert ds.attrs["case_time_limit_s"] == 1e-4
    with pytest.raises(SweepError, match="holds another sweep"):  # another limit is another sweep (it decides failures)
        run_sweep(scenario, dataclasses.replace(spec, case_time_limit=None), tmp_path / "s.zarr",
                  scheduler=cluster.scheduler_address)
    res = CliRunner().invoke(app, ["sweep", str(scenario), "--vary", "link2.EI=20,26", "--case-time-limit", "-1",
                                   "--out", str(tmp_path / "t.zarr")])
    assert res.exit_code == 2 and "--case-time-limit -1.0 is not allowed; expected seconds > 0" in res.output


def test_a_sweep_store_opens_with_its_metrics_in_the_order_asked(tmp_path, cluster):
    scenario = _short(tmp_path, t_end=0.5)
    spec = _spec([np.array([22.0, 26.0])], ["link2.EI"], ("modes", "peak_tip", "f1"))
    run_sweep(scenario, spec, tmp_path / "s.zarr", scheduler=cluster.scheduler_address)
    ds = open_sweep(tmp_path / "s.zarr")
    assert list(ds.data_vars) == ["f_2_1", "f_2_2", "f_2_3", "peak_tip", "f1", "status"]
