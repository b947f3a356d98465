"""Compiled (numba) evaluation of the equations of motion.

The same base-to-tip pass as :meth:`flexarm.equations.model.Model._terms` (the readable NumPy
reference), written as loops over links and Gauss nodes so that numba compiles it; tests hold the two
equal to 1e-12. Data come packed in :class:`Packed` (padded arrays, one row per link).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

try:  # numba is a declared dependency; the NumPy path still works without it
    from numba import njit

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    HAVE_NUMBA = False

    def njit(*args, **kwargs):  # type: ignore[no-redef]
        def wrap(f):
            return f

        return wrap if not (args and callable(args[0])) else args[0]


__all__ = ["Packed", "pack", "workspace", "terms", "forces", "accelerations", "jacobian", "aim_solve", "HAVE_NUMBA"]


@dataclass(frozen=True)
class Packed:
    """Model data as flat arrays for the compiled kernels."""

    nq: int
    grav: float
    slope: bool
    kind: NDArray  # 0 rigid, 1 flexible
    length: NDArray
    mass: NDArray
    com: NDArray
    inertia_c: NDArray
    hub: NDArray
    tip_mass: NDArray
    tip_inertia: NDArray
    offset: NDArray
    nmodes: NDArray
    nk: NDArray
    X: NDArray
    W: NDArray
    PHI: NDArray
    G: NDArray
    GL: NDArray
    TV: NDArray
    TS: NDArray
    has_G: bool
    K: NDArray
    D: NDArray

    @cached_property
    def data(self) -> tuple:
        """The model arrays as one tuple, the argument the compiled kernels take (built once)."""
        return (self.nq, self.grav, self.slope, self.kind, self.length, self.mass, self.com, self.inertia_c,
                self.hub, self.tip_mass, self.tip_inertia, self.offset, self.nmodes, self.nk, self.X, self.W,
                self.PHI, self.G, self.GL, self.TV, self.TS, self.has_G, self.K, self.D)

    def workspace(self, dtype=np.float64) -> tuple:
        """Scratch arrays for one evaluation, allocated once and reused (no allocation per call)."""
        return workspace(self.nq, self.PHI.shape[2], dtype)


def workspace(nq: int, nmax: int, dtype=np.float64) -> tuple:
    """(M, h, gy, tip, ws, wr): the scratch of :func:`_forces` for n_q coordinates, ``dtype`` of q."""
    return (np.zeros((nq, nq), dtype), np.zeros(nq, dtype), np.zeros(nq, dtype), np.zeros(2, dtype),
            np.zeros(4 * nq + 6 + nmax, dtype), np.zeros(2 * nq))



def pack(model) -> Packed:
    """Pack a :class:`~flexarm.equations.model.Model` for the kernels."""
    links = model.links
    nl = len(links)
    nkmax = max([ld.x.size for ld in links if ld.modes is not None] or [1])
    nmax = max([ld.n_modes for ld in links] or [1]) or 1
    has_G = bool(model.arm.geometric_stiffening and model.flexible)
    X = np.zeros((nl, nkmax))
    W = np.zeros((nl, nkmax))
    PHI = np.zeros((nl, nkmax, nmax))
    G = np.zeros((nl, nkmax, nmax, nmax)) if has_G else np.zeros((1, 1, 1, 1))
    GL = np.zeros((nl, nmax, nmax))
    TV = np.zeros((nl, nmax))
    TS = np.zeros((nl, nmax))
    f = lambda name: np.array([float(getattr(ld.link, name)) for ld in links])
    kind = np.array([0 if ld.modes is None else 1 for ld in links], dtype=np.int64)
    mass = np.array([getattr(ld.link, "mass", 0.0) for ld in links], dtype=float)
    com = np.array([getattr(ld.link, "com", 0.0) for ld in links], dtype=float)
    inertia_c = np.array(
        [ld.link.inertia - ld.link.mass * ld.link.com**2 if ld.modes is None else 0.0 for ld in links]
    )
    nk = np.zeros(nl, dtype=np.int64)
    for r, ld in enumerate(links):
        if ld.modes is None:
            continue
        n, k = ld.n_modes, ld.x.size
        nk[r] = k
        X[r, :k] = ld.x
        W[r, :k] = ld.m
        PHI[r, :k, :n] = ld.phi.T
        TV[r, :n] = ld.tip_value
        TS[r, :n] = ld.tip_slope
        if has_G:
            G[r, :k, :n, :n] = ld.G
            GL[r, :n, :n] = ld.G_tip
    return Packed(
        nq=model.n_q, grav=float(model.arm.gravity), slope=bool(model.arm.tip_slope_coupling),
        kind=kind, length=f("length"), mass=mass, com=com, inertia_c=inertia_c, hub=f("hub_inertia"),
        tip_mass=f("tip_mass"), tip_inertia=f("tip_inertia"),
        offset=np.array([ld.offset for ld in links], dtype=np.int64),
        nmodes=np.array([ld.n_modes for ld in links], dtype=np.int64), nk=nk,
        X=X, W=W, PHI=PHI, G=G, GL=GL, TV=TV, TS=TS, has_G=has_G,
        K=np.ascontiguousarray(model.K), D=np.ascontiguousarray(model.D),
    )


@njit(cache=True, fastmath=False, inline="always")
def _point(m, J, bias, py, grav, M, c, gy, nq):
    """Add a mass point with Jacobian J (2, nq) and bias acceleration; returns its gravity potential."""
    if m == 0.0:
        return 0.0
    for i in range(nq):
        j0, j1 = J[0, i], J[1, i]
        if j0 == 0.0 and j1 == 0.0:
            continue
        c[i] += m * (j0 * bias[0] + j1 * bias[1])
        gy[i] += m * j1
        for j in range(i, nq):
            M[i, j] += m * (j0 * J[0, j] + j1 * J[1, j])
    return m * grav * py


@njit(cache=True, fastmath=False, inline="always")
def _rotor(inertia, a, M, nq):
    if inertia == 0.0:
        return
    for i in range(nq):
        if a[i] == 0.0:
            continue
        for j in range(i, nq):
            M[i, j] += inertia * a[i] * a[j]


@njit(cache=True, fastmath=False)
def _terms(q, qd, data, M, c, gy, tip, ws, wr):
    """M, c (velocity terms), gy (gravity, /g) and the tip position; returns V_gravity.

    ``ws`` (dtype of q, ≥ 4 n_q + 6 + n_modes_max) and ``wr`` (float, ≥ 2 n_q) are scratch.
    """
    (nq, grav, slope, kind, length, mass, com, inertia_c, hub, tip_mass, tip_inertia, offset, nmodes, nk,
     X, W, PHI, G, GL, TV, TS, has_G, K, D) = data
    nl = kind.size
    nmax = PHI.shape[2]
    M[:, :] = 0.0
    c[:] = 0.0
    gy[:] = 0.0
    ws[:] = 0.0
    wr[:] = 0.0
    A = ws[0:2 * nq].reshape((2, nq))
    J = ws[2 * nq:4 * nq].reshape((2, nq))
    b = ws[4 * nq:4 * nq + 2]
    bias = ws[4 * nq + 2:4 * nq + 4]
    o = ws[4 * nq + 4:4 * nq + 6]
    Ge = ws[4 * nq + 6:4 * nq + 6 + nmax]
    a = wr[0:nq]
    a_tip = wr[nq:2 * nq]
    alpha = 0.0
    Vg = 0.0
    for li in range(nl):
        a[li] += 1.0
        alpha += q[li]
        ad = 0.0
        for j in range(nq):
            ad += a[j] * qd[j]
        ca, sa = np.cos(alpha), np.sin(alpha)
        _rotor(hub[li], a, M, nq)
        if kind[li] == 0:
            rx = com[li]
            for j in range(nq):
                J[0, j] = A[0, j] - sa * rx * a[j]
                J[1, j] = A[1, j] + ca * rx * a[j]
            bias[0] = b[0] - ad * ad * ca * rx
            bias[1] = b[1] - ad * ad * sa * rx
            Vg += _point(mass[li], J, bias, o[1] + sa * rx, grav, M, c, gy, nq)
            _rotor(inertia_c[li], a, M, nq)
            L = length[li]
            for j in range(nq):
                A[0, j] += -sa * L * a[j]
                A[1, j] += ca * L * a[j]
            b[0] -= ad * ad * ca * L
            b[1] -= ad * ad * sa * L
            o[0] += ca * L
            o[1] += sa * L
            Vg += _point(tip_mass[li], A, b, o[1], grav, M, c, gy, nq)
            _rotor(tip_inertia[li], a, M, nq)
            continue
        off = offset[li]
        n = nmodes[li]
        # Gauss nodes, then the tip (k == nk): same formulas, tip data from TV / GL
        for k in range(nk[li] + 1):
            at_tip = k == nk[li]
            if at_tip:
                x = length[li]
                m = tip_mass[li]
            else:
                x = X[li, k]
                m = W[li, k]
            w = 0.0
            wd = 0.0
            for p in range(n):
                phi = TV[li, p] if at_tip else PHI[li, k, p]
                w += phi * q[off + p]
                wd += phi * qd[off + p]
            u = 0.0
            ud = 0.0
            ub = 0.0
            if has_G:
                for p in range(n):
                    s = 0.0
                    sd = 0.0
                    for r in range(n):
                        g = GL[li, p, r] if at_tip else G[li, k, p, r]
                        s += g * q[off + r]
                        sd += g * qd[off + r]
                    Ge[p] = s
                    u -= 0.5 * s * q[off + p]
                    ud -= s * qd[off + p]
                    ub -= sd * qd[off + p]
            rx = x + u
            ry = w
            Rrx = ca * rx - sa * ry
            Rry = sa * rx + ca * ry
            REr0 = -sa * rx - ca * ry
            REr1 = ca * rx - sa * ry
            if at_tip:
                for j in range(nq):
                    A[0, j] += REr0 * a[j]
                    A[1, j] += REr1 * a[j]
                for p in range(n):
                    dx = -Ge[p] if has_G else 0.0
                    dy = TV[li, p]
                    A[0, off + p] += ca * dx - sa * dy
                    A[1, off + p] += sa * dx + ca * dy
                b[0] += -ad * ad * Rrx + 2.0 * ad * (-sa * ud - ca * wd) + ub * ca
                b[1] += -ad * ad * Rry + 2.0 * ad * (ca * ud - sa * wd) + ub * sa
                o[0] += Rrx
                o[1] += Rry
                Vg += _point(m, A, b, o[1], grav, M, c, gy, nq)
                for j in range(nq):
                    a_tip[j] = a[j]
                for p in range(n):
                    a_tip[off + p] += TS[li, p]
                _rotor(tip_inertia[li], a_tip, M, nq)
            else:
                for j in range(nq):
                    J[0, j] = A[0, j] + REr0 * a[j]
                    J[1, j] = A[1, j] + REr1 * a[j]
                for p in range(n):
                    dx = -Ge[p] if has_G else 0.0
                    dy = PHI[li, k, p]
                    J[0, off + p] += ca * dx - sa * dy
                    J[1, off + p] += sa * dx + ca * dy
                bias[0] = b[0] - ad * ad * Rrx + 2.0 * ad * (-sa * ud - ca * wd) + ub * ca
                bias[1] = b[1] - ad * ad * Rry + 2.0 * ad * (ca * ud - sa * wd) + ub * sa
                Vg += _point(m, J, bias, o[1] + Rry, grav, M, c, gy, nq)
        if slope:
            for p in range(n):
                a[off + p] += TS[li, p]
                alpha += TS[li, p] * q[off + p]
    for i in range(nq):
        for j in range(i + 1, nq):
            M[j, i] = M[i, j]
        gy[i] *= grav
    tip[0] = o[0]
    tip[1] = o[1]
    return Vg


def terms(P: Packed, q: NDArray, qd: NDArray):
    """(M, c, g, V_gravity, tip) from the compiled kernel."""
    M, c, gy, tip, ws, wr = P.workspace()
    Vg = _terms(q, qd, P.data, M, c, gy, tip, ws, wr)
    return M, c, gy, Vg, tip


@njit(cache=True, fastmath=False)
def _forces(q, qd, data, M, h, gy, tip, ws, wr):
    """M and h = c + D q̇ + K q + g into M, h."""
    _terms(q, qd, data, M, h, gy, tip, ws, wr)
    nq, K, D = data[0], data[22], data[23]
    for i in range(nq):
        s = gy[i]
        for j in range(nq):
            s += D[i, j] * qd[j] + K[i, j] * q[j]
        h[i] += s


def forces(P: Packed, q: NDArray, qd: NDArray):
    """(M, h) with h = c + D q̇ + K q + g, compiled."""
    M, h, gy, tip, ws, wr = P.workspace()
    _forces(q, qd, P.data, M, h, gy, tip, ws, wr)
    return M, h


@njit(cache=True, fastmath=False)
def _chol_solve(A, b):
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


@njit(cache=True, fastmath=False)
def _accel(q, qd, f, data, out, M, h, gy, tip, ws, wr):
    """q̈ = M⁻¹ (f − h) into ``out``; False when M is not positive definite."""
    _forces(q, qd, data, M, h, gy, tip, ws, wr)
    for i in range(out.size):
        out[i] = f[i] - h[i]
    return _chol_solve(M, out)


@njit(cache=True, fastmath=False)
def _jacobian(q, qd, f, data):
    """∂q̈/∂q and ∂q̈/∂q̇ by complex-step differentiation: exact to round-off, 2 n_q complex evaluations."""
    nq = data[0]
    nmax = data[16].shape[2]
    step = 1e-30
    qc = q.astype(np.complex128)
    qdc = qd.astype(np.complex128)
    fc = f.astype(np.complex128)
    M = np.empty((nq, nq), np.complex128)
    h = np.empty(nq, np.complex128)
    gy = np.empty(nq, np.complex128)
    tip = np.empty(2, np.complex128)
    ws = np.empty(4 * nq + 6 + nmax, np.complex128)
    wr = np.empty(2 * nq)
    acc = np.empty(nq, np.complex128)
    Jq = np.empty((nq, nq))
    Jqd = np.empty((nq, nq))
    for j in range(nq):
        qc[j] += 1j * step
        _accel(qc, qdc, fc, data, acc, M, h, gy, tip, ws, wr)
        qc[j] = q[j]
        for i in range(nq):
            Jq[i, j] = acc[i].imag / step
        qdc[j] += 1j * step
        _accel(qc, qdc, fc, data, acc, M, h, gy, tip, ws, wr)
        qdc[j] = qd[j]
        for i in range(nq):
            Jqd[i, j] = acc[i].imag / step
    return Jq, Jqd


def jacobian(P: Packed, q: NDArray, qd: NDArray, f: NDArray) -> tuple[NDArray, NDArray]:
    """(∂q̈/∂q, ∂q̈/∂q̇) at fixed generalized force f = B τ (complex step, compiled)."""
    return _jacobian(q, qd, f, P.data)


def accelerations(P: Packed, q: NDArray, qd: NDArray, f: NDArray) -> NDArray:
    """q̈ = M⁻¹ (f − h) with f = B τ, compiled (NaN when M is not positive definite)."""
    M, h, gy, tip, ws, wr = P.workspace()
    out = np.empty(P.nq)
    _accel(q, qd, f, P.data, out, M, h, gy, tip, ws, wr)
    return out


def aim_workspace(ns: int, nf: int) -> NDArray:
    """Scratch of :func:`_aim` for ns slow (joint + kept) and nf fast coordinates."""
    return np.zeros(ns * ns + nf * nf + nf)


@njit(cache=True, fastmath=False)
def _aim(q, qd, fgen, slow, fast, inv_tau, steady, tol, max_sweeps, data, a_dd, M, h, gy, tip, ws, wr, wa):
    """Steady/Euler manifold by fixed-point sweeps; ä into ``a_dd``, r into ``q[fast]``.

    Returns the sweeps made, −1 when the fixed point did not converge, −2 when a matrix was not
    positive definite.
    """
    K, D = data[22], data[23]
    ns, nf = slow.size, fast.size
    Mss = wa[0:ns * ns].reshape((ns, ns))
    S = wa[ns * ns:ns * ns + nf * nf].reshape((nf, nf))
    rhs_f = wa[ns * ns + nf * nf:ns * ns + nf * nf + nf]
    for sweep in range(max_sweeps):
        _forces(q, qd, data, M, h, gy, tip, ws, wr)
        for i in range(ns):
            a_dd[i] = fgen[slow[i]] - h[slow[i]]
            for j in range(ns):
                Mss[i, j] = M[slow[i], slow[j]]
        if not _chol_solve(Mss, a_dd):
            return -2
        if nf == 0:
            return sweep + 1
        for i in range(nf):
            fi = fast[i]
            acc = -h[fi]
            for j in range(nf):
                fj = fast[j]
                Kij = K[fi, fj]
                acc += Kij * q[fj]
                S[i, j] = Kij
                if not steady:
                    S[i, j] += M[fi, fj] * inv_tau * inv_tau + D[fi, fj] * inv_tau
            for j in range(ns):
                acc -= M[fi, slow[j]] * a_dd[j]
            rhs_f[i] = acc
        if not _chol_solve(S, rhs_f):
            return -2
        dr = 0.0
        rn = 0.0
        for i in range(nf):
            d = rhs_f[i] - q[fast[i]]
            dr += d * d
            rn += rhs_f[i] * rhs_f[i]
            q[fast[i]] = rhs_f[i]
        if np.sqrt(dr) <= tol * (np.sqrt(rn) + 1e-300):
            return sweep + 1
    return -1


def aim_solve(P: Packed, q: NDArray, qd: NDArray, fgen: NDArray, slow: NDArray, fast: NDArray,
              inv_tau: float, steady: bool, tol: float, max_sweeps: int) -> tuple[NDArray, int]:
    """Joint/slow accelerations on the manifold; ``q[fast]`` holds the start r and returns the converged r.

    Returns (ä, sweeps) with sweeps = −1 when the fixed point did not converge (−2: a matrix was not
    positive definite).
    """
    M, h, gy, tip, ws, wr = P.workspace()
    a_dd = np.empty(slow.size)
    sweeps = _aim(q, qd, fgen, slow, fast, inv_tau, steady, tol, max_sweeps, P.data, a_dd, M, h, gy, tip, ws,
                  wr, aim_workspace(slow.size, fast.size))
    return a_dd, sweeps
