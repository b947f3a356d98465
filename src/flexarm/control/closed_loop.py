"""Closed-loop simulation of a design on a nonlinear plant (usually the full model), and step metrics.

The plant is any flexarm model; the controller reads the coordinates it was designed on by name
(θ_i, e_j_k and their rates), so a design on AIM(1 of 3) runs on a 10-mode plant whose other modes
it never sees (spillover). With an :class:`~flexarm.control.design.Observer` the controller sees
only measurements — encoders and strain gauges of the plant, through the plant's output map — and
integrates its observer alongside the plant.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..equations.model import DynamicsModel
from ..outputs import OutputMap
from ..simulation.monitor import RunMonitor
from ..simulation.result import FAILED, SimulationResult, build_result, state_labels
from ..simulation.simulate import _integrate
from .design import ControlError, Observer, StateFeedback

__all__ = ["simulate_closed_loop", "joint_reference", "step_metrics", "residual_amplitude", "settling_time", "vibration",
           "LINEAR_SENSORS"]

#: sensor types whose output is linear in (q, q̇): they are measured exactly through one matrix.
LINEAR_SENSORS = ("strain", "moment", "tip_deflection", "encoder")


def joint_reference(fb: StateFeedback, theta: Sequence[Callable[[float], float]],
                    omega: Sequence[Callable[[float], float]] | None = None) -> Callable[[float], NDArray]:
    """x_ref(t) in the design's state: the joint angles (and rates) of ``theta``, the modes at their operating values."""
    labels = fb.state_labels
    nj = len(theta)
    ji = [labels.index(f"theta_{i + 1}") for i in range(nj)]
    wi = [labels.index(f"omega_{i + 1}") for i in range(nj)]
    base = fb.x0.copy()

    def ref(t: float) -> NDArray:
        x = base.copy()
        for i in range(nj):
            x[ji[i]] = theta[i](t)
            if omega is not None:
                x[wi[i]] = omega[i](t)
        return x

    return ref


def _measurement_rows(omap: OutputMap, names: Sequence[str], nq: int, nj: int) -> tuple[NDArray, list]:
    """Rows of the measured outputs on (q, q̇) of the plant's full model, and the encoder quantization steps."""
    from ..analysis.linear import output_jacobian

    kinds = {c: s for s in omap.sensors for c in s.columns}
    for name in names:
        s = kinds.get(name)
        linear = name.startswith(("theta_", "omega_", "e_", "w_tip_", "M_root_")) or (s and s.type in LINEAR_SENSORS)
        if name not in omap.names or not linear:
            raise ControlError(f"measurement {name!r} is not allowed; expected joint angles or rates, modal "
                               f"coordinates, tip deflections, root moments or sensors of type {', '.join(LINEAR_SENSORS)}")
    G = output_jacobian(omap, list(names), np.zeros(nq), np.zeros(nq), np.zeros(nj))
    steps = [2 * np.pi / kinds[n].counts_per_rev if n in kinds and kinds[n].type == "encoder"
             and kinds[n].counts_per_rev else 0.0 for n in names]
    return G[:, : 2 * nq], steps


def simulate_closed_loop(
    plant: DynamicsModel,
    t_span: tuple[float, float],
    controller: StateFeedback,
    reference: Callable[[float], NDArray] | None = None,
    observer: Observer | None = None,
    y0: ArrayLike | None = None,
    t_eval: ArrayLike | None = None,
    outputs: OutputMap | None = None,
    rtol: float = 1e-7,
    atol: float = 1e-10,
    method: str = "LSODA",
    feedforward: Callable[[float], NDArray] | None = None,
    progress=False,
    quantize: bool = False,
) -> SimulationResult:
    """u = τ* + u_ff(t) − K (x − x_ref(t)) on ``plant``; x read from the plant, or estimated by ``observer``.

    The observer is continuous-time; ``quantize=True`` feeds it the encoders' quantized angles (a
    discontinuous right-hand side: the integrator then takes many small steps).

    Returns the plant's :class:`~flexarm.simulation.result.SimulationResult` (``tau`` the applied torques);
    ``attrs["observer"]`` holds the estimate δx̂ at the output times.
    """
    full = plant.full
    omap = outputs if outputs is not None else OutputMap(full)
    labels = state_labels(plant)
    missing = [s for s in controller.state_labels if s not in labels]
    if missing:
        raise ControlError(f"the plant {plant.describe()} has no coordinate {missing[0]!r} of the design")
    sel = np.array([labels.index(s) for s in controller.state_labels])
    ns, nj = plant.n_state, plant.n_joints
    K, x0, tau0 = controller.K, controller.x0, controller.tau0
    ref = reference or (lambda t: x0)
    ff = feedforward or (lambda t: 0.0)
    ev = plant.evaluator()
    y_start = np.zeros(ns) if y0 is None else np.asarray(y0, dtype=float).copy()
    if y0 is None:
        y_start[sel] = x0
    nx = 0
    if observer is not None:
        lm = observer.design
        A, B, L, Cm = lm.A, lm.B, observer.L, observer.Cm
        nx = A.shape[0]
        Gm, steps = _measurement_rows(omap, observer.measurements, full.n_q, nj)
        y_op = np.zeros(ns)
        y_op[sel] = x0
        m_op = Gm @ np.concatenate(plant.embed(y_op))  # the measurements at the operating point
        if not quantize:
            steps = [0.0] * len(steps)

        def measure(y):
            q, qd = plant.embed(y) if plant.slaved == "none" else plant.coordinates(y)
            m = Gm @ np.concatenate([q, qd])
            for k, h in enumerate(steps):
                if h:
                    m[k] = np.round(m[k] / h) * h
            return m

        x_start = y_start[sel] - x0  # the observer starts at the plant's (known) initial state

    trouble: list[str] = []

    def control(t, z):
        y = z[:ns]
        xhat = (x0 + z[ns : ns + nx]) if observer is not None else y[sel]
        return tau0 + ff(t) - K @ (xhat - ref(t))

    def fun(t, z):
        y = z[:ns]
        u = control(t, z)
        f, status = ev.rhs(y, u)
        if status < 0 or not np.all(np.isfinite(u)):
            trouble.append(f"the closed loop could not be evaluated at t = {t:.6g} s")
            return np.full(z.size, np.nan)
        parts = [f]
        if observer is not None:
            dx = z[ns : ns + nx]
            dm = measure(y) - m_op
            parts.append(A @ dx + B @ (u - tau0) + L @ (dm - Cm @ dx))
        theta, omega = plant.joints(y)
        parts.append([float(u @ omega), plant.dissipation_power(y)])
        return np.concatenate(parts)

    z0 = np.concatenate([y_start, x_start if observer is not None else np.zeros(0), [0.0, 0.0]])
    t0, t1 = float(t_span[0]), float(t_span[1])
    t_eval = None if t_eval is None else np.asarray(t_eval, dtype=float)
    monitor = RunMonitor(progress, f"closed loop, {plant.describe()}", t0, t1)
    margin_ev = plant.evaluator()

    def margin(t, z):
        m = margin_ev.margin(z[:ns], control(t, z))
        return m if np.isfinite(m) else 1.0

    sol, status, message, wall = _integrate(plant, fun, z0, (t0, t1), method, t_eval, rtol, atol, np.inf, monitor,
                                            margin)
    if trouble and status == FAILED:
        message = f"{trouble[0]}; {message}"
    Z = sol.y
    tau = np.array([control(tk, Z[:, k]) for k, tk in enumerate(sol.t)]).T.reshape(nj, sol.t.size)
    attrs = {"controller": "lqg" if observer is not None else "lqr", "design": controller.design.model,
             "rtol": rtol, "atol": atol}
    if observer is not None:
        attrs["observer"] = Z[ns : ns + nx].T.tolist()
    return build_result(plant, omap, sol.t, Z[:ns], tau, Z[-2], Z[-1], status=status, message=message,
                        nfev=sol.nfev, njev=sol.njev, nlu=sol.nlu, wall=wall, method=method, attrs=attrs,
                        deflection_limit=np.inf)


def residual_amplitude(t: NDArray, w: NDArray, after: float, trend: int = 3) -> float:
    """Largest |w − trend| for t ≥ ``after``: the vibration left once a move is over (a cubic trend removes the
    slow quasi-static deflection of a settling joint)."""
    mask = t >= after
    if np.count_nonzero(mask) < trend + 2:
        raise ControlError(f"after = {after:g} s leaves too few output times to measure the residual vibration")
    tt, ww = t[mask], w[mask]
    c = np.polynomial.polynomial.polyfit(tt - tt[0], ww, trend)
    return float(np.max(np.abs(ww - np.polynomial.polynomial.polyval(tt - tt[0], c))))


def step_metrics(t: NDArray, y: NDArray, final: float | None = None, threshold: float = 0.02) -> dict[str, float]:
    """Rise time (10–90 %), settling time (within ``threshold`` of the final value), overshoot (%) of a step
    response, through python-control's ``step_info``."""
    import control

    info = control.step_info(np.asarray(y), T=np.asarray(t), yfinal=final, SettlingTimeThreshold=threshold)
    return {"rise_time": float(info["RiseTime"]), "settling_time": float(info["SettlingTime"]),
            "overshoot_percent": float(info["Overshoot"]), "peak": float(info["Peak"])}


def settling_time(t: NDArray, w: NDArray, band: float) -> float:
    """The last time |w| is above ``band`` (the time after which it stays inside ±band)."""
    out = np.flatnonzero(np.abs(w) > band)
    return float(t[out[-1]]) if out.size else float(t[0])


def vibration(t: NDArray, w: NDArray, period: float) -> NDArray:
    """The oscillating part of ``w``: w minus its centred moving average over one ``period`` (s) of the mode.

    A slow, quasi-static deflection (the bending that follows the joints' acceleration) passes through
    the average, so what is left is the vibration at the mode's frequency (on a uniform time grid).
    """
    dt = float(np.mean(np.diff(t)))
    n = max(1, int(round(period / dt)))
    kernel = np.ones(n) / n
    pad = np.pad(w, (n, n), mode="edge")
    avg = np.convolve(pad, kernel, mode="same")[n:-n]
    return w - avg
