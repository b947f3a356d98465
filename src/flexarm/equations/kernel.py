"""The one evaluation of the equations of motion and of the arm's geometry: a compiled base-to-tip pass.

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

**Geometry.** :func:`link_point` is the one formula for a point of a link in its base frame (rigid,
linear, second-order or exact beam); :func:`frames` chains the links' tips from the base to the end
effector, and :func:`points` places arbitrary points of the links. :func:`forces` writes the same
frames into ``Work.frame`` as it assembles M; the tests check that both agree to round-off and
against closed forms. :func:`divergence_margin` is the one test of a state the model can no longer
describe (``docs/conventions.md``).

Data and scratch are named tuples with few arrays (:class:`KernelData`, :class:`Work`): each field is
an argument of every compiled call, so related rows are packed into one array and addressed by the
named row constants below. The model is immutable data, a :class:`Work` is per-run scratch
(allocated once; the compiled functions never allocate). The functions are dtype-generic, so
complex-step derivatives pass through them.
"""

from __future__ import annotations

import types
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ..compiled import by_ref, deref, native

__all__ = ["KernelData", "Work", "PointSet", "kernel_data", "work", "point_set", "forces", "forces_ref", "forces_c", "forces_c_ref",
           "accel", "accel_ref", "accel_c", "chol_solve", "chol_subst", "lu_factor", "lu_solve", "energy_series", "frames",
           "frames_series", "frames_series_c", "points_series", "deflection_series", "divergence_margin", "link_point", "FRAME_COLUMNS",
           "PANEL_TURN_LIMIT", "pack_t", "t_index"]

# rows of KernelData.ilink
KIND, OFFSET, NMODES, PANELS = 0, 1, 2, 3
# rows of KernelData.link
LEN, M0, M1, IAA, TIPM, TIPJ, HUBJ = 0, 1, 2, 3, 4, 5, 6
# rows of KernelData.vec (per mode)
VP, VQA, VTV, VTS = 0, 1, 2, 3
# rows of KernelData.mat (per pair of modes)
XMPHI, XMEE, XGAM, XGAMX, XGL = 0, 1, 2, 3, 4
# rows of Work.vq
VC, VGY, VH, VA = 0, 1, 2, 3
# columns of Work.frame (one row per link, then the end effector)
FOX, FOY, FALPHA, FTX, FTY = 0, 1, 2, 3, 4
FRAME_COLUMNS = ("origin_x", "origin_y", "angle", "tip_x", "tip_y")
# rows of Work.lin beyond the per-link modal vectors (0-15): per-mode link sums (16-23), exact-beam D (24-27),
# exact-beam scalar sums (28)
LS, XD, XS = 16, 24, 28
#: the exact beam's slope angle may turn by at most this much (rad) across one 16-node quadrature panel: the
#: limit of the states the node set integrates to 1e-10 (``docs/conventions.md``, divergence).
PANEL_TURN_LIMIT = 12.0
#: the geometric-stiffening sums of a link of at most this many modes accumulate each output in a register
#: (:func:`_stiffening_sums`).
FEW_MODES = 3


class KernelData(NamedTuple):
    """The model as arrays (one row per link, modal axes padded to the largest mode count N)."""

    nq: int
    nj: int
    grav: float
    slope: bool  # tip-slope coupling
    stiff: bool  # second-order foreshortening tensors present (geometric stiffening, second-order beam)
    exact: bool  # flexible links with the exact centreline (node data below)
    ilink: NDArray  # (nl, 4) int64: kind (0 rigid, 1 flexible), first modal coordinate in q, modes, panels
    link: NDArray  # (nl, 7): length, m0 (mass moving with the link frame), m1 (its first moment), Iaa (constant
    #                part of the inertia about the joint), tip point mass, tip body inertia, hub + tip inertia
    vec: NDArray  # (nl, 4, N): P = ∫φ dμ, Qa = ∫xφ dμ + J_tip φ'(L), φ(L), φ'(L)
    mat: NDArray  # (nl, 5, N, N): Mφ = ∫φφᵀ dμ, Mee = Mφ + J_tip φ'(L)φ'(L)ᵀ, Γ = ∫G dμ, Γx = ∫xG dμ, G(L)
    Lam: NDArray  # (nl, N, N, N) Λₖₐᵦ = ∫φₖ Gₐᵦ dμ, stored [k, b, a]
    T: NDArray  # (nl, n·n(n+1)/2·n) Tₖₐₗᵦ = ∫Gₖₐ Gₗᵦ dμ, packed (:func:`pack_t`): [b][pair k ≤ a][l]
    xnode: NDArray  # (nl, 2 + 2N, G) exact beam, per node (G = panels × points): x, ρ·weight, φ (N rows), φ' (N rows)
    xpanel: NDArray  # (nl, P + 1, P) exact beam: the running-integral matrix of one panel (P rows), its weights
    xrule: NDArray  # (nl, 1 + N, G) exact beam: the tip's rule for :func:`link_point` (node weights, φ' at nodes)
    KD: NDArray  # (2, nq, nq): K, D


class Work(NamedTuple):
    """Scratch of one evaluation (dtype of the state: float64, or complex128 for complex steps)."""

    M: NDArray  # (nq, nq)
    vq: NDArray  # (4, nq): c (velocity terms), gy (Σ m ∂p_y/∂q), h = c + D q̇ + K q + g, a = ∂α/∂q
    A: NDArray  # (2, 2, nq): ∂o/∂q of the current link origin in the base frame, and in the link frame
    lin: NDArray  # (29, max(N, 9)): per-link modal vectors (0-15), per-mode link sums (16-23), exact beam (24-28)
    X: NDArray  # (3, N, N): Λ contractions (0, 1), the modal block Σm DᵀD (2)
    W3: NDArray  # (N(N+1)/2·N,): the T contractions Σᵦ Tₖₐₗᵦ eᵦ, packed like T's rows ([pair k ≤ a][l])
    act: NDArray  # (nq,) int64 active columns
    xs: NDArray  # (2N + 6, P) exact beam, one panel: integrands of D (2N rows), of r, ṙ, β (6 rows)
    s: NDArray  # (4,): bias acceleration of the current link origin (2), spare
    frame: NDArray  # (nl + 1, 5): per link origin, angle and local tip (FRAME_COLUMNS); last row the end effector


class PointSet(NamedTuple):
    """Points of the links, precomputed from the modes for :func:`points_series` (second-order and exact)."""

    link: NDArray  # (np,) int64 link index (0-based)
    x: NDArray  # (np,) distance from the link's base (m)
    phi: NDArray  # (np, N) φ(x)
    G: NDArray  # (np, N, N) G(x) = ∫₀ˣ φ'φ'ᵀ (second-order beam)
    rule: NDArray  # (np, 1 + N, S) exact beam: weights of a Gauss rule on [0, x] (zero padded), φ' at its nodes


def _pad(rows: list[NDArray], shape: tuple[int, ...]) -> NDArray:
    out = np.zeros((len(rows),) + shape)
    for i, r in enumerate(rows):
        if r is not None and r.size:
            out[(i,) + tuple(slice(0, s) for s in r.shape)] = r
    return out


def pack_t(T: NDArray) -> NDArray:
    """The tensor Tₖₐₗᵦ (n, n, n, n), symmetric in (k, a), as :func:`_second_order_link` reads it: flat, b outermost,
    then the pairs k ≤ a (row by row: (0, 0), (0, 1), …, (1, 1), …), then l; see :func:`t_index`."""
    n = T.shape[0]
    k, a = np.triu_indices(n)
    return np.ascontiguousarray(T[k, a].transpose(2, 0, 1)).reshape(-1)  # (b, pair, l)


def t_index(n: int) -> NDArray:
    """(k, a, l, b) of every entry of :func:`pack_t`'s flat array, in its order, shape (n·n(n+1)/2·n, 4)."""
    k, a = np.triu_indices(n)
    b, p, l_ = np.meshgrid(np.arange(n), np.arange(k.size), np.arange(n), indexing="ij")
    return np.stack([k[p], a[p], l_, b], axis=-1).reshape(-1, 4)


def kernel_data(arm, links, K: NDArray, D: NDArray, nq: int) -> KernelData:
    """Modal tensors of every link of ``arm`` (``links``: the model's per-link data with modes or None)."""
    nl = len(links)
    N = max([ld.n_modes for ld in links] + [1])
    flexible = any(ld.modes is not None for ld in links)
    exact = bool(arm.centreline == "exact" and flexible)
    stiff = bool(arm.centreline == "second-order" and flexible)
    ilink = np.zeros((nl, 4), np.int64)
    link = np.zeros((nl, 7))
    vec = np.zeros((nl, 4, N))
    mat = np.zeros((nl, 5, N, N))
    rows = {k: [None] * nl for k in ("Lam", "T", "xnode", "xpanel")}
    for i, ld in enumerate(links):
        lk = ld.link
        Mt, Jt, L = float(lk.tip_mass), float(lk.tip_inertia), float(lk.length)
        ilink[i] = (0 if ld.modes is None else 1, ld.offset, ld.n_modes, 0)
        link[i, LEN] = L
        if ld.modes is None:
            link[i, M0] = lk.mass + Mt
            link[i, M1] = lk.mass * lk.com + Mt * L
            link[i, IAA] = lk.inertia + lk.hub_inertia + Mt * L * L + Jt
            continue
        bm = ld.modes
        n = bm.n
        quad = bm.quadrature
        # the mass measure: Gauss nodes with ρ·weight, then the tip point mass at x = L
        x = np.append(quad.x, L)
        m = np.append(lk.mass_per_length * quad.w, Mt)
        phi = np.concatenate([bm.shape(quad.x), bm.tip_value[:, None]], axis=1)  # (n, nodes)
        psi = bm.tip_slope
        link[i, M0] = float(m.sum())
        link[i, M1] = float(m @ x)
        link[i, IAA] = float(m @ x**2) + lk.hub_inertia + Jt
        link[i, TIPM], link[i, TIPJ], link[i, HUBJ] = Mt, Jt, lk.hub_inertia + Jt
        vec[i, VP, :n] = phi @ m
        vec[i, VQA, :n] = phi @ (m * x) + Jt * psi
        vec[i, VTV, :n] = bm.tip_value
        vec[i, VTS, :n] = psi
        Mphi = (phi * m) @ phi.T
        mat[i, XMPHI, :n, :n] = Mphi
        mat[i, XMEE, :n, :n] = Mphi + Jt * np.outer(psi, psi)
        if stiff:
            mat[i, XGL, :n, :n] = bm.integrals.slope_gram  # G(L): the tip's foreshortening
            G = np.concatenate([bm.slope_gram_at(quad.x), bm.integrals.slope_gram[None]], axis=0)  # (nodes, n, n)
            mat[i, XGAM, :n, :n] = np.einsum("k,kab->ab", m, G)
            mat[i, XGAMX, :n, :n] = np.einsum("k,kab->ab", m * x, G)
            # stored contiguous in the index that _second_order_link runs over innermost: Lam[p, b, a] = Λ[p, a, b]
            rows["Lam"][i] = np.einsum("k,pk,kab->pab", m, phi, G).transpose(0, 2, 1).copy()
            rows["T"][i] = pack_t(np.einsum("k,kab,kcd->abcd", m, G, G))
        if exact:
            ilink[i, PANELS] = quad.panels
            rows["xnode"][i] = (quad.x, lk.mass_per_length * quad.w, bm.shape(quad.x), bm.shape(quad.x, 1))
            rows["xpanel"][i] = np.vstack([quad.panel_integration(), quad.w[None, : quad.points]])
    G = max([r[0].size for r in rows["xnode"] if r is not None] + [1])
    P = max([r.shape[1] for r in rows["xpanel"] if r is not None] + [1])
    xrule = np.zeros((nl, 1 + N, G))
    for i, r in enumerate(rows["xnode"]):
        if r is not None:  # rows x, ρw, φ (padded to N), φ' (padded to N)
            packed = np.zeros((2 + 2 * N, G))
            x, m, ph, dph = r
            packed[0, : x.size], packed[1, : x.size] = x, m
            packed[2 : 2 + ph.shape[0], : x.size] = ph
            packed[2 + N : 2 + N + dph.shape[0], : x.size] = dph
            rows["xnode"][i] = packed
            xrule[i, 0, : x.size] = links[i].modes.quadrature.w
            xrule[i, 1 : 1 + dph.shape[0], : x.size] = dph
    N3 = N if stiff else 1  # the tensors exist for the second-order beam only
    return KernelData(
        nq=int(nq), nj=nl, grav=float(arm.gravity), slope=bool(arm.tip_slope_coupling), stiff=stiff, exact=exact,
        ilink=ilink, link=link, vec=vec, mat=mat,
        Lam=_pad(rows["Lam"], (N3, N3, N3)), T=_pad(rows["T"], (N3 * N3 * (N3 + 1) // 2 * N3,)),
        xnode=_pad(rows["xnode"], (2 + 2 * N, G)), xpanel=_pad(rows["xpanel"], (P + 1, P)), xrule=xrule,
        KD=np.ascontiguousarray(np.stack([K, D]), dtype=float),
    )


def work(kd: KernelData, dtype=np.float64) -> Work:
    """Scratch for :func:`forces` / :func:`frames` (``dtype`` of the state)."""
    nq, N, P, nl = kd.nq, kd.vec.shape[2], kd.xpanel.shape[2], kd.nj
    z = lambda *s: np.zeros(s, dtype)  # noqa: E731
    return Work(M=z(nq, nq), vq=z(4, nq), A=z(2, 2, nq), lin=z(29, max(N, 9)), X=z(3, N, N),
                W3=z(N * (N + 1) // 2 * N),
                act=np.zeros(nq, np.int64), xs=z(2 * N + 6, P), s=z(4), frame=z(nl + 1, 5))


def point_set(model, where, axial: bool = True) -> PointSet:
    """The :class:`PointSet` of the points ``where`` = [(link (0-based), x (m)), ...] of ``model``'s links.

    The exact beam's points get the Gauss rule of :meth:`~flexarm.modes.beam.BeamModes.integral_rule` on
    [0, x]: at x = L it is the kernel's own node set, so a tip placed here is the kernel's tip.
    ``axial=False`` leaves G(x) zero: the set is then for :func:`deflection_series` only, which does not read it.
    """
    kd = model.form.kd
    N = kd.vec.shape[2]
    where = [(int(li), float(x)) for li, x in where]
    npt = len(where)
    rules = []
    for li, x in where:
        bm = model.links[li].modes
        rules.append(bm.integral_rule(x) if (kd.exact and bm is not None) else (np.zeros(0), np.zeros(0)))
    S = max([r[0].size for r in rules] + [1])
    phi, G, rule = np.zeros((npt, N)), np.zeros((npt, N, N)), np.zeros((npt, 1 + N, S))
    for li in sorted({li for li, _ in where}):
        bm = model.links[li].modes
        if bm is None:
            continue
        ks = [k for k, (lk, _) in enumerate(where) if lk == li]
        xs = [where[k][1] for k in ks]
        n = bm.n
        phi[ks, :n] = bm.shape(xs).T  # every point of the link at once
        if kd.stiff and axial:
            G[ks, :n, :n] = bm.slope_gram_at(xs)
        for k in ks:
            nodes, weights = rules[k]
            if nodes.size:
                rule[k, 0, : nodes.size] = weights
                rule[k, 1 : 1 + n, : nodes.size] = bm.shape(nodes, 1)
    return PointSet(link=np.array([li for li, _ in where], np.int64).reshape(npt),
                    x=np.array([x for _, x in where], float).reshape(npt), phi=phi, G=G, rule=rule)


# ====================================================================== geometry


@njit(cache=True, _nrt=False, inline="always")
def link_point(li, q, kd, x, phi, G, rule):
    """(x + u(x), w(x)): the point at x of link li in its base frame — the one geometry of a link.

    Rigid (x, 0); linear beam (x, φ·e); second-order (x − ½ eᵀG(x)e, φ·e); exact (x + ∫₀ˣ(cos ψ − 1),
    φ·e + ∫₀ˣ(sin ψ − ψ)), ψ = φ'·e. The point is described by ``phi`` (N,) = φ(x), ``G`` (N, N) = G(x) and
    ``rule`` (1 + N, S): the weights of a Gauss rule on [0, x] and φ' at its nodes (the exact beam).
    """
    z = q[0] * 0.0
    if kd.ilink[li, KIND] == 0:
        return x + z, z
    n = kd.ilink[li, NMODES]
    off = kd.ilink[li, OFFSET]
    w = z
    u = z
    for p in range(n):
        w += phi[p] * q[off + p]
    if kd.exact:
        v = z
        for i in range(rule.shape[1]):
            wgt = rule[0, i]
            if wgt == 0.0:
                continue
            psi = z
            for p in range(n):
                psi += rule[1 + p, i] * q[off + p]
            hs = np.sin(0.5 * psi)
            u += wgt * (-2.0 * hs * hs)  # cos ψ − 1 without cancellation
            v += wgt * (2.0 * hs * np.cos(0.5 * psi) - psi)
        return x + u, w + v
    if kd.stiff:
        for p in range(n):
            gp = z
            for r in range(n):
                gp += G[p, r] * q[off + r]
            u -= 0.5 * q[off + p] * gp
    return x + u, w


@njit(cache=True, _nrt=False, inline="always")
def frames(q, kd, w):
    """Base frames of every link from q into w.frame: origin, angle, local tip (FRAME_COLUMNS); the last row is
    the end effector (origin) and the angle of its frame. The recursion of :func:`forces`, positions only."""
    nj = kd.nj
    F = w.frame
    z = q[0] * 0.0
    ox = z
    oy = z
    alpha = z
    for li in range(nj):
        alpha = alpha + q[li]
        rx, ry = link_point(li, q, kd, kd.link[li, LEN], kd.vec[li, VTV], kd.mat[li, XGL], kd.xrule[li])
        F[li, FOX] = ox
        F[li, FOY] = oy
        F[li, FALPHA] = alpha
        F[li, FTX] = rx
        F[li, FTY] = ry
        ca = np.cos(alpha)
        sa = np.sin(alpha)
        ox = ox + ca * rx - sa * ry
        oy = oy + sa * rx + ca * ry
        if kd.slope and kd.ilink[li, KIND] == 1:
            off = kd.ilink[li, OFFSET]
            for p in range(kd.ilink[li, NMODES]):
                alpha = alpha + kd.vec[li, VTS, p] * q[off + p]
    F[nj, FOX] = ox
    F[nj, FOY] = oy
    F[nj, FALPHA] = alpha
    F[nj, FTX] = z
    F[nj, FTY] = z


@njit(cache=True, _nrt=False, inline="always")
def _frames_series(Q, kd, w, out):
    for k in range(Q.shape[0]):
        frames(Q[k], kd, w)
        for i in range(out.shape[1]):
            for j in range(5):
                out[k, i, j] = w.frame[i, j]


@njit(cache=True, _nrt=False)
def frames_series(Q, kd, w, out):
    """:func:`frames` for every row of Q (nt, nq) into out (nt, nl + 1, 5)."""
    _frames_series(Q, kd, w, out)


@njit(cache=True, _nrt=False)
def frames_series_c(Q, kd, w, out):
    """:func:`frames_series` for complex Q (complex steps through the geometry: the output map's Jacobian)."""
    _frames_series(Q, kd, w, out)


@njit(cache=True, _nrt=False)
def points_series(Q, kd, pts, w, out):
    """Positions of the points ``pts`` for every row of Q (nt, nq) into out (nt, np, 4): local x, y in the link's
    base frame, then base-frame x, y."""
    for k in range(Q.shape[0]):
        q = Q[k]
        frames(q, kd, w)
        for j in range(pts.link.size):
            li = pts.link[j]
            rx, ry = link_point(li, q, kd, pts.x[j], pts.phi[j], pts.G[j], pts.rule[j])
            a = w.frame[li, FALPHA]
            ca = np.cos(a)
            sa = np.sin(a)
            out[k, j, 0] = rx
            out[k, j, 1] = ry
            out[k, j, 2] = w.frame[li, FOX] + ca * rx - sa * ry
            out[k, j, 3] = w.frame[li, FOY] + sa * rx + ca * ry


@njit(cache=True, _nrt=False)
def deflection_series(Q, kd, pts, out):
    """The transverse coordinate w of the points ``pts`` in their link's base frame for every row of Q (nt, nq)
    into out (nt, np): :func:`link_point`'s second coordinate, without the axial one or the frames (inlined,
    the compiler drops what w does not need)."""
    for k in range(Q.shape[0]):
        q = Q[k]
        for j in range(pts.link.size):
            _, ry = link_point(pts.link[j], q, kd, pts.x[j], pts.phi[j], pts.G[j], pts.rule[j])
            out[k, j] = ry


@njit(cache=True, _nrt=False)
def divergence_margin(q, kd):
    """How far the state q is from the limit of the model (> 0 inside, ≤ 0 diverged); the smallest over the
    flexible links of

    - the second-order and linear beam: 1 − |w(L)|/L (a tip deflection as large as the link);
    - the exact beam: 1 − (largest turn of the slope angle across one quadrature panel)/:data:`PANEL_TURN_LIMIT`
      (the node set no longer integrates the centreline; its tip can never leave |r(L)| ≤ L).
    """
    best = 1.0
    z = q[0] * 0.0
    npt = kd.xpanel.shape[2]
    N = kd.vec.shape[2]
    for li in range(kd.nj):
        if kd.ilink[li, KIND] == 0:
            continue
        n = kd.ilink[li, NMODES]
        off = kd.ilink[li, OFFSET]
        if kd.exact:
            for pn in range(int(kd.ilink[li, PANELS])):
                lo = np.inf
                hi = -np.inf
                for j in range(npt):
                    i = pn * npt + j
                    psi = z
                    for p in range(n):
                        psi += kd.xnode[li, 2 + N + p, i] * q[off + p]
                    pr = psi.real
                    lo = min(lo, pr)
                    hi = max(hi, pr)
                best = min(best, 1.0 - (hi - lo) / PANEL_TURN_LIMIT)
        else:
            w = z
            for p in range(n):
                w += kd.vec[li, VTV, p] * q[off + p]
            best = min(best, 1.0 - abs(w.real) / kd.link[li, LEN])
    return best


# ====================================================================== the equations of motion


@njit(cache=True, _nrt=False, inline="always")
def _w3_row(k, a, n):
    """Where the row W3[k, a, :] starts in the packed T contractions (the pair k ≤ a; symmetric in k, a)."""
    if a < k:
        k, a = a, k
    return (k * n - (k * (k - 1)) // 2 + a - k) * n


def _stiffening_sums(li, q, qd, kd_ref, w_ref, z):
    """The geometric-stiffening part of a second-order link's sums (:func:`_second_order_link`): its rows of
    w.lin (0–2 and 9–14), the contractions X[0], X[1] and H (into X[2]) and W3; returns the increments of
    (s1x, s1dx, sub, Iaa, rrd, wub, uL, uLd, uLb). Compiled apart from the kernel (:func:`_stiffening`, called
    through its symbol): inlined, its loops made the kernel's body larger than the registers it is compiled for
    hold, and the kernel took 1.1–1.5× as long on one to five modes (``benchmarks/kernel_baseline.py``).
    ``kd_ref`` and ``w_ref`` are the kernel's references to its data and workspace."""
    kd, w = deref(kd_ref), deref(w_ref)
    n = kd.ilink[li, NMODES]
    off = kd.ilink[li, OFFSET]
    lin, X, mat = w.lin, w.X, kd.mat
    if n <= 0:  # (none; and from here on the compiler knows n ≥ 1, so that T's row offsets are not negative)
        return z, z, z, z, z, z, z, z, z
    s1x = z
    s1dx = z
    sub = z
    Iaa = z
    rrd = z
    wub = z
    uL = z
    uLd = z
    uLb = z
    for p in range(n):
        ge = z
        ged = z
        gxe = z
        gle = z
        gled = z
        for r in range(n):
            er = q[off + r]
            edr = qd[off + r]
            ge += mat[li, XGAM, p, r] * er
            ged += mat[li, XGAM, p, r] * edr
            gxe += mat[li, XGAMX, p, r] * er
            gle += mat[li, XGL, p, r] * er
            gled += mat[li, XGL, p, r] * edr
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
    # The contractions below use T's symmetries (k ↔ a, and H symmetric) to do each product once. On a link of
    # more than FEW_MODES modes they run their sums as updates of whole rows (the innermost loop over an output
    # index, the tensors stored contiguous in it), not as one scalar accumulator each: no chain of dependent
    # additions, so the loops run vectorized at the processor's throughput. On rows of one to three entries
    # each update waits on the store of the one before it (the compiler cannot tell that w's arrays do not
    # overlap), so there Λ, T3 and H sum each output in a register, in the same order: the same result to the
    # bit, and the kernel 1.06–1.19× as fast on one to three modes (``benchmarks/kernel_baseline.py``).
    # Λ contractions: X[0][k, a] = Σ_b Λ[k,a,b] e_b, X[1][k, a] = Σ_b Λ[k,a,b] ė_b
    e0 = q[off]
    ed0 = qd[off]
    few = n <= FEW_MODES
    for k in range(n):
        if few:
            for aa in range(n):
                x0 = z
                x1 = z
                for bb in range(n):
                    lam = kd.Lam[li, k, bb, aa]
                    x0 += lam * q[off + bb]
                    x1 += lam * qd[off + bb]
                X[0, k, aa] = x0
                X[1, k, aa] = x1
            continue
        for aa in range(n):
            lam = kd.Lam[li, k, 0, aa]  # (stored Λ[k, b, a])
            X[0, k, aa] = lam * e0
            X[1, k, aa] = lam * ed0
        for bb in range(1, n):
            eb = q[off + bb]
            edb = qd[off + bb]
            for aa in range(n):
                lam = kd.Lam[li, k, bb, aa]
                X[0, k, aa] += lam * eb
                X[1, k, aa] += lam * edb
    # T contractions W3[k, a, l] = Σ_b T[k,a,l,b] e_b (symmetric in k, a: the pairs k ≤ a), one pass over
    # the packed T per coordinate e_b
    W3 = w.W3
    m3 = n * (n * (n + 1) // 2)
    for r in range(m3):
        W3[r] = kd.T[li, r] * e0
    for bb in range(1, n):
        eb = q[off + bb]
        o = bb * m3
        for r in range(m3):
            W3[r] += kd.T[li, o + r] * eb
    # T3[k] = Σ_l Σ_a W3[l, a, k] ė_l ė_a into lin[11]: over the pairs l ≤ a (twice off the diagonal)
    if few:
        for k in range(n):
            t3 = z
            for l in range(n):
                edl = qd[off + l]
                o = _w3_row(l, l, n)
                t3 += W3[o + k] * (edl * edl)
                for aa in range(l + 1, n):
                    o += n
                    t3 += W3[o + k] * (2.0 * edl * qd[off + aa])
            lin[11, k] = t3
    else:
        for k in range(n):
            lin[11, k] = z
        for l in range(n):
            edl = qd[off + l]
            o = _w3_row(l, l, n)
            cla = edl * edl
            for k in range(n):
                lin[11, k] += W3[o + k] * cla
            for aa in range(l + 1, n):
                o += n
                cla = 2.0 * edl * qd[off + aa]
                for k in range(n):
                    lin[11, k] += W3[o + k] * cla
    # H[k, l] = Σ_a W3[k, a, l] e_a = Σ_ab T[k,a,l,b] e_a e_b, symmetric in (k, l): its upper triangle, then
    # mirrored, into X[2] (the modal mass block is Mee + H, completed below; M reads its upper triangle)
    for k in range(n):
        if few:
            for l in range(k, n):
                hkl = z
                for aa in range(n):
                    hkl += W3[_w3_row(k, aa, n) + l] * q[off + aa]
                X[2, k, l] = hkl
        else:
            for l in range(k, n):
                X[2, k, l] = z
            for aa in range(n):
                ea = q[off + aa]
                o = _w3_row(k, aa, n)
                for l in range(k, n):
                    X[2, k, l] += W3[o + l] * ea
        for l in range(k + 1, n):
            X[2, l, k] = X[2, k, l]
    eT1 = z
    edT1 = z
    for k in range(n):
        t1 = z
        la = z
        lb = z
        lc = z
        ldd = z
        le = z
        for l in range(n):
            t1 += X[2, k, l] * q[off + l]
            la += q[off + l] * X[0, l, k]
            lb += X[0, k, l] * q[off + l]
            lc += qd[off + l] * X[0, l, k]
            ldd += X[0, k, l] * qd[off + l]
            le += X[1, k, l] * qd[off + l]
        lin[10, k] = t1
        lin[12, k] = la
        lin[13, k] = lb
        lin[14, k] = lc - ldd
        wub += q[off + k] * le
        eT1 += q[off + k] * t1
        edT1 += qd[off + k] * t1
    Iaa += 0.25 * eT1
    rrd += 0.5 * edT1
    return s1x, s1dx, sub, Iaa, rrd, wub, uL, uLd, uLb


@njit(cache=True, _nrt=False, inline="always")
def _second_order_link(li, q, qd, kd, w, z, gs):
    """Link sums of a rigid link or a second-order beam, polynomials in e through the modal tensors.

    Returns (s1, s1d, sub, Iaa, rrd, wub, r(L), ṙ(L), β(L)) as 15 scalars (2-vectors flattened); the
    per-mode sums go into rows 16–23 of w.lin, the modal block of M into w.X[2] (upper triangle). ``gs``: the
    geometric-stiffening increments (:func:`_stiffening_sums`, already evaluated; zeros without stiffening).
    """
    n = kd.ilink[li, NMODES]
    off = kd.ilink[li, OFFSET]
    L = kd.link[li, LEN]
    lin, X = w.lin, w.X
    vec, mat = kd.vec, kd.mat
    # ---- link sums as functions of the link's own modal coordinates
    s1x = kd.link[li, M1] + z
    s1y = z
    s1dx = z
    s1dy = z
    sub = z
    Iaa = kd.link[li, IAA] + z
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
            s1y += vec[li, VP, p] * ep
            s1dy += vec[li, VP, p] * edp
            wL += vec[li, VTV, p] * ep
            wLd += vec[li, VTV, p] * edp
            me = z
            med = z
            for r in range(n):
                me += mat[li, XMPHI, p, r] * q[off + r]
                med += mat[li, XMPHI, p, r] * qd[off + r]
            lin[3, p] = me
            lin[4, p] = med
        for p in range(n):
            Iaa += q[off + p] * lin[3, p]
            rrd += q[off + p] * lin[4, p]
        if kd.stiff:
            ds1x, ds1dx, dsub, dIaa, drrd, dwub, duL, duLd, duLb = gs
            s1x += ds1x
            s1dx += ds1dx
            sub += dsub
            Iaa += dIaa
            rrd += drrd
            wub += dwub
            uL += duL
            uLd += duLd
            uLb += duLb
    stiff = kd.stiff
    for p in range(n):
        lin[LS + 0, p] = -lin[0, p] if stiff else z
        lin[LS + 1, p] = vec[li, VP, p] + z
        lin[LS + 2, p] = vec[li, VQA, p] + (lin[12, p] - 0.5 * lin[13, p] if stiff else z)
        lin[LS + 3, p] = lin[3, p] + (-lin[2, p] + 0.5 * lin[10, p] if stiff else z)
        lin[LS + 4, p] = lin[14, p] if stiff else z
        lin[LS + 5, p] = lin[11, p] if stiff else z
        lin[LS + 6, p] = -lin[9, p] if stiff else z
        lin[LS + 7, p] = vec[li, VTV, p] + z
        for r in range(p, n):
            X[2, p, r] = mat[li, XMEE, p, r] + (X[2, p, r] if stiff else z)
    return s1x, s1y, s1dx, s1dy, sub, z, Iaa, rrd, wub, L + uL, wL, uLd, wLd, uLb, z


@njit(cache=True, _nrt=False, inline="always")
def _mass_point(m, rx, ry, vx, vy, bx, by, n, lin, X):
    """Add a point of mass m at r with velocity v, velocity-product acceleration β and ∂r/∂e = lin[XD:XD+2] to
    the link sums (lin[XS]: s1, s1d, sub, Iaa, rrd, wub; lin[LS:LS+6]: per-mode sums; X[2]: Σ m DᵀD)."""
    lin[XS, 0] += m * rx
    lin[XS, 1] += m * ry
    lin[XS, 2] += m * vx
    lin[XS, 3] += m * vy
    lin[XS, 4] += m * bx
    lin[XS, 5] += m * by
    lin[XS, 6] += m * (rx * rx + ry * ry)
    lin[XS, 7] += m * (rx * vx + ry * vy)
    lin[XS, 8] += m * (rx * by - ry * bx)
    for p in range(n):
        dx = lin[XD, p]
        dy = lin[XD + 1, p]
        lin[LS + 0, p] += m * dx
        lin[LS + 1, p] += m * dy
        lin[LS + 2, p] += m * (rx * dy - ry * dx)
        lin[LS + 3, p] += m * (rx * dx + ry * dy)
        lin[LS + 4, p] += m * (vx * dy - vy * dx)
        lin[LS + 5, p] += m * (bx * dx + by * dy)
        for r in range(p, n):
            X[2, p, r] += m * (dx * lin[XD, r] + dy * lin[XD + 1, r])


def _exact_link_sums(li, q, qd, kd, w, z):
    """Link sums of an exact (inextensible, slope-angle) beam by its quadrature nodes.

    The slope angle is ψ = φ'·e; a point is r(x) = (x + ∫₀ˣ(cos ψ − 1), w(x) + ∫₀ˣ(sin ψ − ψ)) with
    w = φ·e, so that only the nonlinear remainders are integrated numerically (panel by panel, with the
    running-integral matrix of the Gauss rule). ṙ = ∫(−sin ψ, cos ψ) ψ̇, β = −∫(cos ψ, sin ψ) ψ̇², and
    ∂r/∂eₚ = (−∫φₚ' sin ψ, φₚ + ∫φₚ'(cos ψ − 1)). Same returns as :func:`_second_order_link`.
    """
    n = kd.ilink[li, NMODES]
    off = kd.ilink[li, OFFSET]
    L = kd.link[li, LEN]
    lin, X, xs = w.lin, w.X, w.xs
    npt = kd.xpanel.shape[2]
    N = kd.vec.shape[2]
    for k in range(9):
        lin[XS, k] = z
    for p in range(n):
        for k in range(8):
            lin[LS + k, p] = z
        for r in range(p, n):
            X[2, p, r] = z
        lin[XD + 2, p] = z
        lin[XD + 3, p] = z
    # running integrals at the current panel's start: position remainders, velocity, β
    r0x = z
    r0y = z
    v0x = z
    v0y = z
    b0x = z
    b0y = z
    for k in range(int(kd.ilink[li, PANELS])):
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
                dx = lin[XD + 2, p]
                dy = lin[XD + 3, p] + ph
                for l in range(npt):
                    sjl = kd.xpanel[li, j, l]
                    dx += sjl * xs[p, l]
                    dy += sjl * xs[N + p, l]
                lin[XD, p] = dx
                lin[XD + 1, p] = dy
            _mass_point(kd.xnode[li, 1, i], kd.xnode[li, 0, i] + ix, wv + iy, ivx, wd + ivy, ibx, iby, n, lin, X)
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
                lin[XD + 2, p] += wl * xs[p, l]
                lin[XD + 3, p] += wl * xs[N + p, l]
    # the tip: the point mass, the tip body's rotation ψ(L) = φ'(L)·e (linear in e)
    wL = z
    wLd = z
    for p in range(n):
        wL += kd.vec[li, VTV, p] * q[off + p]
        wLd += kd.vec[li, VTV, p] * qd[off + p]
        lin[XD, p] = lin[XD + 2, p]
        lin[XD + 1, p] = lin[XD + 3, p] + kd.vec[li, VTV, p]
    rLx = L + r0x
    rLy = wL + r0y
    rLdx = v0x
    rLdy = wLd + v0y
    _mass_point(kd.link[li, TIPM] + z, rLx, rLy, rLdx, rLdy, b0x, b0y, n, lin, X)
    Jt = kd.link[li, TIPJ]
    for p in range(n):
        lin[LS + 6, p] = lin[XD, p]
        lin[LS + 7, p] = lin[XD + 1, p]
        lin[LS + 2, p] += Jt * kd.vec[li, VTS, p]
        for r in range(p, n):
            X[2, p, r] += Jt * kd.vec[li, VTS, p] * kd.vec[li, VTS, r]
    return (lin[XS, 0], lin[XS, 1], lin[XS, 2], lin[XS, 3], lin[XS, 4], lin[XS, 5], lin[XS, 6] + kd.link[li, HUBJ],
            lin[XS, 7], lin[XS, 8], rLx, rLy, rLdx, rLdy, b0x, b0y)


def _forces(q, qd, kd_ref, w_ref):
    """M into w.M, c, gy (Σ m ∂p_y/∂q) and h = c + D q̇ + K q + g into w.vq, the link frames into w.frame;
    returns the gravity potential. The kernel data and the workspace come by reference (:mod:`flexarm.compiled`).
    Compiled as :func:`forces_ref` and, from the same code, :func:`forces_c_ref` (complex states)."""
    kd, w = deref(kd_ref), deref(w_ref)
    nq = kd.nq
    nj = kd.nj
    M, A, act, F = w.M, w.A, w.act, w.frame
    c = w.vq[VC]
    gy = w.vq[VGY]
    a = w.vq[VA]
    lin, X, s2 = w.lin, w.X, w.s
    M[:, :] = 0.0
    c[:] = 0.0
    gy[:] = 0.0
    A[:, :, :] = 0.0
    a[:] = 0.0
    s2[:] = 0.0
    z = q[0] * 0.0
    alpha = z
    ox = z
    oy = z
    Vg = z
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
        bx, by = s2[0], s2[1]
        bhx = ca * bx + sa * by
        bhy = -sa * bx + ca * by
        for s in range(nact):
            j = act[s]
            A[1, 0, j] = ca * A[0, 0, j] + sa * A[0, 1, j]
            A[1, 1, j] = -sa * A[0, 0, j] + ca * A[0, 1, j]
        n = kd.ilink[li, NMODES]
        off = kd.ilink[li, OFFSET]
        m0 = kd.link[li, M0]
        # ---- link sums as functions of the link's own modal coordinates (link frame)
        if kd.exact and n > 0:
            s1x, s1y, s1dx, s1dy, subx, suby, Iaa, rrd, wub, rLx, rLy, rLdx, rLdy, bLx, bLy = native(
                _exact_link, li, q, qd, kd, w, z)
        else:
            if kd.stiff and n > 0:
                gs = native(_stiffening, li, q, qd, kd_ref, w_ref, z)
            else:
                gs = (z, z, z, z, z, z, z, z, z)
            s1x, s1y, s1dx, s1dy, subx, suby, Iaa, rrd, wub, rLx, rLy, rLdx, rLdy, bLx, bLy = _second_order_link(
                li, q, qd, kd, w, z, gs)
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
            Ahx, Ahy, aj = A[1, 0, j], A[1, 1, j], a[j]
            uj = Ahx * Es1x + Ahy * Es1y
            for s_ in range(s, nact):
                k = act[s_]
                Akx, Aky, ak = A[1, 0, k], A[1, 1, k], a[k]
                uk = Akx * Es1x + Aky * Es1y
                M[j, k] += m0 * (Ahx * Akx + Ahy * Aky) + uj * ak + aj * uk + Iaa * aj * ak
            c[j] += Ahx * Fx + Ahy * Fy + aj * cas
            gy[j] += sa * (m0 * Ahx + Es1x * aj) + ca * (m0 * Ahy + Es1y * aj)
        Vg += kd.grav * (m0 * oy + sa * s1x + ca * s1y)
        for p in range(n):
            dx = lin[LS + 0, p]
            dy = lin[LS + 1, p]
            op = off + p
            for s in range(nact):
                j = act[s]
                M[j, op] += A[1, 0, j] * dx + A[1, 1, j] * dy + a[j] * lin[LS + 2, p]
            for r in range(p, n):
                M[op, off + r] += X[2, p, r]
            c[op] += dx * bhx + dy * bhy - ad2 * lin[LS + 3, p] + 2.0 * ad * lin[LS + 4, p] + lin[LS + 5, p]
            gy[op] += sa * dx + ca * dy
        # ---- the frame of this link, then the next link's origin: the (deflected) tip
        F[li, FOX] = ox
        F[li, FOY] = oy
        F[li, FALPHA] = alpha
        F[li, FTX] = rLx
        F[li, FTY] = rLy
        ErLx, ErLy = -rLy, rLx
        for s in range(nact):
            j = act[s]
            aj = a[j]
            A[0, 0, j] += (ca * ErLx - sa * ErLy) * aj
            A[0, 1, j] += (sa * ErLx + ca * ErLy) * aj
        for p in range(n):
            dx = lin[LS + 6, p]
            dy = lin[LS + 7, p]
            A[0, 0, off + p] += ca * dx - sa * dy
            A[0, 1, off + p] += sa * dx + ca * dy
        blx = -ad2 * rLx - 2.0 * ad * rLdy + bLx
        bly = -ad2 * rLy + 2.0 * ad * rLdx + bLy
        s2[0] += ca * blx - sa * bly
        s2[1] += sa * blx + ca * bly
        ox = ox + ca * rLx - sa * rLy
        oy = oy + sa * rLx + ca * rLy
        for p in range(n):
            act[nact] = off + p
            nact += 1
            if kd.slope:
                a[off + p] += kd.vec[li, VTS, p]
                alpha = alpha + kd.vec[li, VTS, p] * q[off + p]
    F[nj, FOX] = ox
    F[nj, FOY] = oy
    F[nj, FALPHA] = alpha
    F[nj, FTX] = z
    F[nj, FTY] = z
    for i in range(nq):
        for j in range(i + 1, nq):
            M[j, i] = M[i, j]
    h = w.vq[VH]
    for i in range(nq):
        acc = c[i] + kd.grav * gy[i]
        for j in range(nq):
            acc += kd.KD[1, i, j] * qd[j] + kd.KD[0, i, j] * q[j]
        h[i] = acc
    return Vg


@njit(cache=True, _nrt=False)
def energy_series(Q, QD, kd, w, T, Vg):
    """Kinetic energy ½ q̇ᵀM(q)q̇ into T[k] and the gravity potential into Vg[k] for every row of Q, QD."""
    nq = kd.nq
    kd_ref, w_ref = by_ref(kd), by_ref(w)
    for k in range(Q.shape[0]):
        Vg[k] = native(forces_ref, Q[k], QD[k], kd_ref, w_ref)
        s = 0.0
        for i in range(nq):
            for j in range(nq):
                s += QD[k, i] * w.M[i, j] * QD[k, j]
        T[k] = 0.5 * s


@njit(cache=True, _nrt=False, inline="always")
def positive_pivot(s):
    """Whether a Cholesky pivot is positive (of a complex step, its real part); the symbolic kernel
    (:mod:`~flexarm.equations.symbolic`) takes every pivot of a symbolic M as positive."""
    return s.real > 0.0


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
        if not positive_pivot(s):
            b[:] = np.nan
            return False
        d = np.sqrt(s)
        A[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= A[i, k] * A[j, k]
            A[i, j] = s / d
    chol_subst(A, b)
    return True


@njit(cache=True, _nrt=False, inline="always")
def chol_subst(L, b):
    """Solve L Lᵀ x = b in place (x in b) with a Cholesky factor in the lower triangle of L's first b.size rows
    (as :func:`chol_solve` leaves it)."""
    n = b.size
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * b[k]
        b[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= L[k, i] * b[k]
        b[i] = s / L[i, i]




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


# ====================================================================== the compiled kernel, for real and complex states


def _variant(fn, name: str, **names):
    """``fn`` as a new function ``name`` of the same code, its global ``names`` replaced: numba compiles, caches
    and loads each variant apart (so the real and the complex kernel compile in parallel, and a complex
    evaluation calls the complex exact-beam sums)."""
    glob = dict(fn.__globals__)
    glob.update(names)
    out = types.FunctionType(fn.__code__, glob, name, fn.__defaults__, fn.__closure__)
    out.__qualname__ = name
    out.__module__ = fn.__module__
    out.__doc__ = fn.__doc__
    return out


#: the exact beam's link sums (the node loops are long: compiled apart, a call per link is cheap). Their sums over a
#: panel's nodes may be reassociated and contracted into fused multiply-adds, so that they run vectorized (numba
#: otherwise keeps each sum's IEEE order, a chain of dependent additions); NaN and infinity keep their meaning.
EXACT_FASTMATH = {"reassoc", "contract"}
_exact_link = njit(cache=True, _nrt=False, no_cpython_wrapper=True, fastmath=EXACT_FASTMATH)(
    _variant(_exact_link_sums, "_exact_link"))
_exact_link_c = njit(cache=True, _nrt=False, no_cpython_wrapper=True, fastmath=EXACT_FASTMATH)(
    _variant(_exact_link_sums, "_exact_link_c"))
#: the geometric-stiffening sums of a second-order link (:func:`_stiffening_sums`), compiled apart, real and complex
_stiffening = njit(cache=True, _nrt=False, no_cpython_wrapper=True)(_variant(_stiffening_sums, "_stiffening"))
_stiffening_c = njit(cache=True, _nrt=False, no_cpython_wrapper=True)(_variant(_stiffening_sums, "_stiffening_c"))
#: the kernel (:func:`_forces`) with its data by reference: the real kernel, compiled once, which every evaluation
#: calls (the model's, the AIM's stage solve, the energy series), and the complex one (complex steps: Rodas4's
#: Jacobian, the linearization)
forces_ref = njit(cache=True, _nrt=False)(_variant(_forces, "forces_ref"))
forces_c_ref = njit(cache=True, _nrt=False)(_variant(_forces, "forces_c_ref", _exact_link=_exact_link_c,
                                                             _stiffening=_stiffening_c))


@njit(cache=True, _nrt=False)
def forces(q, qd, kd, w):
    """M into w.M, c, gy and h into w.vq, the link frames into w.frame of a real state; returns the gravity
    potential (:func:`_forces`)."""
    return native(forces_ref, q, qd, by_ref(kd), by_ref(w))


@njit(cache=True, _nrt=False)
def forces_c(q, qd, kd, w):
    """:func:`forces` of a complex state (complex steps)."""
    return native(forces_c_ref, q, qd, by_ref(kd), by_ref(w))


@njit(cache=True, _nrt=False, inline="always")
def _solve_accel(f, w, out):
    """q̈ = M⁻¹ (f − h) into ``out`` from the M and h of the workspace ``w``; False when M is not positive definite.
    Leaves M's factor in w.M."""
    h = w.vq[VH]
    for i in range(out.size):
        out[i] = f[i] - h[i]
    return chol_solve(w.M, out)


def _accel(q, qd, f, kd, w, out):
    """q̈ = M⁻¹ (f − h) into ``out``; False when M is not positive definite. Leaves M's factor in w.M."""
    native(forces_ref, q, qd, by_ref(kd), by_ref(w))
    return _solve_accel(f, w, out)


@njit(cache=True, _nrt=False, inline="always")
def accel_ref(q, qd, f, kd_ref, w_ref, out):
    """:func:`accel` with the kernel data and the workspace by reference (:func:`forces_ref`)."""
    native(forces_ref, q, qd, kd_ref, w_ref)
    return _solve_accel(f, deref(w_ref), out)


#: :func:`_accel` for real states (through :func:`forces_ref`) and for complex ones (through :func:`forces_c_ref`)
accel = njit(cache=True, _nrt=False, inline="always")(_variant(_accel, "accel"))
accel_c = njit(cache=True, _nrt=False, inline="always")(_variant(_accel, "accel_c", forces_ref=forces_c_ref))
