"""The output map: named signals with units, computed from (t, q, q̇, τ) of the full model.

Every run — forward simulation, inverse dynamics, full, TGM and AIM models, scipy's and the compiled
integrators — ends with one call of :meth:`OutputMap.evaluate` on the full model's coordinates
(reduced models reconstruct theirs once, at the end of the run). The signals, in column order:

=================  =======  ================================================================
name               unit     meaning
=================  =======  ================================================================
``theta_i``        rad      angle of joint i (relative to the previous link's tip frame)
``omega_i``        rad/s    rate of joint i
``tau_i``          N m      torque applied at joint i
``w_tip_j``        m        tip deflection w_j(L) of flexible link j in its base frame
``e_j_k``          kg½ m    modal coordinate k of flexible link j (w = Σ φ_k e_k, mass-normalized φ)
``x_tip_i``        m        base-frame x of the tip of link i (link n: the end effector)
``y_tip_i``        m        base-frame y of the tip of link i
``M_root_j``       N m      bending moment EI w_j''(0) at the root of flexible link j
``theta_ref_i``    rad      PD setpoint of joint i (runs under ``[input.pd]`` only)
``energy_kinetic`` J        ½ q̇ᵀM(q)q̇
``energy_elastic`` J        ½ qᵀKq
``energy_gravity`` J        gravitational potential (zero at the base height)
``energy_total``   J        their sum
``work_in``        J        ∫ τ·θ̇ dt, the work of the joint torques
``dissipated``     J        ∫ q̇ᵀDq̇ dt, the work lost to damping (energy balance: ΔE = W_in − W_diss)
sensor names       —        ``[[sensors]]`` of the scenario (a tip_position sensor gives NAME_x, NAME_y)
=================  =======  ================================================================

Indices are 1-based. :data:`SIGNALS` is this table as data (docs/outputs.md is generated from it).
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from .sensors import Sensor, SENSOR_TYPES, check_sensor

if TYPE_CHECKING:  # pragma: no cover
    from ..description import Arm
    from ..equations.model import Model

__all__ = ["Signal", "OutputMap", "SIGNALS", "builtin_names", "outputs_markdown", "linear_outputs",
           "LINEAR_SENSORS", "LINEAR_OUTPUTS"]


@dataclass(frozen=True)
class Signal:
    """A named output: its unit and meaning."""

    name: str
    unit: str
    description: str


#: the built-in signals as patterns (i: joint/link, j: flexible link, k: mode), in column order.
SIGNALS: tuple[Signal, ...] = (
    Signal("t", "s", "output time"),
    Signal("theta_{i}", "rad", "angle of joint i (relative to the previous link's tip frame)"),
    Signal("omega_{i}", "rad/s", "rate of joint i"),
    Signal("tau_{i}", "N m", "torque applied at joint i"),
    Signal("w_tip_{j}", "m", "tip deflection w_j(L) of flexible link j, in its base frame"),
    Signal("e_{j}_{k}", "kg^0.5 m", "modal coordinate k of flexible link j (w = Σ φ_k e_k, modes mass-normalized)"),
    Signal("x_tip_{i}", "m", "base-frame x of the tip of link i (the last link's tip is the end effector)"),
    Signal("y_tip_{i}", "m", "base-frame y of the tip of link i"),
    Signal("M_root_{j}", "N m", "bending moment EI w_j''(0) at the root of flexible link j"),
    Signal("theta_ref_{i}", "rad", "PD setpoint of joint i (runs under [input.pd] only)"),
    Signal("energy_kinetic", "J", "kinetic energy ½ q̇ᵀM(q)q̇"),
    Signal("energy_elastic", "J", "elastic energy ½ qᵀKq"),
    Signal("energy_gravity", "J", "gravitational potential energy (zero at the base height)"),
    Signal("energy_total", "J", "kinetic + elastic + gravitational energy"),
    Signal("work_in", "J", "∫ τ·θ̇ dt, the work of the joint torques since the start"),
    Signal("dissipated", "J", "∫ q̇ᵀDq̇ dt, the energy lost to damping since the start"),
)


#: sensor types whose output is linear in (q, q̇): an observer measures them exactly through one matrix.
LINEAR_SENSORS = ("strain", "moment", "tip_deflection", "encoder")
#: built-in output names (by prefix) linear in (q, q̇): joint angles and rates, modal coordinates, tip deflections,
#: root moments.
LINEAR_OUTPUTS = ("theta_", "omega_", "e_", "w_tip_", "M_root_")


def linear_outputs(names: Sequence[str], sensors: Sequence["Sensor"] = ()) -> list[str]:
    """Those of ``names`` (outputs of an arm with ``sensors``) that are linear in (q, q̇): what an observer can
    read through one matrix (the others, such as a tip's position, are linear only about a point)."""
    kinds = {c: s.type for s in sensors for c in s.columns}
    return [n for n in names if (kinds[n] in LINEAR_SENSORS if n in kinds else n.startswith(LINEAR_OUTPUTS))]


def builtin_names(arm: "Arm", setpoint: bool = False, modes: dict[int, int] | None = None) -> list[str]:
    """The built-in output names of ``arm``'s full model (without ``t``), in column order.

    ``modes``: {flexible link (1-based): mode count}, default the arm's own counts.
    """
    n = arm.n_links
    flex = [i + 1 for i in arm.flexible_indices]
    modes = modes or {j: arm.links[j - 1].modes for j in flex}
    names = [f"theta_{i}" for i in range(1, n + 1)] + [f"omega_{i}" for i in range(1, n + 1)]
    names += [f"tau_{i}" for i in range(1, n + 1)] + [f"w_tip_{j}" for j in flex]
    names += [f"e_{j}_{k}" for j in flex for k in range(1, modes[j] + 1)]
    names += [f"x_tip_{i}" for i in range(1, n + 1)] + [f"y_tip_{i}" for i in range(1, n + 1)]
    names += [f"M_root_{j}" for j in flex]
    if setpoint:
        names += [f"theta_ref_{i}" for i in range(1, n + 1)]
    names += ["energy_kinetic", "energy_elastic", "energy_gravity", "energy_total", "work_in", "dissipated"]
    return names


@functools.lru_cache(maxsize=None)
def _concrete(name: str) -> Signal:
    """The signal ``name`` (e.g. ``e_2_1``) from its :data:`SIGNALS` pattern, indices filled in."""
    for s in SIGNALS:
        letters = re.findall(r"\{([ijk])\}", s.name)
        rx = "^" + re.sub(r"\\\{[ijk]\\\}", r"(\\d+)", re.escape(s.name)) + "$"
        match = re.match(rx, name)
        if match:
            values = dict(zip(letters, match.groups()))
            text = re.sub(r"\b(joint|link|mode|coordinate) ([ijk])\b",
                          lambda g: f"{g.group(1)} {values.get(g.group(2), g.group(2))}", s.description)
            text = re.sub(r"w_j", f"w_{values.get('j', 'j')}", text)
            return Signal(name, s.unit, text)
    raise KeyError(name)


class OutputMap:
    """The named outputs of runs of ``model`` (the full model) with ``sensors``.

    Parameters
    ----------
    model : the full model whose coordinates q the outputs are computed from.
    sensors : the scenario's sensors (:class:`~flexarm.outputs.sensors.Sensor`).
    setpoint : θ_ref(t) of a PD law (rad), drawn with the joint angles; None for other inputs.
    energies : False leaves the energy terms out (they cost a kernel evaluation per output time).
    """

    def __init__(self, model: "Model", sensors: Sequence[Sensor] = (),
                 setpoint: Callable[[float], NDArray] | None = None, energies: bool = True) -> None:
        self.model = model
        self.sensors = tuple(check_sensor(s, model.arm, k) for k, s in enumerate(sensors))
        self.setpoint = setpoint
        self.energies = bool(energies)
        names = builtin_names(model.arm, setpoint is not None, {ld.index + 1: ld.n_modes for ld in model.flexible})
        if not energies:  # a sweep that needs no energy terms saves their evaluation at every output time
            names = [nm for nm in names if not nm.startswith("energy_")]
        signals = [_concrete(nm) for nm in names]
        taken = set(names)
        for s in self.sensors:
            for col in s.columns:
                if col in taken:
                    raise ValueError(f"sensor {s.name!r}: the output {col!r} exists already")
                taken.add(col)
                signals.append(Signal(col, s.unit, _sensor_text(s, col)))
        self.signals: tuple[Signal, ...] = tuple(signals)

    @property
    def names(self) -> list[str]:
        return [s.name for s in self.signals]

    @property
    def units(self) -> dict[str, str]:
        return {s.name: s.unit for s in self.signals}

    def evaluate(self, t: NDArray, q: NDArray, qd: NDArray, tau: NDArray, work_in: NDArray | None = None,
                 dissipated: NDArray | None = None, energies: bool = True, quantize: bool = True
                 ) -> dict[str, NDArray]:
        """Every signal at the output times.

        Parameters
        ----------
        t : (nt,) times (s); q, qd : (nt, n_q) coordinates and rates of the full model;
        tau : (n_joints, nt) joint torques (N m); work_in, dissipated : (nt,) energy integrals (J),
            NaN when not given.
        energies : False leaves out the energy terms (the linearization takes complex steps through the
            other signals); quantize : False reads encoders without quantization.
        """
        m = self.model
        t = np.asarray(t, dtype=float)
        nt = t.size
        kind = complex if np.iscomplexobj(q) or np.iscomplexobj(qd) or np.iscomplexobj(tau) else float
        q = np.asarray(q, dtype=kind).reshape(nt, m.n_q)
        qd = np.asarray(qd, dtype=kind).reshape(nt, m.n_q)
        tau = np.asarray(tau, dtype=kind).reshape(m.n_joints, nt)
        n = m.n_joints
        out: dict[str, NDArray] = {}
        for i in range(n):
            out[f"theta_{i + 1}"] = q[:, i].copy()
        for i in range(n):
            out[f"omega_{i + 1}"] = qd[:, i].copy()
        for i in range(n):
            out[f"tau_{i + 1}"] = tau[i].copy()
        fr = m.frames(q)
        for ld in m.flexible:
            out[f"w_tip_{ld.index + 1}"] = fr.tips[:, ld.index, 1].copy()
        for ld in m.flexible:
            for k in range(ld.n_modes):
                out[f"e_{ld.index + 1}_{k + 1}"] = q[:, ld.offset + k].copy()
        origins = fr.origins
        for i in range(n):
            out[f"x_tip_{i + 1}"] = origins[:, i + 1, 0].copy()
        for i in range(n):
            out[f"y_tip_{i + 1}"] = origins[:, i + 1, 1].copy()
        for ld in m.flexible:
            out[f"M_root_{ld.index + 1}"] = m.root_moment(q, ld.index + 1).reshape(nt)
        if self.setpoint is not None:
            ref = np.array([np.asarray(self.setpoint(tk), dtype=float) for tk in t]).reshape(nt, n)
            for i in range(n):
                out[f"theta_ref_{i + 1}"] = ref[:, i]
        if energies and self.energies:
            out.update(m.energies(q, qd))
        nan = np.full(nt, np.nan)
        out["work_in"] = nan.copy() if work_in is None else np.asarray(work_in, dtype=float).reshape(nt)
        out["dissipated"] = nan.copy() if dissipated is None else np.asarray(dissipated, dtype=float).reshape(nt)
        for s in self.sensors:
            out.update(s.values(self.model, q, fr, quantize))
        return {name: out[name] for name in self.names if name in out}


def _sensor_text(s: Sensor, col: str) -> str:
    where = f"link {s.link}" if s.link is not None else f"joint {s.joint}"
    text = f"sensor {s.name} ({s.type}, {where}"
    if s.type in ("strain", "moment"):
        text += f", x = {s.x:g} m"
    if s.type == "strain":
        text += f", y = {s.y:g} m"
    if s.type == "encoder" and s.counts_per_rev:
        text += f", {s.counts_per_rev} counts/rev"
    return text + f"): {SENSOR_TYPES[s.type][3]}" + (f" ({col[-1]})" if s.type == "tip_position" else "")


def outputs_markdown() -> str:
    """docs/outputs.md: every output column with its unit and meaning (generated from :data:`SIGNALS`)."""
    lines = [
        "# Outputs",
        "",
        "Every run computes the same named signals from (t, q, q̇, τ) of the full model, once, at the end",
        "of the run (`flexarm.outputs.OutputMap`). They are the columns of `flexarm simulate --csv`, the",
        "variables of `--out` (NetCDF, each with its unit), and `result.outputs` in Python. Indices are",
        "1-based: i a joint or link, j a flexible link, k a mode.",
        "",
        "| name | unit | meaning |",
        "|---|---|---|",
    ]
    for s in SIGNALS:
        lines.append(f"| `{s.name.replace('{', '').replace('}', '')}` | {s.unit} | {s.description} |")
    lines.append("| sensor names | see below | the scenario's `[[sensors]]` |")
    lines += ["", "## Sensors", "", "| type | needs | optional | unit | output |", "|---|---|---|---|---|"]
    for kind, (req, opt, unit, text) in SENSOR_TYPES.items():
        lines.append(f"| `{kind}` | {', '.join(req)} | {', '.join(opt) or '—'} | {unit} | {text} |")
    lines += [
        "",
        "## Files",
        "",
        "- **CSV** (`--csv run.csv`): one plain header line with the names above, one row per output time,",
        "  numbers with 12 significant digits. Beside it, `run.csv.json` records the run: `success`,",
        "  `status`, `message` (why it stopped early, e.g. `interrupted at t = 3.2 s`), the method, the",
        "  model and every column's unit and meaning.",
        "- **NetCDF** (`--out run.nc`): every output as a variable on dimension `t` with `units` and",
        "  `long_name`, the state `y` (`t` × `state`, labelled), the outcome and settings as attributes,",
        "  and the scenario file's text.",
        "",
        "A run that fails or is interrupted writes what it computed up to that moment, marked",
        "`success = false` with the reason in `message`; a run that computed nothing past its start",
        "writes no files.",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover
    print(outputs_markdown(), end="")
