"""Scenario files: an arm, its inputs, initial state, simulation and reduction settings.

```toml
[arm]            # the arm description (flexarm.description), incl. geometric_stiffening, tip_slope_coupling
[input]          torque = [0.412, "0.412*step(5 - t)"]   # or table = "file.csv", [input.pd], [input.prescribed]
[initial]        theta = [0, 0]  omega = [0, 0]  deflection = {2 = "0.001*(x/0.3)^2"}  modal = {2 = [1e-4]}
[simulation]     t_end = 20.0  t_start = 0.0  dt_output = 0.01  method = "auto"  rtol = 1e-8  atol = 1e-10
[reduction]      method = "full"   # "tgm" | "aim" (keep, of, variant)
[[sensors]]      name = "sg1"  type = "strain"  link = 2  x = 0.05  y = 0.0015   # outputs under their names
[controller]     type = "lqr"  target = [0.3, 0.3]  weights = {w_tip_2 = 1e6}   # flexarm control (docs/control.md)
[plan]           target = [0.5, 0.3]  torque_limit = [1.0, 0.5]  objective = "time"   # flexarm plan (docs/control.md)
[[gauges]]       link = 2  x = 0.0  y_c = 0.0075   # strain gauges: position (m), distance from the neutral axis (m);
                                                  # without y_c (default 1 m) the "strain" is the curvature −w''(x)
```

Every key with its type, unit, default and range: docs/scenario.md.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .description import Arm, load_toml
from .outputs import OutputMap, Sensor, SensorError, builtin_names, sensors_from_list
from .inputs.expr import ExpressionError, parse
from .inputs.torques import InputError, PDController, PrescribedMotion, input_from_dict
from .schema import AIM_VARIANTS, METHODS, REDUCTION_METHODS, did_you_mean, section, unknown_key

#: the methods each [reduction] key applies to, from the registry
REDUCTION_KEY_METHODS = {k.name: k.applies_to for k in section("reduction").keys if k.applies_to}

__all__ = ["Scenario", "ScenarioError", "SimulationSettings", "Gauge", "ReductionSettings"]

#: the top level's tables and its keys that are values (name, description), from the registry
_TOP_TABLES = tuple(k.name for k in section("").keys if k.type in ("table", "array of tables"))
_TOP_KEYS = tuple(k.name for k in section("").keys if k.name not in _TOP_TABLES)
_TOP = _TOP_TABLES + _TOP_KEYS
_SIM_KEYS = ("t_start", "t_end", "dt_output", "method", "rtol", "atol", "max_step")
_INITIAL_KEYS = ("theta", "omega", "deflection", "modal")
_REDUCTION_KEYS = ("method", "keep", "of", "variant", "tau")


class ScenarioError(ValueError):
    """A bad scenario file or value; the message names the file, the field and what is allowed."""


def _num(value: Any, name: str, *, positive: bool = False, lo: float | None = None, hi: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise ScenarioError(f"{name} = {value!r} is not allowed; expected a finite number")
    v = float(value)
    if positive and v <= 0:
        raise ScenarioError(f"{name} = {value!r} is not allowed; expected a number > 0")
    if lo is not None and v < lo or hi is not None and v > hi:
        raise ScenarioError(f"{name} = {value!r} is not allowed; expected {lo} <= value <= {hi}")
    return v


#: where a message of the validators names its table and key: "[simulation]: unknown key 'x'", "simulation.rtol = …",
#: "input.torque[0] …", "sensors[1] (name).x = …", "[controller].kp …", "unknown table 'x'"
_WHERE = (
    re.compile(r"^\[(?P<table>\w+)\]: unknown key '(?P<key>[^']+)'"),
    re.compile(r"^(?P<table>sensors|gauges)\[(?P<index>\d+)\](?: \([^)]*\))?(?:\.(?P<key>\w+))?"),
    re.compile(r"^\[?(?P<table>\w+)\]?\.(?P<key>\w+)"),
    re.compile(r"^\[(?P<table>\w+)\]"),
)


def _message_line(text: str, message: str) -> int | None:
    """The line of a scenario file that a validator's ``message`` is about (its key, else its table), if found."""
    from .description import toml_line

    m = re.match(r"^unknown table '([^']+)'", message)
    if m:
        return next((j for j, s in enumerate(text.splitlines(), 1)
                     if re.match(r"^\s*\[\[?\s*" + re.escape(m.group(1)) + r"\s*[\].]", s)), None)
    for pattern in _WHERE:
        m = pattern.match(message)
        if m:
            d = m.groupdict()
            return toml_line(text, d["table"], d.get("key"), int(d.get("index") or 0))
    return None


def _table(value: Any, name: str, allowed: tuple[str, ...]) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ScenarioError(f"[{name}] must be a table, got {value!r}")
    unknown = [k for k in value if k not in allowed]
    if unknown:
        raise ScenarioError(f"[{name}]: {unknown_key(unknown[0], allowed)}")
    return value


@dataclass(frozen=True)
class SimulationSettings:
    """Time span, output step, integrator and tolerances."""

    t_end: float = 1.0
    t_start: float = 0.0
    dt_output: float | None = 0.01
    method: str = "auto"
    rtol: float = 1e-8
    atol: float = 1e-10
    max_step: float = float("inf")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "SimulationSettings":
        d = _table(d, "simulation", _SIM_KEYS)
        kw: dict[str, Any] = {}
        for k in ("t_end", "t_start", "rtol", "atol", "max_step", "dt_output"):
            if k == "max_step" and d.get(k) == float("inf"):
                kw[k] = float("inf")  # no bound on the step (the default)
            elif k in d:
                kw[k] = _num(d[k], f"simulation.{k}", positive=k not in ("t_start", "t_end"))
        for k in ("rtol", "atol"):
            if k in kw and kw[k] >= 1:
                raise ScenarioError(f"simulation.{k} = {kw[k]!r} is not allowed; expected 0 < {k} < 1")
        if "method" in d:
            if d["method"] not in METHODS:
                raise ScenarioError(
                    f"simulation.method = {d['method']!r} is not allowed; expected one of {', '.join(METHODS)}"
                )
            kw["method"] = d["method"]
        s = cls(**kw)
        if s.t_end <= s.t_start:
            raise ScenarioError(f"simulation.t_end = {s.t_end!r} is not allowed; expected > t_start = {s.t_start!r}")
        s.check_output()
        return s

    def check_output(self) -> None:
        """Between 2 and 10⁷ output times."""
        if self.dt_output is None:
            return
        n = (self.t_end - self.t_start) / self.dt_output
        if not 1 <= n <= 1e7:
            raise ScenarioError(
                f"simulation.dt_output = {self.dt_output!r} is not allowed for a span of "
                f"{self.t_end - self.t_start:g} s; expected between 1 and 10^7 output steps"
            )

    def t_eval(self) -> np.ndarray | None:
        """Output times t_start, t_start + dt, …, t_end (t_end included also where dt does not divide the span)."""
        if self.dt_output is None:
            return None
        n = int(round((self.t_end - self.t_start) / self.dt_output))
        t = self.t_start + self.dt_output * np.arange(n + 1)
        t = t[t <= self.t_end + 1e-12 * max(1.0, abs(self.t_end))].clip(max=self.t_end)
        if t[-1] < self.t_end - 1e-9 * self.dt_output:  # (the span's end: where a run's final values are read)
            t = np.append(t, self.t_end)
        return t


@dataclass(frozen=True)
class Gauge:
    """A strain gauge on flexible link ``link`` (1-based) at x (m), y_c (m) from the neutral axis."""

    link: int
    x: float
    y_c: float

    @property
    def name(self) -> str:
        return f"strain_{self.link}_{self.x:g}"


@dataclass(frozen=True)
class ReductionSettings:
    """Which model to simulate: the full model, a Galerkin truncation or an inertial manifold."""

    method: str = "full"
    keep: tuple[int, ...] | int | None = None
    of: tuple[int, ...] | int | None = None
    variant: str = "steady"
    tau: float | None = None

    def kept(self, arm: Arm) -> list[int] | None:
        """The modes the reduced model keeps on each flexible link (its modal states), or None: the arm's."""
        if self.method == "full" or self.keep is None:
            return None
        n = len(arm.flexible_indices)
        keep = [self.keep] * n if isinstance(self.keep, int) else list(self.keep)
        return keep if len(keep) == n else None  # (a wrong count is refused where the model is built)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "ReductionSettings":
        d = _table(d, "reduction", _REDUCTION_KEYS)
        method = d.get("method", "full")
        if method not in REDUCTION_METHODS:
            raise ScenarioError(f"reduction.method = {method!r} is not allowed; expected "
                                + " or ".join(repr(m) for m in REDUCTION_METHODS))
        variant = d.get("variant", "steady")
        if variant not in AIM_VARIANTS:
            raise ScenarioError(f"reduction.variant = {variant!r} is not allowed; expected "
                                + " or ".join(repr(v) for v in AIM_VARIANTS))

        def counts(name: str) -> tuple[int, ...] | int | None:
            v = d.get(name)
            if v is None:
                return None
            vals = v if isinstance(v, list) else [v]
            for x in vals:
                if isinstance(x, bool) or not isinstance(x, int) or not 1 <= x <= 40:
                    raise ScenarioError(f"reduction.{name} = {v!r} is not allowed; expected integers 1..40")
            return tuple(vals) if isinstance(v, list) else int(v)

        # keys that do not apply to the method (the registry's applies_to) are refused rather than ignored
        for key, methods in REDUCTION_KEY_METHODS.items():
            if key in d and method not in methods:
                raise ScenarioError(f"reduction.{key} does not apply to method = {method!r}; it is a key of "
                                    + " and ".join(repr(m) for m in methods))
        if "tau" in d and variant != "euler":
            raise ScenarioError(f"reduction.tau does not apply to variant = {variant!r}; it is the time constant of "
                                "variant = 'euler'")
        tau = _num(d["tau"], "reduction.tau", positive=True) if "tau" in d else None
        keep, of = counts("keep"), counts("of")
        if method == "aim" and keep is not None and of is not None:
            n = max(len(v) if isinstance(v, tuple) else 1 for v in (keep, of))  # (per flexible link, or one for all)
            ks, ns = ((v if isinstance(v, tuple) else (v,) * n) for v in (keep, of))
            if all(k >= m for k, m in zip(ks, ns)):
                raise ScenarioError(f"reduction.keep = {d['keep']!r} is not allowed with of = {d['of']!r}: an AIM "
                                    "slaves of − keep modes of a link, so keep must be less than of on at least one "
                                    "link (keep = of everywhere is method = 'tgm')")
        return cls(method=method, keep=keep, of=of, variant=variant, tau=tau)


@dataclass(frozen=True)
class Scenario:
    """An arm with inputs, initial state, settings; ``run()`` simulates it."""

    arm: Arm
    input: Mapping[str, Any] = field(default_factory=dict)
    initial: Mapping[str, Any] = field(default_factory=dict)
    simulation: SimulationSettings = field(default_factory=SimulationSettings)
    reduction: ReductionSettings = field(default_factory=ReductionSettings)
    gauges: tuple[Gauge, ...] = ()
    sensors: tuple[Sensor, ...] = ()
    controller: Any = field(default=None, compare=False)  # [controller] as ControllerSettings (flexarm control)
    plan: Any = field(default=None, compare=False)  # [plan] as PlanSettings (flexarm plan)
    name: str = "scenario"
    base_dir: Path = field(default_factory=Path.cwd)
    law: Any = field(init=False, compare=False, repr=False)  # [input] as an object, parsed once

    def __post_init__(self) -> None:
        object.__setattr__(self, "law", input_from_dict(self.input, self.arm.n_links, base_dir=self.base_dir))

    @classmethod
    def from_toml(cls, path: str | Path) -> "Scenario":
        """Load and validate a scenario file (errors name the file and the field)."""
        path = Path(path)
        data = load_toml(path)  # DescriptionError with path:line for syntax errors
        try:
            return cls.from_dict(data, base_dir=path.parent, name=path.stem, arm=Arm.from_toml(path))
        except (ScenarioError, InputError, ExpressionError, SensorError) as exc:
            line = _message_line(path.read_text(), str(exc))
            raise ScenarioError(f"{path}{f':{line}' if line else ''}: {exc}") from None

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, base_dir: Path | None = None, name: str = "scenario",
                  arm: Arm | None = None) -> "Scenario":
        """Build from the parsed TOML content."""
        unknown = [k for k in data if k not in _TOP]
        if unknown:
            raise ScenarioError(f"unknown table {unknown[0]!r}{did_you_mean(unknown[0], _TOP)}; allowed tables: "
                                f"{', '.join(_TOP_TABLES)}; and the keys {', '.join(_TOP_KEYS)}")
        if arm is None:
            if "arm" not in data:
                raise ScenarioError("missing [arm] table")
            arm = Arm.from_dict(data["arm"])
        base_dir = base_dir or Path.cwd()
        inp = data.get("input", {})
        initial = _table(data.get("initial", {}), "initial", _INITIAL_KEYS)
        gauges = []
        for k, g in enumerate(data.get("gauges", [])):
            g = _table(g, f"gauges[{k}]", ("link", "x", "y_c"))
            link = g.get("link")
            if isinstance(link, bool) or not isinstance(link, int) or link not in [i + 1 for i in arm.flexible_indices]:
                raise ScenarioError(
                    f"gauges[{k}].link = {link!r} is not allowed; flexible links are "
                    f"{[i + 1 for i in arm.flexible_indices]}"
                )
            L = arm.links[link - 1].length
            gauges.append(Gauge(int(link), _num(g.get("x", 0.0), f"gauges[{k}].x", lo=0.0, hi=L),
                                _num(g.get("y_c", 1.0), f"gauges[{k}].y_c")))
        reserved = frozenset(builtin_names(arm, setpoint=True)) | {"t"} | {g.name for g in gauges}
        names = [g.name for g in gauges]
        for k, g in enumerate(gauges):
            if names.index(g.name) != k:
                raise ScenarioError(f"gauges[{k}]: a second gauge at link {g.link}, x = {g.x:g} m ({g.name})")
        try:
            sensors = sensors_from_list(data.get("sensors", []), arm, reserved)
        except SensorError as exc:
            raise ScenarioError(str(exc)) from None
        # [[gauges]] (deprecated) are strain sensors under their historical names, read once here
        sensors = tuple(Sensor(name=g.name, type="strain", link=g.link, x=g.x, y=g.y_c) for g in gauges) + tuple(sensors)
        sim = SimulationSettings.from_dict(data.get("simulation", {}))
        red = ReductionSettings.from_dict(data.get("reduction", {}))
        controller = None
        if "controller" in data:
            from .control.design import ControlError
            from .control.experiment import ControllerSettings, check_signals

            try:
                controller = ControllerSettings.from_dict(data["controller"], arm)
                check_signals(controller, arm, sensors, kept=red.kept(arm))
            except ControlError as exc:
                raise ScenarioError(str(exc)) from None
            if controller.t_end is not None and controller.t_end > sim.t_end:  # (its outputs are [simulation]'s)
                raise ScenarioError(f"controller.t_end = {controller.t_end!r} is not allowed; expected at most "
                                    f"[simulation] t_end = {sim.t_end:g} s, where the run's output times end")
            if controller.t_end is not None and controller.t_end <= sim.t_start:
                raise ScenarioError(f"controller.t_end = {controller.t_end!r} is not allowed; expected after "
                                    f"[simulation] t_start = {sim.t_start:g} s, where the closed loop starts")
            length = (controller.t_end if controller.t_end is not None else sim.t_end) - sim.t_start
            for key in ("sample_time",) + (("dt",) if controller.type == "mpc" else ()):  # a period, the MPC's step
                v = getattr(controller, key, None)
                if v and v > length:
                    raise ScenarioError(f"controller.{key} = {v!r} is not allowed; expected at most the closed "
                                        f"loop's length, {length:g} s")
        plan = None
        if "plan" in data:
            from .control.design import ControlError
            from .control.plan import PlanSettings

            try:
                plan = PlanSettings.from_dict(data["plan"], arm)
            except ControlError as exc:
                raise ScenarioError(str(exc)) from None
        sc = cls(  # parses [input] into its law
            arm=arm, input=dict(inp), initial=dict(initial), simulation=sim, reduction=red,
            gauges=tuple(gauges), sensors=sensors, controller=controller, plan=plan, name=str(data.get("name", name)),
            base_dir=base_dir,
        )
        if isinstance(sc.law, PrescribedMotion):
            from .simulation.inverse import INVERSE_METHODS

            if sim.method not in INVERSE_METHODS:
                raise ScenarioError(f"simulation.method = {sim.method!r} is not allowed with [input.prescribed] "
                                    f"(inverse dynamics); expected one of {', '.join(INVERSE_METHODS)}")
        if red.method == "aim" and red.variant != "postprocessed" and sim.method in ("Rodas4", "ROS34PW2"):
            raise ScenarioError(f"simulation.method = {sim.method!r} is not allowed with [reduction] method = 'aim': "
                                "its Jacobian is available for full and TGM models (use 'auto')")
        sc._initial_parts()  # validate the initial state
        if red.method != "full":
            from .reduction.reductors import ReductionError

            try:
                sc.model()  # the counts against the arm's modes, now rather than when the run starts
            except ReductionError as exc:
                raise ScenarioError(f"[reduction]: {exc}") from None
        return sc

    # ------------------------------------------------------------------ running
    def torque_law(self):
        """The torque law or prescribed motion of ``[input]`` (parsed when the scenario was made)."""
        return self.law

    @property
    def is_inverse(self) -> bool:
        """True when ``[input.prescribed]`` asks for inverse dynamics."""
        return "prescribed" in self.input

    def _initial_parts(self) -> dict[str, Any]:
        ini = self.initial
        flex = [i + 1 for i in self.arm.flexible_indices]
        out: dict[str, Any] = {"theta": ini.get("theta"), "omega": ini.get("omega")}
        for key in ("theta", "omega"):
            v = out[key]
            if v is not None:
                if not isinstance(v, list) or len(v) != self.arm.n_links:
                    raise ScenarioError(f"initial.{key} = {v!r} is not allowed; expected {self.arm.n_links} "
                                        f"number{'s' if self.arm.n_links != 1 else ''}, one per joint")
                out[key] = [_num(x, f"initial.{key}") for x in v]

        def per_link(key: str) -> dict[int, Any]:
            v = ini.get(key, {})
            if not isinstance(v, Mapping):
                if len(flex) == 1:
                    v = {str(flex[0]): v}
                else:
                    raise ScenarioError(f"initial.{key} must be a table {{link = value}} for links {flex}")
            res = {}
            for k, val in v.items():
                try:
                    link = int(k)
                except ValueError:
                    raise ScenarioError(f"initial.{key}: key {k!r} is not a link number; flexible links are {flex}") from None
                if link not in flex:
                    raise ScenarioError(f"initial.{key}.{k}: link {k} is not flexible; flexible links are {flex}")
                res[link] = val
            return res

        modal = per_link("modal")
        for link, vals in modal.items():
            if not isinstance(vals, list):
                vals = [vals]
            modal[link] = [_num(x, f"initial.modal.{link}") for x in vals]
            n = self.arm.links[link - 1].modes
            if len(vals) > n:
                raise ScenarioError(f"initial.modal.{link} = {vals!r} is not allowed; expected at most {n} numbers "
                                    f"(link {link} has {n} modes)")
        deflection = {}
        for link, val in per_link("deflection").items():
            if isinstance(val, str):
                if re.search(r"\bt\b", val):
                    raise ScenarioError(f"initial.deflection.{link} = {val!r}: the variable of a deflection is x (m), not t")
                text = re.sub(r"\bx\b", "t", val)
                try:
                    expr = parse(text)
                except ExpressionError as exc:  # (its text and names as written: x, not the parser's t)
                    why = (str(exc).replace(f"expression {text!r}", f"expression {val!r}", 1)
                           .replace("allowed names: t,", "allowed names: x,").replace("(t)", "(x)")
                           .replace("name 't'", "name 'x'"))  # (a t of the user's own is refused above)
                    raise ScenarioError(f"initial.deflection.{link}: {why} (the variable is x, in m)") from None
                deflection[link] = lambda x, e=expr: np.broadcast_to(np.asarray(e(x), dtype=float), np.shape(x))
            else:
                deflection[link] = _num(val, f"initial.deflection.{link}")
        out["modal"], out["deflection"] = modal, deflection
        return out

    def model(self):
        """The model to simulate: full, or reduced per ``[reduction]``."""
        from .equations.model import Model

        full = Model(self.arm)
        red = self.reduction
        if red.method == "full":
            return full
        from . import reduction

        return reduction.reduce(full, red)

    def initial_state(self, model) -> np.ndarray:
        """y0 for ``model`` from ``[initial]`` (projected on the modes of its full model)."""
        from .simulation.simulate import initial_state

        parts = self._initial_parts()
        full = model.full
        y_full = initial_state(full, theta=parts["theta"], omega=parts["omega"], modal=parts["modal"],
                               deflection=parts["deflection"])
        return model.restrict(y_full) if model is not full else y_full

    def output_map(self, model, energies: bool = True) -> OutputMap:
        """The outputs of runs of ``model``: built-in signals, the sensors (the [[gauges]] among them), the PD
        setpoint."""
        law = self.torque_law()
        setpoint = law.setpoint if isinstance(law, PDController) else None
        return OutputMap(model.full, self.sensors, setpoint=setpoint, energies=energies)

    def run(self, progress=False, energies: bool = True, on_signal: str = "raise", model=None,
            time_limit: float | None = None):
        """Simulate (forward or inverse dynamics) and return the :class:`SimulationResult`.

        ``progress``: as :func:`~flexarm.simulation.simulate.simulate` (False, True, "bar", "lines");
        ``energies=False`` leaves the energy outputs out; ``on_signal``, ``time_limit``: as for ``simulate``;
        ``model``: this scenario's :meth:`model`, when the caller has built it already.
        """
        from .simulation.inverse import inverse_dynamics
        from .simulation.simulate import simulate

        model = self.model() if model is None else model
        y0 = self.initial_state(model)
        s = self.simulation
        law = self.torque_law()
        kw = dict(method=s.method, rtol=s.rtol, atol=s.atol, t_eval=s.t_eval(), max_step=s.max_step,
                  progress=progress, outputs=self.output_map(model, energies), on_signal=on_signal,
                  time_limit=time_limit)
        if isinstance(law, PrescribedMotion):
            res = inverse_dynamics(model, (s.t_start, s.t_end), law, y0=y0, **kw)
        else:
            res = simulate(model, (s.t_start, s.t_end), law, y0=y0, **kw)
        res.attrs["scenario"] = self.name
        return res
