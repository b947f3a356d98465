"""The one evaluation of the equations of motion: modal tensors and a compiled base-to-tip pass.

    M(q) q̈ + c(q, q̇) + D q̇ + K q + g(q) = B τ

Every body of link i moves with the link's base frame (origin oᵢ, angle αᵢ). A point of the link at
r(x) = [x + u(x), w(x)] in that frame, w = φ(x)·e and u = −½ eᵀG(x)e (the foreshortening), has the
local Jacobian Ĵ = Â + E r aᵀ + D(x) S (Â = Rᵀ∂o/∂q, a = ∂α/∂q, D = ∂r/∂e, S the link's modal columns)
and the local velocity-product acceleration b̂ − α̇² r + 2α̇ E ṙ + [ü|q̈=0, 0]. Kane's form
M = Σ m ĴᵀĴ, c = Σ m Ĵᵀ(bias) then needs, per link, only integrals over the link's mass measure
(beam ρ dx plus the tip point mass) of products of φ(x) and G(x) — which are constant modal tensors:

    m0 = ∫dμ, m1 = ∫x dμ, m2 = ∫x² dμ, P = ∫φ, Q = ∫xφ, Mφ = ∫φφᵀ, Γ = ∫G, Γx = ∫xG,
    Λₖₐᵦ = ∫φₖ Gₐᵦ, Tₐᵦ꜀ₔ = ∫Gₐᵦ G꜀ₔ.

They are computed once, when the model is built, with the Gauss rule that integrates the mode
products exactly (`docs/derivation.md`); an evaluation is then a polynomial of degree ≤ 4 in the
link's modal coordinates and its cost does not depend on the number of quadrature nodes. The
node-sum assembly the tensors replace is kept in the tests as an oracle (`tests/oracle.py`).

With ``beam_kinematics = "exact"`` a flexible link's modes are the slope angle ψ = φ'·e and its points
are r(x) = ∫₀ˣ (cos ψ, sin ψ); the same link sums are then no longer polynomials in e and are evaluated
on the beam's quadrature nodes (:func:`_exact_link`) instead of from the tensors
(:func:`_second_order_link`). Both return the same sums, which one base-to-tip assembly turns into M,
c and g (``docs/derivation.md``, "Exact beam kinematics").

Data and scratch are named tuples (:class:`KernelData`, :class:`Work`): the model is immutable data,
a :class:`Work` is per-run scratch (allocated once; the compiled functions never allocate). The
functions are dtype-generic, so complex-step derivatives pass through them.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

__all__ = ["KernelData", "Work", "kernel_data", "work", "terms", "forces", "accel", "chol_solve", "lu_factor",
           "lu_solve", "energy_series"]


class KernelData(NamedTuple):
    """The model as arrays (one row per link, modal axes padded to the largest mode count)."""

    nq: int
    nj: int
    grav: float
    slope: bool  # tip-slope coupling
    stiff: bool  # second-order foreshortening tensors present (geometric stiffening, second-order beam)
    exact: bool  # flexible links with the exact centreline (node data below)
    kind: NDArray  # (nl,) 0 rigid, 1 flexible
    length: NDArray  # (nl,)
    offset: NDArray  # (nl,) first modal coordinate of the link in q
    nmodes: NDArray  # (nl,)
    m0: NDArray  # (nl,) mass moving with the link frame (beam + tip point, or rigid + tip point)
    m1: NDArray  # (nl,) its first moment along the link axis
    Iaa: NDArray  # (nl,) constant part of the inertia about the joint (hub, rigid, tip inertia; beam/tip x² terms)
    P: NDArray  # (nl, N) ∫φ dμ
    Qa: NDArray  # (nl, N) ∫xφ dμ + J_tip φ'(L)
    Mphi: NDArray  # (nl, N, N) ∫φφᵀ dμ
    Mee: NDArray  # (nl, N, N) ∫φφᵀ dμ + J_tip φ'(L)φ'(L)ᵀ
    Gam: NDArray  # (nl, N, N) ∫G dμ
    Gamx: NDArray  # (nl, N, N) ∫xG dμ
    Lam: NDArray  # (nl, N, N, N) ∫φₖ Gₐᵦ dμ
    T: NDArray  # (nl, N, N, N, N) ∫Gₐᵦ G꜀ₔ dμ
    TV: NDArray  # (nl, N) φ(L)
    TS: NDArray  # (nl, N) φ'(L)
    GL: NDArray  # (nl, N, N) G(L)
    # the exact beam's data, packed in few arrays (every field is an argument of each compiled call):
    tipd: NDArray  # (nl, 4) tip point mass, tip body inertia, hub + tip inertia, quadrature panels
    xnode: NDArray  # (nl, 2 + 2N, G) per node (G = panels × points): x, ρ·weight, φ (N rows), φ' (N rows)
    xpanel: NDArray  # (nl, P + 1, P) the running-integral matrix of one panel (P rows), its weights
    K: NDArray  # (nq, nq)
    D: NDArray  # (nq, nq)


class Work(NamedTuple):
    """Scratch of one evaluation (dtype of the state: float64, or complex128 for complex steps)."""

    M: NDArray  # (nq, nq)
    c: NDArray  # (nq,) velocity terms
    gy: NDArray  # (nq,) Σ m ∂p_y/∂q
    h: NDArray  # (nq,) c + D q̇ + K q + g
    A: NDArray  # (2, nq) ∂o/∂q of the current link origin (base frame)
    Ah: NDArray  # (2, nq) the same in the link frame
    a: NDArray  # (nq,) ∂α/∂q
    v2: NDArray  # (8,) o, b, and 2-vectors
    lin: NDArray  # (24, N) per-link modal vectors; rows 16–23 the per-mode link sums (MD below)
    X: NDArray  # (3, N, N); X[2] the modal block Σm DᵀD (+ tip inertia)
    W3: NDArray  # (N, N, N)
    act: NDArray  # (nq,) int64 active columns
    xs: NDArray  # (2N + 6, P) exact beam, one panel: integrands of D (2N rows), of r, ṙ, β (6 rows)
    xv: NDArray  # (5, max(N, 9)) exact beam: D at the node (2 rows), D at the panel start (2), scalar sums


def _pad(rows: list[NDArray], shape: tuple[int, ...]) -> NDArray:
    out = np.zeros((len(rows),) + shape)
    for i, r in enumerate(rows):
        if r is not None and r.size:
            out[(i,) + tuple(slice(0, s) for s in r.shape)] = r
    return out


def kernel_data(arm, links, K: NDArray, D: NDArray, nq: int) -> KernelData:
    """Modal tensors of every link of ``arm`` (``links``: the model's per-link data with modes or None)."""
    nl = len(links)
    N = max([ld.n_modes for ld in links] + [1])
    flexible = any(ld.modes is not None for ld in links)
    exact = bool(arm.centreline == "exact" and flexible)
    stiff = bool(arm.centreline == "second-order" and flexible)
    rows = {k: [None] * nl for k in ("P", "Qa", "Mphi", "Mee", "Gam", "Gamx", "Lam", "T", "TV", "TS", "GL",
                                     "xnode", "xpanel")}
    m0, m1, Iaa = np.zeros(nl), np.zeros(nl), np.zeros(nl)
    tipd = np.zeros((nl, 4))
    for i, ld in enumerate(links):
        link = ld.link
        Mt, Jt, L = float(link.tip_mass), float(link.tip_inertia), float(link.length)
        if ld.modes is None:
            m0[i] = link.mass + Mt
            m1[i] = link.mass * link.com + Mt * L
            Iaa[i] = link.inertia + link.hub_inertia + Mt * L * L + Jt
            continue
        bm = ld.modes
        quad = bm.quadrature
        # the mass measure: Gauss nodes with ρ·weight, then the tip point mass at x = L
        x = np.append(quad.x, L)
        m = np.append(link.mass_per_length * quad.w, Mt)
        phi = np.concatenate([bm.shape(quad.x), bm.tip_value[:, None]], axis=1)  # (n, nodes)
        psi = bm.tip_slope
        m0[i] = float(m.sum())
        m1[i] = float(m @ x)
        Iaa[i] = float(m @ x**2) + link.hub_inertia + Jt
        tipd[i, :3] = Mt, Jt, link.hub_inertia + Jt
        rows["P"][i] = phi @ m
        rows["Qa"][i] = phi @ (m * x) + Jt * psi
        Mphi = (phi * m) @ phi.T
        rows["Mphi"][i] = Mphi
        rows["Mee"][i] = Mphi + Jt * np.outer(psi, psi)
        rows["TV"][i] = bm.tip_value
        rows["TS"][i] = psi
        if stiff:
            G = np.concatenate([bm.slope_gram_at(quad.x), bm.integrals.slope_gram[None]], axis=0)  # (nodes, n, n)
            rows["GL"][i] = bm.integrals.slope_gram
            rows["Gam"][i] = np.einsum("k,kab->ab", m, G)
            rows["Gamx"][i] = np.einsum("k,kab->ab", m * x, G)
            rows["Lam"][i] = np.einsum("k,pk,kab->pab", m, phi, G)
            rows["T"][i] = np.einsum("k,kab,kcd->abcd", m, G, G)
        if exact:
            tipd[i, 3] = quad.panels
            rows["xnode"][i] = (quad.x, link.mass_per_length * quad.w, bm.shape(quad.x), bm.shape(quad.x, 1))
            rows["xpanel"][i] = np.vstack([quad.panel_integration(), quad.w[None, : quad.points]])
    G = max([r[0].size for r in rows["xnode"] if r is not None] + [1])
    P = max([r.shape[1] for r in rows["xpanel"] if r is not None] + [1])
    for i, r in enumerate(rows["xnode"]):
        if r is not None:  # rows x, ρw, φ (padded to N), φ' (padded to N)
            packed = np.zeros((2 + 2 * N, G))
            x, m, ph, dph = r
            packed[0, : x.size], packed[1, : x.size] = x, m
            packed[2 : 2 + ph.shape[0], : x.size] = ph
            packed[2 + N : 2 + N + dph.shape[0], : x.size] = dph
            rows["xnode"][i] = packed
    shapes = {"P": (N,), "Qa": (N,), "TV": (N,), "TS": (N,), "Mphi": (N, N), "Mee": (N, N), "Gam": (N, N),
              "Gamx": (N, N), "GL": (N, N), "Lam": (N, N, N), "T": (N, N, N, N),
              "xnode": (2 + 2 * N, G), "xpanel": (P + 1, P)}
    arrays = {k: _pad(v, shapes[k]) for k, v in rows.items()}
    return KernelData(
        nq=int(nq), nj=nl, grav=float(arm.gravity), slope=bool(arm.tip_slope_coupling), stiff=stiff, exact=exact,
        kind=np.array([0 if ld.modes is None else 1 for ld in links], dtype=np.int64),
        length=np.array([float(ld.link.length) for ld in links]),
        offset=np.array([ld.offset for ld in links], dtype=np.int64),
        nmodes=np.array([ld.n_modes for ld in links], dtype=np.int64),
        m0=m0, m1=m1, Iaa=Iaa, tipd=tipd,
        K=np.ascontiguousarray(K, dtype=float), D=np.ascontiguousarray(D, dtype=float),
        **arrays,
    )


def work(kd: KernelData, dtype=np.float64) -> Work:
    """Scratch for :func:`terms` / :func:`forces` (``dtype`` of the state)."""
    nq, N, P = kd.nq, kd.P.shape[1], kd.xpanel.shape[2]
    z = lambda *s: np.zeros(s, dtype)  # noqa: E731
    return Work(M=z(nq, nq), c=z(nq), gy=z(nq), h=z(nq), A=z(2, nq), Ah=z(2, nq), a=z(nq), v2=z(8),
                lin=z(24, N), X=z(3, N, N), W3=z(N, N, N), act=np.zeros(nq, np.int64),
                xs=z(2 * N + 6, P), xv=z(5, max(N, 9)))


@njit(cache=True, _nrt=False, inline="always")
def _second_order_link(li, q, qd, kd, w, z):
    """Link sums of a rigid link or a second-order beam, polynomials in e through the modal tensors.

    Returns (s1, s1d, sub, Iaa, rrd, wub, r(L), ṙ(L), β(L)) as 15 scalars (2-vectors flattened); the
    per-mode sums go into rows 16–23 of w.lin, the modal block of M into w.X[2] (upper triangle).
    """
    n = kd.nmodes[li]
    off = kd.offset[li]
    L = kd.length[li]
    lin, X, W3 = w.lin, w.X, w.W3
    # ---- link sums as functions of the link's own modal coordinates
    s1x = kd.m1[li] + z
    s1y = z
    s1dx = z
    s1dy = z
    sub = z
    Iaa = kd.Iaa[li] + z
    rrd = z
    wub = z
    uL = z
    uLd = z
    uLb = z
    wL = z
    wLd = z
    # lin rows: 0 Ge, 1 Ged, 2 Gxe, 3 me, 4 med, 5 ca, 6 Dr, 7 DEr, 8 Dub, 9 GLe, 10 T1, 11 T3, 12 LA, 13 LB
    if n > 0:
        for p in range(n):
            ep = q[off + p]
            edp = qd[off + p]
            s1y += kd.P[li, p] * ep
            s1dy += kd.P[li, p] * edp
            wL += kd.TV[li, p] * ep
            wLd += kd.TV[li, p] * edp
            me = z
            med = z
            for r in range(n):
                me += kd.Mphi[li, p, r] * q[off + r]
                med += kd.Mphi[li, p, r] * qd[off + r]
            lin[3, p] = me
            lin[4, p] = med
        for p in range(n):
            Iaa += q[off + p] * lin[3, p]
            rrd += q[off + p] * lin[4, p]
        if kd.stiff:
            for p in range(n):
                ge = z
                ged = z
                gxe = z
                gle = z
                gled = z
                for r in range(n):
                    er = q[off + r]
                    edr = qd[off + r]
                    ge += kd.Gam[li, p, r] * er
                    ged += kd.Gam[li, p, r] * edr
                    gxe += kd.Gamx[li, p, r] * er
                    gle += kd.GL[li, p, r] * er
                    gled += kd.GL[li, p, r] * edr
                lin[0, p] = ge
                lin[1, p] = ged
                lin[2, p] = gxe
                lin[9, p] = gle
                ep = q[off + p]
                edp = qd[off + p]
                s1x -= 0.5 * ep * ge
                s1dx -= ep * ged
                sub -= edp * ged
                Iaa -= ep * gxe
                rrd -= edp * gxe
                uL -= 0.5 * ep * gle
                uLd -= ep * gled
                uLb -= edp * gled
            # Λ contractions: X[0][k, a] = Σ_b Λ[k,a,b] e_b, X[1][k, a] = Σ_b Λ[k,a,b] ė_b
            for k in range(n):
                for aa in range(n):
                    x0 = z
                    x1 = z
                    for bb in range(n):
                        lam = kd.Lam[li, k, aa, bb]
                        x0 += lam * q[off + bb]
                        x1 += lam * qd[off + bb]
                    X[0, k, aa] = x0
                    X[1, k, aa] = x1
            # T contractions: W3[k, a, l] = Σ_b T[k,a,l,b] e_b (symmetric in k, a)
            for k in range(n):
                for aa in range(k, n):
                    for l in range(n):
                        s = z
                        for bb in range(n):
                            s += kd.T[li, k, aa, l, bb] * q[off + bb]
                        W3[k, aa, l] = s
                        W3[aa, k, l] = s
            eT1 = z
            edT1 = z
            for k in range(n):
                t1 = z
                t3 = z
                la = z
                lb = z
                lc = z
                ldd = z
                le = z
                for l in range(n):
                    hkl = z
                    for aa in range(n):
                        hkl += W3[k, aa, l] * q[off + aa]
                        t3 += W3[l, aa, k] * qd[off + l] * qd[off + aa]
                    t1 += hkl * q[off + l]
                    la += q[off + l] * X[0, l, k]
                    lb += X[0, k, l] * q[off + l]
                    lc += qd[off + l] * X[0, l, k]
                    ldd += X[0, k, l] * qd[off + l]
                    le += X[1, k, l] * qd[off + l]
                lin[10, k] = t1
                lin[11, k] = t3
                lin[12, k] = la
                lin[13, k] = lb
                lin[14, k] = lc - ldd
                wub += q[off + k] * le
                eT1 += q[off + k] * t1
                edT1 += qd[off + k] * t1
            Iaa += 0.25 * eT1
            rrd += 0.5 * edT1
    for p in range(n):
        stiff = kd.stiff
        lin[16 + 0, p] = -lin[0, p] if stiff else z
        lin[16 + 1, p] = kd.P[li, p] + z
        lin[16 + 2, p] = kd.Qa[li, p] + (lin[12, p] - 0.5 * lin[13, p] if stiff else z)
        lin[16 + 3, p] = lin[3, p] + (-lin[2, p] + 0.5 * lin[10, p] if stiff else z)
        lin[16 + 4, p] = lin[14, p] if stiff else z
        lin[16 + 5, p] = lin[11, p] if stiff else z
        lin[16 + 6, p] = -lin[9, p] if stiff else z
        lin[16 + 7, p] = kd.TV[li, p] + z
        for r in range(p, n):
            mpr = kd.Mee[li, p, r] + z
            if stiff:
                for aa in range(n):
                    mpr += W3[p, aa, r] * q[off + aa]
            X[2, p, r] = mpr
    return s1x, s1y, s1dx, s1dy, sub, z, Iaa, rrd, wub, L + uL, wL, uLd, wLd, uLb, z


@njit(cache=True, _nrt=False, inline="always")
def _mass_point(m, rx, ry, vx, vy, bx, by, n, xv, lin, X):
    """Add a point of mass m at r with velocity v, velocity-product acceleration β and ∂r/∂e = xv[0:2] to the
    link sums (xv[4]: s1, s1d, sub, Iaa, rrd, wub; lin[16:22]: per-mode sums; X[2]: Σ m DᵀD)."""
    xv[4, 0] += m * rx
    xv[4, 1] += m * ry
    xv[4, 2] += m * vx
    xv[4, 3] += m * vy
    xv[4, 4] += m * bx
    xv[4, 5] += m * by
    xv[4, 6] += m * (rx * rx + ry * ry)
    xv[4, 7] += m * (rx * vx + ry * vy)
    xv[4, 8] += m * (rx * by - ry * bx)
    for p in range(n):
        dx = xv[0, p]
        dy = xv[1, p]
        lin[16 + 0, p] += m * dx
        lin[16 + 1, p] += m * dy
        lin[16 + 2, p] += m * (rx * dy - ry * dx)
        lin[16 + 3, p] += m * (rx * dx + ry * dy)
        lin[16 + 4, p] += m * (vx * dy - vy * dx)
        lin[16 + 5, p] += m * (bx * dx + by * dy)
        for r in range(p, n):
            X[2, p, r] += m * (dx * xv[0, r] + dy * xv[1, r])


@njit(cache=True, _nrt=False, inline="always")
def _exact_link(li, q, qd, kd, w, z):
    """Link sums of an exact (inextensible, slope-angle) beam by its quadrature nodes.

    The slope angle is ψ = φ'·e; a point is r(x) = (x + ∫₀ˣ(cos ψ − 1), w(x) + ∫₀ˣ(sin ψ − ψ)) with
    w = φ·e, so that only the nonlinear remainders are integrated numerically (panel by panel, with the
    running-integral matrix of the Gauss rule). ṙ = ∫(−sin ψ, cos ψ) ψ̇, β = −∫(cos ψ, sin ψ) ψ̇², and
    ∂r/∂eₚ = (−∫φₚ' sin ψ, φₚ + ∫φₚ'(cos ψ − 1)). Same returns as :func:`_second_order_link`.
    """
    n = kd.nmodes[li]
    off = kd.offset[li]
    L = kd.length[li]
    lin, X, xs, xv = w.lin, w.X, w.xs, w.xv
    npt = kd.xpanel.shape[2]
    N = kd.P.shape[1]
    for k in range(9):
        xv[4, k] = z
    for p in range(n):
        for k in range(8):
            lin[16 + k, p] = z
        for r in range(p, n):
            X[2, p, r] = z
        xv[2, p] = z
        xv[3, p] = z
    # running integrals at the current panel's start: position remainders, velocity, β
    r0x = z
    r0y = z
    v0x = z
    v0y = z
    b0x = z
    b0y = z
    for k in range(int(kd.tipd[li, 3])):
        base = k * npt
        for j in range(npt):
            i = base + j
            psi = z
            psid = z
            for p in range(n):
                psi += kd.xnode[li, 2 + N + p, i] * q[off + p]
                psid += kd.xnode[li, 2 + N + p, i] * qd[off + p]
            hs = np.sin(0.5 * psi)
            hc = np.cos(0.5 * psi)
            sn = 2.0 * hs * hc
            c1 = -2.0 * hs * hs  # cos ψ − 1 without cancellation
            cs = 1.0 + c1
            xs[2 * N + 0, j] = c1
            xs[2 * N + 1, j] = sn - psi
            xs[2 * N + 2, j] = -sn * psid
            xs[2 * N + 3, j] = c1 * psid
            xs[2 * N + 4, j] = -cs * psid * psid
            xs[2 * N + 5, j] = -sn * psid * psid
            for p in range(n):
                dp = kd.xnode[li, 2 + N + p, i]
                xs[p, j] = -sn * dp
                xs[N + p, j] = c1 * dp
        for j in range(npt):
            i = base + j
            ix = r0x
            iy = r0y
            ivx = v0x
            ivy = v0y
            ibx = b0x
            iby = b0y
            for l in range(npt):
                sjl = kd.xpanel[li, j, l]
                ix += sjl * xs[2 * N + 0, l]
                iy += sjl * xs[2 * N + 1, l]
                ivx += sjl * xs[2 * N + 2, l]
                ivy += sjl * xs[2 * N + 3, l]
                ibx += sjl * xs[2 * N + 4, l]
                iby += sjl * xs[2 * N + 5, l]
            wv = z
            wd = z
            for p in range(n):
                ph = kd.xnode[li, 2 + p, i]
                wv += ph * q[off + p]
                wd += ph * qd[off + p]
                dx = xv[2, p]
                dy = xv[3, p] + ph
                for l in range(npt):
                    sjl = kd.xpanel[li, j, l]
                    dx += sjl * xs[p, l]
                    dy += sjl * xs[N + p, l]
                xv[0, p] = dx
                xv[1, p] = dy
            _mass_point(kd.xnode[li, 1, i], kd.xnode[li, 0, i] + ix, wv + iy, ivx, wd + ivy, ibx, iby, n, xv, lin, X)
        # advance the running integrals to the next panel's start
        for l in range(npt):
            wl = kd.xpanel[li, npt, l]
            r0x += wl * xs[2 * N + 0, l]
            r0y += wl * xs[2 * N + 1, l]
            v0x += wl * xs[2 * N + 2, l]
            v0y += wl * xs[2 * N + 3, l]
            b0x += wl * xs[2 * N + 4, l]
            b0y += wl * xs[2 * N + 5, l]
            for p in range(n):
                xv[2, p] += wl * xs[p, l]
                xv[3, p] += wl * xs[N + p, l]
    # the tip: the point mass, the tip body's rotation ψ(L) = φ'(L)·e (linear in e)
    wL = z
    wLd = z
    for p in range(n):
        wL += kd.TV[li, p] * q[off + p]
        wLd += kd.TV[li, p] * qd[off + p]
        xv[0, p] = xv[2, p]
        xv[1, p] = xv[3, p] + kd.TV[li, p]
    rLx = L + r0x
    rLy = wL + r0y
    rLdx = v0x
    rLdy = wLd + v0y
    _mass_point(kd.tipd[li, 0] + z, rLx, rLy, rLdx, rLdy, b0x, b0y, n, xv, lin, X)
    Jt = kd.tipd[li, 1]
    for p in range(n):
        lin[16 + 6, p] = xv[0, p]
        lin[16 + 7, p] = xv[1, p]
        lin[16 + 2, p] += Jt * kd.TS[li, p]
        for r in range(p, n):
            X[2, p, r] += Jt * kd.TS[li, p] * kd.TS[li, r]
    return (xv[4, 0], xv[4, 1], xv[4, 2], xv[4, 3], xv[4, 4], xv[4, 5], xv[4, 6] + kd.tipd[li, 2], xv[4, 7], xv[4, 8],
            rLx, rLy, rLdx, rLdy, b0x, b0y)


@njit(cache=True, _nrt=False, inline="always")
def terms(q, qd, kd, w):
    """M, c and gy (Σ m ∂p_y/∂q) into ``w``; returns the gravity potential. The tip position is w.v2[0:2]."""
    nq = kd.nq
    nj = kd.nj
    M, c, gy, A, Ah, a, v2, lin, X, act = w.M, w.c, w.gy, w.A, w.Ah, w.a, w.v2, w.lin, w.X, w.act
    M[:, :] = 0.0
    c[:] = 0.0
    gy[:] = 0.0
    A[:, :] = 0.0
    a[:] = 0.0
    v2[:] = 0.0
    alpha = q[0] * 0.0
    z = q[0] * 0.0
    Vg = q[0] * 0.0
    nact = 0
    for li in range(nj):
        # active columns: joints 0..li and the modes of the links before li
        a[li] += 1.0
        act[nact] = li
        nact += 1
        if li > 0:
            # keep act sorted: joints first, then modes (modes of earlier links were appended already)
            for s in range(nact - 1, 0, -1):
                if act[s] < act[s - 1]:
                    t_ = act[s]
                    act[s] = act[s - 1]
                    act[s - 1] = t_
        alpha = alpha + q[li]
        ad = z
        for s in range(nact):
            ad += a[act[s]] * qd[act[s]]
        ca = np.cos(alpha)
        sa = np.sin(alpha)
        bx, by = v2[2], v2[3]
        bhx = ca * bx + sa * by
        bhy = -sa * bx + ca * by
        for s in range(nact):
            j = act[s]
            Ah[0, j] = ca * A[0, j] + sa * A[1, j]
            Ah[1, j] = -sa * A[0, j] + ca * A[1, j]
        n = kd.nmodes[li]
        off = kd.offset[li]
        m0 = kd.m0[li]
        # ---- link sums as functions of the link's own modal coordinates (link frame)
        if kd.exact and n > 0:
            s1x, s1y, s1dx, s1dy, subx, suby, Iaa, rrd, wub, rLx, rLy, rLdx, rLdy, bLx, bLy = _exact_link(
                li, q, qd, kd, w, z)
        else:
            s1x, s1y, s1dx, s1dy, subx, suby, Iaa, rrd, wub, rLx, rLy, rLdx, rLdy, bLx, bLy = _second_order_link(
                li, q, qd, kd, w, z)
        # ---- 2-vectors of the link sums
        Es1x, Es1y = -s1y, s1x
        Es1dx, Es1dy = -s1dy, s1dx
        ad2 = ad * ad
        Fx = m0 * bhx - ad2 * s1x + 2.0 * ad * Es1dx + subx
        Fy = m0 * bhy - ad2 * s1y + 2.0 * ad * Es1dy + suby
        cas = Es1x * bhx + Es1y * bhy + 2.0 * ad * rrd + wub
        # ---- joint/earlier-mode block
        for s in range(nact):
            j = act[s]
            Ahx, Ahy, aj = Ah[0, j], Ah[1, j], a[j]
            uj = Ahx * Es1x + Ahy * Es1y
            for s2 in range(s, nact):
                k = act[s2]
                Akx, Aky, ak = Ah[0, k], Ah[1, k], a[k]
                uk = Akx * Es1x + Aky * Es1y
                M[j, k] += m0 * (Ahx * Akx + Ahy * Aky) + uj * ak + aj * uk + Iaa * aj * ak
            c[j] += Ahx * Fx + Ahy * Fy + aj * cas
            gy[j] += sa * (m0 * Ahx + Es1x * aj) + ca * (m0 * Ahy + Es1y * aj)
        Vg += kd.grav * (m0 * v2[1] + sa * s1x + ca * s1y)
        for p in range(n):
            dx = lin[16 + 0, p]
            dy = lin[16 + 1, p]
            op = off + p
            for s in range(nact):
                j = act[s]
                M[j, op] += Ah[0, j] * dx + Ah[1, j] * dy + a[j] * lin[16 + 2, p]
            for r in range(p, n):
                M[op, off + r] += X[2, p, r]
            c[op] += dx * bhx + dy * bhy - ad2 * lin[16 + 3, p] + 2.0 * ad * lin[16 + 4, p] + lin[16 + 5, p]
            gy[op] += sa * dx + ca * dy
        # ---- the next link's origin: the (deflected) tip
        ErLx, ErLy = -rLy, rLx
        for s in range(nact):
            j = act[s]
            aj = a[j]
            A[0, j] += (ca * ErLx - sa * ErLy) * aj
            A[1, j] += (sa * ErLx + ca * ErLy) * aj
        for p in range(n):
            dx = lin[16 + 6, p]
            dy = lin[16 + 7, p]
            A[0, off + p] += ca * dx - sa * dy
            A[1, off + p] += sa * dx + ca * dy
        blx = -ad2 * rLx - 2.0 * ad * rLdy + bLx
        bly = -ad2 * rLy + 2.0 * ad * rLdx + bLy
        v2[2] += ca * blx - sa * bly
        v2[3] += sa * blx + ca * bly
        v2[0] += ca * rLx - sa * rLy
        v2[1] += sa * rLx + ca * rLy
        for p in range(n):
            act[nact] = off + p
            nact += 1
            if kd.slope:
                a[off + p] += kd.TS[li, p]
                alpha = alpha + kd.TS[li, p] * q[off + p]
    for i in range(nq):
        for j in range(i + 1, nq):
            M[j, i] = M[i, j]
    return Vg


@njit(cache=True, _nrt=False, inline="always")
def forces(q, qd, kd, w):
    """M into w.M and h = c + D q̇ + K q + g into w.h; returns the gravity potential."""
    Vg = terms(q, qd, kd, w)
    nq = kd.nq
    for i in range(nq):
        s = w.c[i] + kd.grav * w.gy[i]
        for j in range(nq):
            s += kd.D[i, j] * qd[j] + kd.K[i, j] * q[j]
        w.h[i] = s
    return Vg


@njit(cache=True, _nrt=False)
def energy_series(Q, QD, kd, w, T, Vg):
    """Kinetic energy ½ q̇ᵀM(q)q̇ into T[k] and the gravity potential into Vg[k] for every row of Q, QD."""
    nq = kd.nq
    for k in range(Q.shape[0]):
        Vg[k] = terms(Q[k], QD[k], kd, w)
        s = 0.0
        for i in range(nq):
            for j in range(nq):
                s += QD[k, i] * w.M[i, j] * QD[k, j]
        T[k] = 0.5 * s


@njit(cache=True, _nrt=False, inline="always")
def chol_solve(A, b):
    """Solve A x = b in place for symmetric positive-definite A (x in b, the factor in A's lower half).

    No conjugation, so that complex-step derivatives pass through. Returns False when A is not
    positive definite (b is then left as NaN).
    """
    n = b.size
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= A[j, k] * A[j, k]
        if not (s.real > 0.0):
            b[:] = np.nan
            return False
        d = np.sqrt(s)
        A[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= A[i, k] * A[j, k]
            A[i, j] = s / d
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= A[i, k] * b[k]
        b[i] = s / A[i, i]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= A[k, i] * b[k]
        b[i] = s / A[i, i]
    return True


@njit(cache=True, _nrt=False, inline="always")
def accel(q, qd, f, kd, w, out):
    """q̈ = M⁻¹ (f − h) into ``out``; False when M is not positive definite. Leaves M's factor in w.M."""
    forces(q, qd, kd, w)
    for i in range(out.size):
        out[i] = f[i] - w.h[i]
    return chol_solve(w.M, out)


@njit(cache=True, _nrt=False)
def lu_factor(A, piv):
    """LU factorization with partial pivoting in place; False when A is singular."""
    n = A.shape[0]
    for k in range(n):
        p = k
        big = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                p = i
        piv[k] = p
        if big == 0.0 or not np.isfinite(big):
            return False
        if p != k:
            for j in range(n):
                t = A[k, j]
                A[k, j] = A[p, j]
                A[p, j] = t
        inv = 1.0 / A[k, k]
        for i in range(k + 1, n):
            A[i, k] *= inv
            lik = A[i, k]
            for j in range(k + 1, n):
                A[i, j] -= lik * A[k, j]
    return True


@njit(cache=True, _nrt=False)
def lu_solve(A, piv, b):
    """Solve with the factors of :func:`lu_factor` in place (b becomes x)."""
    n = b.size
    for k in range(n):
        p = piv[k]
        if p != k:
            t = b[k]
            b[k] = b[p]
            b[p] = t
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= A[i, k] * b[k]
        b[i] = s
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= A[i, k] * b[k]
        b[i] = s / A[i, i]
