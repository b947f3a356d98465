"""ẏ of a model's state: the one compiled evaluation behind every model (full, TGM, AIM).

A model's state is y = (q_s, q̇_s) over a subset ``slow`` of the coordinates of a kernel model
(:class:`~flexarm.equations.kernel.KernelData`). The other coordinates (``fast``) are either absent
(full model, Galerkin truncation: the kernel is built with the kept modes only) or slaved to the slow
state on an approximate inertial manifold (AIM): with ṙ = r̈ = 0 (steady) the fast rows of the
equations of motion,

    F(r) = M_fs(q) s̈ + h_f(q, q̇) − f_f = 0,      s̈ = M_ss(q)⁻¹ (f_s − h_s(q, q̇)),   q = (s, r),

are solved for r by Newton's method with the Jacobian dF/dr (central differences through the kernel,
s̈'s dependence on r included; F is nearly linear in r, so they are exact to ~1e-10, and the converged
r does not depend on them), warm-started from the previous evaluation of the same run.
The implicit-Euler manifold adds (M_ff/τ² + D_ff/τ) r to F (r̈ ≈ r/τ², ṙ ≈ r/τ over one step τ).
Inside an integration step every stage takes one (or two) Newton steps from the same base r
(:func:`_manifold`), so that ẏ is a smooth function of the stage state; after each accepted step
:func:`end_step` measures the error one Newton step leaves against the integrator's share, chooses the
iterations of the next step, refreshes the Jacobian when needed and sets the next base.
Elsewhere (a single evaluation from Python, a restart) the solve converges to round-off.

:class:`Form` is immutable model data, :class:`Scratch` the per-run workspace (warm start, the
Newton matrix, counters); nothing is allocated per evaluation.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ..compiled import by_ref, deref, field_ref, native
from . import kernel as kn
from .kernel import KernelData, Work

__all__ = ["Form", "Scratch", "scratch", "dynamics", "dynamics_ref", "state_jacobian", "state_jacobian_fd", "STATUS"]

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
    y3: NDArray  # (3, nq): q, q̇, f of the kernel (the last evaluation's coordinates, slaved ones included)
    cy3: NDArray  # (3, nq) complex
    Mss: NDArray  # (ns, ns)
    cMss: NDArray
    sv: NDArray  # (4, ns): slow accelerations s̈, s̈ as predicted by the last Newton step, two scratch rows
    csdd: NDArray  # (ns,) complex
    rv: NDArray  # (8, nf): manifold amplitudes r, residual F, two scratch rows, the base r of one-step solves,
    #              its rate ṙ and r̈ (the base at time t is rv[4] + δt rv[5] + ½δt² rv[6], δt = t − t_base), and
    #              the mean rate over the last step
    J: NDArray  # (nf, nf) LU factors of dF/dr
    piv: NDArray  # (nf,) int64
    Sd: NDArray  # (ns, nf) ds̈/dr
    stats: NDArray  # (19,) counters and the state of the stages' solves, by the STAT_* indices below
    kept: NDArray  # (5, nq): the manifold's check at a step's end (:func:`end_step`), kept for a new input there:
    #                the kernel's q, q̇ and f, then F (first nf entries) and s̈ (first ns)
    keptM: NDArray  # (ns + nf, ns): there, the Cholesky factor of M_ss (lower triangle), then M_fs


#: indices of Scratch.stats (STAT_PREDICT: 1 while :func:`reconstruct` solves a series of output rows;
#: STAT_ALLOWED: > 0 while a restart's solve may stop at that error of s̈, the integrator's share; STAT_KEPT: 1 once
#: Scratch.kept holds an evaluation; STAT_KERNEL counts the kernel evaluations of a slaved model's solves, its
#: Jacobians' included)
(STAT_JVALID, STAT_STEPS, STAT_JACOBIANS, STAT_EVALS, STAT_ONE, STAT_ITERS, STAT_DEV, STAT_DEVMAX, STAT_T,
 STAT_TBASE, STAT_DTOLD, STAT_WAIT, STAT_FRESH, STAT_BACKOFF, STAT_STALE, STAT_PREDICT, STAT_ALLOWED,
 STAT_KEPT, STAT_KERNEL) = range(19)


def scratch(form: Form) -> Scratch:
    """A fresh workspace for ``form`` (a new run starts from r = 0 and no Jacobian)."""
    nq, ns, nf = form.kd.nq, form.slow.size, form.fast.size
    z, zc = (lambda *s: np.zeros(s)), (lambda *s: np.zeros(s, np.complex128))
    stats = np.zeros(19)
    stats[STAT_BACKOFF] = stats[STAT_ITERS] = 1.0
    return Scratch(kw=kn.work(form.kd), ckw=kn.work(form.kd, np.complex128), y3=z(3, nq), cy3=zc(3, nq),
                   Mss=z(ns, ns), cMss=zc(ns, ns), sv=z(4, ns), csdd=zc(ns), rv=z(8, nf), J=z(nf, nf),
                   piv=np.zeros(nf, np.int64), Sd=z(ns, nf), stats=stats, kept=z(5, nq), keptM=z(ns + nf, ns))


@njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _slow_and_fast(model, sdd, F):
    """Kernel at the workspace's (q, q̇, f) (ws.y3): s̈ = M_ss⁻¹(f_s − h_s) into sdd and the manifold residual F;
    False if M_ss is not SPD. ``model`` = by_ref((form, ws))."""
    form, ws = deref(model)
    q, qd, f, w, Mss = ws.y3[0], ws.y3[1], ws.y3[2], ws.kw, ws.Mss
    slow, fast = form.slow, form.fast
    ns, nf = slow.size, fast.size
    native(kn.forces_ref, q, qd, field_ref(field_ref(model, 0), "kd"), field_ref(field_ref(model, 1), "kw"))
    M = w.M
    h = w.vq[kn.VH]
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
                s += (M[fi, fj] * it2 + form.kd.KD[1, fi, fj] * form.inv_tau) * q[fj]
        F[i] = s
    return True


@njit(cache=True, _nrt=False, inline="always")
def _newton_matrix(form, ws, model):
    """dF/dr and ds̈/dr at the current (q, q̇) by central differences of the kernel (step 1e-6·(1 + |r|): F is
    nearly linear in r, so they are exact to ~1e-10); LU of dF/dr into ws.J. False if singular."""
    fast = form.fast
    ns, nf = form.slow.size, fast.size
    q = ws.y3[0]
    Fp, Fm, sp, sm = ws.rv[2], ws.rv[3], ws.sv[2], ws.sv[3]
    for j in range(nf):
        rj = q[fast[j]]
        h = 1e-6 * (1.0 + abs(rj))
        q[fast[j]] = rj + h
        native(_slow_and_fast, model, sp, Fp)
        q[fast[j]] = rj - h
        native(_slow_and_fast, model, sm, Fm)
        q[fast[j]] = rj
        for i in range(nf):
            ws.J[i, j] = (Fp[i] - Fm[i]) / (2.0 * h)
        for i in range(ns):
            ws.Sd[i, j] = (sp[i] - sm[i]) / (2.0 * h)
    ws.stats[STAT_JACOBIANS] += 1.0
    ws.stats[STAT_KERNEL] += 2.0 * nf
    ws.stats[STAT_FRESH] = 1.0
    return kn.lu_factor(ws.J, ws.piv)


#: the Jacobian is refreshed when Newton's contraction θ exceeds this.
REFRESH = 1e-2


@njit(cache=True, _nrt=False, inline="always")
def _newton_step(form, ws, model):
    """One Newton step at the kernel's current (q, q̇, f), with the Jacobian as it is: r −= J⁻¹F and s̈ −= ds̈/dr
    J⁻¹F (the prediction kept in ws.sv[1]); returns ‖Δr‖ (NaN if the Jacobian is singular)."""
    fast = form.fast
    nf = fast.size
    ns = ws.sv.shape[1]
    stats = ws.stats
    r, F = ws.rv[0], ws.rv[1]
    sdd, pred = ws.sv[0], ws.sv[1]
    if stats[STAT_JVALID] == 0.0:
        if not _newton_matrix(form, ws, model):
            return np.nan
        stats[STAT_JVALID] = 1.0
    stats[STAT_STEPS] += 1.0
    kn.lu_solve(ws.J, ws.piv, F)  # F becomes −Δr
    dn = 0.0
    for i in range(nf):
        r[i] -= F[i]
        dn += F[i] * F[i]
        ws.y3[0, fast[i]] = r[i]
    for i in range(ns):
        acc = 0.0
        for j in range(nf):
            acc += ws.Sd[i, j] * F[j]
        sdd[i] -= acc
        pred[i] = sdd[i]
    return np.sqrt(dn)


@njit(cache=True, _nrt=False, inline="always")
def _prediction_error(ws):
    """|s̈ − prediction|: the kernel's s̈ at the r of the last Newton step (just evaluated, ws.sv[0]) against that
    step's linear prediction (ws.sv[1]) — the error a stage with one Newton step would have left."""
    dev = 0.0
    for i in range(ws.sv.shape[1]):
        dev = max(dev, abs(ws.sv[0, i] - ws.sv[1, i]))
    return dev


@njit(cache=True, _nrt=False, inline="always")
def _keep(form, ws):
    """Keep the evaluation just made (:func:`end_step`'s check at a step's end): the kernel's (q, q̇, f), F, s̈, the
    factor of M_ss and M_fs, from which a new input at the same state needs no kernel evaluation (:func:`_kept`)."""
    slow, fast = form.slow, form.fast
    ns, nf = slow.size, fast.size
    kept, km = ws.kept, ws.keptM
    for r in range(3):
        for i in range(kept.shape[1]):
            kept[r, i] = ws.y3[r, i]
    for i in range(nf):
        kept[3, i] = ws.rv[1, i]
        for j in range(ns):
            km[ns + i, j] = ws.kw.M[fast[i], slow[j]]
    for i in range(ns):
        kept[4, i] = ws.sv[0, i]
        for j in range(i + 1):
            km[i, j] = ws.Mss[i, j]
    ws.stats[STAT_KEPT] = 1.0


@njit(cache=True, _nrt=False, inline="always")
def _kept(form, ws):
    """At the state of the kept evaluation (its q and q̇ exactly) under another input f: r, F and s̈ there without a
    kernel evaluation, as F and s̈ are affine in f at a fixed state (s̈ = M_ss⁻¹(f_s − h_s), F = h_f − f_f + M_fs s̈).
    Returns False (and changes nothing) at another state."""
    slow, fast = form.slow, form.fast
    ns, nf = slow.size, fast.size
    kept, km, y3 = ws.kept, ws.keptM, ws.y3
    if ws.stats[STAT_KEPT] == 0.0:
        return False
    for i in range(ns):
        if y3[0, slow[i]] != kept[0, slow[i]] or y3[1, slow[i]] != kept[1, slow[i]]:
            return False
    x = ws.sv[2]
    for i in range(ns):
        x[i] = y3[2, slow[i]] - kept[2, slow[i]]
    kn.chol_subst(km, x)  # x = M_ss⁻¹ Δf_s by the kept factor
    for i in range(ns):
        ws.sv[0, i] = kept[4, i] + x[i]
    for i in range(nf):
        fi = fast[i]
        acc = kept[3, i] - (y3[2, fi] - kept[2, fi])
        for j in range(ns):
            acc += km[ns + i, j] * x[j]
        ws.rv[1, i] = acc
        ws.rv[0, i] = kept[0, fi]
        y3[0, fi] = kept[0, fi]
    return True


@njit(cache=True, _nrt=False, inline="always")
def _manifold(form, ws, model):
    """Solve the manifold for r and the slow accelerations (ws.sv[0]). Returns the status.

    Two modes (``ws.stats[STAT_ONE]``):

    - converge (0, the default): Newton's method from the last r until the correction is at round-off, or, at
      a restart (``ws.stats[STAT_ALLOWED]`` > 0, the integrator's share of the error of s̈), until the error a
      Newton step leaves (the kernel's s̈ against the step's linear prediction) is within that share, after
      which one more step is taken; there, at the state of the last step's check, the first step starts from
      that evaluation under the new input (:func:`_kept`); the result is also the base of the stages' solves
      (ws.rv[4]);
    - stage (1, inside an integration step): ``ws.stats[STAT_ITERS]`` (1 or 2) Newton steps from the base r
      carried to the evaluation's time (by the rate and curvature of r over the last steps), with the Jacobian
      as it is. Every stage of a step starts from the same base and takes the same path, so ẏ is a smooth
      function of the stage state: its small error cannot look like noise to the step-size control. After
      each accepted step the integrator sets the next base and chooses the iterations of the next step
      (:func:`end_step`).
    """
    fast = form.fast
    nf = fast.size
    ns = ws.sv.shape[1]
    q, stats = ws.y3[0], ws.stats
    r = ws.rv[0]
    sdd = ws.sv[0]
    stage = stats[STAT_ONE] != 0.0
    if stage:
        dt = stats[STAT_T] - stats[STAT_TBASE]
        for i in range(nf):
            r[i] = ws.rv[4, i] + dt * (ws.rv[5, i] + 0.5 * dt * ws.rv[6, i])
    iters = int(stats[STAT_ITERS]) if stage else form.max_iter
    allowed = 0.0 if stage else stats[STAT_ALLOWED]
    # a restart where the last step's check was made (a new input at a step's end): its first Newton step from that
    # evaluation, under the new input, with no kernel evaluation
    kept = allowed > 0.0 and _kept(form, ws)
    prev = 0.0
    for it in range(iters):
        if it > 0 or not kept:
            for i in range(nf):
                q[fast[i]] = r[i]
            stats[STAT_KERNEL] += 1.0
            if not native(_slow_and_fast, model, sdd, ws.rv[1]):
                return -2
        within = False
        if it == 1 and stage:  # what one Newton step would have left: the next step's choice of iterations
            stats[STAT_DEVMAX] = max(stats[STAT_DEVMAX], _prediction_error(ws))
        elif it > 0 and allowed > 0.0:  # a restart: the last step's error within the share, this step the last
            within = _prediction_error(ws) <= allowed
        dn = _newton_step(form, ws, model)
        if not np.isfinite(dn):
            return -5
        if it > 0 and prev > 0.0 and dn / prev > REFRESH:
            stats[STAT_STALE] = 1.0  # slow contraction: a fresh Jacobian (at the end of the step: ẏ stays smooth)
        if stage:
            prev = dn
            continue
        rn = 0.0
        for i in range(nf):
            rn += r[i] * r[i]
        # converged: the correction is at round-off, or has stopped shrinking (the floor of round-off); on a
        # series of output rows also when the next correction would be at round-off (θ/(1 − θ)·|Δr|, the
        # contraction θ = |Δr|/|Δr_prev|)
        tol = 1e-13 * np.sqrt(rn)
        if within or dn <= tol or (it > 1 and dn >= prev) or (
                stats[STAT_PREDICT] != 0.0 and it > 0 and dn < prev and dn * dn <= tol * (prev - dn)):
            for i in range(nf):
                ws.rv[4, i] = r[i]
                ws.rv[5, i] = 0.0
                ws.rv[6, i] = 0.0
                ws.rv[7, i] = 0.0
            stats[STAT_TBASE] = stats[STAT_T]
            stats[STAT_DTOLD] = 0.0
            if stats[STAT_STALE] != 0.0:
                stats[STAT_JVALID] = 0.0
                stats[STAT_STALE] = 0.0
            return 0
        prev = dn
    if stage:
        return 0
    return -4


@njit(cache=True, _nrt=False, inline="always")
def _new_base(form, ws):
    """ws.rv[0] (at the last evaluation's time) becomes the base; its rate and curvature from the mean rates of
    this step and the last one."""
    nf = form.fast.size
    stats = ws.stats
    dt = stats[STAT_T] - stats[STAT_TBASE]
    dto = stats[STAT_DTOLD]
    for i in range(nf):
        ri = ws.rv[0, i]
        v = (ri - ws.rv[4, i]) / dt if dt > 0.0 else 0.0  # the mean rate over the step: ṙ at its middle
        acc = (v - ws.rv[7, i]) / (0.5 * (dt + dto)) if (dto > 0.0 and dt > 0.0) else 0.0
        ws.rv[6, i] = acc
        ws.rv[5, i] = v + 0.5 * dt * acc
        ws.rv[7, i] = v
        ws.rv[4, i] = ri
    stats[STAT_TBASE] = stats[STAT_T]
    stats[STAT_DTOLD] = dt


@njit(cache=True, _nrt=False)
def end_step(model, allowed, keep):
    """After an accepted integration step, at the state of its last evaluation (a stage solve at the new state):
    set the base of the next step and choose its Newton iterations per stage; with ``keep`` (the step ends where
    the input may jump: a breakpoint, the end of the call) the check's evaluation is kept for that new input.

    One iteration when its error (the prediction error, below) stays under ``allowed`` (|δs̈|, the integrator's
    share), else two. With one iteration the error is measured here, by one kernel evaluation at the updated
    r, which also gives r and s̈ to second order (returns 1: ws.sv[0] holds the refined s̈); with two it was
    measured at every stage. An error over the tolerance asks for a fresh Jacobian, held back (doubling)
    while fresh ones do not bring it under. Returns the status (< 0), 0, or 1 when s̈ was refined. ``model`` is
    by_ref((form, ws)).
    """
    form, ws = deref(model)
    fast = form.fast
    nf = fast.size
    stats = ws.stats
    refined = 0
    if stats[STAT_ITERS] == 1.0:
        stats[STAT_EVALS] += 1.0
        stats[STAT_KERNEL] += 1.0
        if not native(_slow_and_fast, model, ws.sv[0], ws.rv[1]):
            return -2
        if keep:
            _keep(form, ws)
        dev = _prediction_error(ws)
        if not np.isfinite(_newton_step(form, ws, model)):
            return -5
        refined = 1
    else:
        dev = stats[STAT_DEVMAX]
    stats[STAT_DEVMAX] = 0.0
    stats[STAT_DEV] = dev
    over = dev > allowed
    if stats[STAT_FRESH] != 0.0:  # the first step after a refresh: did the fresh Jacobian bring it under?
        stats[STAT_FRESH] = 0.0
        stats[STAT_BACKOFF] = min(256.0, 2.0 * stats[STAT_BACKOFF]) if over else 1.0
        stats[STAT_WAIT] = stats[STAT_BACKOFF]
    elif over:
        stats[STAT_WAIT] -= 1.0
        if stats[STAT_WAIT] <= 0.0:
            stats[STAT_STALE] = 1.0
    stats[STAT_ITERS] = 2.0 if over else 1.0
    if stats[STAT_STALE] != 0.0:
        stats[STAT_JVALID] = 0.0  # computed at the next stage, the start of the next step
        stats[STAT_STALE] = 0.0
    _new_base(form, ws)
    for i in range(nf):
        ws.y3[0, fast[i]] = ws.rv[0, i]
    return refined


@njit(cache=True, _nrt=False)
def dynamics(y, tau, out, form, ws):
    """ẏ into ``out`` for the state y = (q_s, q̇_s) under joint torques τ; returns the status (0 ok)."""
    return native(dynamics_ref, y, tau, out, by_ref((form, ws)))


@njit(cache=True, _nrt=False)
def dynamics_ref(y, tau, out, model):
    """:func:`dynamics` with ``model`` = :func:`~flexarm.compiled.by_ref` of (form, ws): what the integration loops
    call (the pair is about 420 words, copied at each call when passed by value)."""
    form, ws = deref(model)
    slow, fast = form.slow, form.fast
    ns = slow.size
    nj = form.kd.nj
    q, qd, f = ws.y3[0], ws.y3[1], ws.y3[2]
    sdd = ws.sv[0]
    ws.stats[STAT_EVALS] += 1.0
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
        if not kn.accel_ref(q, qd, f, field_ref(field_ref(model, 0), "kd"), field_ref(field_ref(model, 1), "kw"), sdd):
            return -2
    else:
        st = _manifold(form, ws, model)
        if st < 0:
            return st
    for i in range(ns):
        out[ns + i] = sdd[i]
    return 0


@njit(cache=True, _nrt=False, inline="always")
def _jacobian_start(y, tau, Jy, Jtau, slow, nj, q, qd, f):
    """The Jacobians' common start: Jy = [0 I; 0 0], Jtau = 0, and the kernel's (q, q̇, f) from (y, τ)
    (real or complex arrays; the fast coordinates zero)."""
    ns = slow.size
    Jy[:, :] = 0.0
    Jtau[:, :] = 0.0
    for i in range(ns):
        Jy[i, ns + i] = 1.0
    for i in range(q.size):
        q[i] = 0.0
        qd[i] = 0.0
        f[i] = 0.0
    for i in range(ns):
        q[slow[i]] = y[i]
        qd[slow[i]] = y[ns + i]
    for i in range(nj):
        f[i] = tau[i]


@njit(cache=True, _nrt=False)
def state_jacobian(y, tau, Jy, Jtau, form, ws):
    """∂ẏ/∂y (at fixed τ) into Jy (2ns, 2ns) and ∂ẏ/∂τ into Jtau (2ns, nj), exact: Jy by complex steps (one
    complex evaluation per column of q and q̇), Jtau = [0; M⁻¹S] by substitution with M's factor.

    Models without a manifold only (slow = all kernel coordinates; a slaved model's Jacobian is taken
    by :class:`flexarm.equations.model.Evaluator` from the converged manifold).
    Returns the status (0 ok).
    """
    slow = form.slow
    ns = slow.size
    nj = form.kd.nj
    h = 1e-30
    cq, cqd, cf = ws.cy3[0], ws.cy3[1], ws.cy3[2]
    _jacobian_start(y, tau, Jy, Jtau, slow, nj, cq, cqd, cf)
    for col in range(2 * ns):
        if col < ns:
            cq[slow[col]] += 1j * h
        else:
            cqd[slow[col - ns]] += 1j * h
        if not kn.accel_c(cq, cqd, cf, form.kd, ws.ckw, ws.csdd):
            return -2
        for i in range(ns):
            Jy[ns + i, col] = ws.csdd[i].imag / h
        if col < ns:
            cq[slow[col]] = y[col]
        else:
            cqd[slow[col - ns]] = y[col]
    # ∂q̈/∂τ = M⁻¹ S: the torques enter linearly, the joints' rows of the generalized forces. M depends on q alone,
    # so the factor the last (a rate's) column left in ckw.M is that of the real M at y: its columns by substitution,
    # without a kernel evaluation each (the complex step gave the same to round-off)
    x = ws.csdd
    for j in range(nj):
        for i in range(x.size):
            x[i] = 0.0
        x[j] = 1.0
        kn.chol_subst(ws.ckw.M, x)
        for i in range(ns):
            Jtau[ns + i, j] = x[i].real
    return 0


#: the step of :func:`state_jacobian_fd`: about √ε times max(|x|, floor),
#: the floor 1 for joint angles, rates and torques and FD_MODAL for modal coordinates (kg½ m: 1e-3 bends the
#: seed arm's link by about 5 mm, and the stiffening terms make a high mode's row curve on that scale)
FD_STEP = 1.5e-8
FD_MODAL = 1e-3


@njit(cache=True, _nrt=False)
def state_jacobian_fd(y, tau, Jy, Jtau, form, ws):
    """:func:`state_jacobian` by forward differences, in real arithmetic: one real evaluation per column
    instead of a complex one, to about 1e-6 of each row's scale (``tests/test_compiled.py``).

    For the W-method ROS34PW2, whose order holds for any approximation of the Jacobian (RODAS4 takes the exact
    one). Models without a manifold only. Returns the status (0 ok).
    """
    slow = form.slow
    ns = slow.size
    nj = form.kd.nj
    q, qd, f = ws.y3[0], ws.y3[1], ws.y3[2]
    base, out = ws.sv[2], ws.sv[3]
    _jacobian_start(y, tau, Jy, Jtau, slow, nj, q, qd, f)
    for col in range(-1, 2 * ns + nj):  # -1: the unperturbed state
        x0 = 0.0
        d = 1.0
        if col >= 0:
            x0 = y[col] if col < 2 * ns else tau[col - 2 * ns]
            floor = FD_MODAL if col < ns and slow[col] >= nj else 1.0
            d = (x0 + FD_STEP * max(abs(x0), floor)) - x0  # the step as the perturbed value holds it
            if col < ns:
                q[slow[col]] = x0 + d
            elif col < 2 * ns:
                qd[slow[col - ns]] = x0 + d
            else:
                f[col - 2 * ns] = x0 + d
        if not kn.accel(q, qd, f, form.kd, ws.kw, base if col < 0 else out):
            return -2
        if col < 0:
            continue
        for i in range(ns):
            v = (out[i] - base[i]) / d
            if col < 2 * ns:
                Jy[ns + i, col] = v
            else:
                Jtau[ns + i, col - 2 * ns] = v
        if col < ns:
            q[slow[col]] = x0
        elif col < 2 * ns:
            qd[slow[col - ns]] = x0
        else:
            f[col - 2 * ns] = x0
    return 0


@njit(cache=True)
def reconstruct(Y, T, form, ws, Q, QD):
    """Kernel coordinates (q, q̇) for states Y (nt, 2ns) under torques T (nt, nj) into Q, QD (nt, nq).

    Slaved coordinates are solved on the form's manifold (ṙ = 0). From the fourth row on (a series of output
    rows) each row's Newton iteration starts from the last three rows' extrapolation and stops when the next
    correction would be at round-off; a single state, or the first rows, iterate to round-off.
    Returns the status (0 ok).
    """
    nt = Y.shape[0]
    out = np.empty(Y.shape[1])
    fast = form.fast
    slaved = form.manifold != NONE
    model = by_ref((form, ws))
    for k in range(nt):
        if slaved and k >= 3:
            if k == 3:
                ws.stats[STAT_PREDICT] = 1.0
            for i in range(fast.size):
                j = fast[i]
                ws.rv[0, i] = 3.0 * (Q[k - 1, j] - Q[k - 2, j]) + Q[k - 3, j]
        st = native(dynamics_ref, Y[k], T[k], out, model)
        if st < 0:
            ws.stats[STAT_PREDICT] = 0.0
            return st
        for i in range(Q.shape[1]):
            Q[k, i] = ws.y3[0, i]
            QD[k, i] = ws.y3[1, i]
    ws.stats[STAT_PREDICT] = 0.0
    return 0
