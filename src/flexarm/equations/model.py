"""The equations of motion of a planar arm of rigid and Euler–Bernoulli links.

    M(q) q̈ + c(q, q̇) + D q̇ + K q + g(q) = B τ,      q = (θ1 … θn, e_1 …, e_2 …)

Every body of the arm is a set of mass points (the Gauss nodes of a beam, the centre of a rigid
link, a tip body) and rotary inertias. For a mass point at p(q) with Jacobian J = ∂p/∂q and
velocity-product acceleration a = J̇ q̇ (the acceleration of the point when q̈ = 0),

    M = Σ m JᵀJ + Σ I aₐ aₐᵀ,     c = Σ m Jᵀ a,     g = Σ m g Jᵀ ŷ,

which is Lagrange's equation written for a system of particles (Kane's form), exact for the
kinematics below. The beam integrals are Gauss sums that integrate the mode products to machine
precision, so these sums are the modal integrals of the assumed-mode method.

Kinematics (docs/conventions.md): link i's base frame is at angle αᵢ = αᵢ₋₁ + θᵢ (+ w'ᵢ₋₁(L) when
``tip_slope_coupling``); a beam point at x is at oᵢ + R(αᵢ)[x + u(x), w(x)] with
w = Σ φₖ eₖ and, with ``geometric_stiffening``, the axial foreshortening u = −½∫₀ˣ w'² dξ.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..description import Arm, FlexibleLink, RigidLink
from ..modes.beam import BeamModes
from ..modes.loads import link_modes
from . import kernels

__all__ = ["Model", "LinkData", "ModelError"]

_E = np.array([[0.0, -1.0], [1.0, 0.0]])  # rotation by +90°: dR/dα = R E


class ModelError(ValueError):
    """A state or input that the equations cannot take (wrong size, not finite)."""


@dataclass(frozen=True)
class LinkData:
    """Per-link data cached on the model (computed once).

    For flexible links: the modes, the Gauss nodes ``x`` with masses ``m`` (ρ·weight), the shapes
    ``phi`` (N, nk) and slopes at the nodes, the cumulative slope Gram G(x) (nk, N, N) and at the tip.
    """

    index: int
    link: RigidLink | FlexibleLink
    modes: BeamModes | None = None
    offset: int = 0  # first modal coordinate in q
    x: NDArray | None = field(default=None, repr=False)
    m: NDArray | None = field(default=None, repr=False)
    phi: NDArray | None = field(default=None, repr=False)
    G: NDArray | None = field(default=None, repr=False)
    G_tip: NDArray | None = field(default=None, repr=False)
    tip_value: NDArray | None = field(default=None, repr=False)
    tip_slope: NDArray | None = field(default=None, repr=False)

    @property
    def n_modes(self) -> int:
        return 0 if self.modes is None else self.modes.n

    @property
    def modal(self) -> slice:
        return slice(self.offset, self.offset + self.n_modes)


@dataclass(frozen=True)
class _Terms:
    """What one pass over the arm gives: M, c, g and the gravity potential."""

    M: NDArray
    c: NDArray
    g: NDArray
    V_gravity: float
    tip: NDArray  # end-effector position (2,)


class Model:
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
        backend: str = "auto",
    ) -> None:
        if backend not in ("auto", "numba", "numpy"):
            raise ModelError(f"backend = {backend!r} is not allowed; expected 'auto', 'numba' or 'numpy'")
        if backend == "auto":
            backend = "numba" if kernels.HAVE_NUMBA else "numpy"
        self.backend = backend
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
                quad = bm.quadrature
                G = bm.slope_gram_at(quad.x) if arm.geometric_stiffening else None
                G_tip = bm.integrals.slope_gram if arm.geometric_stiffening else None
                links.append(
                    LinkData(
                        index=i, link=link, modes=bm, offset=offset, x=quad.x,
                        m=link.mass_per_length * quad.w, phi=bm.shape(quad.x),
                        G=G, G_tip=G_tip, tip_value=bm.tip_value, tip_slope=bm.tip_slope,
                    )
                )
                offset += bm.n
            else:
                links.append(LinkData(index=i, link=link))
        self.links: tuple[LinkData, ...] = tuple(links)
        self.n_q = offset
        self.n_state = 2 * offset
        self.K = self._stiffness()
        self.D = self._damping()
        self.B = np.vstack([np.eye(self.n_joints), np.zeros((self.n_q - self.n_joints, self.n_joints))])
        self._packed = kernels.pack(self)

    # ------------------------------------------------------------------ constant matrices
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
            block = link.kelvin_voigt * self.K[ld.modal, ld.modal]
            if link.damping_ratio is not None:
                zeta = np.asarray(link.damping_ratio, dtype=float)[: ld.n_modes]
                block = block + np.diag(2.0 * zeta * ld.modes.omega)
            D[ld.modal, ld.modal] = block
        return D

    # ------------------------------------------------------------------ the one assembly
    def _check(self, q: ArrayLike, qd: ArrayLike | None) -> tuple[NDArray, NDArray]:
        q = np.asarray(q, dtype=float)
        qd = np.zeros(self.n_q) if qd is None else np.asarray(qd, dtype=float)
        if q.shape != (self.n_q,) or qd.shape != (self.n_q,):
            raise ModelError(f"q and qd must have shape ({self.n_q},); got {q.shape} and {qd.shape}")
        return q, qd

    def _terms(self, q: NDArray, qd: NDArray) -> _Terms:
        """One pass from base to tip: mass matrix, velocity terms, gravity (Kane's form)."""
        nq = self.n_q
        M = np.zeros((nq, nq))
        c = np.zeros(nq)
        gy = np.zeros(nq)  # Σ m ∂p_y/∂q
        Vg = 0.0
        grav = self.arm.gravity
        o = np.zeros(2)
        A = np.zeros((2, nq))  # ∂o/∂q
        b = np.zeros(2)  # ö at q̈ = 0
        alpha = 0.0
        a = np.zeros(nq)  # ∂α/∂q (constant)

        def point(mass: float, J: NDArray, bias: NDArray, p: NDArray) -> None:
            nonlocal Vg
            if mass == 0.0:
                return
            M[:] += mass * (J.T @ J)
            c[:] += mass * (J.T @ bias)
            gy[:] += mass * J[1]
            Vg += mass * grav * p[1]

        def rotor(inertia: float, av: NDArray) -> None:
            if inertia != 0.0:
                M[:] += inertia * np.outer(av, av)

        for ld in self.links:
            link = ld.link
            i = ld.index
            a = a.copy()
            a[i] += 1.0
            alpha = alpha + q[i]
            ad = float(a @ qd)
            ca, sa = np.cos(alpha), np.sin(alpha)
            R = np.array([[ca, -sa], [sa, ca]])
            RE = R @ _E
            rotor(link.hub_inertia, a)
            if ld.modes is None:  # rigid link
                rigid_inertia = link.inertia - link.mass * link.com**2
                r = np.array([link.com, 0.0])
                pc = o + R @ r
                point(link.mass, A + np.outer(RE @ r, a), b - ad**2 * (R @ r), pc)
                rotor(rigid_inertia, a)
                rt = np.array([link.length, 0.0])
                o = o + R @ rt
                A = A + np.outer(RE @ rt, a)
                b = b - ad**2 * (R @ rt)
                point(link.tip_mass, A, b, o)
                rotor(link.tip_inertia, a)
                continue
            # flexible link: Gauss nodes of the beam
            s = ld.modal
            e, ed = q[s], qd[s]
            w = e @ ld.phi
            wd = ed @ ld.phi
            nk = ld.x.size
            Dr = np.zeros((nk, 2, ld.n_modes))
            Dr[:, 1, :] = ld.phi.T
            if ld.G is not None:
                Ge = ld.G @ e  # (nk, N)
                u = -0.5 * (Ge @ e)
                ud = -(Ge @ ed)
                ub = -((ld.G @ ed) @ ed)
                Dr[:, 0, :] = -Ge
            else:
                u = ud = ub = np.zeros(nk)
            r = np.stack([ld.x + u, w], axis=1)  # (nk, 2)
            rd = np.stack([ud, wd], axis=1)
            J = np.broadcast_to(A, (nk, 2, nq)).copy()
            J += (r @ RE.T)[:, :, None] * a[None, None, :]
            J[:, :, s] += R @ Dr
            bias = (
                b[None, :]
                - ad**2 * (r @ R.T)
                + 2.0 * ad * (rd @ RE.T)
                + np.outer(ub, R[:, 0])
            )
            m = ld.m
            mJ = (J * m[:, None, None]).reshape(2 * nk, nq)
            M += mJ.T @ J.reshape(2 * nk, nq)
            c += mJ.T @ bias.reshape(2 * nk)
            gy += mJ[1::2].sum(axis=0)
            Vg += grav * float(m @ (o[1] + r @ R[1]))
            # tip point (x = L): the next joint and the tip body
            wL, wLd = float(ld.tip_value @ e), float(ld.tip_value @ ed)
            DrL = np.zeros((2, ld.n_modes))
            DrL[1] = ld.tip_value
            if ld.G_tip is not None:
                GLe = ld.G_tip @ e
                uL, uLd, uLb = -0.5 * float(GLe @ e), -float(GLe @ ed), -float(ed @ ld.G_tip @ ed)
                DrL[0] = -GLe
            else:
                uL = uLd = uLb = 0.0
            rL = np.array([link.length + uL, wL])
            rLd = np.array([uLd, wLd])
            A = A + np.outer(RE @ rL, a)
            A[:, s] += R @ DrL
            b = b - ad**2 * (R @ rL) + 2.0 * ad * (RE @ rLd) + uLb * R[:, 0]
            o = o + R @ rL
            a_tip = a.copy()
            a_tip[s] += ld.tip_slope
            point(link.tip_mass, A, b, o)
            rotor(link.tip_inertia, a_tip)
            if self.arm.tip_slope_coupling:
                a = a_tip
                alpha = alpha + float(ld.tip_slope @ e)
        return _Terms(M=0.5 * (M + M.T), c=c, g=grav * gy, V_gravity=Vg, tip=o)

    # ------------------------------------------------------------------ public evaluation
    def mass_matrix(self, q: ArrayLike) -> NDArray:
        """M(q), symmetric positive definite (n_q, n_q)."""
        q, qd = self._check(q, None)
        return self._terms(q, qd).M

    def velocity_terms(self, q: ArrayLike, qd: ArrayLike) -> NDArray:
        """c(q, q̇): Coriolis, centrifugal and (with stiffening) foreshortening terms."""
        q, qd = self._check(q, qd)
        return self._terms(q, qd).c

    def gravity_terms(self, q: ArrayLike) -> NDArray:
        """g(q) = ∂V_gravity/∂q."""
        q, qd = self._check(q, None)
        return self._terms(q, qd).g

    def forces(self, q: ArrayLike, qd: ArrayLike) -> tuple[NDArray, NDArray]:
        """(M, h) with h = c + D q̇ + K q + g, so that M q̈ + h = B τ."""
        q, qd = self._check(q, qd)
        if self.backend == "numba":
            return kernels.forces(self._packed, q, qd)
        t = self._terms(q, qd)
        return t.M, t.c + self.D @ qd + self.K @ q + t.g

    def generalized_force(self, tau: ArrayLike) -> NDArray:
        """B τ: joint torques as generalized forces."""
        f = np.zeros(self.n_q)
        f[: self.n_joints] = np.asarray(tau, dtype=float)
        return f

    def accelerations(self, q: ArrayLike, qd: ArrayLike, tau: ArrayLike) -> NDArray:
        """q̈ from the forward dynamics M q̈ = B τ − h."""
        if self.backend == "numba":
            q, qd = self._check(q, qd)
            return kernels.accelerations(self._packed, q, qd, self.generalized_force(tau))
        M, h = self.forces(q, qd)
        return np.linalg.solve(M, self.generalized_force(tau) - h)

    @property
    def has_state_jacobian(self) -> bool:
        """True when :meth:`state_jacobian` is available (the compiled backend)."""
        return self.backend == "numba"

    def state_jacobian(self, y: NDArray, tau: ArrayLike) -> tuple[NDArray, NDArray] | None:
        """(∂ẏ/∂y at fixed τ, ∂q̈/∂τ) for the stiff integrators, or None (then scipy differences).

        Compiled backend: complex-step differentiation of the compiled accelerations, exact to
        round-off (2 n_q complex evaluations); ∂q̈/∂τ = M⁻¹B.
        """
        if self.backend != "numba":
            return None
        n = self.n_q
        q, qd = self._check(y[:n], y[n:])
        f = self.generalized_force(tau)
        Jq, Jqd = kernels.jacobian(self._packed, q, qd, f)
        M, _ = kernels.forces(self._packed, q, qd)
        Jy = np.zeros((2 * n, 2 * n))
        Jy[:n, n:] = np.eye(n)
        Jy[n:, :n] = Jq
        Jy[n:, n:] = Jqd
        return Jy, np.linalg.solve(M, self.B)

    def rhs(self, t: float, y: NDArray, tau: NDArray) -> NDArray:
        """ẏ for y = (q, q̇) under joint torques ``tau``."""
        n = self.n_q
        qdd = self.accelerations(y[:n], y[n:], tau)
        return np.concatenate([y[n:], qdd])

    # ------------------------------------------------------------------ state helpers (shared by reduced models)
    @property
    def full(self) -> "Model":
        """The model whose coordinates the outputs are expressed in (itself)."""
        return self

    def coordinates(self, y: ArrayLike, tau: ArrayLike | None = None) -> tuple[NDArray, NDArray]:
        """(q, q̇) of the physical model for states y of shape (n_state,) → (n_q,) or (n_state, nt) → (nt, n_q).

        ``tau`` (the joint torques at those states) is used by reduced models whose slaved modes depend
        on the input; the full model ignores it.
        """
        y = np.asarray(y, dtype=float)
        n = self.n_q
        if y.ndim == 1:
            return y[:n], y[n:]
        return y[:n].T, y[n:].T

    def joints(self, y: NDArray) -> tuple[NDArray, NDArray]:
        """Joint angles and rates from a state y."""
        return y[: self.n_joints], y[self.n_q : self.n_q + self.n_joints]

    def dissipation_power(self, y: NDArray) -> float:
        """q̇ᵀ D q̇ for a state y (W)."""
        qd = y[self.n_q :]
        return float(qd @ self.D @ qd)

    def tip_deflection_ratio(self, y: NDArray) -> float:
        """max over flexible links of |w(L)|/L for a state y."""
        worst = 0.0
        for ld in self.flexible:
            worst = max(worst, abs(float(ld.tip_value @ y[ld.modal]) / ld.link.length))
        return worst

    def energy(self, q: ArrayLike, qd: ArrayLike) -> dict[str, float]:
        """Kinetic, elastic and gravitational energy (J), and their sum ``total``."""
        q, qd = self._check(q, qd)
        t = self._terms(q, qd)
        T = 0.5 * float(qd @ t.M @ qd)
        Ve = 0.5 * float(q @ self.K @ q)
        return {"kinetic": T, "elastic": Ve, "gravity": t.V_gravity, "total": T + Ve + t.V_gravity}

    # ------------------------------------------------------------------ outputs
    def tip_position(self, q: ArrayLike) -> NDArray:
        """End-effector position in the base frame (m)."""
        q, qd = self._check(q, None)
        return self._terms(q, qd).tip

    def modal(self, q: ArrayLike, link: int) -> NDArray:
        """Modal coordinates of flexible link ``link`` (1-based) from q (or a (…, n_q) array)."""
        return np.asarray(q)[..., self._flex(link).modal]

    def _flex(self, link: int) -> LinkData:
        if not (1 <= link <= self.n_joints) or self.links[link - 1].modes is None:
            flex = [ld.index + 1 for ld in self.flexible]
            raise ModelError(f"link = {link!r} is not allowed; flexible links are {flex}")
        return self.links[link - 1]

    def deflection(self, q: ArrayLike, link: int, x: ArrayLike, derivative: int = 0) -> NDArray:
        """d^k w/dx^k of flexible link ``link`` (1-based) at positions x, for q of shape (n_q,) or (m, n_q)."""
        ld = self._flex(link)
        x = np.atleast_1d(np.asarray(x, dtype=float))
        if np.any((x < 0) | (x > ld.link.length)) or not np.all(np.isfinite(x)):
            raise ModelError(f"x = {x.tolist()!r} is not allowed; expected 0 <= x <= {ld.link.length} (link {link})")
        return self.modal(q, link) @ ld.modes.shape(x, derivative)

    def tip_deflection(self, q: ArrayLike, link: int) -> NDArray:
        """w(L) of flexible link ``link`` (1-based), in its base frame (m)."""
        ld = self._flex(link)
        return self.modal(q, link) @ ld.tip_value

    def strain(self, q: ArrayLike, link: int, x: ArrayLike, y_c: float) -> NDArray:
        """Surface strain ε = −y_c w''(x) at gauges x on link ``link``, y_c from the neutral axis (m)."""
        return -float(y_c) * self.deflection(q, link, x, 2)

    def root_moment(self, q: ArrayLike, link: int) -> NDArray:
        """Bending moment EI w''(0) at the root of flexible link ``link`` (N m)."""
        ld = self._flex(link)
        return ld.link.EI * self.deflection(q, link, [0.0], 2)[..., 0]

    def restrict(self, y_full: ArrayLike) -> NDArray:
        """A state of this model from a state of its full model (itself)."""
        return np.asarray(y_full, dtype=float)

    def describe(self) -> str:
        """One-line summary of the coordinates."""
        parts = [f"{self.n_joints} joints"]
        parts += [f"link {ld.index + 1}: {ld.n_modes} modes" for ld in self.flexible]
        return ", ".join(parts) + f" (n_q = {self.n_q})"
