"""Identification of a scenario's uncertain parameters from a log, with honest uncertainties.

Parameters are named ``link<i>.<field>`` (1-based link, any numeric field of the link: ``EI``,
``mass_per_length``, ``tip_mass``, ``kelvin_voigt``, ``joint_damping``, ``damping_ratio`` — which may
start from 0 —, …) or ``arm.gravity``; their bounds are the ranges the scenario schema documents for them
(:mod:`flexarm.schema`).

The fit is weighted least squares over every sensor of the log, residual (ŷ − y)/σ with σ the sensor's
noise level (given, or estimated from the log: the robust spread of its second differences, or
h/√12 for an encoder quantized to steps h, fitted sample by sample; or at its crossings, below), solved by
``scipy.optimize.least_squares`` in scaled
parameters p/p₀ (p₀ the start; a start at 0 is fitted as 1 + p/s, s its :data:`ZERO_START_SCALE`).
The start is the scenario's values, with a fitted EI first scaled to match the dominant frequency of one flexible
sensor — the log's and the model's on the same signal and the same window, and only when they agree
within :data:`START_FACTOR` in EI —; the fit then runs on the first quarter of the log and then on all
of it.

**A quantized encoder at its crossings** (``encoders="crossings"``; the default is ``"samples"``). An encoder of
step h, zeroed at its first sample with its count grid at an unknown phase φ, reads c_k = round(u_k + φ) with
u_k = (θ_k − θ₀)/h: each sample holds u_k + φ within half a count of c_k. Where the count changes, between samples
k − 1 and k, the two together say more: with Δu = u_k − u_{k−1} and Δc = c_k − c_{k−1}, the mean of the ends,
ū = (u_{k−1} + u_k)/2, satisfies ū + φ ∈ (c_{k−1} + c_k)/2 ± w/2 with w = 1 − |Δu − Δc|, exactly. A slow
crossing (the joint moving a tenth of a count in a sample) so places the angle to a tenth of a count. Over the
grid's phase the position in that window is uniform, so the residual is (ū − centre + φ)/σ, σ = w/√12, with φ
fitted with the parameters (profiled out: the weighted mean) and w taken from the model's Δu at the start of each
stage and at the solution (an empty window, where the model contradicts the counts, weighs as a whole count),
from which the search runs once more. A sample at which the count does not change adds no residual. Sample by
sample (every sample against the unquantized angle, σ = h/√12), the rounding error, a function of the
trajectory, pulls the fit: on the rig's pulse the crossings tell EI and the payload about 60 times more precisely.
But the crossings' errors are all functions of one phase and the trajectory, so their intervals are honest only
where the joints keep moving through many counts at varying speed; on an arm mostly at rest, or a log at a low
rate, they held the truth in 52–90 % of logs (docs/measurements.md), and a model error of 0.1 % in a fixed
parameter is enough to bias them by several standard errors. Hence not the default. A log not sampled at the
model's output times (interpolated onto them) falls back to samples, with a warning.

**Sensitivities** at the solution are central differences of whole simulations run at
:data:`SENSITIVITY_RTOL` × rtol, with the step (that rtol)^(1/3) of each scaled parameter (2e-4 at the
fit's rtol 1e-9), which balances the truncation error (∝ step²) against the integration error
(∝ rtol/step). On the rig they are within 1e-4 of a converged difference (tested), where the forward
differences of the search (step 1e-5 at rtol 1e-9) miss Kelvin–Voigt's by 10 %: that noise, not the
data, had made its interval too narrow.

**Uncertainty**, the sandwich H M H with H = (JᵀJ)⁻¹ of the weighted residuals, and M the covariance of
Jᵀr that each sensor's error gives:

- a **quantized encoder at its crossings**: the covariance of the linearized estimator's error over
  :data:`ERROR_DRAWS` phases of its grid, the fitted angle rounded at each and its crossings, windows and profiled
  residuals found as the fit finds them (so that crossings correlated through the phase count as such), times the
  mean square of its residuals where that is over 1 (a model error);
- a **quantized encoder fitted sample by sample** (counts zeroed at t = 0, the count grid at an unknown phase
  V ~ U(−½, ½)): the
  rounding error is e_k = h (s(V) − s(u_k + V)), s(x) = x − round(x), u_k = (θ_k − θ₀)/h, a deterministic
  function of the angle and not white noise: Cov(e_k, e_j) = h² (c(0) − c(u_k) − c(u_j) + c(u_k − u_j)),
  c(x) = E s(V) s(V + x) = Σ_m cos(2πmx)/(2π²m²) = 1/12 − {x}(1 − {x})/2. JᵀCJ is summed over
  :data:`QUANTIZATION_TERMS` Fourier terms on the fitted angle (the rest, at most 6/(π²·terms) of it,
  added as its coherent and white parts). A resting arm's reading is then one error, not thousands;
- **other sensors**: white noise of the residuals' own variance s_k², times their variance inflation
  f_k by batch means (:data:`BATCHES` batches): a smooth model error — the usual case against a real
  arm or another code — has f ≫ 1 and widens the intervals as it should.

Then standard errors and the correlation matrix. The 95 % intervals: with quantized encoders, the 2.5 and
97.5 % quantiles of the linearized estimator's error H Jᵀε over :data:`ERROR_DRAWS` draws of the encoders'
phases (their rounding errors themselves, through the fitted angle) and of the other sensors' Gaussian noise
(covariance H M_white H), subtracted from the value; otherwise value ± t₀.₉₇₅ σ. The rounding error is
bounded, so the estimator's error is lighter-tailed than a Gaussian of the same σ: ±1.96 σ held the truth
in 98.5 % of the benchmark's logs, the quantiles in 95 %. A pair with
|correlation| > 0.95, or a parameter whose interval is wider than its value, is reported as not
identifiable from these data. Sample by sample these intervals hold the truth in 90–98 % of logs made by flexarm at
known parameters (``benchmarks/ident_coverage.py``, docs/measurements.md).

**Goodness of fit** per sensor: χ²/dof of the weighted residuals, and for a white-noise sensor the
Ljung–Box test of whiteness (:data:`LJUNG_BOX_LAGS` lags; not for an encoder, whose rounding error is
not white, nor for a log resampled between its samples). A sensor whose residual the model does not
explain — χ²/dof > :data:`CHI2_LIMIT` (for an encoder at its crossings, χ² beyond its degrees of freedom at
p < :data:`CROSSING_LEVEL`), whiteness rejected at
:data:`WHITENESS_LEVEL`, or an encoder missing its reading by more than :data:`ENCODER_COUNTS_LIMIT` counts at
more than 1 % of the samples — is named in a warning: the intervals are then not to be trusted. (An encoder
fitted sample by sample has its χ²/dof against h²/12 reported but not judged: an arm at rest holds one rounding
error, anywhere up to half a count.) The residual RMS reported per sensor is at its samples, an encoder's
against the unquantized angle, whichever way it was fitted.
"""

from __future__ import annotations

import dataclasses
import math
import re
import time
from dataclasses import dataclass, field
from typing import Any, Mapping, NamedTuple, Sequence

import numpy as np
from numpy.typing import NDArray

from ..schema import ENCODER_FITS, ENCODER_NOISE  # identify's encoders and encoder_noise: the registry's lists
from .logs import Log

__all__ = ["Parameter", "Identification", "identify", "parse_parameters", "scenario_with", "noise_level", "fit_columns",
           "IdentificationError", "CORRELATION_LIMIT", "quantization_product", "ljung_box", "START_FACTOR",
           "ZERO_START_SCALE", "ENCODER_FITS", "ENCODER_NOISE", "CROSSING_FLOOR", "Crossings", "encoder_crossings",
           "crossing_widths", "crossing_residuals", "SENSITIVITY_RTOL", "ERROR_DRAWS", "QUANTIZATION_TERMS",
           "LJUNG_BOX_LAGS", "WHITENESS_LEVEL", "CHI2_LIMIT", "CROSSING_LEVEL", "ENCODER_COUNTS_LIMIT"]

#: |correlation| above which two parameters are reported as not separable.
CORRELATION_LIMIT = 0.95
#: the largest factor (either way) by which the frequency start may scale EI; beyond it the log's and the
#: model's dominant frequencies are taken to be of different modes, and the start keeps the scenario's EI.
START_FACTOR = 4.0
#: the scale of a parameter that starts from 0 (its value is fitted as value/scale), by field.
ZERO_START_SCALE = {"damping_ratio": 0.01, "kelvin_voigt": 1e-4, "joint_damping": 0.1, "tip_mass": 0.1,
                    "tip_inertia": 1e-4, "hub_inertia": 1e-3, "gravity": 9.81}
#: the narrowest window (in counts) in which a crossing's angle is taken to be known: a count passed while the joint
#: moves by less than this in one sample is placed no more precisely than a uniform error over this width.
CROSSING_FLOOR = 0.02
#: the integration tolerance of the sensitivities, relative to the fit's.
SENSITIVITY_RTOL = 1e-2
#: the search stops when a step changes the relative parameters (1 at the start) by less than this: about 1e-3
#: of the rig's smallest standard error, below the scatter that the runs' own tolerance leaves in the optimum (near
#: it, the trust region's trials are rejected by that noise, and each shrinks the region four times: with 1e-12
#: a fit spent a quarter to a half of its simulations there).
SEARCH_XTOL = 1e-7
#: draws of the linearized estimator's error over the encoders' phases, whose quantiles are the intervals.
ERROR_DRAWS = 4000
#: Fourier terms of an encoder's rounding-error covariance.
QUANTIZATION_TERMS = 512
#: lags of the Ljung–Box whiteness test, and the level at which whiteness is rejected.
LJUNG_BOX_LAGS = 20
WHITENESS_LEVEL = 1e-3
#: χ²/dof above which a sensor's residual is not explained by its noise.
CHI2_LIMIT = 2.0
#: the level below which an encoder's χ² at its crossings (of known variance, hundreds of them) says that the model
#: does not explain them: p of χ² with its degrees of freedom, so that a small excess over many crossings counts.
CROSSING_LEVEL = 1e-3
#: counts by which a quantized encoder's residual may exceed its reading at more than 1 % of the samples before
#: the model is said not to explain it: the rounding error is at most half a count, and the fitted angle's own
#: uncertainty adds up to about a count on the rig.
ENCODER_COUNTS_LIMIT = 2.0
_NAME = re.compile(r"^link(\d+)\.([A-Za-z_]+)$")


class IdentificationError(ValueError):
    """A parameter that cannot be fitted, or a log that cannot be fitted to."""


@dataclass(frozen=True)
class Parameter:
    """A fitted quantity: its name, where it sits, its starting value and bounds."""

    name: str
    link: int | None  # 0-based link, None for arm-level fields
    field: str
    start: float
    lo: float
    hi: float
    allowed: str = ""  # the registry's range in words, e.g. "> 0"

    @property
    def scale(self) -> float:
        """What the fit divides the value by: the start, or :data:`ZERO_START_SCALE` for a start at 0."""
        return self.start if self.start != 0.0 else ZERO_START_SCALE.get(self.field, 1.0)

    def check(self, value: float, option: str) -> None:
        """Refuse a value outside the field's allowed range (flexarm.schema's), naming ``option`` and the value."""
        if not (np.isfinite(value) and self.lo <= value <= self.hi):
            raise IdentificationError(f"{option} {self.name} = {value:g} is not allowed; expected "
                                      f"{self.allowed or 'a finite number'}")


def _bounds(kind: str | None, fname: str, start: float) -> tuple[float, float, str]:
    """(lo, hi, the range in words) of a field from the registry (flexarm.schema)."""
    from .. import schema

    sec = schema.section("arm.links", kind) if kind else schema.section("arm")
    try:
        key = sec.key(fname)
    except KeyError:
        return -np.inf, np.inf, ""
    rng = key.range
    if rng is None:
        return -np.inf, np.inf, ""
    lo = -np.inf if rng.lo is None else float(rng.lo)
    hi = np.inf if rng.hi is None else float(rng.hi)
    if rng.lo_open and np.isfinite(lo):
        lo = lo + 1e-9 * max(abs(start), 1.0)
    return lo, hi, rng.text() + (f" ({key.unit})" if key.unit and key.unit != "1" and rng.text() else "")


def parse_parameters(names: Sequence[str], arm, option: str = "--fit", start_required: bool = True,
                     also: str = "") -> list[Parameter]:
    """Validate ``link<i>.<field>`` / ``arm.gravity`` names against ``arm``; messages name ``option`` (the
    option or argument the names came from). ``start_required``: a fit starts from the scenario's value, which
    must then not be 0 (a sweep or a randomization sets the value itself). ``also``: the other names the caller
    takes, for the message that refuses a name (a sweep's ``initial.theta_<joint>``)."""
    out = []
    for name in names:
        name = name.strip()
        if name == "arm.gravity":
            out.append(Parameter(name, None, "gravity", float(arm.gravity), *_bounds(None, "gravity", arm.gravity)))
            continue
        m = _NAME.match(name)
        if not m:
            raise IdentificationError(f"{option} {name!r} is not allowed; expected link<i>.<field> (e.g. link2.EI)"
                                      + (f", arm.gravity or {also}" if also else " or arm.gravity"))
        i, fname = int(m.group(1)), m.group(2)
        if not 1 <= i <= arm.n_links:
            raise IdentificationError(f"{option} {name!r}: the arm has links 1..{arm.n_links}")
        link = arm.links[i - 1]
        value = getattr(link, fname, None)
        if fname == "damping_ratio" and value is None and hasattr(link, "damping_ratio"):
            value = 0.0  # no modal damping in the scenario: the fit starts from none
        if isinstance(value, tuple) and value and len(set(value)) == 1:
            value = value[0]  # one damping ratio for every mode: fitted as one number
        if fname == "damping_ratio" and isinstance(value, tuple):
            raise IdentificationError(f"{option} {name!r}: link {i}'s damping_ratio is set per mode, {list(value)}; "
                                      "fitting takes one ratio for every mode (give one number in the scenario)")
        if fname in ("modes", "type") or isinstance(value, bool) or not isinstance(value, (int, float)):
            fields = [f.name for f in dataclasses.fields(link) if isinstance(getattr(link, f.name), float)
                      or f.name == "damping_ratio"]  # (None or a tuple in the link: fitted as one number)
            raise IdentificationError(f"{option} {name!r}: link {i} has no numeric field {fname!r}; its fields are "
                                      f"{', '.join(fields)}")
        kind = "flexible" if hasattr(link, "EI") else "rigid"
        if start_required and float(value) == 0.0 and fname not in ZERO_START_SCALE:
            raise IdentificationError(f"{option} {name!r}: its value is 0 in the scenario; give a starting value > 0")
        out.append(Parameter(name, i - 1, fname, float(value), *_bounds(kind, fname, float(value))))
    if len({p.name for p in out}) != len(out):
        raise IdentificationError(f"{option} {','.join(names)!r}: a parameter is named twice")
    return out


def scenario_with(scenario, params: Sequence[Parameter], values: Sequence[float]):
    """The scenario with the parameters set to ``values`` (the arm revalidated)."""
    arm = scenario.arm
    links = list(arm.links)
    changes: dict[str, Any] = {}
    for p, v in zip(params, values):
        if p.link is None:
            changes[p.field] = float(v)
        else:
            old = getattr(links[p.link], p.field)
            value = tuple([float(v)] * len(old)) if isinstance(old, tuple) else float(v)
            links[p.link] = dataclasses.replace(links[p.link], **{p.field: value})
    arm = arm.replace(links=tuple(links), **changes)
    return dataclasses.replace(scenario, arm=arm)


#: batches of the batch-means estimate of a residual's variance inflation.
BATCHES = 20


def _inflation(r: NDArray) -> float:
    """Variance inflation of the mean of a correlated residual series, by batch means: b·Var(batch means)/Var(r)
    over :data:`BATCHES` batches of b samples (1 on average for white noise, ≫ 1 for a slowly varying error).
    It is not clipped at 1: clipping biases white noise's intervals wide (by 7 % in the coverage benchmark)."""
    b = r.size // BATCHES
    if b < 2 or np.var(r) == 0:
        return 1.0
    means = r[: b * BATCHES].reshape(BATCHES, b).mean(axis=1)
    return b * float(np.var(means, ddof=1)) / float(np.var(r))


def _frequency_start(params, base, meas, masks, names, t, encoders) -> tuple[NDArray, str | None]:
    """Scaled starting values and, when the scaling was skipped, why. A fitted EI is first scaled by
    (f_log / f_model)² of the dominant oscillation of one deflection or strain sensor — the same signal
    over the same window in the log and the model —, which puts the start in the right valley of the
    phase; a factor beyond :data:`START_FACTOR` either way means the two found different modes, and the
    start keeps the scenario's EI."""
    from .compare import dominant_mode

    x = np.ones(len(params))
    stiff = [k for k, p in enumerate(params) if p.field == "EI"]
    flex = [n for n in names if not n.startswith(("theta_", "omega_")) and n not in encoders
            and not np.allclose(base.outputs[n], base.outputs[n][0])]
    if not stiff or not flex:
        return x, None
    n = flex[0]
    m = masks[n]
    f_log, _ = dominant_mode(t[m], meas[n][m])
    f_model, _ = dominant_mode(t[m], base.outputs[n][m])
    if not (np.isfinite(f_log) and np.isfinite(f_model) and f_model > 0 and f_log > 0):
        return x, f"the frequency start was skipped: no oscillation found in {n!r}"
    factor = (f_log / f_model) ** 2
    if not 1.0 / START_FACTOR <= factor <= START_FACTOR:
        return x, (f"the frequency start was skipped: {n!r} oscillates at {f_log:.4g} Hz in the log and "
                   f"{f_model:.4g} Hz in the model, an EI factor of {factor:.3g} (beyond {1 / START_FACTOR:g}–"
                   f"{START_FACTOR:g}: different modes); the fit starts from the scenario's EI")
    x[stiff[0]] = factor  # EI starts from a value > 0: x = EI/EI₀
    return x, None


def quantization_product(J: NDArray, u: NDArray, terms: int = QUANTIZATION_TERMS) -> NDArray:
    """JᵀCJ for the rounding error of an encoder zeroed at u = 0, in units of the count h²: ``J`` (n, p) the
    rows of the encoder's samples, ``u`` (n,) its angle in counts from the zero, (θ − θ₀)/h.

    C_kj = c(0) − c(u_k) − c(u_j) + c(u_k − u_j) with c(x) = Σ_m cos(2πmx)/(2π²m²), so that
    JᵀCJ = Σ_m w_m Re(A_m A_mᴴ) with A_m = Σ_k J_k (1 − e^{2πimu_k}), w_m = 1/(2π²m²), summed over ``terms``
    terms; the rest of the series (weight 1/12 − Σ w_m) is added as its coherent part (ΣJ)(ΣJ)ᵀ and its white
    part JᵀJ."""
    J = np.asarray(J, dtype=float)
    u = np.asarray(u, dtype=float)
    m = np.arange(1, terms + 1)
    w = 1.0 / (2.0 * np.pi**2 * m**2)
    p = J.shape[1]
    out = np.zeros((p, p))
    A = np.zeros((p, terms), dtype=complex)
    for lo in range(0, u.size, 2048):
        z = 1.0 - np.exp(2j * np.pi * np.outer(np.mod(u[lo : lo + 2048], 1.0), m))
        A += J[lo : lo + 2048].T @ z
    out += (A.real * w) @ A.real.T + (A.imag * w) @ A.imag.T
    rest = 1.0 / 12.0 - float(w.sum())
    S = J.sum(axis=0)
    return out + rest * (np.outer(S, S) + J.T @ J)


def ljung_box(r: NDArray, lags: int = LJUNG_BOX_LAGS) -> float:
    """p-value of the Ljung–Box test that ``r`` is white: Q = n(n+2) Σ_{k≤lags} ρ_k²/(n − k) against χ²(lags)."""
    from scipy.stats import chi2

    r = np.asarray(r, dtype=float)
    r = r - r.mean()
    n = r.size
    lags = min(lags, n // 4)
    c0 = float(r @ r)
    if lags < 1 or c0 == 0.0:
        return float("nan")
    rho = np.array([float(r[:-k] @ r[k:]) / c0 for k in range(1, lags + 1)])
    q = n * (n + 2) * float(np.sum(rho**2 / (n - np.arange(1, lags + 1))))
    return float(chi2.sf(q, lags))


#: outputs no instrument measures (the run's energy balance): never fitted, nor compared by default
UNMEASURED = ("energy_kinetic", "energy_elastic", "energy_gravity", "energy_total", "work_in", "dissipated")


def fit_columns(log: Log, outputs) -> list[str]:
    """The log columns a fit uses: those that are outputs of the model, less its energy balance
    (:data:`UNMEASURED`), which a log written by ``flexarm simulate --csv`` holds too."""
    return [n for n in log.names if n in outputs and n not in UNMEASURED]


def _second_difference_mad(y: NDArray) -> float:
    """The median absolute deviation of the finite second differences of ``y`` (0 when there are none)."""
    d2 = np.diff(np.asarray(y, dtype=float), 2)
    d2 = d2[np.isfinite(d2)]
    return float(np.median(np.abs(d2 - np.median(d2)))) if d2.size else 0.0


def _noiseless(y: NDArray) -> bool:
    """Whether the second differences of ``y`` have no spread to estimate a noise from (MAD = 0)."""
    return _second_difference_mad(y) == 0.0


def noise_level(t: NDArray, y: NDArray, step: float = 0.0) -> float:
    """σ of a sensor's noise: a quantized encoder's step/√12, else 1.4826·MAD(Δ²y)/√6 (white noise has
    var Δ²y = 6σ²; a smooth signal sampled fast adds little to its second differences)."""
    if step > 0:
        return step / np.sqrt(12.0)
    sigma = 1.4826 * _second_difference_mad(y) / np.sqrt(6.0)
    return sigma if sigma > 0 else 1e-12 * max(float(np.ptp(y)), 1e-300)


@dataclass
class Identification:
    """Fitted parameters with their uncertainty, the residuals before and after, and the goodness of fit."""

    parameters: list[Parameter]
    values: NDArray
    stderr: NDArray
    ci95: NDArray  # (n, 2)
    correlation: NDArray
    residual_rms_before: dict[str, float]
    residual_rms_after: dict[str, float]
    noise: dict[str, float]
    success: bool
    message: str
    residual_max_after: dict[str, float] = field(default_factory=dict)  # largest |residual| after the fit
    warnings: list[str] = field(default_factory=list)
    evaluations: int = 0
    wall_time: float = 0.0
    fitted: Any = None  # the fitted scenario
    start: NDArray | None = None  # the values the fit started from (after the frequency start)
    goodness_of_fit: dict[str, Any] = field(default_factory=dict)
    interrupted: bool = False
    encoders: str | None = None  # how the quantized encoders were fitted ("crossings", "samples"; None: no encoder)

    def __repr__(self) -> str:
        vals = ", ".join(f"{p.name} = {v:.6g} [{a:.6g}, {b:.6g}]"
                         for p, v, (a, b) in zip(self.parameters, self.values, self.ci95))
        state = "interrupted" if self.interrupted else "converged" if self.success else "failed"
        return f"<Identification {state}: {vals}>"

    def _repr_html_(self) -> str:
        from ..display import html_table

        starts = self._starts()
        rows = [[p.name, v, s, a, b, s0] for p, v, s, (a, b), s0 in zip(self.parameters, self.values, self.stderr,
                                                                        self.ci95, starts)]
        rows += [[f"residual RMS {n}", self.residual_rms_before.get(n, float("nan")), "→", r, "", ""]
                 for n, r in self.residual_rms_after.items()]
        return html_table(f"Identification: {self.message}", rows,
                          ["parameter", "value", "stderr", "95 % low", "95 % high", "start"],
                          note="; ".join(self.warnings))

    def _starts(self) -> list[float]:
        return [float(v) for v in self.start] if self.start is not None else [p.start for p in self.parameters]

    def to_json(self) -> dict:
        return {
            "parameters": {p.name: {"value": float(v), "stderr": float(s), "ci95": [float(a), float(b)],
                                    "start": s0, "scenario": p.start}
                           for p, v, s, (a, b), s0 in zip(self.parameters, self.values, self.stderr, self.ci95,
                                                          self._starts())},
            "correlation": self.correlation.tolist(),
            "residual_rms": self.residual_rms_after, "residual_rms_before": self.residual_rms_before,
            "residual_max": self.residual_max_after,
            "noise": self.noise, "goodness_of_fit": self.goodness_of_fit,
            "success": self.success, "interrupted": self.interrupted, "message": self.message,
            "warnings": self.warnings, "evaluations": self.evaluations, "wall_time_s": self.wall_time,
            "encoders": self.encoders,
        }


class Crossings(NamedTuple):
    """Where a quantized encoder's reading changes: the samples k at which it reads another count than at k − 1 (both
    read), the count midway, (c_{k−1} + c_k)/2, and the change of count, c_k − c_{k−1} (counts from its first read
    sample ``first``); ``read``, the samples it read."""

    k: NDArray
    centre: NDArray
    change: NDArray
    first: int
    read: NDArray


def cut_crossings(cr: Crossings, k: int) -> Crossings:
    """The crossings before the output time k (a stage's window)."""
    sel = cr.k < k
    return cr._replace(k=cr.k[sel], centre=cr.centre[sel], change=cr.change[sel])


def encoder_crossings(y: NDArray, mask: NDArray, step: float) -> Crossings:
    """The :class:`Crossings` of an encoder's reading ``y`` (rad, on a grid of ``step``), read where ``mask``."""
    mask = np.asarray(mask, dtype=bool)
    read = np.flatnonzero(mask)
    if read.size == 0:
        return Crossings(np.zeros(0, np.int64), np.zeros(0), np.zeros(0), 0, mask)
    first = int(read[0])
    c = np.zeros(y.size)
    c[mask] = np.round((y[mask] - y[first]) / step)
    k = np.flatnonzero(mask[1:] & mask[:-1] & (c[1:] != c[:-1])) + 1
    return Crossings(k, 0.5 * (c[k - 1] + c[k]), c[k] - c[k - 1], first, mask)


def _interval_counts(theta: NDArray, cr: Crossings, step: float) -> tuple[NDArray, NDArray]:
    """The model's angle over each crossing's sample interval, in counts from the first read sample: the mean of its
    two ends, (u_{k−1} + u_k)/2, and its change, u_k − u_{k−1}."""
    if cr.k.size == 0:  # (also an encoder first read after the end of a stage's window)
        return np.zeros(0), np.zeros(0)
    u0, u1 = (theta[cr.k - 1] - theta[cr.first]) / step, (theta[cr.k] - theta[cr.first]) / step
    return 0.5 * (u0 + u1), u1 - u0


def window_widths(du: NDArray, change: NDArray) -> NDArray:
    """The windows 1 − |Δu − Δc| of :func:`crossing_widths` from the model's changes Δu and the changes of count Δc:
    at least :data:`CROSSING_FLOOR`, and a whole count where the model's change contradicts the count's (an empty
    window, moving the other way or too far: the model there is no guide to how precisely the crossing places the
    angle)."""
    w = 1.0 - np.abs(du - change)
    return np.where(w > 0.0, np.maximum(w, CROSSING_FLOOR), 1.0)


def crossing_widths(theta: NDArray, cr: Crossings, step: float) -> NDArray:
    """The width (counts) of the window that holds the mean of the angle's two ends at each crossing, given its
    change Δu there: each end reads its own count, so that mean is within ±(1 − |Δu − Δc|)/2 of the count midway
    (:func:`window_widths`)."""
    _, du = _interval_counts(theta, cr, step)
    return window_widths(du, cr.change)


def crossing_residuals(theta: NDArray, cr: Crossings, step: float, widths: NDArray,
                       phase: float | None = None) -> NDArray:
    """The weighted residuals of an encoder at its crossings (module notes): (ū − centre + φ)/σ, with ū the mean of
    the angle's two ends in counts, σ = width/√12, and the grid's phase φ (counts, in [−½, ½)) given, or else the
    weighted mean that fits them best (profiled out)."""
    if cr.k.size == 0:
        return np.zeros(0)
    u, _ = _interval_counts(theta, cr, step)
    d = u - cr.centre
    sd = widths / np.sqrt(12.0)
    w = 1.0 / sd**2
    phi = float(np.sum(-d * w) / np.sum(w)) if phase is None else float(phase)
    return (d + phi) / sd


def identify(scenario, log: Log, fit: Sequence[str], sensors: Sequence[str] | None = None,
             noise: Mapping[str, float] | None = None, offset: float = 0.0, rtol: float = 1e-9,
             max_evaluations: int = 200, progress: bool = False, encoders: str = "samples",
             encoder_noise: str = "quantized") -> Identification:
    """Fit the parameters ``fit`` of ``scenario`` to ``log`` (weighted least squares, uncertainties from J).

    ``encoders``: how quantized encoders enter the fit, "samples" (every sample against the model's unquantized
    angle, σ = h/√12) or "crossings" (at the instants their counts change, module notes: far more precise where the
    joints keep moving, but its intervals are not honest on every motion; a log not sampled at the model's output
    times falls back to samples, with a warning).

    ``encoder_noise``: with ``encoders="samples"``, the error model of quantized encoders in the covariance,
    "quantized" (the rounding error's own covariance, module notes) or "white" (white noise of variance h²/12
    with its batch-means inflation, as for the other sensors: the textbook assumption, kept to compare; its
    intervals are too narrow, docs/measurements.md). The fitted values do not depend on it.

    ``progress``: a line with the simulations so far and the cost every few seconds (on the ``flexarm``
    logger, or stderr). Ctrl-C stops the fit and returns the best point so far, marked ``interrupted`` (no
    intervals)."""
    from scipy.optimize import least_squares
    from scipy.stats import t as student

    from ..simulation.monitor import LINE_EVERY, progress_line

    if encoder_noise not in ENCODER_NOISE:
        raise IdentificationError(f"encoder_noise = {encoder_noise!r} is not allowed; expected one of "
                                  f"{', '.join(ENCODER_NOISE)}")
    if encoders not in ENCODER_FITS:
        raise IdentificationError(f"encoders = {encoders!r} is not allowed; expected one of {', '.join(ENCODER_FITS)}")
    params = parse_parameters(fit, scenario.arm)
    if not params:
        raise IdentificationError("--fit: name at least one parameter, e.g. link2.EI")
    base = scenario.run()
    names = [n for n in sensors if n in base.outputs] if sensors else fit_columns(log, base.outputs)
    if not names:
        raise IdentificationError(f"{log.path}: no column matches an output of the model")
    t = base.t
    kinds = {c: s for s in scenario.sensors for c in s.columns}
    steps = {n: 2 * np.pi / kinds[n].counts_per_rev for n in names
             if n in kinds and kinds[n].type == "encoder" and kinds[n].counts_per_rev}
    # a column without noise to estimate (constant, or exact to round-off over most of the log, as a simulated
    # torque pulse or a zero energy) would get a σ at round-off and swamp the fit: it is left out unless --noise
    # gives its σ
    silent = [n for n in names if not (noise and n in noise) and n not in steps and _noiseless(log.columns[n])]
    names = [n for n in names if n not in silent]
    if not names:
        raise IdentificationError(f"{log.path}: the columns {', '.join(silent)} have no noise to estimate (constant, "
                                  "or exact to round-off); give their noise with --noise name=σ")
    meas, masks = log.resample(t, names, offset)  # (refuses a column that covers too little of the run)
    sigma = {}
    for n in names:
        sigma[n] = float(noise[n]) if noise and n in noise else noise_level(log.t, log.columns[n], steps.get(n, 0.0))
    # an encoder is fitted against the model's unquantized angle: a quantized model output is piecewise
    # constant in the parameters, and has no useful derivative
    model_name = {n: f"theta_{kinds[n].joint}" if n in kinds and kinds[n].type == "encoder" else n for n in names}
    # quantized encoders at their crossings: where each reading changes, on the log's own samples
    on_samples = _on_model_times(log, t, offset, masks, names)
    fallback = encoders == "crossings" and bool(steps) and not on_samples
    cross = ({n: encoder_crossings(*_read_at(log, t, offset, masks, n), steps[n]) for n in steps}
             if encoders == "crossings" and on_samples else {})
    widths: dict[str, NDArray] = {}

    def joint_angle(res, n):
        return np.asarray(res.theta[kinds[n].joint - 1])

    def set_widths(res):
        """Each crossing's window from the run ``res``, held while a stage searches (so that the weights do not
        move with the parameters)."""
        for n, cr in cross.items():
            widths[n] = crossing_widths(joint_angle(res, n), cut_crossings(cr, res.t.size), steps[n])

    def sizes(k):
        return sum(int(np.count_nonzero(cross[n].k < k)) if n in cross else int(masks[n][:k].sum()) for n in names)

    if sizes(t.size) == 0:
        raise IdentificationError(f"{log.path}: nothing to fit to: the counts of {', '.join(cross)} never change in "
                                  "the log, and no other sensor is fitted (--encoders samples fits their samples)")
    # the fit's variables: p = b + x p0, x = 1 at the start (p0 = the start, b = 0; for a start at 0, p0 its scale,
    # b = −p0), so that the search's relative difference steps never vanish
    p0 = np.array([p.scale for p in params])
    b = np.array([p.start for p in params]) - p0
    lo = (np.array([p.lo for p in params]) - b) / p0
    hi = (np.array([p.hi for p in params]) - b) / p0
    lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
    count = [0]
    best: dict[str, Any] = {"cost": np.inf, "x": None}
    clock = {"start": time.perf_counter(), "line": -np.inf}

    def simulate_at(x, tight=False, k=t.size):
        """The run at x, over the first ``k`` output times."""
        sc = scenario_with(scenario, params, b + x * p0)
        tol = rtol * SENSITIVITY_RTOL if tight else rtol
        sim = dataclasses.replace(sc.simulation, rtol=tol, atol=tol * 1e-3)
        if k < t.size:  # the same output grid, cut: t_start + dt_output * (0 … k − 1)
            sim = dataclasses.replace(sim, t_end=float(t[k - 1]))
        count[0] += 1
        return dataclasses.replace(sc, simulation=sim).run()

    window = [t.size]  # the search fits the samples at the first window[0] output times (runs end there)

    def run_at(x, tight=False, k=t.size):
        """The run at x over the first ``k`` output times; raises when it fails."""
        try:
            res = simulate_at(x, tight, k)
        except ValueError as exc:
            raise IdentificationError(f"the simulation at {_point(params, b + x * p0)} failed: {exc}") from None
        if not res.success or res.t.size != k:
            raise IdentificationError(f"the simulation at {_point(params, b + x * p0)} failed: {res.message}")
        return res

    def sensor_residuals(x, tight=False, k=t.size):
        """The weighted residuals per sensor over the first ``k`` output times, and the run; raises when the run
        fails."""
        res = run_at(x, tight, k)
        parts = {}
        for n in names:
            if n in cross:
                cut = cut_crossings(cross[n], k)
                parts[n] = crossing_residuals(joint_angle(res, n), cut, steps[n], widths[n][: cut.k.size])
            else:
                parts[n] = sample_residuals(res, n, k)
        return parts, res

    def sample_residuals(res, n, k=t.size):
        """The weighted residual of sensor n at each of its samples (an encoder against the unquantized angle)."""
        return (res.outputs[model_name[n]][masks[n][:k]] - meas[n][:k][masks[n][:k]]) / sigma[n]

    def residuals(x):
        """The search's residuals: those of the samples in the window, or 1e6 each where the run fails."""
        k = window[0]
        try:
            parts, run = sensor_residuals(x, k=k)
        except IdentificationError:
            return np.full(sizes(k), 1e6)
        r = np.concatenate([parts[n] for n in names])
        cost = 0.5 * float(r @ r)
        if cost < best["cost"]:
            best.update(cost=cost, x=np.array(x, dtype=float), parts=parts if k == t.size else None,
                        run=run if k == t.size else None)
        now = time.perf_counter()
        if progress and now - clock["line"] >= LINE_EVERY:
            clock["line"] = now
            progress_line(f"fitting {', '.join(p.name for p in params)}: {count[0]} simulations, cost {cost:.6g}, "
                          f"{now - clock['start']:.0f} s elapsed")
        return r

    def rms(parts):
        return {n: float(np.sqrt(np.mean((parts[n] * sigma[n]) ** 2))) for n in names}

    start = time.perf_counter()
    set_widths(base)
    first = sensor_residuals(np.ones(len(params)))[1]
    before = rms({n: sample_residuals(first, n) for n in names})
    x, start_note = _frequency_start(params, base, meas, masks, names, t, set(steps))
    x0 = np.clip(x, lo, hi)
    warnings = [start_note] if start_note else []
    if fallback:
        warnings.append(f"the encoders {', '.join(steps)} are fitted sample by sample: the log's samples are not the "
                        "model's output times, so the instants their counts change are not known (set the "
                        "scenario's dt_output to the log's sampling)")
    if silent:
        warnings.append(f"left out of the fit, having no noise to estimate (constant, or exact to round-off): "
                        f"{', '.join(silent)}; give --noise name=σ to fit them")
    # a long log of a lightly damped arm makes the cost oscillate in the frequency (the phase slips a cycle
    # per cycles of error): fit the first quarter of the log first (its runs end there), then all of it
    duration = float(t[-1] - t[0])
    interrupted = False
    sol = None
    try:
        # with crossings, the windows are taken at each stage's start, and once more at the solution, from which the
        # search runs again (the windows move the optimum a little)
        for fraction in (0.25, 1.0) + ((1.0,) if cross else ()):
            window[0] = max(2, int(np.count_nonzero(t - t[0] <= fraction * duration))) if fraction < 1.0 else t.size
            x = np.clip(x, lo, hi)
            if cross:
                set_widths(run_at(x, k=window[0]))
            best.update(cost=np.inf, x=None, parts=None, run=None)
            sol = least_squares(residuals, x, bounds=(lo, hi), x_scale="jac", diff_step=1e-5,
                                max_nfev=max_evaluations, method="trf", ftol=1e-12, xtol=SEARCH_XTOL, gtol=1e-12)
            x = sol.x
    except KeyboardInterrupt:
        interrupted = True
        x = best["x"] if best["x"] is not None else x
    n = len(params)
    searched = not interrupted  # the search ended by itself: a Ctrl-C from here on keeps its point
    try:
        if cross:  # the crossings' windows at the fitted point, for its residuals and intervals
            set_widths(run_at(x))
        parts, run = sensor_residuals(x)
    except KeyboardInterrupt:  # the search's best point over the whole log, with its residuals
        if best.get("parts") is None:
            raise
        x, parts, run, interrupted = best["x"], best["parts"], best["run"], True
    samples = {k: sample_residuals(run, k) for k in names}
    after = rms(samples)
    largest = {n: float(np.max(np.abs(r * sigma[n]))) if r.size else float("nan") for n, r in samples.items()}
    values = b + x * p0
    m = sum(parts[k].size for k in names)
    q = float(student.ppf(0.975, max(m - n, 1)))  # (with quantized encoders the intervals are the draws' quantiles)
    draws = None
    if not interrupted:
        def tight(y):
            """The weighted residuals at y, then each crossing encoder's angle (counts) at its read samples."""
            fit_parts, res_y = sensor_residuals(y, tight=True)
            return np.concatenate(list(fit_parts.values())
                                  + [joint_angle(res_y, k)[cross[k].read] / steps[k] for k in cross])

        try:
            Jall = _central_jacobian(tight, x, lo, hi, rtol * SENSITIVITY_RTOL)
            J = Jall[:m]
            known, at = {}, m
            for k, cr in cross.items():  # the fitted angle, its sensitivities, the pairs of neighbouring samples
                angle = joint_angle(run, k)
                u = (angle[cr.read] - angle[cr.first]) / steps[k]
                known[k] = (u, np.diff(np.flatnonzero(cr.read)) == 1, Jall[at : at + u.size])
                at += u.size
            angles = {k: (run.outputs[model_name[k]][masks[k]] - run.outputs[model_name[k]][0]) / steps[k]
                      for k in steps}
            quantized = {k: v for k, v in steps.items() if k not in cross} if encoder_noise == "quantized" else {}
            cov_rel, draws, more = _covariance(J, parts, names, quantized, sigma, angles, m, n,
                                               labels=[p.name for p in params], known=known)
        except KeyboardInterrupt:
            interrupted, draws = True, None
    if interrupted:
        stderr = np.full(n, np.nan)
        corr = np.full((n, n), np.nan)
        message = (f"interrupted after {count[0]} simulations, while the intervals were computed: the point the "
                   f"search ended at ({sol.message}), without intervals" if searched else
                   f"interrupted after {count[0]} simulations: the best point so far, without intervals")
        success = False
    else:
        warnings += more
        cov = cov_rel * np.outer(p0, p0)
        stderr = np.sqrt(np.abs(np.diag(cov)))
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cov / np.outer(stderr, stderr)
        message, success = str(sol.message), bool(sol.success)
    ci = np.column_stack([values - q * stderr, values + q * stderr])
    if not interrupted and draws is not None:  # x = x̂ − δ: the interval between the error's quantiles
        lo_q, hi_q = np.quantile(draws, [0.025, 0.975], axis=0)
        ci = np.column_stack([values - hi_q * p0, values - lo_q * p0])
    bounds = np.array([[p.lo, p.hi] for p in params], dtype=float)
    with np.errstate(invalid="ignore"):
        cut = [params[i].name for i in range(n) if np.isfinite(ci[i]).all()
               and (ci[i, 0] < bounds[i, 0] or ci[i, 1] > bounds[i, 1])]
    ci = np.clip(ci, bounds[:, :1], bounds[:, 1:])  # an interval past a field's allowed range ends at its bound
    if cut:
        warnings.append(f"the 95 % interval of {', '.join(cut)} reached past the field's allowed range and ends at "
                        "its bound there (a linearized interval that wide says little)")
    for i in range(n):
        for j in range(i + 1, n):
            if abs(corr[i, j]) > CORRELATION_LIMIT:
                warnings.append(f"{params[i].name} and {params[j].name} are not identifiable separately from these "
                                f"data: correlation {corr[i, j]:+.3f}")
        if 0.5 * (ci[i, 1] - ci[i, 0]) > abs(values[i]):
            warnings.append(f"{params[i].name} is poorly determined: its 95 % interval is wider than its value")
    gof, more = _goodness_of_fit(parts, names, steps, sigma, n, on_samples, samples, set(cross))
    warnings += more
    wall = time.perf_counter() - start
    return Identification(parameters=params, values=values, stderr=stderr, ci95=ci, correlation=corr,
                          residual_rms_before=before, residual_rms_after=after, residual_max_after=largest,
                          noise=sigma, success=success, message=message, warnings=warnings, evaluations=count[0],
                          wall_time=wall, fitted=scenario_with(scenario, params, values), start=b + x0 * p0,
                          goodness_of_fit=gof, interrupted=interrupted,
                          encoders=("crossings" if cross else "samples") if steps else None)


def _point(params, values) -> str:
    return ", ".join(f"{p.name} = {v:.6g}" for p, v in zip(params, values))


def _central_jacobian(r, x, lo, hi, rtol):
    """J (m, p) of the weighted residuals ``r(x)``, simulated at ``rtol``, by central differences with the step
    rtol^(1/3) of each scaled parameter (second-order one-sided differences against a bound)."""
    h = rtol ** (1.0 / 3.0) * np.maximum(np.abs(x), 1.0)
    r0 = None if np.all((x - h >= lo) & (x + h <= hi)) else r(x)
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h[i]
        if x[i] - h[i] >= lo[i] and x[i] + h[i] <= hi[i]:
            cols.append((r(x + e) - r(x - e)) / (2 * h[i]))
        elif x[i] + 2 * h[i] <= hi[i]:
            cols.append((-3 * r0 + 4 * r(x + e) - r(x + 2 * e)) / (2 * h[i]))
        else:
            cols.append((3 * r0 - 4 * r(x - e) + r(x - 2 * e)) / (2 * h[i]))
    return np.column_stack(cols)


def _crossing_draws(u: NDArray, pairs: NDArray, Ju: NDArray, H: NDArray, draws: int, rng) -> NDArray:
    """The linearized estimator's error −H J_Vᵀ r_V that an encoder fitted at its crossings gives, for ``draws`` phases
    V of its grid: the fitted angle ``u`` (counts from its first read sample, at its read samples; ``pairs`` marks the
    neighbours one sample apart) rounded at V, its crossings, windows and profiled residuals found as the fit finds
    them, and J_V their rows from the angle's sensitivities ``Ju`` (samples × parameters)."""
    ubar, du = 0.5 * (u[:-1] + u[1:]), np.diff(u)
    Jb = 0.5 * (Ju[:-1] + Ju[1:])
    out = np.zeros((draws, H.shape[0]))
    batch = int(max(10, min(500, 4_000_000 // max(u.size, 1))))
    for lo in range(0, draws, batch):
        V = rng.uniform(-0.5, 0.5, (min(batch, draws - lo), 1))
        c = np.round(u + V) - np.round(u[0] + V)
        dc = np.diff(c, axis=1)
        T = (dc != 0.0) & pairs
        sd = window_widths(du, dc) / np.sqrt(12.0)
        W = np.where(T, 1.0 / sd**2, 0.0)
        d = ubar - 0.5 * (c[:, :-1] + c[:, 1:])
        tot = W.sum(axis=1, keepdims=True)
        phi = -np.divide((W * d).sum(axis=1, keepdims=True), tot, out=np.zeros_like(tot), where=tot > 0)
        a = W * (d + phi)  # r/σ at the crossings; Σ a = 0, so the phase's own sensitivity drops out of J_Vᵀ r_V
        out[lo : lo + V.shape[0]] = -(a @ Jb) @ H
    return out


def _covariance(J, parts, names, steps, sigma, angles, m, n, labels=None, known=None):
    """The sandwich H M H of the scaled parameters (module notes); with quantized encoders fitted sample by sample
    (``steps``) or at their crossings (``known``: name → the fitted angle in counts at its read samples, the pairs of
    neighbouring samples, the angle's sensitivities), also :data:`ERROR_DRAWS` draws of the linearized estimator's
    error H Jᵀε over the encoders' phases and the other sensors' Gaussian noise (None without encoders); and
    warnings. An encoder at its crossings adds the covariance of its draws, times the mean square of its residuals
    where that is over 1 (a model error)."""
    known = known or {}
    rows = np.cumsum([0] + [parts[k].size for k in names])
    # a parameter the data do not see (its column of J zero) gets no interval; the others theirs, it held fixed
    norms = np.linalg.norm(J, axis=0)
    seen = norms > 1e-12 * max(float(np.max(norms)), 1e-300)
    if not np.all(seen) and np.any(seen):
        cov, draws, more = _covariance(J[:, seen], parts, names, steps, sigma, angles, m, int(seen.sum()),
                                       known={k: (u, ok, Ju[:, seen]) for k, (u, ok, Ju) in known.items()})
        full = np.full((n, n), np.inf)
        full[np.ix_(seen, seen)] = cov
        if draws is not None:
            wide = np.full((draws.shape[0], n), np.nan)
            wide[:, seen] = draws
            draws = wide
        blind = ", ".join(labels[i] for i in np.flatnonzero(~seen)) if labels else f"{int((~seen).sum())} parameters"
        return full, draws, more + [f"{blind}: no effect on these data (the sensitivity is zero), so no interval; the "
                                    "others' intervals hold it fixed"]
    try:
        H = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return (np.full((n, n), np.inf), None,
                ["the Jacobian is singular: the parameters cannot be separated by these data"])
    quantized, white_meat = np.zeros((n, n)), np.zeros((n, n))
    white = 0
    rng = np.random.default_rng(0)  # the same intervals for the same fit
    draws = np.zeros((ERROR_DRAWS, n)) if (steps or known) else None
    crossing_cov = np.zeros((n, n))
    for k, name in enumerate(names):
        Jk = J[rows[k] : rows[k + 1]]
        if name in steps:  # the rounding error's own covariance: e = h(...), r = e/σ
            quantized += (steps[name] / sigma[name]) ** 2 * quantization_product(Jk, angles[name])
            u = angles[name]
            for lo in range(0, ERROR_DRAWS, 500):  # ε = e/σ for each phase V, projected: H Jₖᵀ ε
                V = rng.uniform(-0.5, 0.5, (min(500, ERROR_DRAWS - lo), 1))
                s0 = V - np.round(V)
                e = steps[name] * (s0 - ((u + V) - np.round(u + V)))
                draws[lo : lo + V.shape[0]] += (e / sigma[name]) @ Jk @ H
        elif name in known:
            r = parts[name]
            if r.size:
                u, pairs, Ju = known[name]
                d = _crossing_draws(u, pairs, Ju, H, ERROR_DRAWS, rng) * np.sqrt(max(1.0, float(np.mean(r**2))))
                draws += d
                crossing_cov += d.T @ d / ERROR_DRAWS
        else:
            r = parts[name]
            white_meat += _inflation(r) * float(np.mean(r**2)) * (Jk.T @ Jk)
            white += r.size
    dof = white / max(white - n * white / m, 1.0) if white else 1.0  # the white sensors' variance estimate
    white_cov = H @ white_meat @ H * dof
    if draws is not None and white:
        w, v = np.linalg.eigh(0.5 * (white_cov + white_cov.T))
        draws += (rng.standard_normal((ERROR_DRAWS, n)) * np.sqrt(np.clip(w, 0.0, None))) @ v.T
    return H @ quantized @ H + crossing_cov + white_cov, draws, []


def _nearest_sample(log, t, offset) -> tuple[NDArray, NDArray]:
    """The index of the log's sample nearest each model time t (log time = model time + offset), and its distance."""
    tl = log.t - offset
    k = np.clip(np.searchsorted(tl, t), 0, tl.size - 1)
    k = np.where((k > 0) & (np.abs(tl[np.maximum(k - 1, 0)] - t) < np.abs(tl[k] - t)), k - 1, k)
    return k, np.abs(tl[k] - t)


def _read_at(log, t, offset, masks, name) -> tuple[NDArray, NDArray]:
    """A column's own samples at the model's times t (a log on those times) and where it was read there: not a
    missing sample, which the resampled column fills in between its neighbours (an encoder count never read)."""
    y = np.asarray(log.columns[name], dtype=float)[_nearest_sample(log, t, offset)[0]]
    return y, masks[name] & np.isfinite(y)


def _on_model_times(log, t, offset, masks, names) -> bool:
    """Whether the log's samples are the model's output times (no interpolation between samples)."""
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    return all(not np.any(_nearest_sample(log, t[masks[n]], offset)[1] > 1e-6 * dt) for n in names)


def _goodness_of_fit(parts, names, steps, sigma, n, on_samples, samples,
                     crossings=frozenset()) -> tuple[dict, list[str]]:
    """χ²/dof per sensor and in all, the Ljung–Box p-value of each white-noise sensor, and the warning naming
    the sensors whose residuals the model does not explain (module notes). ``parts`` are the fit's weighted
    residuals, ``samples`` each sensor's at its samples (the same but for the encoders in ``crossings``)."""
    from scipy.stats import chi2 as chi2_dist

    m = sum(parts[k].size for k in names)
    out: dict[str, Any] = {"sensors": {}}
    bad = []
    total = 0.0
    for name in names:
        r = parts[name]
        dof = max(r.size - n * r.size / m - (name in crossings), 1.0)
        chi2 = float(r @ r) / dof
        total += float(r @ r)
        entry: dict[str, Any] = {"chi2_per_dof": chi2, "samples": int(samples[name].size)}
        if name in steps:
            counts = np.abs(samples[name] * sigma[name]) / steps[name]
            beyond = float(np.mean(counts > ENCODER_COUNTS_LIMIT))
            entry.update(noise="crossings" if name in crossings else "quantized",
                         largest_counts=float(counts.max()) if counts.size else 0.0,
                         beyond_count_limit=beyond, ljung_box_p=None)
            why = []
            if beyond > 0.01:
                why.append(f"misses its reading by more than {ENCODER_COUNTS_LIMIT:g} counts at "
                           f"{100 * beyond:.1f} % of the samples")
            if name in crossings:
                entry["crossings"] = int(r.size)
                p_chi2 = float(chi2_dist.sf(float(r @ r), dof)) if r.size > 1 else 1.0
                entry["chi2_p"] = p_chi2
                if p_chi2 < CROSSING_LEVEL:
                    why.append(f"χ²/dof {chi2:.3g} at its {r.size} crossings, p = {p_chi2:.2g}")
            if why:
                bad.append(f"{name} ({'; '.join(why)})")
        else:
            p = ljung_box(r) if on_samples else float("nan")
            entry.update(noise="white", ljung_box_p=p if np.isfinite(p) else None)
            why = []
            if chi2 > CHI2_LIMIT:
                why.append(f"χ²/dof {chi2:.3g}")
            if np.isfinite(p) and p < WHITENESS_LEVEL:
                why.append(f"whiteness rejected, Ljung–Box p = {p:.2g}")
            if why:
                bad.append(f"{name} ({'; '.join(why)})")
        out["sensors"][name] = entry
    out["chi2_per_dof"] = total / max(m - n - sum(1 for k in crossings if parts[k].size), 1)
    if not on_samples:
        out["whiteness"] = "not tested: the log was interpolated onto the model's output times"
    warnings = []
    if bad:
        warnings.append("the model does not explain the residuals of " + ", ".join(bad) +
                        ": a model error remains, and the intervals, which assume the noise alone, are not to be "
                        "trusted")
    return out, warnings


def _supported(value: float, lo: float, hi: float) -> tuple[str, str, str]:
    """``value`` and its interval [lo, hi] written to the digits the interval supports: its half-width to two
    significant digits, the value to the same decimal place (all of ``repr`` when the interval is not finite)."""
    half = 0.5 * (hi - lo)
    if not (math.isfinite(half) and half > 0.0 and math.isfinite(value)):
        return repr(float(value)), repr(float(lo)), repr(float(hi))
    place = math.floor(math.log10(half)) - 1  # the decimal place of the half-width's second digit

    def fmt(x: float) -> str:
        if x == 0.0:
            return "0.0"
        sig = max(1, math.floor(math.log10(abs(x))) - place + 1)
        text = f"{x:.{sig}g}"
        return text if any(c in text for c in ".e") else text + ".0"  # a TOML float

    return fmt(value), fmt(lo), fmt(hi)


def write_fitted(source_text: str, params: Sequence[Parameter], values: Sequence[float],
                 ci95: Sequence[Sequence[float]] | None = None, note: str | None = None) -> str:
    """The scenario file's text with the fitted values written in, every digit (the file reproduces the fit); a
    missing key is added. With ``ci95`` the line's comment gives the 95 % interval, to the digits it supports (the
    line's own comment after it); ``note`` (a ``# …`` comment) takes that place otherwise."""
    lines = source_text.splitlines()
    header = re.compile(r"^\s*\[")
    for p, v in zip(params, values):
        if p.link is None:
            starts = [i for i, ln in enumerate(lines) if ln.strip() == "[arm]"]
        else:
            starts = [i for i, ln in enumerate(lines) if ln.strip().startswith("[[arm.links]]")]
            starts = starts[p.link : p.link + 1]
        if not starts:
            raise IdentificationError(f"the scenario text has no table for {p.name}")
        i = starts[0]
        end = next((k for k in range(i + 1, len(lines)) if header.match(lines[k])), len(lines))
        key = re.compile(rf"^(\s*){re.escape(p.field)}\s*=\s*[^#]*?(\s*#.*)?$")
        if ci95 is not None:  # the value in full: rounded to its own interval, a correlated pair (EI and payload)
            lo, hi = (float(x) for x in ci95[list(params).index(p)])  # would leave the fit's point
            _, a, b = _supported(float(v), lo, hi)
            text, comment = f"{p.field} = {float(v)!r}", f"# fitted; 95 % interval [{a}, {b}]"
        else:
            text, comment = f"{p.field} = {float(v)!r}", note
        for k in range(i + 1, end):
            m = key.match(lines[k])
            if m:
                was = m.group(2).strip().lstrip("#").strip() if m.group(2) else ""  # the line's own note, kept
                kept = f"{comment}; {was}" if comment and was else comment or (f"# {was}" if was else "")
                lines[k] = f"{m.group(1)}{text}{'  ' + kept if kept else ''}"
                break
        else:
            lines.insert(i + 1, text + "  " + (comment or "# fitted"))
    return "\n".join(lines) + "\n"
