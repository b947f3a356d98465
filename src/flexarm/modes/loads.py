"""Effective tip loads of the links of an arm, and configuration-dependent frequencies.

For the mode shapes of flexible link i, everything outboard of its tip (its own tip body, the next
hubs, links, motors and the payload) is frozen into one rigid body clamped to the tip. The
``mode_shapes`` field of the link chooses how much of that body the boundary conditions keep:

``"clamped-free"``    no tip load (the bare cantilever).
``"clamped-mass"``    M = all outboard mass, J = outboard inertia about the tip with the outer links
                      straight, S = 0 (De Luca & Siciliano); independent of the configuration.
``"clamped-body"``    the full rigid-body load at the current configuration: M, S = Σ m·(r·x̂),
                      J about the tip. For two links S = m₂·d·cos θ₂ and J is constant.
``"projected-mass"``  the load of the second seed paper: M = own tip mass + outboard mass·cos²θ_{i+1},
                      J as in ``"clamped-mass"``, S = 0. Kept for comparison; see docs/modes.md.

The equations of motion are exact whatever basis is chosen; the choice only decides how well a few
modes represent the motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..description import Arm, FlexibleLink, RigidLink
from .beam import BeamModes, TipBody, beam_modes

__all__ = ["OutboardBody", "outboard_body", "tip_load", "link_modes", "frequency_range"]


@dataclass(frozen=True)
class OutboardBody:
    """Rigid body outboard of a link tip, in the link's tip frame (x along the link axis).

    mass (kg), first_moment = Σ m r (kg m, 2-vector), inertia about the tip point (kg m²).
    """

    mass: float
    first_moment: NDArray[np.float64]
    inertia: float


def _angles(arm: Arm, theta: ArrayLike | None) -> NDArray[np.float64]:
    n = arm.n_links
    if theta is None:
        return np.zeros(n)
    th = np.asarray(theta, dtype=float).reshape(-1)
    if th.size != n or not np.all(np.isfinite(th)):
        raise ValueError(f"theta = {theta!r} is not allowed; expected {n} finite joint angles (rad)")
    return th


def outboard_body(arm: Arm, i: int, theta: ArrayLike | None = None, *, include_own_tip: bool = True) -> OutboardBody:
    """Everything outboard of link ``i`` (0-based) as one rigid body, outboard links undeformed."""
    th = _angles(arm, theta)
    own = arm.links[i]
    parts: list[tuple[float, NDArray, float]] = []  # (mass, position, inertia about own centre)
    if include_own_tip:
        parts.append((own.tip_mass, np.zeros(2), own.tip_inertia))
    pos = np.zeros(2)
    phi = 0.0
    for j in range(i + 1, arm.n_links):
        link = arm.links[j]
        phi += th[j]
        d = np.array([np.cos(phi), np.sin(phi)])
        parts.append((0.0, pos.copy(), link.hub_inertia))
        if isinstance(link, RigidLink):
            parts.append((link.mass, pos + link.com * d, link.inertia - link.mass * link.com**2))
        else:
            m = link.mass_per_length * link.length
            parts.append((m, pos + 0.5 * link.length * d, m * link.length**2 / 12.0))
        pos = pos + link.length * d
        parts.append((link.tip_mass, pos.copy(), link.tip_inertia))
    mass = sum(p[0] for p in parts)
    first = sum((p[0] * p[1] for p in parts), np.zeros(2))
    inertia = sum(p[2] + p[0] * float(p[1] @ p[1]) for p in parts)
    return OutboardBody(float(mass), np.asarray(first, dtype=float), float(inertia))


def tip_load(arm: Arm, i: int, theta: ArrayLike | None = None) -> TipBody:
    """The tip body used for the mode shapes of flexible link ``i`` (0-based) at joint angles ``theta``."""
    link = arm.links[i]
    if not isinstance(link, FlexibleLink):
        raise ValueError(f"link {i + 1} is {link.kind}; tip loads are defined for flexible links")
    kind = link.mode_shapes
    if kind == "clamped-free":
        return TipBody()
    th = _angles(arm, theta)
    straight = outboard_body(arm, i, np.zeros(arm.n_links))
    if kind == "clamped-mass":
        return TipBody(straight.mass, 0.0, straight.inertia)
    if kind == "clamped-body":
        body = outboard_body(arm, i, th)
        return TipBody(body.mass, float(body.first_moment[0]), body.inertia)
    if kind == "projected-mass":
        rest = outboard_body(arm, i, th, include_own_tip=False)
        c = np.cos(th[i + 1]) if i + 1 < arm.n_links else 1.0
        return TipBody(link.tip_mass + rest.mass * c**2, 0.0, straight.inertia)
    raise ValueError(f"link {i + 1} (flexible): field 'mode_shapes' = {kind!r} is not allowed")


def link_modes(arm: Arm, theta: ArrayLike | None = None, n_modes: int | None = None) -> dict[int, BeamModes]:
    """Modes of every flexible link (keys: 0-based link index) at joint angles ``theta``."""
    out: dict[int, BeamModes] = {}
    for i in arm.flexible_indices:
        link = arm.links[i]
        load = tip_load(arm, i, theta)
        try:
            out[i] = beam_modes(link.length, link.mass_per_length, link.EI, n_modes or link.modes, load)
        except ValueError as exc:  # (a beam of next to no mass under its tip load)
            raise ValueError(f"link {i + 1}: its modes cannot be computed for mass_per_length = "
                             f"{link.mass_per_length!r} kg/m over length = {link.length!r} m with the "
                             f"{load.mass:.6g} kg outboard of it: {exc}") from None
    return out


def frequency_range(
    arm: Arm, thetas: ArrayLike, n_modes: int | None = None
) -> dict[int, tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """Minimum and maximum natural frequencies (rad/s) of each flexible link along a joint trajectory.

    Parameters
    ----------
    thetas : (m, n_links) joint angles sampled along the trajectory.
    """
    th = np.atleast_2d(np.asarray(thetas, dtype=float))
    omegas: dict[int, list[NDArray]] = {i: [] for i in arm.flexible_indices}
    for row in th:
        for i, m in link_modes(arm, row, n_modes).items():
            omegas[i].append(m.omega)
    return {i: (np.min(v, axis=0), np.max(v, axis=0)) for i, v in omegas.items()}
