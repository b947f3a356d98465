"""The model against a log: per-sensor differences, fit, and the dominant frequency and damping of both.

Metrics per sensor, over the model times the log covers (``y`` measured, ``ŷ`` the model):

- ``rms``, ``max``: of y − ŷ, in the sensor's unit (a quantized encoder against the model's unquantized angle:
  a right model then leaves the encoder's own rounding, zeroed at the start, within ±h for h = 2π/counts and
  h/√12 to h/√3 RMS by its grid's phase);
- ``nrms``: rms / (max y − min y);
- ``fit_percent``: 100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖), the usual system-identification fit (100 % is exact);
- ``frequency_hz``, ``damping_ratio`` of each signal: a damped sine A e^(−ζωt) sin(ω_d t + φ) + c + d t
  fitted by least squares from the largest peak of the oscillation on, started from the FFT peak.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from .logs import Log

__all__ = ["Comparison", "compare", "dominant_mode", "fit_percent", "unquantized"]


def fit_percent(y: NDArray, yhat: NDArray) -> float:
    """100 (1 − ‖y − ŷ‖/‖y − ȳ‖); NaN for a signal that does not vary beyond round-off (‖y − ȳ‖ ≤ 1e-12 ‖y‖: a
    constant torque, whose fit would be the ratio of two round-off errors)."""
    den = float(np.linalg.norm(y - np.mean(y)))
    scale = float(np.linalg.norm(y))
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / den)) if den > 1e-12 * scale and den > 0 else float("nan")


def dominant_mode(t: NDArray, y: NDArray, f_min: float = 0.5) -> tuple[float, float]:
    """(frequency Hz, damping ratio) of the strongest oscillation in ``y`` above ``f_min`` Hz (NaN if none)."""
    from scipy.optimize import least_squares

    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.size < 16:
        return float("nan"), float("nan")
    dt = float(np.mean(np.diff(t)))
    yd = y - np.polynomial.polynomial.polyval(t, np.polynomial.polynomial.polyfit(t, y, 2))
    spec = np.abs(np.fft.rfft(yd * np.hanning(yd.size)))
    freqs = np.fft.rfftfreq(yd.size, dt)
    ok = freqs >= f_min
    if not np.any(ok) or not np.any(spec[ok] > 0):
        return float("nan"), float("nan")
    k = int(np.flatnonzero(ok)[np.argmax(spec[ok])])
    if 0 < k < spec.size - 1:  # parabolic interpolation of the peak
        a, b, c = np.log(spec[k - 1] + 1e-300), np.log(spec[k] + 1e-300), np.log(spec[k + 1] + 1e-300)
        f0 = freqs[k] + 0.5 * (a - c) / (a - 2 * b + c) * (freqs[1] - freqs[0])
    else:
        f0 = freqs[k]
    start = int(np.argmax(np.abs(yd)))
    ts, ys = t[start:] - t[start], y[start:]
    if ts.size < 16:
        return float(f0), float("nan")
    w0 = 2 * np.pi * f0

    def model(p, tt):
        A, zeta, w, phi, c, d = p
        return A * np.exp(-zeta * w * tt) * np.sin(w * np.sqrt(max(1 - zeta**2, 1e-12)) * tt + phi) + c + d * tt

    A0 = float(np.max(np.abs(yd[start:])))
    best = None
    for phi in (np.pi / 2, -np.pi / 2, 0.0, np.pi):
        p0 = [A0, 0.02, w0, phi, float(np.mean(ys)), 0.0]
        r = least_squares(lambda p: model(p, ts) - ys, p0, bounds=([-np.inf, 0, 0.5 * w0, -10, -np.inf, -np.inf],
                                                                   [np.inf, 0.99, 1.5 * w0, 10, np.inf, np.inf]))
        if best is None or r.cost < best.cost:
            best = r
    A, zeta, w = best.x[:3]
    return float(w / (2 * np.pi)), float(zeta)


@dataclass
class Comparison:
    """Per-sensor metrics of a model run against a log."""

    t: NDArray
    measured: dict[str, NDArray]
    model: dict[str, NDArray]
    masks: dict[str, NDArray]
    units: dict[str, str]
    metrics: dict[str, dict[str, float]]
    dropped: dict[str, int] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"sensors": self.metrics, "dropped_samples": self.dropped, **self.info}


def unquantized(sensors) -> dict[str, str]:
    """{encoder column: the joint angle it reads} for the quantized encoders among ``sensors``: the model's side of a
    comparison or fit (the model's rounding, on a grid of another phase than the rig's encoder, would add its own
    error to the log's)."""
    return {s.name: f"theta_{s.joint}" for s in sensors if s.type == "encoder" and s.counts_per_rev}


def compare(result, log: Log, sensors: Sequence[str] | None = None, offset: float = 0.0,
            modes: bool = True, model_signals: Mapping[str, str] | None = None) -> Comparison:
    """Compare a run's outputs with a log on the run's output times (log time = model time + ``offset``).

    ``model_signals``: {log column: the model output it is compared with} where the two differ (a quantized
    encoder against its unquantized angle, :func:`unquantized`); by default each column's own output.
    """
    model_signals = dict(model_signals or {})
    names = [n for n in (sensors or log.names) if n in result.outputs]
    if not names:
        raise ValueError(f"{log.path}: no column matches an output of the model (outputs: "
                         f"{', '.join(result.outputs)})")
    values, masks = log.resample(result.t, names, offset)
    metrics: dict[str, dict[str, float]] = {}
    for name in names:
        m = masks[name]
        y, yhat, tt = values[name][m], result.outputs[model_signals.get(name, name)][m], result.t[m]
        d = y - yhat
        rng = float(np.ptp(y)) or 1.0
        out = {"rms": float(np.sqrt(np.mean(d**2))), "max": float(np.max(np.abs(d))),
               "nrms": float(np.sqrt(np.mean(d**2)) / rng), "fit_percent": fit_percent(y, yhat),
               "samples": int(y.size)}
        if modes:
            out["frequency_hz"], out["damping_ratio"] = dominant_mode(tt, y)
            out["model_frequency_hz"], out["model_damping_ratio"] = dominant_mode(tt, yhat)
        metrics[name] = out
    return Comparison(t=result.t, measured=values, model={n: result.outputs[model_signals.get(n, n)] for n in names},
                      masks=masks,
                      units={n: result.units.get(n, "") for n in names}, metrics=metrics,
                      dropped={n: log.dropped.get(n, 0) for n in names})
