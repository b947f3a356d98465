"""PPO (stable-baselines3, documented hyperparameters) on ``reach`` with the batched environment.

    pip install 'flexarm[rl]'        # stable-baselines3 (and torch)
    python benchmarks/learn.py [--steps 1000000] [--arms 64] [--seeds 0 1 2 3 4] [--scenario TOML] [--out out/learn]

The task is ``flexarm/FlexibleArmReach-v0`` (docs/envs.md gives its settings and their reasons): the seed arm,
AIM(1 of 3), a 20 ms control period over a 3 s horizon, the task's observation (order one), a reward linear in
the tip error with a precision term in its last centimetre, and a success bonus. PPO trains on ``--arms`` arms
of ``gymnasium.make_vec`` (the compiled batch, autoreset "SameStep"). Afterwards the deterministic policy, the
joint PD baseline and an LQR (the AIM(1 of 3) model linearized at each episode's goal angles, reading the
model's state, the entries of ``observe="state"``) each run the same 10 held-out seeds. The script prints each
one's success rate (reach solved: tip within 5 mm, joints and link at rest) and mean time to solve, and writes
the learning curve (``learning.png``) and ``learn.json`` under ``--out``. With several ``--seeds`` each training
seed is trained in turn, its files under ``--out``/seed<N>, and a table of them all is printed and written to
``seeds.json``: one training seed is not a result.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

HELD_OUT = tuple(range(10_000, 10_010))  # the seeds of the evaluation episodes (training draws others)

#: PPO's hyperparameters: stable-baselines3's defaults but for the rollout length and the batch size, which
#: scale with the 64 arms (64 x 64 = 4,096 samples per update, in 4 minibatches of 1,024).
PPO_SETTINGS = {"n_steps": 64, "batch_size": 1024, "n_epochs": 10, "learning_rate": 3e-4, "gamma": 0.99,
                "gae_lambda": 0.95, "clip_range": 0.2, "ent_coef": 0.0, "vf_coef": 0.5, "max_grad_norm": 0.5}


def sb3_vec_env(vec):
    """stable-baselines3's VecEnv over a FlexibleArmVectorEnv built with autoreset_mode="SameStep" (the arm is
    reset in the step that ends its episode, its last observation in info["final_obs"], as SB3 expects)."""
    from gymnasium.vector import AutoresetMode
    from stable_baselines3.common.vec_env import VecEnv

    if vec.autoreset_mode != AutoresetMode.SAME_STEP:
        raise ValueError(f"autoreset_mode = {vec.autoreset_mode.value!r} is not allowed; expected 'SameStep'")

    class Batch(VecEnv):
        def __init__(self) -> None:
            super().__init__(vec.num_envs, vec.single_observation_space, vec.single_action_space)
            self._actions = None

        def reset(self):
            seeds = list(self._seeds) if self._seeds and self._seeds[0] is not None else None
            obs, _ = vec.reset(seed=seeds)
            self._reset_seeds()
            return obs

        def step_async(self, actions) -> None:
            self._actions = actions

        def step_wait(self):
            obs, rewards, terminated, truncated, info = vec.step(self._actions)
            dones = terminated | truncated
            infos = [{} for _ in range(vec.num_envs)]
            failed = info.get("final_info", {}).get("_failure", np.zeros(vec.num_envs, dtype=bool))
            for i in np.flatnonzero(dones):
                infos[i]["terminal_observation"] = info["final_obs"][i]
                # a time limit is bootstrapped from the last observation; a failed integration is not
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i] and not failed[i])
                infos[i]["is_success"] = bool(terminated[i])
            return obs, rewards.astype(np.float32), dones, infos

        def close(self) -> None:
            vec.close()

        def get_attr(self, attr_name, indices=None):
            return [getattr(vec.envs[i], attr_name) for i in self._get_indices(indices)]

        def set_attr(self, attr_name, value, indices=None) -> None:
            for i in self._get_indices(indices):
                setattr(vec.envs[i], attr_name, value)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [getattr(vec.envs[i], method_name)(*args, **kwargs) for i in self._get_indices(indices)]

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False for _ in self._get_indices(indices)]

    return Batch()


def evaluate(policy, seeds=HELD_OUT, **kwargs) -> dict:
    """Run ``policy(obs, env)`` on one episode per seed; success rate and mean time to solve."""
    import gymnasium as gym

    env = gym.make("flexarm/FlexibleArmReach-v0", **kwargs).unwrapped
    solved, times, returns = 0, [], []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        total = 0.0
        while True:
            obs, reward, terminated, truncated, info = env.step(policy(obs, env))
            total += reward
            if terminated or truncated:
                break
        solved += bool(terminated)
        returns.append(total)
        if terminated:
            times.append(info["t"])
    return {"success": solved / len(seeds), "mean_time_s": float(np.mean(times)) if times else None,
            "mean_return": float(np.mean(returns))}


def pd_policy():
    """The joint PD baseline (flexarm.envs.policies.PDPolicy), one per environment."""
    from flexarm.envs.policies import PDPolicy

    policies = {}

    def act(obs, env):
        if id(env) not in policies:
            policies[id(env)] = PDPolicy(env)
        return policies[id(env)](obs)

    return act


def lqr_policy():
    """flexarm's LQR (control.design.lqr) of the environment's model linearized at each episode's goal angles,
    reading the model's state (weights: 100 on the joint angles, 1 on the modal coordinates and the joint
    rates, 0.01 on the modal rates; r = 1)."""
    from flexarm.analysis.linear import linearize
    from flexarm.control.design import lqr
    from flexarm.envs.policies import two_link_ik

    cache = {}

    def act(obs, env):
        if env._k == 0 or id(env) not in cache:
            lengths = [link.length for link in env.scenario.arm.links]
            goal = two_link_ik(*env._target, *lengths, env._theta_start)
            lin = linearize(env.model, list(goal))
            nq, nj = env.model.n_q, env.n
            weights = [100.0] * nj + [1.0] * (nq - nj) + [1.0] * nj + [0.01] * (nq - nj)
            cache[id(env)] = lqr(lin, dict(zip(lin.state_labels, weights)), r=1.0)
        fb = cache[id(env)]
        x = env._z[: env.model.n_state] - fb.x0
        return np.clip((fb.tau0 - fb.K @ x) / env.max_torque, -1, 1).astype(np.float32)

    return act


def train(seed: int, steps: int, arms: int, out: Path, scenario: str | None = None) -> dict:
    """Train PPO with training seed ``seed`` for ``steps`` environment steps on ``arms`` batched arms of
    ``scenario`` (None: the environment's default arm), then run the policy, the PD and the LQR on the held-out
    seeds; writes ``ppo_reach.zip``, ``learn.json`` and ``learning.png`` under ``out`` and returns the summary."""
    import gymnasium as gym
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    import flexarm.envs  # noqa: F401
    from flexarm.io import write_json
    from flexarm.plots import save_figure

    out.mkdir(parents=True, exist_ok=True)
    kw = {} if scenario is None else {"scenario": scenario}
    vec = gym.make_vec("flexarm/FlexibleArmReach-v0", num_envs=arms, autoreset_mode="SameStep", **kw)
    venv = sb3_vec_env(vec.unwrapped)
    venv.seed(seed)

    class Curve(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.rows: list[tuple[int, float, float, float]] = []
            self.ep_returns = np.zeros(arms)
            self.window: list[tuple[float, bool]] = []
            self.start = time.perf_counter()

        def _on_step(self) -> bool:
            self.ep_returns += self.locals["rewards"]
            for i in np.flatnonzero(self.locals["dones"]):
                self.window.append((self.ep_returns[i], bool(self.locals["infos"][i].get("is_success"))))
                self.ep_returns[i] = 0.0
            if self.num_timesteps % (arms * PPO_SETTINGS["n_steps"] * 4) < arms and self.window:
                last = self.window[-200:]
                row = (self.num_timesteps, float(np.mean([r for r, _ in last])), float(np.mean([s for _, s in last])),
                       time.perf_counter() - self.start)
                self.rows.append(row)
                print(f"  seed {seed}: {row[0]:>9,} steps  return {row[1]:8.2f}  success {row[2]:5.2f}  "
                      f"{row[3]:6.0f} s", flush=True)
            return True

    curve = Curve()
    model = PPO("MlpPolicy", venv, seed=seed, verbose=0, device="cpu", **PPO_SETTINGS)
    start = time.perf_counter()
    model.learn(total_timesteps=steps, callback=curve)
    train_s = time.perf_counter() - start
    model.save(out / "ppo_reach")

    results = {
        "ppo": evaluate(lambda obs, env: model.predict(obs, deterministic=True)[0], **kw),
        "pd": evaluate(pd_policy(), **kw),
        "lqr": evaluate(lqr_policy(), **kw),
    }
    summary = {"seed": seed, "scenario": scenario, "steps": steps, "arms": arms, "train_s": train_s,
               "ppo_settings": PPO_SETTINGS, "held_out_seeds": list(HELD_OUT), "results": results, "curve": curve.rows}
    write_json(summary, out / "learn.json")
    fig, ax = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    rows = np.array(curve.rows) if curve.rows else np.zeros((0, 4))
    ax[0].plot(rows[:, 0], rows[:, 1])
    ax[0].set_ylabel("episode return")
    ax[1].plot(rows[:, 0], rows[:, 2])
    ax[1].set_ylabel("success (last 200 episodes)")
    ax[1].set_xlabel("environment steps")
    fig.suptitle(f"PPO on flexarm/FlexibleArmReach-v0, training seed {seed}")
    save_figure(fig, out / "learning.png")
    plt.close(fig)
    print(f"seed {seed}: trained {steps:,} steps in {train_s:.0f} s")
    for name, r in results.items():
        print(f"  {name:4s}: success {r['success']:.0%} on {len(HELD_OUT)} held-out seeds, mean time "
              f"{r['mean_time_s'] if r['mean_time_s'] is None else round(r['mean_time_s'], 2)} s, "
              f"return {r['mean_return']:.1f}")
    return summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=1_000_000)
    ap.add_argument("--arms", type=int, default=64)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0], help="PPO training seeds, trained one after another")
    ap.add_argument("--scenario", default=None, help="the arm (a scenario TOML; default: the environment's)")
    ap.add_argument("--out", default="out/learn")
    args = ap.parse_args()
    if args.scenario is not None and not Path(args.scenario).is_file():
        ap.error(f"--scenario = {args.scenario!r} is not allowed; expected a scenario TOML file")
    for name in ("steps", "arms"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} = {getattr(args, name)} is not allowed; expected an integer >= 1")
    out = Path(args.out)
    runs = [train(seed, args.steps, args.arms, out / f"seed{seed}" if len(args.seeds) > 1 else out, args.scenario)
            for seed in args.seeds]
    if len(runs) > 1:
        from flexarm.io import write_json

        solved = [round(r["results"]["ppo"]["success"] * len(HELD_OUT)) for r in runs]
        print(f"\n| PPO training seed | held-out success | mean time to solve | training |\n|---|---:|---:|---:|")
        for r, k in zip(runs, solved):
            t = r["results"]["ppo"]["mean_time_s"]
            print(f"| {r['seed']} | {k} of {len(HELD_OUT)} | {'-' if t is None else f'{t:.2f} s'} | {r['train_s']:.0f} s |")
        print(f"all seeds: {sum(solved)} of {len(HELD_OUT) * len(runs)} held-out episodes solved "
              f"({sum(solved) / (len(HELD_OUT) * len(runs)):.0%})")
        write_json({"seeds": list(args.seeds), "solved": solved, "episodes_per_seed": len(HELD_OUT),
                    "success": sum(solved) / (len(HELD_OUT) * len(runs)),
                    "runs": [{k: r[k] for k in ("seed", "train_s", "results")} for r in runs]}, out / "seeds.json")


if __name__ == "__main__":
    main()
