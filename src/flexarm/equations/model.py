"""The equations of motion of a planar arm of rigid and Euler–Bernoulli links, and the model protocol.

    M(q) q̈ + c(q, q̇) + D q̇ + K q + g(q) = B τ,      q = (θ1 … θn, e_1 …, e_2 …)

:class:`Model` is immutable data: the arm, its modes, K, D, B and the modal tensors of the one
compiled kernel (:mod:`flexarm.equations.kernel`). Every model — full, Galerkin-truncated, slaved on
an inertial manifold — offers the same :class:`DynamicsModel` protocol: its sizes, its compiled
:class:`~flexarm.equations.dynamics.Form`, ẏ and its exact Jacobian, and the map back to the full
model's coordinates. Simulation, inverse dynamics and linearization use only the protocol.

Kinematics (docs/conventions.md): link i's base frame is at angle αᵢ = αᵢ₋₁ + θᵢ (+ w'ᵢ₋₁(L) when
``tip_slope_coupling``); a beam point at x is at oᵢ + R(αᵢ)[x + u(x), w(x)] with
w = Σ φₖ eₖ and, with ``geometric_stiffening``, the axial foreshortening u = −½∫₀ˣ w'² dξ
(``beam_kinematics = "second-order"``), or at oᵢ + R(αᵢ)∫₀ˣ (cos ψ, sin ψ) dξ with the slope angle
ψ = Σ φₖ' eₖ (``"exact"``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Mapping, NamedTuple, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..description import Arm, FlexibleLink, RigidLink
from ..modes.beam import BeamModes
from ..modes.loads import link_modes
from . import dynamics as dy
from . import kernel as kn

if TYPE_CHECKING:  # pragma: no cover
    from .symbolic import CasadiModel

__all__ = ["Model", "ModelBase", "LinkData", "ModelError", "DynamicsModel", "Evaluator", "Frames", "SLAVING"]


class ModelError(ValueError):
    """A state or input that the equations cannot take (wrong size, not finite)."""


@dataclass(frozen=True)
class LinkData:
    """Per-link data of a model: the link, its modes (None for a rigid link) and its first modal index."""

    index: int
    link: RigidLink | FlexibleLink
    modes: BeamModes | None = None
    offset: int = 0  # first modal coordinate in q

    @property
    def n_modes(self) -> int:
        return 0 if self.modes is None else self.modes.n

    @property
    def modal(self) -> slice:
        return slice(self.offset, self.offset + self.n_modes)

    @property
    def tip_value(self) -> NDArray:
        """φ(L) of the link's modes."""
        return self.modes.tip_value

    @property
    def tip_slope(self) -> NDArray:
        """φ'(L) of the link's modes."""
        return self.modes.tip_slope


#: how a model's fast coordinates follow its state (:attr:`DynamicsModel.slaved`).
SLAVING = ("none", "steady", "euler")


class Frames(NamedTuple):
    """The geometry of the arm at each row of q (from :func:`~flexarm.equations.kernel.frames`)."""

    origins: NDArray  # (nt, n_links + 1, 2) base of every link (m); the last row is the end effector
    angles: NDArray  # (nt, n_links + 1) angle of every link's base frame (rad); the last: the end effector's frame
    tips: NDArray  # (nt, n_links, 2) every link's tip in its own base frame (x + u(L), w(L)) (m)


@runtime_checkable
class DynamicsModel(Protocol):
    """What every flexarm model offers (full, TGM and AIM alike): the only door between the layers.

    Simulation, inverse dynamics, linearization, outputs, control and the environment use these members
    and nothing else of a model. A new reductor returns an object with them (usually a subclass of
    :class:`ModelBase`, which implements the generic ones from ``form`` and the index maps).
    """

    arm: Arm
    n_joints: int
    n_q: int  # coordinates of the model's own state
    n_state: int  # 2 n_q

    @property
    def full(self) -> "Model": ...  # the model whose coordinates outputs are expressed in

    @property
    def form(self) -> dy.Form: ...  # the compiled evaluation of ẏ

    @property
    def output_form(self) -> dy.Form: ...  # the evaluation that reconstructs the full coordinates

    @property
    def own_index(self) -> NDArray: ...  # the model's coordinates in the full q (joints first)

    @property
    def kernel_index(self) -> NDArray: ...  # the coordinates of the form's kernel in the full q

    @property
    def slaved(self) -> str: ...  # "none", "steady" or "euler": how fast coordinates follow the state

    @property
    def reconstruction(self) -> str: ...  # the same for the output_form (a post-processed AIM: "steady")

    @property
    def flexible(self) -> tuple[LinkData, ...]: ...

    @property
    def D(self) -> NDArray: ...  # damping of the model's own coordinates

    @property
    def K(self) -> NDArray: ...

    @property
    def stiffness_ratio(self) -> float: ...  # fastest / slowest retained time scale

    def evaluator(self) -> "Evaluator": ...

    def rhs(self, t: float, y: NDArray, tau: ArrayLike) -> NDArray: ...

    def state_jacobian(self, y: NDArray, tau: ArrayLike) -> tuple[NDArray, NDArray]: ...

    def coordinates(self, y: ArrayLike, tau: ArrayLike | None = None) -> tuple[NDArray, NDArray]: ...

    def embed(self, y: NDArray) -> tuple[NDArray, NDArray]: ...

    def restrict(self, y_full: ArrayLike) -> NDArray: ...

    def joints(self, y: NDArray) -> tuple[NDArray, NDArray]: ...

    def describe(self) -> str: ...


def entry_point(dispatcher, args: tuple):
    """The entry point of the overload of the compiled function ``dispatcher`` that ``args`` just ran: its only one,
    so that later calls skip numba's typing of the arguments in Python (about 7 µs for an evaluation's named
    tuples, 1.4 ms for the loop's), else the one of their types. Call it only with arguments of those types."""
    overloads = dispatcher.overloads
    if len(overloads) == 1:
        return next(iter(overloads.values())).entry_point
    cres = overloads.get(tuple(dispatcher.typeof_pyval(a) for a in args))
    return cres.entry_point if cres is not None else dispatcher


class Evaluator:
    """A per-run workspace bound to a model's compiled form: ẏ, its Jacobian and the divergence test.

    Warm-started: a slaved model's manifold is solved from the previous call's amplitudes, to the
    form's tolerance (the answer depends on the call history only below it).
    """

    def __init__(self, model: "DynamicsModel") -> None:
        self.model = model
        self.form = model.form
        self.scratch = dy.scratch(self.form)
        n = model.n_state
        self._Jy = np.zeros((n, n))
        self._Jtau = np.zeros((n, model.n_joints))
        self._dynamics = None  # the compiled evaluation's own entry point, after the first call

    def rhs(self, y: NDArray, tau: NDArray) -> tuple[NDArray, int]:
        """(ẏ, status); status < 0 names a failure in :data:`flexarm.equations.dynamics.STATUS`."""
        out = np.empty(self.model.n_state)
        y, tau = self._checked(y, tau)
        args = (y, tau, out, self.form, self.scratch)
        if self._dynamics is None:
            status = dy.dynamics(*args)
            self._dynamics = entry_point(dy.dynamics, args)
            return out, status
        return out, self._dynamics(*args)

    def _checked(self, y: NDArray, tau: NDArray) -> tuple[NDArray, NDArray]:
        """y and τ as contiguous float arrays of the model's sizes (the compiled code checks no bounds)."""
        y, tau = np.ascontiguousarray(y, dtype=float), np.ascontiguousarray(tau, dtype=float)
        n, nj = self.model.n_state, self.model.n_joints
        if y.shape != (n,) or tau.shape != (nj,):
            raise ModelError(f"y must have shape ({n},) and tau ({nj},) for {self.model.describe()}; got "
                             f"{y.shape} and {tau.shape}")
        return y, tau

    def margin(self, y: NDArray, tau: NDArray) -> float:
        """:func:`~flexarm.equations.kernel.divergence_margin` of the state y under τ (slaved coordinates on the
        manifold): > 0 inside the model's range; NaN when the state cannot be evaluated."""
        _, status = self.rhs(y, tau)
        if status < 0:
            return float("nan")
        return float(kn.divergence_margin(self.scratch.y3[0], self.form.kd))

    def jacobian(self, y: NDArray, tau: NDArray) -> tuple[NDArray, NDArray, int]:
        """(∂ẏ/∂y at fixed τ, ∂ẏ/∂τ, status), exact to round-off."""
        y, tau = self._checked(y, tau)
        if self.model.slaved != "none":
            return _manifold_jacobian(self, y, tau)
        status = dy.state_jacobian(y, tau, self._Jy, self._Jtau, self.form, self.scratch)
        return self._Jy.copy(), self._Jtau.copy(), status


def _read_only(a: NDArray) -> NDArray:
    """A view of ``a`` that refuses writes (the array itself keeps its type for the compiled code)."""
    v = a.view()
    v.flags.writeable = False
    return v


def _manifold_jacobian(ev: Evaluator, y: NDArray, tau: NDArray) -> tuple[NDArray, NDArray, int]:
    """Jacobian of a slaved model by central differences of the converged manifold (tolerance 1e-12)."""
    y = np.asarray(y, dtype=float)
    tau = np.asarray(tau, dtype=float)
    f0, st = ev.rhs(y, tau)
    if st < 0:
        return np.full((y.size, y.size), np.nan), np.full((y.size, tau.size), np.nan), st
    cols = []
    for vec, other, which in ((y, tau, 0), (tau, y, 1)):
        J = np.zeros((y.size, vec.size))
        for j in range(vec.size):
            hstep = 1e-6 * max(1.0, abs(vec[j]))
            vp, vm = vec.copy(), vec.copy()
            vp[j] += hstep
            vm[j] -= hstep
            fp, s1 = ev.rhs(vp, other) if which == 0 else ev.rhs(other, vp)
            fm, s2 = ev.rhs(vm, other) if which == 0 else ev.rhs(other, vm)
            if min(s1, s2) < 0:
                return np.full((y.size, y.size), np.nan), np.full((y.size, tau.size), np.nan), min(s1, s2)
            J[:, j] = (fp - fm) / (2 * hstep)
        cols.append(J)
    return cols[0], cols[1], 0


class ModelBase:
    """The protocol's shared implementation: everything follows from ``form`` and the index maps.

    Subclasses set ``arm``, ``n_joints``, ``n_q``, ``n_state``, the stiffness and damping of their own
    coordinates (``_K``, ``_D``) and provide ``full``, ``form``, ``own_index``, ``kernel_index`` and
    ``flexible``; ``output_form`` and ``slaved`` default to the model's own form.
    """

    arm: Arm
    n_joints: int
    n_q: int
    n_state: int
    _K: NDArray
    _D: NDArray

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.describe()}: n_state = {self.n_state}>"

    @property
    def label(self) -> str:
        """A short name a person reads in a legend: "full, 10 modes", "rigid" (reduced models: "AIM 1 of 3")."""
        modes = [ld.n_modes for ld in self.flexible]
        return "full, " + " + ".join(str(m) for m in modes) + " modes" if modes else "rigid"

    def _repr_html_(self) -> str:
        from ..display import html_table

        rows = [[ld.index + 1, ld.n_modes, ", ".join(f"{f:.5g}" for f in ld.modes.frequency_hz)]
                for ld in self.flexible]
        return html_table(f"{type(self).__name__}: {self.describe()}, n_state = {self.n_state}", rows,
                          ["flexible link", "modes", "clamped-link frequencies with the tip load (Hz)"],
                          note=f"{self.n_joints} joints; slaved coordinates: {self.slaved}")

    @property
    def K(self) -> NDArray:
        """Stiffness of the model's own coordinates (a read-only view: the model is immutable)."""
        return _read_only(self._K)

    @property
    def D(self) -> NDArray:
        """Damping of the model's own coordinates (a read-only view)."""
        return _read_only(self._D)

    @property
    def output_form(self) -> dy.Form:
        """The evaluation that reconstructs the full model's coordinates from a state (its own form)."""
        return self.form

    @property
    def slaved(self) -> str:
        """How the fast coordinates follow the state: "none", "steady" or "euler" (:data:`SLAVING`)."""
        return SLAVING[self.form.manifold]

    @property
    def reconstruction(self) -> str:
        """How :meth:`coordinates` finds the fast coordinates: "none", "steady" or "euler" (of ``output_form``)."""
        return SLAVING[self.output_form.manifold]

    def to_casadi(self) -> "CasadiModel":
        """The model's equations as CasADi functions — f(x, u) → ẋ, M(q), h(q, q̇), the outputs — made from the
        kernel's own code run on symbols (:mod:`~flexarm.equations.symbolic`; needs casadi)."""
        from .symbolic import to_casadi

        return to_casadi(self)

    def _status(self, status: int) -> None:
        if status < 0:
            raise ModelError(f"{self.describe()}: {dy.STATUS.get(status, f'status {status}')}")

    def evaluator(self) -> Evaluator:
        """A fresh per-run workspace for repeated evaluations."""
        return Evaluator(self)

    def rhs(self, t: float, y: NDArray, tau: ArrayLike) -> NDArray:
        """ẏ for y = (q, q̇) under joint torques ``tau`` (a fresh workspace per call; use :meth:`evaluator`
        for repeated calls)."""
        out, status = self.evaluator().rhs(y, np.atleast_1d(np.asarray(tau, dtype=float)))
        self._status(status)
        return out

    def state_jacobian(self, y: NDArray, tau: ArrayLike) -> tuple[NDArray, NDArray]:
        """(∂ẏ/∂y at fixed τ, ∂q̈/∂τ): exact complex-step derivatives of the compiled evaluation."""
        Jy, Jtau, status = self.evaluator().jacobian(y, np.atleast_1d(np.asarray(tau, dtype=float)))
        self._status(status)
        return Jy, Jtau[self.n_q:]

    def joints(self, y: NDArray) -> tuple[NDArray, NDArray]:
        """Joint angles and rates from a state y."""
        return y[: self.n_joints], y[self.n_q : self.n_q + self.n_joints]

    def dissipation_power(self, y: NDArray) -> float:
        """q̇ᵀ D q̇ for a state y (W)."""
        qd = np.asarray(y)[self.n_q :]
        return float(qd @ self.D @ qd)

    def divergence_margin(self, y: NDArray, tau: ArrayLike | None = None) -> float:
        """How far the state y (under torques τ, default zero) is from the limit of the model: > 0 inside
        (:func:`~flexarm.equations.kernel.divergence_margin`, on the kernel's coordinates)."""
        tau = np.zeros(self.n_joints) if tau is None else np.atleast_1d(np.asarray(tau, dtype=float))
        return self.evaluator().margin(np.asarray(y, dtype=float), tau)

    def embed(self, y: NDArray) -> tuple[NDArray, NDArray]:
        """(q, q̇) of the full model from the state's own coordinates (the others zero; for slaved
        coordinates on the manifold use :meth:`coordinates`)."""
        nf = self.full.n_q
        q, qd = np.zeros(nf), np.zeros(nf)
        idx = self.own_index
        y = np.asarray(y, dtype=float)
        q[idx] = y[: self.n_q]
        qd[idx] = y[self.n_q :]
        return q, qd

    def restrict(self, y_full: ArrayLike) -> NDArray:
        """A state of this model from a state (q, q̇) of its full model."""
        y_full = np.asarray(y_full, dtype=float)
        n = self.full.n_q
        return np.concatenate([y_full[:n][self.own_index], y_full[n:][self.own_index]])

    def coordinates(self, y: ArrayLike, tau: ArrayLike | None = None) -> tuple[NDArray, NDArray]:
        """(q, q̇) of the full model for states y of shape (n_state,) → (n_q,) or (n_state, nt) → (nt, n_q).

        Slaved coordinates come from the model's manifold at the torques ``tau`` (ṙ = 0); dropped
        ones are zero.
        """
        y = np.asarray(y, dtype=float)
        one = y.ndim == 1
        Y = y[:, None] if one else y
        nt = Y.shape[1]
        T = np.zeros((self.n_joints, nt)) if tau is None else np.asarray(tau, dtype=float).reshape(self.n_joints, nt)
        form = self.output_form
        kq = form.kd.nq
        Q, QD = np.zeros((nt, kq)), np.zeros((nt, kq))
        Ys = self._output_state(Y)
        if form.fast.size == 0:  # no slaved coordinates: the state's own (q, q̇) in the kernel's order
            ns = form.slow.size
            Q[:, form.slow], QD[:, form.slow] = Ys[:ns].T, Ys[ns:].T
        else:
            status = dy.reconstruct(np.ascontiguousarray(Ys.T), np.ascontiguousarray(T.T), form, dy.scratch(form),
                                    Q, QD)
            self._status(status)
        nf = self.full.n_q
        q, qd = np.zeros((nt, nf)), np.zeros((nt, nf))
        q[:, self.kernel_index] = Q
        qd[:, self.kernel_index] = QD
        return (q[0], qd[0]) if one else (q, qd)

    def _output_state(self, Y: NDArray) -> NDArray:
        return Y

    @property
    def stiffness_ratio(self) -> float:
        """Fastest over slowest time scale of the retained linear modal dynamics (1 without modes).

        Each retained mode with stiffness ω² and damping d has the eigenvalues of s² + d s + ω² = 0;
        the ratio of the largest to the smallest |s| over all retained modes measures stiffness.
        """
        K, D = self.K, self.D
        nj = self.n_joints
        if self.n_q == nj:
            return 1.0
        w2 = np.diag(K)[nj:]
        d = np.diag(D)[nj:]
        disc = np.sqrt((d * d - 4 * w2).astype(complex))
        s = np.abs(np.concatenate([(-d + disc) / 2, (-d - disc) / 2]))
        s = s[s > 0]
        return float(s.max() / s.min()) if s.size else 1.0


class Model(ModelBase):
    """Equations of motion of a planar flexible arm (immutable once built).

    Parameters
    ----------
    arm : the arm description.
    modes : optional modes per flexible link (0-based link index → BeamModes); by default computed
        from each link's ``mode_shapes`` and ``modes`` fields at joint angles ``theta_ref``.
    theta_ref : joint angles at which configuration-dependent tip loads are evaluated (default 0).

    Notes
    -----
    The state of the first-order system is y = (q, q̇). ``rhs(t, y, tau)`` returns ẏ.
    """

    def __init__(
        self,
        arm: Arm,
        modes: Mapping[int, BeamModes] | None = None,
        theta_ref: ArrayLike | None = None,
    ) -> None:
        if not isinstance(arm, Arm):
            raise ModelError(f"arm = {arm!r} is not allowed; expected an Arm (Arm.from_toml(path) reads a file)")
        self.arm = arm
        self.n_joints = arm.n_links
        modes = dict(modes) if modes is not None else link_modes(arm, theta_ref)
        links: list[LinkData] = []
        offset = arm.n_links
        for i, link in enumerate(arm.links):
            if isinstance(link, FlexibleLink):
                if i not in modes:
                    raise ModelError(f"link {i + 1} (flexible): no modes given")
                bm = modes[i]
                for key in ("length", "mass_per_length", "EI"):  # modes of another beam make another arm
                    mine, theirs = float(getattr(link, key)), float(getattr(bm, key))
                    if not np.isclose(theirs, mine, rtol=1e-12, atol=0.0):
                        raise ModelError(f"modes[{i}]: the modes are of a beam with {key} = {theirs:g}; link {i + 1} "
                                         f"has {key} = {mine:g}")
                links.append(LinkData(index=i, link=link, modes=bm, offset=offset))
                offset += modes[i].n
            else:
                links.append(LinkData(index=i, link=link))
        self.links: tuple[LinkData, ...] = tuple(links)
        self.n_q = offset
        self.n_state = 2 * offset
        self._K = self._stiffness()
        self._D = self._damping()
        self.B = np.vstack([np.eye(self.n_joints), np.zeros((self.n_q - self.n_joints, self.n_joints))])
        self._kd = kn.kernel_data(arm, self.links, self._K, self._D, self.n_q)
        self._form = dy.Form(kd=self._kd, slow=np.arange(self.n_q, dtype=np.int64), fast=np.zeros(0, np.int64),
                             manifold=dy.NONE, inv_tau=0.0, tol=0.0, max_iter=1)
        self._index = np.arange(self.n_q)

    # ------------------------------------------------------------------ protocol
    @property
    def full(self) -> "Model":
        """The model whose coordinates the outputs are expressed in (itself)."""
        return self

    @property
    def form(self) -> dy.Form:
        return self._form

    @property
    def own_index(self) -> NDArray:
        """The model's coordinates in the full q: all of them."""
        return self._index

    @property
    def kernel_index(self) -> NDArray:
        return self._index

    @property
    def flexible(self) -> tuple[LinkData, ...]:
        """The flexible links' data, inner to outer."""
        return tuple(ld for ld in self.links if ld.modes is not None)

    def _stiffness(self) -> NDArray:
        K = np.zeros((self.n_q, self.n_q))
        for ld in self.flexible:
            S = ld.modes.integrals.stiffness
            K[ld.modal, ld.modal] = 0.5 * (S + S.T)
        return K

    def _damping(self) -> NDArray:
        D = np.zeros((self.n_q, self.n_q))
        for i, link in enumerate(self.arm.links):
            D[i, i] = link.joint_damping  # viscous joint friction −b θ̇ᵢ
        for ld in self.flexible:
            link = ld.link
            block = link.kelvin_voigt * self._K[ld.modal, ld.modal]
            if link.damping_ratio is not None:
                zeta = np.asarray(link.damping_ratio, dtype=float)[: ld.n_modes]
                block = block + np.diag(2.0 * zeta * ld.modes.omega)
            D[ld.modal, ld.modal] = block
        return D

    # ------------------------------------------------------------------ evaluation (the one kernel)
    def _check(self, q: ArrayLike, qd: ArrayLike | None) -> tuple[NDArray, NDArray]:
        q = np.ascontiguousarray(q, dtype=float)
        qd = np.zeros(self.n_q) if qd is None else np.ascontiguousarray(qd, dtype=float)
        if q.shape != (self.n_q,):
            raise ModelError(f"q must have shape ({self.n_q},) (the coordinates of {self.describe()}); got {q.shape}")
        if qd.shape != (self.n_q,):
            raise ModelError(f"qd must have shape ({self.n_q},), as q; got {qd.shape}")
        return q, qd

    def _terms(self, q: ArrayLike, qd: ArrayLike | None) -> tuple[kn.Work, float]:
        q, qd = self._check(q, qd)
        w = kn.work(self._kd)
        Vg = kn.forces(q, qd, self._kd, w)
        return w, float(Vg)

    def mass_matrix(self, q: ArrayLike) -> NDArray:
        """M(q), symmetric positive definite (n_q, n_q)."""
        return self._terms(q, None)[0].M.copy()

    def velocity_terms(self, q: ArrayLike, qd: ArrayLike) -> NDArray:
        """c(q, q̇): Coriolis, centrifugal and (with stiffening) foreshortening terms."""
        return self._terms(q, qd)[0].vq[kn.VC].copy()

    def gravity_terms(self, q: ArrayLike) -> NDArray:
        """g(q) = ∂V_gravity/∂q."""
        return self.arm.gravity * self._terms(q, None)[0].vq[kn.VGY]

    def forces(self, q: ArrayLike, qd: ArrayLike) -> tuple[NDArray, NDArray]:
        """(M, h) with h = c + D q̇ + K q + g, so that M q̈ + h = B τ."""
        w, _ = self._terms(q, qd)
        return w.M.copy(), w.vq[kn.VH].copy()

    def generalized_force(self, tau: ArrayLike) -> NDArray:
        """B τ: joint torques as generalized forces."""
        f = np.zeros(self.n_q)
        f[: self.n_joints] = np.asarray(tau, dtype=float)
        return f

    def accelerations(self, q: ArrayLike, qd: ArrayLike, tau: ArrayLike) -> NDArray:
        """q̈ from the forward dynamics M q̈ = B τ − h."""
        q, qd = self._check(q, qd)
        return self.rhs(0.0, np.concatenate([q, qd]), tau)[self.n_q :]

    def energy(self, q: ArrayLike, qd: ArrayLike) -> dict[str, float]:
        """Kinetic, elastic and gravitational energy (J), and their sum ``total``."""
        q, qd = self._check(q, qd)
        w, Vg = self._terms(q, qd)
        T = 0.5 * float(qd @ w.M @ qd)
        Ve = 0.5 * float(q @ self._K @ q)
        return {"kinetic": T, "elastic": Ve, "gravity": Vg, "total": T + Ve + Vg}

    def energies(self, Q: ArrayLike, QD: ArrayLike) -> dict[str, NDArray]:
        """:meth:`energy` along a trajectory, Q and QD of shape (nt, n_q): ``energy_kinetic``, ``energy_elastic``,
        ``energy_gravity``, ``energy_total`` arrays (J), one workspace for the whole series."""
        Q = np.ascontiguousarray(Q, dtype=float).reshape(-1, self.n_q)
        QD = np.ascontiguousarray(QD, dtype=float).reshape(-1, self.n_q)
        nt = Q.shape[0]
        T, Vg = np.zeros(nt), np.zeros(nt)
        kn.energy_series(Q, QD, self._kd, kn.work(self._kd), T, Vg)  # one compiled pass over the series
        Ve = 0.5 * np.einsum("ti,ij,tj->t", Q, self._K, Q)
        return {"energy_kinetic": T, "energy_elastic": Ve, "energy_gravity": Vg, "energy_total": T + Ve + Vg}

    # ------------------------------------------------------------------ geometry (the kernel's)
    def _rows(self, q: ArrayLike) -> tuple[NDArray, bool]:
        q = np.asarray(q)
        one = q.ndim == 1
        kind = np.complex128 if np.iscomplexobj(q) else np.float64
        Q = np.ascontiguousarray(np.atleast_2d(q), dtype=kind)
        if Q.shape[1] != self.n_q:
            raise ModelError(f"q has {Q.shape[1]} coordinates; the model has n_q = {self.n_q}")
        return Q, one

    def frames(self, q: ArrayLike) -> Frames:
        """The base frames of every link and the end effector for q of shape (n_q,) or (nt, n_q) (complex
        allowed: complex steps pass through): :func:`~flexarm.equations.kernel.frames_series`."""
        Q, one = self._rows(q)
        F = np.zeros((Q.shape[0], self.n_joints + 1, 5), Q.dtype)
        series = kn.frames_series_c if Q.dtype == np.complex128 else kn.frames_series
        series(Q, self._kd, kn.work(self._kd, Q.dtype), F)
        out = Frames(origins=F[:, :, kn.FOX:kn.FOY + 1], angles=F[:, :, kn.FALPHA], tips=F[:, :-1, kn.FTX:kn.FTY + 1])
        return Frames(*(a[0] for a in out)) if one else out

    def points(self, q: ArrayLike, where) -> tuple[NDArray, NDArray]:
        """Points of the links, ``where`` = [(link (1-based), x (m)), ...], for q (n_q,) or (nt, n_q):
        (local, positions), each (nt, n_points, 2): in the link's base frame and in the base frame (m)."""
        where = [(int(link) - 1, float(x)) for link, x in where]
        for li, x in where:
            if not 0 <= li < self.n_joints:
                raise ModelError(f"link = {li + 1!r} is not allowed; expected 1..{self.n_joints}")
            L = self.links[li].link.length
            if not (np.isfinite(x) and 0.0 <= x <= L):
                raise ModelError(f"x = {x!r} is not allowed; expected 0 <= x <= {L} (link {li + 1})")
        Q, one = self._rows(q)
        out = np.zeros((Q.shape[0], len(where), 4), Q.dtype)
        if where:
            kn.points_series(Q, self._kd, kn.point_set(self, where), kn.work(self._kd, Q.dtype), out)
        local, pos = out[..., :2], out[..., 2:]
        return (local[0], pos[0]) if one else (local, pos)

    def tip_position(self, q: ArrayLike) -> NDArray:
        """End-effector position in the base frame (m)."""
        return self.frames(q).origins[..., -1, :]

    # ------------------------------------------------------------------ outputs
    def modal(self, q: ArrayLike, link: int) -> NDArray:
        """Modal coordinates of flexible link ``link`` (1-based) from q (or a (…, n_q) array)."""
        return np.asarray(q)[..., self.flexible_link(link).modal]

    def flexible_link(self, link: int) -> LinkData:
        """The data of flexible link ``link`` (1-based); a clear error naming the flexible links otherwise."""
        if isinstance(link, bool) or not isinstance(link, (int, np.integer)) or not (1 <= link <= self.n_joints) \
                or self.links[link - 1].modes is None:
            flex = [ld.index + 1 for ld in self.flexible]
            raise ModelError(f"link = {link!r} is not allowed; flexible links are {flex}")
        return self.links[int(link) - 1]

    def deflection(self, q: ArrayLike, link: int, x: ArrayLike, derivative: int = 0) -> NDArray:
        """The deflection of flexible link ``link`` (1-based) at positions x, for q of shape (n_q,) or (m, n_q).

        ``derivative`` 0: the transverse coordinate w(x) of the centreline in the link's base frame (φ·e;
        for the exact beam ∫₀ˣ sin ψ), from the kernel's geometry. k ≥ 1: Σ φ⁽ᵏ⁾ e, the slope (k = 1; for the
        exact beam the slope angle ψ) and the curvature (k = 2; exact for the exact beam).
        """
        ld = self.flexible_link(link)
        x = np.atleast_1d(np.asarray(x, dtype=float))
        if np.any((x < 0) | (x > ld.link.length)) or not np.all(np.isfinite(x)):
            raise ModelError(f"x = {x.tolist()!r} is not allowed; expected 0 <= x <= {ld.link.length} (link {link})")
        if derivative == 0:
            Q, one = self._rows(q)
            if Q.dtype != np.float64:
                local, _ = self.points(q, [(link, xk) for xk in x])
                return local[..., 1]
            out = np.zeros((Q.shape[0], x.size))
            if x.size:
                kn.deflection_series(Q, self._kd, kn.point_set(self, [(link - 1, xk) for xk in x], axial=False), out)
            return out[0] if one else out
        return self.modal(q, link) @ ld.modes.shape(x, derivative)

    def tip_deflection(self, q: ArrayLike, link: int) -> NDArray:
        """w(L) of flexible link ``link`` (1-based), in its base frame (m), for q of shape (n_q,) or (m, n_q):
        φ(L)·e, or with the exact beam the transverse coordinate ∫₀ᴸ sin ψ of its tip (the kernel's frames)."""
        ld = self.flexible_link(link)
        return self.frames(q).tips[..., ld.index, 1]

    def strain(self, q: ArrayLike, link: int, x: ArrayLike, y_c: float) -> NDArray:
        """Surface strain ε = −y_c κ(x) at gauges x on link ``link``, y_c from the neutral axis (m); the
        curvature κ = Σ φₖ'' eₖ is w'' of the second-order beam and exactly ψ' of the exact one."""
        return -float(y_c) * self.deflection(q, link, x, 2)

    def root_moment(self, q: ArrayLike, link: int) -> NDArray:
        """Bending moment EI w''(0) at the root of flexible link ``link`` (N m)."""
        ld = self.flexible_link(link)
        return ld.link.EI * self.deflection(q, link, [0.0], 2)[..., 0]

    def describe(self) -> str:
        """One-line summary of the coordinates."""
        parts = [f"{self.n_joints} joint" + ("" if self.n_joints == 1 else "s")]
        parts += [f"link {ld.index + 1}: {ld.n_modes} modes" for ld in self.flexible]
        return ", ".join(parts) + f" (n_q = {self.n_q})"
