"""ẏ of a model's state: the one compiled evaluation behind every model (full, TGM, AIM).

A model's state is y = (q_s, q̇_s) over a subset ``slow`` of the coordinates of a kernel model
(:class:`~flexarm.equations.kernel.KernelData`). The other coordinates (``fast``) are either absent
(full model, Galerkin truncation: the kernel is built with the kept modes only) or slaved to the slow
state on an approximate inertial manifold (AIM): with ṙ = r̈ = 0 (steady) the fast rows of the
equations of motion,

    F(r) = M_fs(q) s̈ + h_f(q, q̇) − f_f = 0,      s̈ = M_ss(q)⁻¹ (f_s − h_s(q, q̇)),   q = (s, r),

are solved for r by Newton's method with the exact Jacobian dF/dr (complex step through the
kernel, s̈'s dependence on r included), warm-started from the previous evaluation of the same run.
The implicit-Euler manifold adds (M_ff/τ² + D_ff/τ) r to F (r̈ ≈ r/τ², ṙ ≈ r/τ over one step τ).
The Jacobian is refreshed only when Newton's contraction degrades (factor > 0.01), so most
evaluations reuse it; the iteration stops when the estimated remaining error of s̈ is below ``tol``
relative to ‖s̈‖ (or the correction is at round-off of ‖r‖).

:class:`Form` is immutable model data, :class:`Scratch` the per-run workspace (warm start, the
Newton matrix, counters); nothing is allocated per evaluation.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from . import kernel as kn
from .kernel import KernelData, Work

__all__ = ["Form", "Scratch", "scratch", "dynamics", "state_jacobian", "STATUS"]

NONE, STEADY, EULER = 0, 1, 2

#: status codes of :func:`dynamics` (negative: failure).
STATUS = {-2: "the mass matrix is not positive definite", -4: "the AIM Newton iteration did not converge",
          -5: "the AIM Newton matrix is singular"}


class Form(NamedTuple):
    """What the compiled evaluation needs to know about a model."""

    kd: KernelData
    slow: NDArray  # (ns,) int64: kernel coordinates that make up the state
    fast: NDArray  # (nf,) int64: kernel coordinates slaved on the manifold (empty: none)
    manifold: int  # 0 none, 1 steady, 2 implicit Euler
    inv_tau: float  # 1/τ of the Euler manifold
    tol: float  # Newton tolerance: remaining error of s̈ relative to ‖s̈‖
    max_iter: int


class Scratch(NamedTuple):
    """Per-run workspace of :func:`dynamics` (and of :func:`state_jacobian`)."""

    kw: Work
    ckw: Work  # complex twin for complex-step derivatives
    q: NDArray
    qd: NDArray
    f: NDArray
    cq: NDArray
    cqd: NDArray
    cf: NDArray
    Mss: NDArray  # (ns, ns)
    sdd: NDArray  # (ns,) slow accelerations
    cMss: NDArray
    csdd: NDArray
    r: NDArray  # (nf,) manifold amplitudes: the warm start of the next evaluation
    F: NDArray  # (nf,)
    cF: NDArray
    J: NDArray  # (nf, nf) LU factors of dF/dr
    piv: NDArray  # (nf,) int64
    Sd: NDArray  # (ns, nf) ds̈/dr
    stats: NDArray  # [Jacobian valid, Newton steps, Jacobian refreshes, evaluations, contraction θ, since check]


def scratch(form: Form) -> Scratch:
    """A fresh workspace for ``form`` (a new run starts from r = 0 and no Jacobian)."""
    nq, ns, nf = form.kd.nq, form.slow.size, form.fast.size
    z, zc = (lambda *s: np.zeros(s)), (lambda *s: np.zeros(s, np.complex128))
    return Scratch(kw=kn.work(form.kd), ckw=kn.work(form.kd, np.complex128), q=z(nq), qd=z(nq), f=z(nq),
                   cq=zc(nq), cqd=zc(nq), cf=zc(nq), Mss=z(ns, ns), sdd=z(ns), cMss=zc(ns, ns), csdd=zc(ns),
                   r=z(nf), F=z(nf), cF=zc(nf), J=z(nf, nf), piv=np.zeros(nf, np.int64), Sd=z(ns, nf),
                   stats=np.array([0.0, 0.0, 0.0, 0.0, 1.0, 0.0]))


@njit(cache=True, _nrt=False, inline="always")
def _slow_and_fast(q, qd, f, form, w, Mss, sdd, F):
    """Kernel at (q, q̇): s̈ = M_ss⁻¹(f_s − h_s) into sdd and the manifold residual F; False if M_ss is not SPD."""
    slow, fast = form.slow, form.fast
    ns, nf = slow.size, fast.size
    kn.forces(q, qd, form.kd, w)
    M, h = w.M, w.h
    for i in range(ns):
        si = slow[i]
        sdd[i] = f[si] - h[si]
        for j in range(ns):
            Mss[i, j] = M[si, slow[j]]
    if not kn.chol_solve(Mss, sdd):
        return False
    for i in range(nf):
        fi = fast[i]
        s = h[fi] - f[fi]
        for j in range(ns):
            s += M[fi, slow[j]] * sdd[j]
        if form.manifold == EULER:
            it2 = form.inv_tau * form.inv_tau
            for j in range(nf):
                fj = fast[j]
                s += (M[fi, fj] * it2 + form.kd.D[fi, fj] * form.inv_tau) * q[fj]
        F[i] = s
    return True


@njit(cache=True, _nrt=False)
def _newton_matrix(form, ws):
    """dF/dr and ds̈/dr at the current (q, q̇) by complex steps; LU of dF/dr into ws.J. False if singular."""
    fast, slow = form.fast, form.slow
    nq, ns, nf = form.kd.nq, slow.size, fast.size
    h = 1e-30
    for i in range(nq):
        ws.cq[i] = ws.q[i]
        ws.cqd[i] = ws.qd[i]
        ws.cf[i] = ws.f[i]
    for j in range(nf):
        ws.cq[fast[j]] = ws.q[fast[j]] + 1j * h
        _slow_and_fast(ws.cq, ws.cqd, ws.cf, form, ws.ckw, ws.cMss, ws.csdd, ws.cF)
        ws.cq[fast[j]] = ws.q[fast[j]]
        for i in range(nf):
            ws.J[i, j] = ws.cF[i].imag / h
        for i in range(ns):
            ws.Sd[i, j] = ws.csdd[i].imag / h
    ws.stats[2] += 1.0
    return kn.lu_factor(ws.J, ws.piv)


#: a Newton iteration that needed no second step is verified by one every VERIFY_EVERY evaluations.
VERIFY_EVERY = 8


@njit(cache=True, _nrt=False)
def _manifold(form, ws):
    """Solve the manifold for r (warm start ws.r) and the slow accelerations (ws.sdd). Returns the status.

    Each Newton step also updates s̈ to first order (s̈ += ds̈/dr Δr), so the remaining error of s̈ is
    about θ‖ds̈/dr Δr‖ with θ the contraction of the iteration (measured whenever two steps are taken,
    kept in ws.stats[4]). The iteration stops when that estimate is below tol·‖s̈‖ — usually after one
    step from the warm start; a second step is forced every VERIFY_EVERY evaluations to re-measure θ,
    and the Jacobian is refreshed when θ exceeds 0.01.
    """
    fast = form.fast
    nf = fast.size
    ns = ws.sdd.size
    q, F, r, stats = ws.q, ws.F, ws.r, ws.stats
    verify = stats[5] >= VERIFY_EVERY or stats[4] > 0.01
    prev = 0.0
    for it in range(form.max_iter):
        for i in range(nf):
            q[fast[i]] = r[i]
        if not _slow_and_fast(q, ws.qd, ws.f, form, ws.kw, ws.Mss, ws.sdd, F):
            return -2
        if stats[0] == 0.0:
            if not _newton_matrix(form, ws):
                return -5
            stats[0] = 1.0
        stats[1] += 1.0
        kn.lu_solve(ws.J, ws.piv, F)  # F becomes −Δr
        dn = 0.0
        rn = 0.0
        for i in range(nf):
            r[i] -= F[i]
            dn += F[i] * F[i]
            rn += r[i] * r[i]
        dn = np.sqrt(dn)
        ds = 0.0
        sn = 0.0
        for i in range(ns):
            s = 0.0
            for j in range(nf):
                s += ws.Sd[i, j] * F[j]
            ws.sdd[i] -= s
            ds = max(ds, abs(s))
            sn = max(sn, abs(ws.sdd[i]))
        if it > 0:
            stats[4] = dn / prev if prev > 0.0 else 0.0
            if stats[4] > 0.01:
                stats[0] = 0.0  # slow contraction: a fresh Jacobian for the next step
        if ds == 0.0 or dn <= 1e-14 * np.sqrt(rn) or (stats[4] * ds <= form.tol * sn and (it > 0 or not verify)):
            for i in range(nf):
                q[fast[i]] = r[i]
            stats[5] = 0.0 if it > 0 else stats[5] + 1.0
            return 0
        prev = dn
    return -4


@njit(cache=True, _nrt=False)
def dynamics(y, tau, out, form, ws):
    """ẏ into ``out`` for the state y = (q_s, q̇_s) under joint torques τ; returns the status (0 ok)."""
    slow, fast = form.slow, form.fast
    ns = slow.size
    nj = form.kd.nj
    q, qd, f = ws.q, ws.qd, ws.f
    ws.stats[3] += 1.0
    for i in range(ns):
        q[slow[i]] = y[i]
        qd[slow[i]] = y[ns + i]
        out[i] = y[ns + i]
    for i in range(fast.size):
        qd[fast[i]] = 0.0
    for i in range(f.size):
        f[i] = 0.0
    for i in range(nj):
        f[i] = tau[i]
    if form.manifold == NONE:
        if not kn.accel(q, qd, f, form.kd, ws.kw, ws.sdd):
            return -2
    else:
        st = _manifold(form, ws)
        if st < 0:
            return st
    for i in range(ns):
        out[ns + i] = ws.sdd[i]
    return 0


@njit(cache=True, _nrt=False)
def state_jacobian(y, tau, Jy, Jtau, form, ws):
    """∂ẏ/∂y (at fixed τ) into Jy (2ns, 2ns) and ∂ẏ/∂τ into Jtau (2ns, nj), exact by complex steps.

    Models without a manifold only (slow = all kernel coordinates; a slaved model's Jacobian is taken
    by :class:`flexarm.equations.model.Evaluator` from the converged manifold).
    Returns the status (0 ok).
    """
    slow = form.slow
    ns = slow.size
    nj = form.kd.nj
    nq = form.kd.nq
    h = 1e-30
    Jy[:, :] = 0.0
    Jtau[:, :] = 0.0
    for i in range(ns):
        Jy[i, ns + i] = 1.0
    for i in range(nq):
        ws.cq[i] = 0.0
        ws.cqd[i] = 0.0
        ws.cf[i] = 0.0
    for i in range(ns):
        ws.cq[slow[i]] = y[i]
        ws.cqd[slow[i]] = y[ns + i]
    for i in range(nj):
        ws.cf[i] = tau[i]
    for col in range(2 * ns + nj):
        if col < ns:
            ws.cq[slow[col]] += 1j * h
        elif col < 2 * ns:
            ws.cqd[slow[col - ns]] += 1j * h
        else:
            ws.cf[col - 2 * ns] += 1j * h
        if not kn.accel(ws.cq, ws.cqd, ws.cf, form.kd, ws.ckw, ws.csdd):
            return -2
        for i in range(ns):
            d = ws.csdd[i].imag / h
            if col < 2 * ns:
                Jy[ns + i, col] = d
            else:
                Jtau[ns + i, col - 2 * ns] = d
        if col < ns:
            ws.cq[slow[col]] = y[col]
        elif col < 2 * ns:
            ws.cqd[slow[col - ns]] = y[col]
        else:
            ws.cf[col - 2 * ns] = tau[col - 2 * ns]
    return 0


@njit(cache=True)
def reconstruct(Y, T, form, ws, Q, QD):
    """Kernel coordinates (q, q̇) for states Y (nt, 2ns) under torques T (nt, nj) into Q, QD (nt, nq).

    Slaved coordinates are solved on the form's manifold (ṙ = 0). Returns the status (0 ok).
    """
    nt = Y.shape[0]
    out = np.empty(Y.shape[1])
    for k in range(nt):
        st = dynamics(Y[k], T[k], out, form, ws)
        if st < 0:
            return st
        for i in range(Q.shape[1]):
            Q[k, i] = ws.q[i]
            QD[k, i] = ws.qd[i]
    return 0
