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
    mtip: NDArray  # (nl,) tip point mass
    Jtip: NDArray  # (nl,) tip body inertia about its centre
    I0: NDArray  # (nl,) hub + tip inertia (the rotary part of Iaa)
    npan: NDArray  # (nl,) int64 quadrature panels of the exact beam
    xg: NDArray  # (nl, G) quadrature nodes (exact beam; G = panels × points)
    mg: NDArray  # (nl, G) ρ × weight
    phig: NDArray  # (nl, N, G) φ at the nodes
    dphig: NDArray  # (nl, N, G) φ' at the nodes
    Sp: NDArray  # (nl, P, P) running-integral matrix of one panel
    Wp: NDArray  # (nl, P) weights of one panel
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
    lin: NDArray  # (16, N) per-link modal vectors
    X: NDArray  # (2, N, N)
    W3: NDArray  # (N, N, N)
    act: NDArray  # (nq,) int64 active columns
    md: NDArray  # (8, N) per-mode link sums: Σm D, Σm (Er)·D, Σm D·r, Σm D·Eṙ, Σm D·β, D(L)
    Mb: NDArray  # (N, N) modal block Σm DᵀD (+ tip inertia)
    gp: NDArray  # (2, N, P) exact beam: integrands of D over one panel
    gv: NDArray  # (6, P) exact beam: integrands of r, ṙ, β over one panel
    dn: NDArray  # (2, N) D at the current node
    dst: NDArray  # (2, N) D's running integral at the panel start
    acc: NDArray  # (9,) the link's scalar sums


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
                                     "xg", "mg", "phig", "dphig", "Sp", "Wp")}
    m0, m1, Iaa = np.zeros(nl), np.zeros(nl), np.zeros(nl)
    mtip, Jtip, I0, npan = np.zeros(nl), np.zeros(nl), np.zeros(nl), np.zeros(nl, np.int64)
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
        mtip[i], Jtip[i], I0[i] = Mt, Jt, link.hub_inertia + Jt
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
            npan[i] = quad.panels
            rows["xg"][i] = quad.x
            rows["mg"][i] = link.mass_per_length * quad.w
            rows["phig"][i] = bm.shape(quad.x)
            rows["dphig"][i] = bm.shape(quad.x, 1)
            rows["Sp"][i] = quad.panel_integration()
            rows["Wp"][i] = quad.w[: quad.points]
    G = max([r.size for r in rows["xg"] if r is not None] + [1])
    P = max([r.size for r in rows["Wp"] if r is not None] + [1])
    shapes = {"P": (N,), "Qa": (N,), "TV": (N,), "TS": (N,), "Mphi": (N, N), "Mee": (N, N), "Gam": (N, N),
              "Gamx": (N, N), "GL": (N, N), "Lam": (N, N, N), "T": (N, N, N, N), "xg": (G,), "mg": (G,),
              "phig": (N, G), "dphig": (N, G), "Sp": (P, P), "Wp": (P,)}
    arrays = {k: _pad(v, shapes[k]) for k, v in rows.items()}
    return KernelData(
        nq=int(nq), nj=nl, grav=float(arm.gravity), slope=bool(arm.tip_slope_coupling), stiff=stiff, exact=exact,
        kind=np.array([0 if ld.modes is None else 1 for ld in links], dtype=np.int64),
        length=np.array([float(ld.link.length) for ld in links]),
        offset=np.array([ld.offset for ld in links], dtype=np.int64),
        nmodes=np.array([ld.n_modes for ld in links], dtype=np.int64),
        m0=m0, m1=m1, Iaa=Iaa, mtip=mtip, Jtip=Jtip, I0=I0, npan=npan,
        K=np.ascontiguousarray(K, dtype=float), D=np.ascontiguousarray(D, dtype=float),
        **arrays,
    )


def work(kd: KernelData, dtype=np.float64) -> Work:
    """Scratch for :func:`terms` / :func:`forces` (``dtype`` of the state)."""
    nq, N, P = kd.nq, kd.P.shape[1], kd.Sp.shape[1]
    z = lambda *s: np.zeros(s, dtype)  # noqa: E731
    return Work(M=z(nq, nq), c=z(nq), gy=z(nq), h=z(nq), A=z(2, nq), Ah=z(2, nq), a=z(nq), v2=z(8),
                lin=z(16, N), X=z(2, N, N), W3=z(N, N, N), act=np.zeros(nq, np.int64), md=z(8, N), Mb=z(N, N),
                gp=z(2, N, P), gv=z(6, P), dn=z(2, N), dst=z(2, N), acc=z(9))


@njit(cache=True, _nrt=False, inline="always")
def _second_order_link(li, q, qd, kd, w, z):
    """Link sums of a rigid link or a second-order beam, polynomials in e through the modal tensors.

    Returns (s1, s1d, sub, Iaa, rrd, wub, r(L), ṙ(L), β(L)) as 15 scalars (2-vectors flattened); the
    per-mode sums go into w.md, the modal block of M into w.Mb (upper triangle).
    """
    n = kd.nmodes[li]
    off = kd.offset[li]
    L = kd.length[li]
    lin, X, W3, md, Mb = w.lin, w.X, w.W3, w.md, w.Mb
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
        md[0, p] = -lin[0, p] if stiff else z
        md[1, p] = kd.P[li, p] + z
        md[2, p] = kd.Qa[li, p] + (lin[12, p] - 0.5 * lin[13, p] if stiff else z)
        md[3, p] = lin[3, p] + (-lin[2, p] + 0.5 * lin[10, p] if stiff else z)
        md[4, p] = lin[14, p] if stiff else z
        md[5, p] = lin[11, p] if stiff else z
        md[6, p] = -lin[9, p] if stiff else z
        md[7, p] = kd.TV[li, p] + z
        for r in range(p, n):
            mpr = kd.Mee[li, p, r] + z
            if stiff:
                for aa in range(n):
                    mpr += W3[p, aa, r] * q[off + aa]
            Mb[p, r] = mpr
    return s1x, s1y, s1dx, s1dy, sub, z, Iaa, rrd, wub, L + uL, wL, uLd, wLd, uLb, z


@njit(cache=True, _nrt=False, inline="always")
def _mass_point(m, rx, ry, vx, vy, bx, by, n, dn, md, Mb, acc):
    """Add a point of mass m at r with velocity v, velocity-product acceleration β and ∂r/∂e = dn to the
    link sums (acc: s1, s1d, sub, Iaa, rrd, wub; md: per-mode sums; Mb: Σ m DᵀD)."""
    acc[0] += m * rx
    acc[1] += m * ry
    acc[2] += m * vx
    acc[3] += m * vy
    acc[4] += m * bx
    acc[5] += m * by
    acc[6] += m * (rx * rx + ry * ry)
    acc[7] += m * (rx * vx + ry * vy)
    acc[8] += m * (rx * by - ry * bx)
    for p in range(n):
        dx = dn[0, p]
        dy = dn[1, p]
        md[0, p] += m * dx
        md[1, p] += m * dy
        md[2, p] += m * (rx * dy - ry * dx)
        md[3, p] += m * (rx * dx + ry * dy)
        md[4, p] += m * (vx * dy - vy * dx)
        md[5, p] += m * (bx * dx + by * dy)
        for r in range(p, n):
            Mb[p, r] += m * (dx * dn[0, r] + dy * dn[1, r])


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
    md, Mb, gp, gv, dn, dst, acc = w.md, w.Mb, w.gp, w.gv, w.dn, w.dst, w.acc
    npt = kd.Sp.shape[1]
    for k in range(9):
        acc[k] = z
    for p in range(n):
        for k in range(8):
            md[k, p] = z
        for r in range(p, n):
            Mb[p, r] = z
        dst[0, p] = z
        dst[1, p] = z
    # running integrals at the current panel's start: position remainders, velocity, β
    r0x = z
    r0y = z
    v0x = z
    v0y = z
    b0x = z
    b0y = z
    for k in range(kd.npan[li]):
        base = k * npt
        for j in range(npt):
            i = base + j
            psi = z
            psid = z
            for p in range(n):
                psi += kd.dphig[li, p, i] * q[off + p]
                psid += kd.dphig[li, p, i] * qd[off + p]
            hs = np.sin(0.5 * psi)
            hc = np.cos(0.5 * psi)
            sn = 2.0 * hs * hc
            c1 = -2.0 * hs * hs  # cos ψ − 1 without cancellation
            cs = 1.0 + c1
            gv[0, j] = c1
            gv[1, j] = sn - psi
            gv[2, j] = -sn * psid
            gv[3, j] = c1 * psid
            gv[4, j] = -cs * psid * psid
            gv[5, j] = -sn * psid * psid
            for p in range(n):
                dp = kd.dphig[li, p, i]
                gp[0, p, j] = -sn * dp
                gp[1, p, j] = c1 * dp
        for j in range(npt):
            i = base + j
            ix = r0x
            iy = r0y
            ivx = v0x
            ivy = v0y
            ibx = b0x
            iby = b0y
            for l in range(npt):
                sjl = kd.Sp[li, j, l]
                ix += sjl * gv[0, l]
                iy += sjl * gv[1, l]
                ivx += sjl * gv[2, l]
                ivy += sjl * gv[3, l]
                ibx += sjl * gv[4, l]
                iby += sjl * gv[5, l]
            wv = z
            wd = z
            for p in range(n):
                ph = kd.phig[li, p, i]
                wv += ph * q[off + p]
                wd += ph * qd[off + p]
                dx = dst[0, p]
                dy = dst[1, p] + ph
                for l in range(npt):
                    sjl = kd.Sp[li, j, l]
                    dx += sjl * gp[0, p, l]
                    dy += sjl * gp[1, p, l]
                dn[0, p] = dx
                dn[1, p] = dy
            _mass_point(kd.mg[li, i], kd.xg[li, i] + ix, wv + iy, ivx, wd + ivy, ibx, iby, n, dn, md, Mb, acc)
        # advance the running integrals to the next panel's start
        for l in range(npt):
            wl = kd.Wp[li, l]
            r0x += wl * gv[0, l]
            r0y += wl * gv[1, l]
            v0x += wl * gv[2, l]
            v0y += wl * gv[3, l]
            b0x += wl * gv[4, l]
            b0y += wl * gv[5, l]
            for p in range(n):
                dst[0, p] += wl * gp[0, p, l]
                dst[1, p] += wl * gp[1, p, l]
    # the tip: the point mass, the tip body's rotation ψ(L) = φ'(L)·e (linear in e)
    wL = z
    wLd = z
    for p in range(n):
        wL += kd.TV[li, p] * q[off + p]
        wLd += kd.TV[li, p] * qd[off + p]
        dn[0, p] = dst[0, p]
        dn[1, p] = dst[1, p] + kd.TV[li, p]
    rLx = L + r0x
    rLy = wL + r0y
    rLdx = v0x
    rLdy = wLd + v0y
    _mass_point(kd.mtip[li] + z, rLx, rLy, rLdx, rLdy, b0x, b0y, n, dn, md, Mb, acc)
    Jt = kd.Jtip[li]
    for p in range(n):
        md[6, p] = dn[0, p]
        md[7, p] = dn[1, p]
        md[2, p] += Jt * kd.TS[li, p]
        for r in range(p, n):
            Mb[p, r] += Jt * kd.TS[li, p] * kd.TS[li, r]
    return (acc[0], acc[1], acc[2], acc[3], acc[4], acc[5], acc[6] + kd.I0[li], acc[7], acc[8],
            rLx, rLy, rLdx, rLdy, b0x, b0y)


@njit(cache=True, _nrt=False, inline="always")
def terms(q, qd, kd, w):
    """M, c and gy (Σ m ∂p_y/∂q) into ``w``; returns the gravity potential. The tip position is w.v2[0:2]."""
    nq = kd.nq
    nj = kd.nj
    M, c, gy, A, Ah, a, v2, md, Mb, act = w.M, w.c, w.gy, w.A, w.Ah, w.a, w.v2, w.md, w.Mb, w.act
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
            dx = md[0, p]
            dy = md[1, p]
            op = off + p
            for s in range(nact):
                j = act[s]
                M[j, op] += Ah[0, j] * dx + Ah[1, j] * dy + a[j] * md[2, p]
            for r in range(p, n):
                M[op, off + r] += Mb[p, r]
            c[op] += dx * bhx + dy * bhy - ad2 * md[3, p] + 2.0 * ad * md[4, p] + md[5, p]
            gy[op] += sa * dx + ca * dy
        # ---- the next link's origin: the (deflected) tip
        ErLx, ErLy = -rLy, rLx
        for s in range(nact):
            j = act[s]
            aj = a[j]
            A[0, j] += (ca * ErLx - sa * ErLy) * aj
            A[1, j] += (sa * ErLx + ca * ErLy) * aj
        for p in range(n):
            dx = md[6, p]
            dy = md[7, p]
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
