"""Optimal rest-to-rest motion (flexarm plan): the rigid bang-bang and the least-energy move against their closed
forms, a flexible plan that the compiled integrator replays to rest on its own model and on a plant with more
modes, the torque table's exact replay, and bad input."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("casadi")

from typer.testing import CliRunner  # noqa: E402

from flexarm.cli import app  # noqa: E402
from flexarm.control.plan import _rest, collocation_plan, plan_motion, rigid_min_time  # noqa: E402
from flexarm.description import Arm, RigidLink  # noqa: E402
from flexarm.equations.model import Model  # noqa: E402
from flexarm.inputs.torques import TabulatedTorque, input_from_dict  # noqa: E402
from flexarm.scenario import Scenario, ScenarioError  # noqa: E402
from flexarm.simulation.simulate import simulate  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
J, D, TAU = 0.12, 0.8, 0.5  # joint inertia (kg m²), distance (rad), torque limit (N m) of a one-link rigid arm
RIGID = Arm(links=(RigidLink(length=0.5, mass=1.0, inertia=0.1, hub_inertia=0.02),))
#: one flexible link (the seed's link 2 on its own hub), planned on AIM(1 of 2) and checked on 4 modes
FLEXIBLE = {
    "name": "one_flexible_link",
    "arm": {"gravity": 0.0, "links": [{"type": "flexible", "length": 0.3, "mass_per_length": 0.4865, "EI": 26.055,
                                       "modes": 2, "hub_inertia": 0.138, "tip_mass": 0.5}]},
    "reduction": {"method": "aim", "keep": 1},
    "simulation": {"dt_output": 1e-3, "rtol": 1e-9, "atol": 1e-11},
    "plan": {"target": 0.5, "torque_limit": 0.5, "plant_modes": 4, "intervals": 60},
}


def test_rigid_min_time_is_the_bang_bang_of_the_closed_form():
    """One rigid joint: T* = 2√(J d/τ), full torque for T*/2 then full braking (a knot at T*/2: N even)."""
    s = rigid_min_time(RIGID, np.zeros(1), np.array([D]), np.array([TAU]), 20)
    assert s.success
    assert s.T == pytest.approx(2.0 * math.sqrt(J * D / TAU), rel=1e-6)
    # the torque-jump penalty (ε = 1e-4 s on the one jump of 2τ) eases the intervals beside the switch by ~1e-6 τ
    np.testing.assert_allclose(s.u[:10, 0], TAU, rtol=1e-5)
    np.testing.assert_allclose(s.u[10:, 0], -TAU, rtol=1e-5)
    # the knots' states are the parabolas of the bang-bang: θ(T/2) = d/2, θ̇(T/2) = τT/(2J)
    np.testing.assert_allclose(s.x[10], [D / 2, TAU * s.T / (2 * J)], rtol=1e-6)


def test_least_energy_converges_to_the_closed_form_at_second_order():
    """∫τ² dt of the least-energy move in T is 12 J² d²/T³ (τ linear in t); piecewise-constant torques approach it
    as 1/N²."""
    cm = Model(RIGID).to_casadi()
    T, exact = 2.0, 12 * J**2 * D**2 / 2.0**3
    err = []
    for n in (20, 40):
        s = collocation_plan(cm, _rest(cm, np.zeros(1)), _rest(cm, np.array([D])), np.array([TAU]), n, move_time=T)
        assert s.success
        err.append(np.sum(s.u**2) * T / n / exact - 1.0)
    assert 0 < err[1] < 1e-3
    assert err[0] / err[1] == pytest.approx(4.0, rel=0.02)


@pytest.fixture(scope="module")
def flexible_plan():
    sc = Scenario.from_dict(copy.deepcopy(FLEXIBLE), base_dir=ROOT)
    return sc, plan_motion(sc)


def test_flexible_plan_ends_at_rest_on_the_plant(flexible_plan):
    sc, rep = flexible_plan
    info = rep.info
    assert rep.success, rep.message
    assert np.all(np.abs(rep.torque) <= 0.5 * (1 + 1e-8))
    # a flexible arm of the same mass moves no faster than its rigid body, and not much slower here
    assert info["rigid_min_time_s"] <= info["move_time_s"] <= 1.3 * info["rigid_min_time_s"]
    assert info["residual_vibration_m"] <= 5e-5
    assert info["final_angle_error_rad"] <= 1e-3
    assert info["plant"] == "1 joint, link 1: 4 modes (n_q = 5)"
    # the vibration during the move is far above the residual: the plan cancels it, it does not avoid it
    assert info["peak_tip_m"] > 5 * info["residual_vibration_m"]


def test_the_compiled_integrator_replays_the_plan_to_rest_on_its_own_model(flexible_plan):
    """Collocation (Radau IIA on CasADi symbols) and the compiled integrator of the same equations agree: the
    table's torques bring the planning model itself to rest at the target, undeformed."""
    sc, rep = flexible_plan
    t, v = rep.table()
    model = sc.model()
    T = rep.info["move_time_s"]
    res = simulate(model, (0.0, T + 0.5), TabulatedTorque(t, v), rtol=1e-10, atol=1e-12,
                   t_eval=np.linspace(T, T + 0.5, 51))
    assert np.max(np.abs(res.theta[0] - 0.5)) < 2e-4
    assert np.max(np.abs(res.omega[0])) < 2e-3
    assert np.max(np.abs(res.tip_deflection(1))) < 2e-5


def test_the_table_replays_the_plan_exactly(flexible_plan, tmp_path):
    """The CSV's repeated times are steps: read back as an [input] table, the torque at every interval's midpoint
    and just before its end is the plan's."""
    _, rep = flexible_plan
    path = rep.write_csv(tmp_path / "plan.csv")
    law = input_from_dict({"table": path.name}, 1, base_dir=tmp_path)
    z = np.zeros(1)
    for k in range(rep.torque.shape[0]):
        for tk in (0.5 * (rep.t[k] + rep.t[k + 1]), rep.t[k + 1] - 1e-9):
            assert law.torque(tk, z, z)[0] == pytest.approx(rep.torque[k, 0], abs=1e-15)
    assert law.torque(rep.t[-1], z, z)[0] == 0.0
    import pandas as pd

    frame = pd.read_csv(path, comment="#")  # the same table, as pandas reads it
    assert list(frame.columns) == ["t", "tau_1"] and np.array_equal(frame.to_numpy(), np.column_stack(rep.table()))


def test_an_infeasible_plan_is_marked_not_accepted(tmp_path):
    """A tip bound the arm cannot keep under any torque that moves it: ipopt fails, and the report says so, as does
    the table it writes (which an [input] still reads)."""
    data = copy.deepcopy(FLEXIBLE)
    data["plan"].update(tip_limit=1e-7, max_iter=15, plant_modes=2)
    rep = plan_motion(Scenario.from_dict(data, base_dir=ROOT))
    assert not rep.success
    assert "ipopt did not solve the plan" in rep.message
    assert rep.info["ipopt"]["status"] != "Solve_Succeeded"
    path = rep.write_csv(tmp_path / "plan.csv")
    assert path.read_text().splitlines()[1].startswith("# NOT A SOLVED PLAN: ipopt did not solve the plan")
    law = input_from_dict({"table": path.name}, 1, base_dir=tmp_path)
    assert law.torque(0.5 * rep.t[1], np.zeros(1), np.zeros(1))[0] == pytest.approx(rep.torque[0, 0], abs=1e-15)


@pytest.mark.parametrize(("change", "fragment"), [
    ({"bogus": 1}, "[plan]: unknown key 'bogus'"),
    ({"objective": "fast"}, "plan.objective = 'fast' is not allowed; expected one of time, energy"),
    ({"move_time": 2.0}, "plan.move_time applies to objective = 'energy' only"),
    ({"torque_limit": [1.0, 0.5]}, "plan.torque_limit = [1.0, 0.5] is not allowed"),
    ({"torque_limit": 0.0}, "expected one finite number > 0"),
    ({"compare_kd": 2.0}, "plan.compare_kd needs compare_kp"),
    ({"intervals": 3}, "plan.intervals = 3 is not allowed; expected an integer 4..2000"),
    ({"tol": 0.5}, "plan.tol = 0.5 is not allowed"),
])
def test_bad_plan_tables_are_refused_by_name(change, fragment):
    data = copy.deepcopy(FLEXIBLE)
    data["plan"].update(change)
    with pytest.raises(ScenarioError) as info:
        Scenario.from_dict(data, base_dir=ROOT)
    assert fragment in str(info.value)


def test_a_plan_starts_at_rest():
    data = copy.deepcopy(FLEXIBLE)
    data["initial"] = {"omega": [1.0]}
    with pytest.raises(ValueError, match="a rest-to-rest plan starts at rest"):
        plan_motion(Scenario.from_dict(data, base_dir=ROOT))


def _rigid_scenario(tmp_path: Path) -> Path:
    path = tmp_path / "rigid_plan.toml"
    path.write_text(
        "[arm]\ngravity = 0.0\n[[arm.links]]\ntype = \"rigid\"\nlength = 0.5\nmass = 1.0\ninertia = 0.1\n"
        f"hub_inertia = 0.02\n[simulation]\ndt_output = 0.001\n[plan]\ntarget = {D}\ntorque_limit = {TAU}\n"
        "intervals = 20\n")
    return path


def test_cli_plan_writes_the_table_and_json(tmp_path):
    """`flexarm plan --json --out`: the rigid joint's bang-bang time, and a table that `simulate` replays to the
    target at rest."""
    scenario = _rigid_scenario(tmp_path)
    out = tmp_path / "plan.csv"
    r = CliRunner().invoke(app, ["plan", str(scenario), "--json", "--quiet", "--out", str(out)])
    assert r.exit_code == 0, r.output
    info = json.loads(r.stdout)
    exact = 2.0 * math.sqrt(J * D / TAU)
    assert info["success"] and info["move_time_s"] == pytest.approx(exact, rel=1e-6)
    assert info["rigid_min_time_s"] == pytest.approx(exact, rel=1e-6)
    assert info["table"] == str(out) and info["plot"] == str(out.with_suffix(".png"))
    assert out.with_suffix(".png").stat().st_size > 10_000  # the figure, beside the table
    law = input_from_dict({"table": out.name}, 1, base_dir=tmp_path)
    res = simulate(Model(RIGID), (0.0, exact + 0.2), law, rtol=1e-11, atol=1e-13, t_eval=[exact + 0.2])
    assert res.theta[0, -1] == pytest.approx(D, abs=1e-6)
    assert abs(res.omega[0, -1]) < 1e-5


def test_cli_plan_refuses_before_any_work(tmp_path):
    scenario = _rigid_scenario(tmp_path)
    r = CliRunner().invoke(app, ["plan", str(scenario), "--out", str(tmp_path / "plan.txt")])
    assert r.exit_code == 2 and "--out" in r.output and ".csv" in r.output
    bare = tmp_path / "bare.toml"
    bare.write_text(scenario.read_text().split("[plan]")[0])
    r = CliRunner().invoke(app, ["plan", str(bare)])
    assert r.exit_code == 2 and "no [plan] table" in r.output


def test_ctrl_c_during_a_solve_stops_it_and_is_raised_once_it_has_returned():
    """CasADi catches the KeyboardInterrupt that stops ipopt and reports a failed solve: the signal is kept and
    raised after the solve (SIGTERM as exit 143), so that `flexarm plan` stops instead of checking a failed plan."""
    import os
    import signal

    from flexarm.control.plan import _interruptible

    for sig, raised in ((signal.SIGINT, KeyboardInterrupt), (signal.SIGTERM, SystemExit)):
        caught = []
        with pytest.raises(raised) as info:
            with _interruptible():
                try:  # as CasADi's solve does
                    os.kill(os.getpid(), sig)
                    for _ in range(1000):
                        math.sqrt(2.0)
                except KeyboardInterrupt:
                    caught.append(sig)
        assert caught == [sig]
        if raised is SystemExit:
            assert info.value.code == 143
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the handlers are given back


def test_a_plan_whose_check_was_stopped_is_written_marked_not_checked(flexible_plan, tmp_path):
    import dataclasses

    report = copy.copy(flexible_plan[1])
    report.result = dataclasses.replace(report.result, status=-2, success=False,
                                        message="interrupted at t = 0.5 s (SIGINT)")
    report.interrupted, report.message = "SIGINT", "the check on the plant was interrupted at t = 0.5 s (SIGINT)"
    text = report.write_csv(tmp_path / "p.csv").read_text().splitlines()
    assert text[1] == "# NOT CHECKED ON THE PLANT: the check on the plant was interrupted at t = 0.5 s (SIGINT)"
    t, v = report.table()
    assert np.array_equal(np.loadtxt(tmp_path / "p.csv", delimiter=",", comments="#", skiprows=3), np.column_stack([t, v]))


def test_a_signal_as_the_check_ends_keeps_the_checked_plan_and_runs_nothing_more(monkeypatch):
    """A Ctrl-C in the check's last stretch (the handler's effect: the run's stop request set as it reaches its
    end): the plan is solved and checked, so it is kept, marked interrupted, and no PD comparison runs."""
    from flexarm.simulation.monitor import RunMonitor

    update = RunMonitor.update

    def at_the_end(self, t):
        if t >= self.t1:
            self.stop_signal = "SIGINT"
        update(self, t)

    monkeypatch.setattr(RunMonitor, "update", at_the_end)
    d = copy.deepcopy(FLEXIBLE)
    d["plan"]["compare_kp"] = [2.0]
    rep = plan_motion(Scenario.from_dict(d, base_dir=ROOT))
    assert rep.interrupted == "SIGINT" and rep.result.success and not rep.result.interrupted
    assert rep.message.endswith("; stopped (SIGINT) as the check ended: no ZVD-shaped PD comparison")
    assert "zvd_pd" not in rep.info and rep.pd_result is None
