"""Natural frequencies of the flexible links versus the payload (the shape of seed 002's Table 2).

The payload is the ``tip_mass`` of the LAST link of the arm. For every payload and every flexible
link the natural frequencies (Hz) of its modes are computed from the link's assumed-mode boundary
conditions (:func:`flexarm.modes.loads.tip_load`). When the tip load of a link depends on the
configuration (``mode_shapes = "clamped-body"`` or ``"projected-mass"`` with joints outboard of the
link) the minimum and maximum over the outer joint angles are reported.

Sampling of the configurations: the outer joints are all set to the SAME angle θ, sampled on
``np.linspace(0, 2π, n_angles)`` (73 angles by default: 0°, 5°, …, 360°; the endpoint repeats 0°
and keeps 90°, 180° and 270° — where cos θ and cos² θ have their extremes — on the grid). The
inner joints do not enter a link's tip load and are left at 0. For arms with more than one outer
joint this is a one-parameter slice of the configuration space, not its full range.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..description import Arm, FlexibleLink
from ..modes.beam import frequency_roots
from ..modes.loads import tip_load

__all__ = ["PayloadStudy", "payload_study", "parse_payloads", "is_configuration_dependent"]

#: mode-shape families whose tip load changes with the outer joint angles
CONFIGURATION_DEPENDENT = ("clamped-body", "projected-mass")


def parse_payloads(spec: str) -> NDArray[np.float64]:
    """Payload masses from ``"start:stop:count"`` (kg, kg, integer), with ``numpy.linspace`` semantics.

    Raises
    ------
    ValueError
        Unless there are three fields, ``start >= 0``, ``stop > start`` (finite) and ``count >= 2``.
    """
    expected = "expected start:stop:count with 0 <= start < stop (kg) and an integer count 2..1000, e.g. 0:0.5:6"
    parts = str(spec).split(":")
    if len(parts) != 3:
        raise ValueError(f"--payload {spec!r} is not allowed; {expected}")
    try:
        start, stop = float(parts[0]), float(parts[1])
        count = int(parts[2].strip())
    except ValueError:
        raise ValueError(f"--payload {spec!r} is not allowed; {expected}") from None
    if not (math.isfinite(start) and math.isfinite(stop)) or start < 0 or stop <= start or not 2 <= count <= 1000:
        raise ValueError(f"--payload {spec!r} is not allowed; {expected}")
    return np.linspace(start, stop, count)


def is_configuration_dependent(arm: Arm, i: int) -> bool:
    """True when the tip load of flexible link ``i`` (0-based) depends on the outer joint angles."""
    link = arm.links[i]
    return (
        isinstance(link, FlexibleLink)
        and link.mode_shapes in CONFIGURATION_DEPENDENT
        and i < arm.n_links - 1
    )


def _with_payload(arm: Arm, payload: float) -> Arm:
    links = list(arm.links)
    links[-1] = dataclasses.replace(links[-1], tip_mass=float(payload))
    return arm.replace(links=tuple(links))


def _frequencies_hz(arm: Arm, i: int, theta: NDArray, n: int) -> NDArray[np.float64]:
    """Natural frequencies (Hz) of flexible link ``i`` at joint angles ``theta``."""
    link = arm.links[i]
    tip = tip_load(arm, i, theta)
    rho, L = link.mass_per_length, link.length
    lam = frequency_roots(n, tip.mass / (rho * L), tip.inertia / (rho * L**3), tip.first_moment / (rho * L**2))
    return lam**2 * np.sqrt(link.EI / (rho * L**4)) / (2.0 * np.pi)


@dataclass(frozen=True)
class PayloadStudy:
    """Natural frequencies of the flexible links versus the payload.

    Attributes
    ----------
    payloads : (n_payloads,) tip masses of the last link (kg).
    links : 1-based indices of the flexible links.
    mode_shapes : {link: mode-shape family}.
    dependent : {link: True when min and max are taken over the outer joint angles}.
    f_min, f_max : {link: (n_payloads, n_modes) frequencies (Hz)}; equal for independent links.
    n_angles : number of sampled outer joint angles.
    """

    payloads: NDArray[np.float64]
    links: tuple[int, ...]
    mode_shapes: dict[int, str]
    dependent: dict[int, bool]
    f_min: dict[int, NDArray[np.float64]]
    f_max: dict[int, NDArray[np.float64]]
    n_angles: int = 73
    name: str = field(default="")

    def n_modes(self, link: int) -> int:
        """Number of modes of ``link`` (1-based)."""
        return int(self.f_min[link].shape[1])

    def to_rows(self) -> list[dict[str, Any]]:
        """One dict per (payload, link, mode): payload_kg, link, mode, f_min_hz, f_max_hz, dependent."""
        rows = []
        for p, m in enumerate(self.payloads):
            for j in self.links:
                for k in range(self.n_modes(j)):
                    rows.append(
                        {
                            "payload_kg": float(m),
                            "link": j,
                            "mode": k + 1,
                            "f_min_hz": float(self.f_min[j][p, k]),
                            "f_max_hz": float(self.f_max[j][p, k]),
                            "dependent": bool(self.dependent[j]),
                        }
                    )
        return rows

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready content: payloads and per link the min/max frequency arrays (Hz)."""
        return {
            "payloads": [float(m) for m in self.payloads],
            "n_angles": self.n_angles,
            "links": [
                {
                    "index": j,
                    "mode_shapes": self.mode_shapes[j],
                    "configuration_dependent": bool(self.dependent[j]),
                    "f_min_hz": self.f_min[j].tolist(),
                    "f_max_hz": self.f_max[j].tolist(),
                }
                for j in self.links
            ],
        }

    def cell(self, link: int, p: int, k: int, digits: int = 4) -> str:
        """Table text of mode ``k`` (0-based) of ``link`` at payload number ``p``: ``f`` or ``min – max``."""
        lo, hi = self.f_min[link][p, k], self.f_max[link][p, k]
        if self.dependent[link]:
            return f"{lo:.{digits}g} – {hi:.{digits}g}"
        return f"{lo:.{digits}g}"

    def headers(self) -> list[str]:
        """Column headers: payload, then ``link j mode n (Hz)`` (``min – max`` for dependent links)."""
        cols = ["payload (kg)"]
        for j in self.links:
            tag = " min – max" if self.dependent[j] else ""
            cols += [f"link {j} mode {k + 1}{tag} (Hz)" for k in range(self.n_modes(j))]
        return cols

    def to_markdown(self) -> str:
        """A Markdown table (one row per payload) with a note on the sampled configurations."""
        head = self.headers()
        lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---:" for _ in head) + "|"]
        for p, m in enumerate(self.payloads):
            cells = [f"{m:g}"]
            for j in self.links:
                cells += [self.cell(j, p, k) for k in range(self.n_modes(j))]
            lines.append("| " + " | ".join(cells) + " |")
        notes = []
        for j in self.links:
            if self.dependent[j]:
                notes.append(
                    f"link {j} ({self.mode_shapes[j]}): min – max over the outer joint angles, all set to the "
                    f"same θ in {self.n_angles} samples of [0, 2π] (np.linspace, endpoint included)"
                )
            else:
                notes.append(f"link {j} ({self.mode_shapes[j]}): independent of the configuration")
        text = "\n".join(lines) + "\n\n" + "\n".join(f"- {n}" for n in notes) + "\n"
        if self.name:
            text = f"### Natural frequencies vs payload: {self.name}\n\n" + text
        return text


def payload_study(
    arm: Arm,
    payloads: ArrayLike,
    n_modes: int | None = None,
    n_angles: int = 73,
    name: str = "",
) -> PayloadStudy:
    """Natural frequencies (Hz) of every flexible link for each payload on the last link.

    Parameters
    ----------
    arm : the arm; its last link's ``tip_mass`` is replaced by each payload.
    payloads : payload masses (kg), finite and >= 0.
    n_modes : modes per link (default: each link's ``modes``).
    n_angles : samples of the common outer joint angle on ``linspace(0, 2π, n_angles)`` (>= 2).
    name : label used in the Markdown title.

    Returns
    -------
    PayloadStudy
    """
    m = np.atleast_1d(np.asarray(payloads, dtype=float))
    if m.ndim != 1 or m.size == 0 or not np.all(np.isfinite(m)) or np.any(m < 0):
        raise ValueError(f"payloads = {payloads!r} is not allowed; expected finite masses >= 0 (kg)")
    if not (isinstance(n_angles, (int, np.integer)) and n_angles >= 2):
        raise ValueError(f"n_angles = {n_angles!r} is not allowed; expected an integer >= 2")
    if n_modes is not None:
        arm = arm.with_modes(n_modes)
    flex = arm.flexible_indices
    if not flex:
        raise ValueError("the arm has no flexible link; there are no natural frequencies to study")
    angles = np.linspace(0.0, 2.0 * np.pi, int(n_angles))
    f_min: dict[int, NDArray] = {}
    f_max: dict[int, NDArray] = {}
    dependent: dict[int, bool] = {}
    shapes: dict[int, str] = {}
    for i in flex:
        link = arm.links[i]
        n = link.modes
        dep = is_configuration_dependent(arm, i)
        lo = np.empty((m.size, n))
        hi = np.empty((m.size, n))
        for p, mass in enumerate(m):
            arm_p = _with_payload(arm, mass)
            if dep:
                rows = []
                for a in angles:
                    theta = np.zeros(arm.n_links)
                    theta[i + 1 :] = a
                    rows.append(_frequencies_hz(arm_p, i, theta, n))
                f = np.asarray(rows)
                lo[p], hi[p] = f.min(axis=0), f.max(axis=0)
            else:
                lo[p] = hi[p] = _frequencies_hz(arm_p, i, np.zeros(arm.n_links), n)
        j = i + 1
        f_min[j], f_max[j], dependent[j], shapes[j] = lo, hi, dep, link.mode_shapes
    return PayloadStudy(
        payloads=m, links=tuple(i + 1 for i in flex), mode_shapes=shapes, dependent=dependent,
        f_min=f_min, f_max=f_max, n_angles=int(n_angles), name=name,
    )
