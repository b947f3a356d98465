"""The batched environment: N arms in one compiled call equal N single environments in a SyncVectorEnv."""

from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import flexarm.envs  # noqa: E402  (registers flexarm/FlexibleArm-v0)
from flexarm.envs.arm import FlexibleArmEnv  # noqa: E402
from flexarm.envs.policies import PDPolicy  # noqa: E402
from flexarm.envs.vector import FlexibleArmVectorEnv  # noqa: E402

N = 4
RANDOMIZED = {"randomize": {"link2.tip_mass": (0.4, 0.6), "link2.EI": (24.0, 28.0)}, "sensor_noise": 1e-4}


def _same(a, b, path="info") -> None:
    """Exactly equal, nested infos included (dicts of arrays, object arrays of strings or arrays)."""
    if isinstance(a, dict):
        assert set(a) == set(b), f"{path}: keys {sorted(set(a) ^ set(b))} differ"
        for key in a:
            _same(a[key], b[key], f"{path}[{key!r}]")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert a.shape == b.shape, path
        for x, y in zip(a, b):
            if isinstance(x, dict):
                _same(x, y, path)
            elif isinstance(x, np.ndarray):
                np.testing.assert_array_equal(x, y, err_msg=path)
            else:
                assert x == y, f"{path}: {x!r} != {y!r}"
    else:
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=path)
        assert np.asarray(a).dtype == np.asarray(b).dtype, path


def _compare(kwargs: dict, mode: str, steps: int, seed: int = 3, stagger: int | None = None) -> int:
    """Step the batched and the synchronous vector env with the same actions; returns the episodes ended.
    ``stagger``: at that step, arms 0 and 2 alone are reset (with parameters set), so that afterwards some
    arms end their episodes while the others step."""
    vec = FlexibleArmVectorEnv(N, autoreset_mode=mode, **kwargs)
    ref = gym.vector.SyncVectorEnv([lambda: FlexibleArmEnv(**kwargs) for _ in range(N)],
                                   autoreset_mode=gym.vector.AutoresetMode(mode))
    obs, info = vec.reset(seed=seed)
    obs_ref, info_ref = ref.reset(seed=seed)
    np.testing.assert_array_equal(obs, obs_ref)
    _same(info, info_ref)
    actions = np.random.default_rng(seed).uniform(-1.2, 1.2, (steps, N, 2)).astype(np.float32)
    ended = 0
    for k, a in enumerate(actions):
        if k == stagger:
            mask = np.array([True, False, True, False])
            opts = {"params": {"link2.EI": 22.0 + k}}
            for env in (vec, ref):
                obs, info = env.reset(seed=seed + 100, options={**opts, "reset_mask": mask.copy()})
                if env is vec:
                    first = (obs, info)
            np.testing.assert_array_equal(first[0], obs)
            _same(first[1], info)
        out, out_ref = vec.step(a), ref.step(a)
        for x, y, name in zip(out[:4], out_ref[:4], ("observation", "reward", "terminated", "truncated")):
            np.testing.assert_array_equal(x, y, err_msg=f"step {k}: {name}")
            assert x.dtype == y.dtype and x.shape == y.shape, name
        _same(out[4], out_ref[4], f"step {k}: info")
        ended += int(np.sum(out[2] | out[3]))
    vec.close()
    return ended


def test_make_vec_builds_the_batched_env_and_sync_mode_still_gives_gymnasiums():
    vec = gym.make_vec("flexarm/FlexibleArm-v0", num_envs=3)
    assert isinstance(vec.unwrapped, FlexibleArmVectorEnv)
    single = FlexibleArmEnv().observation_space
    assert vec.num_envs == 3 and vec.observation_space.shape == (3, *single.shape) and vec.action_space.shape == (3, 2)
    assert vec.single_observation_space == single
    assert vec.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    assert 1 <= vec.unwrapped.threads <= 3
    vec.close()
    sync = gym.make_vec("flexarm/FlexibleArm-v0", num_envs=2, vectorization_mode="sync")
    assert isinstance(sync, gym.vector.SyncVectorEnv)
    sync.close()


def test_equals_sync_vector_env_step_for_step_through_next_step_resets():
    """Short episodes (horizon 0.1 s = 50 steps): every arm is reset twice on the way, its action ignored."""
    assert _compare({"horizon": 0.1}, "NextStep", 130) == 2 * N


def test_equals_sync_vector_env_with_randomized_arms_noise_and_same_step_resets():
    """Each arm's parameters, targets and noise come from its own generator (seed + i), as in N single envs."""
    assert _compare({"horizon": 0.06, **RANDOMIZED}, "SameStep", 70, seed=8) == 2 * N


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_equals_sync_vector_env_when_some_arms_reset_while_others_step(mode):
    """Arms 0 and 2 reset alone at step 7 with a parameter set; their episodes then end 7 steps after the others'."""
    ended = _compare({"horizon": 0.05, **RANDOMIZED}, mode, 70, seed=2, stagger=7)
    assert ended == 2 * N  # 25 steps an episode: arms 1 and 3 end near steps 25 and 50, arms 0 and 2 near 32 and 57


def test_equals_sync_vector_env_on_track_with_the_state_observed():
    assert _compare({"horizon": 0.08, "task": "track", "observe": "state"}, "NextStep", 90, seed=1) == 2 * N


def test_reset_seeds_arm_i_with_seed_plus_i_and_threads_do_not_change_the_result():
    singles = [FlexibleArmEnv() for _ in range(N)]
    obs_single = np.array([env.reset(seed=21 + i)[0] for i, env in enumerate(singles)])
    from flexarm.envs.vector import _cores

    runs = []
    for threads in sorted({1, min(2, _cores())}):
        vec = FlexibleArmVectorEnv(N, threads=threads)
        obs, _ = vec.reset(seed=21)
        np.testing.assert_array_equal(obs, obs_single)
        actions = np.random.default_rng(2).uniform(-1, 1, (40, N, 2))
        runs.append(np.array([vec.step(a)[0] for a in actions]))
        vec.close()
    np.testing.assert_array_equal(runs[0], runs[-1])


def test_the_pd_baseline_solves_reach_on_every_arm_of_a_batch():
    vec = FlexibleArmVectorEnv(N)
    policy = PDPolicy(vec.envs[0])
    obs, _ = vec.reset(seed=100)
    solved = np.zeros(N, dtype=bool)
    errors = np.full(N, np.inf)
    for _ in range(1500):
        obs, _, terminated, truncated, info = vec.step(np.array([policy(o) for o in obs]))
        first = terminated & ~solved
        errors[first] = info["tip_error"][first]
        solved |= terminated
        assert not np.any(truncated & ~solved)
        if solved.all():
            break
    vec.close()
    assert solved.all()
    assert np.all(errors < vec.envs[0].tolerance)


def test_a_partial_reset_keeps_the_other_arms():
    vec = FlexibleArmVectorEnv(N)
    vec.reset(seed=4)
    for a in np.random.default_rng(0).uniform(-1, 1, (20, N, 2)):
        obs, *_ = vec.step(a)
    mask = np.array([True, False, True, False])
    again, info = vec.reset(seed=4, options={"reset_mask": mask})
    fresh, _ = FlexibleArmVectorEnv(N).reset(seed=4)
    np.testing.assert_array_equal(again[mask], fresh[mask])
    np.testing.assert_array_equal(again[~mask], obs[~mask])
    assert info["_t"].tolist() == mask.tolist()
    vec.close()


@pytest.mark.parametrize("kwargs, field", [({"num_envs": 0}, "num_envs"), ({"threads": 999}, "threads"),
                                           ({"autoreset_mode": "sometimes"}, "autoreset_mode"),
                                           ({"task": "fly"}, "task")])
def test_bad_arguments_are_refused_by_name(kwargs, field):
    with pytest.raises(ValueError, match=field):
        FlexibleArmVectorEnv(**{"num_envs": 2, **kwargs})


def test_a_bad_reset_mask_or_step_before_reset_is_refused():
    vec = FlexibleArmVectorEnv(2)
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="reset every arm first"):
        vec.reset(options={"reset_mask": np.array([True, False])})
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="reset_mask"):
        vec.reset(options={"reset_mask": np.array([1, 0])})
    with pytest.raises(ValueError, match="seed"):
        vec.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match=r"actions of shape \(3,\) are not allowed; expected \(2, 2\)"):
        vec.step(np.zeros(3))
    vec.close()


def test_equals_sync_vector_env_on_the_learners_reach_settings():
    from flexarm.envs import REACH_SETTINGS

    assert _compare({**REACH_SETTINGS, "horizon": 0.3, "sensor_noise": 1e-4}, "SameStep", 40, seed=5) == 2 * N


def test_parameters_set_at_reset_reach_the_batch():
    """reset(options={"params": ...}) rebuilds the arm; the batch then uses its sensor rows, as the single env."""
    kwargs = {"horizon": 0.04}
    opts = {"params": {"link2.EI": 20.0, "link2.tip_mass": 0.7}}
    vec = FlexibleArmVectorEnv(2, **kwargs)
    ref = gym.vector.SyncVectorEnv([lambda: FlexibleArmEnv(**kwargs) for _ in range(2)])
    for env in (vec, ref):
        env.reset(seed=0)
        env.reset(seed=0, options={**opts, "reset_mask": np.array([False, True])})  # arm 1 alone rebuilt
    assert vec.envs[1].model.full.arm.links[1].EI == 20.0 and vec.envs[0].model.full.arm.links[1].EI != 20.0
    assert not np.allclose(vec.envs[0]._C, vec.envs[1]._C)
    for a in np.random.default_rng(0).uniform(-1, 1, (30, 2, 2)):
        out, out_ref = vec.step(a), ref.step(a)
        for x, y in zip(out[:4], out_ref[:4]):
            np.testing.assert_array_equal(x, y)
        _same(out[4], out_ref[4])
    vec.close()
