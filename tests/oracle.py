"""Node-sum oracle: the equations of motion as Gauss sums over beam nodes (Kane's form), in NumPy.

An independent evaluation of the same physics as flexarm's compiled kernel, kept here to check it:
every body of the arm is a set of mass points (the Gauss nodes of a beam with weights ρ·wₖ, the
centre of a rigid link, tip bodies) and rotary inertias; for a point p(q) with Jacobian J = ∂p/∂q and
velocity-product acceleration a = J̇ q̇,

    M = Σ m JᵀJ + Σ I aₐ aₐᵀ,     c = Σ m Jᵀ a,     g = Σ m g Jᵀ ŷ.

The kernel instead contracts precomputed modal tensors; the two must agree to round-off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

_E = np.array([[0.0, -1.0], [1.0, 0.0]])  # rotation by +90°: dR/dα = R E


@dataclass(frozen=True)
class Terms:
    M: NDArray
    c: NDArray
    g: NDArray
    V_gravity: float
    tip: NDArray


def node_sum_terms(model, q: NDArray, qd: NDArray) -> Terms:
    """M, c, g, the gravity potential and the tip position of ``model`` by sums over Gauss nodes."""
    arm = model.arm
    nq = model.n_q
    M = np.zeros((nq, nq))
    c = np.zeros(nq)
    gy = np.zeros(nq)
    Vg = 0.0
    grav = arm.gravity
    o = np.zeros(2)
    A = np.zeros((2, nq))
    b = np.zeros(2)
    alpha = 0.0
    a = np.zeros(nq)

    def point(mass, J, bias, p):
        nonlocal Vg
        if mass == 0.0:
            return
        M[:] += mass * (J.T @ J)
        c[:] += mass * (J.T @ bias)
        gy[:] += mass * J[1]
        Vg += mass * grav * p[1]

    def rotor(inertia, av):
        if inertia != 0.0:
            M[:] += inertia * np.outer(av, av)

    for ld in model.links:
        link = ld.link
        i = ld.index
        a = a.copy()
        a[i] += 1.0
        alpha = alpha + q[i]
        ad = float(a @ qd)
        ca, sa = np.cos(alpha), np.sin(alpha)
        R = np.array([[ca, -sa], [sa, ca]])
        RE = R @ _E
        rotor(link.hub_inertia, a)
        if ld.modes is None:
            rigid_inertia = link.inertia - link.mass * link.com**2
            r = np.array([link.com, 0.0])
            point(link.mass, A + np.outer(RE @ r, a), b - ad**2 * (R @ r), o + R @ r)
            rotor(rigid_inertia, a)
            rt = np.array([link.length, 0.0])
            o = o + R @ rt
            A = A + np.outer(RE @ rt, a)
            b = b - ad**2 * (R @ rt)
            point(link.tip_mass, A, b, o)
            rotor(link.tip_inertia, a)
            continue
        bm = ld.modes
        quad = bm.quadrature
        x, m, phi = quad.x, link.mass_per_length * quad.w, bm.shape(quad.x)
        G = bm.slope_gram_at(x) if arm.geometric_stiffening else None
        G_tip = bm.integrals.slope_gram if arm.geometric_stiffening else None
        s = ld.modal
        e, ed = q[s], qd[s]
        w = e @ phi
        wd = ed @ phi
        nk = x.size
        Dr = np.zeros((nk, 2, ld.n_modes))
        Dr[:, 1, :] = phi.T
        if G is not None:
            Ge = G @ e
            u = -0.5 * (Ge @ e)
            ud = -(Ge @ ed)
            ub = -((G @ ed) @ ed)
            Dr[:, 0, :] = -Ge
        else:
            u = ud = ub = np.zeros(nk)
        r = np.stack([x + u, w], axis=1)
        rd = np.stack([ud, wd], axis=1)
        J = np.broadcast_to(A, (nk, 2, nq)).copy()
        J += (r @ RE.T)[:, :, None] * a[None, None, :]
        J[:, :, s] += R @ Dr
        bias = b[None, :] - ad**2 * (r @ R.T) + 2.0 * ad * (rd @ RE.T) + np.outer(ub, R[:, 0])
        mJ = (J * m[:, None, None]).reshape(2 * nk, nq)
        M += mJ.T @ J.reshape(2 * nk, nq)
        c += mJ.T @ bias.reshape(2 * nk)
        gy += mJ[1::2].sum(axis=0)
        Vg += grav * float(m @ (o[1] + r @ R[1]))
        tv, ts = bm.tip_value, bm.tip_slope
        wL, wLd = float(tv @ e), float(tv @ ed)
        DrL = np.zeros((2, ld.n_modes))
        DrL[1] = tv
        if G_tip is not None:
            GLe = G_tip @ e
            uL, uLd, uLb = -0.5 * float(GLe @ e), -float(GLe @ ed), -float(ed @ G_tip @ ed)
            DrL[0] = -GLe
        else:
            uL = uLd = uLb = 0.0
        rL = np.array([link.length + uL, wL])
        rLd = np.array([uLd, wLd])
        A = A + np.outer(RE @ rL, a)
        A[:, s] += R @ DrL
        b = b - ad**2 * (R @ rL) + 2.0 * ad * (RE @ rLd) + uLb * R[:, 0]
        o = o + R @ rL
        a_tip = a.copy()
        a_tip[s] += ts
        point(link.tip_mass, A, b, o)
        rotor(link.tip_inertia, a_tip)
        if arm.tip_slope_coupling:
            a = a_tip
            alpha = alpha + float(ts @ e)
    return Terms(M=0.5 * (M + M.T), c=c, g=grav * gy, V_gravity=Vg, tip=o)
