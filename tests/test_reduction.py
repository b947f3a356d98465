"""TGM and AIM reductions: identities, manifold residuals, limits, energy, convergence."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from flexarm.description import Arm
from flexarm.equations.model import Model
from flexarm.reduction import AIM, TGM
from flexarm.reduction.reductors import ReductionError
from flexarm.scenario import ReductionSettings, Scenario
from flexarm.simulation.simulate import initial_state, simulate

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TAU = [0.412, 0.412]


def seed000(modes: int, kelvin_voigt: float = 0.0) -> Model:
    arm = Arm.from_toml(EXAMPLES / "seed000_rigid_flexible.toml").with_modes(modes)
    flex = dataclasses.replace(arm.links[1], kelvin_voigt=kelvin_voigt)
    return Model(arm.replace(links=(arm.links[0], flex)))


def test_tgm_keeping_all_modes_is_the_full_model():
    full = seed000(3)
    t = np.linspace(0, 0.2, 21)
    a = simulate(full, (0, 0.2), TAU, method="RK45", t_eval=t)
    b = simulate(TGM(keep=3).reduce(full), (0, 0.2), TAU, method="RK45", t_eval=t)
    np.testing.assert_array_equal(a.y, b.y)
    np.testing.assert_array_equal(a.q, b.q)


def test_tgm_is_the_k_mode_model_embedded_in_n_modes():
    full = seed000(5)
    red = TGM(keep=2).reduce(full)
    small = seed000(2)
    t = np.linspace(0, 0.2, 11)
    a = simulate(red, (0, 0.2), TAU, method="RK45", t_eval=t)
    b = simulate(small, (0, 0.2), TAU, method="RK45", t_eval=t)
    np.testing.assert_allclose(a.y, b.y, rtol=1e-9, atol=1e-14)
    assert a.q.shape == (11, full.n_q)
    np.testing.assert_array_equal(a.q[:, 4:], 0.0)  # dropped modes
    np.testing.assert_allclose(a.tip_deflection(2), b.tip_deflection(2), rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("variant", ["steady", "postprocessed"])
def test_aim_fast_rows_vanish_at_every_output(variant):
    full = seed000(5, kelvin_voigt=1e-4)
    red = AIM(keep=1, variant=variant).reduce(full)
    res = simulate(red, (0, 0.3), TAU, method="RK45", t_eval=np.linspace(0, 0.3, 31))
    assert res.success
    q = res.q
    r = q[:, red.fast]
    assert np.abs(r).max() > 0  # the fast modes are slaved, not dropped
    for k in range(res.t.size):
        resid = red.residual(res.y[:, k], res.tau[:, k])
        scale = np.abs(full.K[np.ix_(red.fast, red.fast)] @ q[k, red.fast]).max()
        assert np.abs(resid).max() <= 1e-9 * scale


def test_output_rows_are_the_manifold_of_each_state_solved_alone():
    """A result's rows (a series: extrapolated starts, the predicted-correction stop) against each state's
    own solve to round-off (a single state), through a pulse's switch."""
    full = seed000(5, kelvin_voigt=1e-4)
    red = AIM(keep=1).reduce(full)
    res = simulate(red, (0, 0.4), ["0.412*step(0.2 - t)", "0.412*step(0.2 - t)"], t_eval=np.linspace(0, 0.4, 81))
    assert res.success
    alone = np.array([red.coordinates(res.y[:, k], res.tau[:, k])[0] for k in range(res.t.size)])
    r = res.q[:, red.fast]
    scale = np.abs(alone[:, red.fast]).max(axis=0)
    assert np.all(scale > 1e-11)  # the fast modes move
    np.testing.assert_array_less(np.abs(r - alone[:, red.fast]).max(axis=0), 1e-12 * scale)
    np.testing.assert_array_equal(res.q[:, red.slow], alone[:, red.slow])


def test_aim_without_fast_modes_is_tgm():
    full = seed000(3)
    t = np.linspace(0, 0.2, 21)
    a = simulate(AIM(keep=3).reduce(full), (0, 0.2), TAU, method="RK45", t_eval=t)
    b = simulate(TGM(keep=3).reduce(full), (0, 0.2), TAU, method="RK45", t_eval=t)
    np.testing.assert_allclose(a.y, b.y, rtol=1e-10, atol=1e-15)


def test_euler_manifold_tends_to_steady_as_the_step_grows():
    full = seed000(5)
    steady = AIM(keep=2).reduce(full)
    rng = np.random.default_rng(0)
    y = np.concatenate([[0.3, -0.2, 1e-3, -1e-5], [8.0, 12.0, 0.05, 1e-3]])
    tau = np.array(TAU)
    r_s = steady.fast_coordinates(y, tau)
    T = 2 * np.pi / full.flexible[0].modes.omega[2]
    diffs = []
    for factor in (1.0, 10.0, 100.0, 1000.0):
        euler = AIM(keep=2, variant="euler", tau=factor * T).reduce(full)
        diffs.append(np.linalg.norm(euler.fast_coordinates(y, tau) - r_s) / np.linalg.norm(r_s))
    assert diffs[0] > 1e-3
    # the correction M_rr/δ² shrinks like δ⁻²
    for a, b in zip(diffs, diffs[1:]):
        assert b < a / 50
    assert diffs[-1] < 1e-7
    del rng


def test_tgm_conserves_energy_and_aim_drift_is_small():
    full = seed000(4)
    y_full = initial_state(full, omega=[1.5, -1.0], modal={2: [1e-3, 1e-5, 0, 0]})
    t = np.linspace(0, 1, 11)
    tgm = TGM(keep=2).reduce(full)
    res = simulate(tgm, (0, 1), None, y0=tgm.restrict(y_full), method="DOP853", rtol=1e-12, atol=1e-14, t_eval=t)
    E = res.energy()["total"]
    assert np.abs(E - E[0]).max() <= 1e-8 * E[0]
    aim = AIM(keep=2).reduce(full)
    res = simulate(aim, (0, 1), None, y0=aim.restrict(y_full), method="DOP853", rtol=1e-10, atol=1e-13, t_eval=t)
    E = res.energy()["total"]
    drift = np.abs(E - E[0]).max() / E[0]
    # AIM is not a Lagrangian truncation: its energy is not conserved exactly, but the drift is tiny
    assert 0 < drift < 1e-4


def test_errors_shrink_as_modes_grow_and_aim_improves_root_strain():
    t = np.linspace(0, 0.5, 51)
    ref_model = seed000(6, kelvin_voigt=2e-4)
    ref = simulate(ref_model, (0, 0.5), TAU, method="Radau", rtol=1e-10, atol=1e-13, t_eval=t)
    w_ref, e_ref = ref.tip_deflection(2), ref.strain(2, [0.0], 1.0)[:, 0]

    def errors(model):
        r = simulate(model, (0, 0.5), TAU, method="Radau", rtol=1e-9, atol=1e-12, t_eval=t)
        assert r.success
        w, e = r.tip_deflection(2), r.strain(2, [0.0], 1.0)[:, 0]
        return np.sqrt(np.mean((w - w_ref) ** 2)), np.sqrt(np.mean((e - e_ref) ** 2))

    tgm = [errors(TGM(keep=k).reduce(ref_model)) for k in (1, 2, 3, 4)]
    for (w1, e1), (w2, e2) in zip(tgm, tgm[1:]):
        assert w2 < w1 and e2 < e1
    aim = errors(AIM(keep=1).reduce(ref_model))
    assert aim[1] < 0.5 * tgm[0][1]  # root strain: the slaved modes carry the curvature


def test_scenario_reduction_settings_and_errors():
    sc = Scenario.from_toml(EXAMPLES / "seed000_pulse.toml")
    sc = dataclasses.replace(sc, reduction=ReductionSettings(method="aim", keep=1, of=5))
    model = sc.model()
    assert model.n_state == 6 and model.full.n_q == 7
    with pytest.raises(ReductionError, match="keep"):
        AIM(keep=6).reduce(seed000(5))
    with pytest.raises(ReductionError, match="variant"):
        AIM(keep=1, variant="slow").reduce(seed000(3))
    with pytest.raises(ReductionError, match=r"expected one number \(link 2 is the only flexible link\)"):
        TGM(keep=[1, 2]).reduce(seed000(3))


def test_initial_state_of_a_reduced_model_is_the_full_ones_restricted():
    """modal= and deflection= on a TGM or AIM (they had raised AttributeError): the full model's state, its
    retained coordinates kept, as a scenario's initial state is."""
    from flexarm import initial_state

    full = Model(Arm.from_toml(EXAMPLES / "seed000_rigid_flexible.toml"))
    kw = {"theta": [0.1, 0.2], "omega": [0.0, 0.5], "modal": {2: [1e-3, 2e-4]}}
    for reduced in (TGM(2).reduce(full), AIM(2).reduce(full)):
        for args in (kw, {"deflection": {2: 1e-3}}):
            y = initial_state(reduced, **args)
            y_full = initial_state(full, **args)
            n = full.n_q
            assert y.shape == (reduced.n_state,)
            assert np.array_equal(y, np.concatenate([y_full[:n][:4], y_full[n:][:4]]))


def test_an_aim_of_more_modes_keeps_per_mode_damping_or_refuses_to_invent_it():
    """AIM(of=5) on a link with three distinct damping ratios had repeated the last for modes 4 and 5."""
    base = Arm.from_toml(EXAMPLES / "seed000_rigid_flexible.toml")
    links = list(base.links)
    links[1] = dataclasses.replace(links[1], damping_ratio=(0.01, 0.02, 0.03))
    model = Model(base.replace(links=tuple(links)))
    with pytest.raises(ReductionError, match=r"of = 5 is not allowed for link 2: its damping_ratio = \[0.01, 0.02, "
                                             r"0.03\] has distinct values for 3 modes"):
        AIM(1, of=5).reduce(model)
    assert AIM(1, of=2).reduce(model).full.arm.links[1].damping_ratio == (0.01, 0.02)
    links[1] = dataclasses.replace(links[1], damping_ratio=(0.02, 0.02, 0.02))
    same = AIM(1, of=5).reduce(Model(base.replace(links=tuple(links))))
    assert same.full.arm.links[1].damping_ratio == (0.02,) * 5
