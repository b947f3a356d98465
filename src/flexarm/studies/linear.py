"""Studies of a linear model across configurations: the first frequencies over the last joint's angle and over
the payload, the Bode plots of torque to tip and joint, and the zeros of the tip output."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..analysis import linearize as lin
from ..equations.model import Model

__all__ = ["tip_zeros", "TipZeros", "linear_plots", "ZERO_TOL"]


#: a zero within this fraction of the largest zero's magnitude of the origin is a zero at the origin; one whose
#: real part exceeds it is in the right half-plane
ZERO_TOL = 1e-6


@dataclass(frozen=True)
class TipZeros:
    """The zeros (1/s) of the last joint's torque to the end effector's y, classified relative to the largest."""

    path: str
    zeros: NDArray
    at_origin: int  # how many lie at the origin (|z| ≤ ZERO_TOL·max|z|): a double zero may split to ±1e-6
    rhp: NDArray  # the right-half-plane zeros away from the origin

    @property
    def minimum_phase(self) -> bool:
        return self.rhp.size == 0

    def text(self, shown: int = 6) -> str:
        """One line: the zeros (the first ``shown``, then how many more), the origin and the phase."""
        listed = ", ".join(f"{z.real:.4g}{z.imag:+.4g}j" for z in self.zeros[:shown])
        if self.zeros.size > shown:
            listed += f", … ({self.zeros.size - shown} more)"
        out = f"zeros of {self.path} (1/s): {listed or 'none'}"
        if self.at_origin:
            out += f"; {self.at_origin} at the origin"
        if self.rhp.size:
            out += f"; {self.rhp.size} in the right half-plane: the tip output is non-minimum phase"
        else:
            out += "; none in the right half-plane: minimum phase"
        return out

    def to_json(self) -> dict:
        return {"path": self.path, "zeros": [[float(z.real), float(z.imag)] for z in self.zeros],
                "at_origin": self.at_origin, "right_half_plane": [[float(z.real), float(z.imag)] for z in self.rhp],
                "minimum_phase": self.minimum_phase}


def tip_zeros(lm) -> TipZeros | None:
    """The zeros of the last joint's torque to the end effector's y (free joints only; None otherwise)."""
    n = lm.theta.size
    if lm.joints == "clamped" or f"y_tip_{n}" not in lm.output_labels:
        return None
    z = lm.zeros(f"y_tip_{n}", f"tau_{n}")
    scale = float(np.abs(z).max()) if z.size else 1.0
    origin = np.abs(z) <= ZERO_TOL * scale
    rhp = z[~origin & (z.real > ZERO_TOL * scale)]
    return TipZeros(f"tau_{n} → y_tip_{n}", z, int(origin.sum()), rhp)


def _payload_plot(sc, model, lm, path: Path) -> Path:
    """The first flexible frequencies over the payload (tip mass of the last flexible link, 0 to twice the arm's)."""
    from ..plots import plot_frequencies_vs_angle
    from ..reduction import reduce

    j = sc.arm.flexible_indices[-1]
    nominal = sc.arm.links[j].tip_mass
    masses = np.linspace(0.0, 2 * nominal if nominal > 0 else 1.0, 41)
    joints = lm.joints if lm.joints != "pd" else "free"
    curves: dict[str, list] = {}
    for mass in masses:
        links = list(sc.arm.links)
        links[j] = dataclasses.replace(links[j], tip_mass=float(mass))
        full = Model(sc.arm.replace(links=tuple(links)))
        both = [full] if model is model.full else [reduce(full, sc.reduction), full]
        for m in both:
            curves.setdefault(m.label, []).append(lin(m, lm.theta, lm.omega, joints=joints).frequencies_hz[:3])
    freqs = {}
    for label, rows in curves.items():
        k = min(len(r) for r in rows)
        freqs[label] = np.array([r[:k] for r in rows])
    return plot_frequencies_vs_angle(masses, freqs, path,
                                     title=f"{sc.name}: natural frequencies vs payload (link {j + 1} tip mass, θ = "
                                     f"{', '.join(f'{v:.3g}' for v in lm.theta)} rad)", joint=0,
                                     xlabel="payload (kg)")


def linear_plots(sc, model, lm, directory: Path) -> list[Path]:
    """frequencies_vs_theta.png (the last joint swept over [0, π]) and bode.png (torque → tip and joint)."""
    from ..plots import plot_bode, plot_frequencies_vs_angle

    directory.mkdir(parents=True, exist_ok=True)
    written = []
    models = {model.label: model}
    if model is not model.full:
        models[model.full.label] = model.full
    n = sc.arm.n_links
    last = n
    flex = [i + 1 for i in sc.arm.flexible_indices]
    if n >= 2:
        angles = np.linspace(0.0, np.pi, 13)
        freqs = {}
        for label, m in models.items():
            rows = []
            for a in angles:
                th = lm.theta.copy()
                th[last - 1] = a
                rows.append(lin(m, th, lm.omega, joints=lm.joints if lm.joints != "pd" else "free").frequencies_hz[:3])
            k = min(len(r) for r in rows)
            freqs[label] = np.array([r[:k] for r in rows])
        clamped = lin(Model(sc.arm), lm.theta, joints="clamped").frequencies_hz[:3]
        written.append(plot_frequencies_vs_angle(angles, freqs, directory / "frequencies_vs_theta.png",
                                                 title=f"{sc.name}: natural frequencies vs θ{last}", joint=last,
                                                 clamped=clamped))
    if flex:
        written.append(_payload_plot(sc, model, lm, directory / "frequencies_vs_payload.png"))
    if lm.joints != "clamped" and flex:
        top = max(max(lin(m, lm.theta, lm.omega, joints="free").frequencies_hz or [10.0]) for m in models.values())
        f = np.logspace(-1, np.log10(1.5 * top), 600)  # up to the highest retained mode of every model
        pairs = [(f"tau_{last}", f"w_tip_{flex[-1]}"), (f"tau_{last}", f"theta_{last}")]
        units = {f"{i} → {o}": f"{lm.output_units.get(o, '')}/(N m)" for i, o in pairs}
        responses = {}
        for label, m in models.items():
            lmm = lin(m, lm.theta, lm.omega, joints="free")
            responses[label] = {f"{i} → {o}": lmm.frequency_response(f, output=o, input=i) for i, o in pairs}
        written.append(plot_bode(f, responses, directory / "bode.png", title=f"{sc.name}: θ = "
                                 f"{', '.join(f'{v:.3g}' for v in lm.theta)} rad", units=units))
    return written

