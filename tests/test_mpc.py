"""Nonlinear MPC ([controller] type = "mpc"): the prediction against the compiled integrator of the same model,
the closed loop on a plant with more modes (torque limits kept, the target reached, no faster than the rigid
bound), the soft tip bound, and the run's report."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("casadi")

from typer.testing import CliRunner  # noqa: E402

from flexarm.cli import app  # noqa: E402
from flexarm.control.experiment import run_controller  # noqa: E402
from flexarm.control.plan import rigid_min_time  # noqa: E402
from flexarm.inputs.torques import TabulatedTorque  # noqa: E402
from flexarm.scenario import Scenario  # noqa: E402
from flexarm.simulation.simulate import simulate  # noqa: E402

#: one flexible link (the seed's link 2 on its own hub), predicted on AIM(1 of 2), checked on 3 modes
SCENARIO = """\
name = "one_link_mpc"
[arm]
gravity = 0.0
[[arm.links]]
type = "flexible"
length = 0.3
mass_per_length = 0.4865
EI = 26.055
modes = 2
hub_inertia = 0.138
tip_mass = 0.5
[reduction]
method = "aim"
keep = 1
[simulation]
t_end = 2.5
dt_output = 0.005
rtol = 1e-8
atol = 1e-10
[controller]
type = "mpc"
target = 0.5
dt = 0.01
horizon = 20
torque_limit = 0.5
weights = { theta_1 = 100.0, w_tip_1 = 1e6 }
r = 1.0
plant_modes = 3
"""


def _scenario(tmp_path: Path, extra: str = "") -> Path:
    path = tmp_path / "one_link_mpc.toml"
    path.write_text(SCENARIO + extra)
    return path


@pytest.fixture(scope="module")
def free(tmp_path_factory):
    sc = Scenario.from_toml(_scenario(tmp_path_factory.mktemp("mpc")))
    return sc, run_controller(sc)


def test_the_loop_keeps_the_limits_and_reaches_the_target(free):
    sc, rep = free
    m, mp = rep.metrics, rep.info["mpc"]
    assert rep.result.success and mp["failures"] == 0 and mp["iterations"] == 250
    assert np.max(np.abs(rep.result.tau)) <= 0.5
    assert m["peak_tau"] == [pytest.approx(0.5)]  # the move saturates the motor
    assert abs(m["final_theta_1"] - 0.5) < 2e-3
    # the torque limit holds the move to the rigid body's bang-bang bound (0.87 s), less the 2 % band's share
    rigid = rigid_min_time(sc.arm, np.zeros(1), np.array([0.5]), np.array([0.5]), 20).T
    assert m["joint_1"]["settling_time"] >= 0.95 * rigid
    assert rep.info["plant"] == "1 joint, link 1: 3 modes (n_q = 4)"


def test_the_held_torques_are_the_runs_input(free):
    """The loop's result is the plant under the held torques: simulate replays it from the torque table."""
    sc, rep = free
    res = rep.result
    dt = rep.info["mpc"]["dt_s"]
    k = np.arange(250)
    u = res.tau[0][np.searchsorted(res.t, k * dt + 1e-9)]  # the torque held over each period
    t = np.repeat(k * dt, 2)[1:]
    law = TabulatedTorque(np.append(t, 2.5), np.repeat(u, 2)[:, None])
    plant = res.model
    again = simulate(plant, (0.0, 2.5), law, t_eval=res.t, rtol=1e-10, atol=1e-12)
    assert np.max(np.abs(again.theta - res.theta)) < 1e-6
    assert np.max(np.abs(again.tip_deflection(1) - res.tip_deflection(1))) < 1e-8


def _mpc(sc, dt: float):
    from flexarm.analysis import linearize
    from flexarm.control.design import _weights
    from flexarm.control.mpc import RealTimeMPC

    model = sc.model()
    lm = linearize(model, [0.5], outputs=sc.output_map(model))
    x_ref = np.concatenate([lm.q0, np.zeros(lm.q0.size)])
    return model, RealTimeMPC(model.to_casadi(), _weights(lm, {"theta_1": 100.0, "w_tip_1": 1e6}), np.eye(1),
                              x_ref, np.zeros(1), np.array([0.5]), None, dt, 20)


def _prediction_error(sc, dt: float) -> tuple[float, float, float]:
    """(θ error, kept mode's error, that mode's coordinate) after the first predicted interval, against the
    compiled integrator of the same AIM model under the same held torque."""
    model, mpc = _mpc(sc, dt)
    x0 = np.zeros(model.n_state)
    for _ in range(15):
        mpc.iterate(x0)
    res = simulate(model, (0.0, dt), [float(mpc.U[0, 0])], t_eval=[dt], rtol=1e-13, atol=1e-15)
    e = res.y[1, -1]
    return abs(mpc.X[1, 0] - res.theta[0, -1]), abs(mpc.X[1, 1] - e), abs(e)


def test_the_prediction_is_the_compiled_integrators_to_fifth_order(free):
    """One collocation interval of the prediction (Radau IIA of degree 3: local error O(h⁶)) against the compiled
    integrator of the same AIM model: equal to the transcription's error, which falls about 2⁶ = 64 times when dt
    halves (38 and 56 times measured for θ and the mode)."""
    sc, _ = free
    (a10, e10, size), (a5, e5, _) = _prediction_error(sc, 0.01), _prediction_error(sc, 0.005)
    assert a10 < 1e-8 and e10 < 1e-4 * size
    assert 25 < a10 / a5 < 100 and 25 < e10 / e5 < 100


def test_a_failed_solve_is_counted_and_the_shifted_torque_applied(free):
    sc, _ = free
    model, mpc = _mpc(sc, 0.01)
    x0 = np.zeros(model.n_state)
    for _ in range(10):
        mpc.iterate(x0)
    first = mpc.step(x0)
    planned = mpc.U[0].copy()  # the solution's second torque, shifted to the front

    class Failing:
        class buffer:  # noqa: N801 - stands for casadi's FunctionBuffer
            @staticmethod
            def stats():
                return {"success": False}

        def __call__(self):
            pass

    mpc._solve_qp = Failing()
    second = mpc.step(x0 + 1e-3)
    assert first.ok and not second.ok and mpc.failures == 1
    np.testing.assert_array_equal(second.u, np.clip(planned, -0.5, 0.5))  # within the limits, as every torque


def test_the_soft_tip_bound_holds_the_tip_near_it(tmp_path, free):
    _, rep_free = free
    rep = run_controller(Scenario.from_toml(_scenario(tmp_path, "tip_limit = 1e-4\n")))
    peak, free_peak = rep.metrics["tip_1"]["peak_m"], rep_free.metrics["tip_1"]["peak_m"]
    assert free_peak > 2.5e-4  # unbounded, the move bends the link by about 0.3 mm
    assert peak < 1.2e-4  # the exact penalty holds it to the bound, to the plant's extra modes and sampling
    assert rep.info["mpc"]["failures"] == 0 and abs(rep.metrics["final_theta_1"] - 0.5) < 2e-3


#: a 4096-count encoder on the joint and the root strain gauge (top-level keys: before the first table)
SENSORS = ('sensors = [{ name = "enc1", type = "encoder", joint = 1, counts_per_rev = 4096 },\n'
           '           { name = "sg", type = "strain", link = 1, x = 0.0, y = 0.0075 }]\n')


def test_from_an_encoder_and_a_gauge_through_the_extended_kalman_filter(tmp_path, free):
    """An MPC reading a 4096-count encoder and the root strain gauge: the same move as from the plant's state,
    ending within half a count of the target (the encoder's resolution, 1.5 mrad a count)."""
    _, rep_free = free
    text = SCENARIO.replace("[arm]", SENSORS + "[arm]")
    path = tmp_path / "ekf.toml"
    path.write_text(text + 'measurements = ["enc1", "sg"]\nnoise = { enc1 = 1e-7, sg = 1e-12 }\n')
    rep = run_controller(Scenario.from_toml(path))
    assert rep.info["mpc"]["observer"] == "extended Kalman filter" and rep.info["mpc"]["failures"] == 0
    assert abs(rep.metrics["final_theta_1"] - 0.5) < 0.5 * 2 * np.pi / 4096
    assert rep.metrics["tip_1"]["peak_m"] == pytest.approx(rep_free.metrics["tip_1"]["peak_m"], rel=0.05)
    assert np.max(np.abs(rep.result.tau)) <= 0.5
    bad = tmp_path / "bad.toml"
    bad.write_text(text + 'measurements = ["enc9"]\nnoise = { enc9 = 1e-7 }\n')
    with pytest.raises(ValueError, match="'enc9' is not a signal of this scenario an observer can read"):
        Scenario.from_toml(bad)


def test_cli_control_reports_the_solves(tmp_path, monkeypatch):
    path = _scenario(tmp_path)
    here = tmp_path / "cwd"
    here.mkdir()
    monkeypatch.chdir(here)  # the linearization is compiled elsewhere: the working directory gets no files
    import os
    import subprocess

    compiled = []
    run = subprocess.run

    def spy(args, *a, **k):  # the compiler's command: its source and library
        if isinstance(args, list) and "-shared" in args:
            compiled.append(args)
        return run(args, *a, **k)

    monkeypatch.setattr(subprocess, "run", spy)
    r = CliRunner().invoke(app, ["control", str(path), "--json", "--quiet"])
    assert compiled and not any(str(here) in a for cmd in compiled for a in cmd) and os.getcwd() == str(here)
    assert not any(os.path.exists(os.path.dirname(cmd[-1])) for cmd in compiled)  # its folder removed after loading
    assert list(here.iterdir()) == []
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    mp = out["mpc"]
    assert set(mp["solve_ms"]) == {"median", "p95", "max"}
    assert mp["solve_ms"]["median"] <= mp["solve_ms"]["p95"] <= mp["solve_ms"]["max"]
    assert (mp["iterations"], mp["failures"], mp["horizon"], mp["dt_s"]) == (250, 0, 20, 0.01)
    assert sum(mp["blocks"]) == 20
    assert out["type"] == "mpc" and out["metrics"]["peak_tau"] == [pytest.approx(0.5)]


def test_ctrl_c_while_the_linearization_compiles_stops_the_command(tmp_path, monkeypatch):
    """The compiler runs as Python's subprocess, so a Ctrl-C then is a KeyboardInterrupt (CasADi's shell compiler
    ran it through system(), which ignores the signal in the caller: the run had gone on to its end)."""
    import subprocess

    def interrupted(args, *a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(subprocess, "run", interrupted)
    r = CliRunner().invoke(app, ["control", str(_scenario(tmp_path)), "--json", "--quiet"])
    assert r.exit_code == 130 and "stopped: interrupted (SIGINT); nothing more written" in r.output


def _condense_numpy(Js, rhs, w, Wsu, gap, Qs, dev, Rd, du0, blk, r0, nb):
    """The condensing written with NumPy's solve and products, as an independent oracle."""
    N, ns, m = rhs.shape
    nx, nu, nt = gap.shape[1], Rd.size, w.shape[1]
    sol = np.stack([-np.linalg.solve(Js[k], rhs[k]) for k in range(N)])
    G, e = np.zeros((N + 1, nx, nb)), np.zeros((N + 1, nx))
    H, g = np.zeros((nb, nb)), np.zeros(nb)
    Aw, w0 = np.zeros((N * nt, nb)), np.zeros(N * nt)
    for k in range(N):
        A = sol[k, r0:r0 + nx, :nx]
        c0 = blk[k] * nu
        G[k + 1] = A @ G[k]
        G[k + 1, :, c0:c0 + nu] += sol[k, r0:r0 + nx, nx:nx + nu]
        e[k + 1] = sol[k, r0:r0 + nx, m - 1] + gap[k] + A @ e[k]
        W = Wsu[k, :, :ns] @ sol[k]
        for t in range(nt):
            Aw[k * nt + t] = W[t, :nx] @ G[k]
            Aw[k * nt + t, c0:c0 + nu] += Wsu[k, t, ns:] + W[t, nx:nx + nu]
            w0[k * nt + t] = w[k, t] + W[t, m - 1] + W[t, :nx] @ e[k]
        H[c0:c0 + nu, c0:c0 + nu] += np.diag(Rd)
        g[c0:c0 + nu] += Rd * du0[k]
    for k in range(N + 1):
        H += G[k].T @ Qs[k] @ G[k]
        g += (Qs[k] @ G[k]).T @ (dev[k] + e[k])
    return sol, G, e, H, g, Aw, w0


def test_the_condensing_agrees_with_numpys_solve_and_products():
    """The compiled condensing (loops and the kernel's LU) against NumPy's solve and matrix products on random
    problems of an MPC's shapes: the same QP to round-off; a singular interval, and one that is not finite, named."""
    from flexarm.control.mpc import condense

    rng = np.random.default_rng(3)
    N, nx, nu, nt, d = 6, 4, 2, 1, 3
    ns, m, nblk = nx * d, nx + nu + 1, 4
    nb = nblk * nu
    blk = np.minimum(np.arange(N), nblk - 1).astype(np.int64)
    Js = rng.normal(size=(N, ns, ns)) + 4 * np.eye(ns)
    rhs, w, Wsu = rng.normal(size=(N, ns, m)), rng.normal(size=(N, nt)), rng.normal(size=(N, nt, ns + nu))
    gap, dev, du0 = rng.normal(size=(N, nx)), rng.normal(size=(N + 1, nx)), rng.normal(size=(N, nu))
    Q = rng.normal(size=(N + 1, nx, nx))
    Qs = np.einsum("kij,klj->kil", Q, Q)
    Rd, r0 = rng.uniform(0.1, 1.0, nu), nx * (d - 1)
    out = (np.zeros((N, ns, m)), np.zeros((N + 1, nx, nb)), np.zeros((N + 1, nx)), np.zeros((nb, nb)), np.zeros(nb),
           np.zeros((N * nt, nb)), np.zeros(N * nt))
    assert condense(Js, rhs, w, Wsu, gap, Qs, dev, Rd, du0, blk, r0, *out) == 0
    for got, want in zip(out, _condense_numpy(Js, rhs, w, Wsu, gap, Qs, dev, Rd, du0, blk, r0, nb)):
        assert np.allclose(got, want, rtol=1e-11, atol=1e-11 * np.max(np.abs(want)))
    rhs[1, 0, 0] = np.nan
    assert condense(Js, rhs, w, Wsu, gap, Qs, dev, Rd, du0, blk, r0, *out) == -2  # not finite, named
    Js[2] = 0.0
    rhs[1, 0, 0] = 0.0
    assert condense(Js, rhs, w, Wsu, gap, Qs, dev, Rd, du0, blk, r0, *out) == 3  # singular, named


def test_ctrl_c_during_the_loop_keeps_the_samples_run(tmp_path, monkeypatch):
    """A Ctrl-C during the MPC's loop (here sent at its 50th sample, through the real signal handler) stops it at
    the next sample: with on_signal="return" the report holds the run up to there, marked interrupted; the
    default raises Interrupted with that run."""
    import os
    import signal

    from flexarm.control import mpc
    from flexarm.simulation.monitor import Interrupted

    step = mpc.RealTimeMPC.step
    calls = []

    def interrupted_at_50(self, x):
        calls.append(1)
        if len(calls) == 50:
            os.kill(os.getpid(), signal.SIGINT)
        return step(self, x)

    monkeypatch.setattr(mpc.RealTimeMPC, "step", interrupted_at_50)
    sc = Scenario.from_toml(_scenario(tmp_path))
    rep = run_controller(sc, on_signal="return")
    res = rep.result
    assert rep.interrupted == "SIGINT" and res.interrupted and not res.success
    assert res.message == "interrupted at t = 0.5 s (SIGINT)" and res.t[-1] == pytest.approx(0.5)
    assert rep.metrics["success"] is False and rep.metrics["peak_tau"] == [pytest.approx(0.5)]
    assert rep.info["mpc"]["iterations"] == 50  # the samples solved, one each
    calls.clear()
    with pytest.raises(Interrupted) as info:
        run_controller(sc)
    assert info.value.result.message == "interrupted at t = 0.5 s (SIGINT)"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the handler is given back


def test_a_signal_in_the_last_sample_still_goes_to_the_caller(tmp_path, monkeypatch):
    """A Ctrl-C during the loop's last sample finds the loop at its end: the run is complete, and the signal is
    raised (the default) or kept on the report ("return"), not lost."""
    import os
    import signal

    from flexarm.control import mpc
    from flexarm.simulation.monitor import Interrupted

    loop = mpc._loop

    def signalled_at_the_end(*args, **kwargs):
        out = loop(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGINT)  # through the loop's handler, after its last check
        return out

    monkeypatch.setattr(mpc, "_loop", signalled_at_the_end)
    d = Scenario.from_toml(_scenario(tmp_path))
    d = dataclasses.replace(d, controller=dataclasses.replace(d.controller, t_end=0.1))
    with pytest.raises(Interrupted) as info:
        run_controller(d)
    assert info.value.result.success and info.value.result.t[-1] == pytest.approx(0.1)
    rep = run_controller(d, on_signal="return")
    assert rep.interrupted == "SIGINT" and rep.result.success and rep.result.attrs["stop_signal"] == "SIGINT"
