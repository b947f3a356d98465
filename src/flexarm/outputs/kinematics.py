"""The drawn shape of the arm, from the kernel's geometry.

Every position comes from :func:`flexarm.equations.kernel.link_point` through
:meth:`~flexarm.equations.model.Model.points` (and :meth:`~flexarm.equations.model.Model.frames`):
link i's base frame has origin oᵢ and angle αᵢ = αᵢ₋₁ + θᵢ (+ w'ᵢ₋₁(L) with ``tip_slope_coupling``), a
point of link i at x is at oᵢ + R(αᵢ)[x + u(x), w(x)] (docs/conventions.md), and the next link's base
is the (deflected) tip of the previous one.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:  # pragma: no cover
    from ..equations.model import Model

__all__ = ["arm_points"]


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
    where, sizes = [], []
    for ld in model.links:
        x = np.linspace(0.0, ld.link.length, n if ld.modes is not None else 2)
        where += [(ld.index + 1, xk) for xk in x]
        sizes.append(x.size)
    _, pos = model.points(q, where)
    out, k = [], 0
    for m in sizes:
        out.append((pos[k:k + m, 0].copy(), pos[k:k + m, 1].copy()))
        k += m
    return out
