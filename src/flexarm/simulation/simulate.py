"""Forward simulation: ``simulate(model, t_span, inputs, ...)`` → :class:`SimulationResult`.

The contract follows :func:`scipy.integrate.solve_ivp`: ``t``, ``y`` (states × times), ``success``,
``message``, ``nfev``/``njev``/``nlu``. The state is y = (q, q̇) of the model; the result adds the
applied torques and the named outputs of the :class:`~flexarm.outputs.OutputMap` (computed once at
the end), with the energy balance (input work and damping losses integrated alongside the motion).
Ctrl-C or SIGTERM ends a run cleanly with what it has computed (:mod:`.monitor`).
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..equations import dynamics as dy
from ..equations.model import DynamicsModel, Model, ModelError
from ..outputs import OutputMap
from . import integrators as ig
from ..inputs import laws
from ..inputs.expr import Expression
from ..inputs.feedback import LinearFeedback, no_feedback, sample_times
from ..inputs.torques import ExpressionTorque
from .monitor import SIGNAL_POLICIES, Progress, RunMonitor, raise_if_stopped
from ..schema import DIVERGENCE_LIMIT, METHODS, SCIPY_METHODS, SMALL_DEFLECTION_LIMIT
from .result import FAILED, INTERRUPTED, SUCCESS, SimulationResult, build_result

__all__ = [
    "simulate",
    "SimulationResult",
    "initial_state",
    "SMALL_DEFLECTION_LIMIT",
    "SimulationError",
    "METHODS",
]

# SMALL_DEFLECTION_LIMIT (|w|/L above which the small-deflection model is not trusted: a warning) and
# DIVERGENCE_LIMIT (|w|/L at which a second-order run is stopped as diverged) come from flexarm.schema.
# METHODS (every name ``simulate`` takes: "auto", the compiled loops, scipy's) and SCIPY_METHODS (scipy's
# ``solve_ivp`` methods; any ``OdeSolver`` subclass may be passed too) come from the registry flexarm.schema.
#: stiffness ratio (fastest over slowest retained time scale) above which "auto" integrates implicitly.
STIFF_RATIO = 200.0
#: accepted steps per call of a compiled loop (between calls: progress, Ctrl-C).
CHUNK_STEPS = 500


class SimulationError(ValueError):
    """Bad simulation settings (method, tolerances, times, initial state)."""


def _as_torque_law(model: Model, inputs: Any) -> Callable[[float, NDArray, NDArray], NDArray]:
    """Normalize ``inputs`` to a function tau(t, theta, omega)."""
    n = model.n_joints
    if inputs is None:
        zero = np.zeros(n)
        return lambda t, th, om: zero
    if hasattr(inputs, "torque"):
        if getattr(inputs, "n", n) != n:
            raise SimulationError(f"inputs: torque law drives {inputs.n} joints; the arm has {n}")
        return inputs.torque
    if callable(inputs):
        def law(t, th, om):
            tau = np.asarray(inputs(t, th, om), dtype=float).reshape(-1)
            if tau.size != n:
                raise SimulationError(f"inputs: the torque function returned {tau.size} values; the arm has {n} joints")
            return tau
        return law
    try:
        arr = np.asarray(inputs, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        arr = np.full(1, np.nan)
    if arr.size != n or not np.all(np.isfinite(arr)):
        raise SimulationError(f"inputs = {inputs!r} is not allowed; expected {n} finite constant torques (N m), "
                              f"{n} expressions of t, a torque law or a function tau(t, theta, omega)")
    return lambda t, th, om: arr


def _compiled_torque(inputs: Any, n: int) -> Callable[[float, NDArray, NDArray], NDArray] | None:
    """τ(t, θ, ω) of ``inputs`` by the compiled torque law (:func:`flexarm.inputs.laws.torque`, what the compiled
    loops run) for what calls a law from Python (scipy's methods, inverse dynamics' prescribed motion), or None for
    a law that does not compile (a Python callable). One program of the law then serves every path, at a few µs a
    call where the Python evaluation of an expression takes tens."""
    from ..equations.model import entry_point

    try:
        data = laws.compile_law(inputs, n)
    except laws.LawError:
        return None
    stack, probe = np.zeros(laws.stack_size(data)), np.zeros(n)
    args = (0.0, probe, probe, data, stack, np.empty(n))
    laws.torque(*args)
    call = entry_point(laws.torque, args)

    def torque(t: float, theta: NDArray, omega: NDArray) -> NDArray:
        out = np.empty(n)
        call(float(t), np.ascontiguousarray(theta, dtype=float), np.ascontiguousarray(omega, dtype=float), data,
             stack, out)
        return out

    return torque


def initial_state(
    model: Model,
    theta: ArrayLike | None = None,
    omega: ArrayLike | None = None,
    modal: dict[int, ArrayLike] | None = None,
    deflection: dict[int, Callable[[NDArray], NDArray] | float] | None = None,
) -> NDArray:
    """Initial state y0 = (q, q̇) of ``model``.

    Parameters
    ----------
    theta, omega : joint angles (rad) and rates (rad/s), default zero.
    modal : {link (1-based): modal coordinates} set directly.
    deflection : {link (1-based): w0(x) or a constant}: a physical initial deflection projected on the
        modes in the mass inner product (tip body included), e_k = ∫ρ φ_k w0 + tip terms, which is the
        least-squares fit in kinetic-energy norm (seed 002 eq. 13 with mass weighting).

    For a reduced model the state is that of its full model restricted to the reduced model's own coordinates
    (:meth:`restrict`; an AIM's slaved coordinates then come from its manifold), as a scenario's is.
    """
    if model.full is not model:
        return model.restrict(initial_state(model.full, theta, omega, modal, deflection))
    nj = model.n_joints
    q = np.zeros(model.n_q)
    qd = np.zeros(model.n_q)
    flex = [ld.index + 1 for ld in model.flexible]

    def numbers(val, name: str) -> NDArray:
        try:
            arr = np.asarray(val, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            arr = np.array([np.nan])
        if not np.all(np.isfinite(arr)):
            raise SimulationError(f"{name} = {val!r} is not allowed; expected finite numbers")
        return arr

    def links(table, name: str) -> list:
        if table is None:
            return []
        if not isinstance(table, dict):
            raise SimulationError(f"initial.{name} = {table!r} is not allowed; expected {{link: value}} for links {flex}")
        out = []
        for link, val in table.items():
            try:
                ld = model.flexible_link(int(link))
            except (TypeError, ValueError, ModelError):
                raise SimulationError(f"initial.{name}: key {link!r} is not allowed; flexible links are {flex}") from None
            out.append((link, ld, val))
        return out

    for name, val, target in (("theta", theta, q), ("omega", omega, qd)):
        if val is None:
            continue
        arr = numbers(val, f"initial.{name}")
        if arr.size != nj:
            raise SimulationError(f"initial.{name} = {val!r} is not allowed; expected {nj} finite numbers")
        target[:nj] = arr
    for link, ld, e in links(modal, "modal"):
        arr = numbers(e, f"initial.modal[{link}]")
        if arr.size > ld.n_modes:
            raise SimulationError(
                f"initial.modal[{link}] = {e!r} is not allowed; expected at most {ld.n_modes} finite numbers"
            )
        q[ld.offset : ld.offset + arr.size] = arr
    for link, ld, w0 in links(deflection, "deflection"):
        bm = ld.modes
        if isinstance(w0, (int, float)) and not isinstance(w0, bool):
            fn = lambda x, c=float(w0): np.full_like(x, c)  # noqa: E731
        elif callable(w0):
            fn = w0
        else:
            raise SimulationError(f"initial.deflection[{link}] = {w0!r} is not allowed; expected a number or w0(x)")
        xq = bm.quadrature.x
        L = bm.length
        h = 1e-6 * L
        try:
            wq = np.broadcast_to(np.asarray(fn(xq), dtype=float), xq.shape)
            wL, wh = (float(np.asarray(fn(np.array([v])), dtype=float).reshape(-1)[0]) for v in (L, L - h))
        except (TypeError, ValueError) as exc:
            raise SimulationError(f"initial.deflection[{link}]: w0(x) must return one number per x ({exc})") from None
        sL = (wL - wh) / h
        if not (np.all(np.isfinite(wq)) and np.isfinite(wL) and np.isfinite(sL)):
            raise SimulationError(f"initial.deflection[{link}]: w0(x) is not finite on 0 <= x <= {L}")
        tip = bm.tip
        proj = bm.shape(xq) @ (bm.mass_per_length * bm.quadrature.w * wq)
        proj += bm.tip_value * (tip.mass * wL + tip.first_moment * sL)
        proj += bm.tip_slope * (tip.first_moment * wL + tip.inertia * sL)
        q[ld.modal] = np.linalg.solve(bm.integrals.gram_total, proj)
    return np.concatenate([q, qd])


def has_exact_jacobian(model: DynamicsModel) -> bool:
    """True for models whose ẏ has the exact complex-step Jacobian Rodas4 needs (full, TGM, post-processed
    AIM); a model slaved on a manifold has none."""
    return model.slaved == "none"


#: ``auto``'s stiff method is ROS34PW2 (one Jacobian for many steps) when 3 (n_state + n_joints) exceeds this: the
#: cost in evaluations of ẏ of a complex-step Jacobian with a column per state and joint, as RODAS4's was when
#: this was measured (its torque columns now come from M's factor), else RODAS4. Measured on the seed
#: arm's full model, a PD step of both joints (2 s): with 10 modes (78 evaluations) ROS34PW2 takes 0.26 s against
#: RODAS4's 0.49 s at rtol 1e-6 and 0.94 s against 1.46 s at 1e-8; with 3 modes (36) they tie at 1e-6 and RODAS4
#: is faster at 1e-8 (0.13 s against 0.17 s). With one Jacobian for up to 100 steps (``JACOBIAN_AGE``, was 25),
#: in one run: 10 modes 128 ms against 316 ms (1e-6), 472 ms against 945 ms (1e-8); 5 modes (48) 30 ms against
#: 47 ms and 121 ms against 144 ms, where ``auto`` still takes RODAS4; 3 modes 18 ms against 22 ms and 73 ms
#: against 70 ms.
W_METHOD_JACOBIAN = 60.0


def stiff_method(model: DynamicsModel) -> str:
    """The Rosenbrock method ``auto`` switches to for ``model`` (see :data:`W_METHOD_JACOBIAN`)."""
    return "ROS34PW2" if 3.0 * (model.n_state + model.n_joints) > W_METHOD_JACOBIAN else "Rodas4"


def switch_ratio(model: DynamicsModel, rtol: float) -> float:
    """Cost of one step of ``auto``'s Rosenbrock method over one step of the explicit pair it starts with, in
    evaluations of ẏ.

    A Rodas4 step takes 6 evaluations, a complex-step Jacobian (2 n_q complex evaluations, about 3 real ones
    each; its torque columns come from M's factor) and the LU of the (2 n_q + 2)² stage matrix (n³/3
    multiply–adds, against about 8 n_q² + Σ (10 N⁴ + 40 N²) of one evaluation, N the modes of a link); a
    ROS34PW2 step 4 evaluations, the LU and its share of a Jacobian kept for ``JACOBIAN_AGE`` steps (counted as
    3 (n_state + n_joints) evaluations, as this rule was measured with); an explicit step takes 12 (DOP853) or
    6 (RK45). Infinite when the model has no exact Jacobian (``auto`` stays explicit).
    """
    if not has_exact_jacobian(model):
        return float("inf")
    kd = model.form.kd
    n = model.n_state + 2
    modes = kd.ilink[:, 2]
    work = 8.0 * kd.nq**2 + float(np.sum(10.0 * modes.astype(float) ** 4 + 40.0 * modes.astype(float) ** 2))
    if kd.exact:
        work += float(np.sum(kd.xnode.shape[2] * modes * (16 + modes) * 4.0))
    if stiff_method(model) == "ROS34PW2":
        rosenbrock = 4.0 + 3.0 * (model.n_state + model.n_joints) / ig.JACOBIAN_AGE + n**3 / 3.0 / work
    else:
        rosenbrock = 6.0 + 3.0 * model.n_state + n**3 / 3.0 / work
    return rosenbrock / (12.0 if rtol < 1e-7 else 6.0)


def simulate(
    model: DynamicsModel,
    t_span: tuple[float, float] | Sequence[float],
    inputs: Any = None,
    y0: ArrayLike | None = None,
    method: Any = "auto",
    rtol: float = 1e-6,
    atol: float = 1e-9,
    t_eval: ArrayLike | None = None,
    max_step: float = np.inf,
    progress: Progress = False,
    deflection_limit: float = SMALL_DEFLECTION_LIMIT,
    jacobian: str = "analytic",
    outputs: OutputMap | None = None,
    on_signal: str = "raise",
    feedback: LinearFeedback | None = None,
    time_limit: float | None = None,
) -> SimulationResult:
    """Integrate the equations of motion of ``model``.

    Parameters
    ----------
    model : any flexarm model (full, TGM, AIM: the :class:`~flexarm.equations.model.DynamicsModel`
        protocol).
    t_span : (t0, t1) in seconds.
    inputs : None (no torque), constant torques (sequence of n_joints numbers), expressions of t (one string
        per joint, e.g. ``["0.412*step(5 - t)", "0"]``), a torque law with
        ``torque(t, theta, omega)`` (see :mod:`flexarm.inputs.torques`), or a callable of the same
        signature (a Python callable cannot run compiled: "auto" then uses scipy's RK45/Radau).
    y0 : initial state (q, q̇) — see :func:`initial_state`; default at rest at zero.
    method : "auto" (default: the compiled explicit pair, switching to a Rosenbrock method (Rodas4, or ROS34PW2
        for a model whose Jacobian is costly, :func:`stiff_method`) and back by cost; see
        :mod:`flexarm.simulation.integrators`); the compiled "RK45-compiled",
        "DOP853-compiled", "Rodas4", "ROS34PW2" (a W-method: one Jacobian serves many steps); scipy's RK45, DOP853, RK23, Radau, BDF, LSODA or an ``OdeSolver``
        subclass.
    rtol, atol : tolerances; t_eval : output times (default: the solver's steps).
    progress : False (default), True (a bar in a terminal, a line every few seconds otherwise),
        "bar" or "lines".
    deflection_limit : warn when max |w|/L exceeds it.
    jacobian : for scipy's Radau/BDF/LSODA, "analytic" (the model's exact Jacobian) or "fd" (scipy's
        finite differences).
    outputs : the output map (sensors, PD setpoint) for ``model.full``; default the built-in signals.
    on_signal : after Ctrl-C or SIGTERM stopped the run, "raise" (default) :class:`~.monitor.Interrupted` or
        :class:`~.monitor.Terminated` with the partial result as ``exc.result``, or "return" it. A signal in the
        run's last stretch finds it at its end: the result is complete, and ``attrs["stop_signal"]`` names the
        signal, raised or returned alike.
    feedback : a :class:`~flexarm.inputs.feedback.LinearFeedback` on the model's state added to ``inputs`` (a
        closed loop, compiled methods only; :func:`flexarm.control.simulate_closed_loop` builds it from a design).
    time_limit : seconds of wall time the integration may take; past them it stops at the step in progress and
        returns what it computed, failed, with the time reached (a sweep's cases; default no limit).

    Returns
    -------
    SimulationResult. A run that fails returns what it computed up to that moment with ``success = False``
    and the reason in ``message``; so does an interrupted one with ``on_signal="return"``.
    """
    if on_signal not in SIGNAL_POLICIES:
        raise SimulationError(f"on_signal = {on_signal!r} is not allowed; expected one of {', '.join(SIGNAL_POLICIES)}")
    if jacobian not in ("analytic", "fd"):
        raise SimulationError(f"jacobian = {jacobian!r} is not allowed; expected 'analytic' or 'fd'")
    if not (isinstance(max_step, (int, float)) and max_step > 0) or np.isnan(max_step):
        raise SimulationError(f"max_step = {max_step!r} is not allowed; expected a number > 0 (s) or inf")
    t0, t1, y0, t_eval = _check_settings(model, t_span, y0, method, rtol, atol, t_eval)
    _check_outputs(model, outputs)
    if isinstance(inputs, (list, tuple)) and any(isinstance(v, (str, Expression)) for v in inputs):
        try:  # expressions of t, one per joint (numbers allowed among them)
            inputs = ExpressionTorque(list(inputs))
        except ValueError as exc:
            raise SimulationError(f"inputs = {list(inputs)!r}: {exc}") from None
    law = _as_torque_law(model, inputs)
    law(t0, *model.joints(y0))  # a torque law of the wrong size fails here, before the integration
    if feedback is not None:
        _check_feedback(model, feedback, method)
    requested = method
    compiled = None
    if isinstance(method, str) and method not in SCIPY_METHODS:
        try:
            if feedback is None:
                compiled = laws.compile_law(inputs, model.n_joints)
            else:
                compiled, feedback_data = laws.compile_closed_loop(inputs, model.n_joints, feedback)
        except laws.LawError as exc:
            if method != "auto" or feedback is not None:
                raise SimulationError(f"method = {method!r}: {exc}") from None
            method = "Radau" if model.stiffness_ratio > STIFF_RATIO and has_exact_jacobian(model) else "RK45"
    if method in ig.ROSENBROCK_METHODS and not has_exact_jacobian(model):
        raise SimulationError(f"method = {method!r} is not allowed for {model.describe()}: its Jacobian is "
                              "available for full and TGM models; a slaved model is not stiff (use 'auto')")
    attrs = {"rtol": rtol, "atol": atol, "t_span": (t0, t1), "method_requested": _method_name(requested)}
    monitor = RunMonitor(progress, model.describe(), t0, t1, check_time_limit(time_limit))
    if isinstance(deflection_limit, bool) or not (isinstance(deflection_limit, (int, float, np.floating))
                                                  and deflection_limit > 0):
        raise SimulationError(f"deflection_limit = {deflection_limit!r} is not allowed; expected |w|/L > 0")
    finish = dict(outputs=outputs, deflection_limit=deflection_limit)
    if compiled is not None:
        res = _simulate_compiled(model, (t0, t1), inputs, compiled, y0, method, rtol, atol, t_eval, max_step,
                                 monitor, attrs, finish, feedback_data if feedback is not None else None)
    else:
        res = _simulate_scipy(model, (t0, t1), _compiled_torque(inputs, model.n_joints) or law, y0, method, rtol,
                              atol, t_eval, max_step, monitor, jacobian, attrs, finish)
    if monitor.stop_signal is not None and "stop_signal" not in res.attrs:
        res.attrs["stop_signal"] = monitor.stop_signal  # (it came in the last stretch: the run had reached its end)
    return raise_if_stopped(res, on_signal)


def _check_feedback(model: DynamicsModel, feedback: LinearFeedback, method: Any) -> None:
    if not isinstance(feedback, LinearFeedback):
        raise SimulationError(f"feedback = {feedback!r} is not allowed; expected a LinearFeedback")
    if not (isinstance(method, str) and method not in SCIPY_METHODS):
        raise SimulationError(f"method = {_method_name(method)!r} is not allowed with feedback; expected one of "
                              f"auto, {', '.join(ig.METHODS)} (closed loops run compiled)")
    if feedback.n_joints != model.n_joints or feedback.n_plant_states != model.n_state:
        raise SimulationError(f"the feedback reads {feedback.n_plant_states} states and drives {feedback.n_joints} "
                              f"joints; {model.describe()} has {model.n_state} states and {model.n_joints} joints")


def _check_outputs(model: DynamicsModel, outputs: OutputMap | None) -> None:
    if outputs is not None and (not isinstance(outputs, OutputMap) or outputs.model is not model.full):
        raise SimulationError("outputs must be an OutputMap of the simulated model's full model (model.full)")


def _method_name(method: Any) -> str:
    return method if isinstance(method, str) else getattr(method, "__name__", repr(method))


def _simulate_scipy(model, t_span, law, y0, method, rtol, atol, t_eval, max_step, monitor, jacobian, attrs,
                    finish):
    """solve_ivp over the compiled evaluation (one workspace for the run)."""
    ns = model.n_state
    ev = model.evaluator()
    trouble: list[str] = []

    def fun(t: float, z: NDArray) -> NDArray:
        y = z[:ns]
        theta, omega = model.joints(y)
        tau = np.asarray(law(t, theta, omega), dtype=float)
        if not all(map(math.isfinite, tau.tolist())):
            trouble.append(f"the torque law returned {tau.tolist()} at t = {t:.6g} s")
            return np.full(ns + 2, np.nan)
        dy_, status = ev.rhs(y, tau)
        if status < 0:
            trouble.append(f"{dy.STATUS.get(status, status)} at t = {t:.6g} s")
            return np.full(ns + 2, np.nan)
        out = np.empty(ns + 2)
        out[:ns] = dy_
        out[ns] = tau @ omega  # the input power τ·ω and the damping losses (W), integrated alongside
        out[ns + 1] = model.dissipation_power(y)
        return out

    jac = None
    if method in ("Radau", "BDF", "LSODA") and jacobian == "analytic":
        jac = _jacobian_function(model, ev, law, ns)
    t0, t1 = t_span
    sol, status, message, wall = _integrate(
        model, fun, np.concatenate([y0, [0.0, 0.0]]), (t0, t1), method, t_eval, rtol, atol, max_step,
        monitor, _margin_function(model, law), jac,
    )
    if trouble and status == FAILED:
        message = f"{trouble[0]}; {message}"
    if status == INTERRUPTED:
        attrs = {**attrs, "stop_signal": monitor.stop_signal}
    z = sol.y
    tau = np.zeros((model.n_joints, sol.t.size))
    with np.errstate(all="ignore"):
        for k in range(sol.t.size):
            if np.all(np.isfinite(z[:ns, k])):
                tau[:, k] = law(sol.t[k], *model.joints(z[:ns, k]))
    return build_result(model, finish["outputs"], sol.t, z[:ns], tau, z[ns], z[ns + 1], status=status,
                        message=message, nfev=sol.nfev, njev=sol.njev, nlu=sol.nlu, wall=wall,
                        method=_method_name(method), attrs=attrs, deflection_limit=finish["deflection_limit"])


def _simulate_compiled(model, t_span, inputs, law, y0, method, rtol, atol, t_eval, max_step, monitor, attrs,
                       finish, feedback=None):
    """The compiled loop over the model's form; progress and stop requests between chunks.

    ``feedback`` (:class:`~flexarm.inputs.feedback.FeedbackData`, or None) closes the loop: a continuous controller's states are
    integrated after the model's (``attrs["controller_state"]`` at the output times), a sampled one's sample
    instants are breakpoints of the run.
    """
    t0, t1 = t_span
    form = model.form
    ns, nj = model.n_state, model.n_joints
    fb = no_feedback(model.n_joints) if feedback is None else feedback
    nz = fb.nz
    store_steps = t_eval is None
    breaks = laws.breakpoints(inputs, t0, t1)
    if fb.sample > 0:
        breaks = np.union1d(breaks, sample_times(fb.sample, fb.t0, t1))
        breaks = breaks[(breaks > t0) & (breaks < t1)]
    z0 = np.concatenate([y0, fb.x0 if nz else np.zeros(0), [0.0, 0.0]])
    stiff = stiff_method(model)
    run = ig.CompiledRun(form, dy.scratch(form), law, method, z0, t0, rtol=rtol, atol=atol,
                         max_step=float(max_step), t_eval=t_eval, breaks=breaks, ratio=switch_ratio(model, rtol),
                         stiff=stiff, feedback=feedback)
    buf = run.buf
    chunks: list[tuple[NDArray, NDArray, NDArray]] = []
    k = 0
    te = buf.t_eval
    z0 = run.carry.z.copy()
    if store_steps:
        k = 1
    else:
        while k < te.size and te[k] <= t0:
            k += 1
    run.carry.s[ig.S_KOUT] = k
    with monitor:
        load = time.perf_counter()
        status = run.advance(t1, 0)  # loads the compiled loop (from numba's cache) and takes the first slope and step
        start = time.perf_counter()
        load = start - load
        tau0 = run.torque(t0, z0)  # (after the first call: a sampled controller has taken its first sample)
        for i in range(k):
            buf.TT[i], buf.Y[i], buf.Tau[:, i] = (t0 if store_steps else te[i]), z0, tau0
        monitor.start_clock()  # (a time limit is the integration's, not the loading's)
        while (status == 0 or status == 1) and not monitor.stopped:
            status = run.advance(t1, CHUNK_STEPS)
            monitor.update(run.carry.s[ig.S_T])
            if status != 1:
                break
            if store_steps and run.k_out >= buf.TT.size:
                k = run.k_out
                chunks.append((buf.TT[:k].copy(), buf.Y[:k].copy(), buf.Tau[:, :k].copy()))
                run.reset_outputs()
        wall = time.perf_counter() - start
    k = run.k_out
    chunks.append((buf.TT[:k].copy(), buf.Y[:k].copy(), buf.Tau[:, :k].copy()))
    TT = np.concatenate([c[0] for c in chunks])
    Y = np.concatenate([c[1] for c in chunks], axis=0).T
    Tau = np.concatenate([c[2] for c in chunks], axis=1)
    st = run.stats()
    t_reached = float(st["t"])
    ran = method if method != "auto" else ("DOP853-compiled" if run.method.explicit else "RK45-compiled")
    if method == "auto" and st["switches"] > 0:
        ran = f"{ran} + {stiff}"
    if status == 0:
        code, message = SUCCESS, "The solver successfully reached the end of the integration interval."
    elif monitor.timed_out and status == 1:
        code, message = FAILED, _timed_out(monitor, t_reached)
    elif monitor.stopped and status == 1:
        code, message = INTERRUPTED, f"interrupted at t = {t_reached:.6g} s ({monitor.stop_signal})"
    elif status == 2:
        code = FAILED
        message = (f"diverged at t = {t_reached:.6g} s: {_DIVERGED[form.kd.exact]} "
                   "(kernel.divergence_margin; docs/conventions.md)")
    else:
        code = FAILED
        message = f"{ran} failed at t = {t_reached:.6g} s: {ig.status_text(status)}"
        bad = _bad_torque(inputs, model, run.carry.z[:ns], t_reached) if not fb.active else ""
        if bad:
            message = f"{bad}; {message}"
    ws = run.ws
    attrs = {**attrs, "steps": int(st["steps"]), "load_s": load, "newton_iterations": int(ws.stats[dy.STAT_STEPS]),
             "newton_jacobians": int(ws.stats[dy.STAT_JACOBIANS]), "method_switches": int(st["switches"]),
             "rodas_steps": int(st["rodas_steps_total"])}
    if not form.kd.exact:  # the largest tip |w|/L at the accepted steps, which output rows may miss
        # (clamped at 1: a diverging run's last trial step lies past the stop located where the margin crossed 0)
        attrs["tip_deflection_ratio_steps"] = min(1.0, max(0.0, 1.0 - float(st["margin_min"])))
    if code == INTERRUPTED:
        attrs["stop_signal"] = monitor.stop_signal
    if fb.active:
        attrs["samples"] = int(st["samples"])
        if nz:
            attrs["controller_state"] = np.ascontiguousarray(Y[ns:ns + nz].T)
    return build_result(model, finish["outputs"], TT, Y[:ns], Tau, Y[ns + nz], Y[ns + nz + 1], status=code,
                        message=message,
                        nfev=int(st["nfev"]), njev=int(st["njev"]), nlu=int(st["nlu"]), wall=wall, method=ran,
                        attrs=attrs, deflection_limit=finish["deflection_limit"])


#: what a divergence means, for the second-order (False) and the exact beam (True).
_DIVERGED = {False: f"a tip deflection reached {DIVERGENCE_LIMIT:g}×L (far outside the small-deflection model)",
             True: "a slope angle turned by more than the quadrature panels resolve"}


def _bad_torque(inputs, model, y, t: float) -> str:
    """'the torque law returned [...] at t = ...' when the law is not finite where a compiled run stopped."""
    try:
        tau = np.asarray(_as_torque_law(model, inputs)(t, *model.joints(y)), dtype=float)
    except Exception:  # noqa: BLE001 - only a diagnostic
        return ""
    return "" if np.all(np.isfinite(tau)) else f"the torque law returned {tau.tolist()} at t = {t:.6g} s"


def _is_ode_solver(cls: type) -> bool:
    """Whether ``cls`` is a subclass of scipy's OdeSolver (scipy.integrate is imported only for one that may be)."""
    if not any(c.__module__.startswith("scipy.integrate") for c in cls.__mro__):
        return False
    from scipy.integrate import OdeSolver

    return issubclass(cls, OdeSolver)


def _check_settings(model, t_span, y0, method, rtol, atol, t_eval):
    """Validate the integration settings shared by forward and inverse dynamics; returns (t0, t1, y0, t_eval)."""
    if not (method in METHODS or (isinstance(method, type) and _is_ode_solver(method))):
        raise SimulationError(f"method = {method!r} is not allowed; expected one of {', '.join(METHODS)} "
                              "or an OdeSolver subclass")
    for name, v in (("rtol", rtol), ("atol", atol)):
        if isinstance(v, bool) or not (isinstance(v, (int, float, np.integer, np.floating)) and np.isfinite(v)
                                       and 0 < v < 1):
            raise SimulationError(f"{name} = {v!r} is not allowed; expected a number in (0, 1)")
    try:
        t0, t1 = (float(v) for v in t_span)
    except (TypeError, ValueError):
        raise SimulationError(f"t_span = {t_span!r} is not allowed; expected (t0, t1)") from None
    if not (np.isfinite(t0) and np.isfinite(t1) and t1 > t0):
        raise SimulationError(f"t_span = {t_span!r} is not allowed; expected finite t0 < t1")
    ns = model.n_state
    y0 = np.zeros(ns) if y0 is None else np.asarray(y0, dtype=float).reshape(-1)
    if y0.shape != (ns,):
        raise SimulationError(f"y0 has shape {y0.shape}; expected {ns} finite numbers (q, q̇)")
    if not np.all(np.isfinite(y0)):
        bad = [int(i) for i in np.flatnonzero(~np.isfinite(y0))]
        raise SimulationError(f"y0 has non-finite entries at {bad[:5]}{' …' if len(bad) > 5 else ''}; expected "
                              f"{ns} finite numbers (q, q̇)")
    if t_eval is not None:
        t_eval = np.asarray(t_eval, dtype=float)
        if (t_eval.ndim != 1 or t_eval.size == 0 or not np.all(np.isfinite(t_eval))
                or np.any(np.diff(t_eval) <= 0) or t_eval[0] < t0 or t_eval[-1] > t1):
            raise SimulationError("t_eval must be a non-empty, increasing array of times inside t_span")
    margin = model.divergence_margin(y0) if model.flexible else 1.0
    if not margin > 0.0:
        raise SimulationError(f"the initial state (y0) is outside the range the model describes: "
                              f"{_DIVERGED[model.form.kd.exact]}; start inside it ([initial] deflection or modal "
                              "coordinates; docs/conventions.md)")
    return t0, t1, y0, t_eval


def _jacobian_function(model, ev, law, ns: int):
    """∂ż/∂z of the simulated system z = (y, W_in, W_diss) from the model's exact Jacobian and the torque law.

    The law's dependence on (θ, ω) (a PD controller) is differenced (it is cheap).
    """
    nj = model.n_joints
    nq = ns // 2
    D = model.D

    def jac(t: float, z: NDArray) -> NDArray:
        y = z[:ns]
        theta, omega = model.joints(y)
        tau = np.asarray(law(t, theta, omega), dtype=float)
        if not (np.all(np.isfinite(tau)) and np.all(np.isfinite(y))):
            return np.full((ns + 2, ns + 2), np.nan)
        Jy, Jtau, status = ev.jacobian(y, tau)
        if status < 0:
            return np.full((ns + 2, ns + 2), np.nan)
        Atau = Jtau[nq:]
        dtau = np.zeros((nj, ns))
        for k, (vec, col0) in enumerate(((theta, 0), (omega, nq))):
            for j in range(nj):
                h = 1e-7 * max(1.0, abs(vec[j]))
                th, om = theta.copy(), omega.copy()
                (th if k == 0 else om)[j] += h
                tp = np.asarray(law(t, th, om), dtype=float)
                (th if k == 0 else om)[j] -= 2 * h
                tm = np.asarray(law(t, th, om), dtype=float)
                dtau[:, col0 + j] = (tp - tm) / (2 * h)
        out = np.zeros((ns + 2, ns + 2))
        out[:ns, :ns] = Jy
        if np.any(dtau):
            out[nq:ns, :ns] += Atau @ dtau
        out[ns, :ns] = omega @ dtau
        out[ns, nq : nq + nj] += tau
        out[ns + 1, nq:ns] = (D + D.T) @ y[nq:]
        return out

    return jac


def _margin_function(model: DynamicsModel, law) -> Callable[[float, NDArray], float]:
    """margin(t, z): the kernel's divergence margin of the state z[:n_state] under the law's torques (its own
    workspace), for scipy's event."""
    ev = model.evaluator()
    ns = model.n_state

    def margin(t: float, z: NDArray) -> float:
        y = z[:ns]
        with np.errstate(all="ignore"):
            tau = np.asarray(law(t, *model.joints(y)), dtype=float)
        m = ev.margin(y, tau) if np.all(np.isfinite(tau)) else float("nan")
        return m if np.isfinite(m) else 1.0  # a failed evaluation is the solver's to report

    return margin


def check_time_limit(time_limit: Any) -> float | None:
    """``time_limit`` (s of wall time, or None) checked."""
    if time_limit is not None and (isinstance(time_limit, bool) or not isinstance(time_limit, (int, float, np.floating))
                                   or not (np.isfinite(time_limit) and time_limit > 0)):
        raise SimulationError(f"time_limit = {time_limit!r} is not allowed; expected seconds of wall time > 0")
    return None if time_limit is None else float(time_limit)


def _timed_out(monitor: RunMonitor, t: float) -> str:
    return (f"stopped at t = {t:.6g} s: its time limit of {monitor.time_limit:g} s of wall time ran out (a stiff or "
            "nearly singular arm takes steps too small to finish)")


def _integrate(model, fun, z0, t_span, method, t_eval, rtol, atol, max_step, monitor, margin, jac=None):
    """solve_ivp with a divergence event and a stop event (Ctrl-C, SIGTERM); returns (sol, status, message, wall).

    A stop request ends the run at the end of the step in progress: the stop event's function is 1
    until then, and t_stop − t once a signal arrives (zero at the step that sees it).
    """
    from scipy.integrate import solve_ivp  # (here: scipy.integrate's import takes 0.4 s, and the compiled runs
    #                                        do not need it)

    t0, t1 = t_span
    stop_at = [None]

    def diverged(t: float, z: NDArray) -> float:
        return margin(t, z)

    def interrupted(t: float, z: NDArray) -> float:
        if monitor.stopped and stop_at[0] is None:
            stop_at[0] = t
        return 1.0 if stop_at[0] is None else stop_at[0] - t

    diverged.terminal = True  # type: ignore[attr-defined]
    interrupted.terminal = True  # type: ignore[attr-defined]
    events = [interrupted] + ([diverged] if model.flexible else [])
    last = [t0]

    def watched(t, z):
        if t > last[0] + 1e-3 * (t1 - t0):
            monitor.update(t)
            last[0] = t
        return fun(t, z)

    with monitor:
        start = time.perf_counter()
        with np.errstate(all="ignore"):
            extra = {"jac": jac} if jac is not None else {}
            try:
                sol = solve_ivp(watched, (t0, t1), z0, method=method, t_eval=t_eval, rtol=rtol, atol=atol,
                                max_step=max_step, events=events, **extra)
            except SimulationError:
                raise
            except (ValueError, np.linalg.LinAlgError) as exc:  # e.g. a non-finite Newton matrix
                from scipy.integrate._ivp.ivp import OdeResult

                sol = OdeResult(t=np.zeros(0), y=np.zeros((z0.size, 0)), status=-1, success=False,
                                message=f"the solver stopped: {exc}", nfev=0, njev=0, nlu=0, t_events=None)
        wall = time.perf_counter() - start
    sol.t = np.asarray(sol.t, dtype=float)
    sol.y = np.asarray(sol.y, dtype=float).reshape(z0.size, sol.t.size)
    status, message = (SUCCESS if sol.success else FAILED), str(sol.message)
    if sol.status == 1 and len(sol.t_events[0]) and monitor.timed_out:
        status, message = FAILED, _timed_out(monitor, float(sol.t_events[0][0]))
    elif sol.status == 1 and len(sol.t_events[0]):
        status, message = INTERRUPTED, f"interrupted at t = {float(sol.t_events[0][0]):.6g} s ({monitor.stop_signal})"
    elif sol.status == 1:
        tev = float(sol.t_events[1][0])
        status = FAILED
        message = (f"diverged at t = {tev:.6g} s: {_DIVERGED[model.form.kd.exact]} "
                   "(kernel.divergence_margin; docs/conventions.md)")
    elif not sol.success:
        message = f"{method} failed at t = {float(sol.t[-1]) if sol.t.size else t0:.6g} s: {sol.message}"
    return sol, status, message, wall
