"""Joint torque laws and prescribed joint motion.

Torques are in N m, angles in rad, time in s.  A torque law is any object
with an ``n`` attribute (number of joints) and a method
``torque(t, theta, omega) -> ndarray`` of shape ``(n,)``; the simulator
calls it with the joint angles and rates.  :class:`PrescribedMotion` gives
joint trajectories (angle, rate, acceleration) for inverse dynamics.

:func:`input_from_dict` builds one of these from a scenario file's
``[input]`` table and validates it up front, raising :class:`InputError`
with one-line messages that name the offending field.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from ..schema import unknown_key
from .expr import Expression, ExpressionError, as_function

__all__ = [
    "ExpressionTorque",
    "HeldTorque",
    "InputError",
    "PDController",
    "PrescribedMotion",
    "TabulatedTorque",
    "TorqueLaw",
    "ZeroTorque",
    "input_from_dict",
]


class InputError(ValueError):
    """Invalid input specification (one-line message naming the field)."""


@runtime_checkable
class TorqueLaw(Protocol):
    """Joint torque as a function of time and joint state."""

    n: int

    def torque(self, t: float, theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """Joint torques (N m), float array of shape ``(n,)``."""
        ...


# --------------------------------------------------------------------------
# Validation helpers
# --------------------------------------------------------------------------


def _show(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _type_name(value: Any) -> str:
    return type(value).__name__


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _joint(field: str, i: int) -> str:
    return f"{field}[{i}] (joint {i + 1})"


def _number(value: Any, field: str, *, min_value: float | None = None) -> float:
    """A finite real number (bools rejected), optionally ``>= min_value``."""
    if not _is_number(value):
        raise InputError(f"{field}: expected a number, got {_type_name(value)} {_show(value)}")
    try:
        x = float(value)
    except OverflowError:
        x = math.inf
    if not math.isfinite(x):
        raise InputError(f"{field}: must be a finite number, got {_show(value)}")
    if min_value is not None and x < min_value:
        raise InputError(f"{field}: must be >= {min_value:g}, got {_show(value)}")
    return x


def _function(value: Any, field: str) -> Expression:
    """A finite number or an expression string of t."""
    if isinstance(value, Expression):
        return value
    if isinstance(value, str):
        try:
            return as_function(value)
        except ExpressionError as exc:
            raise InputError(f"{field}: {exc}") from None
    if not _is_number(value):
        raise InputError(
            f"{field}: expected a number or an expression string of t, got {_type_name(value)} {_show(value)}"
        )
    _number(value, field)
    return as_function(value)


def _sequence(value: Any, field: str, n: int | None = None, what: str = "entries") -> list:
    """A non-empty list/tuple/1-D array, of length ``n`` when given."""
    if isinstance(value, np.ndarray) and value.ndim == 1:
        value = value.tolist()
    if not isinstance(value, (list, tuple)):
        one = "" if n is None else f" of {n} {what} (one per joint)"
        raise InputError(f"{field}: expected a list{one}, got {_type_name(value)} {_show(value)}")
    if n is not None and len(value) != n:
        raise InputError(f"{field}: expected {n} {what} (one per joint), got {len(value)}")
    if len(value) == 0:
        raise InputError(f"{field}: must have at least one entry")
    return list(value)


def _functions(value: Any, field: str, n: int | None = None) -> tuple[Expression, ...]:
    items = _sequence(value, field, n)
    return tuple(_function(v, _joint(field, i)) for i, v in enumerate(items))


def _gains(value: Any, field: str, n: int) -> np.ndarray:
    """A non-negative gain, scalar or one per joint, as an ``(n,)`` array."""
    if isinstance(value, (list, tuple, np.ndarray)):
        items = _sequence(value, field, n, what="gains")
        return np.array([_number(v, _joint(field, i), min_value=0.0) for i, v in enumerate(items)])
    return np.full(n, _number(value, field, min_value=0.0))


def _count(value: Any, field: str) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise InputError(f"{field}: expected a positive integer, got {_type_name(value)} {_show(value)}")
    if value < 1:
        raise InputError(f"{field}: must be >= 1, got {value}")
    return int(value)


def _table_arrays(t: ArrayLike, values: ArrayLike, field: str, column: str,
                  jumps: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Validate a table: ``t`` (m,) finite, strictly increasing, m >= 2; values (m, n) finite.

    ``jumps``: a time may also appear twice in a row, a step from the first row's values to the second's.
    """
    try:
        tt = np.asarray(t)
        vv = np.asarray(values)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{field}: cannot convert table to arrays ({exc})") from None
    for name, arr in (("t", tt), (column, vv)):
        if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
            raise InputError(f"{field}.{name}: expected real numbers, got array of dtype {arr.dtype}")
    tt = tt.astype(float)
    vv = vv.astype(float)
    if tt.ndim != 1:
        raise InputError(f"{field}.t: expected a 1-D array of times, got shape {tt.shape}")
    m = tt.shape[0]
    if m < 2:
        raise InputError(f"{field}.t: a table needs at least 2 rows, got {m}")
    if not np.all(np.isfinite(tt)):
        k = int(np.flatnonzero(~np.isfinite(tt))[0])
        raise InputError(f"{field}.t: times must be finite, got t[{k}] = {tt[k]}")
    steps = np.diff(tt)
    bad = steps < 0 if jumps else steps <= 0
    if jumps:  # a time at most twice, and not twice at the start
        bad |= np.r_[steps[0] == 0, (steps[1:] == 0) & (steps[:-1] == 0)]
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0]) + 1
        rule = ("must not decrease, and a time may repeat only once (a step), not in the first two rows"
                if jumps else "must be strictly increasing")
        raise InputError(f"{field}.t: times {rule}, got t[{k}] = {tt[k]:g} after t[{k - 1}] = {tt[k - 1]:g}")
    if vv.ndim == 1:
        vv = vv[:, None]
    if vv.ndim != 2 or vv.shape[0] != m or vv.shape[1] < 1:
        raise InputError(f"{field}.{column}: expected shape ({m}, n_joints) to match {m} times, got {vv.shape}")
    if not np.all(np.isfinite(vv)):
        k, j = (int(i) for i in np.argwhere(~np.isfinite(vv))[0])
        raise InputError(f"{field}.{column}: values must be finite, got {vv[k, j]} at row {k}, joint {j + 1}")
    return tt, vv


def _read_csv(path: str | os.PathLike, field: str, prefix: str, jumps: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Read a table with header ``t, <prefix>_1, ..., <prefix>_n``.

    Blank lines and lines starting with ``#`` are skipped; ``jumps`` as for :func:`_table_arrays`.
    """
    shown = str(path)
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = [(k, row) for k, row in enumerate(csv.reader(fh), start=1)]
    except OSError as exc:
        raise InputError(f"{field}: cannot read table file {shown!r}: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"{field}: cannot read table file {shown!r}: {exc}") from None
    rows = [(k, [c.strip() for c in row]) for k, row in rows]
    rows = [(k, row) for k, row in rows if any(row) and not row[0].startswith("#")]
    if not rows:
        raise InputError(f"{field}: table file {shown!r} is empty")
    (hline, header), body = rows[0], rows[1:]
    n = len(header) - 1
    expected = ["t"] + [f"{prefix}_{j}" for j in range(1, n + 1)]
    if n < 1 or [h.lower() for h in header] != expected:
        raise InputError(
            f"{field}: table file {shown!r} line {hline}: header must be 't, {prefix}_1, ..., {prefix}_n', "
            f"got {', '.join(header)!r}"
        )
    data = np.empty((len(body), n + 1))
    for r, (k, row) in enumerate(body):
        if len(row) != n + 1:
            raise InputError(f"{field}: table file {shown!r} line {k}: expected {n + 1} values, got {len(row)}")
        for c, cell in enumerate(row):
            try:
                x = float(cell)
            except ValueError:
                raise InputError(
                    f"{field}: table file {shown!r} line {k}, column {header[c]!r}: cannot read {cell!r} as a number"
                ) from None
            if not math.isfinite(x):
                raise InputError(
                    f"{field}: table file {shown!r} line {k}, column {header[c]!r}: value {cell!r} is not finite"
                )
            data[r, c] = x
        if r > 0 and data[r, 0] <= data[r - 1, 0]:
            step_ok = jumps and data[r, 0] == data[r - 1, 0] and r > 1 and data[r - 1, 0] != data[r - 2, 0]
            if not step_ok:
                rule = ("times must not decrease, and a time may repeat once (a step), not in the first two rows"
                        if jumps else "times must be strictly increasing")
                raise InputError(f"{field}: table file {shown!r} line {k}: t = {row[0]} does not increase ({rule})")
    if len(body) < 2:
        raise InputError(f"{field}: table file {shown!r} needs at least 2 data rows, got {len(body)}")
    return data[:, 0].copy(), data[:, 1:].copy()


def _path(value: Any, field: str, base_dir: str | os.PathLike | None) -> Path:
    if not isinstance(value, (str, os.PathLike)) or (isinstance(value, str) and not value.strip()):
        raise InputError(f"{field}: expected a path to a CSV file, got {_type_name(value)} {_show(value)}")
    path = Path(value)
    if base_dir is not None and not path.is_absolute():
        path = Path(base_dir) / path
    return path


def _evaluate(functions: Sequence[Expression], t: float | ArrayLike) -> np.ndarray:
    """Stack per-joint values: (n,) for scalar t, (n, *t.shape) for array t."""
    ta = np.asarray(t, dtype=float)
    if ta.ndim == 0:
        return np.array([f(float(ta)) for f in functions], dtype=float)
    return np.stack([f(ta) for f in functions])


# --------------------------------------------------------------------------
# Torque laws
# --------------------------------------------------------------------------


class ExpressionTorque:
    """Per-joint torque given as a number or an expression string of ``t``.

    Parameters
    ----------
    torques : sequence of float or str
        One entry per joint, e.g. ``[0.412, "0.412*step(5 - t)"]``.
    field : str, optional
        Field name used in error messages.
    """

    def __init__(self, torques: Sequence[float | str], *, field: str = "torque"):
        self.expressions: tuple[Expression, ...] = _functions(torques, field)
        self.n: int = len(self.expressions)
        self._constant = (
            np.array([f(0.0) for f in self.expressions]) if all(f.is_constant() for f in self.expressions) else None
        )

    def torque(self, t: float, theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """Joint torques at time ``t`` (state is ignored)."""
        if self._constant is not None:
            return self._constant.copy()
        return np.array([f(t) for f in self.expressions], dtype=float)

    def __repr__(self) -> str:
        return f"ExpressionTorque({[f.text for f in self.expressions]!r})"


class TabulatedTorque:
    """Tabulated joint torques, linearly interpolated, held constant outside the table.

    A time given twice in a row is a step: the first row's torques hold up to it, the second's from it on
    (so a piecewise-constant torque, such as a plan of ``flexarm plan``, replays exactly).

    Parameters
    ----------
    t : array_like, shape (m,)
        Finite, non-decreasing times, ``m >= 2``; a time at most twice, not in the first two rows.
    values : array_like, shape (m, n) or (m,)
        Torques at those times (a 1-D array means one joint).
    field : str, optional
        Field name used in error messages.
    """

    def __init__(self, t: ArrayLike, values: ArrayLike, *, field: str = "table"):
        self.t, self.values = _table_arrays(t, values, field, "values", jumps=True)
        self.n: int = self.values.shape[1]

    @classmethod
    def from_csv(cls, path: str | os.PathLike, *, field: str = "table") -> "TabulatedTorque":
        """Read a CSV file with header ``t, tau_1, ..., tau_n``.

        Blank lines and lines starting with ``#`` are ignored.
        """
        t, values = _read_csv(path, field, "tau", jumps=True)
        return cls(t, values, field=field)

    def torque(self, t: float, theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """Interpolated torques at time ``t`` (state is ignored)."""
        tt, vv = self.t, self.values
        if t != t:  # nan
            return np.full(self.n, np.nan)
        if t <= tt[0]:
            return vv[0].copy()
        if t >= tt[-1]:
            return vv[-1].copy()
        k = int(np.searchsorted(tt, t, side="right")) - 1
        w = (t - tt[k]) / (tt[k + 1] - tt[k])
        return (1.0 - w) * vv[k] + w * vv[k + 1]

    def __repr__(self) -> str:
        return f"TabulatedTorque(<{len(self.t)} rows, t in [{self.t[0]:g}, {self.t[-1]:g}]>, n={self.n})"


class PDController:
    """Joint-space PD control: ``tau = kp*(theta_target(t) - theta) - kd*omega + ff(t)``.

    Parameters
    ----------
    target : sequence of float or str
        Target joint angles (rad), numbers or expressions of ``t``; one per joint.
    kp, kd : float or sequence of float
        Non-negative gains (N m/rad, N m s/rad), scalar or one per joint.
    feedforward : sequence of float or str, optional
        Feed-forward torques (N m), one per joint.
    field : str, optional
        Field name used in error messages.

    Notes
    -----
    The damping acts on the absolute joint rate (not the tracking-error
    rate), so a moving target is tracked with some lag.
    """

    def __init__(
        self,
        target: Sequence[float | str],
        kp: float | Sequence[float],
        kd: float | Sequence[float],
        feedforward: Sequence[float | str] | None = None,
        *,
        field: str = "pd",
    ):
        self.target: tuple[Expression, ...] = _functions(target, f"{field}.target")
        self.n: int = len(self.target)
        self.kp: np.ndarray = _gains(kp, f"{field}.kp", self.n)
        self.kd: np.ndarray = _gains(kd, f"{field}.kd", self.n)
        self.feedforward: tuple[Expression, ...] | None = (
            None if feedforward is None else _functions(feedforward, f"{field}.feedforward", self.n)
        )

    def setpoint(self, t: float) -> np.ndarray:
        """Target joint angles θ_ref(t) (rad)."""
        return np.array([f(t) for f in self.target], dtype=float)

    def torque(self, t: float, theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """PD torques for joint angles ``theta`` and rates ``omega`` at time ``t``."""
        theta = np.asarray(theta, dtype=float)
        omega = np.asarray(omega, dtype=float)
        if theta.shape != (self.n,) or omega.shape != (self.n,):
            raise ValueError(
                f"PDController.torque: theta and omega must have shape ({self.n},), "
                f"got {theta.shape} and {omega.shape}"
            )
        tau = self.kp * (self.setpoint(t) - theta) - self.kd * omega
        if self.feedforward is not None:
            tau = tau + np.array([f(t) for f in self.feedforward], dtype=float)
        return tau

    def __repr__(self) -> str:
        return (
            f"PDController(target={[f.text for f in self.target]!r}, kp={self.kp.tolist()}, "
            f"kd={self.kd.tolist()}, feedforward={None if self.feedforward is None else [f.text for f in self.feedforward]!r})"
        )


class ZeroTorque:
    """No actuation: zero torque on every joint.

    Parameters
    ----------
    n : int
        Number of joints (>= 1).
    """

    def __init__(self, n: int):
        self.n: int = _count(n, "n")

    def torque(self, t: float, theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """Zeros, shape ``(n,)``."""
        return np.zeros(self.n)

    def __repr__(self) -> str:
        return f"ZeroTorque({self.n})"


# --------------------------------------------------------------------------
# Prescribed motion
# --------------------------------------------------------------------------


class HeldTorque:
    """Torques held constant between calls and set by the caller: an environment's or a controller's action.

    ``values`` (N m, one per joint) is the held input; the compiled loops read it from the run's buffer
    (``flexarm.simulation.integrators.Buffers.hold``), so a new action never recompiles anything.
    """

    def __init__(self, n: int) -> None:
        self.n = int(n)
        self.values = np.zeros(self.n)

    def torque(self, t: float, theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
        return self.values.copy()

    def __repr__(self) -> str:
        return f"HeldTorque({self.values.tolist()})"


class PrescribedMotion:
    """Prescribed joint trajectories for inverse dynamics.

    Give either per-joint expressions ``theta`` (derivatives are exact,
    via :meth:`Expression.derivative`) or a table ``table_t``/``table_theta``
    (interpolated by a natural cubic spline and its derivatives).

    Parameters
    ----------
    theta : sequence of float or str, optional
        Joint angles (rad) as numbers or expressions of ``t``.
    table_t : array_like, shape (m,), optional
        Finite, strictly increasing times, ``m >= 2``.
    table_theta : array_like, shape (m, n) or (m,), optional
        Joint angles at ``table_t``.
    field : str, optional
        Field name used in error messages.

    Notes
    -----
    Outside a table's time range the motion is held at the end values
    (``omega = alpha = 0``); check :attr:`t_span` against the simulated span.
    """

    def __init__(
        self,
        theta: Sequence[float | str] | None = None,
        *,
        table_t: ArrayLike | None = None,
        table_theta: ArrayLike | None = None,
        field: str = "prescribed",
    ):
        has_table = table_t is not None or table_theta is not None
        if theta is not None and has_table:
            raise InputError(f"{field}: give either theta expressions or a table, not both")
        if theta is None and not has_table:
            raise InputError(f"{field}: give theta expressions or a table (table_t and table_theta)")
        self._spline: Any = None  # scipy CubicSpline in table mode
        self.t_span: tuple[float, float] | None = None
        if theta is not None:
            f = _functions(theta, f"{field}.theta")
            self._f = f
            self._df = tuple(e.derivative() for e in f)
            self._ddf = tuple(e.derivative() for e in self._df)
            self.n: int = len(f)
        else:
            if table_t is None or table_theta is None:
                missing = "table_t" if table_t is None else "table_theta"
                raise InputError(f"{field}: a table needs both table_t and table_theta; {missing} is missing")
            from scipy.interpolate import CubicSpline  # deferred: scipy is slow to import

            tt, vv = _table_arrays(table_t, table_theta, field, "theta")
            self._spline = CubicSpline(tt, vv, axis=0, bc_type="natural")
            self._dspline = self._spline.derivative(1)
            self._ddspline = self._spline.derivative(2)
            self.t_span = (float(tt[0]), float(tt[-1]))
            self.n = vv.shape[1]

    @classmethod
    def from_csv(cls, path: str | os.PathLike, *, field: str = "prescribed") -> "PrescribedMotion":
        """Read a CSV file with header ``t, theta_1, ..., theta_n`` (angles in rad)."""
        t, values = _read_csv(path, field, "theta")
        return cls(table_t=t, table_theta=values, field=field)

    def _table(self, spline: Any, t: float | ArrayLike, hold: bool) -> np.ndarray:
        ta = np.asarray(t, dtype=float)
        t0, t1 = self.t_span
        tc = np.clip(ta, t0, t1)
        out = spline(tc)  # shape t.shape + (n,)
        if not hold:  # derivatives vanish where the motion is held
            inside = ((ta >= t0) & (ta <= t1)) | np.isnan(ta)
            out = np.where(inside[..., None], out, 0.0)
        return np.moveaxis(np.asarray(out, dtype=float), -1, 0)

    def theta(self, t: float | ArrayLike) -> np.ndarray:
        """Joint angles (rad): shape (n,) for scalar t, (n, len(t)) for array t."""
        if self._spline is not None:
            return self._table(self._spline, t, hold=True)
        return _evaluate(self._f, t)

    def omega(self, t: float | ArrayLike) -> np.ndarray:
        """Joint rates (rad/s), shaped like :meth:`theta`."""
        if self._spline is not None:
            return self._table(self._dspline, t, hold=False)
        return _evaluate(self._df, t)

    def alpha(self, t: float | ArrayLike) -> np.ndarray:
        """Joint angular accelerations (rad/s^2), shaped like :meth:`theta`."""
        if self._spline is not None:
            return self._table(self._ddspline, t, hold=False)
        return _evaluate(self._ddf, t)

    def expressions(self) -> tuple[Expression, ...] | None:
        """θ, ω and α of every joint as expressions of t (3n: the angles, their rates, their accelerations), or
        None for a table."""
        return None if self._spline is not None else (*self._f, *self._df, *self._ddf)

    def __repr__(self) -> str:
        if self._spline is not None:
            return f"PrescribedMotion(<table, t in [{self.t_span[0]:g}, {self.t_span[1]:g}]>, n={self.n})"
        return f"PrescribedMotion({[f.text for f in self._f]!r})"


# --------------------------------------------------------------------------
# Scenario input table
# --------------------------------------------------------------------------

_KINDS = ("torque", "table", "pd", "prescribed")
_PD_KEYS = ("target", "kp", "kd", "feedforward")
_PRESCRIBED_KEYS = ("theta", "table")


def _mapping(value: Any, field: str, allowed: Sequence[str]) -> Mapping:
    if not isinstance(value, Mapping):
        raise InputError(f"{field}: expected a table, got {_type_name(value)} {_show(value)}")
    unknown = [str(k) for k in value if k not in allowed]
    if unknown:
        raise InputError(f"{field}: {unknown_key(unknown[0], allowed)}")
    return value


def input_from_dict(
    data: Mapping[str, Any], n_joints: int, *, base_dir: str | os.PathLike | None = None
) -> TorqueLaw | PrescribedMotion:
    """Build a torque law or prescribed motion from a scenario's ``[input]`` table.

    Parameters
    ----------
    data : mapping
        One of ``{"torque": [...]}``, ``{"table": "file.csv"}`` (or a :class:`TabulatedTorque` already
        built, e.g. from a log's torque columns),
        ``{"pd": {"target": [...], "kp": ..., "kd": ..., "feedforward": [...]}}``
        (``feedforward`` optional), ``{"prescribed": {"theta": [...]}}``,
        ``{"prescribed": {"table": "file.csv"}}`` or ``{}`` (zero torque).
    n_joints : int
        Number of joints of the arm; every per-joint list must match it.
    base_dir : path, optional
        Directory against which relative CSV paths are resolved.

    Returns
    -------
    ExpressionTorque, TabulatedTorque, PDController, ZeroTorque or PrescribedMotion

    Raises
    ------
    InputError
        For unknown keys, several kinds at once, wrong entry counts,
        negative gains, invalid numbers/expressions or unreadable tables.
    """
    n = _count(n_joints, "n_joints")
    data = _mapping(data, "input", _KINDS)
    kinds = [k for k in _KINDS if k in data]
    if len(kinds) > 1:
        raise InputError(f"input: give only one of {', '.join(_KINDS)}; got {' and '.join(map(repr, kinds))}")
    if not kinds:
        return ZeroTorque(n)
    kind = kinds[0]
    value = data[kind]
    field = f"input.{kind}"

    if kind == "torque":
        _sequence(value, field, n)
        return ExpressionTorque(value, field=field)

    if kind == "table":
        if isinstance(value, TabulatedTorque):  # a table already read (a log's measured torques), not a file
            if value.n != n:
                raise InputError(f"{field}: the table has {value.n} torque columns but the arm has {n} joints")
            return value
        law = TabulatedTorque.from_csv(_path(value, field, base_dir), field=field)
        if law.n != n:
            raise InputError(
                f"{field}: table file {str(value)!r} has {law.n} torque columns but the arm has {n} joints"
            )
        return law

    if kind == "pd":
        spec = _mapping(value, field, _PD_KEYS)
        for key in ("target", "kp", "kd"):
            if key not in spec:
                raise InputError(f"{field}: missing required key {key!r}")
        _sequence(spec["target"], f"{field}.target", n)
        if spec.get("feedforward") is not None:
            _sequence(spec["feedforward"], f"{field}.feedforward", n)
        return PDController(spec["target"], spec["kp"], spec["kd"], spec.get("feedforward"), field=field)

    # prescribed
    spec = _mapping(value, field, _PRESCRIBED_KEYS)
    if "theta" in spec and "table" in spec:
        raise InputError(f"{field}: give either 'theta' or 'table', not both")
    if "theta" in spec:
        _sequence(spec["theta"], f"{field}.theta", n)
        return PrescribedMotion(spec["theta"], field=field)
    if "table" in spec:
        sub = f"{field}.table"
        motion = PrescribedMotion.from_csv(_path(spec["table"], sub, base_dir), field=sub)
        if motion.n != n:
            raise InputError(
                f"{sub}: table file {str(spec['table'])!r} has {motion.n} angle columns but the arm has {n} joints"
            )
        return motion
    raise InputError(f"{field}: expected a 'theta' list or a 'table' file")
