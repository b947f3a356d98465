"""A scenario's ``[controller]``: design on the scenario's (reduced) model, check on the full nonlinear plant.

```toml
[controller]
type = "lqr"                    # "pd" | "lqr" | "lqg"
target = [0.3, 0.3]             # final joint angles (rad); the arm starts from [initial] theta
move_time = 0.0                 # s: 0 is a step of the reference, > 0 a minimum-jerk move
shaper = "zvd"                  # optional: "zv" | "zvd" | "ei", from the design model's first flexible mode
weights = { w_tip_2 = 1e6, theta_1 = 100, theta_2 = 100, edot_2_1 = 1e4 }   # lqr, lqg: outputs or states
r = 1.0                         # lqr, lqg: torque weight(s)
kp = [20.0, 8.0]                # pd: gains (N m/rad, N m s/rad)
kd = [5.0, 2.0]
measurements = ["enc1", "enc2", "sg"]                 # lqg: sensors or outputs the observer reads
noise = { enc1 = 1e-7, enc2 = 1e-7, sg = 1e-12 }      # lqg: their variances
process_noise = 1e-2            # lqg: torque-noise variance (N² m²)
plant_modes = 10                # modes of the full plant the design is checked on (default: the arm's)
compare_pd = true               # lqr, lqg: also run the PD controller of equal joint bandwidth
sample_time = 0.001             # lqr, lqg: s, a sampled controller with a zero-order hold (default: continuous);
                                # a sampled LQG reads its encoders quantized to their counts
torque_limit = [1.0, 0.5]       # lqr, lqg: |τ| limits per joint (N m) on the applied torque
```

The design model is the scenario's model (``[reduction]``: e.g. AIM(1 of 3)), linearized at the
target with free joints; the plant is the full model with ``plant_modes`` modes.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from ..description import Arm
from ..inputs.expr import parse
from ..schema import CONTROLLER_TYPES, unknown_key
from .design import ControlError

__all__ = ["ControllerSettings", "CONTROLLER_KEYS", "CONTROLLER_TYPES", "run_controller", "ControlReport",
           "make_design", "linear_stability_margin", "check_signals"]

CONTROLLER_KEYS = ("type", "target", "move_time", "shaper", "weights", "r", "kp", "kd", "measurements", "noise",
                   "process_noise", "plant_modes", "compare_pd", "t_end", "sample_time", "torque_limit", "dt",
                   "horizon", "tip_limit")
_ONLY = {"move_time": ("pd", "lqr", "lqg"), "shaper": ("pd", "lqr", "lqg"), "kp": ("pd",), "kd": ("pd",),
         "weights": ("lqr", "lqg", "mpc"), "r": ("lqr", "lqg", "mpc"), "measurements": ("lqg", "mpc"),
         "noise": ("lqg", "mpc"), "process_noise": ("lqg", "mpc"), "compare_pd": ("lqr", "lqg"), "sample_time": ("lqr", "lqg"),
         "torque_limit": ("lqr", "lqg", "mpc"), "dt": ("mpc",), "horizon": ("mpc",), "tip_limit": ("mpc",)}


def _numbers(value: Any, field: str, n: int, lo: float | None = None, positive: bool = False) -> np.ndarray:
    vals = value if isinstance(value, list) else [value] * n
    if len(vals) != n or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) for v in vals):
        raise ControlError(f"controller.{field} = {value!r} is not allowed; expected {n} finite numbers (or one)")
    arr = np.asarray(vals, dtype=float)
    if lo is not None and np.any(arr < lo) or positive and np.any(arr <= 0):
        raise ControlError(f"controller.{field} = {value!r} is not allowed; expected numbers "
                           f"{'> 0' if positive else f'>= {lo}'}")
    return arr


def _number(value: Any, field: str, lo: float | None = None, positive: bool = False) -> float:
    """One finite number (a list is refused: the key is not per joint)."""
    if (isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value)
            or lo is not None and value < lo or positive and value <= 0):
        bound = " > 0" if positive else f" >= {lo}" if lo is not None else ""
        raise ControlError(f"controller.{field} = {value!r} is not allowed; expected a finite number{bound}")
    return float(value)


@dataclass(frozen=True, eq=False)
class ControllerSettings:
    """A validated ``[controller]`` table."""

    type: str
    target: np.ndarray
    move_time: float = 0.0
    shaper: str | None = None
    weights: Mapping[str, float] = field(default_factory=dict)
    r: np.ndarray | None = None
    kp: np.ndarray | None = None
    kd: np.ndarray | None = None
    measurements: tuple[str, ...] = ()
    noise: Mapping[str, float] = field(default_factory=dict)
    process_noise: float = 1e-2
    plant_modes: int | None = None
    compare_pd: bool = True
    t_end: float | None = None
    sample_time: float = 0.0
    torque_limit: np.ndarray | None = None
    dt: float = 0.01
    horizon: int = 40
    tip_limit: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """The table these settings were read from (resolved values; defaults included, None left out)."""
        out: dict[str, Any] = {}
        for k in CONTROLLER_KEYS:
            v = getattr(self, k)
            if v is None or (k in _ONLY and self.type not in _ONLY[k]) or (k == "sample_time" and v == 0.0) or (
                    self.type == "mpc" and k in ("measurements", "noise", "process_noise") and not self.measurements):
                continue
            out[k] = v.tolist() if isinstance(v, np.ndarray) else (list(v) if isinstance(v, tuple) else
                                                                   dict(v) if isinstance(v, Mapping) else v)
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], arm: Arm) -> "ControllerSettings":
        if not isinstance(d, Mapping):
            raise ControlError(f"[controller] must be a table, got {d!r}")
        unknown = [k for k in d if k not in CONTROLLER_KEYS]
        if unknown:
            raise ControlError(f"[controller]: {unknown_key(unknown[0], CONTROLLER_KEYS)}")
        kind = d.get("type")
        if kind not in CONTROLLER_TYPES:
            raise ControlError(f"controller.type = {kind!r} is not allowed; expected one of {', '.join(CONTROLLER_TYPES)}")
        for key, kinds in _ONLY.items():
            if key in d and kind not in kinds:
                raise ControlError(f"controller.{key} does not apply to type = {kind!r} (only {', '.join(kinds)})")
        n = arm.n_links
        if "target" not in d:
            raise ControlError("[controller]: 'target' (final joint angles, rad) is required")
        kw: dict[str, Any] = {"type": kind, "target": _numbers(d["target"], "target", n)}
        if "move_time" in d:
            kw["move_time"] = _number(d["move_time"], "move_time", lo=0.0)
        if "t_end" in d:
            kw["t_end"] = _number(d["t_end"], "t_end", positive=True)
        if "shaper" in d:
            if d["shaper"] not in ("zv", "zvd", "ei"):
                raise ControlError(f"controller.shaper = {d['shaper']!r} is not allowed; expected 'zv', 'zvd' or 'ei'")
            kw["shaper"] = d["shaper"]
        if kind == "pd":
            for key in ("kp", "kd"):
                if key not in d:
                    raise ControlError(f"[controller]: a pd controller needs {key!r}")
            # kp = 0 leaves a joint without position feedback: it cannot be brought to, or held at, its target
            kw["kp"] = _numbers(d["kp"], "kp", n, positive=True)
            kw["kd"] = _numbers(d["kd"], "kd", n, lo=0.0)
        else:
            w = d.get("weights")
            if not isinstance(w, Mapping) or not w:
                raise ControlError(f"[controller]: an {kind} controller needs weights = {{output or state = weight}}")
            kw["weights"] = {k: _number(v, f"weights.{k}", lo=0.0) for k, v in w.items()}
            if not any(kw["weights"].values()):
                raise ControlError(f"controller.weights = {dict(w)!r} is not allowed: every weight is 0, so the "
                                   f"{kind} would apply no feedback; give at least one weight > 0")
            kw["r"] = _numbers(d.get("r", 1.0), "r", n, positive=True)
            if "compare_pd" in d:
                if not isinstance(d["compare_pd"], bool):
                    raise ControlError(f"controller.compare_pd = {d['compare_pd']!r} is not allowed; expected true or false")
                kw["compare_pd"] = d["compare_pd"]
        if kind == "lqg" or (kind == "mpc" and ("measurements" in d or "noise" in d or "process_noise" in d)):
            meas = d.get("measurements")
            if not isinstance(meas, list) or not meas or not all(isinstance(m, str) for m in meas):
                raise ControlError(f"[controller]: an {kind} controller {'needs' if kind == 'lqg' else 'with an observer needs'} "
                                   "measurements = [names of sensors or outputs]")
            twice = [m for k, m in enumerate(meas) if m in meas[:k]]
            if twice:
                raise ControlError(f"controller.measurements = {meas!r} is not allowed: {twice[0]!r} is listed twice")
            noise = d.get("noise", {})
            if not isinstance(noise, Mapping) or set(noise) != set(meas):
                raise ControlError(f"controller.noise = {noise!r} is not allowed; expected one variance per measurement "
                                   f"{meas}")
            kw["measurements"] = tuple(meas)
            kw["noise"] = {k: _number(v, f"noise.{k}", positive=True) for k, v in noise.items()}
            if "process_noise" in d:
                kw["process_noise"] = _number(d["process_noise"], "process_noise", positive=True)
        if "sample_time" in d:
            kw["sample_time"] = _number(d["sample_time"], "sample_time", positive=True)
        if "dt" in d:
            kw["dt"] = _number(d["dt"], "dt", positive=True)
        if "tip_limit" in d:
            kw["tip_limit"] = _number(d["tip_limit"], "tip_limit", positive=True)
        if "horizon" in d:
            hz = d["horizon"]
            if isinstance(hz, bool) or not isinstance(hz, int) or not 2 <= hz <= 400:
                raise ControlError(f"controller.horizon = {hz!r} is not allowed; expected an integer 2..400")
            kw["horizon"] = hz
        if "torque_limit" in d:
            kw["torque_limit"] = _numbers(d["torque_limit"], "torque_limit", n, positive=True)
        if "plant_modes" in d:
            pm = d["plant_modes"]
            if isinstance(pm, bool) or not isinstance(pm, int) or not 1 <= pm <= 40:
                raise ControlError(f"controller.plant_modes = {pm!r} is not allowed; expected an integer 1..40")
            kw["plant_modes"] = pm
        return cls(**kw)


def _weighable(arm: Arm, sensors, kept: Sequence[int] | None = None) -> list[str]:
    """The names a design's ``weights`` may give: the linearized outputs and the sensors' columns, then the
    design model's modal rates (``kept``: its modes per flexible link, a reduction's retained ones; None: the
    arm's)."""
    from ..analysis.linear import linearized
    from ..outputs import builtin_names

    names = [n for n in builtin_names(arm) if linearized(n)]
    names += [c for s in sensors for c in s.columns]
    kept = [arm.links[j].modes for j in arm.flexible_indices] if kept is None else kept
    names += [f"edot_{j + 1}_{k + 1}" for j, n in zip(arm.flexible_indices, kept) for k in range(n)]
    return list(dict.fromkeys(names))


def check_signals(cs: ControllerSettings, arm: Arm, sensors, source: str = "controller.measurements",
                  kept: Sequence[int] | None = None) -> None:
    """Refuse, when the scenario is read, weights that name neither an output nor a state of the design model
    (``kept``: its modes per flexible link, as :func:`_weighable`), and measurements that name no signal an
    observer can read (listing those); ``source`` names where the measurements come from in the message."""
    from ..outputs import builtin_names, linear_outputs

    if cs.weights:
        weighable = _weighable(arm, sensors, kept)
        for name in cs.weights:
            if name not in weighable:
                raise ControlError(f"controller.weights: {name!r} is neither an output nor a state of this "
                                   f"scenario; expected one of {', '.join(weighable)}")
    if not cs.measurements:
        return
    plant = arm.with_modes(cs.plant_modes) if cs.plant_modes else arm
    every = builtin_names(plant) + [c for s in sensors for c in s.columns]
    names = linear_outputs(every, sensors)
    # (an output not linear in (q, q̇), such as a tip's position, is linear only about a point: no observer row)
    missing = [repr(m) + (" (an output of this scenario, but not linear in the state)" if m in every else "")
               for m in cs.measurements if m not in names]
    if missing:
        what = (f"{missing[0]} is not a signal" if len(missing) == 1 else
                f"{', '.join(missing[:-1])} and {missing[-1]} are not signals")
        raise ControlError(f"{source}: {what} of this scenario an observer can read; available: {', '.join(names)}")


@dataclass
class ControlReport:
    """What a ``[controller]`` run gives: the design, the closed-loop results and their metrics."""

    settings: ControllerSettings
    design: Any  # LinearModel of the design model at the target
    result: Any  # SimulationResult of the plant under the controller
    metrics: dict[str, Any]
    baseline: Any = None  # the PD of equal joint bandwidth (lqr, lqg)
    baseline_metrics: dict[str, Any] | None = None
    info: dict[str, Any] = field(default_factory=dict)
    saved: Any = None  # the lqr/lqg design as a travelling Design (control.design)
    reference: Any = None  # (n_joints, nt) θ_ref at the result's output times (rad)
    unshaped_reference: Any = None  # the same move before the shaper, when there is one
    interrupted: str | None = None  # "SIGINT" or "SIGTERM" when a signal stopped a run (``on_signal="return"``)

    def to_json(self) -> dict:
        out = {"type": self.settings.type, "metrics": self.metrics, **self.info}
        if self.baseline_metrics is not None:
            out["pd_equal_bandwidth"] = self.baseline_metrics
        return out


def _reference_text(theta0: float, target: float, move_time: float) -> str:
    if move_time <= 0:
        return f"{target!r}" if theta0 == target else f"{theta0!r} + {target - theta0!r}*step(t)"
    s = f"min(t/{move_time!r}, 1)"
    return f"{theta0!r} + {target - theta0!r}*(10*{s}^3 - 15*{s}^4 + 6*{s}^5)"


def run_controller(scenario, progress=False, design=None, energies: bool = True,
                   t_end: float | None = None, time_limit: float | None = None,
                   on_signal: str = "raise") -> ControlReport:
    """Design the scenario's controller and run it, and its PD baseline, on the full plant.

    With ``design`` (a :class:`~flexarm.control.design.Design`, e.g. loaded from a file) that design runs instead of
    a new one: on this scenario's arm, which may differ from the design's in its parameters (a fitted arm) but
    not in its links. The scenario's ``[controller]`` table, or the design's when it has none, sets the target,
    the plant and the run. ``energies=False`` leaves the energy outputs out (a sweep's cases). ``t_end`` (s) ends
    the closed loop there instead of at ``controller.t_end`` or the scenario's ``[simulation] t_end``;
    ``time_limit`` (s of wall time) limits each run, as for :func:`~flexarm.simulation.simulate.simulate`.

    ``on_signal``: after Ctrl-C or SIGTERM stopped a run, ``"raise"`` (default) :class:`~flexarm.simulation.monitor.
    Interrupted` or :class:`~flexarm.simulation.monitor.Terminated` with what that run computed, as ``simulate``
    does; ``"return"`` the report up to there, its :attr:`ControlReport.interrupted` set: the closed loop's
    partial run and its metrics, or the complete closed loop when the PD baseline was stopped.
    """
    from ..analysis import linearize
    from ..equations.model import Model
    from ..inputs.torques import PDController
    from ..simulation.monitor import SIGNAL_POLICIES, raise_if_stopped
    from ..simulation.simulate import simulate
    from .closed_loop import settling_time, simulate_closed_loop, step_metrics, vibration
    from .design import gain_units, pd_equal_bandwidth
    from .shaping import make, shape_expression

    if on_signal not in SIGNAL_POLICIES:
        raise ControlError(f"on_signal = {on_signal!r} is not allowed; expected one of {', '.join(SIGNAL_POLICIES)}")
    arm = scenario.arm
    cs: ControllerSettings = scenario.controller
    differs: list[str] = []
    if design is not None:
        differs = design.check_arm(arm.to_dict())
        if cs is None:
            cs = ControllerSettings.from_dict(design.settings or {}, arm)
        if cs.type not in ("lqr", "lqg"):
            raise ControlError(f"a saved {design.kind} design runs in place of an lqr or lqg controller; the "
                               f"scenario's [controller] is of type {cs.type!r}")
        if design.observer is not None:
            # (its measurements against this scenario's signals; its weights made its gains, which it keeps)
            check_signals(dataclasses.replace(cs, measurements=design.observer.measurements, weights={}), arm,
                          scenario.sensors,
                          source="--design: the saved design's observer reads the measurements "
                                 f"{', '.join(design.observer.measurements)}")
        cs = dataclasses.replace(cs, type=design.kind,
                                 sample_time=design.sample_time if design.sample_time > 0 else cs.sample_time)
    elif cs is None:
        raise ControlError("the scenario has no [controller] table (or give a saved design)")
    given = design is not None
    nj = arm.n_links
    design_model = scenario.model() if design is None else None  # (a given design carries its own)
    if design is None and cs.type in ("lqr", "lqg"):
        design = make_design(scenario, design_model)
    plant_arm = arm.with_modes(cs.plant_modes) if cs.plant_modes else arm
    plant = Model(plant_arm)
    y0 = scenario.initial_state(plant)
    theta0 = y0[:nj]
    sim = scenario.simulation
    if t_end is not None:
        if not (np.isfinite(t_end) and t_end > sim.t_start):
            raise ControlError(f"t_end = {t_end!r} is not allowed; expected a time > t_start = {sim.t_start:g} (s)")
        cs = dataclasses.replace(cs, t_end=float(t_end))
    t1 = cs.t_end or sim.t_end
    if t1 > sim.t_end:  # the output rows go on to the loop's end
        sim = dataclasses.replace(sim, t_end=t1)
    t = sim.t_eval()
    if t is not None:  # the rows to the loop's end, its end a row (as t_end is of the scenario's)
        t = t[t <= t1]
        if t.size and t[-1] < t1:
            t = np.append(t, t1)
    lm = design.feedback.design if design is not None else linearize(design_model, cs.target,
                                                                     outputs=scenario.output_map(design_model))
    flex = lm.frequencies_hz
    info: dict[str, Any] = {"design_model": lm.model if design is not None else design_model.describe(),
                            "plant": plant.describe(), "target": cs.target.tolist(), "design_frequencies_hz": flex}
    if given:
        info["design_file"] = {"scenario": design.scenario, "digest": design.digest(), "arm_differs": differs}
    texts = [_reference_text(float(theta0[i]), float(cs.target[i]), cs.move_time) for i in range(nj)]
    plant_map = scenario.output_map(plant, energies=energies)
    if cs.type == "pd":
        gains = {"kp": cs.kp, "kd": cs.kd}
        mode = _dominant_flexible(linearize(design_model, cs.target, joints=gains).poles(), flex)
    elif cs.type == "mpc":
        mode = None
    else:
        fb = design.feedback
        bw = list(fb.joint_bandwidth_hz)
        info.update({"K": fb.K.tolist(), "K_states": list(fb.state_labels), "K_units": gain_units(fb.state_labels),
                     "design_poles": [complex(p) for p in fb.poles], "joint_bandwidth_hz": bw,
                     "sample_time_s": cs.sample_time})
        acl = lm.A - lm.B @ fb.K
        lam = np.linalg.eigvals(acl)
        mode = _dominant_flexible(lam, flex)
    shaper = None
    unshaped = list(texts)
    if cs.shaper:
        shaper = make(cs.shaper, 2 * np.pi * mode[0], mode[1])
        texts = [shape_expression(x, shaper) for x in texts]
        info["shaper"] = {"kind": cs.shaper, "frequency_hz": mode[0], "damping_ratio": mode[1],
                          "amplitudes": shaper.amplitudes.tolist(), "times": shaper.times.tolist()}
    exprs = [parse(x) for x in texts]
    period = 1.0 / (flex[0] if flex else 1.0)

    def metrics(res) -> dict[str, Any]:
        out: dict[str, Any] = {"success": bool(res.success), "message": res.message}
        for i in range(nj):
            if cs.target[i] != theta0[i]:
                out[f"joint_{i + 1}"] = step_metrics(res.t, res.theta[i], final=float(cs.target[i]))
            out[f"final_theta_{i + 1}"] = float(res.theta[i][-1])
        for j in res.flexible_links:
            w = res.tip_deflection(j)
            v = vibration(res.t, w, period)
            vmax = float(np.nanmax(np.abs(v))) if np.any(np.isfinite(v)) else None
            tip = {"peak_m": float(np.max(np.abs(w))),
                   "settling_time_s": settling_time(res.t, w, 0.02 * float(np.max(np.abs(w)))),
                   "vibration_peak_m": vmax,
                   # settled: inside its band for at least one period of the mode where it is defined
                   "vibration_settling_time_s": None if vmax is None else settling_time(res.t, v, 0.02 * vmax,
                                                                                        hold=period)}
            why = []
            if tip["settling_time_s"] is None:
                why.append(f"the tip deflection is outside 2 % of its peak at the run's end (t = {res.t[-1]:g} s)")
            if vmax is None:
                why.append(f"the run is shorter than one period of the first mode ({period:.3g} s): no vibration")
            elif tip["vibration_settling_time_s"] is None:
                if abs(v[np.flatnonzero(np.isfinite(v))[-1]]) > 0.02 * vmax:
                    why.append("the tip vibration is outside 2 % of its peak half a period before the run's end")
                else:
                    why.append(f"the tip vibration has been inside 2 % of its peak for less than one period of the "
                               f"first mode ({period:.3g} s) where it is defined, to half a period before the run's "
                               "end: too short to tell")
            if why:
                tip["reason"] = "; ".join(why)
            out[f"tip_{j}"] = tip
        return out

    def references(res) -> dict[str, np.ndarray]:
        """θ_ref(t) at the output times (rad), and the move before shaping when it was shaped."""
        out = {"reference": np.array([np.broadcast_to(e(res.t), res.t.shape) for e in exprs])}
        if cs.shaper:
            out["unshaped_reference"] = np.array([np.broadcast_to(parse(x)(res.t), res.t.shape) for x in unshaped])
        return out

    def run_pd(kp, kd, on_signal="raise"):
        law = PDController(texts, kp, kd)
        return simulate(plant, (sim.t_start, t1), law, y0=y0, t_eval=t, rtol=sim.rtol, atol=sim.atol,
                        progress=progress, outputs=plant_map, time_limit=time_limit, on_signal=on_signal)

    def stopped(report):
        """The report of a closed loop that a signal stopped: kept ("return") or raised with its run."""
        report.interrupted = report.result.attrs.get("stop_signal", "SIGINT")
        if cs.type in ("lqr", "lqg") and cs.compare_pd:
            report.info["pd_equal_bandwidth"] = (
                f"not run: the {cs.type}'s closed loop was {report.result.message}" if report.result.interrupted
                else f"not run: the signal ({report.interrupted}) came as the {cs.type}'s closed loop ended"
                + ("" if report.result.success else f" (it failed: {report.result.message})"))
        raise_if_stopped(report.result, on_signal)
        return report

    if cs.type == "mpc":
        if time_limit is not None:
            raise ControlError("time_limit does not apply to an mpc controller (its loop runs one solve a sample)")
        report = _run_mpc(cs, design_model, lm, plant, y0, (sim.t_start, t1), t, plant_map, sim, info, metrics)
        return stopped(report) if "stop_signal" in report.result.attrs else report
    if cs.type == "pd":
        res = run_pd(cs.kp, cs.kd, on_signal="return")
        report = ControlReport(cs, lm, res, metrics(res), info=info, **references(res))
        return stopped(report) if "stop_signal" in res.attrs else report
    observer = None
    if cs.type == "lqg":
        observer = design.observer
        info["observer_poles"] = [complex(p) for p in observer.poles]
        info["measurements"] = list(observer.measurements)
    res = simulate_closed_loop(plant, (sim.t_start, t1), fb, exprs, observer=observer, y0=y0, t_eval=t,
                               outputs=plant_map, rtol=min(sim.rtol, 1e-7), atol=sim.atol, progress=progress,
                               reference_rates=cs.move_time > 0, sample_time=cs.sample_time,
                               quantize=cs.sample_time > 0 and observer is not None, torque_limit=cs.torque_limit,
                               discretization=design.method, time_limit=time_limit, on_signal="return")
    report = ControlReport(cs, lm, res, metrics(res), info=info, saved=design, **references(res))
    if "stop_signal" in res.attrs:  # (stopped, or it came in the run's last stretch)
        return stopped(report)
    if cs.compare_pd:
        where = "before its run"
        try:
            kp, kd = pd_equal_bandwidth(plant, cs.target, bw)
            where = "in its run (a second SIGINT)"
            base = run_pd(kp, kd, on_signal="return")
        except KeyboardInterrupt:  # (outside a run's handling) the design's own run is complete: kept with "return"
            if on_signal == "raise":
                raise
            report.interrupted = "SIGINT"
            report.info["pd_equal_bandwidth"] = f"the PD baseline was interrupted (SIGINT) {where}, not compared"
            return report
        sig = base.attrs.get("stop_signal")
        if sig is not None and base.interrupted:  # the baseline's partial run is not a comparison
            report.interrupted = sig
            report.info["pd_equal_bandwidth"] = f"the PD baseline's run was {base.message}, not compared"
            raise_if_stopped(base, on_signal)
            return report
        report.baseline, report.baseline_metrics = base, metrics(base)
        report.baseline_metrics["kp"], report.baseline_metrics["kd"] = kp.tolist(), kd.tolist()
        if sig is not None:  # complete, the signal in its last stretch: kept, and the signal goes on
            report.interrupted = sig
            raise_if_stopped(base, on_signal)
    return report


def _run_mpc(cs: ControllerSettings, model, lm, plant, y0, t_span, t, outputs, sim, info, metrics) -> ControlReport:
    """The ``mpc`` controller (:mod:`.mpc`): built on ``model`` at the target, run in closed loop on ``plant``."""
    from .closed_loop import state_rows
    from .design import _weights
    from .mpc import PREPARATION_ITERATIONS, RealTimeMPC, run_mpc

    cm = model.to_casadi()
    if len(cm.state_names) != len(lm.state_labels):  # pragma: no cover - the two come from the same model
        raise ControlError("the CasADi model's state differs from the linear model's")
    select = state_rows(plant, lm.state_labels, "the prediction model")
    nj = plant.n_joints
    x_ref = np.concatenate([lm.q0, np.zeros(lm.q0.size)])
    limit = cs.torque_limit if cs.torque_limit is not None else np.full(nj, np.inf)
    mpc = RealTimeMPC(cm, _weights(lm, cs.weights), np.diag(cs.r), x_ref, lm.tau.copy(), limit, cs.tip_limit,
                      cs.dt, cs.horizon)
    if t is None:
        t = np.arange(t_span[0], t_span[1] + 0.5 * cs.dt, cs.dt).clip(max=t_span[1])
    observer = None
    if cs.measurements:
        from .closed_loop import _measurement_rows
        from .mpc import ExtendedKalman, Sensors

        names = list(cs.measurements)
        G, steps = _measurement_rows(plant, outputs, names)
        rows = [lm.output_labels.index(m) for m in names]
        at_target = np.zeros(plant.n_state)
        at_target[:nj] = cs.target
        ekf = ExtendedKalman(lm.C[rows], lm.D[rows], G @ at_target, x_ref, lm.tau.copy(),
                             np.array([cs.noise[m] for m in names]), cs.process_noise, np.asarray(y0)[select])
        observer = Sensors(G, steps if np.any(steps > 0) else None, ekf)
        info["measurements"] = names
    run = run_mpc(plant, mpc, y0, t_span, select, t, outputs=outputs, rtol=min(sim.rtol, 1e-7), atol=sim.atol,
                  observer=observer)
    res = run.result
    m = metrics(res)
    m["peak_tau"] = np.max(np.abs(res.tau), axis=1).tolist() if res.t.size else None
    info["mpc"] = {**run.summary(cs.dt), "dt_s": cs.dt, "horizon": cs.horizon, "blocks": list(mpc.blocks),
                   "tip_limit_m": cs.tip_limit, "torque_limit": None if cs.torque_limit is None else
                   cs.torque_limit.tolist(), "prediction_model": model.describe(),
                   "preparation_iterations": PREPARATION_ITERATIONS, "build_s": mpc.build_seconds,
                   "observer": "extended Kalman filter" if observer is not None else "the plant's state",
                   "latency": "the torque computed at t_k is applied from t_k; solve_ms is the solve's wall time"}
    return ControlReport(cs, lm, res, m, info=info)


def make_design(scenario, model=None) -> Any:
    """The scenario's lqr/lqg design on its model (``model``: that model, already built) at the target, no
    simulation: a :class:`~flexarm.control.design.Design`."""
    from ..analysis import linearize
    from .design import Design, kalman, lqr

    cs: ControllerSettings = scenario.controller
    if cs is None or cs.type not in ("lqr", "lqg"):
        raise ControlError("a design needs a [controller] of type lqr or lqg")
    model = scenario.model() if model is None else model
    lm = linearize(model, cs.target, outputs=scenario.output_map(model))
    fb = lqr(lm, cs.weights, cs.r)
    ob = kalman(lm, cs.measurements, cs.noise, cs.process_noise) if cs.type == "lqg" else None
    return Design(feedback=fb, observer=ob, sample_time=cs.sample_time, arm=scenario.arm.to_dict(),
                  settings=cs.to_dict(), scenario=scenario.name)


def linear_stability_margin(plant, design, target, outputs=None, sample_time: float = 0.0,
                            method: str = "zoh") -> float:
    """Largest real part (1/s) of the closed-loop poles of ``plant`` linearized at ``target`` under ``design``
    (the observer's loop included): negative when the loop is stable.

    With ``sample_time`` T > 0 the loop is the sampled one that runs: the plant's input held between samples
    (zero-order hold), the controller's own dynamics discretized by python-control's ``c2d`` with ``method``, as
    :func:`~flexarm.control.closed_loop.closed_loop_feedback` does; the margin is then ln(max |z|)/T of the
    discrete loop's eigenvalues z, the continuous rate of the slowest-decaying one (quantization and torque limits
    are left out of this linear test).
    """
    import control

    from ..analysis import linearize
    from .design import closed_loop_poles, gain_on

    fb, ob = design.feedback, design.observer
    lp = linearize(plant, target, outputs=outputs, signals=[] if ob is None else list(ob.measurements))
    sampled = sample_time > 0
    if not sampled and ob is None:
        return float(np.max(closed_loop_poles(lp, fb).real))
    if sampled:  # the plant under a zero-order hold: (Φ, Γ)
        held = control.c2d(control.ss(lp.A, lp.B, np.eye(lp.A.shape[0]), 0), sample_time, method="zoh")
        Ph, Gm = np.asarray(held.A), np.asarray(held.B)
    if ob is None:  # u = −K x, sampled and held
        return _rate(np.linalg.eigvals(Ph - Gm @ gain_on(lp, fb)), sample_time)
    Gp = lp.C[[lp.output_labels.index(m) for m in ob.measurements]]
    lm = ob.design
    Ao = lm.A - lm.B @ fb.K - ob.L @ ob.Cm
    if not sampled:
        # plant x' = A x + B u, observer x̂' = Ao x̂ + L G x, u = −K x̂ (deviations from the operating point)
        big = np.block([[lp.A, -lp.B @ fb.K], [ob.L @ Gp, Ao]])
        return float(np.max(np.linalg.eigvals(big).real))
    # the observer's update x̂ ← Ad x̂ + Bd m and output u = Cd x̂ + Dd m at each sample (closed_loop_feedback)
    sysd = control.c2d(control.ss(Ao, ob.L, -fb.K, np.zeros((fb.K.shape[0], ob.L.shape[1]))), sample_time,
                       method=method)
    Ac, Bc, Cc, Dc = (np.asarray(m) for m in (sysd.A, sysd.B, sysd.C, sysd.D))
    big = np.block([[Ph + Gm @ Dc @ Gp, Gm @ Cc], [Bc @ Gp, Ac]])
    return _rate(np.linalg.eigvals(big), sample_time)


def _rate(z: np.ndarray, T: float) -> float:
    """ln(max |z|)/T (1/s) of discrete eigenvalues z: negative when every one is inside the unit circle."""
    r = float(np.max(np.abs(z)))
    return float(np.log(r) / T) if r > 0 else float("-inf")


def _dominant_flexible(lam: np.ndarray, open_loop_hz: list[float]) -> tuple[float, float]:
    """(f Hz, ζ) of the closed-loop pole nearest the first open-loop flexible frequency."""
    osc = lam[lam.imag > 0]
    if not osc.size or not open_loop_hz:
        return (open_loop_hz[0] if open_loop_hz else 1.0, 0.0)
    k = int(np.argmin(np.abs(np.abs(osc) - 2 * np.pi * open_loop_hz[0])))
    return float(abs(osc[k]) / (2 * np.pi)), float(-osc[k].real / abs(osc[k]))
