"""Compiled integrators: explicit Dormand–Prince 5(4) and 8(5,3), the L-stable Rosenbrock RODAS4 and ROS34PW2,
and ``auto``.

One compiled loop, :func:`advance`, integrates z = (y, W_in, W_diss) — the model state and the two
energy-balance integrals — with one evaluation of the model per stage (:func:`system_rhs`: the torque
law, :func:`flexarm.equations.dynamics.dynamics`, the power terms). No Python runs per step.

- ``RK45-compiled`` / ``DOP853-compiled``: scipy's RK45 and DOP853 tableaus, error norms, step control
  and dense output, so results match ``solve_ivp`` at the same tolerance.
- ``Rodas4``: the 6-stage, order-4(3), stiffly accurate and L-stable Rosenbrock method of Hairer &
  Wanner (Solving ODEs II, §IV.7; coefficients in the transformed form with the stage matrix
  (1/(hγ) − J)). It needs the exact Jacobian each step and no Newton iteration. Output between steps
  is the cubic Hermite interpolant of the step's end values and slopes.
- ``ROS34PW2``: the 4-stage, order-3(2), L-stable and stiffly accurate Rosenbrock–W method of Rang &
  Angermann (2005). Its order holds for any Jacobian, so one Jacobian, taken by forward differences,
  serves up to :data:`JACOBIAN_AGE` steps (a rejected step with an older one takes a new one): cheaper
  than RODAS4 where the Jacobian is costly (many modes), with more, smaller steps.
- Both solve their stages with q eliminated (the rows q̇ = v) and the energy integrals after the rest:
  :func:`_stage_solve`.
- ``auto`` (models with an exact Jacobian): starts with the explicit pair and switches to Rodas4 (or
  ROS34PW2, :func:`flexarm.simulation.simulate.stiff_method`) and
  back by expected cost, the way LSODA does. The explicit pair detects stiffness from its own stages
  (Hairer's test: h·ρ ≈ h‖f(ỹ₁) − f(y₁)‖/‖ỹ₁ − y₁‖ over the two stages at t + h beyond the stability
  boundary for :data:`STIFF_STEPS` steps in a row), then Rodas4 runs; every :data:`CHECK_EVERY` of its
  steps it estimates the spectral radius ρ of its Jacobian (power iteration) and goes back to the
  explicit pair when that pair's stable step (boundary/ρ) would cost less per unit time than the
  Rosenbrock step it takes, measured in evaluations (:attr:`Method.ratio`). A trial of Rodas4 that
  does not pay doubles the stiff steps needed before the next one.

Steps land on the input's breakpoints (a torque step, a table knot): the step is cut there and the
slope re-evaluated just after it, so the error control never has to hunt for a discontinuity. One
step-size controller serves every method (:func:`_factor`). After each accepted step the state is
tested by :func:`flexarm.equations.kernel.divergence_margin` on the kernel's own coordinates.

A law with a feedback (:mod:`flexarm.inputs.feedback`) closes the loop inside it: a continuous controller's
states follow the model's in z (z = (y, x_c, W_in, W_diss)) and its output is part of every evaluation's
torque; a sampled controller updates its state and held output at its sample instants, which are breakpoints.

Each call advances until ``t1``, a failure, or ``max_steps`` accepted steps (then Python may report
progress, handle Ctrl-C and call again with the carried state). :class:`CompiledRun` builds the named
tuples of a run and calls the loop.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, typeof, types
from numba.core import cgutils
from numba.extending import intrinsic
from numba.typed import List
from numpy.typing import NDArray

from ..compiled import by_ref, deref, item_ref, native
from ..equations import dynamics as dy
from ..equations import kernel as kn
from ..equations.model import entry_point
from ..inputs import laws as lw
from ..inputs.feedback import FeedbackData, no_feedback
from ..schema import COMPILED_METHODS

__all__ = ["Method", "Tolerances", "Buffers", "Carry", "CompiledRun", "method_data", "system_rhs", "advance",
           "STATUS", "METHODS", "STATS"]

METHODS = COMPILED_METHODS

#: status codes of the compiled loop (0: reached t1, 1: paused after max_steps or a full output buffer).
STATUS = {**dy.STATUS, -1: "the step size became too small", -3: "the state became non-finite",
          -6: "the torque law returned a non-finite value", -7: "the Rosenbrock stage matrix is singular",
          2: "the state left the range the model describes (kernel.divergence_margin)"}


def status_text(status: int) -> str:
    """What a status of the loop means (:data:`STATUS`)."""
    return STATUS.get(int(status), f"status {int(status)}")

#: the fields of :attr:`Carry.s`, in order (read them by name with :meth:`CompiledRun.stats`).
STATS = ("t", "h", "nfev", "njev", "nlu", "steps", "k_out", "mode", "stiff_count", "nonstiff_count",
         "rodas_steps", "failed_trials", "switches", "rodas_steps_total", "margin", "restart", "samples", "jacobian_age",
         "margin_min")
(S_T, S_H, S_NFEV, S_NJEV, S_NLU, S_STEPS, S_KOUT, S_MODE, S_STIFF, S_NONSTIFF, S_RSTEPS, S_FAILED, S_SWITCHES,
 S_RTOTAL, S_MARGIN, S_RESTART, S_SAMPLES, S_JAGE, S_MARGIN_MIN) = range(len(STATS))

EXPLICIT, ROSENBROCK = 0, 1
#: the compiled Rosenbrock methods.
ROSENBROCK_METHODS = ("Rodas4", "ROS34PW2")
#: consecutive explicit steps beyond the stability boundary that call the problem stiff (Hairer: 15).
STIFF_STEPS = 15
#: Rodas4 steps between two checks of whether the explicit pair would be cheaper.
CHECK_EVERY = 10
#: a slaved model's stage solves keep the error of s̈ below this fraction of what the step-size control resolves in
#: the rates over a step, (atol + rtol·max|q̇|)/h: one Newton step per stage while that holds, else two. At 1 the
#: manifold's error is the integrator's own share: on the free-jointed seed arm (20 s, rtol 1e-8) AIM(1 of 3) then
#: takes 1.0 Newton steps per evaluation (1.9 at 1e-3) and 5 % more evaluations, and its tip moves by 6.5e-6 of
#: its range, against an integration error of 5e-5 of range (docs/performance.md).
NEWTON_FRACTION = 1.0


class Method(NamedTuple):
    """An integration method as arrays: the explicit pair (DP5 or DOP853), RODAS4, and the switching rule."""

    explicit: int  # 0 Dormand–Prince 5(4), 1 DOP853
    start: int  # EXPLICIT or ROSENBROCK
    auto: bool  # switch between the two by cost
    ratio: float  # cost of one Rosenbrock step over one explicit step, in evaluations
    order: int  # order of the explicit error estimator
    stages: int
    boundary: float  # |hλ| of the explicit pair's stability boundary used by the stiffness test
    A: NDArray
    B: NDArray
    C: NDArray
    E: NDArray  # DP5: E; DOP853: E5
    E3: NDArray
    P: NDArray  # DP5 dense output
    D: NDArray  # DOP853 dense output
    RA: NDArray  # the Rosenbrock method (transformed form): RODAS4 or ROS34PW2
    RC: NDArray
    RM: NDArray
    Ralpha: NDArray
    Rgamma: NDArray
    RE: NDArray  # error weights of the stages
    rstages: int
    rorder: int  # order of its error estimator
    reuse: int  # Rosenbrock steps a Jacobian serves (0: a new one every step, as RODAS4 needs)


class Tolerances(NamedTuple):
    """Error tolerances and step limits of a run."""

    rtol: float
    atol: float
    max_step: float
    store_steps: bool  # output at every accepted step (else at Buffers.t_eval)


class Buffers(NamedTuple):
    """Every array a run writes, allocated once."""

    t_eval: NDArray  # (ne,) output times (empty with store_steps)
    breaks: NDArray  # (nb,) the input's breakpoints
    Y: NDArray  # (cap, n) outputs, one row per output time
    TT: NDArray  # (cap,) output times
    Tau: NDArray  # (nj, cap) torques at the output times
    K: NDArray  # (16, n) stages
    tmp: NDArray  # (10, n)
    Jz: NDArray  # (n, n) Rosenbrock: ∂ż/∂z
    G: NDArray  # (n − 2 − ns, n − 2 − ns) its stage matrix with q eliminated, factored
    piv: NDArray  # int64, G's pivots
    Jy: NDArray  # (ns, ns) ∂ẏ/∂y
    Jtau: NDArray  # (ns, nj) ∂ẏ/∂τ
    rate: NDArray  # (nj,) ∂τ/∂t
    tau: NDArray  # (nj,) torques of the current evaluation
    hold: NDArray  # (nj,) the held input a law with ``held`` adds (set between calls, or by a sampled controller)
    stack: NDArray  # the torque law's stack
    fm: NDArray  # (nm,) the feedback's measurement m
    fr: NDArray  # (nr,) its reference r
    frd: NDArray  # (nr,) r'
    fx: NDArray  # (nx,) a sampled controller's state
    fx2: NDArray  # (nx,) scratch
    sat: NDArray  # (nj,) 1 where the torque is inside its limits, 0 where clipped
    Tz: NDArray  # (nj, n − 2) ∂τ/∂z
    fb: FeedbackData  # the run's feedback (inactive in an open loop); its reference programs are the law's


class Carry(NamedTuple):
    """The integration state carried between calls: z, its slope f, and the counters :data:`STATS`."""

    z: NDArray
    f: NDArray
    s: NDArray


def _tableaus():
    from scipy.integrate._ivp import dop853_coefficients as d853  # deferred: scipy is slow to import
    from scipy.integrate._ivp.rk import RK45

    f = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
    dp5 = dict(order=4, stages=6, boundary=3.25, A=f(RK45.A), B=f(RK45.B), C=f(RK45.C), E=f(RK45.E),
               E3=f(np.zeros(1)), P=f(RK45.P), D=f(np.zeros((1, 1))))
    d8 = dict(order=7, stages=d853.N_STAGES, boundary=6.1, A=f(d853.A), B=f(d853.B), C=f(d853.C), E=f(d853.E5),
              E3=f(d853.E3), P=f(np.zeros((1, 1))), D=f(d853.D))
    return dp5, d8


# RODAS4 (Hairer & Wanner), transformed coefficients: stage i uses Y = y + Σ a_ij K_j and
# (1/(hγ) − J) K_i = f(t + α_i h, Y) + Σ c_ij/h K_j + γ_i h ∂f/∂t; y_new = y + Σ m_j K_j; err = K_6.
_ra = [1.544, 0.9466785280815826, 0.2557011698983284, 3.314825187068521, 2.896124015972201, 0.9986419139977817,
       1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950, 1.221224509226641,
       6.019134481288629, 12.53708332932087, -0.6878860361058950, 1.0]
_rc = [-5.6688, -2.430093356833875, -0.2063599157091915, -0.1073529058151375, -9.594562251023355, -20.47028614809616,
       7.496443313967647, -10.24680431464352, -33.99990352819905, 11.70890893206160, 8.083246795921522,
       -7.981132988064893, -31.52159432874371, 16.31930543123136, -6.058818238834054]


def _rodas4():
    RA, RC = np.zeros((6, 6)), np.zeros((6, 6))
    k = 0
    for i in range(1, 6):
        for j in range(i):
            RA[i, j], RC[i, j] = _ra[k], _rc[k]
            k += 1
    RM = np.array([1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950, 1.0, 1.0])
    return dict(RA=RA, RC=RC, RM=RM, Ralpha=np.array([0.0, 0.386, 0.210, 0.630, 1.0, 1.0]),
                Rgamma=np.array([0.25, -0.1043, 0.1035, -0.0362, 0.0, 0.0]), RE=np.eye(6)[5], rstages=6, rorder=3,
                reuse=0)


#: accepted steps one Jacobian serves in ROS34PW2 (a rejected step with an older one takes a new one first).
#: Measured on the seed arm's full model with Kelvin–Voigt 1e-3 s, a PD step of both joints (2 s): 100 against
#: 25 keeps the steps the same and takes a third of the Jacobians (3 and 10 modes, rtol 1e-6 and 1e-8), 5–18 %
#: less time; the LQR/LQG loops of the examples on their 10-mode plant, 20–25 % less, the tips within 1e-9 of
#: range. Much older (200, or never but on a rejection) made the free seed arm's pulse take 6–43 % more steps.
JACOBIAN_AGE = 100


def _ros34pw2():
    """ROS34PW2 (Rang & Angermann 2005): 4 stages, order 3 with an embedded order-2 solution, L-stable and
    stiffly accurate, and a W-method: its order holds for any approximation of the Jacobian, so one Jacobian
    serves many steps. Its standard form (α, Γ, b, b̂) is transformed here as RODAS4's is used: A = αΓ⁻¹,
    C = diag(1/γ) − Γ⁻¹, m = bΓ⁻¹, e = (b − b̂)Γ⁻¹."""
    g = 0.435866521508459
    alpha = np.zeros((4, 4))
    alpha[1, 0], alpha[2, 0], alpha[2, 1], alpha[3, 2] = 0.87173304301691801, 0.84457060015369423, \
        -0.11299064236484185, 1.0
    gam = np.diag([g] * 4)
    gam[1, 0], gam[2, 0], gam[2, 1] = -0.87173304301691801, -0.90338057013044082, 0.054180672388095326
    gam[3, 0], gam[3, 1], gam[3, 2] = 0.24212380706095346, -1.2232505839045147, 0.54526025533510214
    b = np.array([0.24212380706095346, -1.2232505839045147, 1.5452602553351020, g])
    bhat = np.array([0.37810903145819369, -0.096042292212423178, 0.5, 0.2179332607542295])
    gi = np.linalg.inv(gam)
    RA, RC = np.zeros((6, 6)), np.zeros((6, 6))
    RA[:4, :4] = np.tril(alpha @ gi, -1)
    RC[:4, :4] = np.tril(-gi, -1)
    pad = lambda v: np.concatenate([v, np.zeros(2)])  # noqa: E731
    return dict(RA=RA, RC=RC, RM=pad(b @ gi), Ralpha=pad(alpha.sum(axis=1)), Rgamma=pad(gam.sum(axis=1)),
                RE=pad((b - bhat) @ gi), rstages=4, rorder=2, reuse=JACOBIAN_AGE)


def method_data(name: str, rtol: float, ratio: float = 1.0, stiff: str = "Rodas4") -> Method:
    """The :class:`Method` of a compiled method name, or of ``"auto"`` (DOP853 below rtol 1e-7, else RK45,
    switching to the Rosenbrock method ``stiff`` by cost when ``ratio`` is finite; ``inf``: a model without an
    exact Jacobian)."""
    dp5, d8 = _tableaus()
    explicit = 1 if name == "DOP853-compiled" or (name == "auto" and rtol < 1e-7) else 0
    tab = d8 if explicit else dp5
    auto = name == "auto" and np.isfinite(ratio)
    start = ROSENBROCK if name in ROSENBROCK_METHODS else EXPLICIT
    rosenbrock = _ros34pw2() if name == "ROS34PW2" or (name == "auto" and stiff == "ROS34PW2") else _rodas4()
    return Method(explicit=explicit, start=start, auto=bool(auto), ratio=float(ratio if np.isfinite(ratio) else 0.0),
                  **tab, **rosenbrock)


# ====================================================================== the evaluation


@njit(cache=True, _nrt=False, inline="always")
def _torque(t, z, law, buf, nj, law_ref):
    """τ(t, θ, ω) of the law at the state z into buf.tau (plus the held input of a law with ``held``, the output
    of a continuous feedback, the torque limits); the feedback's measurement and reference go to buf.fm, buf.fr.
    ``law_ref`` = by_ref((law,))."""
    fb = buf.fb
    ny = z.size - 2 - fb.nz
    ns = ny // 2
    native(lw.torque_ref, t, z[:nj], z[ns:ns + nj], law_ref, buf.stack, buf.tau)
    if law.held:
        for i in range(nj):
            buf.tau[i] += buf.hold[i]
    if fb.active:
        _feedback_torque(t, z, ny, law, buf)


@njit(cache=True, _nrt=False, inline="always")
def _affine(P, Q, R, x, off, m, r, out, out_off, accumulate):
    """out[out_off + i] (+)= Σ P[i, a] x[off + a] + Σ Q[i, k] m[k] + Σ R[i, j] r[j]: a controller's output
    (C, D, F) or its state's update or rate (A, B, E)."""
    for i in range(P.shape[0]):
        acc = out[out_off + i] if accumulate else 0.0
        for a in range(P.shape[1]):
            acc += P[i, a] * x[off + a]
        for k in range(Q.shape[1]):
            acc += Q[i, k] * m[k]
        for j in range(R.shape[1]):
            acc += R[i, j] * r[j]
        out[out_off + i] = acc


# The private functions with ``no_cpython_wrapper=True`` are called by compiled code only: they have no Python
# entry (numba would unbox their 100-odd arrays there), and are not to be called from Python.
@njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _feedback_torque(t, z, ny, law, buf):
    """A continuous feedback's u = C x_c + D m + F r added to buf.tau, then the torque limits (a function of its
    own, not inlined: open-loop laws never pay for it)."""
    fb = buf.fb
    nj = buf.tau.size
    if fb.sample == 0.0:
        _measure(t, z, ny, law, buf)
        _affine(fb.C, fb.D, fb.F, z, ny, buf.fm, buf.fr, buf.tau, 0, True)
    if fb.saturate:
        for i in range(nj):
            buf.sat[i] = 1.0
            if buf.tau[i] > fb.hi[i]:
                buf.tau[i] = fb.hi[i]
                buf.sat[i] = 0.0
            elif buf.tau[i] < fb.lo[i]:
                buf.tau[i] = fb.lo[i]
                buf.sat[i] = 0.0


@njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _controller_rates(z, ny, out, law, buf):
    """A continuous controller's ẋ_c = A x_c + B m + E r into out[ny:ny + nz] (m, r from the torque just taken)."""
    fb = buf.fb
    _affine(fb.A, fb.B, fb.E, z, ny, buf.fm, buf.fr, out, ny, False)


@njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _measure(t, z, ny, law, buf):
    """The feedback's m = G y − m0 (quantized for a sampled controller, whose encoders are read at the samples)
    into buf.fm and r = ρ(t) − r0 into buf.fr. (Whether to quantize comes from the feedback, not from a literal
    argument: a True and a False would compile two specializations.)"""
    fb = buf.fb
    quantize = fb.sample > 0.0
    for k in range(fb.m0.size):
        v = 0.0
        for j in range(ny):
            v += fb.G[k, j] * z[j]
        if quantize and fb.qstep[k] > 0.0:
            v = np.rint(v / fb.qstep[k]) * fb.qstep[k]
        buf.fm[k] = v - fb.m0[k]
    for j in range(fb.r0.size):
        v = lw.run_program(law.ops, law.vals, fb.ref[j, 0], fb.ref[j, 1], t, buf.stack) if fb.ref[j, 1] > 0 else 0.0
        buf.fr[j] = v - fb.r0[j]


@njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _sample(t, z, law, buf):
    """A sampled controller's update at the sample instant t: u_k = C x + D m + F r into buf.hold (held until the
    next sample), x ← A x + B m + E r."""
    fb = buf.fb
    _measure(t, z, z.size - 2, law, buf)
    _affine(fb.C, fb.D, fb.F, buf.fx, 0, buf.fm, buf.fr, buf.hold, 0, False)
    _affine(fb.A, fb.B, fb.E, buf.fx, 0, buf.fm, buf.fr, buf.fx2, 0, False)
    for a in range(buf.fx.size):
        buf.fx[a] = buf.fx2[a]


@njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _samples_due(t, z, law, buf, s):
    """Every sample instant t0 + k T ≤ t not yet taken (the loop's steps land on them: they are breakpoints)."""
    fb = buf.fb
    if fb.sample > 0.0:
        while fb.t0 + s[S_SAMPLES] * fb.sample <= t:
            _sample(t, z, law, buf)
            s[S_SAMPLES] += 1


@njit(cache=True, _nrt=False, inline="always")
def _refs(form, ws, law):
    """(by_ref((form, ws)), by_ref((law,))): the data of the equations and of the law, by reference
    (:mod:`flexarm.compiled`), for :func:`system_rhs` and the functions that call it inside the loop."""
    return by_ref((form, ws)), by_ref((law,))


@njit(cache=True, _nrt=False, inline="always")
def system_rhs(t, z, out, form, law, buf, ws, refs):
    """ż = (ẏ, τ·θ̇, q̇ᵀDq̇) into ``out``; returns the status (0 ok). ``refs`` = :func:`_refs` (form, ws, law): the
    equations and the law take their data by reference, made once by the loop that holds them."""
    n2 = z.size - 2
    fb = buf.fb
    ny = n2 - fb.nz
    ns = ny // 2
    nj = form.kd.nj
    tau = buf.tau
    _torque(t, z, law, buf, nj, refs[1])
    ws.stats[dy.STAT_T] = t
    p = 0.0
    for i in range(nj):
        if not np.isfinite(tau[i]):
            return -6
        p += tau[i] * z[ns + i]
    st = native(dy.dynamics_ref, z[:ny], tau, out[:ny], refs[0])
    if st < 0:
        return st
    if fb.nz > 0:  # a continuous controller's states
        _controller_rates(z, ny, out, law, buf)
    D = form.kd.KD[1]
    slow = form.slow
    d = 0.0
    for i in range(ns):
        s = 0.0
        for j in range(ns):
            s += D[slow[i], slow[j]] * z[ns + j]
        d += z[ns + i] * s
    out[n2] = p
    out[n2 + 1] = d
    return 0


@njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _converged_rhs(t, z, out, form, law, buf, ws, allowed):
    """:func:`system_rhs` with a slaved model's manifold solved anew (the start, a restart), after which its
    stages start their Newton steps from that solution (:func:`flexarm.equations.dynamics.end_step`).

    ``allowed``: 0 at the start (converged to round-off); at a restart or breakpoint the integrator's share of
    the error of s̈ (:func:`_newton_allowed`), within which the solve stops, as the stages' solves do."""
    ws.stats[dy.STAT_ONE] = 0.0
    ws.stats[dy.STAT_ALLOWED] = allowed
    code = system_rhs(t, z, out, form, law, buf, ws, _refs(form, ws, law))
    ws.stats[dy.STAT_ALLOWED] = 0.0
    ws.stats[dy.STAT_ONE] = 1.0 if form.manifold != 0 else 0.0
    return code


@njit(cache=True, _nrt=False, inline="always")
def _newton_allowed(z, h, tol, buf):
    """The error of s̈ a slaved model's Newton steps may leave: NEWTON_FRACTION of what the step-size control
    resolves in the rates over a step h, (atol + rtol·max|q̇|)/h."""
    ny = z.size - 2 - buf.fb.nz
    vmax = 0.0
    for i in range(ny // 2, ny):
        vmax = max(vmax, abs(z[i]))
    return NEWTON_FRACTION * (tol.atol + tol.rtol * vmax) / h


@njit(cache=True, _nrt=False, inline="always")
def _rms(v, scale):
    s = 0.0
    for i in range(v.size):
        s += (v[i] / scale[i]) ** 2
    return np.sqrt(s / v.size)


@njit(cache=True, _nrt=False, inline="always")
def _factor(en, order, fac_max, rejected):
    """The one step-size controller: the factor for the next step after an error norm ``en``."""
    if en == 0.0:
        f = fac_max
    else:
        f = min(fac_max, max(0.2, 0.9 * en ** (-1.0 / (order + 1))))
    if rejected and en <= 1.0:
        f = min(1.0, f)
    return f


@njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _initial_step(t0, z, f0, t1, order, tol, form, law, buf, ws, refs):
    """scipy's select_initial_step (Hairer, Nørsett & Wanner); returns (h, status).

    Called, not inlined (like :func:`_system_jacobian`): it runs once per start or breakpoint, and each inlined
    copy of the evaluation it holds made the loop take longer to compile."""
    n = z.size
    sc = buf.tmp[0]
    z1 = buf.tmp[6]
    f1 = buf.tmp[7]
    for i in range(n):
        sc[i] = tol.atol + abs(z[i]) * tol.rtol
    d0 = _rms(z, sc)
    d1 = _rms(f0, sc)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    h0 = min(h0, t1 - t0)
    for i in range(n):
        z1[i] = z[i] + h0 * f0[i]
    st = system_rhs(t0 + h0, z1, f1, form, law, buf, ws, refs)
    if st < 0:
        return h0, st
    d2 = 0.0
    for i in range(n):
        d2 += ((f1[i] - f0[i]) / sc[i]) ** 2
    d2 = np.sqrt(d2 / n) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / (order + 1))
    return min(100 * h0, h1, tol.max_step), 0


@njit(cache=True, _nrt=False, inline="always")
def _output_torque(k, law, form, buf, law_ref):
    """τ at the output (TT[k], Y[k]) into Tau[:, k]: the applied torques, from the output state (``law_ref`` =
    by_ref((law,)), the loop's)."""
    nj = form.kd.nj
    _torque(buf.TT[k], buf.Y[k], law, buf, nj, law_ref)
    for i in range(nj):
        buf.Tau[i, k] = buf.tau[i]


# ====================================================================== one trial step of each method


@njit(cache=True, _nrt=False, inline="always")
def _explicit_stage(st, t, h, t_cut, z, mth, form, law, buf, ws, refs, s):
    """Stage ``st`` of the explicit tableau from the slopes K[0:st]: its state into tmp[1] (which the stiffness
    test reads after the last stage), its slope into K[st]; returns the status of the evaluation."""
    A, K, ys = mth.A, buf.K, buf.tmp[1]
    for i in range(z.size):
        acc = 0.0
        for j in range(st):
            acc += A[st, j] * K[j, i]
        ys[i] = z[i] + h * acc
    code = system_rhs(min(t + mth.C[st] * h, t_cut), ys, K[st], form, law, buf, ws, refs)
    s[S_NFEV] += 1
    return code


@njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _explicit_trial(t, h, t_cut, z, f, shared, run, refs, s):
    """One step of the explicit pair: the new state into tmp[0], stages into K; returns (error norm, status).
    ``shared``, ``run``: the loop's references (:func:`_advance`)."""
    mth, tol, law = deref(shared)
    buf, _, form, ws = deref(run)
    B, E, E3 = mth.B, mth.E, mth.E3
    S = mth.stages
    K = buf.K
    n = z.size
    zn, sc = buf.tmp[0], buf.tmp[2]
    for i in range(n):
        K[0, i] = f[i]
    for st in range(1, S):
        code = _explicit_stage(st, t, h, t_cut, z, mth, form, law, buf, ws, refs, s)
        if code < 0:
            return 0.0, code
    for i in range(n):
        acc = 0.0
        for j in range(S):
            acc += B[j] * K[j, i]
        zn[i] = z[i] + h * acc
    code = system_rhs(min(t + h, t_cut), zn, K[S], form, law, buf, ws, refs)
    s[S_NFEV] += 1
    if code < 0:
        return 0.0, code
    for i in range(n):
        sc[i] = tol.atol + max(abs(z[i]), abs(zn[i])) * tol.rtol
    if mth.explicit == 0:
        err = buf.tmp[3]
        for i in range(n):
            acc = 0.0
            for j in range(S + 1):
                acc += E[j] * K[j, i]
            err[i] = h * acc
        return _rms(err, sc), 0
    e5 = 0.0
    e3 = 0.0
    for i in range(n):
        a5 = 0.0
        a3 = 0.0
        for j in range(S + 1):
            a5 += E[j] * K[j, i]
            a3 += E3[j] * K[j, i]
        e5 += (a5 / sc[i]) ** 2
        e3 += (a3 / sc[i]) ** 2
    if e5 == 0.0 and e3 == 0.0:
        return 0.0, 0
    return abs(h) * e5 / np.sqrt((e5 + 0.01 * e3) * n), 0


@njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _system_jacobian(t, z, form, law, buf, ws, exact):
    """∂ż/∂z into Jz and ∂ż/∂t into tmp[3]; the arm's block by complex steps when ``exact`` (RODAS4), else
    by forward differences (the W-method ROS34PW2: its order holds for any Jacobian). The law is linear in
    θ, ω (∂τ/∂θ = −kp, ∂τ/∂ω = −kd); a continuous feedback adds ∂u/∂y = D G, ∂u/∂x_c = C, ∂u/∂t = F ρ'(t) and its own rows; a clipped torque has none.
    Called, not inlined: the loop has two call sites, and a Jacobian costs far more than a call."""
    n2 = z.size - 2
    fb = buf.fb
    nz = fb.nz
    ny = n2 - nz
    ns = ny // 2
    nj = form.kd.nj
    Jz, Jy, Jtau, tau, Tz = buf.Jz, buf.Jy, buf.Jtau, buf.tau, buf.Tz
    _torque(t, z, law, buf, nj, by_ref((law,)))
    for k in range(nj):  # ∂τ/∂z into Tz
        for j in range(n2):
            Tz[k, j] = 0.0
        Tz[k, k] = -law.kp[k]
        Tz[k, ns + k] = -law.kd[k]
    if fb.active and fb.sample == 0.0:
        for k in range(nj):
            for j in range(ny):
                Tz[k, j] += fb.DG[k, j]
            for a in range(nz):
                Tz[k, ny + a] += fb.C[k, a]
    if fb.saturate:
        for k in range(nj):
            if buf.sat[k] == 0.0:
                for j in range(n2):
                    Tz[k, j] = 0.0
    if exact:
        code = native(dy.state_jacobian, z[:ny], tau, Jy, Jtau, form, ws)
    else:
        code = native(dy.state_jacobian_fd, z[:ny], tau, Jy, Jtau, form, ws)
    if code < 0:
        return code
    Jz[:, :] = 0.0
    for i in range(ny):
        for j in range(ny):
            Jz[i, j] = Jy[i, j]
        for j in range(n2):
            acc = 0.0
            for k in range(nj):
                acc += Jtau[i, k] * Tz[k, j]
            Jz[i, j] += acc
    for a in range(nz):  # the controller's rows
        for j in range(ny):
            Jz[ny + a, j] = fb.BG[a, j]
        for c in range(nz):
            Jz[ny + a, ny + c] = fb.A[a, c]
    # power rows: τ·ω and ω·Dω
    for j in range(n2):
        acc = 0.0
        for k in range(nj):
            acc += Tz[k, j] * z[ns + k]
        Jz[n2, j] = acc
    for k in range(nj):
        Jz[n2, ns + k] += tau[k]
    D = form.kd.KD[1]
    slow = form.slow
    for i in range(ns):
        acc = 0.0
        for j in range(ns):
            acc += (D[slow[i], slow[j]] + D[slow[j], slow[i]]) * z[ns + j]
        Jz[n2 + 1, ns + i] = acc
    return _time_derivative(t, z, form, law, buf, ws)  # ∂ż/∂t with this ∂ẏ/∂τ


@njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _time_derivative(t, z, form, law, buf, ws):
    """∂ż/∂t into tmp[3] from ∂ẏ/∂τ (Jtau: the Jacobian's, or a W-method's kept one) and the law's rate at t
    (its expressions' derivatives, a continuous feedback's F ρ'(t); none where a torque is clipped)."""
    n2 = z.size - 2
    fb = buf.fb
    nz = fb.nz
    ny = n2 - nz
    ns = ny // 2
    nj = form.kd.nj
    rate, fdt = buf.rate, buf.tmp[3]
    _torque(t, z, law, buf, nj, by_ref((law,)))
    lw.torque_rate(t, z[:nj], z[ns:ns + nj], law, buf.stack, rate)
    nr = fb.r0.size
    if fb.active and fb.sample == 0.0:
        for j in range(nr):
            buf.frd[j] = lw.run_program(law.ops, law.vals, fb.dref[j, 0], fb.dref[j, 1], t, buf.stack) if fb.dref[j, 1] > 0 else 0.0
        for k in range(nj):
            for j in range(nr):
                rate[k] += fb.F[k, j] * buf.frd[j]
    if fb.saturate:
        for k in range(nj):
            if buf.sat[k] == 0.0:
                rate[k] = 0.0
    for i in range(ny):
        acc = 0.0
        for k in range(nj):
            acc += buf.Jtau[i, k] * rate[k]
        fdt[i] = acc
    for a in range(nz):
        acc = 0.0
        for j in range(nr):
            acc += fb.E[a, j] * buf.frd[j]
        fdt[ny + a] = acc
    pr = 0.0
    for k in range(nj):
        pr += rate[k] * z[ns + k]
    fdt[n2] = pr
    fdt[n2 + 1] = 0.0
    return 0


@njit(cache=True, _nrt=False)
def _stage_matrix(J, G, piv, hg):
    """The stage matrix I/(hγ) − J with q eliminated (:func:`_stage_solve`) into G, factored; False when singular.
    Called, not inlined, like the LU it wraps: one compiled copy serves every loop."""
    nr = G.shape[0]
    ns = J.shape[0] - 2 - nr
    for i in range(nr):
        for j in range(nr):
            G[i, j] = -J[ns + i, ns + j]
        for j in range(ns):
            G[i, j] -= hg * J[ns + i, j]
        G[i, i] += 1.0 / hg
    return kn.lu_factor(G, piv)


@njit(cache=True, _nrt=False)
def _stage_solve(J, G, piv, x, red, hg):
    """x ← (I/(hγ) − J)⁻¹ x for the system's Jacobian J, with the reduced stage matrix G factored.

    z = (q, v, x_c, p): the rows of q read q̇ = v (J's rows [0 I 0 0]), and nothing depends on the energy
    integrals p (J's last two columns are zero). So x_q = hγ (b_q + x_v) and x_p = hγ (b_p + J_p x); in the
    rows of (v, x_c) that leaves G (x_v, x_c) = (b_v, b_c) + hγ J_{·q} b_q with
    G = I/(hγ) − J_{(v,x_c),(v,x_c)} − hγ J_{(v,x_c),q} on its q̇ columns: (ns + n_c)² instead of (2ns + n_c + 2)².
    """
    nr = G.shape[0]
    ns = x.size - 2 - nr
    n2 = ns + nr
    for i in range(nr):
        acc = x[ns + i]
        for j in range(ns):
            acc += hg * J[ns + i, j] * x[j]
        red[i] = acc
    kn.lu_solve(G, piv, red)
    for i in range(ns):
        x[i] = hg * (x[i] + red[i])
    for i in range(nr):
        x[ns + i] = red[i]
    for k in range(n2, x.size):
        acc = x[k]
        for j in range(n2):
            acc += J[k, j] * x[j]
        x[k] = hg * acc


@njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _rodas_trial(t, h, t_cut, z, f, shared, run, refs, s):
    """One Rosenbrock step (RODAS4 or ROS34PW2) with the Jacobian in Jz: the new state into tmp[0]; returns
    (error norm, status). ``shared``, ``run``: the loop's references (:func:`_advance`)."""
    mth, tol, law = deref(shared)
    buf, _, form, ws = deref(run)
    Ar, Cr, Mr, alpha, gamma = mth.RA, mth.RC, mth.RM, mth.Ralpha, mth.Rgamma
    g = gamma[0]
    K, G, piv, J = buf.K, buf.G, buf.piv, buf.Jz
    n = z.size
    hg = h * g
    zn, ys, sc, fdt, rhs = buf.tmp[0], buf.tmp[1], buf.tmp[2], buf.tmp[3], buf.tmp[4]
    s[S_NLU] += 1
    if not _stage_matrix(J, G, piv, hg):
        return 0.0, -7
    S = mth.rstages
    for st in range(S):
        if st == 0:
            for i in range(n):
                rhs[i] = f[i]
        else:
            for i in range(n):
                acc = 0.0
                for j in range(st):
                    acc += Ar[st, j] * K[j, i]
                ys[i] = z[i] + acc
            code = system_rhs(min(t + alpha[st] * h, t_cut), ys, rhs, form, law, buf, ws, refs)
            s[S_NFEV] += 1
            if code < 0:
                return 0.0, code
        for i in range(n):
            acc = 0.0
            for j in range(st):
                acc += Cr[st, j] * K[j, i]
            rhs[i] += acc / h + gamma[st] * h * fdt[i]
            K[st, i] = rhs[i]
        _stage_solve(J, G, piv, K[st], rhs[:G.shape[0]], hg)
    err = buf.tmp[6]
    for i in range(n):
        acc = 0.0
        e = 0.0
        for j in range(S):
            acc += Mr[j] * K[j, i]
            e += mth.RE[j] * K[j, i]
        zn[i] = z[i] + acc
        err[i] = e
        sc[i] = tol.atol + max(abs(z[i]), abs(zn[i])) * tol.rtol
    return _rms(err, sc), 0


# ====================================================================== dense output


@njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _dense_explicit(t, h, t_new, t_cut, k_out, z, f, shared, run, refs, s):
    """Outputs at t_eval inside (t, t_new] from the explicit pair's interpolant; returns (k_out, status).
    ``shared``, ``run``: the loop's references (:func:`_advance`)."""
    mth, tol, law = deref(shared)
    buf, _, form, ws = deref(run)
    P, D = mth.P, mth.D
    S = mth.stages
    K, Y, TT, te = buf.K, buf.Y, buf.TT, buf.t_eval
    n = z.size
    zn, tmp = buf.tmp[0], buf.tmp
    if mth.explicit == 1:
        for st in range(S + 1, S + 4):
            code = _explicit_stage(st, t, h, t_cut, z, mth, form, law, buf, ws, refs, s)
            if code < 0:
                return k_out, code
        # the interpolant's coefficients F0..F6 into tmp[1:8] (the stage scratch is free now)
        for i in range(n):
            dz = zn[i] - z[i]
            tmp[1, i] = dz
            tmp[2, i] = h * f[i] - dz
            tmp[3, i] = 2 * dz - h * (K[S, i] + f[i])
            for r in range(4):
                acc = 0.0
                for j in range(S + 4):
                    acc += D[r, j] * K[j, i]
                tmp[4 + r, i] = h * acc
    ne = te.size
    while k_out < ne and te[k_out] <= t_new:
        x = (te[k_out] - t) / h
        TT[k_out] = te[k_out]
        if mth.explicit == 0:
            p1 = x
            p2 = x * x
            p3 = p2 * x
            p4 = p3 * x
            for i in range(n):
                acc = 0.0
                for j in range(S + 1):
                    acc += K[j, i] * (P[j, 0] * p1 + P[j, 1] * p2 + P[j, 2] * p3 + P[j, 3] * p4)
                Y[k_out, i] = z[i] + h * acc
        else:
            for i in range(n):
                v = 0.0
                for r in range(7):
                    v += tmp[7 - r, i]
                    if r % 2 == 0:
                        v *= x
                    else:
                        v *= 1 - x
                Y[k_out, i] = z[i] + v
        _output_torque(k_out, law, form, buf, refs[1])
        k_out += 1
    return k_out, 0


@njit(cache=True, _nrt=False, inline="always")
def _dense_hermite(t, h, t_new, k_out, z, f, zn, fn, law, form, buf, refs):
    """Outputs at t_eval inside (t, t_new] from the cubic Hermite interpolant of (z, f) → (zn, fn)."""
    te, Y, TT = buf.t_eval, buf.Y, buf.TT
    n = z.size
    while k_out < te.size and te[k_out] <= t_new:
        x = (te[k_out] - t) / h
        h00 = (1 + 2 * x) * (1 - x) ** 2
        h10 = x * (1 - x) ** 2
        h01 = x * x * (3 - 2 * x)
        h11 = x * x * (x - 1)
        TT[k_out] = te[k_out]
        for i in range(n):
            Y[k_out, i] = h00 * z[i] + h10 * h * f[i] + h01 * zn[i] + h11 * h * fn[i]
        _output_torque(k_out, law, form, buf, refs[1])
        k_out += 1
    return k_out


# ====================================================================== divergence


@njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _locate_divergence(t, h, z, f, zn, fn, m0, m1, form, law, buf, ws, s):
    """Where in the step (t, t + h] the divergence margin crosses zero (m0 > 0 at z, m1 ≤ 0 at zn): the Illinois
    method on the margin of the step's cubic Hermite interpolant, the kernel evaluated at each trial state.
    Returns x ∈ (0, 1] (the crossing at t + x h) with the state there in tmp[9]."""
    refs = _refs(form, ws, law)
    y = buf.tmp[9]
    n = z.size
    a, b = 0.0, 1.0
    fa, fb = m0, m1
    side = 0
    x = 1.0
    for it in range(40):
        if not (fa > 0.0) or b - a <= 1e-12:
            break
        x = b - fb * (b - a) / (fb - fa)
        if not (a < x < b):
            x = 0.5 * (a + b)
        h00 = (1 + 2 * x) * (1 - x) ** 2
        h10 = x * (1 - x) ** 2
        h01 = x * x * (3 - 2 * x)
        h11 = x * x * (x - 1)
        for i in range(n):
            y[i] = h00 * z[i] + h10 * h * f[i] + h01 * zn[i] + h11 * h * fn[i]
        code = system_rhs(t + x * h, y, buf.tmp[7], form, law, buf, ws, refs)
        s[S_NFEV] += 1
        if code < 0:
            break
        fx = kn.divergence_margin(ws.y3[0], form.kd)
        if abs(fx) <= 1e-12:
            b = x
            break
        if fx > 0.0:
            a, fa = x, fx
            if side == -1:
                fb *= 0.5
            side = -1
        else:
            b, fb = x, fx
            if side == 1:
                fa *= 0.5
            side = 1
    x = b  # the first point known to be outside, at most 1e-12 of the step after the crossing
    h00 = (1 + 2 * x) * (1 - x) ** 2
    h10 = x * (1 - x) ** 2
    h01 = x * x * (3 - 2 * x)
    h11 = x * x * (x - 1)
    for i in range(n):
        y[i] = h00 * z[i] + h10 * h * f[i] + h01 * zn[i] + h11 * h * fn[i]
    return x


# ====================================================================== stiffness and the switch


@njit(cache=True, _nrt=False, inline="always")
def _spectral_radius(J, v, w):
    """ρ(J) by 24 steps of power iteration from a fixed start (the mean of the last two growth factors, which
    also settles for a complex pair)."""
    n = v.size
    for i in range(n):
        v[i] = 1.0 + 0.1 * (i % 7)
    g0 = 0.0
    g1 = 0.0
    for k in range(24):
        nv = 0.0
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += J[i, j] * v[j]
            w[i] = acc
            nv += acc * acc
        nv = np.sqrt(nv)
        nn = 0.0
        for i in range(n):
            nn += v[i] * v[i]
        g0 = g1
        g1 = nv / np.sqrt(nn) if nn > 0.0 else 0.0
        if nv == 0.0 or not np.isfinite(nv):
            return nv
        for i in range(n):
            v[i] = w[i] / nv
    return np.sqrt(g0 * g1)


@njit(cache=True, _nrt=False, inline="always")
def _stiffness_test(h, z_new, mth, buf, s):
    """Hairer's test after an accepted explicit step: h‖K[S] − K[S−1]‖/‖zn − ys‖ against the stability boundary
    (both stages at t + h). Returns True when STIFF_STEPS steps in a row were beyond it."""
    K = buf.K
    S = mth.stages
    ys = buf.tmp[1]
    num = 0.0
    den = 0.0
    for i in range(z_new.size):
        num += (K[S, i] - K[S - 1, i]) ** 2
        den += (z_new[i] - ys[i]) ** 2
    if den > 0.0 and abs(h) * np.sqrt(num / den) > mth.boundary:
        s[S_NONSTIFF] = 0
        s[S_STIFF] += 1
    else:
        s[S_NONSTIFF] += 1
        if s[S_NONSTIFF] >= 6:
            s[S_STIFF] = 0
    return s[S_STIFF] >= STIFF_STEPS * 2.0 ** s[S_FAILED]


# ====================================================================== the loop


@njit(cache=True, _nrt=False)
def advance(t1, max_steps, mth, tol, buf, carry, law, form, ws):
    """Advance from carry.s[t] towards t1; returns the status (see :data:`STATUS`).

    Outputs go to Y[k] / TT[k] / Tau[:, k] (state, time, torques) at the times t_eval[k] (dense output) or,
    with ``tol.store_steps``, at every accepted step; carry.s[k_out] counts them. The loop itself is
    :func:`_advance`, which takes the run's data by reference.
    """
    return native(_advance, t1, max_steps, by_ref((mth, tol, law)), by_ref((buf, carry, form, ws)))


@njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _advance(t1, max_steps, shared, run):
    """:func:`advance` with ``shared`` = by_ref((mth, tol, law)) and ``run`` = by_ref((buf, carry, form, ws)): the
    batched loop hands each run over where its typed list holds it, and the trial steps read both references."""
    mth, tol, law = deref(shared)
    buf, carry, form, ws = deref(run)
    z, f, s = carry.z, carry.f, carry.s
    refs = _refs(form, ws, law)  # the equations' and the law's data, by reference to each evaluation
    n = z.size
    t = s[S_T]
    k_out = int(s[S_KOUT])
    Y, TT = buf.Y, buf.TT
    cap = TT.size
    breaks = buf.breaks
    if s[S_H] <= 0.0:  # the first call: the slope and the first step
        s[S_MODE] = mth.start
        _samples_due(t, z, law, buf, s)
        code = native(_converged_rhs, t, z, f, form, law, buf, ws, 0.0)
        s[S_NFEV] += 1
        if code < 0:
            return code
        order = mth.order if s[S_MODE] == EXPLICIT else 3
        h0, code = native(_initial_step, t, z, f, t1, order, tol, form, law, buf, ws, refs)
        s[S_NFEV] += 1
        s[S_H] = h0
        if code < 0:
            return code
    elif s[S_RESTART] != 0.0:  # the input changed at t (a new action): the slope again, as after a breakpoint
        code = native(_converged_rhs, t, z, f, form, law, buf, ws, _newton_allowed(z, s[S_H], tol, buf))
        s[S_NFEV] += 1
        if code < 0:
            return code
    s[S_RESTART] = 0.0
    h_abs = s[S_H]
    ib = 0
    while ib < breaks.size and breaks[ib] <= t:
        ib += 1
    steps = 0
    zn, fn = buf.tmp[0], buf.tmp[5]
    while t < t1:
        if steps >= max_steps or (tol.store_steps and k_out >= cap):
            s[S_T] = t
            s[S_H] = h_abs
            s[S_KOUT] = k_out
            return 1
        rodas = s[S_MODE] == ROSENBROCK
        order = mth.rorder if rodas else mth.order
        fac_max = 6.0 if rodas else 10.0
        min_step = 10 * abs(np.nextafter(t, np.inf) - t)
        h_abs = min(max(h_abs, min_step), tol.max_step)
        t_end = t1
        if ib < breaks.size and breaks[ib] < t1:
            t_end = breaks[ib]
        if rodas:
            if s[S_JAGE] < 0 or s[S_JAGE] >= mth.reuse:
                code = native(_system_jacobian, t, z, form, law, buf, ws, mth.reuse == 0)
                s[S_NJEV] += 1
                s[S_JAGE] = 0
            else:  # a W-method keeps its Jacobian; ∂f/∂t is taken new (the kept ∂f/∂τ times the law's rate now)
                code = native(_time_derivative, t, z, form, law, buf, ws)
            if code < 0:
                s[S_T] = t
                s[S_KOUT] = k_out
                return code
        rejected = False
        failed = 0
        fac = 1.0
        while True:
            if h_abs < min_step:
                s[S_T] = t
                s[S_KOUT] = k_out
                return failed if failed < 0 else -1
            t_new = t + h_abs
            if t_new >= t_end:
                t_new = t_end
            h = t_new - t
            h_abs = abs(h)
            # a step that lands on a breakpoint sees the input's left limit there (the restart after it the right one)
            t_cut = np.nextafter(t_end, -np.inf) if (t_new == t_end and t_end < t1) else np.inf
            if rodas:
                en, code = native(_rodas_trial, t, h, t_cut, z, f, shared, run, refs, s)
            else:
                en, code = native(_explicit_trial, t, h, t_cut, z, f, shared, run, refs, s)
            if code == 0 and not np.isfinite(en):
                code = -3
            if code < 0:  # a stage the equations cannot take (a step far too long): reject, shorten
                failed = code
                h_abs *= 0.2
                rejected = True
                continue
            fac = _factor(en, order, fac_max, rejected)
            if en < 1.0 or (rodas and en == 1.0):
                break
            h_abs *= fac
            rejected = True
            if rodas and s[S_JAGE] > 0:  # rejected with a kept Jacobian: a new one before the next trial
                code = native(_system_jacobian, t, z, form, law, buf, ws, mth.reuse == 0)
                s[S_NJEV] += 1
                s[S_JAGE] = 0
                if code < 0:
                    s[S_T] = t
                    s[S_KOUT] = k_out
                    return code
        if rodas:  # the slope at the new state (the explicit pair has it as its last stage)
            code = system_rhs(min(t_new, t_cut), zn, fn, form, law, buf, ws, refs)
            s[S_NFEV] += 1
            if code < 0:
                s[S_T] = t
                s[S_KOUT] = k_out
                return code
        slaved = form.manifold != 0
        refined = False
        if slaved:  # the manifold at the new state: the base of the next step and its Newton iterations per stage
            code = native(dy.end_step, refs[0], _newton_allowed(zn, h_abs, tol, buf), t_new == t_end)
            if code < 0:
                s[S_T] = t
                s[S_KOUT] = k_out
                return code
            if code == 1:
                s[S_NFEV] += 1
                refined = True
                nq_ = (n - 2 - buf.fb.nz) // 2
                for i in range(n):  # the slope at the new state with the refined s̈ (row 8: dense output uses 1-7)
                    buf.tmp[8, i] = buf.K[mth.stages, i]
                for i in range(nq_):
                    buf.tmp[8, nq_ + i] = ws.sv[0, i]
        # the last evaluation was at the new state: its kernel coordinates (slaved modes included) are tested
        margin = kn.divergence_margin(ws.y3[0], form.kd)
        slope = fn if rodas else (buf.tmp[8] if refined else buf.K[mth.stages])
        switch = False
        if not rodas and mth.auto:
            switch = _stiffness_test(h, zn, mth, buf, s)
        t_out = t_new
        if margin <= 0.0:  # the run ends where the margin crossed zero, as scipy's terminal event does
            t_out = t + native(_locate_divergence, t, h, z, f, zn, slope, s[S_MARGIN], margin, form, law, buf, ws, s) * h
        s[S_MARGIN] = margin
        s[S_MARGIN_MIN] = min(s[S_MARGIN_MIN], margin)  # (the least over the accepted steps, between output rows too)
        # outputs inside (t, t_out]
        if not tol.store_steps:
            if rodas:
                k_out = _dense_hermite(t, h, t_out, k_out, z, f, zn, fn, law, form, buf, refs)
            elif k_out < buf.t_eval.size and buf.t_eval[k_out] <= t_out:
                k_out, code = native(_dense_explicit, t, h, t_out, t_cut, k_out, z, f, shared, run, refs, s)
                if code < 0:
                    s[S_T] = t
                    s[S_KOUT] = k_out
                    return code
        t = t_out
        stop = buf.tmp[9] if margin <= 0.0 else zn
        for i in range(n):
            z[i] = stop[i]
            f[i] = slope[i]
        h_abs *= fac
        steps += 1
        s[S_STEPS] += 1
        if rodas:
            s[S_JAGE] += 1
        if tol.store_steps:
            TT[k_out] = t
            for i in range(n):
                Y[k_out, i] = z[i]
            _output_torque(k_out, law, form, buf, refs[1])
            k_out += 1
        if margin <= 0.0:
            s[S_T] = t
            s[S_H] = h_abs
            s[S_KOUT] = k_out
            return 2
        if ib < breaks.size and t >= breaks[ib]:
            ib += 1
            _samples_due(t, z, law, buf, s)
            code = native(_converged_rhs, np.nextafter(t, np.inf), z, f, form, law, buf, ws,
                          _newton_allowed(z, h_abs, tol, buf))
            s[S_NFEV] += 1
            if code < 0:
                s[S_T] = t
                s[S_KOUT] = k_out
                return code
        # ---- auto: the explicit pair and Rodas4 by cost
        if switch:
            s[S_MODE] = ROSENBROCK
            s[S_JAGE] = -1.0
            s[S_STIFF] = 0
            s[S_RSTEPS] = 0
            s[S_SWITCHES] += 1
        elif rodas and mth.auto:
            s[S_RSTEPS] += 1
            s[S_RTOTAL] += 1
            if s[S_RSTEPS] % CHECK_EVERY == 0:
                rho = _spectral_radius(buf.Jz, buf.tmp[6], buf.tmp[7])
                h_explicit = mth.boundary / rho if rho > 0.0 else np.inf
                if h_explicit * mth.ratio > 2.0 * h_abs:  # the explicit pair is at least twice as cheap
                    if s[S_RSTEPS] <= 5 * CHECK_EVERY:
                        s[S_FAILED] += 1
                    s[S_MODE] = EXPLICIT
                    s[S_SWITCHES] += 1
                    s[S_NONSTIFF] = 0
                    h_abs = min(h_abs, 0.9 * h_explicit)
    s[S_T] = t
    s[S_H] = h_abs
    s[S_KOUT] = k_out
    return 0


# ====================================================================== many runs at once


@intrinsic
def _call_loop(typingctx, loop, t1, max_steps, shared, run):
    """_advance(t1, max_steps, shared, run) through the address ``loop`` of its compiled native function
    (:func:`loop_address`): a call the batched loop compiles without the loop compiled first (so the two compile
    in parallel at install). An exception the loop raises propagates as from a direct call."""
    argtys = (t1, max_steps, shared, run)
    if not (isinstance(loop, types.Integer) and t1 == types.float64 and max_steps == types.int64):
        return None  # (the loop's one specialization takes a float64 time and an int64 step limit)

    def codegen(context, builder, signature, args):
        fnty = context.call_conv.get_function_type(types.int64, argtys)
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        status, out = context.call_conv.call_function(builder, fn, types.int64, argtys, args[1:])
        with cgutils.if_unlikely(builder, status.is_error):
            context.call_conv.return_status_propagate(builder, status)
        return out

    return types.int64(loop, *argtys), codegen


def loop_address(runs, mth, tol, law) -> int:
    """The address of the loop's compiled native function (:func:`_advance`) for the runs of the typed list ``runs``
    (the types of its items) under ``mth``, ``tol`` and ``law``: the loop :func:`advance_batch` calls for them.
    Compiles or loads that specialization first."""
    shared = types.CPointer(types.Tuple((typeof(mth), typeof(tol), typeof(law))))
    sig = (types.float64, types.int64, shared, types.CPointer(typeof(runs).item_type))
    _advance.compile(sig)  # (loads or compiles it; nothing when it is there already)
    cres = _advance.overloads[sig]
    if cres.signature.return_type != types.int64:  # (the declared type of _call_loop's call)
        raise TypeError(f"the compiled loop returns {cres.signature.return_type}, not int64")
    address = int(cres.library.get_pointer_to_function(cres.fndesc.llvm_func_name))
    if address == 0:
        raise RuntimeError("the compiled loop's native function was not found in its library")
    return address


@njit(cache=True, nogil=True)
def advance_batch(lo, hi, loop, active, t1, hold, runs, mth, tol, law, status, z_out, frame_out):
    """Advance the runs ``runs[lo:hi]`` that are ``active``, each from its time to ``t1[i]`` with the held input
    ``hold[i]`` (new, so each restarts its slope, as after a breakpoint); their status, state and the kernel's
    frame of their last evaluation (at the new state) into ``status[i]``, ``z_out[i]`` and ``frame_out[i]``.

    ``runs`` is a typed list of (Buffers, Carry, form, scratch), one per run (:func:`new_runs`), sharing ``mth``,
    ``tol`` and ``law``; ``loop`` is the address of the compiled loop for their types (:func:`loop_address` of the
    same list: a loop compiled for other types would read its arguments wrongly). Each run is read where it lies
    in the list (:func:`~flexarm.compiled.item_ref`), with no copy and no reference counting of its arrays (a
    getitem counted references to each of its 110 arrays, about 1.3 µs an arm). The GIL is released: threads may
    advance disjoint ranges at once.
    """
    if lo < 0 or hi > len(runs):
        raise ValueError("advance_batch: the range of runs is outside the list")
    shared = by_ref((mth, tol, law))
    for i in range(lo, hi):
        if not active[i]:
            continue
        if loop == 0:
            raise ValueError("advance_batch: no compiled loop to call (its address is 0; see loop_address)")
        _advance_run(loop, t1[i], hold, i, shared, item_ref(runs, i), status, z_out, frame_out)


@njit(cache=True, _nrt=False, no_cpython_wrapper=True)
def _advance_run(loop, t1, hold, i, shared, run, status, z_out, frame_out):
    """Run ``i`` of :func:`advance_batch` (``run`` its item of the list, ``shared`` by_ref((mth, tol, law))): its new
    held input, the loop to ``t1``, then its status, state and frame into row i of ``status``, ``z_out``,
    ``frame_out``. The loop takes both references as they are: no copy of the run's data."""
    buf, carry, form, ws = deref(run)
    for j in range(hold.shape[1]):
        buf.hold[j] = hold[i, j]
    carry.s[S_RESTART] = 1.0
    carry.s[S_KOUT] = 0.0
    if buf.t_eval.size:
        buf.t_eval[0] = t1
    # max_steps as an int64, as CompiledRun.advance passes it: the loop's one specialization
    status[i] = _call_loop(loop, t1, np.int64(1_000_000), shared, run)
    for j in range(z_out.shape[1]):
        z_out[i, j] = carry.z[j]
    fr = ws.kw.frame
    for r in range(fr.shape[0]):
        for c in range(fr.shape[1]):
            frame_out[i, r, c] = fr[r, c]


@njit(cache=True)
def new_runs(run, n):
    """A typed list of ``n`` references to ``run`` = (Buffers, Carry, form, scratch) (set each with :func:`set_run`)."""
    runs = List()
    for _ in range(n):
        runs.append(run)
    return runs


@njit(cache=True)
def set_run(runs, i, run):
    """runs[i] = run."""
    runs[i] = run


# ====================================================================== a run from Python


@njit(cache=True, _nrt=False)
def torque_at(t, z, law, buf):
    """τ at (t, z) into buf.tau, as the loop evaluates it."""
    _torque(t, z, law, buf, buf.tau.size, by_ref((law,)))


class CompiledRun:
    """One run of the compiled loop: its named tuples, built once, and the loop's own entry point.

    Parameters
    ----------
    form, scratch : the model's compiled form and a per-run workspace (``dynamics.scratch(form)``).
    law : the torque law as :class:`~flexarm.inputs.laws.LawData`; feedback : its
        :class:`~flexarm.inputs.feedback.FeedbackData` for a closed loop (from
        :func:`~flexarm.inputs.laws.compile_closed_loop`), or None.
    method : a name of :data:`METHODS` or ``"auto"``; ``ratio``: the Rosenbrock/explicit step cost ratio of
        ``auto`` (inf: the explicit pair only); ``stiff``: ``auto``'s Rosenbrock method (Rodas4 or ROS34PW2).
    t_eval : output times, or None for every accepted step (``capacity`` rows per chunk).
    """

    def __init__(self, form, scratch, law, method: str, z0: NDArray, t0: float, *, rtol: float, atol: float,
                 max_step: float = np.inf, t_eval: NDArray | None = None, breaks: NDArray | None = None,
                 ratio: float = np.inf, capacity: int = 4096, stiff: str = "Rodas4",
                 feedback: FeedbackData | None = None) -> None:
        self.form, self.ws, self.law = form, scratch, law

        self.method = method_data(method, rtol, ratio, stiff)
        n = z0.size
        nj = form.kd.nj
        fb = no_feedback(nj) if feedback is None else feedback
        ns = n - 2 - fb.nz
        store = t_eval is None
        cap = capacity if store else int(np.asarray(t_eval).size)
        rodas = self.method.start == ROSENBROCK or self.method.auto
        m = n if rodas else 0
        mr = n - 2 - ns // 2 if rodas else 0  # the reduced stage matrix (v, x_c): see _stage_solve
        self.tol = Tolerances(rtol=float(rtol), atol=float(atol), max_step=float(max_step), store_steps=bool(store))
        self.buf = Buffers(
            t_eval=np.zeros(0) if store else np.ascontiguousarray(t_eval, dtype=float),
            breaks=np.zeros(0) if breaks is None else np.ascontiguousarray(breaks, dtype=float),
            Y=np.zeros((cap, n)), TT=np.zeros(cap), Tau=np.zeros((nj, cap)), K=np.zeros((16, n)), tmp=np.zeros((10, n)),
            Jz=np.zeros((m, m)), G=np.zeros((mr, mr)), piv=np.zeros(mr, np.int64),
            Jy=np.zeros((ns if rodas else 0, ns if rodas else 0)), Jtau=np.zeros((ns if rodas else 0, nj)),
            rate=np.zeros(nj), tau=np.zeros(nj), hold=np.zeros(nj), stack=np.zeros(lw.stack_size(law)),
            fm=np.zeros(fb.m0.size), fr=np.zeros(fb.r0.size), frd=np.zeros(fb.r0.size),
            fx=np.array(fb.x0 if fb.sample > 0 else np.zeros(0), dtype=float), fx2=np.zeros(fb.x0.size),
            sat=np.ones(nj), Tz=np.zeros((nj, n - 2)), fb=fb)
        s = np.zeros(len(STATS))
        s[S_T] = t0
        s[S_JAGE] = -1.0  # no Jacobian yet
        s[S_MARGIN] = s[S_MARGIN_MIN] = 1.0  # (the margin at the start: inside, checked by simulate)
        self.carry = Carry(z=np.array(z0, dtype=float), f=np.zeros(n), s=s)
        self._entry = None

    def advance(self, t1: float, max_steps: int) -> int:
        """Run the compiled loop towards ``t1`` for at most ``max_steps`` accepted steps; returns the status."""
        args = (float(t1), int(max_steps), self.method, self.tol, self.buf, self.carry, self.law, self.form, self.ws)
        if self._entry is not None:
            return self._entry(*args)
        status = advance(*args)  # compiles or loads, then keeps the compiled overload's own entry point
        self._entry = entry_point(advance, args)
        return status

    @property
    def parts(self) -> tuple:
        """(Buffers, Carry, form, scratch): what :func:`advance_batch` takes of each run."""
        return (self.buf, self.carry, self.form, self.ws)

    def torque(self, t: float, z: NDArray) -> NDArray:
        """The law's torques at (t, z) as the loop applies them (a sampled controller's held output included)."""
        torque_at(float(t), np.ascontiguousarray(z, dtype=float), self.law, self.buf)
        return self.buf.tau.copy()

    def restart(self) -> None:
        """The input changed (an environment's new action in ``buf.hold``): the next call takes the slope again."""
        self.carry.s[S_RESTART] = 1.0

    @property
    def k_out(self) -> int:
        """Outputs written so far (rows of Y)."""
        return int(self.carry.s[S_KOUT])

    def reset_outputs(self) -> None:
        """Start writing outputs at row 0 again (the previous rows were taken)."""
        self.carry.s[S_KOUT] = 0

    def stats(self) -> dict[str, float]:
        """The counters of the run by name (:data:`STATS`)."""
        return dict(zip(STATS, self.carry.s.tolist()))
