"""Linear models of any flexarm model about an equilibrium or a steady spin.

``linearize(model, theta, omega=None, joints="free")`` finds the operating point — the deflection
e* and holding torques τ* with q̈ = 0 at joint angles θ and joint rates ω (a steady spin of joint 1
when ω ≠ 0) — and returns a :class:`LinearModel` with

    M δq̈ + E δq̇ + K δq = B₂ δτ          (second order, E the damping and gyroscopic matrix)
    δẋ = A δx + B δτ,  δy = C δx + D δτ   (first order, x = (δq, δq̇))

The derivatives are exact: ∂h/∂q and ∂h/∂q̇ of h = c + D q̇ + K q + g come from complex steps through
the one compiled kernel, at the full model's operating point (q̈ = 0 there, so the derivative of M q̈
vanishes). A truncated model (TGM) takes the rows and columns of its modes. A steady inertial
manifold (AIM) is the static condensation of its fast modes r, since its fast rows hold with
r̈ = ṙ = 0:

    δr = −K_rr⁻¹ (K_ra δa + E_ra δȧ + M_ra δä),
    (M_aa − K_ar K_rr⁻¹ M_ra) δä + (E_aa − K_ar K_rr⁻¹ E_ra) δȧ + (K_aa − K_ar K_rr⁻¹ K_ra) δa = B_a δτ.

The Euler–Galerkin manifold is linearized by central differences of its converged evaluation
(about 1e-8). Outputs are the output map's signals (energies and integrals excepted), linearized by
complex steps through the same map, with the slaved modes reconstructed as above.

Joints: ``"free"`` (torque inputs, rigid-body modes kept and labelled), ``"clamped"`` (joint
coordinates removed), or PD gains ``{"kp": [...], "kd": [...]}`` (τ = τ* − kp δθ − kd δθ̇ + u).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, NamedTuple, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..equations import dynamics as dy
from ..equations import kernel as kn
from ..equations.model import DynamicsModel, Model
from ..outputs import OutputMap, Signal, linear_outputs

__all__ = ["linearize", "natural_frequencies", "LinearModel", "LinearizationError", "operating_point", "Mode", "output_jacobian"]

#: output-map signals that are not linearized (quadratic energies, time integrals, setpoints, inputs).
NOT_LINEARIZED = ("energy_kinetic", "energy_elastic", "energy_gravity", "energy_total", "work_in", "dissipated")
#: |eigenvalue| below this fraction of the largest counts as a rigid-body (zero) mode.
RIGID_TOL = 1e-7


def linearized(name: str) -> bool:
    """Whether the output ``name`` is one a linear model carries: not an energy term, a setpoint or a torque (the
    torques are its inputs)."""
    return name not in NOT_LINEARIZED and not name.startswith(("theta_ref_", "tau_"))


class LinearizationError(ValueError):
    """A bad operating point or joint setting, or an operating point that could not be found."""


@dataclass(frozen=True)
class Mode:
    """One mode of a linear model: undamped frequency (Hz), damping ratio, and whether it is a rigid-body mode.

    A divergent mode (the undamped pair real, ±σ: a statically unstable equilibrium, such as an inverted link or a
    buckled beam) has no frequency: ``frequency_hz`` and ``damping_ratio`` are NaN and ``growth_rate`` is σ (1/s)."""

    frequency_hz: float
    damping_ratio: float
    rigid: bool
    divergent: bool = False
    growth_rate: float = 0.0


@dataclass(frozen=True)
class LinearModel:
    """A linear model about an operating point (first and second order, named signals, units).

    Attributes
    ----------
    M, E, K, B2 : second-order form M δq̈ + E δq̇ + K δq = B2 δτ over the coordinates ``coordinates``.
    A, B, C, D : first-order form over x = (δq, δq̇) (``state_labels``), inputs δτ (``input_labels``),
        outputs (``output_labels``, ``output_units``).
    Cp, Cv : the outputs' parts on δq and δq̇ (C = [Cp, Cv]).
    linear_outputs : the outputs linear in (q, q̇), which an observer can measure (None where not known).
    theta, omega, tau : the operating point (rad, rad/s, N m); q0 : the model's coordinates there.
    joints : "free", "clamped" or "pd".
    """

    M: NDArray
    E: NDArray
    K: NDArray
    B2: NDArray
    A: NDArray
    B: NDArray
    C: NDArray
    D: NDArray
    Cp: NDArray
    Cv: NDArray
    coordinates: tuple[str, ...]
    state_labels: tuple[str, ...]
    input_labels: tuple[str, ...]
    output_labels: tuple[str, ...]
    output_units: dict[str, str]
    theta: NDArray
    omega: NDArray
    tau: NDArray
    q0: NDArray
    joints: str
    model: str
    exact: bool = True
    linear_outputs: tuple[str, ...] | None = None  # the outputs linear in (q, q̇) (None: not known)
    attrs: dict[str, Any] = field(default_factory=dict)

    def __repr__(self) -> str:
        f = ", ".join(f"{v:.4g}" for v in self.frequencies_hz[:4]) + (" …" if len(self.frequencies_hz) > 4 else "")
        return (f"<LinearModel of {self.model} at θ = ({', '.join(f'{v:g}' for v in self.theta)}) rad, joints "
                f"{self.joints}: {self.A.shape[0]} states, {len(self.input_labels)} inputs, "
                f"{len(self.output_labels)} outputs; vibration modes {f or 'none'} Hz>")

    def _repr_html_(self) -> str:
        from ..display import html_table

        rows = [[k + 1, "rigid" if m.rigid else m.frequency_hz, "—" if m.rigid else m.damping_ratio]
                for k, m in enumerate(self.modes())]
        note = (f"{self.A.shape[0]} states; inputs {', '.join(self.input_labels)}; outputs "
                + ", ".join(f"{n} ({self.output_units.get(n, '')})" for n in self.output_labels))
        return html_table(f"LinearModel of {self.model}, θ = ({', '.join(f'{v:g}' for v in self.theta)}) rad, "
                          f"joints {self.joints}", rows, ["mode", "frequency (Hz)", "damping ratio"], note=note)

    # ------------------------------------------------------------------ analysis
    def poles(self) -> NDArray:
        """Eigenvalues of A (1/s), by increasing magnitude."""
        lam = np.linalg.eigvals(self.A)
        return lam[np.argsort(np.abs(lam), kind="stable")]

    def modes(self) -> list[Mode]:
        """The modes by increasing frequency: undamped frequencies of (M, K) with the gyroscopic part of E,
        damping ratios of the damped eigenvalues (an overdamped mode has ζ ≥ 1), rigid-body modes marked."""
        if self.M.shape[0] == 0:
            return []
        w0, rigid_mask, divergent = _undamped(self.M, self.E, self.K, divergent=True)
        lam = np.linalg.eigvals(self.A)
        out = []
        for w, rigid, div in zip(w0, rigid_mask, divergent):
            if rigid:
                out.append(Mode(0.0, float("nan"), True))
                continue
            if div:
                out.append(Mode(float("nan"), float("nan"), False, True, float(w)))
                continue
            # the damped eigenvalue(s) of this mode: nearest |λ| to ω (a damped pair has |λ| = ω exactly
            # for proportional damping), ζ = −Re λ / |λ|
            k = int(np.argmin(np.abs(np.abs(lam) - w)))
            zeta = -lam[k].real / abs(lam[k]) if abs(lam[k].imag) > 0 else _overdamped_zeta(lam, w)
            out.append(Mode(float(w / (2 * np.pi)), float(zeta), False))
        return out

    @property
    def frequencies_hz(self) -> list[float]:
        """Frequencies (Hz), ascending, of the modes that are not rigid-body modes: the flexible modes and, under
        gravity, the joints' pendulum modes; NaN for a divergent mode (an inverted link)."""
        return [m.frequency_hz for m in self.modes() if not m.rigid]

    @property
    def damping_ratios(self) -> list[float]:
        return [m.damping_ratio for m in self.modes() if not m.rigid]

    @property
    def rigid_modes(self) -> int:
        return sum(m.rigid for m in self.modes())

    def frequency_response(self, frequencies_hz: ArrayLike, output: str | None = None,
                           input: str | None = None) -> NDArray:
        """C (iωI − A)⁻¹ B + D at the given frequencies (Hz): (nf, n_out, n_in), or (nf,) for one pair."""
        f = np.atleast_1d(np.asarray(frequencies_hz, dtype=float))
        n = self.A.shape[0]
        H = np.array([self.C @ np.linalg.solve(2j * np.pi * fk * np.eye(n) - self.A, self.B) + self.D for fk in f])
        if output is not None or input is not None:
            i = self._output(output) if output is not None else slice(None)
            j = self._input(input) if input is not None else slice(None)
            return H[:, i, j]
        return H

    def _output(self, name: str) -> int:
        if name not in self.output_labels:
            raise LinearizationError(f"output {name!r} is not an output of this linear model; its outputs are "
                                     f"{', '.join(self.output_labels) or 'none'}")
        return self.output_labels.index(name)

    def _input(self, name: str) -> int:
        if name not in self.input_labels:
            raise LinearizationError(f"input {name!r} is not an input of this linear model; its inputs are "
                                     f"{', '.join(self.input_labels) or 'none (its joints are clamped)'}")
        return self.input_labels.index(name)

    def zeros(self, output: str, input: str) -> NDArray:
        """Transmission zeros (1/s) of the path ``input`` → ``output``: the finite generalized eigenvalues
        of the Rosenbrock pencil [[A, B], [C, D]] − z [[I, 0], [0, 0]], by increasing magnitude."""
        from scipy.linalg import eigvals

        i, j = self._output(output), self._input(input)
        n = self.A.shape[0]
        P = np.block([[self.A, self.B[:, j : j + 1]], [self.C[i : i + 1], self.D[i : i + 1, j : j + 1]]])
        Q = np.zeros_like(P)
        Q[:n, :n] = np.eye(n)
        z = eigvals(P, Q)
        z = z[np.isfinite(z) & (np.abs(z) < 1e12)]
        return z[np.argsort(np.abs(z), kind="stable")]

    def to_json(self) -> dict:
        """``{"frequencies_hz", "damping_ratios", "divergent_growth_rates" (1/s), "theta", "omega", "joints",
        "rigid_modes", "model"}``."""
        return {"frequencies_hz": self.frequencies_hz, "damping_ratios": self.damping_ratios,
                "divergent_growth_rates": [m.growth_rate for m in self.modes() if m.divergent],
                "theta": self.theta.tolist(), "omega": self.omega.tolist(), "joints": self.joints,
                "rigid_modes": self.rigid_modes, "model": self.model}

    # ------------------------------------------------------------------ exports
    def to_control(self):
        """A python-control ``StateSpace`` with the state, input and output names."""
        import control

        return control.ss(self.A, self.B, self.C, self.D, states=list(self.state_labels),
                          inputs=list(self.input_labels), outputs=list(self.output_labels), name=self.model)

    def to_scipy(self):
        """A ``scipy.signal.StateSpace``."""
        from scipy import signal

        return signal.StateSpace(self.A, self.B, self.C, self.D)

    def to_pymor(self, second_order: bool = True):
        """A pyMOR ``SecondOrderModel`` (M, E, K, B2, Cp, Cv, D) or, with ``second_order=False``, an ``LTIModel``."""
        from pymor.models.iosys import LTIModel, SecondOrderModel

        if second_order:
            return SecondOrderModel.from_matrices(self.M, self.E, self.K, self.B2, self.Cp, self.Cv, self.D)
        return LTIModel.from_matrices(self.A, self.B, self.C, self.D)

    def select(self, outputs: Sequence[str]) -> "LinearModel":
        """The same model with only the named outputs."""
        idx = [self._output(o) for o in outputs]
        import dataclasses

        return dataclasses.replace(self, C=self.C[idx], D=self.D[idx], Cp=self.Cp[idx], Cv=self.Cv[idx],
                                   output_labels=tuple(outputs),
                                   output_units={o: self.output_units[o] for o in outputs})


def _overdamped_zeta(lam: NDArray, w: float) -> float:
    """ζ of an overdamped mode of undamped frequency w: its real roots satisfy λ₁λ₂ = ω², so ζ = −(λ₁+λ₂)/2ω."""
    real = np.sort(-lam[np.abs(lam.imag) == 0].real)
    real = real[real > 0]
    best, zeta = np.inf, 1.0
    for i in range(real.size):
        for j in range(i + 1, real.size):
            err = abs(np.sqrt(real[i] * real[j]) - w)
            if err < best:
                best, zeta = err, (real[i] + real[j]) / (2 * w)
    return float(zeta)


# ====================================================================== operating point


def _check_point(model: DynamicsModel, theta, omega) -> tuple[NDArray, NDArray]:
    nj = model.n_joints
    try:
        th = np.asarray(theta, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        th = np.array([np.nan])
    if th.size != nj or not np.all(np.isfinite(th)):
        raise LinearizationError(f"theta = {theta!r} is not allowed; expected {nj} finite joint angles (rad)")
    om = np.zeros(nj) if omega is None else np.asarray(omega, dtype=float).reshape(-1)
    if om.size != nj or not np.all(np.isfinite(om)):
        raise LinearizationError(f"omega = {omega!r} is not allowed; expected {nj} finite joint rates (rad/s)")
    if np.any(om[1:] != 0):
        raise LinearizationError(f"omega = {om.tolist()} is not allowed: a steady spin turns joint 1 only "
                                 "(a rate of an outer joint changes the configuration)")
    if om[0] != 0 and model.arm.gravity != 0:
        raise LinearizationError(f"omega = {om.tolist()} is not allowed with gravity = {model.arm.gravity:g}: "
                                 "a spin is steady only without gravity")
    return th, om


def operating_point(model: DynamicsModel, theta: ArrayLike, omega: ArrayLike | None = None,
                    tol: float = 1e-13, max_iter: int = 30) -> tuple[NDArray, NDArray]:
    """(y*, τ*): the state and torques with q̈ = 0 at joint angles θ and rates ω (Newton on the model's rhs).

    The deflection is the static one under gravity or the centrifugal load of the spin; τ* holds the
    joints (gravity, joint friction of the spin).
    """
    th, om = _check_point(model, theta, omega)
    nj, nq = model.n_joints, model.n_q
    ev = model.evaluator()
    z = np.zeros(nq)  # (e, τ)

    def state(z):
        y = np.zeros(2 * nq)
        y[:nj], y[nj:nq], y[nq : nq + nj] = th, z[: nq - nj], om
        return y

    def residual(z):
        f, status = ev.rhs(state(z), z[nq - nj :])
        if status < 0:
            raise LinearizationError(f"the operating point: {dy.STATUS.get(status, status)}")
        return f[nq:]

    F = residual(z)
    scale = max(1.0, float(np.max(np.abs(F))))  # the accelerations the load would cause (1/s²)
    for _ in range(max_iter):
        if np.max(np.abs(F)) <= tol * scale:
            break
        J = np.empty((nq, nq))
        for j in range(nq):
            h = 1e-7 * max(1.0, abs(z[j]))
            zp = z.copy()
            zp[j] += h
            J[:, j] = (residual(zp) - F) / h
        step = np.linalg.solve(J, F)
        z = z - step
        F = residual(z)
        if np.max(np.abs(step)) <= 1e-15 * max(1.0, float(np.max(np.abs(z)))):
            break
    else:
        raise LinearizationError(f"no operating point found at theta = {th.tolist()}, omega = {om.tolist()}: "
                                 f"the residual stays at {np.max(np.abs(F)):.3g}")
    return state(z), z[nq - nj :].copy()


# ====================================================================== derivatives


def _h_derivatives(full: Model, q: NDArray, qd: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """(M, ∂h/∂q, ∂h/∂q̇) of the full model at (q, q̇), by complex steps through the compiled kernel (exact)."""
    n = full.n_q
    kd = full.form.kd
    w = kn.work(kd, np.complex128)
    Kq, Kv = np.zeros((n, n)), np.zeros((n, n))
    step = 1e-30
    for j in range(n):
        for target, out in ((0, Kq), (1, Kv)):
            qc, qdc = q.astype(complex), qd.astype(complex)
            (qc if target == 0 else qdc)[j] += 1j * step
            kn.forces_c(qc, qdc, kd, w)
            out[:, j] = w.vq[kn.VH].imag / step
    return full.mass_matrix(q), Kq, Kv


def _joint_setting(joints: Any, nj: int) -> tuple[str, NDArray, NDArray]:
    if isinstance(joints, str):
        if joints not in ("free", "clamped"):
            raise LinearizationError(f"joints = {joints!r} is not allowed; expected 'free', 'clamped' or PD gains "
                                     "{'kp': [...], 'kd': [...]}")
        return joints, np.zeros(nj), np.zeros(nj)
    if not isinstance(joints, Mapping) or set(joints) - {"kp", "kd"} or "kp" not in joints:
        raise LinearizationError(f"joints = {joints!r} is not allowed; expected 'free', 'clamped' or "
                                 "{'kp': [...], 'kd': [...]} (N m/rad, N m s/rad)")
    gains = []
    for key in ("kp", "kd"):  # (kd, when not given, is 0)
        try:
            g = np.broadcast_to(np.asarray(joints.get(key, 0.0), dtype=float), (nj,)).copy()
        except (TypeError, ValueError):
            g = np.full(nj, np.nan)
        if not np.all(np.isfinite(g)) or np.any(g < 0):
            raise LinearizationError(f"joints.{key} = {joints.get(key)!r} is not allowed; expected one gain >= 0 for "
                                     f"every joint, or {nj}")
        gains.append(g)
    return "pd", gains[0], gains[1]


# ====================================================================== linearize


def linearize(model: DynamicsModel, theta: ArrayLike, omega: ArrayLike | None = None, joints: Any = "free",
              outputs: OutputMap | None = None, signals: Sequence[str] | None = None) -> LinearModel:
    """The linear model of ``model`` (full, TGM or AIM) about joint angles ``theta`` and a spin ``omega``.

    Parameters
    ----------
    theta : joint angles (rad); omega : joint rates (rad/s), only joint 1 may spin (gravity off).
    joints : "free", "clamped" or PD gains {"kp": [...], "kd": [...]}.
    outputs : the output map of ``model.full`` (sensors); default its built-in signals.
    signals : the outputs to linearize, in this order (default every linearizable signal of the map; an empty
        list: A and B alone, without the output map's derivatives).
    """
    full = model.full
    omap = outputs if outputs is not None else OutputMap(full)
    if omap.model is not full:
        raise LinearizationError("outputs must be an OutputMap of model.full")
    names = [s.name for s in omap.signals if linearized(s.name)]
    if signals is not None:
        unknown = [k for k in signals if k not in names]
        if unknown:
            raise LinearizationError(f"signals: {unknown[0]!r} is not a linearizable output of the model; "
                                     f"expected names among {names}")
        names = list(signals)
    so = _second_order(model, theta, omega, joints)
    M, E, K, B2, keep, P, a, r = so.M, so.E, so.K, so.B2, so.keep, so.P, so.a, so.r
    y0, tau0, q_full, qd_full, Mf, Kf, Ef = so.y0, so.tau0, so.q_full, so.qd_full, so.Mf, so.Kf, so.Ef
    nq, nj, mode, kp, kdd, exact = model.n_q, model.n_joints, so.mode, so.kp, so.kdd, so.exact
    n = keep.size
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ E]])
    B = np.vstack([np.zeros((n, B2.shape[1])), Minv @ B2])
    # ---- outputs: δq_full, δq̇_full from (δx, δu), then the output map's complex-step derivatives
    nu = B2.shape[1]
    Tq = np.zeros((full.n_q, 2 * n + nu))
    Tv = np.zeros((full.n_q, 2 * n + nu))
    Tq[a, :n] = P
    Tv[a, n : 2 * n] = P
    if model.reconstruction == "steady" and r.size and model.slaved != "euler":
        # δr from the fast rows with r̈ = ṙ = 0; δä from the retained dynamics
        acc = np.hstack([-Minv @ K, -Minv @ E, Minv @ B2])  # δp̈ in (δp, δṗ, δu)
        Sr = np.linalg.solve(Kf[np.ix_(r, r)], np.hstack([Kf[np.ix_(r, a)], Ef[np.ix_(r, a)], Mf[np.ix_(r, a)]]))
        m = a.size
        Tq[r] = -(Sr[:, :m] @ Tq[a] + Sr[:, m : 2 * m] @ Tv[a] + Sr[:, 2 * m :] @ (P @ acc))
    elif model.reconstruction == "euler" and r.size:
        Tq[r] = _reconstruction_differences(model, y0, tau0, keep, nu)[r]
        exact = False
    G = output_jacobian(omap, names, q_full, qd_full, tau0)  # (n_out, n_q + n_q + nj)
    nf = full.n_q
    Gq, Gv, Gt = G[:, :nf], G[:, nf : 2 * nf], G[:, 2 * nf :]
    Ct = Gq @ Tq + Gv @ Tv
    C, Dm = Ct[:, : 2 * n], Ct[:, 2 * n :] + (Gt[:, :nu] if nu else np.zeros((len(names), 0)))
    own = _own_names(model)
    coords = tuple(own[i] for i in keep)
    rates = tuple(("omega_" + c[6:]) if c.startswith("theta_") else ("edot_" + c[2:]) for c in coords)
    units = {s.name: s.unit for s in omap.signals}
    th, om = _check_point(model, theta, omega)
    return LinearModel(
        M=M, E=E, K=K, B2=B2, A=A, B=B, C=C, D=Dm, Cp=C[:, :n], Cv=C[:, n:], coordinates=coords,
        state_labels=coords + rates, input_labels=tuple(f"tau_{i + 1}" for i in range(nu)),
        output_labels=tuple(names), output_units={k: units[k] for k in names}, theta=th, omega=om, tau=tau0,
        q0=y0[:nq].copy(), joints=mode, model=model.describe(), exact=exact,
        linear_outputs=tuple(linear_outputs(names, omap.sensors)),
        attrs={"kp": kp.tolist(), "kd": kdd.tolist()} if mode == "pd" else {},
    )


class _SecondOrder(NamedTuple):
    """M δq̈ + E δq̇ + K δq = B2 δτ over the retained coordinates ``keep`` of the model's own (P maps them back),
    and the operating point it was formed at (the full model's q, q̇ and derivatives)."""

    M: NDArray
    E: NDArray
    K: NDArray
    B2: NDArray
    keep: NDArray
    P: NDArray
    a: NDArray
    r: NDArray
    y0: NDArray
    tau0: NDArray
    q_full: NDArray
    qd_full: NDArray
    Mf: NDArray
    Kf: NDArray
    Ef: NDArray
    mode: str
    kp: NDArray
    kdd: NDArray
    exact: bool


def _second_order(model: DynamicsModel, theta: ArrayLike, omega: ArrayLike | None, joints: Any) -> _SecondOrder:
    """The second-order linear form of ``model`` about (theta, omega) with the joint setting ``joints``."""
    nj = model.n_joints
    mode, kp, kdd = _joint_setting(joints, nj)
    full = model.full
    y0, tau0 = operating_point(model, theta, omega)
    nq = model.n_q
    q_full, qd_full = model.coordinates(y0, tau0)
    Mf, Kf, Ef = _h_derivatives(full, q_full, qd_full)
    a = np.asarray(model.own_index)  # the model's own coordinates in the full q (joints first)
    r = np.setdiff1d(np.arange(full.n_q), a)
    exact = True
    # ---- second-order form over the model's own coordinates
    if model.slaved == "euler":
        Ad, Bd = _differences(model, y0, tau0)
        M, E, K, B2 = np.eye(nq), -Ad[nq:, nq:], -Ad[nq:, :nq], Bd[nq:]
        exact = False
    else:
        Md, Kd, Ed = Mf, Kf, Ef
        if model.slaved == "none" and r.size and np.any(q_full[r] != 0):
            # a post-processed AIM integrates TGM(k): its dynamics at r = 0 (the rebuilt r serves the outputs)
            q_own, qd_own = np.zeros_like(q_full), np.zeros_like(qd_full)
            q_own[a], qd_own[a] = q_full[a], qd_full[a]
            Md, Kd, Ed = _h_derivatives(full, q_own, qd_own)
        M, E, K = Md[np.ix_(a, a)], Ed[np.ix_(a, a)], Kd[np.ix_(a, a)]
        B2 = np.eye(full.n_q, nj)[a]
        if model.slaved == "steady" and r.size:
            S = np.linalg.solve(Kf[np.ix_(r, r)], np.hstack([Kf[np.ix_(r, a)], Ef[np.ix_(r, a)], Mf[np.ix_(r, a)]]))
            Kar = Kf[np.ix_(a, r)]
            n = a.size
            K, E, M = K - Kar @ S[:, :n], E - Kar @ S[:, n : 2 * n], M - Kar @ S[:, 2 * n :]
    # ---- joints: PD gains act through the torques (B2 τ, τ = −kp θ − kd θ̇)
    K, E = K.copy(), E.copy()
    K[:, :nj] += B2 @ np.diag(kp)
    E[:, :nj] += B2 @ np.diag(kdd)
    if mode == "clamped" and model.slaved == "euler":
        # the form solved for the accelerations (M = I): clamped joints need the torques that hold θ̈ = 0, whose
        # reaction enters the flexible rows (in the mass-matrix form they only drop the joints' rows)
        hold = np.linalg.solve(B2[:nj], np.hstack([K[:nj], E[:nj]]))
        K, E = K - B2 @ hold[:, :nq], E - B2 @ hold[:, nq:]
    keep = np.arange(nq) if mode != "clamped" else np.arange(nj, nq)
    P = np.eye(nq)[:, keep]  # retained coordinates → the model's own coordinates
    M, E, K, B2 = M[np.ix_(keep, keep)], E[np.ix_(keep, keep)], K[np.ix_(keep, keep)], B2[keep]
    if mode == "clamped":
        B2 = B2[:, :0]
    return _SecondOrder(M, E, K, B2, keep, P, a, r, y0, tau0, q_full, qd_full, Mf, Kf, Ef, mode, kp, kdd, exact)


def _undamped(M: NDArray, E: NDArray, K: NDArray, divergent: bool = False):
    """Undamped angular frequencies (rad/s, ascending) of M δq̈ + G δq̇ + K δq = 0 with G the gyroscopic
    (skew) part of E, and which of them are rigid-body modes (below :data:`RIGID_TOL` of the largest); with
    ``divergent`` also which are divergent: a real pair ±σ (then σ stands in the first array)."""
    n = M.shape[0]
    Minv = np.linalg.inv(M)
    G = 0.5 * (E - E.T)  # gyroscopic (conservative) part
    A0 = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ G]])
    lam0 = np.linalg.eigvals(A0)
    order = np.argsort(np.abs(lam0), kind="stable")
    w0 = np.abs(lam0[order])[::2]  # each mode appears as a pair ±iω (or ±σ)
    scale = max(float(np.max(np.abs(lam0))), 1e-300)
    rigid = w0 < RIGID_TOL * scale
    if not divergent:
        return w0, rigid
    pairs = lam0[order].reshape(-1, 2)
    real = np.all(np.abs(pairs.imag) <= 1e-9 * np.abs(pairs), axis=1) & np.any(pairs.real > 0, axis=1)
    return w0, rigid, real & ~rigid


def natural_frequencies(model: DynamicsModel, theta: ArrayLike, omega: ArrayLike | None = None,
                        joints: Any = "free") -> NDArray:
    """The flexible-mode frequencies (Hz, ascending) of the linear model about ``theta`` (and a spin
    ``omega``): the same numbers as ``linearize(model, theta, omega, joints).frequencies_hz``, without the
    output map and the first-order form. Cheap enough for a sweep's every case."""
    so = _second_order(model, theta, omega, joints)
    if so.M.shape[0] == 0:
        return np.zeros(0)
    w0, rigid, divergent = _undamped(so.M, so.E, so.K, divergent=True)
    return np.where(divergent, np.nan, w0)[~rigid] / (2 * np.pi)


def _own_names(model: DynamicsModel) -> list[str]:
    full = model.full
    names = [f"theta_{i + 1}" for i in range(full.n_joints)]
    names += [f"e_{ld.index + 1}_{k + 1}" for ld in full.flexible for k in range(ld.n_modes)]
    return [names[i] for i in model.own_index]


def output_jacobian(omap: OutputMap, names: list[str], q: NDArray, qd: NDArray, tau: NDArray) -> NDArray:
    """∂(outputs)/∂(q, q̇, τ) of the full model's output map, by complex steps (encoders unquantized)."""
    nf, nj = q.size, tau.size
    z0 = np.concatenate([q, qd, tau]).astype(complex)
    G = np.zeros((len(names), z0.size))
    if not names:  # no rows: no complex steps
        return G
    step = 1e-30
    for j in range(z0.size):
        z = z0.copy()
        z[j] += 1j * step
        vals = omap.evaluate(np.zeros(1), z[None, :nf], z[None, nf : 2 * nf], z[nf + nf :, None], energies=False,
                             quantize=False)
        G[:, j] = [np.imag(vals[k][0]) / step for k in names]
    return G


def _differences(model: DynamicsModel, y: NDArray, tau: NDArray) -> tuple[NDArray, NDArray]:
    """(∂ẏ/∂y, ∂ẏ/∂τ) by central differences of the converged evaluation."""
    Jy, Jt, status = model.evaluator().jacobian(y, tau)
    if status < 0:
        raise LinearizationError(f"the linearization: {dy.STATUS.get(status, status)}")
    return Jy, Jt


def _reconstruction_differences(model, y, tau, keep, nu) -> NDArray:
    """∂q_full/∂(δp, δṗ, δu) of the model's reconstruction, by central differences."""
    nq = model.n_q
    n = keep.size
    cols = []
    for j in range(2 * n + nu):
        dy_, dt = np.zeros(2 * nq), np.zeros(tau.size)
        if j < n:
            dy_[keep[j]] = 1.0
        elif j < 2 * n:
            dy_[nq + keep[j - n]] = 1.0
        else:
            dt[j - 2 * n] = 1.0
        h = 1e-6
        qp, _ = model.coordinates(y + h * dy_, tau + h * dt)
        qm, _ = model.coordinates(y - h * dy_, tau - h * dt)
        cols.append((qp - qm) / (2 * h))
    return np.array(cols).T
