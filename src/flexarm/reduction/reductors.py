"""TGM and AIM reductors (see the package docstring for the equations)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..equations import kernels
from ..equations.model import Model, ModelError
from ..modes.beam import beam_modes

__all__ = ["TGM", "AIM", "reduce", "ReducedModel", "TGMModel", "AIMModel", "ReductionError"]

VARIANTS = ("steady", "postprocessed", "euler")


class ReductionError(ValueError):
    """Bad reduction settings (keep/of out of range, unknown variant)."""


def _per_link(value: int | Sequence[int] | None, model: Model, name: str, default: Sequence[int]) -> list[int]:
    """One count per flexible link from a number, a list or None."""
    flex = model.flexible
    if value is None:
        return list(default)
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        vals = [value] * len(flex)
    elif isinstance(value, (list, tuple)):
        vals = list(value)
    else:
        raise ReductionError(
            f"{name} = {value!r} is not allowed; expected an integer 1..40 or a list of one per flexible link "
            f"{[ld.index + 1 for ld in flex]}"
        )
    if len(vals) != len(flex):
        raise ReductionError(
            f"{name} = {value!r} is not allowed; expected one number or {len(flex)} (one per flexible link "
            f"{[ld.index + 1 for ld in flex]})"
        )
    for v in vals:
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 1 <= v <= 40:
            raise ReductionError(f"{name} = {value!r} is not allowed; expected integers 1..40")
    return [int(v) for v in vals]


def _with_modes(model: Model, of: list[int]) -> Model:
    """``model`` with N_i modes on flexible link i (recomputed where the count differs)."""
    if all(ld.n_modes == n for ld, n in zip(model.flexible, of)):
        return model
    modes = {}
    for ld, n in zip(model.flexible, of):
        bm = ld.modes
        modes[ld.index] = bm.truncated(n) if n <= bm.n else beam_modes(bm.length, bm.mass_per_length, bm.EI, n, bm.tip)
    links = list(model.arm.links)
    for ld, n in zip(model.flexible, of):
        links[ld.index] = dataclasses.replace(links[ld.index], modes=n,
                                              damping_ratio=_resize(links[ld.index].damping_ratio, n))
    return Model(model.arm.replace(links=tuple(links)), modes=modes, backend=model.backend)


def _resize(zeta, n):
    if zeta is None:
        return None
    z = list(zeta)
    return tuple((z + [z[-1]] * n)[:n])


class ReducedModel:
    """Common plumbing of reduced models: index sets, state maps, outputs through the full model.

    Attributes
    ----------
    full : the N-mode model the outputs are expressed in.
    keep : kept modes per flexible link.
    slow : indices in the full q of the reduced coordinates (θ, s); fast : indices of r.
    """

    kind = "reduced"

    def __init__(self, full: Model, keep: list[int]) -> None:
        self.full = full
        self.keep = keep
        self.arm = full.arm
        self.n_joints = full.n_joints
        slow = list(range(full.n_joints))
        fast: list[int] = []
        for ld, k in zip(full.flexible, keep):
            if not 1 <= k <= ld.n_modes:
                raise ReductionError(
                    f"keep = {k} is not allowed for link {ld.index + 1}; expected 1..{ld.n_modes} (of = {ld.n_modes})"
                )
            idx = list(range(ld.offset, ld.offset + ld.n_modes))
            slow += idx[:k]
            fast += idx[k:]
        self.slow = np.array(slow, dtype=int)
        self.fast = np.array(fast, dtype=int)
        self.n_q = self.slow.size
        self.n_state = 2 * self.n_q

    # ---- interface shared with Model
    @property
    def flexible(self):
        return self.full.flexible

    @property
    def backend(self) -> str:
        return self.full.backend

    def joints(self, y: NDArray) -> tuple[NDArray, NDArray]:
        return y[: self.n_joints], y[self.n_q : self.n_q + self.n_joints]

    def restrict(self, y_full: ArrayLike) -> NDArray:
        """Reduced state (θ, s, θ̇, ṡ) from a full state (q, q̇)."""
        y_full = np.asarray(y_full, dtype=float)
        n = self.full.n_q
        return np.concatenate([y_full[:n][self.slow], y_full[n:][self.slow]])

    def _embed(self, y: NDArray, r: NDArray | None = None) -> tuple[NDArray, NDArray]:
        q = np.zeros(self.full.n_q)
        qd = np.zeros(self.full.n_q)
        q[self.slow] = y[: self.n_q]
        qd[self.slow] = y[self.n_q :]
        if r is not None:
            q[self.fast] = r
        return q, qd

    def fast_coordinates(self, y: NDArray, tau: NDArray) -> NDArray:
        """r for a reduced state (zero for TGM)."""
        return np.zeros(self.fast.size)

    def coordinates(self, y: ArrayLike, tau: ArrayLike | None = None) -> tuple[NDArray, NDArray]:
        """Full (q, q̇) for reduced states: r from the manifold (ṙ = 0), zero for TGM."""
        y = np.asarray(y, dtype=float)
        if y.ndim == 1:
            t1 = np.zeros(self.n_joints) if tau is None else np.asarray(tau, dtype=float)
            return self._embed(y, self.fast_coordinates(y, t1))
        nt = y.shape[1]
        tau = np.zeros((self.n_joints, nt)) if tau is None else np.asarray(tau, dtype=float)
        qs, qds = zip(*(self._embed(y[:, k], self.fast_coordinates(y[:, k], tau[:, k])) for k in range(nt))) if nt else ((), ())
        return (np.array(qs).reshape(nt, self.full.n_q), np.array(qds).reshape(nt, self.full.n_q))

    def dissipation_power(self, y: NDArray) -> float:
        _, qd = self._embed(y)
        return float(qd @ self.full.D @ qd)

    def tip_deflection_ratio(self, y: NDArray) -> float:
        q, _ = self._embed(y)
        return self.full.tip_deflection_ratio(np.concatenate([q, np.zeros_like(q)]))

    def describe(self) -> str:
        parts = [f"link {ld.index + 1}: {k} of {ld.n_modes}" for ld, k in zip(self.full.flexible, self.keep)]
        return f"{self.kind}(" + ", ".join(parts) + f") (n_state = {self.n_state})"


class TGMModel(ReducedModel):
    """Galerkin truncation: the model of the first k modes (the same assembly, fewer modes)."""

    kind = "TGM"

    def __init__(self, full: Model, keep: list[int]) -> None:
        super().__init__(full, keep)
        modes = {ld.index: ld.modes.truncated(k) for ld, k in zip(full.flexible, keep)}
        if all(k == ld.n_modes for ld, k in zip(full.flexible, keep)):
            self.inner = full
        else:
            self.inner = Model(full.arm, modes=modes, backend=full.backend)
        self.K, self.D = self.inner.K, self.inner.D

    def rhs(self, t: float, y: NDArray, tau: NDArray) -> NDArray:
        return self.inner.rhs(t, y, tau)

    @property
    def has_state_jacobian(self) -> bool:
        return self.inner.has_state_jacobian

    def state_jacobian(self, y: NDArray, tau: NDArray):
        """The truncated model's Jacobian (see :meth:`Model.state_jacobian`)."""
        return self.inner.state_jacobian(y, tau)

    def forces(self, q: ArrayLike, qd: ArrayLike) -> tuple[NDArray, NDArray]:
        """(M, h) of the truncated model (for inverse dynamics and linearization)."""
        return self.inner.forces(q, qd)


class AIMModel(ReducedModel):
    """Approximate inertial manifold: fast modes slaved to (θ, s, θ̇, ṡ) and the input."""

    kind = "AIM"
    max_sweeps = 30
    tol = 1e-12

    def __init__(self, full: Model, keep: list[int], variant: str = "steady", tau: float | None = None) -> None:
        super().__init__(full, keep)
        if variant not in VARIANTS:
            raise ReductionError(f"variant = {variant!r} is not allowed; expected one of {', '.join(VARIANTS)}")
        self.variant = variant
        self.kind = f"AIM-{variant}"
        omega_next = [ld.modes.omega[k] for ld, k in zip(full.flexible, keep) if k < ld.n_modes]
        if tau is None:
            tau = 2 * np.pi / min(omega_next) if omega_next else np.inf
        elif not (np.isfinite(tau) and tau > 0) and tau != np.inf:
            raise ReductionError(f"tau = {tau!r} is not allowed; expected a step length > 0 (s)")
        self.tau = float(tau)
        self.galerkin = TGMModel(full, keep) if variant == "postprocessed" else None
        self.K = full.K[np.ix_(self.slow, self.slow)]
        self.D = full.D[np.ix_(self.slow, self.slow)]
        self._r_last = np.zeros(self.fast.size)
        self.sweeps = 0  # total fixed-point sweeps (a cost counter)

    def _solve(self, y: NDArray, tau: NDArray, r0: NDArray, steady: bool) -> tuple[NDArray, NDArray]:
        """(ä, r) on the manifold for reduced state y under torque tau."""
        full = self.full
        s, f = self.slow, self.fast
        q, qd = self._embed(y, r0)
        Bt = full.generalized_force(tau)
        if full.backend == "numba":
            inv = 0.0 if steady or not np.isfinite(self.tau) else 1.0 / self.tau
            a_dd, sweeps = kernels.aim_solve(full._packed, q, qd, Bt, s, f, inv, steady or inv == 0.0,
                                             self.tol, self.max_sweeps)
            if sweeps == -2:
                raise ModelError("AIM: a mass or stiffness block is not positive definite at this state")
            if sweeps < 0:
                raise ModelError(
                    f"AIM: the fast-mode fixed point did not converge in {self.max_sweeps} sweeps "
                    f"(‖Δr‖/‖r‖ > {self.tol:g}); the slow state is far from the manifold's validity"
                )
            self.sweeps += sweeps
            return a_dd, q[f]
        Krr = full.K[np.ix_(f, f)]
        r = r0.copy()
        for _ in range(self.max_sweeps):
            q[f] = r
            M, h = full.forces(q, qd)
            self.sweeps += 1
            a_dd = np.linalg.solve(M[np.ix_(s, s)], Bt[s] - h[s])
            if f.size == 0:
                return a_dd, r
            n_r = h[f] - Krr @ r
            S = Krr
            if not steady and np.isfinite(self.tau):
                S = Krr + M[np.ix_(f, f)] / self.tau**2 + full.D[np.ix_(f, f)] / self.tau
            r_new = np.linalg.solve(S, -M[np.ix_(f, s)] @ a_dd - n_r)
            done = np.linalg.norm(r_new - r) <= self.tol * (np.linalg.norm(r_new) + 1e-300)
            r = r_new
            if done:  # ä was computed with the previous r, equal to 1e-12 relative
                return a_dd, r
        raise ModelError(
            f"AIM: the fast-mode fixed point did not converge in {self.max_sweeps} sweeps "
            f"(‖Δr‖/‖r‖ > {self.tol:g}); the slow state is far from the manifold's validity"
        )

    @property
    def has_state_jacobian(self) -> bool:
        return self.galerkin is not None and self.galerkin.has_state_jacobian

    def state_jacobian(self, y: NDArray, tau: NDArray):
        """The post-processed variant integrates TGM(k); the slaved variants use scipy's differences."""
        return self.galerkin.state_jacobian(y, tau) if self.galerkin is not None else None

    def rhs(self, t: float, y: NDArray, tau: NDArray) -> NDArray:
        if self.galerkin is not None:
            return self.galerkin.rhs(t, y, tau)
        a_dd, r = self._solve(y, tau, self._r_last, steady=self.variant == "steady")
        self._r_last = r
        return np.concatenate([y[self.n_q :], a_dd])

    def fast_coordinates(self, y: NDArray, tau: NDArray) -> NDArray:
        """r on the manifold (steady for 'steady' and 'postprocessed', Euler for 'euler')."""
        _, r = self._solve(y, np.asarray(tau, dtype=float), self._r_last.copy(), steady=self.variant != "euler")
        return r

    def residual(self, y: NDArray, tau: NDArray) -> NDArray:
        """Fast rows of the full equations with r̈ = ṙ = 0 at the manifold point (zero for 'steady')."""
        a_dd, r = self._solve(y, tau, self._r_last.copy(), steady=True)
        q, qd = self._embed(y, r)
        M, h = self.full.forces(q, qd)
        qdd = np.zeros(self.full.n_q)
        qdd[self.slow] = a_dd
        return (M @ qdd + h - self.full.generalized_force(tau))[self.fast]


@dataclass(frozen=True)
class TGM:
    """Galerkin truncation reductor: keep the first ``keep`` modes of each flexible link."""

    keep: int | Sequence[int]

    def reduce(self, model: Model) -> TGMModel:
        keep = _per_link(self.keep, model, "keep", [ld.n_modes for ld in model.flexible])
        return TGMModel(model, keep)


@dataclass(frozen=True)
class AIM:
    """Approximate inertial manifold reductor: ``keep`` slow modes of ``of`` per flexible link."""

    keep: int | Sequence[int]
    of: int | Sequence[int] | None = None
    variant: str = "steady"
    tau: float | None = None

    def reduce(self, model: Model) -> AIMModel:
        of = _per_link(self.of, model, "of", [ld.n_modes for ld in model.flexible])
        full = _with_modes(model, of)
        keep = _per_link(self.keep, full, "keep", of)
        return AIMModel(full, keep, self.variant, self.tau)


def reduce(model: Model, settings) -> Model | ReducedModel:
    """Reduce ``model`` per scenario ``[reduction]`` settings (method, keep, of, variant, tau)."""
    if settings.method == "full":
        return model
    if settings.method == "tgm":
        if settings.of is not None:
            model = _with_modes(model, _per_link(settings.of, model, "of", []))
        return TGM(settings.keep if settings.keep is not None else [ld.n_modes for ld in model.flexible]).reduce(model)
    if settings.method == "aim":
        if settings.keep is None:
            raise ReductionError("reduction.keep is required for method = 'aim'")
        return AIM(settings.keep, settings.of, settings.variant, settings.tau).reduce(model)
    raise ReductionError(f"reduction.method = {settings.method!r} is not allowed; expected full, tgm or aim")
