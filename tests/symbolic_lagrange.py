"""Independent equations of motion of a planar flexible arm by SymPy Lagrange equations.

A second formulation for the cross-check in ``test_crosscheck.py``; it shares nothing with
``flexarm.equations`` except the arm description and the mode shapes ``BeamModes.shape``.

Energies are written from the positions of the mass of the arm:

* rigid link i: centre of mass o_i + R(α_i)[com, 0] (mass), rotary inertia ``inertia − mass·com²``,
  hub and tip body rotating with α_i, tip mass at o_{i+1} = o_i + R(α_i)[L, 0];
* flexible link i: the beam point o_i + R(α_i)[x + u(x), w(x)], w = Σ φ_k(x) e_k,
  u = −½ Σ G_kl(x) e_k e_l (geometric stiffening; G_kl(x) = ∫₀ˣ φ_k' φ_l'), the next joint at the
  tip point x = L, the tip body rotating with α_i + w'(L), the hub with α_i.

Velocities are the time derivatives (chain rule over q) of the position components in each
link's frame, r ↦ v = α̇ E r + ṙ, and |ṗ|² = Σ_jk v_jᵀ R(α_k − α_j) v_k over the segments from the
base to the point (R orthogonal); this keeps T free of unsimplified cos² + sin² products.
For a beam, ½|ṗ|² and g·p_y are expanded into polynomials in placeholder symbols for the
x-dependent quantities (x, φ_k(x), G_kl(x)); each monomial of placeholders is replaced by its
integral ρ∫₀ᴸ (monomial) dx, computed with a 240-node Gauss–Legendre rule on [0, L] (and G_kl at
those nodes by a 96-node Gauss rule on each [0, x_j]). Then

    M = ∂²T/∂q̇∂q̇,   c = (∂²T/∂q̇∂q) q̇ − ∂T/∂q,   g = ∂V_g/∂q,

and K = ∫EI φ''φ'' (same quadrature), D = kelvin_voigt·K + diag(2ζω).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np
import sympy as sp

from flexarm.description import Arm, FlexibleLink

__all__ = ["SymbolicModel", "derive"]

_N_OUTER = 240
_N_INNER = 96


def _gauss(a: float, b: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    g, w = np.polynomial.legendre.leggauss(n)
    return a + 0.5 * (b - a) * (g + 1.0), 0.5 * (b - a) * w


@dataclass
class _BeamTables:
    """Node values of the placeholders on one beam, and the tip constants."""

    x: np.ndarray  # (n,)
    w: np.ndarray  # (n,) Gauss weights (no ρ)
    phi: np.ndarray  # (N, n)
    G: np.ndarray  # (N, N, n)
    phi_L: np.ndarray  # (N,)
    dphi_L: np.ndarray  # (N,)
    G_L: np.ndarray  # (N, N)
    K: np.ndarray  # (N, N) ∫EI φ''φ''


def _beam_tables(bm) -> _BeamTables:
    L = float(bm.length)
    x, w = _gauss(0.0, L, _N_OUTER)
    phi = bm.shape(x, 0)
    N = phi.shape[0]
    # G_kl(x_j) = ∫_0^{x_j} φ_k' φ_l' dξ: an own Gauss rule on each [0, x_j]
    gi, wi = np.polynomial.legendre.leggauss(_N_INNER)
    xs = 0.5 * x[:, None] * (gi[None, :] + 1.0)  # (n, m)
    ws = 0.5 * x[:, None] * wi[None, :]
    d1 = bm.shape(xs.ravel(), 1).reshape(N, x.size, _N_INNER)
    G = np.einsum("kjm,ljm,jm->klj", d1, d1, ws)
    xl, wl = _gauss(0.0, L, _N_OUTER)
    d1L = bm.shape(xl, 1)
    G_L = (d1L * wl) @ d1L.T
    d2 = bm.shape(xl, 2)
    K = (d2 * (bm.EI * wl)) @ d2.T
    return _BeamTables(
        x=x, w=w, phi=phi, G=G,
        phi_L=bm.shape(np.array([L]), 0)[:, 0], dphi_L=bm.shape(np.array([L]), 1)[:, 0],
        G_L=0.5 * (G_L + G_L.T), K=0.5 * (K + K.T),
    )


@dataclass
class SymbolicModel:
    """Lambdified Lagrange equations: ``terms(q, qd) -> (M, c, g, V_g)``, constant ``K``, ``D``."""

    n_q: int
    K: np.ndarray
    D: np.ndarray
    _f: Callable

    def terms(self, q, qd) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        M, c, g, V = self._f(*np.asarray(q, float), *np.asarray(qd, float))
        return (np.asarray(M, float), np.asarray(c, float).reshape(-1),
                np.asarray(g, float).reshape(-1), float(V))

    def forces(self, q, qd) -> tuple[np.ndarray, np.ndarray]:
        """(M, h), h = c + D q̇ + K q + g."""
        M, c, g, _ = self.terms(q, qd)
        q, qd = np.asarray(q, float), np.asarray(qd, float)
        return M, c + self.D @ qd + self.K @ q + g


def derive(arm: Arm, modes: Mapping[int, object]) -> SymbolicModel:
    """Lagrange equations of ``arm`` with modes ``modes`` (0-based link index → BeamModes)."""
    n = arm.n_links
    sizes = {i: modes[i].n for i in arm.flexible_indices}
    n_q = n + sum(sizes.values())
    q = sp.symbols(f"q0:{n_q}")
    qd = sp.symbols(f"qd0:{n_q}")
    grav = float(arm.gravity)
    half = sp.Rational(1, 2)

    def rate(expr):
        """d/dt of an expression of q."""
        return sp.Add(*[sp.diff(expr, qj) * vj for qj, vj in zip(q, qd)])

    def local_velocity(alpha, r):
        """(α, v): the velocity of R(α) r is R(α) v with v = α̇ E r + ṙ (E = rotation by +90°)."""
        ad = rate(alpha)
        return alpha, (-ad * r[1] + rate(r[0]), ad * r[0] + rate(r[1]))

    def speed2(segments):
        """|Σ_j R(α_j) v_j|² = Σ_jk v_jᵀ R(α_k − α_j) v_k (R orthogonal, R_jᵀR_k = R(α_k − α_j))."""
        out = []
        for j, (aj, vj) in enumerate(segments):
            out.append(vj[0] ** 2 + vj[1] ** 2)
            for ak, vk in segments[j + 1 :]:
                d = ak - aj
                out.append(2 * (sp.cos(d) * (vj[0] * vk[0] + vj[1] * vk[1])
                                + sp.sin(d) * (vj[1] * vk[0] - vj[0] * vk[1])))
        return sp.Add(*out)

    K = np.zeros((n_q, n_q))
    D = np.zeros((n_q, n_q))
    T = []
    V = []
    chain: list = []  # the segments from the base to joint i: ȯ_i = Σ R(α_j) v_j
    o_y = sp.Integer(0)  # height of joint i
    alpha = sp.Integer(0)
    offset = n
    for i, link in enumerate(arm.links):
        alpha = alpha + q[i]
        ca, sa = sp.cos(alpha), sp.sin(alpha)
        alpha_d = rate(alpha)
        T.append(half * link.hub_inertia * alpha_d**2)
        if not isinstance(link, FlexibleLink):
            com = (sp.Float(link.com), sp.Integer(0))
            T.append(half * link.mass * speed2(chain + [local_velocity(alpha, com)]))
            T.append(half * (link.inertia - link.mass * link.com**2) * alpha_d**2)
            V.append(link.mass * grav * (o_y + sa * link.com))
            chain = chain + [local_velocity(alpha, (sp.Float(link.length), sp.Integer(0)))]
            o_y = o_y + sa * link.length
            T.append(half * link.tip_mass * speed2(chain))
            T.append(half * link.tip_inertia * alpha_d**2)
            V.append(link.tip_mass * grav * o_y)
            continue
        bm = modes[i]
        N = sizes[i]
        tab = _beam_tables(bm)
        rho = float(link.mass_per_length)
        e = q[offset : offset + N]
        # placeholders for x, φ_k(x), G_kl(x) (G symmetric: one symbol per k <= l)
        X = sp.Symbol(f"X_{i}")
        P = sp.symbols(f"P_{i}_0:{N}")
        Gs = {}
        for k in range(N):
            for l in range(k, N):
                Gs[k, l] = Gs[l, k] = sp.Symbol(f"G_{i}_{k}{l}")
        values = {X: tab.x}
        values.update({P[k]: tab.phi[k] for k in range(N)})
        values.update({Gs[k, l]: tab.G[k, l] for k in range(N) for l in range(k, N)})
        stiff = arm.geometric_stiffening
        w = sp.Add(*[P[k] * e[k] for k in range(N)])
        u = -half * sp.Add(*[Gs[k, l] * e[k] * e[l] for k in range(N) for l in range(N)]) if stiff else sp.Integer(0)
        r = (X + u, w)
        T.append(_integrate(half * speed2(chain + [local_velocity(alpha, r)]), values, tab.w, rho))
        V.append(_integrate(grav * (o_y + sa * r[0] + ca * r[1]), values, tab.w, rho))
        # tip point x = L: the next joint and the tip body
        wL = sp.Add(*[float(tab.phi_L[k]) * e[k] for k in range(N)])
        uL = (-half * sp.Add(*[float(tab.G_L[k, l]) * e[k] * e[l] for k in range(N) for l in range(N)])
              if stiff else sp.Integer(0))
        slope = sp.Add(*[float(tab.dphi_L[k]) * e[k] for k in range(N)])
        rL = (link.length + uL, wL)
        chain = chain + [local_velocity(alpha, rL)]
        o_y = o_y + sa * rL[0] + ca * rL[1]
        T.append(half * link.tip_mass * speed2(chain))
        T.append(half * link.tip_inertia * rate(alpha + slope) ** 2)
        V.append(link.tip_mass * grav * o_y)
        if arm.tip_slope_coupling:
            alpha = alpha + slope
        # stiffness and damping of this link
        s = slice(offset, offset + N)
        K[s, s] = tab.K
        block = link.kelvin_voigt * tab.K
        if link.damping_ratio is not None:
            block = block + np.diag(2.0 * np.asarray(link.damping_ratio[:N]) * bm.omega)
        D[s, s] = block
        offset += N

    T = sp.expand(sp.Add(*T))
    V = sp.expand(sp.Add(*V))
    p_T = [sp.diff(T, v) for v in qd]  # ∂T/∂q̇_a, linear in q̇
    M = sp.zeros(n_q, n_q)
    for a in range(n_q):
        for b in range(a, n_q):
            M[a, b] = M[b, a] = sp.diff(p_T[a], qd[b])
    c = sp.Matrix([
        sp.Add(*[sp.diff(p_T[a], q[b]) * qd[b] for b in range(n_q)]) - sp.diff(T, q[a])
        for a in range(n_q)
    ])
    g = sp.Matrix([sp.diff(V, qj) for qj in q])
    f = sp.lambdify([*q, *qd], [M, c, g, V], modules="numpy", cse=True)
    return SymbolicModel(n_q=n_q, K=K, D=D, _f=f)


def _integrate(expr, values: Mapping[sp.Symbol, np.ndarray], weights: np.ndarray, rho: float):
    """ρ∫₀ᴸ expr dx: expand in the placeholders, replace each monomial by its quadrature."""
    syms = tuple(values)
    parts = []
    cache: dict = {}
    for term in sp.Add.make_args(sp.expand(expr)):
        coeff, mono = term.as_independent(*syms, as_Add=False)
        if mono not in cache:
            vals = np.ones_like(weights)
            for sym, power in mono.as_powers_dict().items():
                if sym == 1:
                    continue
                vals = vals * values[sym] ** int(power)
            cache[mono] = rho * float(vals @ weights)
        parts.append(coeff * cache[mono])
    return sp.Add(*parts)
