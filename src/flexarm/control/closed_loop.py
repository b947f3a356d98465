"""Closed-loop simulation of a design on a nonlinear plant (usually the full model), and step metrics.

The design becomes a :class:`~flexarm.inputs.feedback.LinearFeedback` (:func:`closed_loop_feedback`) that the
compiled integrators run with the plant (:func:`flexarm.simulation.simulate` with ``feedback=``): no Python
runs per step, and the result is the one :func:`~flexarm.simulation.simulate` returns.

The plant is any flexarm model; the controller reads the coordinates it was designed on by name
(θ_i, e_j_k and their rates), so a design on AIM(1 of 3) runs on a 10-mode plant whose other modes
it never sees (spillover). With an :class:`~flexarm.control.design.Observer` the controller sees
only measurements — encoders and strain gauges of the plant, through the plant's output map — and
integrates its observer alongside the plant.
"""

from __future__ import annotations

import dataclasses

from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..equations.model import DynamicsModel
from ..inputs.expr import Expression, ExpressionError, parse
from ..inputs.feedback import LinearFeedback
from ..inputs.torques import ExpressionTorque
from ..outputs import LINEAR_OUTPUTS, LINEAR_SENSORS, OutputMap, linear_outputs
from ..simulation.result import SimulationResult, state_labels
from ..simulation.simulate import simulate
from .design import ControlError, Observer, StateFeedback, measurement_refusal

__all__ = ["simulate_closed_loop", "closed_loop_feedback", "step_metrics", "residual_amplitude", "settling_time",
           "vibration", "LINEAR_SENSORS", "LINEAR_OUTPUTS"]


def _measurement_rows(plant: DynamicsModel, omap: OutputMap, names: Sequence[str]) -> tuple[NDArray, NDArray]:
    """Rows of the measured outputs on the plant's own state y, and the encoders' quantization steps (rad)."""
    from ..analysis.linear import output_jacobian

    full = plant.full
    kinds = {c: s for s in omap.sensors for c in s.columns}
    for name in names:
        if name not in omap.names or not linear_outputs([name], omap.sensors):
            raise ControlError(measurement_refusal(name))
    nq, nj = full.n_q, full.n_joints
    G = output_jacobian(omap, list(names), np.zeros(nq), np.zeros(nq), np.zeros(nj))[:, : 2 * nq]
    basis = np.eye(plant.n_state)
    E = np.column_stack([np.concatenate(plant.embed(basis[i])) for i in range(plant.n_state)])  # y → (q, q̇), linear
    steps = [2 * np.pi / kinds[n].counts_per_rev if n in kinds and kinds[n].type == "encoder"
             and kinds[n].counts_per_rev else 0.0 for n in names]
    return G @ E, np.asarray(steps)


def state_rows(plant: DynamicsModel, names: Sequence[str], whose: str) -> NDArray:
    """Rows of the plant's state holding the named coordinates of a design model (``whose``: the model, for the
    error), which a plant with more modes shares by name."""
    labels = state_labels(plant)
    missing = [s for s in names if s not in labels]
    if missing:
        raise ControlError(f"the plant {plant.describe()} has no coordinate {missing[0]!r} of {whose}")
    return np.array([labels.index(s) for s in names])


def closed_loop_feedback(
    plant: DynamicsModel,
    controller: StateFeedback,
    reference: Sequence[str | Expression] | None = None,
    observer: Observer | None = None,
    y0: NDArray | None = None,
    outputs: OutputMap | None = None,
    *,
    reference_rates: bool = False,
    sample_time: float = 0.0,
    quantize: bool = False,
    torque_limit: ArrayLike | None = None,
    discretization: str = "zoh",
) -> LinearFeedback:
    """The design as a :class:`~flexarm.inputs.feedback.LinearFeedback` on ``plant`` (see
    :func:`simulate_closed_loop` for the arguments); its reference channels are the joint angles (and rates)."""
    import control

    from .design import DISCRETIZATIONS

    if isinstance(sample_time, bool) or not (isinstance(sample_time, (int, float, np.integer, np.floating))
                                             and np.isfinite(sample_time) and sample_time >= 0):
        raise ControlError(f"sample_time = {sample_time!r} is not allowed; expected a number > 0 (s), or 0 "
                           "(continuous)")
    sample_time = float(sample_time)
    if discretization not in DISCRETIZATIONS:
        raise ControlError(f"discretization = {discretization!r} is not allowed; expected one of "
                           f"{', '.join(DISCRETIZATIONS)}")
    if isinstance(reference, (str, Expression)):  # (a string is one expression, not one per character)
        raise ControlError(f"reference = {reference!r} is not allowed; expected {plant.n_joints} joint-angle "
                           "expressions, one per joint")
    sel = state_rows(plant, controller.state_labels, "the design")
    ns, nj = plant.n_state, plant.n_joints
    K, x0 = controller.K, controller.x0
    dl = list(controller.state_labels)
    texts = list(reference) if reference is not None else [repr(float(x0[dl.index(f"theta_{i + 1}")]))
                                                           for i in range(nj)]
    if len(texts) != nj:
        raise ControlError(f"reference: expected {nj} joint-angle expressions (one per joint), got {len(texts)}")
    exprs = []
    for i, e in enumerate(texts):
        try:
            exprs.append(e if isinstance(e, Expression) else parse(str(e)))
        except ExpressionError as exc:
            raise ControlError(f"reference[{i}] (joint {i + 1}): {exc}") from None
    cols, chans = [], []
    for i in range(nj):
        cols.append(dl.index(f"theta_{i + 1}"))
        chans.append(exprs[i])
    if reference_rates:
        for i in range(nj):
            cols.append(dl.index(f"omega_{i + 1}"))
            chans.append(exprs[i].derivative())
    Kr = K[:, cols]
    r0 = x0[cols]
    y_start = np.zeros(ns) if y0 is None else np.asarray(y0, dtype=float)
    if observer is None:
        if quantize:
            raise ControlError("quantize = true needs an observer reading encoders; an LQR reads the plant's state")
        G, steps = np.eye(ns)[sel], np.zeros(sel.size)
        A, B, C, D, E, m0 = (np.zeros((0, 0)), np.zeros((0, sel.size)), np.zeros((nj, 0)), -K, np.zeros((0, len(cols))),
                             x0)
        xc0 = np.zeros(0)
    else:
        if plant.slaved != "none":
            raise ControlError(f"an observer's measurements are linear in a full or truncated plant's state; "
                               f"{plant.describe()} slaves coordinates the sensors see (use a Model or TGM plant)")
        omap = outputs if outputs is not None else OutputMap(plant.full)
        lm = observer.design
        G, steps = _measurement_rows(plant, omap, observer.measurements)
        # the measurements at the operating point are the plant's at rest there: its static deflection under
        # gravity (or a spin) included, which the design's coordinates alone miss (their offset had held an LQG
        # under gravity 1–8 mrad off its target)
        from ..analysis.linear import operating_point

        th = [x0[dl.index(f"theta_{i + 1}")] for i in range(nj)]
        om = [x0[dl.index(f"omega_{i + 1}")] for i in range(nj)]
        y_op, _ = operating_point(plant, th, om if any(om) else None)
        m0 = G @ y_op
        A = lm.A - lm.B @ K - observer.L @ observer.Cm
        B, C, D, E = observer.L, -K, np.zeros((nj, G.shape[0])), lm.B @ Kr
        xc0 = y_start[sel] - x0  # the observer starts at the plant's (known) initial state
    F = Kr
    if quantize and not sample_time > 0:
        raise ControlError("quantize = true needs a sampled controller (sample_time > 0): a continuous one would "
                           "see a discontinuous measurement")
    if sample_time > 0 and A.shape[0]:
        nm = B.shape[1]
        sysd = control.c2d(control.ss(A, np.hstack([B, E]), C, np.hstack([D, F])), sample_time, method=discretization)
        A, BE, C, DF = (np.asarray(m) for m in (sysd.A, sysd.B, sysd.C, sysd.D))
        B, E, D, F = BE[:, :nm], BE[:, nm:], DF[:, :nm], DF[:, nm:]
    limits = None
    if torque_limit is not None:
        try:
            lim = np.broadcast_to(np.asarray(torque_limit, dtype=float), (nj,))
        except (TypeError, ValueError):
            raise ControlError(f"torque_limit = {torque_limit!r} is not allowed; expected one limit > 0 (N m) for "
                               f"every joint, or {nj}") from None
        if not np.all(lim > 0):
            raise ControlError(f"torque_limit = {np.asarray(torque_limit).tolist()} is not allowed; expected "
                               "numbers > 0 (N m)")
        limits = (-lim, lim.copy())
    return LinearFeedback(A=A, B=B, C=C, D=D, E=E, F=F, G=G, m0=m0, reference=tuple(chans), r0=r0,
                          sample=float(sample_time), qstep=steps if quantize else None, limits=limits, x0=xc0)


def simulate_closed_loop(
    plant: DynamicsModel,
    t_span: tuple[float, float],
    controller: StateFeedback,
    reference: Sequence[str | Expression] | None = None,
    observer: Observer | None = None,
    y0: ArrayLike | None = None,
    t_eval: ArrayLike | None = None,
    outputs: OutputMap | None = None,
    rtol: float = 1e-7,
    atol: float = 1e-10,
    method: str = "auto",
    feedforward: Sequence[str | Expression] | None = None,
    progress=False,
    quantize: bool = False,
    *,
    reference_rates: bool = False,
    sample_time: float = 0.0,
    torque_limit: ArrayLike | None = None,
    discretization: str = "zoh",
    on_signal: str = "raise",
    time_limit: float | None = None,
) -> SimulationResult:
    """u = τ* + u_ff(t) − K (x − x_ref(t)) on ``plant``, on the compiled integrators of :func:`simulate`
    (``on_signal`` and ``time_limit`` as there).

    x is read from the plant (an LQR: the design's coordinates by name), or estimated by ``observer`` from the
    plant's measurements through its output map (an LQG). The controller is continuous, or sampled every
    ``sample_time`` seconds with a zero-order hold on its output (its matrices by python-control's ``c2d``
    with ``discretization``, default ``zoh``); the steps land on the sample instants.

    Parameters
    ----------
    reference : joint-angle references θ_ref,i(t) (expressions of t, rad); default the design's operating
        point. ``reference_rates``: also feed ω_ref = dθ_ref/dt (a move; a step's rate is zero).
    feedforward : torques u_ff(t) added (expressions of t, N m).
    quantize : the observer reads the encoders' quantized angles (sampled controllers only).
    torque_limit : |τ| limits per joint (N m) on the applied torque; the controller does not know of them.
    y0 : the plant's initial state (default: at rest at the design's operating point).

    Returns
    -------
    The plant's :class:`~flexarm.simulation.result.SimulationResult` (``tau`` the applied torques);
    ``attrs["observer"]`` holds a continuous observer's estimate δx̂ at the output times, an (nt, n_x̂) array.
    """
    omap = outputs if outputs is not None else OutputMap(plant.full)
    ns, nj = plant.n_state, plant.n_joints
    y_start = np.zeros(ns) if y0 is None else np.asarray(y0, dtype=float).copy()
    if y0 is None:  # (a design coordinate the plant lacks is named by state_rows)
        y_start[state_rows(plant, controller.state_labels, "the design")] = controller.x0
    lf = closed_loop_feedback(plant, controller, reference, observer, y_start, omap, reference_rates=reference_rates,
                              sample_time=sample_time, quantize=quantize, torque_limit=torque_limit,
                              discretization=discretization)
    if lf.sample > 0:  # the first sample at the run's start: the samples are t0 + k T
        lf = dataclasses.replace(lf, t0=float(t_span[0]))
    tau0 = controller.tau0
    if feedforward is None:
        inputs: Any = [float(v) for v in tau0]
    else:
        if len(feedforward) != nj:
            raise ControlError(f"feedforward: expected {nj} torque expressions, got {len(feedforward)}")
        inputs = ExpressionTorque([f"{float(tau0[i])!r} + ({f})" for i, f in enumerate(feedforward)])
    res = simulate(plant, t_span, inputs, y0=y_start, method=method, rtol=rtol, atol=atol, t_eval=t_eval,
                   progress=progress, outputs=omap, deflection_limit=np.inf, feedback=lf, on_signal=on_signal,
                   time_limit=time_limit)
    res.attrs.update({"controller": "lqg" if observer is not None else "lqr", "design": controller.design.model,
                      "sample_time": float(sample_time)})
    if observer is not None and "controller_state" in res.attrs:
        res.attrs["observer"] = res.attrs.pop("controller_state")
    return res


def residual_amplitude(t: NDArray, w: NDArray, after: float, trend: int = 3) -> float:
    """Largest |w − trend| for t ≥ ``after``: the vibration left once a move is over (a cubic trend removes the
    slow quasi-static deflection of a settling joint)."""
    mask = t >= after
    if np.count_nonzero(mask) < trend + 2:
        raise ControlError(f"after = {after:g} s leaves too few output times to measure the residual vibration")
    tt, ww = t[mask], w[mask]
    c = np.polynomial.polynomial.polyfit(tt - tt[0], ww, trend)
    return float(np.max(np.abs(ww - np.polynomial.polynomial.polyval(tt - tt[0], c))))


def step_metrics(t: NDArray, y: NDArray, final: float | None = None, threshold: float = 0.02
                 ) -> dict[str, float | str | None]:
    """Rise time (10–90 %), settling time (within ``threshold`` of the step), overshoot (%) of a step response
    from y[0] at t[0] to ``final`` (default y[-1]), through python-control's ``step_info`` on the change y − y[0]
    over the time since t[0]: a move from any angle, either way, at any start time. ``peak`` is the largest |y|.

    A run too short to tell (a response that has not reached 90 % of the step, or has not settled by the run's
    end) gives ``None`` for what cannot be measured and the ``reason``.
    """
    import control

    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    yf = float(y[-1]) if final is None else float(final)
    out: dict[str, float | str | None] = {"rise_time": None, "settling_time": None, "overshoot_percent": None,
                                          "peak": float(np.max(np.abs(y))) if y.size else None}
    step = yf - float(y[0]) if y.size else 0.0
    if t.size < 3 or step == 0.0:
        out["reason"] = f"{t.size} output times and a step of {step:g}: nothing to measure"
        return out
    reached = np.flatnonzero((y - y[0]) / step >= 0.9)
    if not reached.size:
        out["reason"] = f"the response had not reached 90 % of the step by the run's end (t = {t[-1]:g} s)"
        return out
    info = control.step_info(y - y[0], T=t - t[0], yfinal=step, SettlingTimeThreshold=threshold)
    out.update({"rise_time": float(info["RiseTime"]), "overshoot_percent": float(info["Overshoot"])})
    if abs(y[-1] - yf) > threshold * abs(step):
        of = f"the target ({yf:g})" if final is not None else f"the final value ({yf:g})"
        out["reason"] = (f"not settled within {threshold:.0%} of the step ({abs(step):g}) around {of} by the run's "
                         f"end (t = {t[-1]:g} s)")
    else:
        out["settling_time"] = float(info["SettlingTime"])
    return out


def settling_time(t: NDArray, w: NDArray, band: float, hold: float = 0.0) -> float | None:
    """The time after t[0] from which |w| stays inside ±``band``: the last output time it is outside (0 when it
    never is). ``None`` when it is still outside at the last defined (not NaN) output, not settled by the run's
    end, or when it has been inside for less than ``hold`` seconds there (too short to tell that it stays)."""
    t = np.asarray(t, dtype=float)
    a = np.abs(np.asarray(w, dtype=float))
    defined = np.flatnonzero(np.isfinite(a))
    out = np.flatnonzero(a > band)
    if not defined.size or out.size and out[-1] == defined[-1]:
        return None
    since = t[out[-1]] if out.size else t[defined[0]]
    if t[defined[-1]] - since < hold:
        return None
    return float(t[out[-1]] - t[0]) if out.size else 0.0


def vibration(t: NDArray, w: NDArray, period: float) -> NDArray:
    """The oscillating part of ``w``: w minus its centred moving average over one ``period`` (s) of the mode.

    A slow, quasi-static deflection (the bending that follows the joints' acceleration) passes through
    the average, so what is left is the vibration at the mode's frequency (on a uniform time grid). Within half
    a period of either end the centred window does not fit: there it is NaN.
    """
    w = np.asarray(w, dtype=float)
    v = np.full(w.shape, np.nan)
    if w.size < 2:  # (a run stopped at its start)
        return v
    dt = float(np.mean(np.diff(t)))
    n = max(1, int(round(period / dt)))
    if n > w.size:
        return v
    avg = np.convolve(w, np.ones(n) / n, mode="valid")  # avg[k]: the mean of w[k : k + n]
    lo = n // 2
    v[lo:lo + avg.size] = w[lo:lo + avg.size] - avg
    return v
