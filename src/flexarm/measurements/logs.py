"""Experiment logs: read, check, convert (strain-gauge bridges) and resample onto the model's output times.

A log is a CSV (or NetCDF) file with a time column ``t`` (s) and one column per sensor, named as the
scenario's ``[[sensors]]`` or as flexarm's own outputs (``theta_1``, ``w_tip_2``). Strain is in strain
(m/m) unless the sensor declares a bridge, in which case its column holds the amplifier's output in
volts and is converted (:func:`bridge_strain`).

Measured joint torques (``tau_1``, ``tau_2``: flexarm's own torque outputs, N m) may drive the model instead
of the scenario's ``[input]`` (:func:`scenario_with_log_input`). :func:`column_warnings` names the columns
that match nothing of the model and the sensors a log lacks; :func:`check_time_step` refuses a time column
that is not in seconds.

Bridge formulas (small strain, ε the gauge strain, GF the gauge factor, V_ex the excitation, G the
amplifier gain, V₀ the offset; the measured voltage is V = G·V_ex·k·ε + V₀):

- quarter bridge (one active gauge): k = GF/4;
- half bridge (two gauges on opposite faces, bending): k = GF/2;
- full bridge (four active gauges, bending): k = GF.

so ε = (V − V₀) / (G·V_ex·k). The exact quarter bridge, V/V_ex = GF ε/(4 + 2 GF ε), differs by GF ε/2
(1e-3 at 1000 µε), below the usual gauge-factor tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["Log", "LogError", "read_log", "bridge_strain", "to_strain", "scenario_with_log_input", "column_warnings",
           "check_time_step", "check_time_span", "BRIDGE_FACTORS", "MIN_SAMPLES", "TIME_STEP_FACTOR",
           "TIME_SPAN_FACTOR"]

#: k / GF of each bridge: V = G·V_ex·(k/GF)·GF·ε + V₀.
BRIDGE_FACTORS = {"quarter": 0.25, "half": 0.5, "full": 1.0}
#: fewest valid samples a log column must have.
MIN_SAMPLES = 10
#: a log whose median time step is this factor (or more) off the model's output step, either way, has its time
#: column in another unit than seconds, and is refused (:func:`check_time_step`).
TIME_STEP_FACTOR = 1000.0
#: a log spanning this many times the run (or more) has its time column in another unit (:func:`check_time_span`).
TIME_SPAN_FACTOR = 200.0
#: units a time column might be in by mistake, in seconds.
_TIME_UNITS = {"ms": 1e-3, "µs": 1e-6, "ns": 1e-9, "min": 60.0, "h": 3600.0}


class LogError(ValueError):
    """A log that cannot be used: the message names the file and what is wrong."""


@dataclass(frozen=True)
class Log:
    """A measured log: times and columns as read, and what reading dropped."""

    path: str
    t: NDArray
    columns: Mapping[str, NDArray]
    dropped: Mapping[str, int] = field(default_factory=dict)  # NaN samples per column

    @property
    def names(self) -> list[str]:
        return list(self.columns)

    def without(self, names: Sequence[str]) -> "Log":
        """The log less the columns ``names`` (e.g. torque columns used as the model's input)."""
        drop = set(names)
        return Log(path=self.path, t=self.t, columns={n: y for n, y in self.columns.items() if n not in drop},
                   dropped={n: k for n, k in self.dropped.items() if n not in drop})

    def resample(self, t: NDArray, names: Sequence[str], offset: float = 0.0, max_gap: float | None = None
                 ) -> tuple[dict[str, NDArray], dict[str, NDArray]]:
        """The columns ``names`` at model times ``t`` (log time = model time + ``offset``), linearly
        interpolated between valid samples; returns (values, masks). A model time outside the log, or in a
        gap longer than ``max_gap`` (default 5 median sample intervals), is masked out; a column that covers
        fewer than 2 model times is refused, saying where the model's times and the log's lie."""
        tl = self.t - offset
        dt = float(np.median(np.diff(self.t))) if self.t.size > 1 else 0.0
        gap = 5 * dt if max_gap is None else max_gap
        # a model time "on" a sample: within a thousandth of the sample interval (epoch-second times, or an
        # offset, round to ~1e-7 s)
        near = max(1e-12, 1e-3 * dt)
        values, masks = {}, {}
        for name in names:
            y = self.columns[name]
            ok = np.isfinite(y)
            if int(ok.sum()) < MIN_SAMPLES:  # (a dead channel: every cell empty)
                raise LogError(f"{self.path}: column {name!r} has {int(ok.sum())} valid samples; at least "
                               f"{MIN_SAMPLES} are needed")
            ts, ys = tl[ok], y[ok]
            v = np.interp(t, ts, ys)
            idx = np.clip(np.searchsorted(ts, t), 1, ts.size - 1)
            span = ts[idx] - ts[idx - 1]
            # a model time on a valid sample keeps it, the first one after a gap included (the gap lies before it)
            on = (np.abs(ts[idx] - t) <= near) | (np.abs(ts[idx - 1] - t) <= near)
            mask = (t >= ts[0] - 1e-12) & (t <= ts[-1] + 1e-12) & ((span <= gap + 1e-12) | on)
            if int(mask.sum()) < 2:
                t0, t1 = float(t[0]), float(t[-1])
                raise LogError(f"{self.path}: column {name!r} covers fewer than 2 model times (with the offset "
                               f"{offset:g} s the model's {t0:g} … {t1:g} s are the log's {t0 + offset:g} … "
                               f"{t1 + offset:g} s; the log holds {float(self.t[0]):g} … {float(self.t[-1]):g} s)")
            values[name], masks[name] = v, mask
        return values, masks


def _read_table(path: Path) -> tuple[list[str], NDArray]:
    if path.suffix.lower() in (".nc", ".netcdf"):
        import xarray as xr

        try:
            ds = xr.open_dataset(path, engine="scipy")
        except (OSError, ValueError, TypeError) as exc:  # (scipy's reader: "not a valid NetCDF 3 file", an empty file)
            raise LogError(f"{path}: not a NetCDF log that can be read ({' '.join(str(exc).split()) or type(exc).__name__}"
                           "); a log is a NetCDF 3 file with a coordinate 't', or a CSV") from None
        with ds:
            if "t" not in ds.coords and "t" not in ds:
                raise LogError(f"{path}: no time coordinate 't'")
            t = np.asarray(ds["t"].values, dtype=float)
            names = ["t"] + [str(v) for v in ds.data_vars if ds[v].dims == ("t",)]
            cols = [t] + [np.asarray(ds[v].values, dtype=float) for v in names[1:]]
        return names, np.column_stack(cols), None
    import csv

    try:  # (utf-8-sig: the byte-order mark a spreadsheet may write is not part of the first name)
        with open(path, newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            rows = [(reader.line_num, r) for r in reader]
    except (OSError, UnicodeDecodeError) as exc:
        raise LogError(f"{path}: {getattr(exc, 'strerror', None) or exc}") from None
    rows = [(k, r) for k, r in rows if r and not r[0].lstrip().startswith("#")]
    if not rows:
        raise LogError(f"{path}: the file is empty")
    names = [h.strip() for h in rows[0][1]]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise LogError(f"{path}: the column {twice[0]!r} appears {names.count(twice[0])} times in the header")
    data = np.full((len(rows) - 1, len(names)), np.nan)
    for i, (line, r) in enumerate(rows[1:]):
        if len(r) != len(names):  # (a cut or merged line: refused, as a torque table's; an empty cell is a NaN)
            raise LogError(f"{path}: line {line} has {len(r)} fields; the header has {len(names)}")
        for j, cell in enumerate(r[: len(names)]):
            try:
                data[i, j] = float(cell) if cell.strip() else np.nan
            except ValueError:
                raise LogError(f"{path}: line {line}, column {names[j]!r}: {cell!r} is not a number") from None
    return names, data, [k for k, _ in rows[1:]]


def read_log(path: str | Path, required: Sequence[str] = ()) -> Log:
    """Read and check a log: a ``t`` column, strictly increasing finite times, at least
    :data:`MIN_SAMPLES` valid samples in every ``required`` column (NaN samples are dropped and counted)."""
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such file")
    names, data, lines = _read_table(path)

    def where(k: int) -> str:  # sample k (0-based) as the user finds it: a CSV's line, a NetCDF's index
        return f"line {lines[k]}" if lines is not None else f"sample {k}"

    if "t" not in names:
        raise LogError(f"{path}: no time column 't' (columns: {', '.join(names)})")
    t = data[:, names.index("t")]
    if not np.all(np.isfinite(t)):
        k = int(np.flatnonzero(~np.isfinite(t))[0])
        raise LogError(f"{path}: column 't' has {int(np.count_nonzero(~np.isfinite(t)))} missing or non-finite times, "
                       f"the first at {where(k)}")
    if t.size < MIN_SAMPLES:
        raise LogError(f"{path}: {t.size} samples; a log needs at least {MIN_SAMPLES}")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        k = int(bad[0])
        raise LogError(f"{path}: the time column is not increasing at {where(k + 1)} (t = {t[k + 1]:g} after "
                       f"{t[k]:g} s)")
    missing = [c for c in required if c not in names]
    if missing:
        raise LogError(f"{path}: no column {missing[0]!r} (columns: {', '.join(names)})")
    for j, n in enumerate(names):  # an infinite reading is not a missing sample (CSV and NetCDF alike)
        inf = np.flatnonzero(np.isinf(data[:, j]))
        if n != "t" and inf.size:
            raise LogError(f"{path}: {where(int(inf[0]))}, column {n!r}: {data[inf[0], j]:g} is not a finite number "
                           "(an empty cell or nan marks a missing sample)")
    cols = {n: data[:, j] for j, n in enumerate(names) if n != "t"}
    dropped = {}
    for n, y in cols.items():
        nan = int(np.count_nonzero(~np.isfinite(y)))
        dropped[n] = nan
        if n in required and y.size - nan < MIN_SAMPLES:
            raise LogError(f"{path}: column {n!r} has {y.size - nan} valid samples; at least {MIN_SAMPLES} are needed")
    return Log(path=str(path), t=t, columns=cols, dropped=dropped)


def bridge_strain(volts: NDArray, bridge: str, gauge_factor: float, excitation: float, gain: float = 1.0,
                  offset: float = 0.0) -> NDArray:
    """Strain from a bridge amplifier's output voltage: ε = (V − V₀)/(G·V_ex·k), k = GF/4, GF/2, GF (module notes)."""
    if bridge not in BRIDGE_FACTORS:
        raise LogError(f"bridge = {bridge!r} is not allowed; expected one of {', '.join(BRIDGE_FACTORS)}")
    return (np.asarray(volts, dtype=float) - offset) / (gain * excitation * BRIDGE_FACTORS[bridge] * gauge_factor)


def to_strain(log: Log, sensors) -> Log:
    """The log with every strain gauge that declares a ``bridge`` converted from volts to strain."""
    cols = dict(log.columns)
    for s in sensors:
        if s.type == "strain" and s.bridge and s.name in cols:
            b = s.bridge
            cols[s.name] = bridge_strain(cols[s.name], b["type"], b["gauge_factor"], b["excitation"], b["gain"],
                                         b["offset"])
    return Log(path=log.path, t=log.t, columns=cols, dropped=log.dropped)


def scenario_with_log_input(scenario, log: Log, columns: str | Sequence[str], offset: float = 0.0,
                            option: str = "--input-from-log"):
    """A new scenario whose input is the log's torque ``columns`` (one per joint, in joint order, N m) as a
    tabulated torque: linearly interpolated, held at the end values outside the log, as ``[input] table``.
    Log time = model time + ``offset``; a row where a torque is missing is left out. The scenario itself is
    unchanged; messages name ``option``."""
    import dataclasses

    from ..inputs.torques import TabulatedTorque

    text = columns if isinstance(columns, str) else ",".join(columns)
    names = [c.strip() for c in text.split(",")] if isinstance(columns, str) else [str(c).strip() for c in columns]
    n = scenario.arm.n_links
    example = ",".join(f"tau_{i}" for i in range(1, n + 1))
    if not names or any(not c for c in names):
        raise LogError(f"{option} {text!r} is not allowed; expected {n} comma-separated log columns, one torque per "
                       f"joint in joint order (e.g. {example})")
    if scenario.is_inverse:
        raise LogError(f"{option}: the scenario prescribes the joint motion ([input.prescribed], inverse dynamics); "
                       "measured torques can replace a torque [input] only")
    for c in names:
        if c == "t":
            raise LogError(f"{option} {text!r}: 't' is the log's time column; name the torque columns, one per joint "
                           f"in joint order (e.g. {example})")
        if c not in log.columns:
            raise LogError(f"{option} {text!r}: the log {log.path} has no column {c!r} (columns: "
                           f"{', '.join(log.names)})")
    if len(set(names)) != len(names):
        raise LogError(f"{option} {text!r}: a column is named twice")
    if len(names) != n:
        raise LogError(f"{option} {text!r}: {len(names)} column{'s' if len(names) != 1 else ''} given, but the arm "
                       f"has {n} joints; name one torque column per joint, in joint order (e.g. {example})")
    values = np.column_stack([log.columns[c] for c in names])
    ok = np.all(np.isfinite(values), axis=1)
    if int(ok.sum()) < MIN_SAMPLES:
        raise LogError(f"{option} {text!r}: the log {log.path} has {int(ok.sum())} rows with every torque; at least "
                       f"{MIN_SAMPLES} are needed")
    law = TabulatedTorque(log.t[ok] - offset, values[ok], field=option)
    law.t.flags.writeable = False  # the scenario is immutable, and so is its table
    law.values.flags.writeable = False
    return dataclasses.replace(scenario, input={"table": law})  # parsed once, into scenario.law


def column_warnings(log: Log, expected: Sequence[str], available: Sequence[str],
                    used_as_input: Sequence[str] = ()) -> list[str]:
    """One line for each log column that matches no name of ``available`` (the model's outputs, its sensors
    among them), with the closest name when one is close, and for each ``expected`` sensor the log lacks.
    Columns in ``used_as_input`` (the model's input) are neither."""
    from ..schema import close_name

    avail = list(dict.fromkeys(available))
    known = set(avail)
    skip = set(used_as_input)
    out = []
    for name in log.names:
        if name in known or name in skip:
            continue
        close = close_name(name, avail)
        out.append(f"log column {name!r} matches no sensor or output of the model"
                   + (f"; did you mean {close!r}?" if close else ""))
    for name in dict.fromkeys(expected):
        if name not in log.columns and name not in skip:
            out.append(f"sensor {name!r} of the scenario has no column in the log {log.path}")
    return out


def check_time_span(log: Log, t_start: float, t_end: float, offset: float = 0.0) -> None:
    """Refuse, before any run, a log that does not overlap the run (log time = model time + ``offset``), and one
    that spans :data:`TIME_SPAN_FACTOR` times the run or more: its time column is in ms (a log at a few kHz in ms has
    a step within :func:`check_time_step`'s factor of the model's)."""
    if not np.isfinite(offset):
        raise LogError(f"--offset {offset} is not allowed; expected a finite time (s)")
    a, b = float(log.t[0]) - offset, float(log.t[-1]) - offset
    if b <= t_start or a >= t_end:
        raise LogError(f"{log.path}: the log holds {float(log.t[0]):g} … {float(log.t[-1]):g} s, which with the offset "
                       f"{offset:g} s is the model's {a:g} … {b:g} s: outside the run's {t_start:g} … {t_end:g} s")
    if (b - a) >= TIME_SPAN_FACTOR * (t_end - t_start):
        raise LogError(f"{log.path}: the log spans {b - a:g} (s), {(b - a) / (t_end - t_start):.0f} times the run's "
                       f"{t_end - t_start:g} s: is its time column in ms? flexarm's logs are in seconds (a longer "
                       "recording: cut it to the run, or run as long)")


def check_time_step(log: Log, dt_model: float | None) -> None:
    """Refuse a log whose median time step is :data:`TIME_STEP_FACTOR` or more off the model's output step
    ``dt_model`` (s), either way: its time column is in another unit (ms, …). Nothing to check without an
    output step (``dt_model`` None: the integrator's own steps)."""
    if dt_model is None or not dt_model > 0 or log.t.size < 2:
        return
    dt = float(np.median(np.diff(log.t)))
    ratio = dt / float(dt_model)
    limit = TIME_STEP_FACTOR * (1.0 - 1e-9)  # a factor of 1000 exactly, to the rounding of the times, is refused
    if 1.0 / limit < ratio < limit:
        return
    unit = min(_TIME_UNITS, key=lambda u: abs(np.log10(_TIME_UNITS[u] * ratio)))
    also = "" if ratio > 1 else " (or the model's output step too coarse for it)"
    raise LogError(f"{log.path}: the log's time step is {dt:g} (s) against the model's output step {dt_model:g} s: "
                   f"is its time column in {unit}{also}? flexarm's logs are in seconds")
