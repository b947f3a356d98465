"""Input shapers designed from a mode's natural frequency and damping ratio.

An input shaper is a short sequence of impulses (amplitudes ``A_i`` summing to 1 at times
``0 = t_1 < t_2 < ... < t_n``). Convolving a command with it, ``u_s(t) = Σ A_i u(t − t_i)``,
leaves the rigid motion unchanged (unit DC gain) while the oscillations the copies excite in a
mode ``x'' + 2ζω x' + ω² x = ω² u`` cancel after ``t_n``.

Frequencies are natural frequencies ``omega`` in rad/s, the units of
:attr:`flexarm.modes.beam.BeamModes.omega`; for a frequency given in Hz pass
``omega = 2*np.pi*frequency_hz`` (``BeamModes.frequency_hz`` is ``omega/(2π)``). ``zeta`` is
the modal damping ratio, 0 <= ζ < 1. Times are in seconds.

The residual vibration of a shaper applied to a mode (ω, ζ) is the standard percentage vibration
(Singer & Seering 1990), as a fraction::

    V(ω, ζ) = exp(−ζω t_n) sqrt(C² + S²),   ω_d = ω sqrt(1 − ζ²)
    C = Σ A_i exp(ζω t_i) cos(ω_d t_i),     S = Σ A_i exp(ζω t_i) sin(ω_d t_i)

It is the amplitude of the oscillation the impulse sequence leaves at ``t_n`` divided by the
amplitude a single unit impulse starts. (A single impulse is 1, an unshaped step likewise: for
damped modes V is *not* the ratio of the two envelopes at the same time, which is
``V·exp(ζω t_n)``.)

Shapers
-------
``zv``   zero vibration: 2 impulses, V = 0 at the design frequency.
``zvd``  zero vibration and derivative: 3 impulses, V = dV/dω = 0 at the design frequency.
``ei``   extra insensitive: 3 impulses, V = ``vtol`` at the design frequency as a local maximum
         between two frequencies where V = 0, which widens the band with V <= vtol.

Use :meth:`Shaper.convolve` to shape several modes at once, :meth:`Shaper.apply` for sampled
signals and :func:`shape_expression` for the expression strings of flexarm scenarios.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import root

from ..inputs import expr as _expr

__all__ = ["Shaper", "zv", "zvd", "ei", "make", "insensitivity", "shape_expression", "KINDS"]

KINDS: tuple[str, ...] = ("zv", "zvd", "ei")
"""Shaper kinds accepted by :func:`make`."""

_SUM_TOL = 1e-9  # amplitudes must sum to 1 within this
_MERGE_RTOL = 1e-12  # convolve: impulse times closer than this (relative to the duration) merge


# --------------------------------------------------------------------------
# Argument checks (one-line messages naming the parameter and its range)
# --------------------------------------------------------------------------


def _real(value, name: str, expected: str) -> float:
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} = {value!r} is not allowed; expected {expected}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is not allowed; expected {expected}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name} = {value!r} is not allowed; expected {expected}")
    return x


def _check_omega(omega) -> float:
    expected = "a finite natural frequency > 0 (rad/s)"
    w = _real(omega, "omega", expected)
    if w <= 0:
        raise ValueError(f"omega = {omega!r} is not allowed; expected {expected}")
    return w


def _check_zeta(zeta) -> float:
    expected = "a damping ratio 0 <= zeta < 1"
    z = _real(zeta, "zeta", expected)
    if not 0.0 <= z < 1.0:
        raise ValueError(f"zeta = {zeta!r} is not allowed; expected {expected}")
    return z


def _check_vtol(vtol) -> float:
    expected = "a vibration tolerance 0 < vtol < 1"
    v = _real(vtol, "vtol", expected)
    if not 0.0 < v < 1.0:
        raise ValueError(f"vtol = {vtol!r} is not allowed; expected {expected}")
    return v


def _check_omegas(omegas: ArrayLike) -> NDArray[np.float64]:
    try:
        w = np.asarray(omegas, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"omegas = {omegas!r} is not allowed; expected finite frequencies >= 0 (rad/s)") from None
    if w.size and not (np.all(np.isfinite(w)) and np.all(w >= 0)):
        raise ValueError(f"omegas = {omegas!r} is not allowed; expected finite frequencies >= 0 (rad/s)")
    return w


def _vibration(amplitudes: NDArray, times: NDArray, omegas: NDArray, zeta: float) -> NDArray[np.float64]:
    """V(ω, ζ) for an array of ω, as exp(−ζω(t_n − t_i)) weights (no overflow)."""
    w = np.asarray(omegas, dtype=float)[..., None]
    beta = math.sqrt(1.0 - zeta * zeta)
    decay = np.exp(-zeta * w * (times[-1] - times))
    c = np.sum(amplitudes * decay * np.cos(beta * w * times), axis=-1)
    s = np.sum(amplitudes * decay * np.sin(beta * w * times), axis=-1)
    return np.hypot(c, s)


# --------------------------------------------------------------------------
# Shaper
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class Shaper:
    """An impulse sequence (input shaper).

    Parameters
    ----------
    amplitudes : array_like
        Impulse amplitudes ``A_i``; they must sum to 1 (within 1e-9). All are > 0 for the
        ``zv``, ``zvd`` and ``ei`` designs.
    times : array_like
        Impulse times ``t_i`` (s): the first is 0, then strictly increasing.
    kind : str
        Design name: ``"zv"``, ``"zvd"``, ``"ei"``, or ``"a*b"`` for a convolution.
    omega : float
        Design natural frequency (rad/s); ``nan`` for a convolution of shapers designed for
        different modes.
    zeta : float
        Design damping ratio; ``nan`` like ``omega``.

    Raises
    ------
    ValueError
        For mismatched, empty or non-finite arrays, times not starting at 0 and increasing, or
        amplitudes not summing to 1.
    """

    amplitudes: NDArray[np.float64]
    times: NDArray[np.float64]
    kind: str
    omega: float
    zeta: float

    def __post_init__(self) -> None:
        a = np.array(self.amplitudes, dtype=float).reshape(-1)
        t = np.array(self.times, dtype=float).reshape(-1)
        if a.size == 0 or a.size != t.size:
            raise ValueError(
                f"shaper: amplitudes ({a.size}) and times ({t.size}) are not allowed; expected the same number >= 1"
            )
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(t))):
            raise ValueError("shaper: amplitudes and times are not allowed; expected finite numbers")
        if t[0] != 0.0 or np.any(np.diff(t) <= 0):
            raise ValueError(f"shaper: times = {t.tolist()!r} are not allowed; expected 0 first, then increasing")
        if abs(a.sum() - 1.0) > _SUM_TOL:
            raise ValueError(f"shaper: amplitudes sum to {float(a.sum())!r}; expected 1 (unit gain)")
        a, t = a + 0.0, t + 0.0  # no -0.0: keeps __hash__ consistent with __eq__
        a.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "amplitudes", a)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "kind", str(self.kind))
        object.__setattr__(self, "omega", float(self.omega))
        object.__setattr__(self, "zeta", float(self.zeta))

    # arrays make the generated comparison ambiguous: compare by value instead
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Shaper):
            return NotImplemented
        return (
            np.array_equal(self.amplitudes, other.amplitudes)
            and np.array_equal(self.times, other.times)
            and self.kind == other.kind
            and (self.omega == other.omega or (math.isnan(self.omega) and math.isnan(other.omega)))
            and (self.zeta == other.zeta or (math.isnan(self.zeta) and math.isnan(other.zeta)))
        )

    def __hash__(self) -> int:
        return hash((self.amplitudes.tobytes(), self.times.tobytes(), self.kind))

    @property
    def duration(self) -> float:
        """Time of the last impulse (s): the delay the shaper adds to a move."""
        return float(self.times[-1])

    def convolve(self, other: "Shaper") -> "Shaper":
        """Convolution with another shaper (e.g. one per mode, to shape several modes).

        Impulses are multiplied pairwise (``A_i B_j`` at ``t_i + s_j``); times closer than
        1e-12 of the duration are merged into one impulse. The result cancels what either
        factor cancels: its V is the product of the factors' V.

        Returns
        -------
        Shaper
            Kind ``"<self.kind>*<other.kind>"``; omega and zeta are the factors' when they
            share them, else ``nan``.
        """
        if not isinstance(other, Shaper):
            raise TypeError(f"convolve: expected a Shaper, got {type(other).__name__}")
        amp = np.multiply.outer(self.amplitudes, other.amplitudes).ravel()
        tim = np.add.outer(self.times, other.times).ravel()
        order = np.argsort(tim, kind="stable")
        amp, tim = amp[order], tim[order]
        tol = _MERGE_RTOL * max(float(tim[-1]), np.finfo(float).tiny)
        merged_a: list[float] = [float(amp[0])]
        merged_t: list[float] = [float(tim[0])]
        for a_k, t_k in zip(amp[1:], tim[1:]):
            if t_k - merged_t[-1] <= tol:
                merged_a[-1] += float(a_k)
            else:
                merged_a.append(float(a_k))
                merged_t.append(float(t_k))
        same = self.omega == other.omega and self.zeta == other.zeta
        return Shaper(
            np.array(merged_a),
            np.array(merged_t),
            f"{self.kind}*{other.kind}",
            self.omega if same else math.nan,
            self.zeta if same else math.nan,
        )

    def residual(self, omega: float, zeta: float | None = None) -> float:
        """Residual vibration V(ω, ζ) of a mode (ω, ζ) as a fraction of a single unit impulse's.

        Parameters
        ----------
        omega : float
            Natural frequency of the mode (rad/s, >= 0).
        zeta : float, optional
            Damping ratio of the mode, 0 <= ζ < 1; default the design damping.

        Returns
        -------
        float
            ``exp(−ζω t_n) sqrt(C² + S²)`` (see the module docstring): 0 where the shaper
            cancels the mode, 1 for no shaping, up to ``Σ|A_i|`` in general.
        """
        w = _real(omega, "omega", "a finite natural frequency >= 0 (rad/s)")
        if w < 0:
            raise ValueError(f"omega = {omega!r} is not allowed; expected a finite natural frequency >= 0 (rad/s)")
        return float(_vibration(self.amplitudes, self.times, np.array(w), self._zeta(zeta)))

    def _zeta(self, zeta: float | None) -> float:
        if zeta is None:
            if math.isnan(self.zeta):
                raise ValueError("zeta = None is not allowed for a multi-mode shaper; expected 0 <= zeta < 1")
            return self.zeta
        return _check_zeta(zeta)

    def apply(self, t: ArrayLike, u: ArrayLike, initial: float | ArrayLike | None = None) -> NDArray[np.float64]:
        """Shape a sampled signal: ``Σ A_i u(t − t_i)`` on the same grid.

        Parameters
        ----------
        t : array_like, shape (n,)
            Strictly increasing sample times (s).
        u : array_like, shape (n,) or (n, ...)
            Samples of the signal at ``t``; it is interpolated linearly between samples.
        initial : float or array_like, optional
            Value of ``u`` before ``t[0]`` (default ``u[0]``: the signal was at rest).

        Returns
        -------
        ndarray
            The shaped samples, shaped like ``u``.
        """
        ts = np.asarray(t, dtype=float)
        if ts.ndim != 1 or ts.size == 0 or not np.all(np.isfinite(ts)) or np.any(np.diff(ts) <= 0):
            raise ValueError("t is not allowed; expected a 1-D array of strictly increasing finite times (s)")
        us = np.asarray(u, dtype=float)
        if us.ndim == 0 or us.shape[0] != ts.size:
            raise ValueError(f"u has shape {us.shape}; expected ({ts.size}, ...) to match t")
        flat = us.reshape(ts.size, -1)
        if initial is None:
            start = flat[0]
        else:
            try:
                start = np.broadcast_to(np.asarray(initial, dtype=float).reshape(-1), (flat.shape[1],))
            except ValueError:
                raise ValueError(f"initial = {initial!r} is not allowed; expected a value per signal column") from None
        out = np.zeros_like(flat)
        for a_i, t_i in zip(self.amplitudes, self.times):
            x = ts - t_i
            for j in range(flat.shape[1]):
                out[:, j] += a_i * np.interp(x, ts, flat[:, j], left=start[j])
        return out.reshape(us.shape)


# --------------------------------------------------------------------------
# Designs
# --------------------------------------------------------------------------


def _k(zeta: float) -> float:
    return math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta * zeta))


def zv(omega: float, zeta: float = 0.0) -> Shaper:
    """Zero-vibration shaper: ``A = [1, K]/(1+K)``, ``t = [0, π/ω_d]``, ``K = exp(−ζπ/sqrt(1−ζ²))``.

    Parameters
    ----------
    omega : float
        Design natural frequency (rad/s, > 0); ``2*np.pi*frequency_hz`` for a frequency in Hz.
    zeta : float
        Design damping ratio, 0 <= ζ < 1.
    """
    w, z = _check_omega(omega), _check_zeta(zeta)
    k = _k(z)
    wd = w * math.sqrt(1.0 - z * z)
    return Shaper(np.array([1.0, k]) / (1.0 + k), np.array([0.0, math.pi / wd]), "zv", w, z)


def zvd(omega: float, zeta: float = 0.0) -> Shaper:
    """Zero-vibration-derivative shaper: ``A = [1, 2K, K²]/(1+K)²``, ``t = [0, π/ω_d, 2π/ω_d]``.

    Parameters are as for :func:`zv`. It is ``zv * zv``: V and dV/dω vanish at the design
    frequency, which keeps V small over a band of frequency errors at twice the delay.
    """
    w, z = _check_omega(omega), _check_zeta(zeta)
    k = _k(z)
    wd = w * math.sqrt(1.0 - z * z)
    amp = np.array([1.0, 2.0 * k, k * k]) / (1.0 + k) ** 2
    return Shaper(amp, np.array([0.0, math.pi / wd, 2.0 * math.pi / wd]), "zvd", w, z)


def _ei_terms(x: NDArray, zeta: float, r: float) -> tuple[complex, complex]:
    """Z(r) with V = |Z| and dZ/dr, for the EI unknowns ``x`` in units where ω_design = 1."""
    a1, a2, th2, th3 = x[:4]
    a = np.array([a1, a2, 1.0 - a1 - a2])
    th = np.array([0.0, th2, th3])
    beta = math.sqrt(1.0 - zeta * zeta)
    e = a * np.exp(-zeta * r * (th3 - th) + 1j * beta * r * th)
    return complex(e.sum()), complex(np.sum(e * (-zeta * (th3 - th) + 1j * beta * th)))


def _ei_equations(x: NDArray, zeta: float, vtol: float) -> list[float]:
    z0, dz0 = _ei_terms(x, zeta, 1.0)
    z_lo, _ = _ei_terms(x, zeta, x[4])
    z_hi, _ = _ei_terms(x, zeta, x[5])
    return [abs(z0) - vtol, (z0.conjugate() * dz0).real, z_lo.real, z_lo.imag, z_hi.real, z_hi.imag]


def _ei_valid(x: NDArray, zeta: float, vtol: float) -> bool:
    a1, a2, th2, th3, r_lo, r_hi = x
    if not (a1 > 0 and a2 > 0 and 1.0 - a1 - a2 > 0 and 0 < th2 < th3 and 0 < r_lo < 1 < r_hi):
        return False
    if max(abs(f) for f in _ei_equations(x, zeta, vtol)) > 1e-12:
        return False
    h = 1e-3  # the design frequency is a local maximum of V
    return abs(_ei_terms(x, zeta, 1 + h)[0]) < vtol and abs(_ei_terms(x, zeta, 1 - h)[0]) < vtol


@lru_cache(maxsize=256)
def _ei_design(zeta: float, vtol: float) -> tuple[float, float, float, float, float, float]:
    """Solve the EI equations by continuation in ζ from the undamped closed form (ω = 1)."""
    r_lo = math.acos(-(1.0 - vtol) / (1.0 + vtol)) / math.pi
    x = np.array([(1 + vtol) / 4, (1 - vtol) / 2, math.pi, 2 * math.pi, r_lo, 2 - r_lo])
    z, step = 0.0, 0.02
    while z < zeta:
        z_next = min(zeta, z + step)
        sol = root(_ei_equations, x, args=(z_next, vtol), method="hybr", options={"xtol": 1e-13})
        if _ei_valid(sol.x, z_next, vtol) and np.max(np.abs(sol.x[:4] - x[:4])) < 0.5:
            x, z = sol.x, z_next
            step = min(0.05, 1.5 * step)
        else:
            step /= 2
            if step < 1e-6:
                raise ValueError(
                    f"zeta = {zeta!r} with vtol = {vtol!r} is not allowed for 'ei': no 3-impulse EI shaper with "
                    f"positive impulses exists beyond zeta ~ {z:.3g}; expected a smaller zeta or vtol"
                )
    return tuple(float(v) for v in x)  # type: ignore[return-value]


def ei(omega: float, zeta: float = 0.0, vtol: float = 0.05) -> Shaper:
    """Extra-insensitive shaper (Singhose, Seering & Singer 1994; Singhose et al. 1996), 3 impulses.

    Defined by: V(ω_design) = ``vtol`` with dV/dω = 0 there (a local maximum of V), and V = 0 at
    two frequencies, one below and one above the design frequency; the amplitudes sum to 1.
    Undamped, this is the closed form ``A = [(1+V)/4, (1−V)/2, (1+V)/4]``, ``t = [0, π/ω, 2π/ω]``.
    With damping the five conditions (six equations in A_1, A_2, t_2, t_3 and the two zero
    frequencies) are solved with :func:`scipy.optimize.root` to 1e-12, by continuation in ζ from
    the undamped solution. (The curve fits of Singhose et al. 1996, with t_3 = 2π/ω_d, are
    approximations of it: about 1 % off in t_3 at ζ = 0.2.)

    Parameters
    ----------
    omega : float
        Design natural frequency (rad/s, > 0); ``2*np.pi*frequency_hz`` for a frequency in Hz.
    zeta : float
        Design damping ratio, 0 <= ζ < 1.
    vtol : float
        Tolerated residual vibration at the design frequency, 0 < vtol < 1 (e.g. 0.05 = 5 %).

    Raises
    ------
    ValueError
        For arguments out of range, or a (ζ, vtol) with no such shaper with positive impulses
        (it exists up to ζ ≈ 0.69 for vtol = 0.05, ζ ≈ 0.14 for vtol = 0.5).
    """
    w, z, v = _check_omega(omega), _check_zeta(zeta), _check_vtol(vtol)
    if z == 0.0:
        amp = np.array([(1.0 + v) / 4.0, (1.0 - v) / 2.0, (1.0 + v) / 4.0])
        return Shaper(amp, np.array([0.0, math.pi / w, 2.0 * math.pi / w]), "ei", w, z)
    a1, a2, th2, th3, _, _ = _ei_design(z, v)
    return Shaper(np.array([a1, a2, 1.0 - a1 - a2]), np.array([0.0, th2 / w, th3 / w]), "ei", w, z)


_DESIGNS = {"zv": zv, "zvd": zvd, "ei": ei}


def make(kind: str, omega: float, zeta: float = 0.0, **kw) -> Shaper:
    """Design a shaper by name: ``kind`` is ``"zv"``, ``"zvd"`` or ``"ei"`` (``vtol=`` for ``"ei"``).

    Raises
    ------
    ValueError
        For an unknown ``kind`` or arguments out of range.
    """
    key = kind.lower() if isinstance(kind, str) else kind
    if key not in _DESIGNS:
        raise ValueError(f"kind = {kind!r} is not allowed; expected one of {', '.join(map(repr, KINDS))}")
    return _DESIGNS[key](omega, zeta, **kw)


def insensitivity(shaper: Shaper, omegas: ArrayLike, zeta: float | None = None) -> NDArray[np.float64]:
    """Sensitivity curve: V(ω, ζ) of ``shaper`` for each frequency in ``omegas`` (rad/s, >= 0).

    ``zeta`` is the damping of the mode (default the design damping). Returns an array shaped
    like ``omegas``.
    """
    if not isinstance(shaper, Shaper):
        raise TypeError(f"insensitivity: expected a Shaper, got {type(shaper).__name__}")
    w = _check_omegas(omegas)
    return _vibration(shaper.amplitudes, shaper.times, w, shaper._zeta(zeta))


# --------------------------------------------------------------------------
# Expressions
# --------------------------------------------------------------------------

_EXPRESSION_KINDS = ("reference", "torque")


def _num(x: float) -> str:
    return format(float(x), ".17g")


def shape_expression(text: str | _expr.Expression, shaper: Shaper, kind: str = "reference") -> str:
    """Shape an expression of ``t`` (see :mod:`flexarm.inputs.expr`): ``Σ A_i f(t − t_i)``.

    Parameters
    ----------
    text : str or Expression
        The command ``f(t)``.
    shaper : Shaper
        The impulse sequence.
    kind : {"reference", "torque"}
        ``"reference"``: a target (e.g. a joint angle) that rests at ``f(0)`` before it starts;
        each copy is held at ``f(0)`` until its delay: ``A1*(f(max(t - t1, 0))) + ...``, so the
        sum starts at ``f(0)``. ``"torque"``: an open-loop input that is 0 before ``t = 0``:
        ``A1*step(t - t1)*(f(t - t1)) + ...``.

    Returns
    -------
    str
        The shaped expression; it parses. Only the variable ``t`` is replaced (as a token, so
        ``tan``, ``tanh`` or the constant ``e`` are untouched); amplitudes and delays are written
        with 17 significant digits, so they read back exactly.

    Raises
    ------
    ValueError
        ``ExpressionError`` for an invalid expression, ``ValueError`` for an unknown ``kind``.
    """
    src = text.text if isinstance(text, _expr.Expression) else text
    _expr.parse(src)  # validates (one-line ExpressionError)
    if not isinstance(shaper, Shaper):
        raise TypeError(f"shape_expression: expected a Shaper, got {type(shaper).__name__}")
    if kind not in _EXPRESSION_KINDS:
        raise ValueError(f"kind = {kind!r} is not allowed; expected 'reference' or 'torque'")
    parts: list[str] = []
    for a_i, t_i in zip(shaper.amplitudes, shaper.times):
        if kind == "reference":
            arg = "max(t, 0)" if t_i == 0 else f"max(t - {_num(t_i)}, 0)"
            term = f"{_num(abs(a_i))}*({_expr.replace_t(src, arg)})"
        elif t_i == 0:
            term = f"{_num(abs(a_i))}*step(t)*({src})"
        else:
            delayed = f"(t - {_num(t_i)})"
            term = f"{_num(abs(a_i))}*step(t - {_num(t_i)})*({_expr.replace_t(src, delayed)})"
        if not parts:
            parts.append(("-" if a_i < 0 else "") + term)
        else:
            parts.append((" - " if a_i < 0 else " + ") + term)
    out = "".join(parts)
    _expr.parse(out)  # the result must parse (e.g. within the nesting limits)
    return out
