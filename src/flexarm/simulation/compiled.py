"""Compiled integration: a Dormand–Prince 5(4) loop in numba, no Python call per step.

For batch use (sweeps, design loops) :func:`simulate_compiled` runs the whole integration inside one
compiled function: the same Butcher tableau, error norm, step control and dense output as
``scipy.integrate.solve_ivp(method="RK45")``, over the compiled equations of motion
(:mod:`flexarm.equations.kernels`). Results equal scipy's within the tolerance asked (tested).

Supported inputs are the torque laws that compile: constant torques, a tabulated torque (linear
interpolation in t, held outside the table) and a PD joint controller with constant target
(:class:`~flexarm.simulation.inputs.PDController` without feedforward), or their sum. Supported models:
the full model, TGM and AIM (steady and Euler) reduced models.
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate._ivp.rk import RK45

from ..equations import kernels
from ..equations.kernels import njit
from ..equations.model import Model
from .inputs import ExpressionTorque, PDController, TabulatedTorque, ZeroTorque
from .simulate import SimulationError, SimulationResult, _check_settings

__all__ = ["simulate_compiled", "CompiledInput"]

_TABLEAU = tuple(np.ascontiguousarray(a, dtype=float) for a in (RK45.A, RK45.B, RK45.C, RK45.E, RK45.P))


class CompiledInput:
    """τ(t, θ, ω) = τ0 + table(t) + kp (θ* − θ) − kd ω, in arrays the compiled loop reads."""

    def __init__(self, n: int, tau0=None, table_t=None, table_tau=None, kp=None, kd=None, target=None):
        self.n = n
        self.tau0 = np.zeros(n) if tau0 is None else np.asarray(tau0, dtype=float).reshape(n)
        self.table_t = np.zeros(1) if table_t is None else np.asarray(table_t, dtype=float)
        self.table_tau = np.zeros((1, n)) if table_tau is None else np.asarray(table_tau, dtype=float).reshape(-1, n)
        self.has_table = table_t is not None
        self.kp = np.zeros(n) if kp is None else np.broadcast_to(np.asarray(kp, dtype=float), (n,)).copy()
        self.kd = np.zeros(n) if kd is None else np.broadcast_to(np.asarray(kd, dtype=float), (n,)).copy()
        self.target = np.zeros(n) if target is None else np.asarray(target, dtype=float).reshape(n)

    @classmethod
    def from_law(cls, law, n: int) -> "CompiledInput":
        """Translate a flexarm torque law (or constant torques / None) into compiled form."""
        if law is None or isinstance(law, ZeroTorque):
            return cls(n)
        if isinstance(law, ExpressionTorque) and all(f.is_constant() for f in law.expressions):
            return cls(n, tau0=[float(f(0.0)) for f in law.expressions])
        if isinstance(law, TabulatedTorque):
            return cls(n, table_t=law.t, table_tau=law.values)
        if isinstance(law, PDController) and law.feedforward is None and all(f.is_constant() for f in law.target):
            return cls(n, kp=law.kp, kd=law.kd, target=[float(f(0.0)) for f in law.target])
        if not callable(law) and not hasattr(law, "torque"):
            arr = np.asarray(law, dtype=float).reshape(-1)
            if arr.size == n and np.all(np.isfinite(arr)):
                return cls(n, tau0=arr)
        raise SimulationError(
            f"inputs {law!r} cannot run compiled; use constant torques, a TabulatedTorque or a PDController "
            "with constant target (or simulate() for any law)"
        )

    @property
    def data(self) -> tuple:
        """The law as one tuple, the argument the compiled loop takes."""
        return (self.tau0, self.has_table, self.table_t, self.table_tau, self.kp, self.kd, self.target)

    def torque(self, t: float, theta: NDArray, omega: NDArray) -> NDArray:
        out = np.empty(self.n)
        _torque(t, theta, omega, self.data, out)
        return out


@njit(cache=True)
def _torque(t, theta, omega, law, out):
    """τ(t, θ, ω) into ``out``."""
    tau0, has_table, tt, tv, kp, kd, target = law
    n = tau0.size
    for i in range(n):
        out[i] = tau0[i] + kp[i] * (target[i] - theta[i]) - kd[i] * omega[i]
    if has_table:
        m = tt.size
        if t <= tt[0]:
            for i in range(n):
                out[i] += tv[0, i]
        elif t >= tt[m - 1]:
            for i in range(n):
                out[i] += tv[m - 1, i]
        else:
            k = np.searchsorted(tt, t) - 1
            w = (t - tt[k]) / (tt[k + 1] - tt[k])
            for i in range(n):
                out[i] += (1 - w) * tv[k, i] + w * tv[k + 1, i]


@njit(cache=True)
def _rhs(t, y, out, nj, reduced, law, data, work):
    """ẏ of the reduced state y = (q_r, q̇_r) into ``out``; returns the AIM sweeps (1 for full/TGM).

    ``reduced`` = (mode, slow, fast, inv_tau, steady, tol, r_state); mode 0: full/TGM model, mode 1: AIM
    (r kept in r_state between calls, the start of the next fixed point). Returns < 0 on failure:
    −2 mass matrix not positive definite, −4 AIM fixed point not converged.
    """
    mode, slow, fast, inv_tau, steady, tol, r_state = reduced
    q, qd, f, tau, acc, M, h, gy, tip, ws, wr, wa = work
    nqr = y.size // 2
    for i in range(nqr):
        out[i] = y[nqr + i]
    _torque(t, y[:nj], y[nqr:nqr + nj], law, tau)
    f[:] = 0.0
    f[:nj] = tau
    if mode == 0:
        for i in range(nqr):
            q[i] = y[i]
            qd[i] = y[nqr + i]
        ok = kernels._accel(q, qd, f, data, acc, M, h, gy, tip, ws, wr)
        for i in range(nqr):
            out[nqr + i] = acc[i]
        return 1 if ok else -2
    for i in range(nqr):
        q[slow[i]] = y[i]
        qd[slow[i]] = y[nqr + i]
    for i in range(fast.size):
        q[fast[i]] = r_state[i]
        qd[fast[i]] = 0.0
    a_dd = acc[:nqr]
    sweeps = kernels._aim(q, qd, f, slow, fast, inv_tau, steady, tol, 30, data, a_dd, M, h, gy, tip, ws, wr, wa)
    for i in range(fast.size):
        r_state[i] = q[fast[i]]
    for i in range(nqr):
        out[nqr + i] = a_dd[i]
    return -4 if sweeps == -1 else sweeps


@njit(cache=True)
def _rms(v, scale):
    s = 0.0
    for i in range(v.size):
        s += (v[i] / scale[i]) ** 2
    return np.sqrt(s / v.size)


@njit(cache=True)
def _dopri(t0, t1, y0, t_eval, rtol, atol, max_step, tableau, nj, reduced, law, data, work):
    """Dormand–Prince 5(4) with scipy's RK45 step control and dense output; all arrays allocated up front."""
    A, B, C, E, P = tableau
    n = y0.size
    ne = t_eval.size
    Y = np.empty((n, ne))
    nfev = 0
    Kst = np.empty((7, n))
    f = np.empty(n)
    f1 = np.empty(n)
    y = y0.copy()
    y_new = np.empty(n)
    ys = np.empty(n)
    sc = np.empty(n)
    err = np.empty(n)
    sw = _rhs(t0, y0, f, nj, reduced, law, data, work)
    nfev += 1
    if sw < 0:
        return Y, 0, t0, nfev, sw
    # initial step (Hairer–Nørsett–Wanner, as scipy's select_initial_step)
    for i in range(n):
        sc[i] = atol + abs(y0[i]) * rtol
    d0 = _rms(y0, sc)
    d1 = _rms(f, sc)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    h0 = min(h0, t1 - t0)
    for i in range(n):
        ys[i] = y0[i] + h0 * f[i]
    sw = _rhs(t0 + h0, ys, f1, nj, reduced, law, data, work)
    nfev += 1
    for i in range(n):
        err[i] = f1[i] - f[i]
    d2 = _rms(err, sc) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / 5.0)
    h_abs = min(100 * h0, h1, max_step)
    t = t0
    k_out = 0
    while k_out < ne and t_eval[k_out] <= t0:
        Y[:, k_out] = y0
        k_out += 1
    expo = -1.0 / 5.0
    while t < t1:
        min_step = 10 * abs(np.nextafter(t, np.inf) - t)
        if h_abs > max_step:
            h_abs = max_step
        elif h_abs < min_step:
            h_abs = min_step
        rejected = False
        while True:
            if h_abs < min_step:
                return Y, k_out, t, nfev, -1
            t_new = min(t + h_abs, t1)
            h = t_new - t
            h_abs = abs(h)
            Kst[0, :] = f
            for s in range(1, 6):
                for i in range(n):
                    acc = 0.0
                    for j in range(s):
                        acc += A[s, j] * Kst[j, i]
                    ys[i] = y[i] + h * acc
                sw = _rhs(t + C[s] * h, ys, Kst[s], nj, reduced, law, data, work)
                if sw < 0:
                    return Y, k_out, t, nfev + s, sw
            for i in range(n):
                acc = 0.0
                for j in range(6):
                    acc += B[j] * Kst[j, i]
                y_new[i] = y[i] + h * acc
            sw = _rhs(t_new, y_new, Kst[6], nj, reduced, law, data, work)
            nfev += 6
            if sw < 0:
                return Y, k_out, t, nfev, sw
            for i in range(n):
                acc = 0.0
                for j in range(7):
                    acc += E[j] * Kst[j, i]
                err[i] = h * acc
                sc[i] = atol + max(abs(y[i]), abs(y_new[i])) * rtol
            en = _rms(err, sc)
            if not np.isfinite(en):
                return Y, k_out, t, nfev, -3
            if en < 1:
                factor = 10.0 if en == 0 else min(10.0, 0.9 * en**expo)
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                break
            h_abs *= max(0.2, 0.9 * en**expo)
            rejected = True
        # dense output for the output times inside (t, t_new]
        while k_out < ne and t_eval[k_out] <= t_new:
            x = (t_eval[k_out] - t) / h
            p1 = x
            p2 = x * x
            p3 = p2 * x
            p4 = p3 * x
            for i in range(n):
                acc = 0.0
                for j in range(7):
                    acc += Kst[j, i] * (P[j, 0] * p1 + P[j, 1] * p2 + P[j, 2] * p3 + P[j, 3] * p4)
                Y[i, k_out] = y[i] + h * acc
            k_out += 1
        t = t_new
        y[:] = y_new
        f[:] = Kst[6]
    return Y, k_out, t, nfev, 0


def simulate_compiled(
    model,
    t_span: tuple[float, float],
    inputs=None,
    y0: ArrayLike | None = None,
    rtol: float = 1e-6,
    atol: float = 1e-9,
    t_eval: ArrayLike | None = None,
    max_step: float = np.inf,
) -> SimulationResult:
    """RK45 (Dormand–Prince) entirely in compiled code; returns a :class:`SimulationResult`.

    ``t_eval`` defaults to 101 equally spaced times. Energy-balance fields (``work_in``,
    ``dissipated``) are not integrated here and are NaN.
    """
    from ..reduction.reductors import AIMModel, TGMModel

    t0, t1, y0, t_eval = _check_settings(model, t_span, y0, "RK45", rtol, atol, t_eval)
    if isinstance(model, Model):
        base, mode, slow, fast, inv_tau, steady = model, 0, np.arange(model.n_q), np.zeros(0, np.int64), 0.0, True
    elif isinstance(model, TGMModel):
        base, mode = model.inner, 0
        slow, fast, inv_tau, steady = np.arange(base.n_q), np.zeros(0, np.int64), 0.0, True
    elif isinstance(model, AIMModel) and model.variant in ("steady", "euler"):
        base, mode, slow, fast = model.full, 1, model.slow, model.fast
        steady = model.variant == "steady" or not np.isfinite(model.tau)
        inv_tau = 0.0 if steady else 1.0 / model.tau
    else:
        raise SimulationError(f"model {model.describe()} has no compiled integration; use simulate()")
    if base.backend != "numba" or not kernels.HAVE_NUMBA:
        raise SimulationError("simulate_compiled needs the numba backend (Model(..., backend='numba'))")
    ns = model.n_state
    t_eval = np.linspace(t0, t1, 101) if t_eval is None else t_eval
    u = CompiledInput.from_law(inputs, model.n_joints)
    P = base._packed
    slow, fast = np.asarray(slow, np.int64), np.asarray(fast, np.int64)
    reduced = (mode, slow, fast, inv_tau, steady, float(getattr(model, "tol", 1e-12)), np.zeros(fast.size))
    work = (np.zeros(P.nq), np.zeros(P.nq), np.zeros(P.nq), np.zeros(model.n_joints), np.zeros(P.nq),
            *P.workspace(), kernels.aim_workspace(slow.size, fast.size))
    start = time.perf_counter()
    Y, k, t_end, nfev, status = _dopri(t0, t1, y0, t_eval, float(rtol), float(atol), float(max_step), _TABLEAU,
                                       model.n_joints, reduced, u.data, P.data, work)
    wall = time.perf_counter() - start
    messages = {0: "The solver successfully reached the end of the integration interval.",
                -1: f"step size collapsed at t = {t_end:.6g} s", -2: f"mass matrix not positive definite at t = {t_end:.6g} s",
                -4: f"AIM fixed point did not converge at t = {t_end:.6g} s",
                -3: f"state became non-finite at t = {t_end:.6g} s"}
    tt = t_eval[:k]
    Y = Y[:, :k]
    tau = np.array([u.torque(tt[i], Y[: model.n_joints, i], Y[ns // 2 : ns // 2 + model.n_joints, i])
                    for i in range(k)]).T.reshape(model.n_joints, k)
    nan = np.full(k, np.nan)
    return SimulationResult(
        t=tt, y=Y, tau=tau, model=model, success=status == 0, status=status, message=messages[status],
        nfev=int(nfev), njev=0, nlu=0, work_in=nan, dissipated=nan, wall_time=wall, method="RK45-compiled",
        attrs={"rtol": rtol, "atol": atol, "t_span": (t0, t1)},
    )
