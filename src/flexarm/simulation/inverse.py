"""Inverse dynamics along prescribed joint motion, for every model of the protocol (full, TGM, AIM).

With θ(t), θ̇(t), θ̈(t) given, the model's elastic coordinates e are integrated under the torques τ
that make the model's own forward dynamics reproduce the prescribed joint acceleration,

    θ̈(y, τ) = θ̈_prescribed(t),      y = (θ(t), e, θ̇(t), ė),

solved by Newton's method on τ with the model's right-hand side (``rhs``). For the full and TGM
models θ̈ is affine in τ and one step is exact; for an AIM model the fast modes are slaved along the
prescribed motion and a few steps converge. The same evaluation serves the forward simulation, so
no physics is written twice; the tests compare with τ = M_θθ θ̈ + M_θe ë + h_θ assembled from M and h.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..equations.model import DynamicsModel, Model
from ..inputs.torques import ExpressionTorque
from ..outputs import OutputMap
from .monitor import Progress, RunMonitor, raise_if_stopped
from .result import FAILED, SimulationResult, build_result
from .simulate import (
    SCIPY_METHODS,
    SMALL_DEFLECTION_LIMIT,
    STIFF_RATIO,
    SimulationError,
    _check_outputs,
    _check_settings,
    _compiled_torque,
    _integrate,
    check_time_limit,
)

__all__ = ["inverse_dynamics", "joint_torques", "InverseSolver", "INVERSE_METHODS"]

#: methods inverse dynamics takes ("auto": Radau when the retained modes are stiff, else RK45).
INVERSE_METHODS = ("auto",) + SCIPY_METHODS
#: Newton steps on τ per evaluation before the solve is declared failed.
MAX_NEWTON = 20


def joint_torques(model: Model, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> NDArray:
    """τ = (M q̈ + h)_θ: the joint rows of the equations of motion of a full model (N m)."""
    M, h = model.forces(q, qd)
    return (M @ np.asarray(qdd, dtype=float) + h)[: model.n_joints]


class InverseSolver:
    """τ(y, θ̈) for one run of ``model``: Newton on the joint rows of the model's ``rhs``, warm-started."""

    def __init__(self, model: DynamicsModel) -> None:
        self.model = model
        self.ev = model.evaluator()
        self.tau = np.zeros(model.n_joints)
        self.steps = 0
        self.affine = model.slaved == "none"  # slaved models depend on τ through their manifold too

    def solve(self, y: NDArray, alpha: NDArray) -> tuple[NDArray, NDArray] | None:
        """(τ, ẏ) with ẏ's joint accelerations equal to ``alpha``; None when the model cannot be evaluated."""
        m = self.model
        nj, nq = m.n_joints, m.n_q
        tau = self.tau.copy()
        f, st = self.ev.rhs(y, tau)
        if st < 0 or not np.all(np.isfinite(f)):
            return None
        F = np.empty((f.size, nj))
        for j in range(nj):  # ∂ẏ/∂τ: exact for the affine full/TGM models at any step
            d = max(1.0, abs(tau[j]))
            tp = tau.copy()
            tp[j] += d
            fj, st = self.ev.rhs(y, tp)
            if st < 0:
                return None
            F[:, j] = (fj - f) / d
        try:
            lu = np.linalg.inv(F[nq : nq + nj])
        except np.linalg.LinAlgError:
            return None
        if self.affine:  # ẏ = M⁻¹(Bτ − h) is affine in τ: one step, and ẏ from the same columns
            step = lu @ (alpha - f[nq : nq + nj])
            self.tau = tau + step
            self.steps += 1
            return self.tau.copy(), f + F @ step
        for _ in range(MAX_NEWTON):
            step = lu @ (alpha - f[nq : nq + nj])
            tau = tau + step
            f, st = self.ev.rhs(y, tau)
            self.steps += 1
            if st < 0 or not np.all(np.isfinite(f)):
                return None
            if np.max(np.abs(step)) <= 1e-12 * max(1.0, float(np.max(np.abs(tau)))):
                self.tau = tau
                return tau, f
        return None


def _check_continuous(motion, t0: float, t1: float) -> None:
    """Refuse a motion whose angle or rate jumps inside (t0, t1): no finite torque makes θ or ω jump (α may). The
    jumps of expressions are looked for where they switch (their step, sign, abs, ramp, min and max); a table's at
    its ends inside the run, where it is held at rest."""
    exprs = motion.expressions()
    if exprs is None:  # a table is a cubic spline, continuous inside; held at rest outside its times
        ts = np.linspace(*motion.t_span, 201)
        w_max = np.max(np.abs(np.asarray(motion.omega(ts), dtype=float)), axis=1)  # per joint, over the table
        for end, which in zip(motion.t_span, ("starts", "ends")):
            if t0 < end < t1:
                w = np.asarray(motion.omega(end), dtype=float)
                moving = np.abs(w) > 1e-3 * w_max + 1e-9  # (a table of a motion at rest ends within its spline's error)
                if np.any(moving):
                    j = int(np.argmax(moving))
                    raise SimulationError(
                        f"input.prescribed: the table {which} at t = {end:.6g} s with joint {j + 1} moving at "
                        f"{w[j]:.6g} rad/s, and is held at rest {'before' if which == 'starts' else 'after'} it: no "
                        f"finite torque makes ω jump; give the table over the whole run ({t0:g} to {t1:g} s), or "
                        "let it start and end at rest")
        return
    from ..inputs.laws import breakpoints

    n = motion.n
    _check_sampled(motion, exprs, t0, t1)
    switches = breakpoints(ExpressionTorque(list(exprs[: 2 * n])), t0, t1)
    _check_finite(motion, exprs, switches)
    for b in switches:
        eps = 1e-9 * max(1.0, abs(b))
        for name, f, rate, unit in (("angle", motion.theta, motion.omega, "rad"),
                                    ("rate", motion.omega, motion.alpha, "rad/s")):
            lo, hi = np.asarray(f(b - eps), dtype=float), np.asarray(f(b + eps), dtype=float)
            slope = np.maximum(np.abs(np.asarray(rate(b - eps), dtype=float)), np.abs(np.asarray(rate(b + eps), dtype=float)))
            over = np.abs(hi - lo) > 1e-6 + 4 * eps * slope  # (beyond what the rate moves it across 2 eps)
            if np.any(over):
                j = int(np.argmax(over))
                raise SimulationError(
                    f"input.prescribed: joint {j + 1}'s {name} jumps by {hi[j] - lo[j]:.6g} {unit} at t = {b:.6g} s "
                    f"({exprs[j].text!r}); no finite torque makes θ or ω jump: make the motion continuous in its "
                    "angle and rate (its acceleration may jump)")


def _check_finite(motion, exprs, ts: NDArray) -> list[NDArray]:
    """θ, ω and α of a motion of expressions at the times ``ts``, each (n, ts.size); refused where one is not
    finite."""
    n = motion.n
    values = [np.asarray(f(ts), dtype=float).reshape(n, ts.size) for f in (motion.theta, motion.omega, motion.alpha)]
    for (name, unit), v in zip((("angle", "rad"), ("rate", "rad/s"), ("acceleration", "rad/s²")), values):
        bad = ~np.isfinite(v)
        if bad.any():
            j, k = np.unravel_index(int(np.argmax(bad)), bad.shape)
            raise SimulationError(
                f"input.prescribed: joint {j + 1}'s {name} is {v[j, k]} {unit} at t = {ts[k]:.6g} s "
                f"({exprs[j].text!r}); the motion needs a finite angle, rate and acceleration over the run")
    return values


def _check_sampled(motion, exprs, t0: float, t1: float) -> None:
    """Refuse a motion of expressions whose θ, ω or α is not finite on [t0, t1], or whose θ or ω jumps where no
    step, sign, abs, ramp, min or max switches (such as sqrt((t - 0.5)^2)): on a grid of 1000 points per second
    (at least 10,001), a change between neighbours beyond 4× what the derivative there allows, or against the
    derivative at both ends, is bisected to round-off, where a jump keeps its size, a pole grows and a smooth change
    vanishes."""
    n = motion.n
    ts = np.linspace(t0, t1, int(min(2_000_001, max(10_001, np.ceil((t1 - t0) * 1000) + 1))))
    values = _check_finite(motion, exprs, ts)
    dt = ts[1] - ts[0]
    for (name, unit, f, tol), v, d in zip((("angle", "rad", motion.theta, 1e-6), ("rate", "rad/s", motion.omega, 1e-6)),
                                          values[:2], values[1:]):
        allowed = 4.0 * np.maximum(np.abs(d[:, :-1]), np.abs(d[:, 1:])) * dt + 1e-9
        change = np.diff(v, axis=1)
        # a change against the derivative at both ends: across a pole (1/(t − c): up while ω < 0 either side)
        off = (change * d[:, :-1] < 0) & (change * d[:, 1:] < 0) & (np.abs(change) > 1e-6)
        jj, kk = np.nonzero((np.abs(change) > allowed) | off)
        if not jj.size:
            continue
        cells = np.arange(jj.size)

        def at(g, t):  # g of each flagged cell's own joint at the cells' times t
            return np.asarray(g(t), dtype=float).reshape(n, t.size)[jj, cells]

        a, b = ts[kk].copy(), ts[kk + 1].copy()
        fa, fb = v[jj, kk].copy(), v[jj, kk + 1].copy()
        for _ in range(80):  # every flagged cell at once: keep the half that changes more
            m = 0.5 * (a + b)
            live = (a < m) & (m < b)
            if not live.any():
                break
            fm = at(f, m)
            stop = live & ~np.isfinite(fm)  # a point where it is not finite ends that cell's search
            a, b = np.where(stop, m, a), np.where(stop, m, b)
            left = live & ~stop & (np.abs(fm - fa) >= np.abs(fb - fm))
            right = live & ~stop & ~left
            b, fb = np.where(left, m, b), np.where(left, fm, fb)
            a, fa = np.where(right, m, a), np.where(right, fm, fa)
        tj = 0.5 * (a + b)
        # the change across ±eps and ±eps/10 about the point (either side, as at a switch, whose own value may split
        # it): a smooth change shrinks tenfold, a jump keeps its size, a pole grows
        eps = np.maximum(1e-9, 1e3 * np.spacing(np.abs(tj)))  # (1e3 ulps far from t = 0: a smooth change still shrinks)
        lo, hi = at(f, tj - eps), at(f, tj + eps)
        near = np.abs(at(f, tj + 0.1 * eps) - at(f, tj - 0.1 * eps))
        wide = np.abs(hi - lo)
        bad = np.isfinite(lo) & np.isfinite(hi) & np.isfinite(near) & (wide > tol) & (near > 0.5 * wide)
        if bad.any():
            c = int(np.argmax(bad))
            what = (f"is unbounded at t = {tj[c]:.6g} s" if near[c] > 2.0 * wide[c] else
                    f"jumps by {hi[c] - lo[c]:.6g} {unit} at t = {tj[c]:.6g} s")
            raise SimulationError(
                f"input.prescribed: joint {jj[c] + 1}'s {name} {what} ({exprs[jj[c]].text!r}); no finite torque "
                "makes θ or ω jump: make the motion continuous in its angle and rate (its acceleration may jump)")
        _check_finite(motion, exprs, tj)


def _trajectory(motion, nj: int) -> Callable[[float], tuple[NDArray, NDArray, NDArray]]:
    """t → (θ, ω, α) of the prescribed motion: one call of the compiled program of its expressions and their
    derivatives (the torque laws' language, :func:`flexarm.inputs.laws.torque`) where it is made of expressions,
    else its own functions (a table's spline)."""
    exprs = motion.expressions()
    call = _compiled_torque(ExpressionTorque(list(exprs)), 3 * nj) if exprs is not None else None
    if call is None:
        return lambda t: (np.asarray(motion.theta(t), dtype=float), np.asarray(motion.omega(t), dtype=float),
                          np.asarray(motion.alpha(t), dtype=float))
    zero = np.zeros(3 * nj)

    def trajectory(t: float) -> tuple[NDArray, NDArray, NDArray]:
        v = call(t, zero, zero)
        return v[:nj], v[nj : 2 * nj], v[2 * nj :]

    return trajectory


def inverse_dynamics(
    model: DynamicsModel,
    t_span: tuple[float, float],
    motion,
    y0: ArrayLike | None = None,
    method: str = "auto",
    rtol: float = 1e-6,
    atol: float = 1e-9,
    t_eval: ArrayLike | None = None,
    max_step: float = np.inf,
    progress: Progress = False,
    deflection_limit: float = SMALL_DEFLECTION_LIMIT,
    outputs: OutputMap | None = None,
    on_signal: str = "raise",
    time_limit: float | None = None,
) -> SimulationResult:
    """Deflections and joint torques along prescribed joint motion.

    Parameters
    ----------
    model : any model of the protocol (full, TGM, AIM).
    motion : a :class:`~flexarm.inputs.torques.PrescribedMotion` (``theta``, ``omega``, ``alpha``
        functions of t).
    y0 : initial state (q, q̇) of the model; its joint part is ignored (taken from the motion),
        its modal part is the initial deflection and rate (default: undeformed, at rest).
    method : "auto" (Radau when the retained modes are stiff, else RK45) or one of scipy's methods;
        the compiled loops integrate forward dynamics only.
    outputs : the output map for ``model.full`` (default: the built-in signals).
    on_signal : as :func:`~flexarm.simulation.simulate.simulate`.

    Returns
    -------
    SimulationResult with ``tau`` the joint torques that produce the motion.
    """
    if isinstance(motion, (list, tuple)):  # angles of t, one per joint, as a scenario's [input.prescribed] gives
        from ..inputs.torques import PrescribedMotion

        try:
            motion = PrescribedMotion(list(motion))
        except ValueError as exc:
            raise SimulationError(f"motion = {list(motion)!r}: {exc}") from None
    if getattr(motion, "n", None) != model.n_joints:
        raise SimulationError(
            f"prescribed motion has {getattr(motion, 'n', '?')} joints; the arm has {model.n_joints}"
        )
    if method not in INVERSE_METHODS:
        raise SimulationError(f"method = {method!r} is not allowed for inverse dynamics ([input.prescribed]); "
                              f"expected one of {', '.join(INVERSE_METHODS)}")
    t0, t1, y0, t_eval = _check_settings(model, t_span, y0, method, rtol, atol, t_eval)
    _check_outputs(model, outputs)
    _check_continuous(motion, t0, t1)
    if method == "auto":
        method = "Radau" if model.stiffness_ratio > STIFF_RATIO else "RK45"
    nj, nq = model.n_joints, model.n_q
    ne = nq - nj
    solver = InverseSolver(model)
    trouble: list[str] = []

    trajectory = _trajectory(motion, nj)

    def state(t: float, z: NDArray) -> tuple[NDArray, NDArray]:
        """(y, α): the model's state at t from the integrated modal part z, and the prescribed accelerations."""
        theta, omega, alpha = trajectory(t)
        y = np.empty(2 * nq)
        y[:nj] = theta
        y[nj:nq] = z[:ne]
        y[nq : nq + nj] = omega
        y[nq + nj :] = z[ne : 2 * ne]
        return y, alpha

    def fun(t: float, z: NDArray) -> NDArray:
        y, alpha = state(t, z)
        got = solver.solve(y, alpha)
        if got is None:
            trouble.append(f"the torques for the prescribed motion could not be solved at t = {t:.6g} s")
            return np.full(z.size, np.nan)
        tau, f = got
        return np.concatenate([f[nj:nq], f[nq + nj :], [float(tau @ y[nq : nq + nj]), model.dissipation_power(y)]])

    margin_ev = model.evaluator()

    def margin(t: float, z: NDArray) -> float:
        y, _ = state(t, z)
        m = margin_ev.margin(y, solver.tau)  # the torques of the last solve: the slaved modes at this state
        return m if np.isfinite(m) else 1.0

    z0 = np.concatenate([y0[nj:nq], y0[nq + nj :], [0.0, 0.0]])
    monitor = RunMonitor(progress, f"inverse dynamics, {model.describe()}", t0, t1, check_time_limit(time_limit))
    sol, status, message, wall = _integrate(model, fun, z0, (t0, t1), method, t_eval, rtol, atol, max_step,
                                            monitor, margin)
    if trouble and status == FAILED:
        message = f"{trouble[0]}; {message}"
    nt = sol.t.size
    Y = np.full((model.n_state, nt), np.nan)
    tau = np.full((nj, nt), np.nan)
    for k in range(nt):
        Y[:, k], alpha = state(sol.t[k], sol.y[:, k])
        got = solver.solve(Y[:, k], alpha)
        if got is not None:
            tau[:, k] = got[0]
    attrs = {"rtol": rtol, "atol": atol, "t_span": (t0, t1), "inverse": True, "newton_steps": solver.steps}
    if monitor.stop_signal is not None:  # (a signal; a run past its time limit failed, with no signal)
        attrs["stop_signal"] = monitor.stop_signal
    res = build_result(model, outputs, sol.t, Y, tau, sol.y[2 * ne], sol.y[2 * ne + 1], status=status,
                       message=message, nfev=sol.nfev, njev=sol.njev, nlu=sol.nlu, wall=wall, method=method,
                       attrs=attrs, deflection_limit=deflection_limit)
    return raise_if_stopped(res, on_signal)
