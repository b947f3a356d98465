"""``FlexibleArmEnv``: a Gymnasium environment of a flexarm model (default: the AIM-reduced seed arm).

Between two actions the model is integrated by the same compiled Dormand–Prince loop as
``flexarm simulate`` (the torque is held over the step, and the integrator restarts its slope at each
action, as it does at a breakpoint of a torque law), so an episode equals ``simulate`` of the same
torque sequence to round-off.

- **Actions**: joint torques scaled to [−1, 1] by ``max_torque`` (N m per joint).
- **Observations** (``observe="sensors"``): joint angles and rates, the tip deflection of every
  flexible link, the scenario's linear sensors (strain gauges, moments), and the target; with
  ``observe="state"``, the model's whole state (θ, e, θ̇, ė) and the target. Bounds are finite.
- **Task** ``reach``: bring the end effector to a target and hold it still. Reward per step
  −dt [ (d/d₀)² + c_w (w/w₀)² + c_u ‖a‖² ] with d the tip error, w the tip deflections; terminated when
  d < ``tolerance`` with the joints and the link at rest, truncated at ``horizon``. ``track``: follow a
  moving target (the tip of a reference joint motion); never terminated.
- **Randomization**: ``randomize={"link2.tip_mass": (0.4, 0.6), "link2.EI": (24, 28), ...}`` draws
  physical parameters at every reset from the seeded generator (or ``reset(options={"params": {...}})``);
  ``sensor_noise`` adds white noise to the observation.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

import gymnasium as gym
from gymnasium import spaces

from ..equations import dynamics as dy
from ..outputs.kinematics import Kinematics, arm_points
from ..scenario import Scenario
from ..simulation import integrators as ig
from ..simulation import laws

__all__ = ["FlexibleArmEnv", "DEFAULT_SCENARIO", "TASKS"]

DEFAULT_SCENARIO = Path(__file__).resolve().parents[3] / "examples" / "seed000_pulse_realtime.toml"
TASKS = ("reach", "track")


class FlexibleArmEnv(gym.Env):
    """A planar flexible arm driven by joint torques (see the module notes)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, scenario: str | Path | Scenario | None = None, task: str = "reach", dt: float = 0.002,
                 horizon: float = 3.0, max_torque: float | list[float] = 1.0, observe: str = "sensors",
                 randomize: Mapping[str, tuple[float, float]] | None = None, sensor_noise: float = 0.0,
                 tolerance: float = 0.005, render_mode: str | None = None, rtol: float = 1e-6,
                 atol: float = 1e-9) -> None:
        sc = scenario if isinstance(scenario, Scenario) else Scenario.from_toml(scenario or DEFAULT_SCENARIO)
        if task not in TASKS:
            raise ValueError(f"task = {task!r} is not allowed; expected one of {', '.join(TASKS)}")
        if observe not in ("sensors", "state"):
            raise ValueError(f"observe = {observe!r} is not allowed; expected 'sensors' or 'state'")
        if not (np.isfinite(dt) and dt > 0) or not (np.isfinite(horizon) and horizon >= dt):
            raise ValueError(f"dt = {dt!r}, horizon = {horizon!r} are not allowed; expected 0 < dt <= horizon (s)")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode = {render_mode!r} is not allowed; expected None or 'rgb_array'")
        self.scenario = sc
        self.task, self.dt, self.horizon, self.observe = task, float(dt), float(horizon), observe
        self.n = sc.arm.n_links
        self.max_torque = np.broadcast_to(np.asarray(max_torque, dtype=float), (self.n,)).copy()
        if np.any(self.max_torque <= 0):
            raise ValueError(f"max_torque = {max_torque!r} is not allowed; expected torques > 0 (N m)")
        self.randomize = dict(randomize or {})
        from ..measurements.identify import parse_parameters

        self._params = parse_parameters(list(self.randomize), sc.arm) if self.randomize else []
        self.sensor_noise, self.tolerance = float(sensor_noise), float(tolerance)
        self.render_mode = render_mode
        self.rtol, self.atol = float(rtol), float(atol)
        self._build(sc)
        reach = sum(link.length for link in sc.arm.links)
        obs_size = (2 * self.model.n_q if observe == "state" else 2 * self.n + len(self._flex) + self._C.shape[0]) + 2
        high = np.full(obs_size, np.float32(1e3 * max(reach, 1.0)), dtype=np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.n,), dtype=np.float32)
        self._steps = int(round(self.horizon / self.dt))
        self._names = self._observation_names()
        self._obs = np.zeros(obs_size)

    # ------------------------------------------------------------------ model and integrator
    def _build(self, sc: Scenario) -> None:
        self.model = sc.model()
        full = self.model.full
        self._flex = [ld for ld in full.flexible]
        self._kin = Kinematics(full)
        # w_tip = T q for every flexible link: φ(L)·e, the second-order beam's tip deflection and the exact
        # beam's to first order (∫ sin ψ = φ(L)·e + O(ψ³)); kept linear for the per-step reward and observation
        self._tipmat = np.zeros((len(self._flex), full.n_q))
        for k, ld in enumerate(self._flex):
            self._tipmat[k, ld.modal] = ld.tip_value
        self._tipmat_kernel = np.ascontiguousarray(self._tipmat[:, np.asarray(self.model._kernel_index)])
        idx = np.asarray(self.model._full_index)
        self._own = idx  # the model's coordinates in the full q
        omap = sc.output_map(self.model)
        from ..analysis.linear import output_jacobian
        from ..control.closed_loop import LINEAR_SENSORS

        names = [c for s in omap.sensors if s.type in LINEAR_SENSORS and s.type != "encoder" for c in s.columns]
        G = (output_jacobian(omap, names, np.zeros(full.n_q), np.zeros(full.n_q), np.zeros(self.n))
             if names else np.zeros((0, 2 * full.n_q + self.n)))
        self._C = G[:, : full.n_q][:, np.asarray(self.model._full_index)]  # the sensors on the model's own q
        self._sensor_names = names
        form = self.model.form
        self._form = form
        ns = self.model.n_state
        n = ns + 2
        law = laws.compile_law([0.0] * self.n, self.n)
        # the held torques are set in place at every action, through a writable buffer behind the law's
        # read-only array: the law keeps compile_law's numba type, so no loop is compiled for the environment
        self._held = np.zeros(self.n)
        view = self._held.view()
        view.flags.writeable = False
        self._law = law._replace(tau0=view)
        self._stack = np.zeros(laws.stack_size(self._law))
        self._tau = np.zeros(self.n)
        self._ws = dy.scratch(form)
        self._tab = ig.TABLEAUS["RK45-compiled"]
        self._K = np.zeros((self._tab.stages + 4, n))
        self._tmp = np.zeros((8, n))
        self._Y, self._TT, self._Tau = np.zeros((1, n)), np.zeros(1), np.zeros((self.n, 1))
        self._te = np.zeros(1)
        self._breaks = np.zeros(0)
        self._z = np.zeros(n)
        self._f = np.zeros(n)
        self._carry = ig.Carry(z=self._z, f=self._f, s=np.zeros(6))
        self._entry = None
        self._rhs = ig.system_rhs

    def _advance(self, t1: float) -> int:
        self._te[0] = t1
        args = (self._tab, self._carry, t1, self._te, 0, self._Y, self._TT, self._Tau, False, self._breaks, self.rtol,
                self.atol, np.inf, 1_000_000, self._form, self._law, self._stack, self._ws, self._tau, self._K,
                self._tmp)
        if self._entry is None:  # the compiled loop's own entry point: no argument typing at every step
            status, _ = ig.advance_explicit(*args)
            types = tuple(ig.advance_explicit.typeof_pyval(a) for a in args)
            cres = ig.advance_explicit.overloads.get(types)
            self._entry = cres.entry_point if cres is not None else ig.advance_explicit
            rargs = (self._t, self._z, self._f, self._form, self._law, self._stack, self._ws, self._tau)
            rres = ig.system_rhs.overloads.get(tuple(ig.system_rhs.typeof_pyval(a) for a in rargs))
            self._rhs = rres.entry_point if rres is not None else ig.system_rhs
            return status
        status, _ = self._entry(*args)
        return status

    # ------------------------------------------------------------------ kinematics and observation
    def _tip(self, y: np.ndarray) -> np.ndarray:
        q = np.zeros(self.model.full.n_q)
        q[self._own] = y[: self.model.n_q]
        return np.array(self._kin.tip(q))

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
        """Tip deflections from the model's own coordinates (slaved modes at zero: before any evaluation)."""
        q = np.zeros(self.model.full.n_q)
        q[self._own] = y[: self.model.n_q]
        return self._tipmat @ q

    def _observation(self, target: np.ndarray | None = None, w: np.ndarray | None = None) -> np.ndarray:
        y = self._z
        nq, nj = self.model.n_q, self.n
        target = self._target_at(self._t) if target is None else target
        obs = self._obs
        if self.observe == "state":
            obs[: 2 * nq] = y[: 2 * nq]
        else:
            obs[:nj] = y[:nj]
            obs[nj : 2 * nj] = y[nq : nq + nj]
            k = 2 * nj + len(self._flex)
            obs[2 * nj : k] = self._deflections(y) if w is None else w
            obs[k : k + self._C.shape[0]] = self._C @ y[:nq]
        obs[-2:] = target
        if self.sensor_noise:
            return (obs + self.np_random.normal(0.0, self.sensor_noise, obs.size)).astype(np.float32)
        return obs.astype(np.float32)

    # ------------------------------------------------------------------ Gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        values = options.get("params")
        if self._params or values:
            from ..measurements.identify import parse_parameters, scenario_with

            names = list(values) if values else list(self.randomize)
            params = parse_parameters(names, self.scenario.arm)
            vals = [values[p.name] if values else self.np_random.uniform(*self.randomize[p.name]) for p in params]
            self._build(scenario_with(self.scenario, params, vals))
            self.params = dict(zip(names, map(float, vals)))
        else:
            self.params = {}
        nq = self.model.n_q
        th0 = np.asarray(options.get("theta0", self.np_random.uniform(-0.2, 0.2, self.n)), dtype=float)
        goal = np.asarray(options.get("theta_goal", th0 + self.np_random.uniform(-0.6, 0.6, self.n)), dtype=float)
        self._theta_start, self._theta_goal = th0, goal
        self._target = np.asarray(options.get("target", self._rigid_tip(goal)), dtype=float)
        self._z[:] = 0.0
        self._z[: self.n] = th0
        self._carry.s[:] = 0.0  # the first advance chooses its first step
        self._ws = dy.scratch(self._form)  # a fresh workspace: the manifold's warm start is per episode
        self._entry = None
        self._held[:] = 0.0
        self._t = 0.0
        self._k = 0
        del nq
        return self._observation(), self._info()

    def step(self, action):
        a = np.asarray(action, dtype=float).reshape(self.n)
        a = np.minimum(np.maximum(a, -1.0), 1.0)
        law = self._law
        self._held[:] = a * self.max_torque
        if self._carry.s[1] > 0.0:  # the torque changed: restart the slope (as after a breakpoint)
            self._rhs(self._t, self._z, self._f, self._form, law, self._stack, self._ws, self._tau)
            self._carry.s[2] += 1
        t1 = (self._k + 1) * self.dt
        status = self._advance(t1)
        self._k += 1
        self._t = t1
        # the last evaluation of the step (Dormand–Prince's last stage) was at the new state: its kinematics are
        # the kernel's own, slaved modes included
        kw = self._ws.kw
        target = self._target if self.task == "reach" else self._target_at(t1)
        dx, dy_ = kw.v2[0] - target[0], kw.v2[1] - target[1]
        d = math.sqrt(dx * dx + dy_ * dy_)
        w = self._tipmat_kernel @ self._ws.q  # the kernel's coordinates (a TGM kernel has fewer)
        reward = -self.dt * ((d / 0.01) ** 2 + 0.1 * float(w @ w) / 1e-6 + 0.01 * float(a @ a))
        y = self._z
        nq = self.model.n_q
        rates = y[nq : nq + self.n]
        still = float(np.max(np.abs(rates))) < 0.02 and (w.size == 0 or float(np.max(np.abs(w))) < 2e-4)
        terminated = bool(self.task == "reach" and d < self.tolerance and still)
        failed = status < 0 or status == 2 or not math.isfinite(d)
        truncated = bool(self._k >= self._steps or failed)
        info = self._info(d)
        if failed:
            info["failure"] = ig.STATUS.get(status, "diverged") if status != 2 else "a tip deflection reached L"
        return self._observation(target, w), float(reward), terminated, truncated, info

    def _info(self, d: float | None = None) -> dict[str, Any]:
        y = self._z[: self.model.n_state]
        info = {"t": self._t, "state": y.copy(), "target": self._target_at(self._t).copy(), "params": dict(self.params)}
        if d is not None:
            info["tip_error"] = d
        return info

    @property
    def observation_names(self) -> list[str]:
        """What each entry of an observation is."""
        return list(self._names)

    def _observation_names(self) -> list[str]:
        from ..simulation.result import state_labels

        if self.observe == "state":
            return state_labels(self.model) + ["target_x", "target_y"]
        return ([f"theta_{i + 1}" for i in range(self.n)] + [f"omega_{i + 1}" for i in range(self.n)]
                + [f"w_tip_{ld.index + 1}" for ld in self._flex] + self._sensor_names + ["target_x", "target_y"])

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from ..plots import draw_arm, new_figure

        q, _ = self.model._embed(self._z[: self.model.n_state])
        full = self.model.full
        fig = new_figure(4.0, 4.0)
        ax = fig.add_subplot()
        draw_arm(ax, arm_points(full, q, 1.0), full)
        tgt = self._target_at(self._t)
        ax.plot([tgt[0]], [tgt[1]], "x", color="tab:red", ms=8)
        reach = sum(link.length for link in full.arm.links) * 1.1
        ax.set_xlim(-reach, reach)
        ax.set_ylim(-reach, reach)
        ax.set_aspect("equal")
        ax.set_title(f"t = {self._t:.3f} s", fontsize=8)
        fig.canvas.draw()
        return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
