"""flexarm against an independent nonlinear finite-element model of the same arm (Exudyn, ANCF cables).

The Exudyn runs use the coarsest level that docs/validation.md shows converged to well below the
tolerances asserted here; the full convergence study is `benchmarks/peer_study.py`. Targets: tip
deflection within 1 % RMS of its range, joint angles within 0.1 % RMS of their range (the range is
max − min of the Exudyn signal over the window).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("exudyn", reason="the Exudyn peer needs the 'exudyn' package (pip install 'exudyn>=1.9,<2'), "
                    "which has no wheel for this platform/Python")

from typer.testing import CliRunner  # noqa: E402

from flexarm.cli import app  # noqa: E402
from flexarm.description import Arm, FlexibleLink, RigidLink  # noqa: E402
from flexarm.scenario import Scenario  # noqa: E402
from flexarm.inputs.torques import PDController  # noqa: E402
from flexarm.validation.exudyn_peer import (  # noqa: E402
    compare_scenario,
    peer_from_scenario,
    peer_simulate,
    rms_max,
)

pytestmark = pytest.mark.peer

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
DATA = Path(__file__).resolve().parent / "data"
TIP_TARGET = 0.01  # RMS / range
ANGLE_TARGET = 0.001


def scenario(name: str) -> Scenario:
    return Scenario.from_toml(EXAMPLES / f"{name}.toml")


def check(cmp, modes: int, tip: float = TIP_TARGET, angle: float = ANGLE_TARGET) -> None:
    w = cmp.worst(modes, "w_tip")
    th = cmp.worst(modes, "theta")
    assert w["rms_rel"] < tip, cmp.to_markdown()
    assert th["rms_rel"] < angle, cmp.to_markdown()


@pytest.fixture(scope="module")
def spinning_peer():
    sc = scenario("spinning_beam")
    t = np.round(np.arange(0.0, 1.0 + 1e-9, 0.002), 12)
    return sc, peer_from_scenario(sc, t_eval=t, n_elements=8, step=2.5e-4)


# ------------------------------------------------------------------------------------ cases


def test_seed000_constant_torque():
    """Rigid link + flexible link with a 0.5 kg payload, 0.412 N m on both joints, 2 s."""
    sc = scenario("seed000_constant_torque")
    cmp = compare_scenario(sc, modes=(3,), t_end=2.0, n_elements=8, step=2.5e-4)
    assert cmp.peer.success
    check(cmp, 3)


def test_seed000_pulse_short():
    """Torque for 0.5 s then released; Kelvin–Voigt (bendingDamping = c EI) and joint friction."""
    sc = scenario("seed000_pulse_short")
    cmp = compare_scenario(sc, modes=(3,), n_elements=8, step=2.5e-4)
    check(cmp, 3)
    # the release is in the window: the arm slows down under joint friction after 0.5 s
    w = cmp.peer.tip(2)
    assert np.ptp(w[cmp.peer.t > 0.6]) > 0.1 * np.ptp(w)


def stored_runs(sc) -> list:
    """The Exudyn runs (coarse, fine) of case ``sc.name`` that tests/data/make_peer_runs.py wrote (a minute of
    finite elements saved per run of the suite). This Exudyn must still give them: the first part of the coarse
    run is run again and must equal the stored one to 1e-9 of each signal's range (``make_peer_runs.stored``)."""
    sys.path.insert(0, str(DATA))
    from make_peer_runs import stored

    return stored(sc.name)


def test_seed002_forward():
    """Two flexible links (clamped-body modes), τ = 0.011 / 0.007 N m, first 0.5 s.

    The tip deflections are an undamped vibration of ~10–20 µm (|w|/L ~ 3e-5) with high-mode content,
    so Exudyn's time step, not its element count, limits the reference (docs/validation.md: over 2 s,
    halving h from 6.25e-5 to 3.125e-5 s still moves the tips by 1.7 % / 2.8 % RMS of the range, second
    order; 16 → 32 elements by 0.01–0.02 %). The comparison is therefore against the Richardson
    extrapolation of h = 6.25e-5 and 3.125e-5 s, which removes that leading step error. The two runs are
    read from tests/data (see :func:`stored_runs`).
    """
    from flexarm.validation.exudyn_peer import compare, flexarm_runner, richardson

    sc = scenario("seed002_forward")
    t = np.round(np.arange(0.0, 0.5 + 1e-9, 0.001), 12)
    coarse, fine = stored_runs(sc)
    peer = richardson(coarse, fine)
    cmp = compare(sc.arm, peer, flexarm_runner(sc, 0.5, t), (2, 5), name=sc.name)
    check(cmp, 5)
    # the scenario's two modes do not resolve the tip vibration
    assert cmp.worst(2, "w_tip")["rms_rel"] > 5 * cmp.worst(5, "w_tip")["rms_rel"]
    # and the extrapolation matters: the fine run alone is further from flexarm than the extrapolated one
    alone = compare(sc.arm, fine, lambda arm: cmp.flexarm[5], (5,), name=sc.name)
    assert alone.worst(5, "w_tip")["rms_rel"] > cmp.worst(5, "w_tip")["rms_rel"]


def test_spinning_beam_needs_geometric_stiffening(spinning_peer):
    """At 30 rad/s (μ = 1.7) only the foreshortening model agrees with the finite elements."""
    sc, peer = spinning_peer
    on = compare_scenario(sc, modes=(3,), peer=peer, dt_output=0.002)
    check(on, 3)
    off_sc = dataclasses.replace(sc, arm=dataclasses.replace(sc.arm, geometric_stiffening=False))
    with pytest.warns(RuntimeWarning):  # the spin-softened link leaves the small-deflection range
        off = compare_scenario(off_sc, modes=(3,), peer=peer, dt_output=0.002)
    d_on = on.worst(3, "w_tip")["rms_rel"]
    d_off = off.worst(3, "w_tip")["rms_rel"]
    assert d_off >= 5 * d_on
    assert d_off > 0.2  # visibly different: a fifth of the deflection range


def test_spinning_beam_difference_is_the_large_deflection_nonlinearity(spinning_peer):
    """flexarm's second-order beam vs the exact cable: at a tenth of the torque (|w|/L 0.27 % instead of
    2.7 %) the difference falls by an order of magnitude (measured 0.51 % -> 0.038 % with 3 modes)."""
    import tomllib

    from flexarm.validation.exudyn_peer import compare, flexarm_runner, richardson

    sc, peer = spinning_peer
    full = compare_scenario(sc, modes=(3,), peer=peer, dt_output=0.002).worst(3, "w_tip")["rms_rel"]
    data = tomllib.loads((EXAMPLES / "spinning_beam.toml").read_text())
    data["input"]["torque"] = ["0.1*sin(pi*t/0.05)*step(0.05 - t)"]
    small = Scenario.from_dict(data)
    t = peer.t
    coarse, fine = (peer_from_scenario(small, t_eval=t, n_elements=8, step=h) for h in (2.5e-4, 1.25e-4))
    ref = richardson(coarse, fine)
    assert ref.max_deflection_ratio < 0.003
    d = compare(small.arm, ref, flexarm_runner(small, 1.0, t), (3,)).worst(3, "w_tip")["rms_rel"]
    assert d < 0.001
    assert d < 0.25 * full


def test_peer_rigid_chain_matches_flexarm():
    """A rigid two-link arm has no beam at all: the two codes must agree to the integrator's accuracy."""
    from flexarm import Model, simulate

    arm = Arm(links=(RigidLink(length=0.4, mass=1.0, inertia=0.06, tip_mass=0.3, hub_inertia=0.01),
                     RigidLink(length=0.3, mass=0.5, com=0.1, tip_mass=0.2, tip_inertia=1e-3, joint_damping=0.05)),
              gravity=9.81)
    t = np.linspace(0.0, 1.0, 101)
    peer = peer_simulate(arm, [0.3, -0.1], 1.0, t_eval=t, step=2.5e-4, theta0=[0.2, -0.5])
    model = Model(arm)
    from flexarm.simulation.simulate import initial_state

    ref = simulate(model, (0, 1.0), [0.3, -0.1], y0=initial_state(model, theta=[0.2, -0.5]), method="DOP853",
                   rtol=1e-10, atol=1e-12, t_eval=t)
    for i in range(2):
        rms, mx, rg = rms_max(ref.theta[i], peer.theta[i])
        assert rms / rg < 1e-4


# ------------------------------------------------------------------------------------ refusals


def test_unsupported_features_are_refused():
    flex = dict(length=0.3, mass_per_length=0.5, EI=20.0, modes=2)
    with pytest.raises(ValueError, match="tip_slope_coupling"):
        peer_simulate(Arm(links=(FlexibleLink(**flex), FlexibleLink(**flex)), tip_slope_coupling=False),
                      [0.1, 0.1], 0.1)
    with pytest.raises(ValueError, match="damping_ratio"):
        peer_simulate(Arm(links=(FlexibleLink(**flex, damping_ratio=0.01),)), [0.1], 0.1)
    with pytest.raises(ValueError, match="input.pd"):
        peer_simulate(Arm(links=(FlexibleLink(**flex),)), PDController([0.0], 1.0, 0.1), 0.1)
    with pytest.raises(ValueError, match="axial_stiffness"):
        peer_simulate(Arm(links=(FlexibleLink(**flex),)), [0.1], 0.1, axial_stiffness=-1.0)
    sc = Scenario.from_dict({"arm": {"links": [{"type": "flexible", **flex}]}, "input": {"torque": [0.0]},
                             "initial": {"deflection": {"1": 0.001}}})
    with pytest.raises(ValueError, match="initial.deflection"):
        peer_from_scenario(sc, t_end=0.1)


# ------------------------------------------------------------------------------------ command line


def test_cli_validate_writes_table_plot_csv(tmp_path):
    runner = CliRunner()
    res = runner.invoke(app, ["validate", str(EXAMPLES / "spinning_beam.toml"), "--t-end", "0.2", "--elements", "4",
                              "--step", "1e-3", "--modes", "1,2", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert "| 2 | w_tip_1 |" in res.output
    for ext in ("md", "csv", "png"):
        assert (tmp_path / f"validate_spinning_beam.{ext}").stat().st_size > 0
    header = (tmp_path / "validate_spinning_beam.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["t", "theta_1_exudyn", "w_tip_1_exudyn"]
    bad = runner.invoke(app, ["validate", str(EXAMPLES / "seed002_inverse.toml"), "--out", str(tmp_path)])
    assert bad.exit_code == 2 and "forward dynamics" in bad.output


def test_cli_validate_richardson(tmp_path):
    res = CliRunner().invoke(app, ["validate", str(EXAMPLES / "spinning_beam.toml"), "--t-end", "0.2", "--elements",
                                   "4", "--step", "5e-4", "--modes", "2", "--richardson", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert "Richardson extrapolation of h = 0.001 and 0.0005 s" in res.output
    assert "| 2 | w_tip_1 |" in res.output


def test_richardson_removes_the_second_order_step_error():
    """Extrapolating h = 1e-3 and 5e-4 s lands closer to the h = 1.25e-4 s run than h = 5e-4 s does."""
    from flexarm.validation.exudyn_peer import richardson

    sc = scenario("spinning_beam")
    t = np.round(np.arange(0.0, 0.2 + 1e-9, 0.002), 12)
    runs = {h: peer_from_scenario(sc, t_eval=t, n_elements=4, step=h) for h in (1e-3, 5e-4, 1.25e-4)}
    extrapolated = richardson(runs[1e-3], runs[5e-4])
    fine = runs[1.25e-4].tip(1)
    err_plain = rms_max(runs[5e-4].tip(1), fine)[0]
    err_rich = rms_max(extrapolated.tip(1), fine)[0]
    assert err_rich < 0.5 * err_plain
    with pytest.raises(ValueError, match="steps h and h/2"):
        richardson(runs[1e-3], runs[1.25e-4])


# ------------------------------------------------------------------------------------ large deflections


def _exact_vs_second_order(sc, ref, modes, t_end):
    """{beam kinematics: {signal: RMS / range}} of flexarm with ``modes`` modes against the reference (the
    second-order run warns when it leaves its small-deflection range; the exact one never does)."""
    import warnings

    from flexarm.validation.exudyn_peer import flexarm_runner

    out = {}
    for kin in ("exact", "second-order"):
        arm = dataclasses.replace(sc.arm, beam_kinematics=kin).with_modes(modes)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            res = flexarm_runner(dataclasses.replace(sc, arm=arm), t_end, ref.t)(arm)
        assert (kin == "second-order" and res.max_deflection_ratio > 0.05) == bool(res.warnings), res.warnings
        assert len(caught) == len(res.warnings)
        assert res.success
        d = {f"theta_{i + 1}": rms_max(res.theta[i], ref.theta[i]) for i in range(ref.theta.shape[0])}
        d.update({f"w_tip_{j}": rms_max(res.tip_deflection(j), ref.tip(j)) for j in ref.flexible_links})
        out[kin] = {k: v[0] / v[2] for k, v in d.items()}
    return out


def test_exact_kinematics_spinning_beam():
    """30 rad/s, |w|/L = 2.7 %: the exact beam's tip within 0.05 % of the finite elements' range with 4 modes
    (the second-order beam: 0.5 %). Reference: 8 elements, Richardson of h = 2.5e-4 and 1.25e-4 s
    (docs/validation.md: 3.9e-5 of range from the 32-element level)."""
    from flexarm.validation.exudyn_peer import richardson

    sc = scenario("spinning_beam")
    t = np.round(np.arange(0.0, 1.0 + 1e-9, 0.002), 12)
    peer = richardson(*(peer_from_scenario(sc, t_eval=t, n_elements=8, step=h) for h in (2.5e-4, 1.25e-4)))
    d = _exact_vs_second_order(sc, peer, 4, 1.0)
    assert d["exact"]["w_tip_1"] < 5e-4, d
    assert d["second-order"]["w_tip_1"] > 10 * d["exact"]["w_tip_1"], d
    assert d["exact"]["theta_1"] < 1e-4


def test_exact_kinematics_flexible_pendulum():
    """A link sagging under gravity to |w|/L = 10 %: the exact beam within 1e-3 of the range (second-order:
    3e-2). Reference: 16 elements with the strip's EA, Richardson of h = 2.5e-4 and 1.25e-4 s (1.1e-5 of range
    from 32 elements)."""
    from flexarm.validation.exudyn_peer import richardson

    sc = scenario("flexible_pendulum")
    t = np.round(np.arange(0.0, 2.0 + 1e-9, 0.005), 12)
    ref = richardson(*(peer_from_scenario(sc, t_eval=t, n_elements=16, step=h) for h in (2.5e-4, 1.25e-4)))
    assert ref.max_deflection_ratio > 0.09
    d = _exact_vs_second_order(sc, ref, 4, 2.0)
    assert d["exact"]["w_tip_1"] < 1e-3 and d["exact"]["theta_1"] < 1e-4, d
    assert d["second-order"]["w_tip_1"] > 10 * d["exact"]["w_tip_1"], d


@pytest.mark.slow
def test_exact_kinematics_two_flexible_links_bang_bang():
    """De Luca & Siciliano's arm under bang-bang torques, |w|/L = 3.5 %: with 6 modes per link the exact beam
    puts θ1 and both tips within 1e-4 of their range from converged ANCF (the second-order beam: 1.1e-3,
    a floor that more modes do not lower). Reference: 16 elements with the strips' EA, extrapolated at first
    order from h = 1.25e-4 and 6.25e-5 s (the torque steps make generalized-α first order here;
    docs/validation.md: 1.0e-5, 1.2e-5 and 5.9e-5 of range from the h = 6.25e-5 / 3.125e-5 s level).

    The two Exudyn runs are read from tests/data (see :func:`stored_runs`)."""
    from flexarm.validation.exudyn_peer import richardson

    sc = scenario("deluca_bang_bang")
    runs = stored_runs(sc)
    ref = richardson(*runs, order=1)
    assert 0.03 < ref.max_deflection_ratio < 0.04
    d = _exact_vs_second_order(sc, ref, 6, 3.0)
    for signal in ("theta_1", "w_tip_1", "w_tip_2"):
        assert d["exact"][signal] < 1e-4, d
        assert d["second-order"][signal] > 5 * d["exact"][signal], d


def test_cli_validate_refuses_a_bad_out_before_the_finite_elements_run(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("")
    for out in (afile, afile / "validate"):  # a file, or a file where a directory would be made
        res = CliRunner().invoke(app, ["validate", str(EXAMPLES / "spinning_beam.toml"), "--out", str(out)])
        assert res.exit_code == 2 and f"--out '{out}'" in res.output and "not a directory" in res.output
        assert "Traceback" not in res.output


def test_cli_validate_makes_its_default_out_validate_where_out_does_not_exist(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # (no out/ here)
    res = CliRunner().invoke(app, ["validate", str(EXAMPLES / "spinning_beam.toml"), "--t-end", "0.05", "--elements",
                                   "2", "--step", "1e-3", "--modes", "1"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "out" / "validate" / "validate_spinning_beam.md").stat().st_size > 0
