"""Positions of points of the arm: the one place outputs and figures take their kinematics from.

Conventions (docs/conventions.md): link i's base frame has origin oᵢ and angle
αᵢ = αᵢ₋₁ + θᵢ (+ w'ᵢ₋₁(L) with ``tip_slope_coupling``). A point of link i at x (m from its base) is
at oᵢ + R(αᵢ)[x + u(x), w(x)] (:meth:`~flexarm.modes.beam.BeamModes.centreline`): with the
second-order beam w = φ(x)·e and, with ``geometric_stiffening``, the foreshortening u = −½ eᵀG(x)e
(G(x) = ∫₀ˣ φ'φ'ᵀ); with ``beam_kinematics = "exact"`` the point is ∫₀ˣ (cos ψ, sin ψ) dξ, ψ = φ'·e.
The next link's base is the (deflected) tip of the previous one.

The compiled kernel evaluates the same geometry inside the equations of motion (with its
Jacobians); the tests check that both give the same end-effector position.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:  # pragma: no cover
    from ..equations.model import LinkData, Model

__all__ = ["Kinematics", "link_frames", "link_points", "local_points", "arm_points"]


def local_points(model: "Model", q: NDArray, link: int, x: ArrayLike) -> tuple[NDArray, NDArray]:
    """(x + u(x), w(x)) of link ``link`` (1-based) in its own base frame, for q of shape (nt, n_q) → (nt, nx)."""
    ld = model.links[link - 1]
    x = np.atleast_1d(np.asarray(x, dtype=float))
    nt = q.shape[0]
    if ld.modes is None:
        return np.broadcast_to(x, (nt, x.size)).copy(), np.zeros((nt, x.size))
    return ld.modes.centreline(q[:, ld.modal], x, model.arm.centreline)


class Kinematics:
    """The link-to-link geometry of a model, precomputed: each link's length, tip value φ(L), tip slope
    φ'(L) and, for the second-order beam, G(L) = ∫₀ᴸ φ'φ'ᵀ (so its tips need no quadrature; the exact
    beam's tips come from :meth:`~flexarm.modes.beam.BeamModes.centreline`)."""

    def __init__(self, model: "Model") -> None:
        self.model = model
        arm = model.arm
        self.slope = bool(arm.tip_slope_coupling)
        self.exact = arm.centreline == "exact"
        self.links = []
        for ld in model.links:
            if ld.modes is None:
                self.links.append((ld.index, float(ld.link.length), None, None, None, None))
            else:
                GL = ld.modes.integrals.slope_gram if arm.geometric_stiffening else None
                self.links.append((ld.index, float(ld.link.length), ld.modal, ld.tip_value, ld.tip_slope, GL))
        self._modes = {ld.index: ld.modes for ld in model.links}

    def _local_tip(self, i: int, L: float, e: NDArray, tv: NDArray, GL: NDArray | None) -> tuple[NDArray, NDArray]:
        """(x + u(L), w(L)) of link i for e of shape (nt, n)."""
        if self.exact:
            rx, ry = self._modes[i].centreline(e, [L], "exact")
            return rx[:, 0], ry[:, 0]
        ry = e @ tv
        rx = L - 0.5 * np.einsum("ti,ij,tj->t", e, GL, e) if GL is not None else np.full(e.shape[0], L, e.dtype)
        return rx, ry

    def frames(self, q: NDArray) -> tuple[NDArray, NDArray]:
        """(origins (nt, n_links + 1, 2), angles (nt, n_links)) for q of shape (nt, n_q)."""
        nt = q.shape[0]
        nl = len(self.links)
        origins = np.zeros((nt, nl + 1, 2), q.dtype)  # complex q: complex steps pass through
        angles = np.zeros((nt, nl), q.dtype)
        alpha = np.zeros(nt, q.dtype)
        for i, L, modal, tv, ts, GL in self.links:
            alpha = alpha + q[:, i]
            angles[:, i] = alpha
            if modal is None:
                rx, ry = np.full(nt, L, q.dtype), np.zeros(nt, q.dtype)
            else:
                e = q[:, modal]
                rx, ry = self._local_tip(i, L, e, tv, GL)
            c, s = np.cos(alpha), np.sin(alpha)
            origins[:, i + 1, 0] = origins[:, i, 0] + c * rx - s * ry
            origins[:, i + 1, 1] = origins[:, i, 1] + s * rx + c * ry
            if modal is not None and self.slope:
                alpha = alpha + e @ ts
        return origins, angles

    def tip(self, q: NDArray) -> tuple[float, float]:
        """The end effector (x, y) for one q (n_q,): the same geometry as :meth:`frames`, for a single state."""
        x = y = alpha = 0.0
        for i, L, modal, tv, ts, GL in self.links:
            alpha += q[i]
            rx, ry = L, 0.0
            if modal is not None:
                e = q[modal]
                rxs, rys = self._local_tip(i, L, e[None, :], tv, GL)
                rx, ry = float(rxs[0]), float(rys[0])
            c, s = math.cos(alpha), math.sin(alpha)
            x += c * rx - s * ry
            y += s * rx + c * ry
            if modal is not None and self.slope:
                alpha += float(e @ ts)
        return x, y


def link_frames(model: "Model", q: ArrayLike) -> tuple[NDArray, NDArray]:
    """Base frames of every link and the end effector for coordinates q of the full model.

    Parameters
    ----------
    model : the full model whose coordinates ``q`` are.
    q : (n_q,) or (nt, n_q).

    Returns
    -------
    origins : (nt, n_links + 1, 2) base of every link (m); the last row is the end effector.
    angles : (nt, n_links) angle of every link's base frame (rad).
    """
    q = np.atleast_2d(np.asarray(q))
    if not np.iscomplexobj(q):
        q = q.astype(float)
    return Kinematics(model).frames(q)


def link_points(model: "Model", q: ArrayLike, link: int, x: ArrayLike) -> NDArray:
    """(nt, nx, 2) base-frame positions (m) of the points at x (m from the base) of link ``link`` (1-based)."""
    q = np.atleast_2d(np.asarray(q))
    origins, angles = link_frames(model, q)
    i = link - 1
    rx, ry = local_points(model, q, link, x)
    c, s = np.cos(angles[:, i])[:, None], np.sin(angles[:, i])[:, None]
    return np.stack([origins[:, i, 0][:, None] + c * rx - s * ry, origins[:, i, 1][:, None] + s * rx + c * ry],
                    axis=-1)


def arm_points(model: "Model", q: ArrayLike, magnify: float = 1.0, n: int = 30) -> list[tuple[NDArray, NDArray]]:
    """The drawn shape of the arm at one configuration q: one (x, y) array pair per link, base to tip.

    ``magnify`` multiplies the modal coordinates (the elastic deformation drawn ``magnify`` times
    larger; 1 is the true geometry, whose last point is the end effector). A rigid link is a segment,
    a flexible link ``n`` points.
    """
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.size != model.n_q:
        raise ValueError(f"q has {q.size} entries; the model has n_q = {model.n_q}")
    q = q.copy()
    for ld in model.flexible:
        q[ld.modal] *= magnify
    out = []
    for ld in model.links:
        x = np.linspace(0.0, ld.link.length, n if ld.modes is not None else 2)
        p = link_points(model, q, ld.index + 1, x)[0]
        out.append((p[:, 0], p[:, 1]))
    return out
