"""The result of a run: data only, assembled once at the end of the run.

Shaped like python-control's ``TimeResponseData`` and scipy's ``OdeResult``: ``t``, the states ``y`` of
the simulated model, the inputs ``tau``, and the named ``outputs`` of the
:class:`~flexarm.outputs.OutputMap` (with units), plus the solver's outcome. The full model's
coordinates ``q``, ``qd`` (reduced models reconstruct theirs) are computed once, when the result is
built; nothing is re-solved on access.
"""

from __future__ import annotations

import os
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..outputs import OutputMap, Signal

if TYPE_CHECKING:  # pragma: no cover
    from ..equations.model import DynamicsModel, Model

__all__ = ["SimulationResult", "build_result", "SUCCESS", "FAILED", "INTERRUPTED", "state_labels"]

#: ``status`` of a run that reached its end, failed (diverged, solver or law failure), was interrupted.
SUCCESS, FAILED, INTERRUPTED = 0, -1, -2


def state_labels(model: "DynamicsModel") -> list[str]:
    """Names of the model's state y = (q, q̇): theta_i, e_j_k, then omega_i, edot_j_k (full-model indices)."""
    full = model.full
    names = [f"theta_{i + 1}" for i in range(full.n_joints)]
    names += [f"e_{ld.index + 1}_{k + 1}" for ld in full.flexible for k in range(ld.n_modes)]
    own = [names[i] for i in model.own_index]
    rates = [("omega_" + n[6:]) if n.startswith("theta_") else ("edot_" + n[2:]) for n in own]
    return own + rates


@dataclass
class SimulationResult:
    """Outcome of a run (forward or inverse dynamics).

    Attributes
    ----------
    t : (nt,) output times (s).
    y : (n_state, nt) states y = (q, q̇) of the simulated model (``state_labels`` names them).
    tau : (n_joints, nt) joint torques (N m): applied (forward) or required (inverse dynamics).
    q, qd : (nt, n_q) coordinates and rates of the full model (reduced models: reconstructed).
    outputs : {name: (nt,) array} of every signal of the output map (``units``, ``signals``);
        ``sensor_labels`` names the scenario's sensors among them.
    success, status, message : outcome (status 0 reached the end, -1 failed, -2 interrupted); a run
        that stops early keeps its results up to that moment.
    nfev, njev, nlu : right-hand-side / Jacobian evaluations and LU decompositions.
    wall_time : seconds of integration; method : the integrator that ran.
    peak_deflection : {flexible link (1-based): largest |w(x)| (m) over the link (21 points) and the output times}.
    max_deflection_ratio : largest peak_deflection/L of any flexible link; for a run of the compiled loops also the
        largest tip |w|/L at any accepted step (a peak between output rows).
    warnings : validity messages (small-deflection limit) raised during the run.
    attrs : settings (tolerances, time span, method requested, scenario name, …).
    """

    t: NDArray
    y: NDArray
    tau: NDArray
    q: NDArray
    qd: NDArray
    outputs: dict[str, NDArray]
    signals: tuple[Signal, ...]
    model: "DynamicsModel"
    success: bool
    status: int
    message: str
    nfev: int
    njev: int
    nlu: int
    wall_time: float
    method: str
    state_labels: list[str] = field(default_factory=list)
    sensor_labels: list[str] = field(default_factory=list)
    peak_deflection: dict[int, float] = field(default_factory=dict)
    max_deflection_ratio: float = 0.0
    warnings: list[str] = field(default_factory=list)
    attrs: dict[str, Any] = field(default_factory=dict)

    def __repr__(self) -> str:
        span = f"t = {self.t[0]:g}…{self.t[-1]:g} s" if self.t.size else "no output"
        return (f"<SimulationResult {self.model.describe()}: {span} ({self.t.size} outputs), {self.method}, "
                f"{'success' if self.success else 'failed: ' + self.message}, max |w|/L = "
                f"{self.max_deflection_ratio:.3g}>")

    def _repr_html_(self) -> str:
        from ..display import html_table

        rows = []
        for name, v in self.outputs.items():
            v = np.asarray(v)
            finite = v[np.isfinite(v)] if v.size else v
            lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (float("nan"),) * 2
            rows.append([name, self.units.get(name, ""), lo, hi])
        span = f"{self.t[0]:g}–{self.t[-1]:g} s, {self.t.size} outputs" if self.t.size else "no output"
        note = (f"{self.method}, {self.nfev} evaluations, {'success' if self.success else 'failed: ' + self.message}"
                f"; peak deflection per flexible link (m): "
                + ", ".join(f"{k}: {v:.4g}" for k, v in self.peak_deflection.items()))
        return html_table(f"SimulationResult: {self.model.describe()}, {span}", rows, ["output", "unit", "min", "max"],
                          note=note)

    def plot(self, signals: Sequence[str] | None = None):
        """A matplotlib Figure of ``signals`` against time (default: the sensors, else the joint angles and tip
        deflections), a panel per unit. In a notebook it shows inline; ``fig.savefig(path)`` writes it."""
        from ..plots import signals_figure

        if signals is None:
            signals = list(self.sensor_labels) or ([f"theta_{i + 1}" for i in range(self.tau.shape[0])]
                                                   + [f"w_tip_{j}" for j in self.flexible_links])
        return signals_figure(self, list(signals))

    def animate(self, max_frames: int = 100, fps: int = 20, magnify: float | None = None):
        """An animation of the arm that plays inline in a notebook (:class:`flexarm.plots.ArmAnimation`)."""
        from ..plots import ArmAnimation

        return ArmAnimation(self, max_frames, fps, magnify)

    # -- the TimeResponseData vocabulary
    @property
    def time(self) -> NDArray:
        return self.t

    @property
    def states(self) -> NDArray:
        return self.y

    @property
    def inputs(self) -> NDArray:
        return self.tau

    @property
    def input_labels(self) -> list[str]:
        return [f"tau_{i + 1}" for i in range(self.tau.shape[0])]

    @property
    def output_labels(self) -> list[str]:
        return list(self.outputs)

    @property
    def units(self) -> dict[str, str]:
        """{output name: unit}."""
        return {s.name: s.unit for s in self.signals}

    @property
    def interrupted(self) -> bool:
        return self.status == INTERRUPTED

    # -- convenient views of the outputs
    @property
    def physical(self) -> "Model":
        """The full model, whose coordinates ``q`` are."""
        return self.model.full

    @property
    def flexible_links(self) -> list[int]:
        """1-based indices of the flexible links."""
        return [ld.index + 1 for ld in self.physical.flexible]

    @property
    def theta(self) -> NDArray:
        """(n_joints, nt) joint angles (rad)."""
        return self.q[:, : self.physical.n_joints].T

    @property
    def omega(self) -> NDArray:
        """(n_joints, nt) joint rates (rad/s)."""
        return self.qd[:, : self.physical.n_joints].T

    @property
    def work_in(self) -> NDArray:
        """(nt,) ∫ τ·θ̇ dt (J)."""
        return self.outputs["work_in"]

    @property
    def dissipated(self) -> NDArray:
        """(nt,) ∫ q̇ᵀDq̇ dt (J)."""
        return self.outputs["dissipated"]

    def tip_deflection(self, link: int) -> NDArray:
        """(nt,) tip deflection of flexible link ``link`` (1-based) in its base frame (m): output ``w_tip_{link}``."""
        key = f"w_tip_{link}"
        if key not in self.outputs:
            raise KeyError(f"link = {link!r} is not allowed; flexible links are {self.flexible_links}")
        return self.outputs[key]

    def strain(self, link: int, x: ArrayLike, y_c: float) -> NDArray:
        """(nt, nx) surface strain −y_c w''(x) at positions x (m) of link ``link``, from the stored q."""
        return self.physical.strain(self.q, link, x, y_c)

    def tip_position(self) -> NDArray:
        """(nt, 2) end-effector position in the base frame (m): outputs ``x_tip_n``, ``y_tip_n``."""
        n = self.physical.n_joints
        return np.column_stack([self.outputs[f"x_tip_{n}"], self.outputs[f"y_tip_{n}"]])

    def energy(self) -> dict[str, NDArray]:
        """Energies (J) at the output times: kinetic, elastic, gravity, total."""
        return {k: self.outputs[f"energy_{k}"] for k in ("kinetic", "elastic", "gravity", "total")}

    # -- as tables
    def to_xarray(self):
        """An :class:`xarray.Dataset`: every output on dimension ``t`` with units, the state ``y``, the outcome."""
        import json

        import xarray as xr

        from ..io import json_default

        data = {s.name: ("t", np.asarray(self.outputs[s.name]), {"units": s.unit, "long_name": s.description})
                for s in self.signals}
        data["y"] = (("t", "state"), np.asarray(self.y).T, {"long_name": "state y = (q, q̇) of the simulated model"})
        ds = xr.Dataset(data, coords={"t": ("t", self.t, {"units": "s"}),
                                      "state": ("state", np.array(self.state_labels, dtype=str))})
        ds.attrs.update(
            {
                "model": self.model.describe(),
                "method": self.method,
                "success": int(self.success),
                "status": int(self.status),
                "message": self.message,
                "nfev": self.nfev,
                "max_deflection_ratio": self.max_deflection_ratio,
            }
        )
        for k, v in self.attrs.items():
            ds.attrs[k] = v if isinstance(v, (str, int, float)) else json.dumps(v, default=json_default)
        return ds

    def to_pandas(self):
        """A :class:`pandas.DataFrame` of the outputs indexed by ``t`` (units in ``df.attrs['units']``)."""
        import pandas as pd

        df = pd.DataFrame(self.outputs, index=pd.Index(self.t, name="t"))
        df.attrs["units"] = self.units
        return df


def _peak_deflection(model: "Model", q: NDArray) -> dict[int, float]:
    """{flexible link (1-based): largest |w(x)| (m) on 21 points of the link over q of shape (nt, n_q)}."""
    out = {}
    for ld in model.flexible:
        w = model.deflection(q, ld.index + 1, np.linspace(0.0, ld.link.length, 21))
        out[ld.index + 1] = float(np.nanmax(np.abs(w))) if w.size else float("nan")
    return out


#: a run of a full or truncated model whose energy balance ΔE = W_in − W_diss misses by more than this fraction of
#: the energy it exchanged (or held as kinetic and elastic energy) gets a warning: its tolerances are too loose.
ENERGY_BALANCE_LIMIT = 1e-3
#: a run that exchanges and holds less energy than this (J: a kilogram at 1.4 µm/s) is at rest for the test: its
#: balance has nothing to be a fraction of (a torque acting at the run's first instant only, 5e-19 J, had been warned
#: about as an inaccurate integration)
ENERGY_BALANCE_FLOOR = 1e-12


_PACKAGE = str(Path(__file__).resolve().parents[1]) + os.sep  # (flexarm's folder, so that flexarm_x/ is not in it)


def _user_stacklevel() -> int:
    """The ``stacklevel`` of a warning that points at the first caller outside flexarm (the user's line that ran
    ``simulate``, ``Scenario.run``, …), however deep in flexarm it is raised."""
    frame, level = sys._getframe(1), 1
    while frame is not None and frame.f_code.co_filename.startswith(_PACKAGE):
        frame, level = frame.f_back, level + 1
    return level


def _check_energy_balance(res: SimulationResult) -> None:
    """Warn when the run's energy balance does not close: a tolerance that lets the run pass its own error test
    (atol is absolute, on modal coordinates of 1e-9 … 1e-4) and still says something physically wrong."""
    o = res.outputs
    gap = o["energy_total"] - o["energy_total"][0] - o["work_in"] + o["dissipated"]
    scale = max(float(np.max(np.abs(o["work_in"]))), float(np.max(np.abs(o["dissipated"]))),
                float(np.max(o["energy_kinetic"] + o["energy_elastic"])))
    worst = float(np.max(np.abs(gap)))
    if not (scale > ENERGY_BALANCE_FLOOR and np.isfinite(worst)) or worst <= ENERGY_BALANCE_LIMIT * scale:
        return
    rtol, atol = res.attrs.get("rtol"), res.attrs.get("atol")
    msg = (f"the energy balance misses by {worst:.3g} J, {worst / scale:.2%} of the {scale:.3g} J the run exchanged "
           f"(ΔE = W_in − W_diss): the integration is not accurate at rtol = {rtol}, atol = {atol}; tighten them "
           "(atol is absolute, on modal coordinates of 1e-9 … 1e-4)")
    res.warnings.append(msg)
    warnings.warn(msg, RuntimeWarning, stacklevel=_user_stacklevel())


def build_result(model: "DynamicsModel", outputs: OutputMap | None, t: NDArray, y: NDArray, tau: NDArray,
                 work_in: NDArray, dissipated: NDArray, *, status: int, message: str, nfev: int, njev: int,
                 nlu: int, wall: float, method: str, attrs: dict[str, Any], deflection_limit: float
                 ) -> SimulationResult:
    """The result of a run from its raw series: non-finite tails cut, full coordinates and outputs computed once.

    Parameters
    ----------
    y : (n_state, nt) states of ``model``; tau : (n_joints, nt); work_in, dissipated : (nt,).
    outputs : the output map (default: the full model's, no sensors).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float).reshape(model.n_state, t.size)
    tau = np.asarray(tau, dtype=float).reshape(model.n_joints, t.size)
    work_in, dissipated = np.asarray(work_in, dtype=float), np.asarray(dissipated, dtype=float)
    finite = np.all(np.isfinite(y), axis=0) & np.all(np.isfinite(tau), axis=0)
    if not np.all(finite):
        keep = int(np.argmax(~finite))
        t, y, tau, work_in, dissipated = t[:keep], y[:, :keep], tau[:, :keep], work_in[:keep], dissipated[:keep]
        if status == SUCCESS:
            status = FAILED
        message = f"the state became non-finite after t = {float(t[-1]) if t.size else 0.0:.6g} s; " + message
    full = model.full
    omap = outputs if outputs is not None else OutputMap(full)
    if omap.model is not full:
        raise ValueError("outputs: the output map belongs to another model than the one simulated")
    if t.size:
        q, qd = model.coordinates(y, tau)
    else:
        q, qd = np.zeros((0, full.n_q)), np.zeros((0, full.n_q))
    values = omap.evaluate(t, q, qd, tau, work_in, dissipated)
    res = SimulationResult(
        t=t, y=y, tau=tau, q=q, qd=qd, outputs=values, signals=omap.signals, model=model,
        success=status == SUCCESS, status=status, message=message, nfev=int(nfev), njev=int(njev), nlu=int(nlu),
        wall_time=float(wall), method=method, state_labels=state_labels(model),
        sensor_labels=[c for sensor in omap.sensors for c in sensor.columns], attrs=dict(attrs),
    )
    if status == SUCCESS and t.size > 1 and "energy_total" in values and model.slaved == "none":
        _check_energy_balance(res)  # (an AIM's slaved modes do not conserve it: there it tests the model)
    if t.size and full.flexible:
        res.peak_deflection = _peak_deflection(full, q)
        rows = max(res.peak_deflection[ld.index + 1] / ld.link.length for ld in full.flexible)
        # the compiled loops also test the tips at every accepted step: a peak between sparse output rows counts
        steps = float(attrs.get("tip_deflection_ratio_steps", 0.0))
        res.max_deflection_ratio = max(rows, steps)
        if res.max_deflection_ratio > deflection_limit and full.arm.centreline != "exact":
            msg = (
                f"largest deflection |w|/L = {res.max_deflection_ratio:.3g} exceeds the small-deflection "
                f"limit {deflection_limit:g}; the linear-curvature beam model is outside its validity "
                "(beam_kinematics = \"exact\" holds for large deflections)"
                + (f"; reached between output rows (the rows' largest is {rows:.3g})" if rows <= deflection_limit
                   else "")
            )
            res.warnings.append(msg)
            warnings.warn(msg, RuntimeWarning, stacklevel=_user_stacklevel())
    return res
