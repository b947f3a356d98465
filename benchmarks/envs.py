"""Throughput of the Gymnasium environment, in MuJoCo testspeed's terms: steps/s, real-time factor, time per step.

    python benchmarks/envs.py [--steps 50000] [--arms 64]
    python benchmarks/envs.py --baseline REV [--pairs 3]

One environment (the AIM(1 of 3) seed arm, dt = 2 ms, random actions, resets included), then ``--arms``
arms stepped together, side by side in one run: ``gymnasium.make_vec`` at its default (the environment's
vector entry point, ``FlexibleArmVectorEnv``: one compiled call per step, threads over the cores allowed),
the same with one thread, and Gymnasium's ``SyncVectorEnv`` of ``gym.make`` environments.

With ``--baseline REV`` this revision and flexarm at git revision REV (its ``src`` and ``examples``, compiled
into a cache of their own on the first run) are measured in ``--pairs`` pairs of processes, alternating, and
each pair's ratio is printed: ``gym.make`` with its default wrappers (the fastest of 40 rounds of 1,000 steps),
and the 64 arms with one thread and at the default (the fastest of 6 rounds of 200 steps).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    import gymnasium as gym

    import flexarm.envs  # noqa: F401  (registers flexarm/FlexibleArm-v0)

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=50_000)
    ap.add_argument("--arms", type=int, default=64)
    ap.add_argument("--baseline", default=None, help="git revision measured side by side, in alternating processes")
    ap.add_argument("--pairs", type=int, default=3, help="with --baseline: pairs of processes (this revision, REV)")
    ap.add_argument("--measure", action="store_true", help=argparse.SUPPRESS)  # one process of --baseline
    args = ap.parse_args()
    if args.steps < 1 or args.arms < 1 or args.pairs < 1:
        ap.error(f"--steps {args.steps}, --arms {args.arms}, --pairs {args.pairs}: each must be an integer >= 1")
    if args.measure:
        print("JSON" + json.dumps(measure(args.arms)))
        return
    if args.baseline:
        return side_by_side(args.baseline, args.pairs, args.arms)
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


def measure(arms: int) -> dict:
    """One process of ``--baseline``: ``gym.make`` with its wrappers, then ``arms`` arms with one thread and at
    the default; the fastest rounds of each, in steps (arm-steps) per second."""
    import gymnasium as gym

    import flexarm.envs  # noqa: F401

    env = gym.make("flexarm/FlexibleArm-v0")
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (40_200, 2)).astype(np.float32)
    for a in actions[:200]:  # load the compiled loop
        env.step(a)
    best, k = np.inf, 200
    for _ in range(40):
        start = time.perf_counter()
        for _ in range(1000):
            _, _, terminated, truncated, _ = env.step(actions[k])
            k += 1
            if terminated or truncated:
                env.reset()
        best = min(best, time.perf_counter() - start)
    out = {"gym_make": 1000 / best}
    acts = np.random.default_rng(1).uniform(-1, 1, (1201, arms, 2)).astype(np.float32)
    for label, kwargs in (("vector_one_thread", {"threads": 1}), ("vector_default", {})):
        vec = gym.make_vec("flexarm/FlexibleArm-v0", num_envs=arms, **kwargs)
        vec.reset(seed=0)
        vec.step(acts[0])
        best = np.inf
        for r in range(6):
            start = time.perf_counter()
            for a in acts[1 + 200 * r : 1 + 200 * (r + 1)]:
                vec.step(a)
            best = min(best, time.perf_counter() - start)
        vec.close()
        out[label] = 200 * arms / best
    return out


def side_by_side(rev: str, pairs: int, arms: int) -> None:
    """This revision and ``rev`` in ``pairs`` pairs of alternating processes; a row and ratios per pair."""
    with tempfile.TemporaryDirectory() as tmp:
        try:
            archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "src/flexarm", "examples"],
                                     check=True, capture_output=True).stdout
        except subprocess.CalledProcessError as err:
            sys.exit(f"--baseline {rev!r}: git archive failed: {err.stderr.decode().strip()}")
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        trees = {"this revision": (ROOT / "src", None), rev: (Path(tmp) / "src", Path(tmp) / "numba_cache")}

        def once(label: str) -> dict:
            src, cache = trees[label]
            env = dict(os.environ, PYTHONPATH=str(src))
            if cache is not None:
                env["NUMBA_CACHE_DIR"] = str(cache)
            out = subprocess.run([sys.executable, __file__, "--measure", "--arms", str(arms)], env=env,
                                 capture_output=True, text=True, timeout=3600)
            if out.returncode != 0:
                sys.exit(f"{label}: the measurement failed:\n{out.stderr[-2000:]}")
            return json.loads([ln for ln in out.stdout.splitlines() if ln.startswith("JSON")][-1][4:])

        print(f"compiling {rev} into a cache of its own (once; a few minutes) ...", flush=True)
        once(rev)
        keys = ("gym_make", "vector_one_thread", "vector_default")
        print(f"\n| pair | process | gym.make (steps/s) | {arms} arms, 1 thread (arm-steps/s) | {arms} arms, default |")
        print("|---:|---|---:|---:|---:|")
        ratios = {k: [] for k in keys}
        for p in range(pairs):
            new, old = once("this revision"), once(rev)
            for label, r in (("this revision", new), (rev, old)):
                print(f"| {p + 1} | {label} | " + " | ".join(f"{r[k]:,.0f}" for k in keys) + " |")
            for k in keys:
                ratios[k].append(new[k] / old[k])
            print(f"| {p + 1} | ratio | " + " | ".join(f"{ratios[k][-1]:.3f}" for k in keys) + " |", flush=True)
        print("\nmedian ratio (this revision / " + rev + "): "
              + ", ".join(f"{k} {statistics.median(v):.3f}" for k, v in ratios.items()))


if __name__ == "__main__":
    main()
