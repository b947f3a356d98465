"""TGM and AIM reductors (see the package docstring for the equations)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..equations import dynamics as dy
from ..equations.dynamics import Form
from ..equations.model import Model, ModelBase
from ..modes.beam import beam_modes
from ..schema import AIM_VARIANTS

__all__ = ["TGM", "AIM", "reduce", "ReducedModel", "TGMModel", "AIMModel", "ReductionError"]

VARIANTS = AIM_VARIANTS


class ReductionError(ValueError):
    """Bad reduction settings (keep/of out of range, unknown variant)."""


def _per_link(value: int | Sequence[int] | None, model: Model, name: str, default: Sequence[int]) -> list[int]:
    """One count per flexible link from a number, a list or None."""
    flex = model.flexible
    if value is None:
        return list(default)
    if not flex:  # (nothing to keep: a count would be ignored)
        raise ReductionError(f"{name} = {value!r} is not allowed: the arm has no flexible link, so there are no modes "
                             "to keep or slave (simulate the model itself)")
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
        links = ", ".join(str(ld.index + 1) for ld in flex)
        expected = (f"one number (link {links} is the only flexible link)" if len(flex) == 1 else
                    f"one number or a list of {len(flex)}, one per flexible link (links {links})")
        raise ReductionError(f"{name} = {value!r} is not allowed; expected {expected}")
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
                                              damping_ratio=_resize(links[ld.index].damping_ratio, n, ld.index + 1))
    return Model(model.arm.replace(links=tuple(links)), modes=modes)


def _resize(zeta, n: int, link: int):
    """A per-mode damping_ratio for n modes: its first n, or one value for more (distinct ones cannot be extended,
    as :meth:`Arm.with_modes` refuses)."""
    if zeta is None:
        return None
    z = list(zeta)
    if n <= len(z):
        return tuple(z[:n])
    if any(v != z[0] for v in z):
        raise ReductionError(f"of = {n} is not allowed for link {link}: its damping_ratio = {z} has distinct values "
                             f"for {len(z)} modes, and none for the others; give the link one per mode for {n} modes")
    return (z[0],) * n


class ReducedModel(ModelBase):
    """Common plumbing of reduced models: the slow/fast partition of the full model's coordinates.

    Attributes
    ----------
    full : the N-mode model the outputs are expressed in.
    keep : kept modes per flexible link.
    slow : indices in the full q of the reduced coordinates (θ, s); fast : indices of r.
    """

    kind = "reduced"

    def __init__(self, full: Model, keep: list[int]) -> None:
        self._full = full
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
        self.slow = np.array(slow, dtype=np.int64)
        self.fast = np.array(fast, dtype=np.int64)
        self.n_q = self.slow.size
        self.n_state = 2 * self.n_q
        self._K = full.K[np.ix_(self.slow, self.slow)]
        self._D = full.D[np.ix_(self.slow, self.slow)]

    @property
    def full(self) -> Model:
        return self._full

    @property
    def own_index(self) -> NDArray:
        """The reduced coordinates (θ, s) in the full q."""
        return self.slow

    @property
    def flexible(self):
        return self._full.flexible

    def fast_coordinates(self, y: NDArray, tau: NDArray) -> NDArray:
        """r for a reduced state (zero for TGM; on the manifold for AIM)."""
        return self.coordinates(y, tau)[0][self.fast]

    @property
    def label(self) -> str:
        """"TGM 2 of 10", "AIM 1 of 3" ("AIM (implicit Euler) …", "AIM (post-processed) …" for the variants)."""
        name = {"AIM-steady": "AIM", "AIM-euler": "AIM (implicit Euler)",
                "AIM-postprocessed": "AIM (post-processed)"}.get(self.kind, self.kind)
        return f"{name} " + " + ".join(f"{k} of {ld.n_modes}" for ld, k in zip(self._full.flexible, self.keep))

    def describe(self) -> str:
        parts = [f"link {ld.index + 1}: {k} of {ld.n_modes}" for ld, k in zip(self._full.flexible, self.keep)]
        return f"{self.kind}(" + ", ".join(parts) + f") (n_state = {self.n_state})"


class TGMModel(ReducedModel):
    """Galerkin truncation: the model of the first k modes (its own kernel, fewer modes)."""

    kind = "TGM"

    def __init__(self, full: Model, keep: list[int]) -> None:
        super().__init__(full, keep)
        if all(k == ld.n_modes for ld, k in zip(full.flexible, keep)):
            self.inner = full
        else:
            modes = {ld.index: ld.modes.truncated(k) for ld, k in zip(full.flexible, keep)}
            self.inner = Model(full.arm, modes=modes)

    @property
    def kernel_index(self) -> NDArray:
        """The truncated kernel's coordinates in the full q: the kept ones."""
        return self.slow

    @property
    def form(self) -> Form:
        return self.inner.form

    def forces(self, q: ArrayLike, qd: ArrayLike) -> tuple[NDArray, NDArray]:
        """(M, h) of the truncated model (for inverse dynamics and linearization)."""
        return self.inner.forces(q, qd)


class AIMModel(ReducedModel):
    """Approximate inertial manifold: fast modes slaved to (θ, s, θ̇, ṡ) and the input."""

    kind = "AIM"
    tol = 1e-12
    max_iter = 20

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
        euler = variant == "euler" and np.isfinite(self.tau)
        self._steady = self._manifold_form(dy.STEADY, 0.0)
        self._slaved = self._manifold_form(dy.EULER, 1.0 / self.tau) if euler else self._steady
        self.galerkin = TGMModel(full, keep) if variant == "postprocessed" else None

    @property
    def kernel_index(self) -> NDArray:
        """The manifold's kernel is the full model's: every coordinate."""
        return self._full.own_index

    def _manifold_form(self, manifold: int, inv_tau: float) -> Form:
        kd = self._full.form.kd
        if self.fast.size == 0:
            manifold = dy.NONE
        return Form(kd=kd, slow=self.slow, fast=self.fast, manifold=manifold, inv_tau=inv_tau, tol=self.tol,
                    max_iter=self.max_iter)

    @property
    def form(self) -> Form:
        """The integrated dynamics: TGM(k) for 'postprocessed', else the slaved model."""
        return self.galerkin.form if self.galerkin is not None else self._slaved

    @property
    def output_form(self) -> Form:
        """The slaved form: the full coordinates of a state are on its manifold (also for 'postprocessed')."""
        return self._slaved

    def residual(self, y: NDArray, tau: NDArray) -> NDArray:
        """Fast rows of the full equations with r̈ = ṙ = 0 at the steady manifold point (zero when solved)."""
        y = np.ascontiguousarray(y, dtype=float)
        tau = np.ascontiguousarray(tau, dtype=float)
        ws = dy.scratch(self._steady)
        out = np.empty(self.n_state)
        status = dy.dynamics(y, tau, out, self._steady, ws)
        self._status(status)
        q, qd = ws.y3[0].copy(), ws.y3[1].copy()
        M, h = self._full.forces(q, qd)
        qdd = np.zeros(self._full.n_q)
        qdd[self.slow] = out[self.n_q :]
        return (M @ qdd + h - self._full.generalized_force(tau))[self.fast]


@dataclass(frozen=True)
class TGM:
    """Galerkin truncation reductor: keep the first ``keep`` modes of each flexible link."""

    keep: int | Sequence[int]

    def reduce(self, model: Model) -> TGMModel:
        keep = _per_link(self.keep, model, "keep", [ld.n_modes for ld in model.flexible])
        return TGMModel(model, keep)


@dataclass(frozen=True)
class AIM:
    """Approximate inertial manifold reductor: ``keep`` slow modes of ``of`` per flexible link.

    ``keep`` equal to ``of`` on every link slaves nothing and is TGM(``keep``) (a scenario's ``[reduction]``
    refuses it as a likely slip; here it lets a loop over ``keep`` run to ``of``)."""

    keep: int | Sequence[int]
    of: int | Sequence[int] | None = None
    variant: str = "steady"
    tau: float | None = None

    def reduce(self, model: Model) -> AIMModel:
        if self.tau is not None and self.variant != "euler":
            raise ReductionError(f"tau = {self.tau!r} does not apply to variant = {self.variant!r}: it is the step of "
                                 "the 'euler' variant's manifold")
        of = _per_link(self.of, model, "of", [ld.n_modes for ld in model.flexible])
        full = _with_modes(model, of)
        keep = _per_link(self.keep, full, "keep", of)
        return AIMModel(full, keep, self.variant, self.tau)


def _tgm(model: Model, settings) -> TGMModel:
    if settings.of is not None:
        model = _with_modes(model, _per_link(settings.of, model, "of", []))
    return TGM(settings.keep if settings.keep is not None else [ld.n_modes for ld in model.flexible]).reduce(model)


def _aim(model: Model, settings) -> AIMModel:
    if settings.keep is None:
        raise ReductionError("reduction.keep is required for method = 'aim'")
    return AIM(settings.keep, settings.of, settings.variant, settings.tau).reduce(model)


#: [reduction] method -> how a scenario's settings (keep, of, variant, tau) reduce a model. A new reductor is a
#: class here, an entry in this table and its name in flexarm.schema.REDUCTION_METHODS.
REDUCTORS: dict[str, Callable[[Model, Any], ReducedModel]] = {"tgm": _tgm, "aim": _aim}


def reduce(model: Model, settings) -> Model | ReducedModel:
    """Reduce ``model`` per scenario ``[reduction]`` settings (method, keep, of, variant, tau)."""
    if settings.method == "full":
        return model
    try:
        reductor = REDUCTORS[settings.method]
    except KeyError:
        raise ReductionError(f"reduction.method = {settings.method!r} is not allowed; expected full or "
                             f"{' or '.join(REDUCTORS)}") from None
    return reductor(model, settings)
