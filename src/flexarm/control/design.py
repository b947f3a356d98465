"""Controllers designed on a linear model (often a reduced one) through python-control.

- :func:`lqr` — full-state linear-quadratic regulator u = τ* − K (x − x_ref), with the state weight
  built from named outputs (tip deflection, joint angles) as Q = Cᵀ W C + ε I;
- :func:`kalman` — a steady-state Kalman observer from named measurements (encoders, strain gauges);
- :func:`pd_for_bandwidth` — joint PD gains whose joint bandwidth equals a given one (the fair
  comparison for an LQR);
- :func:`bandwidth` — the −3 dB bandwidth of θ_ref,i → θ_i of a closed loop.

A design is data (:class:`StateFeedback`, :class:`Observer`): matrices with the names of the
coordinates they act on, so that the closed-loop simulation (:mod:`.closed_loop`) reads those
coordinates from a plant with more modes.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from ..analysis.linear import LinearModel, linearize

__all__ = ["Design", "DESIGN_FORMAT", "gain_units", "state_unit", "StateFeedback", "Observer", "lqr", "kalman", "bandwidth", "pd_for_bandwidth", "pd_equal_bandwidth",
           "closed_loop_poles", "ControlError"]


class ControlError(ValueError):
    """Bad weights, measurements or design settings."""


#: python-control's ``c2d`` methods for a state-space observer ('matched' is for transfer functions only)
DISCRETIZATIONS = ("zoh", "foh", "tustin", "bilinear", "euler", "backward_diff")


@dataclass(frozen=True)
class StateFeedback:
    """u = τ* − K (x − x_ref): K over the design model's state ``state_labels`` (θ, e, θ̇, ė)."""

    K: NDArray
    state_labels: tuple[str, ...]
    x0: NDArray  # the operating point's state (design coordinates)
    tau0: NDArray  # the torques that hold it (N m)
    design: LinearModel
    poles: NDArray  # closed-loop poles of the design model
    regularized: bool = False  # Q had 1e-9 of its largest diagonal added on every state (see lqr)

    @functools.cached_property
    def joint_bandwidth_hz(self) -> tuple[float, ...]:
        """The bandwidth (Hz) of θ_ref → θ of every joint on the design model (:func:`lqr_joint_bandwidth`),
        computed once: a robustness sweep runs one design on many plants."""
        joints = sum(1 for s in self.state_labels if s.startswith("theta_"))
        return tuple(lqr_joint_bandwidth(self, j + 1) for j in range(joints))


@dataclass(frozen=True)
class Observer:
    """δx̂̇ = A δx̂ + B δu + L (δm − C_m δx̂): a Kalman observer on the design model from ``measurements``."""

    L: NDArray
    Cm: NDArray
    measurements: tuple[str, ...]
    m0: NDArray  # the measurements at the operating point
    design: LinearModel
    poles: NDArray  # observer poles (eigenvalues of A − L C_m)


def _weights(lm: LinearModel, weights: Mapping[str, float], regularize: bool = True) -> NDArray:
    """Q = Σ w_k c_kᵀ c_k over named outputs (their rows of C) or states, + 1e-9 of the largest diagonal on every
    state with ``regularize``."""
    n = lm.A.shape[0]
    Q = np.zeros((n, n))
    for name, w in weights.items():
        if name in lm.output_labels:
            c = lm.C[lm.output_labels.index(name)]
        elif name in lm.state_labels:
            c = np.eye(n)[lm.state_labels.index(name)]
        else:
            raise ControlError(f"weights: {name!r} is neither an output nor a state; expected one of "
                               f"{', '.join(dict.fromkeys(lm.output_labels + lm.state_labels))}")
        if not (np.isfinite(w) and w >= 0):
            raise ControlError(f"weights.{name} = {w!r} is not allowed; expected a number >= 0")
        Q += w * np.outer(c, c)
    return Q + 1e-9 * max(float(np.max(np.diag(Q))), 1.0) * np.eye(n) if regularize else Q


def lqr(lm: LinearModel, weights: Mapping[str, float], r: float | Sequence[float] = 1.0) -> StateFeedback:
    """The LQR of ``lm`` for the output weights ``weights`` ({output: weight}) and torque weight(s) ``r``.

    The cost is ∫ Σ w_k y_k² + Σ r_i u_i² dt over deviations from the operating point, Q = Σ w_k c_kᵀ c_k exactly;
    only when that Q leaves the Riccati equation without a stabilizing solution (a mode that neither decays nor
    is weighted) is 1e-9 of its largest diagonal added on every state (``StateFeedback.regularized``).
    """
    import control

    nu = lm.B.shape[1]
    if nu == 0:
        raise ControlError(f"the design model has no inputs (joints = {lm.joints!r}: no joint torque acts on its "
                           "states); an LQR of the joint torques needs a linearization with joints='free' or PD gains")
    try:
        R = np.diag(np.broadcast_to(np.asarray(r, dtype=float), (nu,)))
    except (TypeError, ValueError):
        R = np.full((nu, nu), np.nan)
    if not np.all(np.isfinite(np.diag(R))) or np.any(np.diag(R) <= 0):
        raise ControlError(f"r = {r!r} is not allowed; expected one torque weight > 0 for every joint, or {nu}")
    Q = _weights(lm, weights, regularize=False)  # (an unknown name is refused here, not as a Riccati failure)

    def solve(Q):
        K, _, E = control.lqr(lm.A, lm.B, Q, R)
        E = np.asarray(E)
        if not np.all(E.real < -1e-9 * max(1.0, float(np.max(np.abs(E))))):  # (a solver may return poles at 0)
            raise ControlError(f"closed-loop poles up to Re = {float(np.max(E.real)):.3g} 1/s: not stabilizing")
        return K, E

    regularized = False
    try:
        try:
            K, E = solve(Q)
        except Exception:  # noqa: BLE001 - the same Q with every state weighted a little
            K, E = solve(_weights(lm, weights))
            regularized = True
    except Exception as exc:  # noqa: BLE001 - scipy's and python-control's Riccati failures, said as what failed
        raise ControlError(f"the LQR's Riccati equation has no stabilizing solution for weights {dict(weights)!r} "
                           f"({' '.join(str(exc).split()) or type(exc).__name__}): the design model's modes that do "
                           "not decay by themselves (a joint's rigid motion, undamped vibration) must all be "
                           "weighted and controllable") from None
    x0 = np.concatenate([lm.q0[_own_index(lm)], np.zeros(len(lm.coordinates))])
    return StateFeedback(K=np.asarray(K), state_labels=lm.state_labels, x0=x0, tau0=lm.tau.copy(), design=lm,
                         poles=np.asarray(E), regularized=regularized)


def _own_index(lm: LinearModel) -> NDArray:
    """Where the linear model's coordinates sit in its model's own coordinates (clamped joints removed)."""
    nj = lm.theta.size
    return np.arange(lm.q0.size)[nj:] if lm.joints == "clamped" else np.arange(lm.q0.size)


def measurement_refusal(name: str) -> str:
    """Why ``name`` cannot be an observer's measurement: it is not an output linear in the state."""
    from ..outputs import LINEAR_SENSORS

    return (f"measurement {name!r} is not allowed; expected joint angles or rates, modal coordinates, tip "
            f"deflections, root moments or sensors of type {', '.join(LINEAR_SENSORS)} (outputs linear in the state, "
            "which the observer reads through one matrix)")


#: an observer whose slowest pole's real part is above −OBSERVER_POLE_FLOOR·max(1, |λ|max) (s⁻¹) does not converge.
OBSERVER_POLE_FLOOR = 1e-9


def _steady_kalman(A: NDArray, C: NDArray, W: NDArray, R: NDArray) -> tuple[NDArray, NDArray]:
    """The steady-state Kalman gain L and the observer's poles for ẋ = A x + w, y = C x + v (covariances W and a
    diagonal R), by python-control's ``lqe`` on the measurements divided by their noise's standard deviations.

    The scaled problem (C̃ = R^-½ C, R̃ = I, L = L̃ R^-½) has the same solution and is far better conditioned: an
    encoder's variance of 2e-7 rad² beside a gauge's 1e-12 had put 1e12 into R⁻¹, and under gravity at θ = (0, 0),
    where the seed arm's AIM(1 of 3) has an eigenvalue at 0, the Schur reordering of the unscaled problem then
    failed or not by the rounding of W alone.
    """
    import control

    s = np.sqrt(np.diag(R))
    L, _, E = control.lqe(A, np.eye(A.shape[0]), C / s[:, None], W, np.eye(s.size))
    L, E = np.asarray(L) / s[None, :], np.asarray(E)
    # a mode the measurements do not see keeps its pole: at 0 for a joint's rigid motion without gravity, where
    # the solve may return a gain of 1e6 and a pole at 0 rather than fail
    if not np.max(E.real) < -OBSERVER_POLE_FLOOR * max(1.0, float(np.max(np.abs(E)))):
        raise ValueError(f"the observer's slowest pole is at {complex(E[np.argmax(E.real)]):.3g} s⁻¹: it does not "
                         "converge")
    return L, E


def kalman(lm: LinearModel, measurements: Sequence[str], noise: Mapping[str, float], process: float = 1.0
           ) -> Observer:
    """A steady-state Kalman observer from ``measurements`` (output names) with their noise variances ``noise``.

    The measurements must be outputs linear in the state (``lm.linear_outputs``), as the closed loop reads them;
    a tip's position is linear only about the design point. Process noise enters with the torques (variance
    ``process``, N² m²).
    """
    missing = [m for m in measurements if m not in lm.output_labels]
    if missing or not measurements:
        raise ControlError(f"measurements {missing or list(measurements)!r} are not allowed; expected outputs of "
                           f"{', '.join(lm.output_labels)}")
    if lm.linear_outputs is not None:
        for m in measurements:
            if m not in lm.linear_outputs:
                raise ControlError(measurement_refusal(m))
    unvalued = [m for m in measurements if m not in noise]
    if unvalued:
        raise ControlError(f"noise: no variance for {unvalued[0]!r}; expected one per measurement "
                           f"{', '.join(measurements)}")
    bad = {m: noise[m] for m in measurements if not (np.isfinite(float(noise[m])) and float(noise[m]) > 0)}
    if bad or not (np.isfinite(process) and process > 0):
        raise ControlError(f"noise = {dict(noise)!r}, process = {process!r} are not allowed; expected variances > 0")
    idx = [lm.output_labels.index(m) for m in measurements]
    Cm = lm.C[idx]
    RN = np.diag([float(noise[m]) for m in measurements])
    # the process noise B Q Bᵀ on the state, made exactly symmetric: python-control refuses one that rounding
    # leaves 2e-16 off (as B Q Bᵀ with gravity's B is)
    W = process * (lm.B @ lm.B.T)
    W = 0.5 * (W + W.T)
    try:
        L, E = _steady_kalman(lm.A, Cm, W, RN)
    except Exception as exc:  # noqa: BLE001 - as in lqr
        raise ControlError(f"controller.measurements {list(measurements)!r}: the Kalman observer's Riccati equation "
                           f"has no stabilizing solution ({' '.join(str(exc).split()) or type(exc).__name__}): the "
                           "design model's modes that do not decay by themselves (a joint's rigid motion, undamped "
                           "vibration) are not all observable from these measurements; add a sensor that sees them "
                           "(the other joint's encoder, a strain gauge on the link)") from None
    return Observer(L=L, Cm=Cm, measurements=tuple(measurements), m0=np.zeros(len(idx)), design=lm, poles=E)


def gain_on(lm: LinearModel, fb: StateFeedback) -> NDArray:
    """K of ``fb`` on the state of ``lm``, which may have more modes: K acts on the shared states, zero elsewhere."""
    sel = np.array([lm.state_labels.index(s) for s in fb.state_labels])
    Kp = np.zeros((fb.K.shape[0], lm.A.shape[0]))
    Kp[:, sel] = fb.K
    return Kp


def closed_loop_poles(lm: LinearModel, fb: StateFeedback) -> NDArray:
    """Eigenvalues of A − B K of ``lm`` under ``fb`` (``lm`` may have more modes: K acts on the shared states)."""
    return np.linalg.eigvals(lm.A - lm.B @ gain_on(lm, fb))


def bandwidth(A: NDArray, B: NDArray, C: NDArray, f_max: float = 1e3) -> float:
    """−3 dB bandwidth (Hz) of the SISO system (A, B, C) relative to its DC gain."""
    dc = abs((C @ np.linalg.solve(-A, B)).item())
    f = np.logspace(-3, np.log10(f_max), 4000)
    lam, V = np.linalg.eig(A)  # H(s) = Σ r_k / (s − λ_k), evaluated at every frequency at once
    r = (C @ V).ravel() * np.linalg.solve(V, B).ravel()
    mag = np.abs((r[None, :] / (2j * np.pi * f[:, None] - lam[None, :])).sum(axis=1))
    below = np.flatnonzero(mag < dc / np.sqrt(2))
    if below.size == 0:
        return float("inf")
    k = below[0]
    return float(f[k]) if k == 0 else float(np.interp(dc / np.sqrt(2), [mag[k], mag[k - 1]], [f[k], f[k - 1]]))


def lqr_joint_bandwidth(fb: StateFeedback, joint: int) -> float:
    """Bandwidth (Hz) of θ_ref → θ of joint ``joint`` (1-based) under the LQR on its design model."""
    lm = fb.design
    n = lm.A.shape[0]
    j = fb.state_labels.index(f"theta_{joint}")
    Acl = lm.A - lm.B @ fb.K
    Bref = lm.B @ fb.K[:, j : j + 1]  # x_ref = e_j θ_ref
    C = np.zeros((1, n))
    C[0, j] = 1.0
    return bandwidth(Acl, Bref, C)


def pd_for_bandwidth(model, theta: Sequence[float], joint: int, target_hz: float, zeta: float = 0.7,
                     other: tuple = (20.0, 5.0)) -> tuple[NDArray, NDArray]:
    """Joint PD gains (kp, kd) whose θ_ref → θ bandwidth at joint ``joint`` is ``target_hz``.

    kd = 2ζ sqrt(kp J) with J the joint's inertia in the linear model; kp by bisection on the bandwidth
    of the linearized closed loop (the other joints keep gains ``other``: (kp, kd), numbers or arrays).
    """
    nj = model.n_joints
    j = joint - 1
    free = linearize(model, theta)
    J = free.M[j, j]
    Minv = np.linalg.inv(free.M)
    n = free.M.shape[0]

    def gains(kp_j):
        kp = np.broadcast_to(np.asarray(other[0], dtype=float), (nj,)).copy()
        kd = np.broadcast_to(np.asarray(other[1], dtype=float), (nj,)).copy()
        kp[j], kd[j] = kp_j, 2 * zeta * np.sqrt(kp_j * J)
        return kp, kd

    def bw(kp_j):  # the PD closes the free linear model: K + diag(kp), E + diag(kd)
        kp, kd = gains(kp_j)
        K, E = free.K.copy(), free.E.copy()
        K[:nj, :nj] += np.diag(kp)
        E[:nj, :nj] += np.diag(kd)
        A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ E]])
        B = np.vstack([np.zeros((n, 1)), Minv @ free.B2[:, j : j + 1] * kp[j]])
        C = np.zeros((1, 2 * n))
        C[0, j] = 1.0
        return bandwidth(A, B, C)

    lo, hi = 1e-3, 1e6
    for _ in range(60):
        mid = np.sqrt(lo * hi)
        if bw(mid) < target_hz:
            lo = mid
        else:
            hi = mid
        if hi / lo < 1 + 1e-7:
            break
    return gains(np.sqrt(lo * hi))


def pd_equal_bandwidth(model, theta: Sequence[float], targets_hz: Sequence[float], zeta: float = 0.7,
                       passes: int = 4) -> tuple[NDArray, NDArray]:
    """PD gains of every joint whose bandwidths are ``targets_hz`` together (joint by joint, repeated until the
    joints' coupling has settled)."""
    nj = model.n_joints
    kp, kd = np.full(nj, 20.0), np.full(nj, 5.0)
    for _ in range(passes):
        for j in range(nj):
            kj, dj = pd_for_bandwidth(model, theta, j + 1, targets_hz[j], zeta, other=(kp, kd))
            kp[j], kd[j] = kj[j], dj[j]
    return kp, kd


# ====================================================================== designs that travel

#: the format tag of a design file.
DESIGN_FORMAT = "flexarm-design/1"


def _plain(v: Any) -> Any:
    """JSON-ready: arrays to lists, complex numbers to [re, im], tuples to lists."""
    if isinstance(v, np.ndarray):
        return _plain(v.tolist())
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, complex):
        return [v.real, v.imag]
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item()
    return v


def _linear_to_dict(lm: LinearModel) -> dict[str, Any]:
    out = {f.name: _plain(getattr(lm, f.name)) for f in dataclasses.fields(lm) if f.name != "attrs"}
    if lm.linear_outputs is None:  # (a design loaded from a file written before it was kept: its digest stays)
        del out["linear_outputs"]
    out["attrs"] = json.loads(json.dumps(_plain(lm.attrs), default=str))
    return out


def _linear_from_dict(d: Mapping[str, Any]) -> LinearModel:
    kw: dict[str, Any] = {}
    for f in dataclasses.fields(LinearModel):
        v = d[f.name] if f.name in d else None
        if f.name in ("coordinates", "state_labels", "input_labels", "output_labels"):
            v = tuple(v)
        elif f.name == "linear_outputs":  # (None in a file written before it was kept: not known)
            v = tuple(v) if v is not None else None
        elif f.name in ("joints", "model", "exact", "output_units", "attrs"):
            v = v if v is not None else {}
        else:
            v = np.asarray(v, dtype=float)
        kw[f.name] = v
    return LinearModel(**kw)


def _poles(v) -> NDArray:
    a = np.asarray(v, dtype=float).reshape(-1, 2)
    return a[:, 0] + 1j * a[:, 1]


def state_unit(label: str) -> str:
    """The unit of a design state: θ rad, ω rad/s, a modal coordinate kg^0.5 m and its rate kg^0.5 m/s."""
    if label.startswith("theta_"):
        return "rad"
    if label.startswith("omega_"):
        return "rad/s"
    return "kg^0.5 m/s" if label.startswith("edot_") else "kg^0.5 m"


def gain_units(labels: Sequence[str]) -> list[str]:
    """The unit of each column of K (N m per unit of its state): N m/rad, N m s/rad, N m/(kg^0.5 m),
    N m s/(kg^0.5 m)."""
    units = {"rad": "N m/rad", "rad/s": "N m s/rad", "kg^0.5 m": "N m/(kg^0.5 m)", "kg^0.5 m/s": "N m s/(kg^0.5 m)"}
    return [units[state_unit(s)] for s in labels]


@dataclass(frozen=True)
class Design:
    """A controller design as data that travels: the state feedback, its observer, the sample time, and what it
    was designed on (the arm, the scenario's ``[controller]`` table, the design model).

    ``save(path)`` writes JSON (:data:`DESIGN_FORMAT`, with state and signal names and units); ``load(path)``
    reads it back to the same matrices. ``to_discrete(dt)`` gives the design sampled every ``dt`` seconds
    (its observer by python-control's ``c2d`` with the named method when it runs).
    """

    feedback: StateFeedback
    observer: Observer | None = None
    sample_time: float = 0.0
    method: str = "zoh"
    arm: Mapping[str, Any] | None = None  # the design scenario's [arm] (Arm.to_dict)
    settings: Mapping[str, Any] | None = None  # its [controller] table
    scenario: str = ""

    @property
    def kind(self) -> str:
        return "lqg" if self.observer is not None else "lqr"

    def structure(self) -> dict[str, Any]:
        """What a plant must share with the design's arm: links (type, modes), design states, measurements."""
        links = [(ln.get("type"), ln.get("modes")) for ln in (self.arm or {}).get("links", [])]
        return {"links": links, "states": list(self.feedback.state_labels),
                "measurements": list(self.observer.measurements) if self.observer else []}

    def digest(self) -> str:
        """SHA-256 (16 hex digits) of everything the file holds: the arm it was designed on, the settings, every
        matrix; a file edited by hand or damaged no longer matches it."""
        return self._digest

    @functools.cached_property
    def _digest(self) -> str:  # (once per design: a robustness sweep reports it for every case)
        text = json.dumps(self._body(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def differences(self, arm_dict: Mapping[str, Any]) -> list[str]:
        """The parameters in which ``arm_dict`` (Arm.to_dict) differs from the design's arm, as 'key: a → b'."""
        out: list[str] = []

        def walk(a, b, key):
            if isinstance(a, Mapping) and isinstance(b, Mapping):
                for k in sorted(set(a) | set(b)):
                    walk(a.get(k), b.get(k), f"{key}.{k}" if key else k)
            elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
                for i, (x, y) in enumerate(zip(a, b)):  # (links by the names --fit and --vary use: link2.EI)
                    walk(x, y, f"link{i + 1}" if key == "arm.links" else f"{key}[{i}]")
            elif a != b:
                out.append(f"{key}: {a!r} → {b!r}")

        walk(_plain(self.arm or {}), _plain(dict(arm_dict)), "arm")
        return out

    def check_arm(self, arm_dict: Mapping[str, Any]) -> list[str]:
        """Refuse an arm of another structure (other links, link types or joints), naming what differs; return the
        parameter differences of one of the same structure (a fitted arm: the design is checked on it)."""
        mine = [ln.get("type") for ln in (self.arm or {}).get("links", [])]
        theirs = [ln.get("type") for ln in arm_dict.get("links", [])]
        if mine != theirs:
            raise ControlError(f"the design was made for an arm with links {mine}; this arm has links {theirs}")
        return self.differences(arm_dict)

    def to_discrete(self, dt: float, method: str = "zoh") -> "Design":
        """The design sampled every ``dt`` s, with ``method`` for its observer.

        The design keeps its continuous K and L; a run then samples the measurements every ``dt``, holds the torque
        between samples, and discretizes the observer by python-control's ``c2d`` with ``method``
        (:func:`~flexarm.control.closed_loop.closed_loop_feedback`).
        """
        if not (isinstance(dt, (int, float)) and np.isfinite(dt) and dt > 0):
            raise ControlError(f"sample_time = {dt!r} is not allowed; expected a number > 0 (s)")
        if method not in DISCRETIZATIONS:
            raise ControlError(f"method = {method!r} is not allowed; expected a python-control c2d method of a "
                               f"state-space system: {', '.join(DISCRETIZATIONS)}")
        return dataclasses.replace(self, sample_time=float(dt), method=method)

    def to_dict(self) -> dict[str, Any]:
        """The file's content (JSON-ready)."""
        return {**self._body(), "digest": self.digest()}

    def _body(self) -> dict[str, Any]:
        fb, ob = self.feedback, self.observer
        d: dict[str, Any] = {
            "format": DESIGN_FORMAT, "type": self.kind, "scenario": self.scenario,
            "design_model": fb.design.model, "sample_time_s": self.sample_time, "discretization": self.method,
            "state_labels": list(fb.state_labels), "state_units": [state_unit(s) for s in fb.state_labels],
            "input_labels": list(fb.design.input_labels), "K": _plain(fb.K), "K_units": gain_units(fb.state_labels),
            "x0": _plain(fb.x0), "tau0": _plain(fb.tau0), "poles": _plain([complex(p) for p in fb.poles]),
            "arm": _plain(self.arm), "controller": _plain(self.settings), "linear_model": _linear_to_dict(fb.design)}
        if fb.regularized:  # (only then: the files of the other designs, and their digests, stay as they were)
            d["regularized"] = True
        if ob is not None:
            d["observer"] = {"measurements": list(ob.measurements),
                             "measurement_units": [fb.design.output_units.get(m, "") for m in ob.measurements],
                             "L": _plain(ob.L), "Cm": _plain(ob.Cm), "m0": _plain(ob.m0),
                             "poles": _plain([complex(p) for p in ob.poles])}
        return json.loads(json.dumps(d, default=str))

    def to_dataset(self):
        """The design as an ``xarray.Dataset``: ``K`` (input × state), ``x0``, ``tau0`` and, for an LQG, ``L``
        (state × measurement), ``Cm``, ``m0``, each with its named coordinates and units; the whole file content
        (JSON, with its digest) in the attribute ``design``, from which :meth:`load` reads it back."""
        import xarray as xr

        fb, ob = self.feedback, self.observer
        states, inputs = list(fb.state_labels), list(fb.design.input_labels)
        units = gain_units(fb.state_labels)
        ds = xr.Dataset(
            {"K": (("input", "state"), fb.K, {"long_name": "state feedback gain, tau = tau0 - K (x - x0)",
                                              "units_by_state": json.dumps(units)}),
             "x0": (("state",), fb.x0, {"long_name": "operating point"}),
             "tau0": (("input",), fb.tau0, {"long_name": "holding torque", "units": "N m"})},
            coords={"state": states, "input": inputs,
                    "state_units": (("state",), [state_unit(x) for x in states])},
            attrs={"format": DESIGN_FORMAT, "type": self.kind, "scenario": self.scenario,
                   "sample_time_s": self.sample_time, "discretization": self.method,
                   "design_model": fb.design.model, "digest": self.digest(),
                   "design": json.dumps(self.to_dict())})
        if ob is not None:
            ms = list(ob.measurements)
            ds = ds.assign_coords(measurement=ms, measurement_units=(("measurement",), [
                fb.design.output_units.get(m, "") for m in ms]))
            ds["L"] = (("state", "measurement"), ob.L, {"long_name": "observer gain"})
            ds["Cm"] = (("measurement", "state"), ob.Cm, {"long_name": "measurement rows"})
            ds["m0"] = (("measurement",), ob.m0, {"long_name": "measurements at the operating point"})
        return ds

    def save(self, path) -> Path:
        """Write the design as JSON (``.json``) or NetCDF (``.nc``, :meth:`to_dataset`), atomically; returns the
        path."""
        from ..io import atomic_path

        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in (".json", ".nc"):
            raise ControlError(f"design file {str(path)!r}: expected a .json or .nc path")
        with atomic_path(path) as tmp:
            if suffix == ".json":
                tmp.write_text(json.dumps(self.to_dict(), indent=1))
            else:
                self.to_dataset().to_netcdf(tmp, engine="scipy")
        return path

    @classmethod
    def load(cls, path) -> "Design":
        """Read a design written by :meth:`save`, JSON or NetCDF (its digest checked)."""
        path = Path(path)
        try:
            if path.suffix.lower() == ".nc":
                import xarray as xr

                with xr.open_dataset(path, engine="scipy") as ds:
                    d = json.loads(ds.attrs["design"])
            else:
                d = json.loads(path.read_text())
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ControlError(f"design file {str(path)!r} cannot be read: {exc}") from None
        if not isinstance(d, dict) or d.get("format") != DESIGN_FORMAT:
            raise ControlError(f"design file {str(path)!r} is not a flexarm design (format {DESIGN_FORMAT})")
        try:
            lm = _linear_from_dict(d["linear_model"])
            fb = StateFeedback(K=np.asarray(d["K"], dtype=float), state_labels=tuple(d["state_labels"]),
                               x0=np.asarray(d["x0"], dtype=float), tau0=np.asarray(d["tau0"], dtype=float),
                               design=lm, poles=_poles(d["poles"]), regularized=bool(d.get("regularized", False)))
            ob = None
            if "observer" in d:
                o = d["observer"]
                ob = Observer(L=np.asarray(o["L"], dtype=float), Cm=np.asarray(o["Cm"], dtype=float),
                              measurements=tuple(o["measurements"]), m0=np.asarray(o["m0"], dtype=float), design=lm,
                              poles=_poles(o["poles"]))
            design = cls(feedback=fb, observer=ob, sample_time=float(d["sample_time_s"]),
                         method=str(d["discretization"]), arm=d["arm"], settings=d["controller"],
                         scenario=str(d.get("scenario", "")))
        except (KeyError, TypeError, ValueError) as exc:
            raise ControlError(f"design file {str(path)!r} is incomplete or damaged: {exc}") from None
        if design.digest() != d.get("digest"):
            raise ControlError(f"design file {str(path)!r}: its digest does not match its content (edited by hand?)")
        if design.method not in DISCRETIZATIONS:
            raise ControlError(f"design file {str(path)!r}: discretization = {design.method!r} is not allowed; expected "
                               f"one of {', '.join(DISCRETIZATIONS)}")
        return design
