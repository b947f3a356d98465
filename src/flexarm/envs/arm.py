"""``FlexibleArmEnv``: a Gymnasium environment of a flexarm model (default: the AIM-reduced seed arm).

Between two actions the model is integrated by the same compiled Dormand–Prince loop as
``flexarm simulate`` (the torque is held over the step, and the integrator restarts its slope at each
action, as it does at a breakpoint of a torque law), so an episode equals ``simulate`` of the same
torque sequence to round-off.

- **Actions**: joint torques scaled to [−1, 1] by ``max_torque`` (N m per joint).
- **Observations** (``observe="sensors"``): joint angles and rates, the tip deflection of every
  flexible link, the scenario's linear sensors (strain gauges, moments), and the target; with
  ``observe="state"``, the model's whole state (θ, e, θ̇, ė) and the target; with ``observe="task"``, a
  learner's: cos θ and sin θ, the rates, deflections and sensors, the tip's error to the target (also as
  tanh(error/1 cm)) and the target, each divided by a scale of its own
  (:meth:`FlexibleArmEnv._observation_scales`). Bounds are finite.
- **Task** ``reach``: bring the end effector to a target and hold it still. Reward per step
  −dt [ (d/d₀)² + c_w (w/w₀)² + c_u ‖a‖² ] with d the tip error, w the tip deflections (``reward="linear"``:
  −(dt/1 s) [d/0.1 m + …]; ``reward="precision"``: the linear one plus −(dt/1 s) (1 − exp(−(d/1 cm)²)); and
  ``success_bonus`` on the solving step); terminated when
  d < ``tolerance`` with the joints and the link at rest, truncated at ``horizon``. ``track``: follow a
  moving target (the tip of a reference joint motion); never terminated.
- **Randomization**: ``randomize={"link2.tip_mass": (0.4, 0.6), "link2.EI": (24, 28), ...}`` draws
  physical parameters at every reset from the seeded generator (or ``reset(options={"params": {...}})``);
  ``sensor_noise`` adds white noise to the observation.
- **Rendering** (``render_mode="rgb_array"``): the arm in the base frame, axes in m, its deflection magnified
  ``render_magnify`` times (default 10, stated in the title), the target as a red cross.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

import gymnasium as gym
from gymnasium import spaces

from ..equations import dynamics as dy
from ..inputs.torques import HeldTorque
from ..outputs.kinematics import arm_points
from ..scenario import Scenario
from ..inputs import laws
from ..simulation import integrators as ig

__all__ = ["FlexibleArmEnv", "DEFAULT_SCENARIO", "TASKS", "reach_reward", "at_rest"]

DEFAULT_SCENARIO = Path(__file__).resolve().parents[3] / "examples" / "seed000_pulse_realtime.toml"
TASKS = ("reach", "track")

#: the reward's scales: tip error (m), tip deflection (m), and the weights of the deflection and action terms
TIP_SCALE, DEFLECTION_SCALE, DEFLECTION_WEIGHT, ACTION_WEIGHT = 0.01, 1e-3, 0.1, 0.01
#: at rest: every joint rate below (rad/s) and every tip deflection below (m)
REST_RATE, REST_DEFLECTION = 0.02, 2e-4


def reach_reward(dt, d, ww, aa):
    """The reward of a step of length dt: −dt [(d/TIP_SCALE)² + c_w Σw²/w₀² + c_u ‖a‖²], from the tip error d,
    the sum of squared tip deflections ww and the squared action aa (floats, or arrays of a batch alike)."""
    e = d / TIP_SCALE  # (squared by a product, not a power: the same bits for a float and an array)
    return -dt * (e * e + DEFLECTION_WEIGHT * ww / DEFLECTION_SCALE**2 + ACTION_WEIGHT * aa)


#: ``reward="linear"``: −(dt/1 s) [d/LINEAR_TIP_SCALE + c_w Σw²/w₀² + c_u ‖a‖²]. Per second, so that an episode's
#: return is of order one (a learner's value and policy losses share its gradient's norm: a return of hundreds
#: starves the policy)
LINEAR_TIP_SCALE, LINEAR_PERIOD = 0.1, 1.0
#: ``reward="precision"``: the linear reward plus −(dt/1 s) PRECISION_WEIGHT (1 − exp(−(d/PRECISION_SCALE)²)), a
#: slope of up to 86 per m per second in the last centimetre, where the linear term's 10 per m per second is weak
PRECISION_SCALE, PRECISION_WEIGHT = 0.01, 1.0
REWARDS = ("quadratic", "linear", "precision")
#: ``observe="task"``: joint rates are divided by this (rad/s); tip deflections by DEFLECTION_SCALE
RATE_SCALE = 5.0
#: ``observe="task"``: the tip's error also enters as tanh(error/NEAR_SCALE) (m), which resolves the last millimetres
NEAR_SCALE = 0.01
OBSERVATIONS = ("sensors", "state", "task")


def linear_reward(dt, d, ww, aa):
    """``reward="linear"``: −(dt/1 s) [d/0.1 m + c_w Σw²/w₀² + c_u ‖a‖²], linear in the tip error (floats or
    arrays)."""
    return -(dt / LINEAR_PERIOD) * (d / LINEAR_TIP_SCALE + DEFLECTION_WEIGHT * ww / DEFLECTION_SCALE**2
                                    + ACTION_WEIGHT * aa)


def precision_reward(dt, d, ww, aa):
    """``reward="precision"``: the linear reward plus −(dt/1 s) (1 − exp(−(d/1 cm)²)), never positive, so that
    solving the task (which ends the episode) never costs reward (floats or arrays)."""
    e = d / PRECISION_SCALE
    return linear_reward(dt, d, ww, aa) - (dt / LINEAR_PERIOD) * PRECISION_WEIGHT * (1.0 - np.exp(-(e * e)))


def at_rest(rate_max, w_max):
    """Whether the arm is still: the largest |joint rate| and the largest |tip deflection| (−inf: no flexible link)."""
    return (rate_max < REST_RATE) & (w_max < REST_DEFLECTION)


def step_outcome(reach, d, tolerance, rate_max, w_max, status, k, steps):
    """(terminated, truncated, failed) of a step, for floats or the arrays of a batch alike: ``reach`` solved
    (tip error d below the tolerance, at rest), the loop's status a failure (:data:`~flexarm.simulation.
    integrators.STATUS`) or d not finite, and truncated at ``steps`` or on a failure."""
    terminated = reach & (d < tolerance) & at_rest(rate_max, w_max)
    failed = (status < 0) | (status == 2) | (d != d) | (abs(d) == math.inf)
    return terminated, (k >= steps) | failed, failed


#: the keys ``reset(options=...)`` takes
RESET_OPTIONS = ("params", "theta0", "theta_goal", "target")


class FlexibleArmEnv(gym.Env):
    """A planar flexible arm driven by joint torques (see the module notes)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, scenario: str | Path | Scenario | None = None, task: str = "reach", dt: float = 0.002,
                 horizon: float = 3.0, max_torque: float | list[float] = 1.0, observe: str = "sensors",
                 randomize: Mapping[str, tuple[float, float]] | None = None, sensor_noise: float = 0.0,
                 tolerance: float = 0.005, render_mode: str | None = None, rtol: float = 1e-6,
                 atol: float = 1e-9, render_magnify: float = 10.0, reward: str = "quadratic",
                 success_bonus: float = 0.0) -> None:
        sc = scenario if isinstance(scenario, Scenario) else Scenario.from_toml(scenario or DEFAULT_SCENARIO)
        if task not in TASKS:
            raise ValueError(f"task = {task!r} is not allowed; expected one of {', '.join(TASKS)}")
        if observe not in OBSERVATIONS:
            raise ValueError(f"observe = {observe!r} is not allowed; expected one of {', '.join(OBSERVATIONS)}")
        for name, v in (("dt", dt), ("horizon", horizon), ("tolerance", tolerance), ("sensor_noise", sensor_noise),
                        ("rtol", rtol), ("atol", atol)):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise ValueError(f"{name} = {v!r} is not allowed; expected a number")
        if not (np.isfinite(dt) and dt > 0) or not (np.isfinite(horizon) and horizon >= dt):
            raise ValueError(f"dt = {dt!r}, horizon = {horizon!r} are not allowed; expected 0 < dt <= horizon (s)")
        if not (np.isfinite(tolerance) and tolerance > 0):
            raise ValueError(f"tolerance = {tolerance!r} is not allowed; expected a distance > 0 (m)")
        if not (np.isfinite(sensor_noise) and sensor_noise >= 0):
            raise ValueError(f"sensor_noise = {sensor_noise!r} is not allowed; expected a number >= 0")
        if not (0 < rtol < 1 and 0 < atol < 1):
            raise ValueError(f"rtol = {rtol!r}, atol = {atol!r} are not allowed; expected numbers in (0, 1)")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode = {render_mode!r} is not allowed; expected None or 'rgb_array'")
        self.scenario = sc
        self.task, self.dt, self.horizon, self.observe = task, float(dt), float(horizon), observe
        self.n = sc.arm.n_links
        try:
            self.max_torque = np.broadcast_to(np.asarray(max_torque, dtype=float), (self.n,)).copy()
        except (TypeError, ValueError):
            self.max_torque = np.full(self.n, np.nan)
        if not np.all(np.isfinite(self.max_torque) & (self.max_torque > 0)):
            raise ValueError(f"max_torque = {max_torque!r} is not allowed; expected one finite torque > 0 (N m) for "
                             f"every joint, or {self.n}")
        self._max_torque = self.max_torque.tolist()
        self.randomize = dict(randomize or {})
        from ..measurements.identify import parse_parameters

        self._params = parse_parameters(list(self.randomize), sc.arm, option="randomize",
                                        start_required=False) if self.randomize else []
        for prm in self._params:  # each range (low, high) within the field's allowed values, low <= high
            rng = self.randomize[prm.name]
            try:
                lo, hi = (float(v) for v in rng)
            except (TypeError, ValueError):
                raise ValueError(f"randomize[{prm.name!r}] = {rng!r} is not allowed; expected a (low, high) pair") from None
            if not lo <= hi:
                raise ValueError(f"randomize[{prm.name!r}] = {rng!r} is not allowed; expected low <= high")
            prm.check(lo, f"randomize[{prm.name!r}] low:")
            prm.check(hi, f"randomize[{prm.name!r}] high:")
        self.sensor_noise, self.tolerance = float(sensor_noise), float(tolerance)
        if reward not in REWARDS:
            raise ValueError(f"reward = {reward!r} is not allowed; expected one of {', '.join(REWARDS)}")
        if not (np.isfinite(success_bonus) and success_bonus >= 0):
            raise ValueError(f"success_bonus = {success_bonus!r} is not allowed; expected a number >= 0 (added to "
                             "the reward of the step that solves reach)")
        self.reward, self.success_bonus = reward, float(success_bonus)
        self._reward = {"quadratic": reach_reward, "linear": linear_reward, "precision": precision_reward}[reward]
        self.render_mode = render_mode
        if not (np.isfinite(render_magnify) and render_magnify > 0):
            raise ValueError(f"render_magnify = {render_magnify!r} is not allowed; expected a number > 0 (the "
                             "drawn deflection's magnification)")
        self.render_magnify = float(render_magnify)
        self.rtol, self.atol = float(rtol), float(atol)
        self._build(sc)
        reach = sum(link.length for link in sc.arm.links)
        sensed = len(self._flex) + self._C.shape[0]
        obs_size = {"state": 2 * self.model.n_q + 2, "sensors": 2 * self.n + sensed + 2,
                    "task": 3 * self.n + sensed + 6}[observe]
        high = np.full(obs_size, np.float32(1e3 * max(reach, 1.0)), dtype=np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.n,), dtype=np.float32)
        self._steps = int(round(self.horizon / self.dt))
        self._names = self._observation_names()
        self._obs_size = obs_size
        self._scale = self._observation_scales(reach) if observe == "task" else None
        self.params: dict[str, float] = {}  # the parameters set for the current episode (info["params"])

    # ------------------------------------------------------------------ model and integrator
    def _build(self, sc: Scenario) -> None:
        self.model = sc.model()
        full = self.model.full
        self._flex = [ld for ld in full.flexible]
        self._flex_rows = [ld.index for ld in self._flex]  # their rows of the kernel's frame
        omap = sc.output_map(self.model)
        from ..analysis.linear import output_jacobian
        from ..outputs import LINEAR_SENSORS

        names = [c for s in omap.sensors if s.type in LINEAR_SENSORS and s.type != "encoder" for c in s.columns]
        G = (output_jacobian(omap, names, np.zeros(full.n_q), np.zeros(full.n_q), np.zeros(self.n))
             if names else np.zeros((0, 2 * full.n_q + self.n)))
        self._C = G[:, : full.n_q][:, np.asarray(self.model.own_index)]  # the sensors on the model's own q
        self._C_rows = self._C.tolist()
        self._sensor_names = names
        self._law = laws.compile_law(HeldTorque(self.n), self.n)  # the action is the run's held input
        self._z0 = np.zeros(self.model.n_state + 2)
        self._run = None

    def _new_run(self, z0: np.ndarray) -> None:
        """A fresh compiled run from z0 (the manifold's warm start and the counters are per episode)."""
        form = self.model.form
        entry = self._run._entry if self._run is not None and self._run.form is form else None
        self._run = ig.CompiledRun(form, dy.scratch(form), self._law, "RK45-compiled", z0, 0.0, rtol=self.rtol,
                                   atol=self.atol, t_eval=np.zeros(1))
        self._run._entry = entry  # the same compiled loop: no argument typing at every step
        self._z = self._run.carry.z

    def _advance(self, t1: float) -> int:
        run = self._run
        run.buf.t_eval[0] = t1
        run.reset_outputs()
        return run.advance(t1, 1_000_000)

    # ------------------------------------------------------------------ kinematics and observation
    def _tip(self, y: np.ndarray) -> np.ndarray:
        q, _ = self.model.embed(y)
        return self.model.full.tip_position(q)

    def _target_at(self, t: float) -> np.ndarray:
        if self.task == "reach":
            return self._target
        s = min(t / self.horizon, 1.0)
        th = self._theta_start + (self._theta_goal - self._theta_start) * (10 * s**3 - 15 * s**4 + 6 * s**5)
        return self._rigid_tip(th)

    def _rigid_tip(self, theta: np.ndarray) -> np.ndarray:
        y = np.zeros(self.model.n_state)
        y[: self.n] = theta
        return self._tip(y)

    def _deflections(self, y: np.ndarray) -> np.ndarray:
        """Tip deflections of the state y from the kernel's geometry (slaved modes on the manifold at rest)."""
        q, _ = self.model.coordinates(y[: self.model.n_state])
        return self.model.full.frames(q).tips[self._flex_rows, 1]

    def _observation_scales(self, reach: float) -> np.ndarray:
        """What ``observe="task"`` multiplies each entry by (the nominal arm's): 1 for cos θ and sin θ, 1/RATE_SCALE,
        1/DEFLECTION_SCALE, 1/(each sensor's reading when the first mode bends the tip by 1 mm), 1/reach for
        the tip's error and the target, 1 for tanh(error/NEAR_SCALE)."""
        nj, nf, m = self.n, len(self._flex), self._C.shape[0]
        scale = np.ones(self._obs_size)
        scale[2 * nj : 3 * nj] = 1.0 / RATE_SCALE
        scale[3 * nj : 3 * nj + nf] = 1.0 / DEFLECTION_SCALE
        if m:
            y = np.zeros(self.model.n_state)
            y[nj] = 1e-6  # the first modal coordinate, small: the readings are linear in it
            w = float(np.max(np.abs(self._deflections(y))))
            reading = np.abs(self._C[:, nj]) * 1e-6 * (DEFLECTION_SCALE / w)
            scale[3 * nj + nf : 3 * nj + nf + m] = 1.0 / np.where(reading > 0, reading, 1.0)
        scale[-6:-4] = 1.0 / reach
        scale[-2:] = 1.0 / reach
        return scale

    def _observation(self, target: np.ndarray | None = None, w: list[float] | None = None,
                     tip: tuple[float, float] | None = None) -> np.ndarray:
        """This arm's observation (float32): the layouts of :meth:`_observation_batch`, gathered as Python floats
        and made an array once (the batch's array calls on one row cost 4–5 µs more, an eighth of a step; slice
        assignments into an array, 1 µs more). The tests hold the two equal bit for bit in every layout."""
        y = self._z
        nq, nj = self.model.n_q, self.n
        target = self._target_at(self._t) if target is None else target
        if self.observe == "state":
            vals = y[: 2 * nq].tolist()
        else:  # sensors: θ, θ̇, w, readings; task: cos θ, sin θ, θ̇, w, readings, the tip's error and its tanh
            task = self.observe == "task"
            yl = y[: nq + nj].tolist()
            vals = np.cos(y[:nj]).tolist() + np.sin(y[:nj]).tolist() if task else yl[:nj]
            vals += yl[nq:]
            vals += self._deflections(y).tolist() if w is None else w
            if self._C_rows:
                q = yl[:nq]
                for row in self._C_rows:  # (summed in order: the batch's sums, bit for bit)
                    acc = 0.0
                    for c, v in zip(row, q):
                        acc += c * v
                    vals.append(acc)
            if task:
                tx, ty = self._tip(y[: self.model.n_state]) if tip is None else tip
                err = [float(target[0]) - tx, float(target[1]) - ty]
                vals += err + np.tanh(np.array(err) / NEAR_SCALE).tolist()
        vals += target.tolist()
        obs = np.array(vals)
        if self.sensor_noise:
            obs = obs + self.np_random.normal(0.0, self.sensor_noise, obs.size)
        if self._scale is not None:
            obs = obs * self._scale
        return obs.astype(np.float32)

    def _observation_batch(self, Z: np.ndarray, W: np.ndarray, tips: np.ndarray, targets: np.ndarray,
                           C: np.ndarray | None) -> np.ndarray:
        """The observations of a batch of these arms (float64; before noise and scales): states Z (N, n_state),
        tip deflections W (N, n_flex), tips and targets (N, 2) and the sensors' rows C (N, m, n_q), or None for
        this arm's own. The layouts (sensors, state, task) are :meth:`_observation`'s, for a batch."""
        nq, nj = self.model.n_q, self.n
        obs = np.empty((Z.shape[0], self._obs_size))
        if self.observe == "state":
            obs[:, : 2 * nq] = Z[:, : 2 * nq]
        else:  # the layouts of _observation
            task = self.observe == "task"
            a = 2 * nj if task else nj
            if task:
                obs[:, :nj] = np.cos(Z[:, :nj])
                obs[:, nj:a] = np.sin(Z[:, :nj])
            else:
                obs[:, :nj] = Z[:, :nj]
            obs[:, a : a + nj] = Z[:, nq : nq + nj]
            k = a + nj + len(self._flex)
            obs[:, a + nj : k] = W
            rows = self._C[None] if C is None else C  # (1 or N, m, n_q)
            for r in range(rows.shape[1]):  # summed in order, as :meth:`_observation` sums one arm's
                acc = np.zeros(Z.shape[0])
                for j in range(nq):
                    acc += rows[:, r, j] * Z[:, j]
                obs[:, k + r] = acc
            if task:
                obs[:, -6:-4] = targets - tips
                obs[:, -4:-2] = np.tanh(obs[:, -6:-4] / NEAR_SCALE)
        obs[:, -2:] = targets
        return obs

    # ------------------------------------------------------------------ Gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        values = options.get("params")
        if self._params or values:
            from ..measurements.identify import parse_parameters, scenario_with

            names = list(values) if values else list(self.randomize)
            params = parse_parameters(names, self.scenario.arm, option="reset(options={'params'})", start_required=False)
            vals = [values[p.name] if values else self.np_random.uniform(*self.randomize[p.name]) for p in params]
            self._build(scenario_with(self.scenario, params, vals))
            self.params = dict(zip(names, map(float, vals)))
        else:
            if self.params:  # the last episode's parameters were set: this one is the nominal arm again
                self._build(self.scenario)
            self.params = {}
        nq = self.model.n_q
        unknown = [k for k in options if k not in RESET_OPTIONS]
        if unknown:
            raise ValueError(f"reset(options={{{unknown[0]!r}: ...}}) is not allowed; the options are "
                             f"{', '.join(RESET_OPTIONS)}")
        th0 = self._option(options, "theta0", self.n, lambda: self.np_random.uniform(-0.2, 0.2, self.n))
        goal = self._option(options, "theta_goal", self.n, lambda: th0 + self.np_random.uniform(-0.6, 0.6, self.n))
        self._theta_start, self._theta_goal = th0, goal
        self._target = self._option(options, "target", 2, lambda: self._rigid_tip(goal))
        z0 = np.zeros(self.model.n_state + 2)
        z0[: self.n] = th0
        self._new_run(z0)  # the first advance chooses its first step
        self._t = 0.0
        self._k = 0
        del nq
        return self._observation(), self._info()

    @staticmethod
    def _option(options: dict, name: str, size: int, default) -> np.ndarray:
        """A reset option of ``size`` finite numbers (for the joint angles also one number, for every joint), or
        its ``default()``. ``target`` is a point: its x and y."""
        if name not in options:
            return np.asarray(default(), dtype=float)
        one = name != "target"
        try:
            v = np.asarray(options[name], dtype=float)
            v = np.full(size, float(v)) if one and v.ndim == 0 else v.copy()
        except (TypeError, ValueError):
            v = np.full(size, np.nan)
        if v.shape != (size,) or not np.all(np.isfinite(v)):
            expected = ("the tip's x and y (m), two finite numbers" if not one else
                        f"{size} finite numbers (rad, one per joint), or one for every joint" if size > 1 else
                        "one finite number (rad)")
            raise ValueError(f"reset(options={{{name!r}: {options[name]!r}}}) is not allowed; expected {expected}")
        return v

    def step(self, action):
        # a step is a few compiled integration steps; the rest is kept to Python scalars (no small-array
        # NumPy calls, each of which costs microseconds)
        n = self.n
        if self._run is None:
            raise RuntimeError("FlexibleArmEnv.step: call reset() first")
        a = np.asarray(action)
        if a.shape != (n,):
            raise ValueError(f"action of shape {a.shape} is not allowed; expected ({n},): one number per joint")
        act = a.tolist()
        hold, torque = self._run.buf.hold, self._max_torque
        aa = 0.0
        for i in range(n):
            v = float(act[i])
            if v != v:  # (±inf clip to ±1, as every action outside [-1, 1]; a NaN has no torque)
                raise ValueError(f"action = {act} is not allowed; expected numbers (clipped to [-1, 1])")
            v = act[i] = min(max(v, -1.0), 1.0)
            hold[i] = v * torque[i]
            aa += v * v
        self._run.restart()  # the torque changed: the slope again (as after a breakpoint)
        t1 = (self._k + 1) * self.dt
        status = self._advance(t1)
        self._k += 1
        self._t = t1
        # the last evaluation of the step (Dormand–Prince's last stage) was at the new state: its frames are
        # the kernel's own, slaved modes included
        frame = self._run.ws.kw.frame.tolist()
        target = self._target if self.task == "reach" else self._target_at(t1)
        dx, dy_ = frame[n][0] - float(target[0]), frame[n][1] - float(target[1])
        d = math.sqrt(dx * dx + dy_ * dy_)
        w = [frame[r][4] for r in self._flex_rows]  # every flexible link's tip deflection w(L)
        ww = 0.0
        for v in w:
            ww += v * v
        reward = self._reward(self.dt, d, ww, aa)
        nq = self.model.n_q
        rates = self._z[nq : nq + n].tolist()
        terminated, truncated, failed = step_outcome(self.task == "reach", d, self.tolerance, max(map(abs, rates)),
                                                     max(map(abs, w)) if w else -math.inf, status, self._k,
                                                     self._steps)
        terminated, truncated = bool(terminated), bool(truncated)
        if terminated and self.success_bonus:
            reward += self.success_bonus
        info = self._info(d, status if failed else None)
        return self._observation(target, w, (frame[n][0], frame[n][1])), float(reward), terminated, truncated, info

    def _info(self, d: float | None = None, failure: int | None = None) -> dict[str, Any]:
        """The info of a reset (no d) or of a step (its tip error d, and the loop's status where it failed)."""
        y = self._z[: self.model.n_state]
        info = {"t": self._t, "state": y.copy(), "target": self._target_at(self._t).copy(), "params": dict(self.params)}
        if d is not None:
            info["tip_error"] = d
        if failure is not None:
            info["failure"] = ig.status_text(failure)
        return info

    def spawn(self) -> "FlexibleArmEnv":
        """Another environment of the same arm and settings, sharing the built model (not rebuilt), with its own
        generator and episode: call ``reset`` on it first. A batch of arms (``FlexibleArmVectorEnv``) is spawned."""
        other = copy.copy(self)
        other._np_random, other._np_random_seed = None, None
        other._run = None
        other.params = {}
        return other

    @property
    def observation_names(self) -> list[str]:
        """What each entry of an observation is."""
        return list(self._names)

    def _observation_names(self) -> list[str]:
        from ..simulation.result import state_labels

        if self.observe == "state":
            return state_labels(self.model) + ["target_x", "target_y"]
        if self.observe == "task":
            return ([f"cos_theta_{i + 1}" for i in range(self.n)] + [f"sin_theta_{i + 1}" for i in range(self.n)]
                    + [f"omega_{i + 1}" for i in range(self.n)] + [f"w_tip_{ld.index + 1}" for ld in self._flex]
                    + self._sensor_names + ["error_x", "error_y", "near_x", "near_y", "target_x", "target_y"])
        return ([f"theta_{i + 1}" for i in range(self.n)] + [f"omega_{i + 1}" for i in range(self.n)]
                + [f"w_tip_{ld.index + 1}" for ld in self._flex] + self._sensor_names + ["target_x", "target_y"])

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from ..plots import draw_arm, new_figure

        q, _ = self.model.coordinates(self._z[: self.model.n_state], self._run.buf.hold)
        full = self.model.full
        fig = new_figure(4.0, 4.0)
        ax = fig.add_subplot()
        draw_arm(ax, arm_points(full, q, self.render_magnify), full)
        tgt = self._target_at(self._t)
        ax.plot([tgt[0]], [tgt[1]], "x", color="tab:red", ms=8)
        reach = sum(link.length for link in full.arm.links) * 1.1
        ax.set_xlim(-reach, reach)
        ax.set_ylim(-reach, reach)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)", fontsize=7)
        ax.set_ylabel("y (m)", fontsize=7)
        ax.tick_params(labelsize=6)
        ax.set_title(f"t = {self._t:.3f} s, deflection ×{self.render_magnify:g}", fontsize=8)
        self._render_axes = ax  # (for tests: what was drawn)
        fig.canvas.draw()
        return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
