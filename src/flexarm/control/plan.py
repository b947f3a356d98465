"""Optimal rest-to-rest motion (``flexarm plan``): torques that move the arm in the least time, or with the least
torque energy in a given time, under torque limits, and leave it at rest.

The planning model is the scenario's (``[reduction]``: full, TGM or AIM). Its equations are the kernel's own,
on CasADi symbols (:meth:`~flexarm.equations.model.Model.to_casadi`, its ``implicit`` form), and the plan is
found by direct collocation and ipopt:

- ``intervals`` intervals of equal length h = T/N, a constant torque on each (the plan replays exactly as an
  ``[input] table`` with a step at each knot);
- on each interval, Radau IIA collocation of degree 3 (order 5; stiffly accurate, so the interval's end is its
  last collocation point). An AIM model's fast coordinates r are unknowns at the collocation points with their
  manifold F(r; x, u) = 0 as constraints: the same residual the compiled evaluation solves, no inner Newton;
- the move starts at ``[initial] theta`` at rest, undeformed, and ends at ``target`` at rest, undeformed, with
  an AIM model's fast coordinates also 0 at the end (the last torque leaves no slaved deflection);
- ``objective = "time"``: minimize T + ε Σ ((u_{k+1} − u_k)/τ_max)², ε = :data:`SMOOTHING` s: on squared jumps,
  so that where the time-optimal control is singular the plan ramps in small steps rather than chattering
  (it lengthens the seed plan of docs/control.md by 1.2e-4 s); ``"energy"``: minimize ∫ |u|² dt at
  ``T = move_time`` (default :data:`ENERGY_TIME_FACTOR` × the rigid arm's minimum time);
- ``tip_limit`` bounds every flexible link's tip deflection at the collocation points, ``rate_limit`` the joint
  rates at the knots.

The initial guess is the rigid arm's time-optimal (bang-bang) move, solved first on the same collocation with
:meth:`~flexarm.description.Arm.rigid`: its time is ``rigid_min_time_s``, the bound a flexible arm of the same
mass cannot beat by much. The plan is then checked by simulating its torques on the full nonlinear arm with
``plant_modes`` modes, over the move and ``check_time`` after it: ``residual_vibration_m`` is the largest tip
deflection after the move there. A plan that ipopt did not solve, or that misses the residual or the final
angles on the plant, is returned with ``success = False`` and the reason, never accepted silently.
"""

from __future__ import annotations

import contextlib

import dataclasses
import logging
import math
import os
import time
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from ..schema import MAX_MODES, PLAN_KEYS, PLAN_OBJECTIVES, unknown_key
from .design import ControlError

__all__ = ["PlanSettings", "PlanReport", "plan_motion", "rigid_min_time", "collocation_plan", "radau_interval",
           "SMOOTHING",
           "COLLOCATION_DEGREE", "ENERGY_TIME_FACTOR"]

_LOG = logging.getLogger("flexarm.plan")
#: weight ε (s) of the torque-jump penalty beside the move time (objective = "time")
SMOOTHING: float = 1e-4
#: an energy-optimal move without move_time takes this many times the rigid arm's minimum time
ENERGY_TIME_FACTOR: float = 1.5
#: degree of the Radau IIA collocation on each interval (order 2·3 − 1 = 5)
COLLOCATION_DEGREE: int = 3


def _numbers(value: Any, key: str, n: int, positive: bool = True) -> np.ndarray:
    items = value if isinstance(value, list) else [value] * n
    if len(items) != n or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
                              or (positive and v <= 0) for v in items):
        bound = " > 0" if positive else ""
        raise ControlError(f"plan.{key} = {value!r} is not allowed; expected one finite number{bound} for every "
                           f"joint, or {n} of them")
    return np.array(items, dtype=float)


def _number(value: Any, key: str, lo: float = 0.0, hi: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo < value <= hi:
        shown = f"{lo:g} < value" + (f" <= {hi:g}" if hi < math.inf else "")
        raise ControlError(f"plan.{key} = {value!r} is not allowed; expected a number, {shown}")
    return float(value)


def _integer(value: Any, key: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ControlError(f"plan.{key} = {value!r} is not allowed; expected an integer {lo}..{hi}")
    return int(value)


@dataclass(frozen=True, eq=False)
class PlanSettings:
    """A validated ``[plan]`` table (docs/scenario.md: every key with its unit and range)."""

    target: np.ndarray
    torque_limit: np.ndarray
    objective: str = "time"
    move_time: float | None = None
    residual_vibration: float = 5e-5
    tip_limit: float | None = None
    rate_limit: np.ndarray | None = None
    plant_modes: int | None = None
    intervals: int = 100
    check_time: float = 1.0
    angle_tolerance: float = 1e-3
    compare_kp: np.ndarray | None = None
    compare_kd: np.ndarray | None = None
    max_iter: int = 3000
    tol: float = 1e-8

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], arm) -> "PlanSettings":
        if not isinstance(d, Mapping):
            raise ControlError(f"[plan] must be a table, got {d!r}")
        unknown = [k for k in d if k not in PLAN_KEYS]
        if unknown:
            raise ControlError(f"[plan]: {unknown_key(unknown[0], PLAN_KEYS)}")
        n = arm.n_links
        for key in ("target", "torque_limit"):
            if key not in d:
                raise ControlError(f"[plan]: {key!r} is required")
        kw: dict[str, Any] = {"target": _numbers(d["target"], "target", n, positive=False),
                              "torque_limit": _numbers(d["torque_limit"], "torque_limit", n)}
        objective = d.get("objective", "time")
        if objective not in PLAN_OBJECTIVES:
            raise ControlError(f"plan.objective = {objective!r} is not allowed; expected one of "
                               f"{', '.join(PLAN_OBJECTIVES)}")
        kw["objective"] = objective
        if objective == "time" and "move_time" in d:
            raise ControlError("plan.move_time applies to objective = 'energy' only (a time-optimal plan finds it)")
        for key in ("move_time", "residual_vibration", "tip_limit", "check_time", "angle_tolerance"):
            if key in d:
                kw[key] = _number(d[key], key)
        if "tol" in d:
            kw["tol"] = _number(d["tol"], "tol", hi=1e-2)
        for key in ("rate_limit", "compare_kp", "compare_kd"):
            if key in d:
                kw[key] = _numbers(d[key], key, n)
        if "compare_kd" in d and "compare_kp" not in d:
            raise ControlError("plan.compare_kd needs compare_kp (the PD stiffness of the ZVD-shaped comparison)")
        if "plant_modes" in d:
            kw["plant_modes"] = _integer(d["plant_modes"], "plant_modes", 1, MAX_MODES)
        if "intervals" in d:
            kw["intervals"] = _integer(d["intervals"], "intervals", 4, 2000)
        if "max_iter" in d:
            kw["max_iter"] = _integer(d["max_iter"], "max_iter", 1, 100_000)
        return cls(**kw)


# ------------------------------------------------------------------------------------------- collocation


def _radau(d: int) -> tuple[np.ndarray, np.ndarray]:
    """Collocation points τ (0 and the d Radau IIA points in (0, 1]) and C[r, j] = ℓ_r'(τ_j)."""
    import casadi as ca

    tau = np.append(0.0, ca.collocation_points(d, "radau"))
    C = np.zeros((d + 1, d + 1))
    for r in range(d + 1):
        p = np.poly1d([1.0])
        for s in range(d + 1):
            if s != r:
                p *= np.poly1d([1.0, -tau[s]]) / (tau[r] - tau[s])
        dp = np.polyder(p)
        C[r] = [dp(t) for t in tau]
    return tau, C


def radau_interval(cm, pts: list, uk, zk, h) -> tuple[list, list, list]:
    """One collocation interval of the CasADi model ``cm`` on symbols (SX or MX): ``pts`` the state at the interval's
    start and at its d collocation points (the last is its end), ``uk`` the interval's torque, ``zk`` (n_fast × d)
    an AIM's fast coordinates there, ``h`` its length. Returns the collocation defects and the manifold residuals
    (each a list over the points, to be zero) and the tip deflections ``w_tip_*`` at each point."""
    d = len(pts) - 1
    _, C = _radau(d)
    tips = [i for i, name in enumerate(cm.output_names) if name.startswith("w_tip_")]
    defects, residuals, tipvals = [], [], []
    for j in range(1, d + 1):
        out = cm.implicit(pts[j], uk, zk[:, j - 1] if cm.n_fast else type(uk)(0, 1))
        defects.append(sum(float(C[r, j]) * pts[r] for r in range(d + 1)) - h * out[0])
        if cm.n_fast:
            residuals.append(out[1])
        tipvals.append([out[2 + i] for i in tips])
    return defects, residuals, tipvals


@dataclass
class _Solution:
    T: float
    u: np.ndarray  # (N, nj) torque on each interval
    x: np.ndarray  # (N + 1, nx) states at the knots
    success: bool
    status: str
    iterations: int
    seconds: float


def collocation_plan(cm, x0: np.ndarray, xf: np.ndarray, limit: np.ndarray, intervals: int, *,
                     move_time: float | None = None, tip_limit: float | None = None,
                     rate_limit: np.ndarray | None = None, guess: _Solution | None = None,
                     max_iter: int = 3000, tol: float = 1e-8) -> _Solution:
    """Solve the rest-to-rest problem on the CasADi model ``cm`` (module notes): least time when ``move_time``
    is None, else least ∫|u|² dt in that time. ``guess``: a solution of another model whose joint coordinates
    start this one (the others start at 0)."""
    import casadi as ca

    d = COLLOCATION_DEGREE
    nx, nz, nu, N = len(cm.state_names), cm.n_fast, limit.size, intervals
    ns = nx // 2
    opti = ca.Opti()
    T = opti.variable() if move_time is None else move_time
    X = opti.variable(nx, N + 1)
    Xi = opti.variable(nx, N * (d - 1))
    Z = opti.variable(nz, N * d) if nz else None
    U = opti.variable(nu, N)
    h = T / N
    xk, xi, xn, uk, zk = (ca.MX.sym(s, *shape) for s, shape in
                          (("xk", (nx, 1)), ("xi", (nx, d - 1)), ("xn", (nx, 1)), ("uk", (nu, 1)), ("zk", (nz, d))))
    hk = ca.MX.sym("h")
    defects, residuals, tipvals = radau_interval(cm, [xk] + [xi[:, j] for j in range(d - 1)] + [xn], uk, zk, hk)
    tipvals = [w for point in tipvals for w in point]
    interval = ca.Function("interval", [xk, xi, xn, uk, zk, hk],
                           [ca.vertcat(*defects), ca.vertcat(*residuals) if nz else ca.MX(0, 1),
                            ca.vertcat(*tipvals) if tipvals else ca.MX(0, 1)])
    # SX inside each interval (its derivatives built once, small), the intervals on threads over the allowed cores
    many = interval.expand().map(N, "thread", max(1, min(N, len(os.sched_getaffinity(0)))))
    dfc, res, tip = many(X[:, :N], Xi, X[:, 1:], U, Z if nz else ca.MX(0, N * d), ca.repmat(h, 1, N))
    opti.subject_to(ca.vec(dfc) == 0)
    if nz:
        opti.subject_to(ca.vec(res) == 0)
        opti.subject_to(Z[:, N * d - 1] == 0)
    opti.subject_to(X[:, 0] == x0)
    opti.subject_to(X[:, N] == xf)
    for j in range(nu):
        opti.subject_to(opti.bounded(-float(limit[j]), U[j, :], float(limit[j])))
    if tip_limit is not None and tipvals:
        opti.subject_to(opti.bounded(-tip_limit, ca.vec(tip), tip_limit))
    if rate_limit is not None:
        for j in range(nu):
            opti.subject_to(opti.bounded(-float(rate_limit[j]), X[ns + j, :], float(rate_limit[j])))
    if move_time is None:
        opti.subject_to(opti.bounded(1e-3, T, 1e3))
        jumps = (U[:, 1:] - U[:, :-1]) / ca.repmat(ca.DM(limit), 1, N - 1)
        opti.minimize(T + SMOOTHING * ca.sumsqr(jumps))
    else:
        opti.minimize(h * ca.sumsqr(U))
    # the start: the guess's joint coordinates (or a straight line), its torques, 0 elsewhere
    joints = list(range(nu)) + list(range(ns, ns + nu))
    if guess is not None:
        gx = np.zeros((N + 1, nx))
        gx[:, joints] = guess.x[:, list(range(nu)) + list(range(guess.x.shape[1] // 2, guess.x.shape[1] // 2 + nu))]
        gu, gT = guess.u, guess.T
    else:
        s = np.linspace(0.0, 1.0, N + 1)[:, None]
        gx = x0 + (xf - x0) * s
        gu = np.outer(np.where(np.arange(N) < N / 2, 1.0, -1.0), limit * np.sign(xf[:nu] - x0[:nu]))
        gT = 1.0 if move_time is None else move_time
    opti.set_initial(X, gx.T)
    opti.set_initial(Xi, np.repeat(0.5 * (gx[:-1] + gx[1:]), d - 1, axis=0).T)
    opti.set_initial(U, gu.T)
    if move_time is None:
        opti.set_initial(T, gT)
    opti.solver("ipopt", {"print_time": False},
                {"max_iter": max_iter, "tol": tol, "print_level": 0, "sb": "yes"})
    t0 = time.perf_counter()
    try:
        sol = opti.solve()
        value, ok = sol.value, True
    except RuntimeError:  # ipopt failed: keep its last iterate, marked
        value, ok = opti.debug.value, False
    seconds = time.perf_counter() - t0
    stats = opti.stats()
    Tv = float(value(T)) if move_time is None else float(move_time)
    u = np.atleast_2d(np.asarray(value(U), dtype=float)).reshape(nu, N).T
    x = np.asarray(value(X), dtype=float).reshape(nx, N + 1).T
    return _Solution(Tv, u, x, ok and bool(stats.get("success", ok)), str(stats.get("return_status", "")),
                     int(stats.get("iter_count", 0)), seconds)


def _rest(cm, theta: np.ndarray) -> np.ndarray:
    x = np.zeros(len(cm.state_names))
    x[: theta.size] = theta
    return x


def rigid_min_time(arm, theta0: np.ndarray, target: np.ndarray, limit: np.ndarray, intervals: int = 100,
                   **options: Any) -> _Solution:
    """The rigid arm's (:meth:`~flexarm.description.Arm.rigid`) time-optimal rest-to-rest move under the torque
    limits, on the same collocation: bang-bang, and the physical bound of the flexible arm's plan."""
    from ..equations.model import Model

    cm = Model(arm.rigid()).to_casadi()
    return collocation_plan(cm, _rest(cm, theta0), _rest(cm, target), limit, intervals, **options)


# ------------------------------------------------------------------------------------------- the report


@dataclass(eq=False)
class PlanReport:
    """A plan, its check on the plant, and the ZVD-shaped PD move it is compared with."""

    settings: PlanSettings
    success: bool
    message: str
    t: np.ndarray  # (N + 1,) knots (s)
    torque: np.ndarray  # (N, n_joints) torque on each interval (N m)
    result: Any  # SimulationResult of the plan on the plant
    info: dict[str, Any] = field(default_factory=dict)
    pd_result: Any = None  # the ZVD-shaped PD move on the plant
    pd_reference: Any = None  # its shaped θ_ref at the result's times
    interrupted: str | None = None  # "SIGINT" or "SIGTERM" when a signal stopped the check on the plant

    def table(self) -> tuple[np.ndarray, np.ndarray]:
        """(t, τ) rows of the ``[input] table``: a step at every knot, 0 from the end of the move on."""
        N, nj = self.torque.shape
        t = [0.0]
        v = [self.torque[0]]
        for k in range(1, N + 1):
            nxt = self.torque[k] if k < N else np.zeros(nj)
            t += [float(self.t[k]), float(self.t[k])]
            v += [self.torque[k - 1], nxt]
        return np.array(t), np.array(v)

    def write_csv(self, path) -> Any:
        """The torque table (header ``t,tau_1,…`` after comment lines: ``pandas.read_csv(path, comment="#")``),
        written atomically."""
        from ..io import atomic_path

        t, v = self.table()
        lines = ["# flexarm plan: piecewise-constant torques (N m); a repeated time is a step"]
        if self.result is not None and self.result.interrupted:  # solved, its check on the plant stopped
            lines.append(f"# NOT CHECKED ON THE PLANT: {' '.join(str(self.message).split())}")
        elif not self.success:  # (still a table an [input] can read: the mark is a comment)
            lines.append(f"# NOT A SOLVED PLAN: {' '.join(str(self.message).split())}")
        lines.append(",".join(["t"] + [f"tau_{j + 1}" for j in range(v.shape[1])]))  # (pandas: comment="#")
        lines += [",".join(repr(float(x)) for x in (tk, *row)) for tk, row in zip(t, v)]
        with atomic_path(path) as tmp:
            tmp.write_text("\n".join(lines) + "\n")
        return path

    def to_json(self) -> dict[str, Any]:
        return {"success": self.success, "message": self.message, **self.info}


def _band_time(t: np.ndarray, theta: np.ndarray, target: np.ndarray, tips: list[np.ndarray], residual: float,
               tol: float) -> float | None:
    """The time from which every joint stays within ``tol`` of its target and every tip within ``residual``
    (None when the run ends outside that band): ``settled_s`` of a plan and of its ZVD-shaped PD move."""
    out = np.zeros(t.size, dtype=bool)
    for i in range(theta.shape[0]):
        out |= np.abs(theta[i] - target[i]) > tol
    for w in tips:
        out |= np.abs(w) > residual
    if out[-1]:
        return None
    bad = np.flatnonzero(out)
    return float(t[bad[-1] + 1]) if bad.size else float(t[0])


def _zvd_pd(scenario, ps: PlanSettings, own: int, plant_modes: int, start: float) -> dict[str, Any]:
    """The ZVD-shaped PD move of the same target (gains ``compare_kp``/``compare_kd``): the shortest minimum-jerk
    reference whose PD torques keep within the limits (on the scenario's arm, its own modes), then that move on
    the plant, and the time from which it stays within the residual and the angle tolerance."""
    from ..equations.model import Model
    from .experiment import ControllerSettings, run_controller

    kd = ps.compare_kd
    if kd is None:  # critically damped on the rigid arm's joint inertia at the target (its q: the joint angles)
        kd = 2.0 * np.sqrt(ps.compare_kp * np.diag(Model(scenario.arm.rigid()).mass_matrix(ps.target)))

    def run(move: float, modes: int, extra: float):
        cs = ControllerSettings(type="pd", target=ps.target, move_time=move, shaper="zvd", kp=ps.compare_kp,
                                kd=kd, plant_modes=modes, t_end=move + extra)
        sim = dataclasses.replace(scenario.simulation, t_start=0.0, t_end=move + extra)
        rep = run_controller(dataclasses.replace(scenario, controller=cs, simulation=sim), energies=False)
        return rep, rep.result, rep.result.tau

    def fits(move: float) -> bool:
        rep, res, tau = run(move, own, 1.0)
        peak = np.max(np.abs(tau), axis=1)
        _LOG.info("ZVD-shaped PD: a %.4g s move needs peak torques %s N m", move, np.round(peak, 3).tolist())
        return bool(np.all(peak <= ps.torque_limit))

    lo, hi = None, None
    for factor in (1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0):
        if fits(factor * start):
            hi = factor * start
            break
        lo = factor * start
    if hi is None:
        return {"settled_s": None, "reason": "no minimum-jerk move up to 10x the rigid minimum time keeps the "
                                             "PD torques within the limits"}
    while lo is not None and hi - lo > 1e-2 * hi:  # the shortest move within the limits, to 1 %
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if fits(mid) else (mid, hi)
    chosen = hi
    rep, _, _ = run(chosen, own, 1.0)
    shaper = rep.info["shaper"]
    extra = float(shaper["times"][-1]) + ps.check_time + 2.0
    _LOG.info("ZVD-shaped PD: the %.3g s move on the %d-mode plant", chosen, plant_modes)
    rep, res, tau = run(chosen, plant_modes, extra)
    tips = [res.tip_deflection(j) for j in res.flexible_links]
    band = _band_time(res.t, res.theta, ps.target, tips, ps.residual_vibration, ps.angle_tolerance)
    out = {"settled_s": band, "reference_move_time_s": chosen, "kp": ps.compare_kp.tolist(),
           "kd": kd.tolist(), "shaper": shaper, "peak_tau": np.max(np.abs(tau), axis=1).tolist(),
           "_result": res, "_reference": rep.reference}
    if band is None:
        out["reason"] = f"does not settle within the residual in the {res.t[-1]:.3g} s run"
    return out


@contextlib.contextmanager
def _interruptible():
    """Ctrl-C or SIGTERM during an ipopt solve: CasADi turns the KeyboardInterrupt that stops ipopt into a failed
    solve (NonIpopt_Exception_Thrown) and goes on; here the signal is remembered and raised again once the solve
    has returned (a KeyboardInterrupt, or SystemExit(143) for SIGTERM)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []

    def handler(sig, frame):
        got.append(sig)
        raise KeyboardInterrupt

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    except KeyboardInterrupt:
        if got and got[0] == signal.SIGTERM:
            raise SystemExit(128 + signal.SIGTERM) from None
        raise
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if got:
        if got[0] == signal.SIGTERM:
            raise SystemExit(128 + signal.SIGTERM)
        raise KeyboardInterrupt


def plan_motion(scenario) -> PlanReport:
    """Plan the scenario's ``[plan]`` on its model and check it on the plant (module notes)."""
    from ..equations.model import Model
    from ..inputs.torques import TabulatedTorque
    from ..simulation.simulate import simulate

    ps: PlanSettings | None = scenario.plan
    if ps is None:
        raise ControlError("the scenario has no [plan] table")
    arm, nj = scenario.arm, scenario.arm.n_links
    y_start = scenario.initial_state(Model(arm))  # [initial] on the scenario's own full model
    if np.any(y_start[nj:] != 0.0):
        raise ControlError("flexarm plan: a rest-to-rest plan starts at rest; [initial] may give theta only (no "
                           "omega, deflection or modal coordinates)")
    theta0 = y_start[:nj].copy()
    opts = {"max_iter": ps.max_iter, "tol": ps.tol}
    t_start = time.perf_counter()
    _LOG.info("rigid arm: the time-optimal move (%d intervals)", ps.intervals)
    with _interruptible():
        rigid = rigid_min_time(arm, theta0, ps.target, ps.torque_limit, ps.intervals, rate_limit=ps.rate_limit,
                               **opts)
    _LOG.info("rigid arm: %.4g s (%s, %d iterations)", rigid.T, rigid.status, rigid.iterations)
    model = scenario.model()
    cm = model.to_casadi()
    _LOG.info("planning on %s (%d intervals)", model.describe(), ps.intervals)
    move_time = None
    if ps.objective == "energy":
        move_time = ps.move_time if ps.move_time is not None else ENERGY_TIME_FACTOR * rigid.T
    with _interruptible():
        sol = collocation_plan(cm, _rest(cm, theta0), _rest(cm, ps.target), ps.torque_limit, ps.intervals,
                               move_time=move_time, tip_limit=ps.tip_limit,
                               rate_limit=ps.rate_limit, guess=rigid if rigid.success else None, **opts)
    solve_time = time.perf_counter() - t_start
    _LOG.info("plan: %.4g s (%s, %d iterations, %.3g s)", sol.T, sol.status, sol.iterations, sol.seconds)
    knots = np.linspace(0.0, sol.T, ps.intervals + 1)
    report = PlanReport(ps, False, "", knots, sol.u, None)
    own = max((ld.modes for ld in arm.links if ld.kind == "flexible"), default=1)
    plant_modes = ps.plant_modes or own
    plant = Model(arm.with_modes(plant_modes)) if arm.flexible_indices else Model(arm)
    t_tab, v_tab = report.table()
    law = TabulatedTorque(t_tab, v_tab, field="plan")
    sim = scenario.simulation
    t1 = sol.T + ps.check_time
    dt = sim.dt_output or 1e-3
    t_eval = np.append(np.arange(0.0, t1, dt), t1)
    _LOG.info("checking the plan on %s over %.3g s", plant.describe(), t1)
    y0 = scenario.initial_state(plant)
    res = simulate(plant, (0.0, t1), law, y0=y0, t_eval=t_eval, rtol=sim.rtol, atol=sim.atol,
                   outputs=scenario.output_map(plant, energies=False), on_signal="return")
    report.result = res
    if res.interrupted:  # the plan is solved: it is kept, marked as not checked
        report.interrupted = res.attrs.get("stop_signal", "SIGINT")
        report.message = (f"the check on the plant was {res.message}; the table is ipopt's plan ({sol.status}), not "
                          "checked on the plant")
        report.info = {"objective": ps.objective, "move_time_s": sol.T, "ipopt": {"status": sol.status,
                       "iterations": sol.iterations, "seconds": sol.seconds}, "solve_time_s": solve_time,
                       "planning_model": model.describe(), "plant": plant.describe(), "intervals": ps.intervals,
                       "target": ps.target.tolist(), "start": theta0.tolist(), "interrupted": report.interrupted}
        return report
    after = res.t >= sol.T
    tips = {j: res.tip_deflection(j) for j in res.flexible_links}
    residual = max((float(np.max(np.abs(w[after]))) for w in tips.values()), default=0.0)
    angle_error = float(np.max(np.abs(res.theta[:, after] - ps.target[:, None])))
    settled = _band_time(res.t, res.theta, ps.target, list(tips.values()), ps.residual_vibration,
                         ps.angle_tolerance)
    info: dict[str, Any] = {
        "objective": ps.objective, "move_time_s": sol.T, "settled_s": settled, "residual_vibration_m": residual,
        "residual_limit_m": ps.residual_vibration, "final_angle_error_rad": angle_error,
        "peak_tip_m": max((float(np.max(np.abs(w))) for w in tips.values()), default=0.0),
        "peak_tau": np.max(np.abs(sol.u), axis=0).tolist(), "torque_limit": ps.torque_limit.tolist(),
        "energy_N2m2s": float(np.sum(sol.u ** 2) * sol.T / ps.intervals),
        "solve_time_s": solve_time, "ipopt": {"status": sol.status, "iterations": sol.iterations,
                                               "seconds": sol.seconds},
        "rigid_min_time_s": rigid.T if rigid.success else None, "rigid_status": rigid.status,
        "time_over_rigid": sol.T / rigid.T if rigid.success else None,
        "planning_model": model.describe(), "plant": plant.describe(), "intervals": ps.intervals,
        "target": ps.target.tolist(), "start": theta0.tolist(), "plant_success": bool(res.success),
    }
    problems = []
    if not sol.success:
        problems.append(f"ipopt did not solve the plan ({sol.status}); the table is its last iterate")
    if not res.success:
        problems.append(f"the plant simulation failed: {res.message}")
    if residual > ps.residual_vibration:
        problems.append(f"the residual vibration on the plant, {residual:.3g} m, exceeds residual_vibration = "
                        f"{ps.residual_vibration:g} m")
    if angle_error > ps.angle_tolerance:
        problems.append(f"the joints end {angle_error:.3g} rad from the target on the plant (angle_tolerance = "
                        f"{ps.angle_tolerance:g} rad)")
    report.success = not problems
    report.message = "; ".join(problems) if problems else (
        f"{ps.objective}-optimal plan of {sol.T:.4g} s, checked on the plant")
    if "stop_signal" in res.attrs:  # a signal as the check reached its end: the checked plan is kept, no more runs
        report.interrupted = res.attrs["stop_signal"]
        report.message += f"; stopped ({report.interrupted}) as the check ended: no ZVD-shaped PD comparison"
        report.info = info
        return report
    if ps.compare_kp is not None:
        try:
            pd = _zvd_pd(scenario, ps, own, plant_modes, rigid.T if rigid.success else sol.T)
        except (KeyboardInterrupt, SystemExit) as exc:  # the plan is solved and checked: keep it
            if isinstance(exc, SystemExit) and exc.code != 128 + 15:
                raise
            report.interrupted = "SIGTERM" if isinstance(exc, SystemExit) else "SIGINT"
            report.message += f"; the ZVD-shaped PD comparison was stopped ({report.interrupted})"
            report.info = info
            return report
        report.pd_result, report.pd_reference = pd.pop("_result", None), pd.pop("_reference", None)
        info["zvd_pd"] = pd
        if pd.get("settled_s") and settled is not None:
            info["time_over_zvd_pd"] = settled / pd["settled_s"]
    report.info = info
    return report
