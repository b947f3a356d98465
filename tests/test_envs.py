"""The Gymnasium environment: the API checker, determinism, equality with flexarm simulate, the tasks."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import flexarm.envs  # noqa: E402  (registers flexarm/FlexibleArm-v0)
from flexarm import simulate  # noqa: E402
from flexarm.envs.arm import FlexibleArmEnv  # noqa: E402
from flexarm.envs.policies import PDPolicy  # noqa: E402
from flexarm.inputs.torques import ExpressionTorque  # noqa: E402


def test_the_gymnasium_checker_passes_without_warnings():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("flexarm/FlexibleArm-v0")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []


def test_same_seed_same_trajectory():
    runs = []
    for _ in range(2):
        env = FlexibleArmEnv()
        obs, _ = env.reset(seed=11)
        actions = np.random.default_rng(5).uniform(-1, 1, (100, 2)).astype(np.float32)
        out = [obs] + [env.step(a)[0] for a in actions]
        runs.append(np.array(out))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_an_episode_equals_flexarm_simulate_of_its_torques():
    """Held torques as τ(t) = a₀ + Σ (aᵢ − aᵢ₋₁) step(t − i·dt): the same compiled loop, the same steps."""
    env = FlexibleArmEnv()
    _, info = env.reset(seed=3)
    y0 = info["state"].copy()
    n = 150
    actions = np.random.default_rng(0).uniform(-1, 1, (n, 2))
    states = np.array([env.step(a)[4]["state"] for a in actions])
    tau = actions * env.max_torque
    dt = env.dt
    exprs = [repr(float(tau[0, j])) + "".join(f" + ({float(tau[i, j] - tau[i - 1, j])!r})*step(t - {float(i * dt)!r})"
                                               for i in range(1, n)) for j in range(2)]
    res = simulate(env.model, (0.0, n * dt), ExpressionTorque(exprs), y0=y0, method="RK45-compiled", rtol=env.rtol,
                   atol=env.atol, t_eval=dt * np.arange(1, n + 1))
    assert res.success
    assert np.max(np.abs(res.y.T - states) / np.max(np.abs(states), axis=0)) < 1e-13
    assert res.nfev == int(env._run.stats()["nfev"])  # the same evaluations


def test_a_new_action_solves_the_manifold_to_the_integrators_share_not_to_round_off():
    """At each new action the AIM's manifold is solved anew for the new torque. It stops where the error of s̈ a
    Newton step leaves is within the integrator's share, as the stages' solves do: two Newton steps instead of
    the four that round-off took, with the episode as accurate against a run at rtol 1e-10."""
    from flexarm.equations import dynamics as dy

    actions = np.random.default_rng(0).uniform(-1, 1, (300, 2))
    runs = {}
    for rtol, atol in ((1e-6, 1e-9), (1e-10, 1e-13)):
        env = FlexibleArmEnv(rtol=rtol, atol=atol)
        env.reset(seed=3)
        for a in actions[:20]:  # past the start's converged solve
            env.step(a)
        stats0, s0 = env._run.ws.stats.copy(), env._run.stats()
        states = np.array([env.step(a)[4]["state"] for a in actions[20:]])
        tips = np.array([env._tip(y) for y in states])
        d = env._run.ws.stats - stats0
        kernel = d[dy.STAT_KERNEL] - 2 * env.model.form.fast.size * d[dy.STAT_JACOBIANS]  # (a Jacobian's own)
        runs[rtol] = (states, tips, d[dy.STAT_STEPS] / 280, (env._run.stats()["nfev"] - s0["nfev"]) / 280,
                      kernel / 280)
    states, tips, newton, nfev, kernel = runs[1e-6]
    assert nfev == 8  # the new slope, the six stages of one RK45 step, the manifold's check at the new state
    assert newton <= 9.05  # one Newton step each, and two for the new slope (four when solved to round-off)
    # kernel evaluations: one per stage and the check; the new slope's first Newton step starts from the check's
    # evaluation under the new torque (F and s̈ are affine in it), so it makes one, not two
    assert kernel == 8
    ref_states, ref_tips = runs[1e-10][:2]
    assert np.abs(tips - ref_tips).max() / np.ptp(ref_tips, axis=0).max() < 1e-7  # (3e-9 measured; rtol 1e-6)
    assert np.max(np.abs(states - ref_states) / np.abs(ref_states).max(axis=0)) < 1e-5  # (1.1e-6 measured)


def test_the_new_slopes_first_newton_step_from_the_kept_check_equals_one_from_a_kernel_evaluation():
    """Two arms with the same history; at one new action the second cannot use the kept evaluation (its flag
    cleared), so it evaluates the kernel under the new torque. The steps agree to round-off, one kernel evaluation
    apart."""
    from flexarm.equations import dynamics as dy

    actions = np.random.default_rng(1).uniform(-1, 1, (40, 2))
    envs = [FlexibleArmEnv(), FlexibleArmEnv()]
    for env in envs:
        env.reset(seed=4)
        for a in actions[:30]:
            env.step(a)
    assert envs[0]._run.ws.stats[dy.STAT_KEPT] == 1.0
    envs[1]._run.ws.stats[dy.STAT_KEPT] = 0.0
    before = [env._run.ws.stats[dy.STAT_KERNEL] for env in envs]
    states = [env.step(actions[30])[4]["state"] for env in envs]
    used = [env._run.ws.stats[dy.STAT_KERNEL] - b for env, b in zip(envs, before)]
    assert used[1] - used[0] == 1
    assert np.max(np.abs(states[0] - states[1]) / np.abs(states[1]).max()) < 1e-12
    for a in actions[31:]:  # and on from there, both with their kept checks
        states = [env.step(a)[4]["state"] for env in envs]
    assert np.max(np.abs(states[0] - states[1]) / np.abs(states[1]).max()) < 1e-12


def test_the_pd_baseline_solves_reach_and_a_random_policy_does_not():
    env = gym.make("flexarm/FlexibleArm-v0")
    policy = PDPolicy(env)
    results = {}
    for name in ("pd", "random"):
        solved = 0
        for episode in range(5):
            obs, _ = env.reset(seed=100 + episode)
            env.action_space.seed(episode)
            while True:
                a = policy(obs) if name == "pd" else env.action_space.sample()
                obs, reward, terminated, truncated, info = env.step(a)
                if terminated or truncated:
                    break
            solved += terminated
            if terminated:
                assert info["tip_error"] < env.unwrapped.tolerance
        results[name] = solved
    assert results == {"pd": 5, "random": 0}


def test_randomized_parameters_are_drawn_from_the_seeded_generator():
    env = FlexibleArmEnv(randomize={"link2.tip_mass": (0.4, 0.6), "link2.EI": (24.0, 28.0)}, sensor_noise=1e-4)
    _, a = env.reset(seed=1)
    _, b = env.reset(seed=1)
    _, c = env.reset(seed=2)
    assert a["params"] == b["params"] != c["params"]
    assert 0.4 <= a["params"]["link2.tip_mass"] <= 0.6 and 24.0 <= a["params"]["link2.EI"] <= 28.0
    assert env.model.full.arm.links[1].tip_mass == c["params"]["link2.tip_mass"]
    _, d = env.reset(options={"params": {"link2.tip_mass": 0.45}})
    assert d["params"] == {"link2.tip_mass": 0.45}


def test_state_observation_track_task_and_render():
    env = FlexibleArmEnv(task="track", observe="state", render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape and env.observation_names[-2:] == ["target_x", "target_y"]
    for _ in range(10):
        obs, r, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        assert not terminated
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    ax = env._render_axes
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)" and "deflection ×10" in ax.get_title()
    # the drawn flexible link's tip is the kernel's, its deflection magnified 10 times
    from flexarm.outputs.kinematics import arm_points

    q, _ = env.model.coordinates(env._z[: env.model.n_state], env._run.buf.hold)
    x, y = arm_points(env.model.full, q, 10.0)[1]
    drawn = [ln for ln in ax.get_lines() if len(ln.get_xdata()) == len(x)]
    assert any(np.allclose(ln.get_xdata(), x) and np.allclose(ln.get_ydata(), y) for ln in drawn)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="task = 'fly' is not allowed"):
        FlexibleArmEnv(task="fly")
    with pytest.raises(ValueError, match="max_torque"):
        FlexibleArmEnv(max_torque=0.0)


def test_randomize_ranges_are_checked_when_the_environment_is_made():
    """A reversed range or one reaching outside the field's allowed values is refused at construction, naming
    randomize and the field (not --fit); a misspelled field likewise."""
    with pytest.raises(ValueError, match=r"randomize\['link2.EI'\].*low <= high"):
        FlexibleArmEnv(randomize={"link2.EI": (30.0, 20.0)})
    with pytest.raises(ValueError, match=r"randomize\['link2.EI'\] low: link2.EI = -5 is not allowed; expected > 0"):
        FlexibleArmEnv(randomize={"link2.EI": (-5.0, 2.0)})
    with pytest.raises(ValueError, match=r"^randomize 'link2.ei'"):
        FlexibleArmEnv(randomize={"link2.ei": (20.0, 30.0)})
    env = FlexibleArmEnv(randomize={"link2.EI": (20.0, 30.0)})
    env.reset(seed=3)
    assert 20.0 <= env.params["link2.EI"] <= 30.0


def test_the_reach_settings_for_a_learner_scale_the_observation_and_reward_a_solved_step():
    """flexarm/FlexibleArmReach-v0: the same arm at a 20 ms period, its observation the task's (cos θ, sin θ,
    scaled rates, deflections and sensors, the tip's error and the target), its reward linear in the tip
    error plus the precision term 1 − exp(−(d/1 cm)²), and the PD's solving step earns the success bonus."""
    from flexarm.envs import REACH_SETTINGS
    from flexarm.envs.arm import DEFLECTION_SCALE, RATE_SCALE

    task = gym.make("flexarm/FlexibleArmReach-v0").unwrapped
    plain = FlexibleArmEnv(**{**REACH_SETTINGS, "observe": "sensors", "success_bonus": 0.0})
    names, plain_names = task.observation_names, plain.observation_names
    assert names == ["cos_theta_1", "cos_theta_2", "sin_theta_1", "sin_theta_2", "omega_1", "omega_2", "w_tip_2",
                     "strain_2_0", "error_x", "error_y", "near_x", "near_y", "target_x", "target_y"]
    assert task.dt == 0.02 and task.reward == "precision" and task.observation_space.shape == (14,)
    reach = 0.63
    expect = {"cos_theta_1": 1.0, "omega_1": 1 / RATE_SCALE, "w_tip_2": 1 / DEFLECTION_SCALE, "error_x": 1 / reach,
              "target_y": 1 / reach}
    for name, value in expect.items():
        assert task._scale[names.index(name)] == pytest.approx(value, rel=1e-12)
    obs_t, _ = task.reset(seed=7)
    obs_p, _ = plain.reset(seed=7)
    policy = PDPolicy(plain)
    for _ in range(150):
        a = policy(obs_p)
        np.testing.assert_allclose(policy(obs_p), PDPolicy(task)(obs_t), rtol=1e-5, atol=1e-6)
        x = dict(zip(plain_names, obs_p.astype(float)))
        for j in (1, 2):
            assert obs_t[names.index(f"cos_theta_{j}")] == pytest.approx(np.cos(x[f"theta_{j}"]), abs=1e-6)
            assert obs_t[names.index(f"sin_theta_{j}")] == pytest.approx(np.sin(x[f"theta_{j}"]), abs=1e-6)
            assert obs_t[names.index(f"omega_{j}")] == pytest.approx(x[f"omega_{j}"] / RATE_SCALE, rel=1e-6, abs=1e-9)
        assert obs_t[names.index("w_tip_2")] == pytest.approx(x["w_tip_2"] / DEFLECTION_SCALE, rel=1e-6, abs=1e-9)
        tip = task.model.full.tip_position(task.model.embed(task._z[: task.model.n_state])[0])
        err = (task._target - tip) / reach
        np.testing.assert_allclose(obs_t[names.index("error_x"): names.index("error_y") + 1], err, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(obs_t[names.index("near_x"): names.index("near_y") + 1], np.tanh(err * reach / 0.01),
                                   rtol=1e-5, atol=1e-6)
        obs_t, r_t, term_t, trunc_t, info = task.step(a)
        obs_p, r_p, term_p, trunc_p, info_p = plain.step(a)
        assert term_t == term_p and trunc_t == trunc_p
        d, w = info_p["tip_error"], float(obs_p[plain_names.index("w_tip_2")])
        formula = -0.02 * (d / 0.1 + 0.1 * w * w / 1e-6 + 0.01 * float(np.sum(np.asarray(a, float) ** 2))
                          + 1.0 - np.exp(-((d / 0.01) ** 2)))
        assert r_p == pytest.approx(formula, rel=1e-6, abs=1e-9)  # (w is the float32 observation)
        assert r_t == pytest.approx(r_p + (1.0 if term_t else 0.0), rel=1e-12)
        if term_t:
            break
    assert term_t and info["tip_error"] < task.tolerance
    assert np.hypot(*obs_t[names.index("error_x"): names.index("error_y") + 1]) * reach == pytest.approx(
        info["tip_error"], rel=1e-5)
    # the strain gauge's entry: 1 at the reading of the first mode bending the tip by 1 mm
    i = names.index("strain_2_0")
    y = np.zeros(plain.model.n_state)
    y[2] = 1e-6
    assert abs(task._scale[i] * (plain._C @ y[: plain.model.n_q])[0]) == pytest.approx(
        abs(plain._deflections(y)[0]) / DEFLECTION_SCALE, rel=1e-9)


def test_bad_learning_settings_are_refused():
    with pytest.raises(ValueError, match="reward = 'cubic' is not allowed; expected one of quadratic, linear, precision"):
        FlexibleArmEnv(reward="cubic")
    with pytest.raises(ValueError, match="success_bonus"):
        FlexibleArmEnv(success_bonus=-1.0)
    with pytest.raises(ValueError, match="observe = 'all' is not allowed; expected one of sensors, state, task"):
        FlexibleArmEnv(observe="all")


@pytest.mark.parametrize("kwargs, message", [
    ({"max_torque": float("inf")}, r"max_torque = inf is not allowed; expected one finite torque > 0"),
    ({"max_torque": [1.0, 2.0, 3.0]}, r"max_torque = \[1.0, 2.0, 3.0\] is not allowed"),
    ({"tolerance": -1.0}, r"tolerance = -1.0 is not allowed; expected a distance > 0"),
    ({"sensor_noise": float("nan")}, r"sensor_noise = nan is not allowed; expected a number >= 0"),
    ({"sensor_noise": -0.1}, r"sensor_noise = -0.1 is not allowed"),
    ({"rtol": 0.0}, r"rtol = 0.0, atol = 1e-09 are not allowed; expected numbers in \(0, 1\)"),
    ({"dt": "0.01"}, r"dt = '0.01' is not allowed; expected a number"),
])
def test_settings_out_of_range_are_refused_by_name(kwargs, message):
    """Each had been accepted, then failed later (a NaN reward, NumPy's "scale < 0", a ZeroDivisionError)."""
    with pytest.raises(ValueError, match=message):
        FlexibleArmEnv(**kwargs)


def test_bad_actions_and_reset_options_are_refused_and_inf_is_clipped():
    env = FlexibleArmEnv()
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(2, np.float32))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action = \[nan, 0.0\] is not allowed; expected numbers"):
        env.step(np.array([np.nan, 0.0], np.float32))  # (it had given a NaN reward)
    for bad in (np.zeros(3, np.float32), np.zeros((1, 2), np.float32), np.float32(0.5)):
        with pytest.raises(ValueError, match=r"action of shape .* is not allowed; expected \(2,\)"):
            env.step(bad)
    _, r_inf, *_ = env.step(np.array([np.inf, -np.inf], np.float32))
    env.reset(seed=0)
    _, r_one, *_ = env.step(np.array([1.0, -1.0], np.float32))
    assert r_inf == r_one  # ±inf is ±1
    for options, message in (({"target": [0.4, 0.1, 0.0]}, r"'target'.*expected the tip's x and y \(m\)"),
                             ({"target": 0.3}, r"'target'.*expected the tip's x and y"),  # (not the point (0.3, 0.3))
                             ({"theta0": [np.nan, 0.0]}, r"'theta0'.*expected 2 finite numbers"),
                             ({"theta_goal": [0.1]}, r"'theta_goal'.*expected 2 finite numbers \(rad, one per joint\)"),
                             ({"thetta0": [1.0, 1.0]}, r"'thetta0'.* is not allowed; the options are params, theta0")):
        with pytest.raises(ValueError, match=message):
            env.reset(seed=0, options=options)
    _, info = env.reset(seed=0, options={"theta0": 0.1, "theta_goal": 0.3})  # one number: every joint
    assert np.array_equal(info["state"][:2], [0.1, 0.1])
    assert np.allclose(info["target"], env._rigid_tip(np.array([0.3, 0.3])), rtol=0, atol=1e-15)
    vec = flexarm.envs.FlexibleArmVectorEnv(num_envs=2)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions\[1\] = \[nan, 0.0\] is not allowed"):
        vec.step(np.array([[0.0, 0.0], [np.nan, 0.0]]))
