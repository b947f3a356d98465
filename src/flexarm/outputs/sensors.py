"""Sensors declared in a scenario (``[[sensors]]``): strain gauges, encoders, tip positions, moments.

```toml
[[sensors]]
name = "sg1"          # the column / variable name
type = "strain"       # "strain" | "encoder" | "tip_position" | "tip_deflection" | "moment"
link = 2              # 1-based
x = 0.05              # m from the link's base
y = 0.0015            # m from the neutral axis: strain = -y * w''(x)
```

An encoder names a ``joint`` and may quantize its angle to ``counts_per_rev`` counts per revolution.
A strain gauge may declare the bridge its log was recorded through, ``bridge = {type = "half",
gauge_factor = 2.1, excitation = 5.0, gain = 1000.0, offset = 0.0}`` (type "quarter" | "half" | "full",
excitation and offset in V): its log column is then in volts (:func:`flexarm.measurements.logs.bridge_strain`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Mapping

from ..schema import unknown_key

if TYPE_CHECKING:  # pragma: no cover
    from ..description import Arm

__all__ = ["Sensor", "SensorError", "SENSOR_TYPES", "SENSOR_KEYS", "BRIDGES", "BRIDGE_KEYS", "sensor_from_dict", "sensors_from_list"]


class SensorError(ValueError):
    """A bad ``[[sensors]]`` entry; the message names the entry and the field."""


#: sensor type → (required keys, optional keys, unit of its output, meaning).
SENSOR_TYPES: dict[str, tuple[tuple[str, ...], tuple[str, ...], str, str]] = {
    "strain": (("link", "y"), ("x", "bridge"), "1", "surface strain −y w''(x) of a flexible link"),
    "encoder": (("joint",), ("counts_per_rev",), "rad", "joint angle, quantized to 2π/counts_per_rev if given"),
    "tip_position": (("link",), (), "m", "base-frame position (NAME_x, NAME_y) of a link's tip"),
    "tip_deflection": (("link",), (), "m", "deflection w(L) of a flexible link's tip in its base frame"),
    "moment": (("link",), ("x",), "N m", "bending moment EI w''(x) of a flexible link"),
}
#: every key a ``[[sensors]]`` entry may have.
SENSOR_KEYS = ("name", "type", "link", "joint", "x", "y", "counts_per_rev", "bridge")
#: keys of a strain gauge's ``bridge`` table; gauge_factor and excitation are required.
BRIDGE_KEYS = ("type", "gauge_factor", "excitation", "gain", "offset")
#: strain-gauge bridges a log may be recorded through (docs: flexarm.measurements.logs).
BRIDGES = ("quarter", "half", "full")
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")


@dataclass(frozen=True)
class Sensor:
    """One sensor: its name, type and where it sits (1-based link or joint, x and y in m)."""

    name: str
    type: str
    link: int | None = None
    joint: int | None = None
    x: float = 0.0
    y: float = 0.0
    counts_per_rev: int | None = None
    #: {type, gauge_factor, excitation (V), gain, offset (V)}: a log of this gauge is in volts through it
    bridge: Mapping[str, Any] | None = field(default=None, hash=False)

    @property
    def columns(self) -> tuple[str, ...]:
        """The output names this sensor produces."""
        return (f"{self.name}_x", f"{self.name}_y") if self.type == "tip_position" else (self.name,)

    @property
    def unit(self) -> str:
        return SENSOR_TYPES[self.type][2]

    def values(self, model, q, frames, quantize: bool = True) -> dict[str, Any]:
        """This sensor's outputs over the rows of q (nt, n_q) of ``model`` (a full :class:`Model`), whose
        kernel frames are ``frames`` (:meth:`Model.frames` of q); encoders quantized when ``quantize``."""
        import numpy as np

        if self.type == "strain":
            return {self.name: model.strain(q, self.link, [self.x], self.y)[:, 0]}
        if self.type == "moment":
            ld = model.links[self.link - 1]
            return {self.name: ld.link.EI * model.deflection(q, self.link, [self.x], 2)[:, 0]}
        if self.type == "tip_deflection":
            return {self.name: frames.tips[:, self.link - 1, 1].copy()}
        if self.type == "tip_position":
            return {f"{self.name}_x": frames.origins[:, self.link, 0].copy(),
                    f"{self.name}_y": frames.origins[:, self.link, 1].copy()}
        theta = q[:, self.joint - 1]
        if self.counts_per_rev and quantize:
            step = 2.0 * np.pi / self.counts_per_rev
            theta = np.round(theta / step) * step
        return {self.name: theta.copy()}


def _int(value: Any, field: str, lo: int, hi: int | None, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo or (hi is not None and value > hi):
        allowed = f"an integer {lo}..{hi}" if hi is not None else f"an integer >= {lo}"
        raise SensorError(f"{field} = {value!r} is not allowed; expected {allowed} ({what})")
    return int(value)


def _float(value: Any, field: str, lo: float | None = None, hi: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value != value or abs(value) == float("inf"):
        raise SensorError(f"{field} = {value!r} is not allowed; expected a finite number (m)")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise SensorError(f"{field} = {value!r} is not allowed; expected {lo} <= {field.split('.')[-1]} <= {hi} (m)")
    return float(value)


def _bridge(b: Any, where: str) -> dict[str, Any]:
    """The fields of a ``bridge = {type, gauge_factor, excitation, gain, offset}`` table."""
    if not isinstance(b, Mapping):
        raise SensorError(f"{where} = {b!r} is not allowed; expected a table {{type = \"half\", gauge_factor = 2.1, "
                          "excitation = 5.0, gain = 1000.0, offset = 0.0}")
    unknown = [k for k in b if k not in BRIDGE_KEYS]
    if unknown:
        raise SensorError(f"{where}: {unknown_key(unknown[0], BRIDGE_KEYS)}")
    if b.get("type") not in BRIDGES:
        raise SensorError(f"{where}.type = {b.get('type')!r} is not allowed; expected one of {', '.join(BRIDGES)}")
    out: dict[str, Any] = {"type": b["type"], "gain": 1.0, "offset": 0.0}
    for key in ("gauge_factor", "excitation", "gain"):
        if key not in b:
            if key == "gain":
                continue
            raise SensorError(f"{where}: a bridge needs {key!r}")
        v = b[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0) or v == float("inf"):
            raise SensorError(f"{where}.{key} = {v!r} is not allowed; expected a finite number > 0")
        out[key] = float(v)
    if "offset" in b:
        v = b["offset"]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v or abs(v) == float("inf"):
            raise SensorError(f"{where}.offset = {v!r} is not allowed; expected a finite number (V)")
        out["offset"] = float(v)
    return {"bridge": out}


def sensor_from_dict(d: Mapping[str, Any], arm: "Arm", k: int = 0, reserved: frozenset[str] = frozenset()) -> Sensor:
    """Validate one ``[[sensors]]`` entry (the ``k``-th, 0-based) against ``arm``."""
    where = f"sensors[{k}]"
    if not isinstance(d, Mapping):
        raise SensorError(f"{where} must be a table, got {d!r}")
    unknown = [key for key in d if key not in SENSOR_KEYS]
    if unknown:
        raise SensorError(f"{where}: {unknown_key(unknown[0], SENSOR_KEYS)}")
    name = d.get("name")
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise SensorError(f"{where}.name = {name!r} is not allowed; expected a name of letters, digits and _ "
                          "starting with a letter")
    kind = d.get("type")
    if kind not in SENSOR_TYPES:
        raise SensorError(f"{where}.type = {kind!r} is not allowed; expected one of {', '.join(SENSOR_TYPES)}")
    where = f"sensors[{k}] ({name})"
    required, optional, _, _ = SENSOR_TYPES[kind]
    for key in required:
        if key not in d:
            raise SensorError(f"{where}: {'an' if kind[0] in 'aeiou' else 'a'} {kind} sensor needs {key!r}")
    extra = [key for key in d if key not in ("name", "type") + required + optional]
    if extra:
        raise SensorError(f"{where}: {extra[0]!r} does not apply to {'an' if kind[0] in 'aeiou' else 'a'} {kind} "
                          "sensor; its keys are "
                          f"{', '.join(('name', 'type') + required + optional)}")
    n = arm.n_links
    flex = [i + 1 for i in arm.flexible_indices]
    kw: dict[str, Any] = {}
    if "joint" in d:
        kw["joint"] = _int(d["joint"], f"{where}.joint", 1, n, f"the arm has {n} joints")
    if "counts_per_rev" in d:
        kw["counts_per_rev"] = _int(d["counts_per_rev"], f"{where}.counts_per_rev", 1, None, "encoder counts")
    if "link" in d:
        link = _int(d["link"], f"{where}.link", 1, n, f"the arm has {n} links")
        if kind != "tip_position" and link not in flex:
            raise SensorError(f"{where}.link = {link} is not allowed; a {kind} sensor sits on a flexible link: {flex}")
        kw["link"] = link
        L = arm.links[link - 1].length
        if "x" in d:
            kw["x"] = _float(d["x"], f"{where}.x", 0.0, L)
    if "y" in d:
        kw["y"] = y = _float(d["y"], f"{where}.y")
        if "link" in kw:  # (a strain gauge: its link is required)
            L = arm.links[kw["link"] - 1].length
            if y == 0.0 or abs(y) > 0.1 * L:
                raise SensorError(
                    f"{where}.y = {y!r} is not allowed; expected 0 < |y| <= {0.1 * L:g} (m): the gauge's distance "
                    f"from the neutral axis, half the link's thickness, which an Euler–Bernoulli link keeps small "
                    f"against its length L = {L:g} m (at y = 0 it reads no strain)")
    if "bridge" in d:
        kw.update(_bridge(d["bridge"], f"{where}.bridge"))
    for col in Sensor(name=name, type=kind, **kw).columns:
        if col in reserved:
            raise SensorError(f"{where}.name = {name!r} is not allowed; {col!r} is already an output")
    return Sensor(name=name, type=kind, **kw)


def check_sensor(sensor: Sensor, arm: "Arm", k: int = 0) -> Sensor:
    """``sensor`` (the ``k``-th, 0-based) checked against ``arm`` as a ``[[sensors]]`` entry is: a sensor made in
    Python is refused for what a scenario would refuse (an encoder on a joint the arm lacks, a gauge off its
    link), before any run."""
    if not isinstance(sensor, Sensor):
        raise SensorError(f"sensors[{k}] = {sensor!r} is not allowed; expected a flexarm.outputs.Sensor")
    d: dict[str, Any] = {"name": sensor.name, "type": sensor.type}
    if sensor.type in SENSOR_TYPES:
        required, optional, _, _ = SENSOR_TYPES[sensor.type]
        for key in required + optional:
            value = getattr(sensor, key)
            if value is not None:
                d[key] = value
    return sensor_from_dict(d, arm, k)


def sensors_from_list(entries: Any, arm: "Arm", reserved: frozenset[str] = frozenset()) -> tuple[Sensor, ...]:
    """Validate a ``[[sensors]]`` array; names must be unique and not collide with built-in outputs."""
    if not isinstance(entries, list):
        raise SensorError(f"sensors must be an array of tables ([[sensors]]), got {entries!r}")
    out: list[Sensor] = []
    taken = set(reserved)
    for k, d in enumerate(entries):
        s = sensor_from_dict(d, arm, k, frozenset(taken))
        if s.name in {o.name for o in out}:
            raise SensorError(f"sensors[{k}] ({s.name}).name = {s.name!r} is not allowed; another sensor has this name")
        taken.update(s.columns)
        out.append(s)
    return tuple(out)
