"""Identification of a scenario's uncertain parameters from a log, with honest uncertainties.

Parameters are named ``link<i>.<field>`` (1-based link, any numeric field of the link: ``EI``,
``mass_per_length``, ``tip_mass``, ``kelvin_voigt``, ``joint_damping``, …) or ``arm.gravity``; their
bounds are the ranges the scenario schema documents for them (:mod:`flexarm.schema`).

The start is the scenario's values, with a fitted EI first scaled to match the log's first
oscillation frequency; the fit then runs on the first quarter of the log and then on all of it.

The fit is weighted least squares over every sensor of the log, residual (ŷ − y)/σ with σ the sensor's
noise level (given, or estimated from the log: the robust spread of its second differences, or a half
count for a quantized encoder), solved by ``scipy.optimize.least_squares`` in relative parameters
p/p₀. The sensitivities are central differences of whole simulations at tight tolerance: each
parameter changes the modes themselves, which no complex step can pass through.

Uncertainty, from the Jacobian J at the solution: the sandwich covariance
(JᵀJ)⁻¹ [Σ_k f_k s_k² J_kᵀJ_k] (JᵀJ)⁻¹ over the sensors k, with s_k² the variance of sensor k's weighted
residuals and f_k their variance inflation by batch means (20 batches). A residual that is white noise
(f = 1, s² = 1) gives the textbook s²(JᵀJ)⁻¹; a smooth model error — the usual case against a real arm
or another code — has f ≫ 1 and widens the intervals as it should. Then standard errors, 95 %
intervals value ± t₀.₉₇₅ σ, and the correlation matrix.
A pair with |correlation| > 0.95, or a parameter whose interval is wider than its value, is reported
as not identifiable from these data.
"""

from __future__ import annotations

import dataclasses
import math
import re
import time
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from .logs import Log

__all__ = ["Parameter", "Identification", "identify", "parse_parameters", "scenario_with", "noise_level",
           "IdentificationError", "CORRELATION_LIMIT"]

#: |correlation| above which two parameters are reported as not separable.
CORRELATION_LIMIT = 0.95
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
        rng = sec.key(fname).range
    except KeyError:
        return -np.inf, np.inf, ""
    if rng is None:
        return -np.inf, np.inf, ""
    lo = -np.inf if rng.lo is None else float(rng.lo)
    hi = np.inf if rng.hi is None else float(rng.hi)
    if rng.lo_open and np.isfinite(lo):
        lo = lo + 1e-9 * max(abs(start), 1.0)
    return lo, hi, rng.text()


def parse_parameters(names: Sequence[str], arm, option: str = "--fit", start_required: bool = True) -> list[Parameter]:
    """Validate ``link<i>.<field>`` / ``arm.gravity`` names against ``arm``; messages name ``option`` (the
    option or argument the names came from). ``start_required``: a fit starts from the scenario's value, which
    must then not be 0 (a sweep or a randomization sets the value itself)."""
    out = []
    for name in names:
        name = name.strip()
        if name == "arm.gravity":
            out.append(Parameter(name, None, "gravity", float(arm.gravity), *_bounds(None, "gravity", arm.gravity)))
            continue
        m = _NAME.match(name)
        if not m:
            raise IdentificationError(f"{option} {name!r} is not allowed; expected link<i>.<field> (e.g. link2.EI) or "
                                      "arm.gravity")
        i, fname = int(m.group(1)), m.group(2)
        if not 1 <= i <= arm.n_links:
            raise IdentificationError(f"{option} {name!r}: the arm has links 1..{arm.n_links}")
        link = arm.links[i - 1]
        value = getattr(link, fname, None)
        if isinstance(value, tuple) and value and len(set(value)) == 1:
            value = value[0]  # one damping ratio for every mode: fitted as one number
        if fname in ("modes", "type") or isinstance(value, bool) or not isinstance(value, (int, float)):
            fields = [f.name for f in dataclasses.fields(link) if isinstance(getattr(link, f.name), float)]
            raise IdentificationError(f"{option} {name!r}: link {i} has no numeric field {fname!r}; its fields are "
                                      f"{', '.join(fields)}")
        kind = "flexible" if hasattr(link, "EI") else "rigid"
        if start_required and float(value) == 0.0 and fname not in ("gravity",):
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
    over :data:`BATCHES` batches of b samples (1 for white noise, ≫ 1 for a slowly varying error)."""
    b = r.size // BATCHES
    if b < 2 or np.var(r) == 0:
        return 1.0
    means = r[: b * BATCHES].reshape(BATCHES, b).mean(axis=1)
    return max(1.0, b * float(np.var(means, ddof=1)) / float(np.var(r)))


def _frequency_start(params, base, meas, masks, names, t) -> NDArray:
    """Relative starting values: a fitted EI is first scaled by (f_log / f_model)² of the first oscillation
    seen by a deflection or strain sensor, which puts the start in the right valley of the phase."""
    from .compare import dominant_mode

    x = np.ones(len(params))
    stiff = [k for k, p in enumerate(params) if p.field == "EI"]
    flex = [n for n in names if not n.startswith(("theta_", "omega_", "enc"))]
    if not stiff or not flex:
        return x
    n = flex[0]
    m = masks[n]
    f_log, _ = dominant_mode(t[m], meas[n][m])
    f_model, _ = dominant_mode(t[m], base.outputs[n][m])
    if np.isfinite(f_log) and np.isfinite(f_model) and f_model > 0:
        x[stiff[0]] = (f_log / f_model) ** 2
    return x


def noise_level(t: NDArray, y: NDArray, step: float = 0.0) -> float:
    """σ of a sensor's noise: a quantized encoder's step/√12, else 1.4826·MAD(Δ²y)/√6 (white noise has
    var Δ²y = 6σ²; a smooth signal sampled fast adds little to its second differences)."""
    if step > 0:
        return step / np.sqrt(12.0)
    d2 = np.diff(np.asarray(y, dtype=float), 2)
    d2 = d2[np.isfinite(d2)]
    sigma = 1.4826 * float(np.median(np.abs(d2 - np.median(d2)))) / np.sqrt(6.0)
    return sigma if sigma > 0 else 1e-12 * max(float(np.ptp(y)), 1e-300)


@dataclass
class Identification:
    """Fitted parameters with their uncertainty, and the residuals before and after."""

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

    def __repr__(self) -> str:
        vals = ", ".join(f"{p.name} = {v:.6g} [{a:.6g}, {b:.6g}]"
                         for p, v, (a, b) in zip(self.parameters, self.values, self.ci95))
        return f"<Identification {'converged' if self.success else 'failed'}: {vals}>"

    def _repr_html_(self) -> str:
        from ..display import html_table

        rows = [[p.name, v, s, a, b, p.start] for p, v, s, (a, b) in zip(self.parameters, self.values, self.stderr,
                                                                          self.ci95)]
        rows += [[f"residual RMS {n}", self.residual_rms_before.get(n, float("nan")), "→", r, "", ""]
                 for n, r in self.residual_rms_after.items()]
        return html_table(f"Identification: {self.message}", rows,
                          ["parameter", "value", "stderr", "95 % low", "95 % high", "start"],
                          note="; ".join(self.warnings))

    def to_json(self) -> dict:
        return {
            "parameters": {p.name: {"value": float(v), "stderr": float(s), "ci95": [float(a), float(b)],
                                    "start": p.start}
                           for p, v, s, (a, b) in zip(self.parameters, self.values, self.stderr, self.ci95)},
            "correlation": self.correlation.tolist(),
            "residual_rms": self.residual_rms_after, "residual_rms_before": self.residual_rms_before,
            "residual_max": self.residual_max_after,
            "noise": self.noise, "success": self.success, "message": self.message, "warnings": self.warnings,
            "evaluations": self.evaluations, "wall_time_s": self.wall_time,
        }


def identify(scenario, log: Log, fit: Sequence[str], sensors: Sequence[str] | None = None,
             noise: Mapping[str, float] | None = None, offset: float = 0.0, rtol: float = 1e-9,
             max_evaluations: int = 200) -> Identification:
    """Fit the parameters ``fit`` of ``scenario`` to ``log`` (weighted least squares, uncertainties from J)."""
    from scipy.optimize import least_squares
    from scipy.stats import t as student

    params = parse_parameters(fit, scenario.arm)
    if not params:
        raise IdentificationError("--fit: name at least one parameter, e.g. link2.EI")
    base = scenario.run()
    names = [n for n in (sensors or log.names) if n in base.outputs]
    if not names:
        raise IdentificationError(f"{log.path}: no column matches an output of the model")
    t = base.t
    meas, masks = log.resample(t, names, offset)
    kinds = {c: s for s in scenario.sensors for c in s.columns}
    sigma = {}
    for n in names:
        s = kinds.get(n)
        step = 2 * np.pi / s.counts_per_rev if s is not None and s.type == "encoder" and s.counts_per_rev else 0.0
        sigma[n] = float(noise[n]) if noise and n in noise else noise_level(log.t, log.columns[n], step)
    # an encoder is fitted against the model's unquantized angle: a quantized model output is piecewise
    # constant in the parameters, and has no useful derivative
    model_name = {n: f"theta_{kinds[n].joint}" if n in kinds and kinds[n].type == "encoder" else n for n in names}
    p0 = np.array([p.start for p in params])
    lo = np.array([p.lo for p in params]) / p0
    hi = np.array([p.hi for p in params]) / p0
    lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
    count = [0]
    s_kw = dict(rtol=rtol, atol=rtol * 1e-3)

    def simulate_at(x):
        sc = scenario_with(scenario, params, x * p0)
        sc = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, **s_kw))
        count[0] += 1
        return sc.run()

    window = [np.inf]

    def residuals(x, per_sensor=False):
        use = {n: masks[n] & (t - t[0] <= window[0]) for n in names}
        try:
            res = simulate_at(x)
        except ValueError:
            return np.full(sum(int(use[n].sum()) for n in names), 1e6)
        if not res.success or res.t.size != t.size:
            return np.full(sum(int(use[n].sum()) for n in names), 1e6)
        parts = {n: (res.outputs[model_name[n]][use[n]] - meas[n][use[n]]) / sigma[n] for n in names}
        return parts if per_sensor else np.concatenate([parts[n] for n in names])

    def rms(parts):
        return {n: float(np.sqrt(np.mean((parts[n] * sigma[n]) ** 2))) for n in names}

    start = time.perf_counter()
    before = rms(residuals(np.ones(len(params)), per_sensor=True))
    x = _frequency_start(params, base, meas, masks, names, t)
    # a long log of a lightly damped arm makes the cost oscillate in the frequency (the phase slips a cycle
    # per cycles of error): fit the first quarter of the log first, then all of it
    duration = float(t[-1] - t[0])
    for fraction in (0.25, 1.0):
        window[0] = fraction * duration
        sol = least_squares(residuals, np.clip(x, lo, hi), bounds=(lo, hi), x_scale="jac", diff_step=1e-5,
                            max_nfev=max_evaluations, method="trf", ftol=1e-12, xtol=1e-12, gtol=1e-12)
        x = sol.x
    wall = time.perf_counter() - start
    after = rms(residuals(sol.x, per_sensor=True))
    largest = {n: float(np.max(np.abs(r * sigma[n]))) if r.size else float("nan")
               for n, r in residuals(sol.x, per_sensor=True).items()}
    J = sol.jac
    m, n = J.shape
    parts = residuals(sol.x, per_sensor=True)
    rows = np.cumsum([0] + [parts[k].size for k in names])
    warnings = []
    try:
        H = np.linalg.inv(J.T @ J)
        # the sandwich (JᵀJ)⁻¹ [Σ_k f_k s_k² J_kᵀJ_k] (JᵀJ)⁻¹: each sensor's residual variance s_k², and its
        # variance inflation f_k by batch means (a smooth model error is not white noise: fewer
        # independent samples than rows)
        meat = np.zeros((n, n))
        for k, name in enumerate(names):
            r = parts[name]
            Jk = J[rows[k] : rows[k + 1]]
            meat += _inflation(r) * float(np.mean(r**2)) * (Jk.T @ Jk)
        cov_rel = H @ meat @ H * m / max(m - n, 1)
    except np.linalg.LinAlgError:
        cov_rel = np.full((n, n), np.inf)
        warnings.append("the Jacobian is singular: the parameters cannot be separated by these data")
    values = sol.x * p0
    cov = cov_rel * np.outer(p0, p0)
    stderr = np.sqrt(np.abs(np.diag(cov)))
    q = float(student.ppf(0.975, max(m - n, 1)))
    ci = np.column_stack([values - q * stderr, values + q * stderr])
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(stderr, stderr)
    for i in range(n):
        for j in range(i + 1, n):
            if abs(corr[i, j]) > CORRELATION_LIMIT:
                warnings.append(f"{params[i].name} and {params[j].name} are not identifiable separately from these "
                                f"data: correlation {corr[i, j]:+.3f}")
        if stderr[i] * q > abs(values[i]):
            warnings.append(f"{params[i].name} is poorly determined: its 95 % interval is wider than its value")
    message = str(sol.message)
    return Identification(parameters=params, values=values, stderr=stderr, ci95=ci, correlation=corr,
                          residual_rms_before=before, residual_rms_after=after, residual_max_after=largest,
                          noise=sigma,
                          success=bool(sol.success), message=message, warnings=warnings, evaluations=count[0],
                          wall_time=wall, fitted=scenario_with(scenario, params, values))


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
                 ci95: Sequence[Sequence[float]] | None = None) -> str:
    """The scenario file's text with the fitted values written in; a missing key is added. With ``ci95`` each
    value is written to the digits its 95 % interval supports, and the interval replaces the line's comment."""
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
        if ci95 is not None:
            lo, hi = (float(x) for x in ci95[list(params).index(p)])
            value, a, b = _supported(float(v), lo, hi)
            text, note = f"{p.field} = {value}", f"# fitted; 95 % interval [{a}, {b}]"
        else:
            text, note = f"{p.field} = {float(v)!r}", None
        for k in range(i + 1, end):
            m = key.match(lines[k])
            if m:
                comment = note or (m.group(2).strip() if m.group(2) else "")
                lines[k] = f"{m.group(1)}{text}{'  ' + comment if comment else ''}"
                break
        else:
            lines.insert(i + 1, text + "  " + (note or "# fitted"))
    return "\n".join(lines) + "\n"
