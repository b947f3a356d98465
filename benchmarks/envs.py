"""Throughput of the Gymnasium environment, in MuJoCo testspeed's terms: steps/s, real-time factor, time per step.

    python benchmarks/envs.py [--steps 50000] [--arms 64]

One environment (the AIM(1 of 3) seed arm, dt = 2 ms, random actions, resets included), then ``--arms``
arms stepped together, side by side in one run: ``gymnasium.make_vec`` at its default (the environment's
vector entry point, ``FlexibleArmVectorEnv``: one compiled call per step, threads over the cores allowed),
the same with one thread, and Gymnasium's ``SyncVectorEnv`` of ``gym.make`` environments.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    import gymnasium as gym

    import flexarm.envs  # noqa: F401  (registers flexarm/FlexibleArm-v0)

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=50_000)
    ap.add_argument("--arms", type=int, default=64)
    args = ap.parse_args()
    env = gym.make("flexarm/FlexibleArm-v0").unwrapped
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (args.steps, env.n)).astype(np.float32)
    for a in actions[:100]:  # load the compiled loop
        env.step(a)
    env.reset(seed=0)
    start = time.perf_counter()
    resets = 0
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
            resets += 1
    wall = time.perf_counter() - start
    print(f"model: {env.model.describe()}, dt = {env.dt * 1e3:g} ms, {args.steps} steps, {resets} resets")
    print(f"  one environment:  {args.steps / wall:10,.0f} steps/s   real-time factor {env.dt * args.steps / wall:7.1f}"
          f"   {1e6 * wall / args.steps:6.1f} µs per step")
    n = max(1, args.steps // args.arms)
    acts = np.random.default_rng(1).uniform(-1, 1, (n, args.arms, env.n)).astype(np.float32)

    def run(vec, label: str) -> float:
        vec.reset(seed=0)
        vec.step(acts[0])  # load the compiled calls
        start = time.perf_counter()
        for a in acts:
            vec.step(a)
        wall = time.perf_counter() - start
        vec.close()
        rate = n * args.arms / wall
        print(f"  {args.arms} arms, {label}: {rate:10,.0f} arm-steps/s   {1e6 * wall / n:8.0f} µs per vector step")
        return rate

    batched = run(gym.make_vec("flexarm/FlexibleArm-v0", num_envs=args.arms), "make_vec (vector entry point)")
    single = run(gym.make_vec("flexarm/FlexibleArm-v0", num_envs=args.arms, threads=1),
                 "make_vec, threads=1")
    sync = run(gym.vector.SyncVectorEnv([lambda: gym.make("flexarm/FlexibleArm-v0") for _ in range(args.arms)]),
               "SyncVectorEnv")
    print(f"  ratios: make_vec / SyncVectorEnv {batched / sync:.2f}, threads / one thread {batched / single:.2f}")

if __name__ == "__main__":
    main()
