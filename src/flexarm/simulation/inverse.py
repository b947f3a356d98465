"""Inverse dynamics along prescribed joint motion.

With θ(t) given, the elastic rows of M q̈ + h = B τ are integrated for the modal coordinates,

    M_ee ë = −M_eθ θ̈ − h_e(θ, e, θ̇, ė),

and the joint rows give the torques that produce the motion,

    τ = M_θθ θ̈ + M_θe ë + h_θ.

The same :meth:`Model.forces` assembly serves this, the forward simulation and the reductions.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..equations.model import Model
from .simulate import (
    SMALL_DEFLECTION_LIMIT,
    SimulationError,
    SimulationResult,
    _check_settings,
    _integrate,
    _result,
)

__all__ = ["inverse_dynamics", "joint_torques"]


def _split(model: Model, motion, t: float, z: NDArray):
    nj, nq = model.n_joints, model.n_q
    ne = nq - nj
    q = np.empty(nq)
    qd = np.empty(nq)
    q[:nj] = motion.theta(t)
    qd[:nj] = motion.omega(t)
    q[nj:] = z[:ne]
    qd[nj:] = z[ne : 2 * ne]
    return q, qd, np.asarray(motion.alpha(t), dtype=float)


def _elastic_accel(model: Model, q: NDArray, qd: NDArray, thdd: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    nj = model.n_joints
    M, h = model.forces(q, qd)
    if M.shape[0] == nj:
        return np.zeros(0), M, h
    edd = np.linalg.solve(M[nj:, nj:], -M[nj:, :nj] @ thdd - h[nj:])
    return edd, M, h


def joint_torques(model: Model, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> NDArray:
    """τ = (M q̈ + h)_θ: the joint rows of the equations of motion (N m)."""
    M, h = model.forces(q, qd)
    return (M @ np.asarray(qdd, dtype=float) + h)[: model.n_joints]


def inverse_dynamics(
    model: Model,
    t_span: tuple[float, float],
    motion,
    y0: ArrayLike | None = None,
    method: str = "Radau",
    rtol: float = 1e-6,
    atol: float = 1e-9,
    t_eval: ArrayLike | None = None,
    max_step: float = np.inf,
    progress: bool = False,
    deflection_limit: float = SMALL_DEFLECTION_LIMIT,
) -> SimulationResult:
    """Deflections and joint torques along prescribed joint motion.

    Parameters
    ----------
    motion : a :class:`~flexarm.simulation.inputs.PrescribedMotion` (``theta``, ``omega``, ``alpha``
        functions of t).
    y0 : initial state (q, q̇) of the model; its joint part is ignored (taken from the motion),
        its modal part is the initial deflection and rate (default: undeformed, at rest).

    Returns
    -------
    SimulationResult with ``tau`` the joint torques that produce the motion, and ``y`` the full state.
    """
    if getattr(motion, "n", None) != model.n_joints:
        raise SimulationError(
            f"prescribed motion has {getattr(motion, 'n', '?')} joints; the arm has {model.n_joints}"
        )
    t0, t1, y0, t_eval = _check_settings(model, t_span, y0, method, rtol, atol, t_eval)
    nj, nq = model.n_joints, model.n_q
    ne = nq - nj
    z0 = np.concatenate([y0[nj:nq], y0[nq + nj :], [0.0, 0.0]])

    def fun(t: float, z: NDArray) -> NDArray:
        q, qd, thdd = _split(model, motion, t, z)
        try:
            edd, M, h = _elastic_accel(model, q, qd, thdd)
        except np.linalg.LinAlgError:
            return np.full(z.size, np.nan)
        tau = M[:nj, :nj] @ thdd + M[:nj, nj:] @ edd + h[:nj]
        return np.concatenate([z[ne : 2 * ne], edd, [float(tau @ qd[:nj]), float(qd @ model.D @ qd)]])

    def states(z: NDArray, t: float) -> NDArray:
        q, qd, _ = _split(model, motion, t, z)
        return np.concatenate([q, qd])

    def torques(t: float, y: NDArray, z: NDArray) -> NDArray:
        q, qd = y[:nq], y[nq:]
        thdd = np.asarray(motion.alpha(t), dtype=float)
        edd, M, h = _elastic_accel(model, q, qd, thdd)
        return M[:nj, :nj] @ thdd + M[:nj, nj:] @ edd + h[:nj]

    def ratio(z: NDArray) -> float:
        y = np.zeros(model.n_state)
        y[nj:nq] = z[:ne]
        return model.tip_deflection_ratio(y)

    sol, success, message, wall = _integrate(
        model, fun, z0, (t0, t1), method, t_eval, rtol, atol, max_step, progress, ratio
    )
    return _result(
        model, sol, success, message, wall, method, 2 * ne, torques, lambda t, z: states(z, t),
        {"rtol": rtol, "atol": atol, "t_span": (t0, t1), "inverse": True}, deflection_limit,
    )
