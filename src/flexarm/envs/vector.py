"""``FlexibleArmVectorEnv``: N arms of ``FlexibleArmEnv`` stepped together in one compiled call.

``gymnasium.make_vec("flexarm/FlexibleArm-v0", num_envs=N)`` builds it (it is the environment's vector entry
point; ``vectorization_mode="sync"`` still gives Gymnasium's ``SyncVectorEnv``). Each step advances every arm
by :func:`flexarm.simulation.integrators.advance_batch`, the compiled loop of ``flexarm simulate`` run over a
list of arms with the GIL released, the arms split into ``threads`` ranges stepped at once. Rewards,
terminations and observations are then computed for the whole batch with NumPy.

- **The same as N single environments.** ``reset(seed=s)`` seeds arm i with s + i, as ``SyncVectorEnv`` does;
  from there every observation, reward, termination, truncation and info equals that of N
  ``FlexibleArmEnv`` in a ``SyncVectorEnv``, step for step (tested), for both tasks, randomized parameters
  and sensor noise included.
- **Autoreset** follows Gymnasium 1.x: ``"NextStep"`` (the default, as ``SyncVectorEnv``: the step after an
  episode ends resets that arm, ignores its action and returns reward 0) or ``"SameStep"`` (the arm is reset
  at once; its last observation and info are in ``info["final_obs"]`` and ``info["final_info"]``).
- **Threads**: by default as many as the cores this process may use (``os.sched_getaffinity``), at most one
  per arm.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..equations.model import entry_point
from ..simulation import integrators as ig
from .arm import FlexibleArmEnv, step_outcome

__all__ = ["FlexibleArmVectorEnv", "AUTORESET_MODES"]

#: the autoreset modes offered (Gymnasium's AutoresetMode values).
AUTORESET_MODES = (AutoresetMode.NEXT_STEP.value, AutoresetMode.SAME_STEP.value)


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # (not on Linux)
        return os.cpu_count() or 1


class FlexibleArmVectorEnv(VectorEnv):
    """``num_envs`` arms of ``FlexibleArmEnv(**kwargs)`` stepped in one compiled call (see the module notes).

    Parameters
    ----------
    num_envs : the number of arms (≥ 1).
    threads : threads that step the arms (default: the cores allowed, at most ``num_envs``).
    autoreset_mode : ``"NextStep"`` (default) or ``"SameStep"``, or a ``gymnasium.vector.AutoresetMode``.
    **kwargs : the arguments of :class:`~flexarm.envs.arm.FlexibleArmEnv`, the same for every arm.
    """

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, *, threads: int | None = None,
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP, **kwargs: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs = {num_envs!r} is not allowed; expected an integer >= 1 (arms)")
        mode = autoreset_mode.value if isinstance(autoreset_mode, AutoresetMode) else autoreset_mode
        if mode not in AUTORESET_MODES:
            raise ValueError(f"autoreset_mode = {autoreset_mode!r} is not allowed; expected one of "
                             f"{', '.join(AUTORESET_MODES)}")
        cores = _cores()
        if threads is not None and (isinstance(threads, bool) or not isinstance(threads, (int, np.integer))
                                    or not 1 <= threads <= cores):
            raise ValueError(f"threads = {threads!r} is not allowed; expected an integer from 1 to {cores} "
                             "(the cores this process may use)")
        self.num_envs = int(num_envs)
        self.autoreset_mode = AutoresetMode(mode)
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        first = FlexibleArmEnv(**kwargs)
        self.envs = [first] + [first.spawn() for _ in range(self.num_envs - 1)]
        self.render_mode = first.render_mode
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(first.observation_space, self.num_envs)
        self.action_space = batch_space(first.action_space, self.num_envs)
        self.threads = min(int(threads or cores), self.num_envs)
        self._pool = ThreadPoolExecutor(self.threads - 1) if self.threads > 1 else None
        step = -(-self.num_envs // self.threads)
        self._ranges = [(lo, min(lo + step, self.num_envs)) for lo in range(0, self.num_envs, step)]
        N, nj, ns = self.num_envs, first.n, first.model.n_state
        self._nj, self._ns, self._nq = nj, ns, first.model.n_q
        self._rows = np.asarray(first._flex_rows, dtype=np.int64)
        self._frame = None  # (N, links + 1, 5): each arm's kernel frame at its last evaluation
        self._k = np.zeros(N, dtype=np.int64)
        self._autoreset = np.zeros(N, dtype=bool)
        self._hold = np.zeros((N, nj))
        self._t1 = np.zeros(N)
        self._status = np.zeros(N, dtype=np.int64)
        self._targets = np.zeros((N, 2))
        self._C = None  # each arm's sensor rows once a reset has set parameters (until then the first arm's)
        self._params: dict[str, np.ndarray] = {}  # each arm's drawn parameters by name, and where drawn
        self._params_mask: dict[str, np.ndarray] = {}
        self._runs = None  # the compiled list of the arms' runs, made at the first reset (which resets every arm)
        self._loop = 0  # there also: the address of the compiled loop the batched loop calls for each arm
        self._entry = None  # the batched loop's compiled entry point, kept at the first step

    # ------------------------------------------------------------------ arms
    def _take(self, i: int) -> None:
        """Arm i was reset: its new run into the compiled list, its target and sensor rows into the batch."""
        env = self.envs[i]
        parts = env._run.parts
        if self._runs is None:
            self._runs = ig.new_runs(parts, self.num_envs)
            self._method, self._tol, self._law = env._run.method, env._run.tol, env._run.law
            self._loop = ig.loop_address(self._runs, self._method, self._tol, self._law)
            self._z = np.zeros((self.num_envs, env._z.size))
            self._frame = np.zeros((self.num_envs, *env._run.ws.kw.frame.shape))
        ig.set_run(self._runs, i, parts)
        self._k[i] = 0
        self._targets[i] = env._target
        self._z[i] = env._z
        for name in env.params:
            if name not in self._params:
                self._params[name] = np.zeros(self.num_envs)
                self._params_mask[name] = np.zeros(self.num_envs, dtype=bool)
        for name, mask in self._params_mask.items():
            mask[i] = name in env.params
            self._params[name][i] = env.params.get(name, 0.0)
        if env.params and self._C is None:  # a rebuilt model from here on: each arm's own sensor rows
            self._C = np.array([e._C if e._run is not None else env._C for e in self.envs])
        if self._C is not None:
            self._C[i] = env._C

    def _reset_arm(self, i: int, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        obs, info = self.envs[i].reset(seed=seed, options=options)
        self._take(i)
        return obs, info

    # ------------------------------------------------------------------ Gymnasium API
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed: {len(seeds)} seeds given; expected num_envs = {self.num_envs} (or one int)")
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is not None:
            mask = np.asarray(mask)
            if mask.shape != (self.num_envs,) or mask.dtype != np.bool_ or not mask.any():
                raise ValueError(f"options['reset_mask'] = {mask!r} is not allowed; expected a boolean array of "
                                 f"shape ({self.num_envs},) with at least one True")
            if self._runs is None:
                raise ValueError("options['reset_mask']: reset every arm first (reset() without a mask)")
        else:
            mask = np.ones(self.num_envs, dtype=bool)
        obs = np.zeros((self.num_envs, *self.single_observation_space.shape), dtype=np.float32)
        infos: dict[str, Any] = {}
        for i in np.flatnonzero(mask):
            obs[i], info = self._reset_arm(int(i), seeds[i], options or None)
            infos = self._add_info(infos, info, int(i))
        self._autoreset[mask] = False
        if not mask.all():
            for i in np.flatnonzero(~mask):  # the arms not reset: their current observation
                obs[i] = self._last_obs[i]
        self._last_obs = obs
        return obs.copy(), infos

    def step(self, actions):
        if self._runs is None:
            raise RuntimeError("FlexibleArmVectorEnv.step: call reset() first")
        N, nj, nq, ns = self.num_envs, self._nj, self._nq, self._ns
        first = self.envs[0]
        act = np.asarray(actions, dtype=np.float64)
        if act.shape != (N, nj):
            raise ValueError(f"actions of shape {act.shape} are not allowed; expected ({N}, {nj}): one action per arm")
        if np.isnan(act).any():  # (±inf clip to ±1, as every action outside [-1, 1]; a NaN has no torque)
            i = int(np.flatnonzero(np.isnan(act).any(axis=1))[0])
            raise ValueError(f"actions[{i}] = {act[i].tolist()} is not allowed; expected numbers (clipped to [-1, 1])")
        act = np.clip(act, -1.0, 1.0)
        np.multiply(act, first.max_torque, out=self._hold)
        resets = np.flatnonzero(self._autoreset) if self.autoreset_mode == AutoresetMode.NEXT_STEP else []
        reset_obs = {}
        reset_infos = {}
        for i in resets:  # NextStep: this step resets the arm instead of stepping it
            reset_obs[int(i)], reset_infos[int(i)] = self._reset_arm(int(i))
        active = ~self._autoreset if len(resets) else np.ones(N, dtype=bool)
        np.multiply(self._k + 1, first.dt, out=self._t1)
        self._advance(active)
        self._k[active] += 1
        t = self._k * first.dt
        Z = self._z[:, :ns]
        W = self._frame[:, self._rows, 4]
        tip = self._frame[:, nj, :2]
        if first.task == "reach":
            targets = self._targets
        else:
            targets = np.array([env._target_at(float(ti)) for env, ti in zip(self.envs, t)])
        dx, dy = tip[:, 0] - targets[:, 0], tip[:, 1] - targets[:, 1]
        d = np.sqrt(dx * dx + dy * dy)
        ww = np.zeros(N)
        for c in range(W.shape[1]):
            ww = ww + W[:, c] * W[:, c]
        aa = np.zeros(N)
        for j in range(nj):
            aa = aa + act[:, j] * act[:, j]
        rewards = first._reward(first.dt, d, ww, aa)
        w_max = np.abs(W).max(axis=1) if W.shape[1] else np.full(N, -np.inf)
        terminated, truncated, failed = step_outcome(first.task == "reach", d, first.tolerance,
                                                     np.abs(Z[:, nq : nq + nj]).max(axis=1), w_max, self._status,
                                                     self._k, first._steps)
        terminated, truncated, failed = terminated & active, truncated & active, failed & active
        if first.success_bonus:
            rewards = rewards + np.where(terminated, first.success_bonus, 0.0)
        obs64 = first._observation_batch(Z, W, tip, targets, self._C)
        if first.sensor_noise:
            for i in np.flatnonzero(active):
                obs64[i] += self.envs[i].np_random.normal(0.0, first.sensor_noise, obs64.shape[1])
        if first._scale is not None:
            obs64 *= first._scale
        obs = obs64.astype(np.float32)
        rewards = np.where(active, rewards, 0.0)
        infos = self._infos(t, Z, targets, d, active, failed)
        for i, o in reset_obs.items():  # NextStep: the arms reset in this step
            obs[i] = o
            self._fill_info(infos, i, reset_infos[i])
        done = terminated | truncated
        if self.autoreset_mode == AutoresetMode.SAME_STEP and done.any():
            final_obs = np.full(N, None, dtype=object)
            final_info: dict[str, Any] = {}
            for i in np.flatnonzero(done):
                final_obs[i] = obs[i].copy()
                env = self._synced(int(i))
                final = env._info(float(d[i]), int(self._status[i]) if failed[i] else None)
                final_info = self._add_info(final_info, final, int(i))
                obs[i], info = self._reset_arm(int(i))
                self._fill_info(infos, int(i), info)
            infos["final_obs"], infos["_final_obs"] = final_obs, done.copy()
            infos["final_info"], infos["_final_info"] = final_info, done.copy()
        else:
            self._autoreset = done
        infos["params"] = self._params_info()  # (after this step's resets)
        for key in ("tip_error", "failure"):  # no arm has it after its reset in this step: no key, as SyncVectorEnv
            if key in infos and not infos[f"_{key}"].any():
                del infos[key], infos[f"_{key}"]
        self._last_obs = obs
        return obs.copy(), rewards, terminated, truncated, infos

    def _advance(self, active: np.ndarray) -> None:
        args = (self._loop, active, self._t1, self._hold, self._runs, self._method, self._tol, self._law,
                self._status, self._z, self._frame)
        call = self._entry
        if call is None:  # the first step: compiles or loads, then keeps the compiled overload's own entry point
            ig.advance_batch(0, 0, *args)
            call = self._entry = entry_point(ig.advance_batch, (0, 0, *args))
        if self._pool is None:
            call(0, self.num_envs, *args)
            return
        futures = [self._pool.submit(call, lo, hi, *args) for lo, hi in self._ranges[1:]]
        lo, hi = self._ranges[0]
        call(lo, hi, *args)
        for f in futures:
            f.result()

    # ------------------------------------------------------------------ infos, as SyncVectorEnv gathers them
    def _infos(self, t, Z, targets, d, active, failed) -> dict[str, Any]:
        N = self.num_envs
        every = np.ones(N, dtype=bool)
        infos: dict[str, Any] = {"t": t.astype(float), "_t": every.copy(), "state": Z.copy(), "_state": every.copy(),
                                 "target": np.array(targets, dtype=float), "_target": every.copy()}
        infos["_params"] = every.copy()  # (infos["params"] is set at the end of the step)
        if active.any():
            infos["tip_error"], infos["_tip_error"] = np.where(active, d, 0.0), active.copy()
        if failed.any():
            failure = np.full(N, None, dtype=object)
            for i in np.flatnonzero(failed):
                failure[i] = ig.status_text(self._status[i])
            infos["failure"], infos["_failure"] = failure, failed.copy()
        return infos

    def _params_info(self) -> dict[str, Any]:
        """info["params"] as SyncVectorEnv gathers the arms' own: each name set in some arm, with its mask."""
        params: dict[str, Any] = {}
        for name, v in self._params.items():
            if self._params_mask[name].any():
                params[name], params[f"_{name}"] = v.copy(), self._params_mask[name].copy()
        return params

    def _fill_info(self, infos: dict[str, Any], i: int, info: dict[str, Any]) -> None:
        """Arm i's entries from a reset's info (it has no tip error or failure in this step)."""
        for key in ("tip_error", "failure"):
            if key in infos:
                infos[f"_{key}"][i] = False
                infos[key][i] = None if key == "failure" else 0.0
        infos["t"][i], infos["state"][i], infos["target"][i] = info["t"], info["state"], info["target"]

    # ------------------------------------------------------------------ the rest
    def _synced(self, i: int) -> FlexibleArmEnv:
        """Arm i's single environment with the batch's step count and time (which the batch keeps)."""
        env = self.envs[i]
        env._k = int(self._k[i])
        env._t = env._k * env.dt
        return env

    def render(self):
        return tuple(self._synced(i).render() for i in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    @property
    def observation_names(self) -> list[str]:
        """What each column of an observation is."""
        return self.envs[0].observation_names
