"""Euler–Bernoulli cantilever modes with a rigid tip body.

The beam is clamped at x = 0 and carries at x = L a rigid body of mass ``M``, first moment ``S``
(mass times the distance of its centre of mass from the tip, measured along the beam axis) and
rotary inertia ``J`` about the tip. With λ = βL and ξ = x/L the boundary conditions are

    φ(0) = φ'(0) = 0,
    EI φ''(L)  =  ω² (J φ'(L) + S φ(L)),
    EI φ'''(L) = −ω² (M φ(L) + S φ'(L)),

and ω² = λ⁴ EI / (ρ L⁴). For S = 0 the characteristic determinant is the classical frequency
equation (a = M/(ρL), b = J/(ρL³))

    1 + cos λ cosh λ + aλ(cos λ sinh λ − sin λ cosh λ) − bλ³(sin λ cosh λ + cos λ sinh λ)
      + abλ⁴(1 − cos λ cosh λ) = 0.

Shapes are expanded in the bounded basis {cos λξ, sin λξ, e^{−λξ}, e^{λ(ξ−1)}}, which keeps every
digit up to 40 modes and beyond (the textbook cosh − cos − σ(sinh − sin) form cancels e^{λ}).
Modes are mass-normalized including the tip body:

    ∫ρ φi φj dx + [φi φi'](L) [[M, S], [S, J]] [φj φj'](L)ᵀ = δij,

so that ∫EI φi'' φj'' dx = ωi² δij. The sign is chosen so that the tip deflection φ(L) > 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import functools
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "TipBody",
    "BeamModes",
    "Quadrature",
    "beam_modes",
    "frequency_roots",
    "frequency_equation",
    "clamped_free_roots",
]

MAX_MODES = 40
_SWITCH = 3.0  # below: clamped (cosh/cos) 2x2 determinant; above: bounded 4x4 basis
_GRID_STEP = 0.01


@dataclass(frozen=True)
class TipBody:
    """Rigid body clamped to a beam tip: mass M (kg), first moment S (kg m), inertia J (kg m²) about the tip."""

    mass: float = 0.0
    first_moment: float = 0.0
    inertia: float = 0.0

    def __post_init__(self) -> None:
        for name in ("mass", "first_moment", "inertia"):
            v = getattr(self, name)
            if not np.isfinite(v):
                raise ValueError(f"tip body: field '{name}' = {v!r} is not allowed; expected a finite number")
        if self.mass < 0 or self.inertia < 0:
            raise ValueError(f"tip body: mass = {self.mass!r} and inertia = {self.inertia!r} must be >= 0")
        if self.first_moment**2 > self.mass * self.inertia * (1 + 1e-12) + 1e-300:
            raise ValueError(
                f"tip body: first_moment = {self.first_moment!r} is not allowed; expected S² <= M·J "
                f"= {self.mass * self.inertia!r} (a rigid body's mass matrix is positive semi-definite)"
            )


def frequency_equation(lam: ArrayLike, a: float, b: float = 0.0) -> NDArray[np.float64]:
    """Classical frequency function of a clamped beam with tip mass ratio ``a`` and inertia ratio ``b``.

    Evaluated literally (it overflows like cosh λ); use it to check roots, not to find them.
    """
    lam = np.asarray(lam, dtype=float)
    c, s, ch, sh = np.cos(lam), np.sin(lam), np.cosh(lam), np.sinh(lam)
    return (
        1
        + c * ch
        + a * lam * (c * sh - s * ch)
        - b * lam**3 * (s * ch + c * sh)
        + a * b * lam**4 * (1 - c * ch)
    )


def _basis(lam: NDArray, xi: NDArray, k: int) -> NDArray:
    """k-th ξ-derivative of the bounded basis divided by λ^k; shape (..., 4)."""
    arg = lam * xi + k * np.pi / 2
    return np.stack(
        [np.cos(arg), np.sin(arg), (-1.0) ** k * np.exp(-lam * xi), np.exp(lam * (xi - 1.0))],
        axis=-1,
    )


def _boundary_matrix(lam: NDArray, a: float, b: float, s: float) -> NDArray:
    """Rows: φ(0), φ'(0)/λ, tip moment and tip shear conditions (bounded basis); shape (..., 4, 4)."""
    lam = np.asarray(lam, dtype=float)
    zero, one = np.zeros_like(lam), np.ones_like(lam)
    b0, b1, b2, b3 = (_basis(lam, one, k) for k in range(4))
    l_ = lam[..., None]
    r1 = _basis(lam, zero, 0)
    r2 = _basis(lam, zero, 1)
    r3 = b2 - l_**3 * b * b1 - l_**2 * s * b0
    r4 = b3 + l_ * a * b0 + l_**2 * s * b1
    return np.stack([r1, r2, r3, r4], axis=-2)


def _clamped_matrix(lam: NDArray, a: float, b: float, s: float) -> NDArray:
    """Tip conditions in the clamped basis u1 = cosh − cos, u2 = sinh − sin (for small λ); (..., 2, 2)."""
    lam = np.asarray(lam, dtype=float)
    c, sn, ch, sh = np.cos(lam), np.sin(lam), np.cosh(lam), np.sinh(lam)
    # k-th derivative / λ^k at ξ = 1, columns scaled by λ^-2 and λ^-3 (positive: sign-preserving)
    u = np.stack([ch - c, sh - sn], axis=-1)
    u1 = np.stack([sh + sn, ch - c], axis=-1)
    u2 = np.stack([ch + c, sh + sn], axis=-1)
    u3 = np.stack([sh - sn, ch + c], axis=-1)
    l_ = lam[..., None]
    r3 = u2 - l_**3 * b * u1 - l_**2 * s * u
    r4 = u3 + l_ * a * u + l_**2 * s * u1
    m = np.stack([r3, r4], axis=-2)
    return m


def _scaled_det(mat: NDArray) -> NDArray:
    """Determinant after dividing every row by its largest entry (a positive, sign-preserving scaling)."""
    scale = np.max(np.abs(mat), axis=-1, keepdims=True)
    return np.linalg.det(mat / scale)


def _char(lam: NDArray, a: float, b: float, s: float) -> NDArray:
    lam = np.asarray(lam, dtype=float)
    out = np.empty_like(lam)
    lo = lam < _SWITCH
    if np.any(lo):
        out[lo] = _scaled_det(_clamped_matrix(lam[lo], a, b, s))
    if np.any(~lo):
        out[~lo] = _scaled_det(_boundary_matrix(lam[~lo], a, b, s))
    return out


def frequency_roots(n: int, a: float = 0.0, b: float = 0.0, s: float = 0.0) -> NDArray[np.float64]:
    """First ``n`` roots λ = βL of the clamped/tip-body frequency equation, ascending (a read-only array).

    The roots depend only on the dimensionless tip ratios, so they are remembered per (n, a, b, s): a sweep
    over EI at a fixed payload solves the equation once.

    Parameters
    ----------
    n : number of roots, 1..40.
    a, b, s : tip mass, inertia and first-moment ratios M/(ρL), J/(ρL³), S/(ρL²).

    The characteristic determinant is sampled on a fine grid (sign changes bracket every simple root;
    the roots of this self-adjoint problem are simple and at least ~1 apart beyond the first two)
    and the brackets are refined together to machine precision (:func:`_refine`).
    """
    if not (isinstance(n, (int, np.integer)) and 1 <= n <= MAX_MODES):
        raise ValueError(f"modes = {n!r} is not allowed; expected an integer 1..{MAX_MODES}")
    return _roots(int(n), float(a), float(b), float(s))

@functools.lru_cache(maxsize=4096)
def _roots(n: int, a: float, b: float, s: float) -> NDArray[np.float64]:
    if not (isinstance(n, (int, np.integer)) and 1 <= n <= MAX_MODES):
        raise ValueError(f"modes = {n!r} is not allowed; expected an integer 1..{MAX_MODES}")
    # tip loading only lowers eigenvalues: the clamped-free roots ~ (2k-1)π/2 bound them from above
    lam_max = (2 * n - 1) * np.pi / 2 + 1.0
    grids = [np.geomspace(1e-3, 0.2, 200), np.arange(0.2, lam_max + _GRID_STEP, _GRID_STEP)]
    grid = np.unique(np.concatenate(grids + [[_SWITCH]]))
    f = _char(grid, a, b, s)
    i = np.nonzero(np.sign(f[:-1]) * np.sign(f[1:]) < 0)[0][:n]
    if i.size < n:
        raise ValueError(
            f"frequency equation: found {i.size} of {n} roots below λ = {lam_max:.3f} "
            f"(tip ratios a = {a!r}, b = {b!r}, s = {s!r}; tip loads beyond ~1e12 beam masses are out of range)"
        )
    out = _refine(grid[i], grid[i + 1], f[i], f[i + 1], lambda x: _char(x, a, b, s))
    out.flags.writeable = False  # shared by every caller of the cache
    return out


def _refine(lo: NDArray, hi: NDArray, flo: NDArray, fhi: NDArray, f, xtol: float = 1e-15,
            rtol: float = 1e-15) -> NDArray[np.float64]:
    """The root in each bracket [lo, hi] of ``f`` (f(lo) f(hi) < 0) to ``xtol + rtol |x|``, all brackets at once.

    Illinois steps (regula falsi that halves the value at an end kept twice in a row; superlinear, and the bracket
    always shrinks), one vectorized call of ``f`` on the brackets still open per step, rather than Brent's method
    run bracket by bracket on scalars: the frequency function costs about the same for one λ as for forty.
    """
    lo, hi, flo, fhi = (np.array(v, dtype=float) for v in (lo, hi, flo, fhi))
    root = np.where(np.abs(flo) < np.abs(fhi), lo, hi)
    kept = np.zeros(lo.size)  # +1: hi was kept by the last step, −1: lo was
    open_ = np.ones(lo.size, dtype=bool)
    for _ in range(200):
        open_ &= (hi - lo) > xtol + rtol * np.abs(root)
        k = np.nonzero(open_)[0]
        if k.size == 0:
            return root
        l, h, fl, fh = lo[k], hi[k], flo[k], fhi[k]
        x = h - fh * (h - l) / (fh - fl)
        # at least half the tolerance inside the bracket (Brent's rule): a step that rounding left on an end, or
        # one next to a root within the tolerance of an end, then lands across it, and the bracket closes
        t = 0.5 * (xtol + rtol * np.abs(x))
        x = np.minimum(np.maximum(x, l + t), h - t)
        fx = f(x)
        new_hi = np.sign(fx) == np.sign(fh)  # the root is in [l, x]
        lo[k] = np.where(new_hi, l, x)
        hi[k] = np.where(new_hi, x, h)
        flo[k] = np.where(new_hi, np.where(kept[k] < 0, 0.5 * fl, fl), fx)  # lo kept twice: halve its value
        fhi[k] = np.where(new_hi, fx, np.where(kept[k] > 0, 0.5 * fh, fh))
        kept[k] = np.where(new_hi, -1.0, 1.0)
        root[k] = x
        open_[k[fx == 0.0]] = False
    raise RuntimeError(f"frequency equation: the roots in {lo[open_]} … {hi[open_]} did not converge in 200 steps")


def clamped_free_roots(n: int) -> NDArray[np.float64]:
    """Roots of 1 + cos λ cosh λ = 0 (clamped–free beam)."""
    return frequency_roots(n)


@functools.lru_cache(maxsize=64)
def gauss_legendre(points: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gauss–Legendre nodes and weights on [−1, 1] (numpy's ``leggauss``, computed once per order;
    read-only arrays)."""
    g, w = np.polynomial.legendre.leggauss(points)
    g.flags.writeable = False
    w.flags.writeable = False
    return g, w


@dataclass(frozen=True)
class Quadrature:
    """Composite Gauss–Legendre rule on [0, L]: nodes ``x`` and weights ``w``, ``panels`` equal panels of
    ``points`` nodes each (node k·points + j is node j of panel k)."""

    x: NDArray[np.float64]
    w: NDArray[np.float64]
    panels: int = 1
    points: int = 16

    @classmethod
    def for_modes(cls, length: float, lam_max: float, points: int = 16) -> "Quadrature":
        """Enough panels that the product of two modes (phase 2λ_max) changes ≤ 8 rad per panel."""
        panels = max(2, int(np.ceil(2.0 * lam_max / 8.0)))
        g, gw = gauss_legendre(points)
        edges = np.linspace(0.0, length, panels + 1)
        h = np.diff(edges)
        x = (edges[:-1, None] + 0.5 * h[:, None] * (g[None, :] + 1.0)).ravel()
        w = (0.5 * h[:, None] * gw[None, :]).ravel()
        return cls(x=x, w=w, panels=panels, points=points)

    @property
    def panel_width(self) -> float:
        """Width of one panel (m)."""
        return float(self.w.sum()) / self.panels

    def panel_integration(self) -> NDArray[np.float64]:
        """(points, points) matrix S of the running integral inside a panel: ∫ from the panel's start to
        its node i of f ≈ Σⱼ S[i, j] f(node j), exact for polynomials of degree < ``points``."""
        leg = np.polynomial.legendre
        g, _ = gauss_legendre(self.points)
        lagrange = np.linalg.inv(leg.legvander(g, self.points - 1))  # column j: Legendre coefficients of ℓⱼ
        running = leg.legint(lagrange, lbnd=-1.0, axis=0)
        return 0.5 * self.panel_width * leg.legvander(g, self.points) @ running


@dataclass(frozen=True)
class BeamModes:
    """Mass-normalized modes of a clamped beam with a rigid tip body.

    Attributes
    ----------
    length, mass_per_length, EI : beam data (m, kg/m, N m²).
    tip : the tip body the shapes were computed for.
    lam : λn = βn L, ascending.
    coef : (N, 4) coefficients of the bounded basis, normalization included.
    """

    length: float
    mass_per_length: float
    EI: float
    tip: TipBody
    lam: NDArray[np.float64]
    coef: NDArray[np.float64] = field(repr=False)

    @property
    def n(self) -> int:
        """Number of modes."""
        return int(self.lam.size)

    @property
    def omega(self) -> NDArray[np.float64]:
        """Natural frequencies ω = λ² sqrt(EI/(ρL⁴)) (rad/s)."""
        return self.lam**2 * np.sqrt(self.EI / (self.mass_per_length * self.length**4))

    @property
    def frequency_hz(self) -> NDArray[np.float64]:
        """Natural frequencies in Hz."""
        return self.omega / (2 * np.pi)

    @property
    def beta(self) -> NDArray[np.float64]:
        """Wave numbers β = λ/L (1/m)."""
        return self.lam / self.length

    def shape(self, x: ArrayLike, derivative: int = 0) -> NDArray[np.float64]:
        """d^k φn/dx^k at positions ``x`` (m); shape (N, len(x)). ``derivative`` in 0..4."""
        if derivative not in range(5):
            raise ValueError(f"derivative = {derivative!r} is not allowed; expected 0..4")
        x = np.atleast_1d(np.asarray(x, dtype=float))
        xi = x / self.length
        lam = self.lam[:, None]
        basis = _basis(lam, xi[None, :], derivative)  # (N, nx, 4)
        vals = np.einsum("nxa,na->nx", basis, self.coef)
        return vals * (self.lam[:, None] / self.length) ** derivative

    @cached_property
    def tip_value(self) -> NDArray[np.float64]:
        """φn(L)."""
        return self.shape([self.length])[:, 0]

    @cached_property
    def tip_slope(self) -> NDArray[np.float64]:
        """φn'(L)."""
        return self.shape([self.length], 1)[:, 0]

    @cached_property
    def quadrature(self) -> Quadrature:
        """Gauss rule that integrates products of these modes to machine precision."""
        return Quadrature.for_modes(self.length, float(self.lam[-1]))

    @cached_property
    def integrals(self) -> "ModalIntegrals":
        """The modal integrals of the equations of motion."""
        return ModalIntegrals.of(self)

    def truncated(self, k: int) -> "BeamModes":
        """The first ``k`` of these modes (the same eigenfunctions, fewer of them)."""
        if not 1 <= k <= self.n:
            raise ValueError(f"keep = {k!r} is not allowed; expected 1..{self.n}")
        return BeamModes(self.length, self.mass_per_length, self.EI, self.tip, self.lam[:k], self.coef[:k])

    def integral_rule(self, x: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(nodes, weights) of the Gauss rule on [0, x]: the nodes of :attr:`quadrature`'s full panels below x,
        then ``points`` Gauss nodes on the partial panel [edge, x]. At x = L it is :attr:`quadrature` itself."""
        quad = self.quadrature
        panels, npt = quad.panels, quad.points
        g, gw = gauss_legendre(npt)
        edges = np.linspace(0.0, self.length, panels + 1)
        p = int(np.clip(np.searchsorted(edges, x, side="right") - 1, 0, panels - 1))
        a, hx = edges[p], float(x) - edges[p]
        nodes = np.concatenate([quad.x[: p * npt], a + 0.5 * hx * (g + 1.0)])
        weights = np.concatenate([quad.w[: p * npt], 0.5 * hx * gw])
        return nodes, weights

    def integral_to(self, x: ArrayLike, f) -> NDArray:
        """∫₀ˣ f(ξ) dξ at positions ``x`` by :meth:`integral_rule` (vectorized over x); ``f`` maps nodes (m,) to
        values (..., m). Shape (..., len(x))."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        quad = self.quadrature
        panels, npt = quad.panels, quad.points
        g, gw = gauss_legendre(npt)
        edges = np.linspace(0.0, self.length, panels + 1)
        fq = f(quad.x)
        full = (fq.reshape(*fq.shape[:-1], panels, npt) * quad.w.reshape(panels, npt)).sum(-1)
        cum = np.concatenate([np.zeros(full.shape[:-1] + (1,), full.dtype), np.cumsum(full, axis=-1)], axis=-1)
        p = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, panels - 1)
        a = edges[p]
        hx = x - a
        xs = (a[:, None] + 0.5 * hx[:, None] * (g[None, :] + 1.0)).ravel()
        fs = f(xs)
        part = (fs.reshape(*fs.shape[:-1], x.size, npt) * (0.5 * hx[:, None] * gw[None, :])).sum(-1)
        return cum[..., p] + part

    def slope_gram_at(self, x: ArrayLike) -> NDArray[np.float64]:
        """G_ij(x) = ∫₀ˣ φi' φj' dξ at positions ``x``; shape (len(x), N, N).

        The axial foreshortening of the beam is u(x) = −½ Σ G_ij(x) e_i e_j.
        """
        def prod(nodes):
            d1 = self.shape(nodes, 1)
            return d1[:, None, :] * d1[None, :, :]

        return np.moveaxis(self.integral_to(x, prod), -1, 0)

    def nodes(self) -> NDArray[np.float64]:
        """Number of sign changes of each shape inside (0, L): mode n has n − 1."""
        x = np.linspace(0, self.length, 40 * self.n + 200)[1:-1]
        v = self.shape(x)
        return np.sum(np.sign(v[:, 1:]) * np.sign(v[:, :-1]) < 0, axis=1)


@dataclass(frozen=True)
class ModalIntegrals:
    """Integrals over the beam (tip body excluded unless named).

    mass : ∫ρ dx; first : ∫ρ φ; first_x : ∫ρ x φ; gram : ∫ρ φi φj;
    gram_total : gram + tip-body terms (= identity); stiffness : ∫EI φi'' φj'' (= diag ω²);
    slope_gram : ∫ φi' φj'; centrifugal : ∫ N(x) φi' φj' with N(x) = ∫ₓᴸ ρ ξ dξ + M L
    (axial force per Ω² in a link spun about its root; Southwell stiffening).
    """

    mass: float
    first: NDArray[np.float64]
    first_x: NDArray[np.float64]
    gram: NDArray[np.float64]
    gram_total: NDArray[np.float64]
    stiffness: NDArray[np.float64]
    slope_gram: NDArray[np.float64]
    centrifugal: NDArray[np.float64]

    @classmethod
    def of(cls, modes: BeamModes) -> "ModalIntegrals":
        q = modes.quadrature
        rho, L = modes.mass_per_length, modes.length
        phi = modes.shape(q.x)
        d1 = modes.shape(q.x, 1)
        d2 = modes.shape(q.x, 2)
        w = q.w
        gram = (phi * rho * w) @ phi.T
        tip = np.stack([modes.tip_value, modes.tip_slope], axis=1)  # (N, 2)
        mt = np.array([[modes.tip.mass, modes.tip.first_moment], [modes.tip.first_moment, modes.tip.inertia]])
        axial = rho * (L**2 - q.x**2) / 2 + modes.tip.mass * L
        return cls(
            mass=rho * L,
            first=phi @ (rho * w),
            first_x=phi @ (rho * q.x * w),
            gram=gram,
            gram_total=gram + tip @ mt @ tip.T,
            stiffness=(d2 * modes.EI * w) @ d2.T,
            slope_gram=(d1 * w) @ d1.T,
            centrifugal=(d1 * axial * w) @ d1.T,
        )


def _null_vector(mat: NDArray) -> NDArray:
    scale = np.max(np.abs(mat), axis=-1, keepdims=True)
    _, _, vt = np.linalg.svd(mat / scale)
    return vt[-1]


def beam_modes(
    length: float,
    mass_per_length: float,
    EI: float,
    n_modes: int,
    tip: TipBody | None = None,
) -> BeamModes:
    """Compute ``n_modes`` mass-normalized modes of a clamped beam with tip body ``tip``.

    Parameters
    ----------
    length, mass_per_length, EI : beam length (m), mass per length (kg/m), bending stiffness (N m²).
    n_modes : 1..40.
    tip : rigid body clamped at the tip (default: none, the clamped–free beam).
    """
    for name, v in (("length", length), ("mass_per_length", mass_per_length), ("EI", EI)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"beam: field '{name}' = {v!r} is not allowed; expected a finite number > 0")
    tip = tip or TipBody()
    rho, L = mass_per_length, length
    a, b, s = tip.mass / (rho * L), tip.inertia / (rho * L**3), tip.first_moment / (rho * L**2)
    lam = frequency_roots(n_modes, a, b, s)
    coef = np.array([_null_vector(_boundary_matrix(np.array(l), a, b, s)) for l in lam])
    raw = BeamModes(L, rho, EI, tip, lam, coef)
    # normalize: ∫ρφ² + tip terms = 1, tip deflection positive
    q = raw.quadrature
    phi = raw.shape(q.x)
    tv, ts = raw.tip_value, raw.tip_slope
    norm2 = (phi**2) @ (rho * q.w) + tip.mass * tv**2 + 2 * tip.first_moment * tv * ts + tip.inertia * ts**2
    scale = 1.0 / np.sqrt(norm2)
    ref = np.where(np.abs(tv) > 1e-8 * np.max(np.abs(phi), axis=1), tv, ts)
    scale = scale * np.where(ref < 0, -1.0, 1.0)
    return BeamModes(L, rho, EI, tip, lam, coef * scale[:, None])
