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


def centreline(bm, e, x, kinematics: str = "second-order"):
    """Positions (x + u(x), w(x)) of the points ``x`` of a beam in its base frame, for modal coordinates e
    (nt, N) — an independent geometry: "linear" (x, φ·e); "second-order" (x − ½ eᵀG(x)e, φ·e) with G(x) by the
    modes' own quadrature; "exact" ∫₀ˣ (cos ψ, sin ψ), ψ = φ'·e, by a Gauss rule on [0, x] for every x."""
    e = np.atleast_2d(np.asarray(e))
    x = np.atleast_1d(np.asarray(x, dtype=float))
    w = e @ bm.shape(x)
    if kinematics == "linear":
        return np.broadcast_to(x, w.shape).astype(w.dtype), w
    if kinematics == "second-order":
        return x[None, :] - 0.5 * np.einsum("ti,xij,tj->tx", e, bm.slope_gram_at(x), e), w

    def remainders(nodes):
        psi = e @ bm.shape(nodes, 1)
        return np.stack([-2.0 * np.sin(0.5 * psi) ** 2, np.sin(psi) - psi])

    u, v = bm.integral_to(x, remainders)
    return x[None, :] + u, w + v


def link_origins(model, q):
    """The base of every link and the end effector (n_links + 1, 2) for one q, chained with :func:`centreline`
    (numpy, independent of the kernel's geometry)."""
    o = np.zeros(2, dtype=q.dtype)
    alpha = q[0] * 0.0
    out = [o]
    for ld in model.links:
        alpha = alpha + q[ld.index]
        R = np.array([[np.cos(alpha), -np.sin(alpha)], [np.sin(alpha), np.cos(alpha)]])
        if ld.modes is None:
            o = o + R @ np.array([ld.link.length, 0.0])
        else:
            e = q[ld.modal]
            rx, ry = centreline(ld.modes, e[None, :], [ld.link.length], model.arm.centreline)
            o = o + R @ np.array([rx[0, 0], ry[0, 0]])
            if model.arm.tip_slope_coupling:
                alpha = alpha + ld.modes.tip_slope @ e
        out.append(o)
    return np.array(out)


def _points(model, q):
    """Every mass point of the arm (positions (k, 2)), its masses (k,), and every rotor: (inertia, angle)."""
    arm = model.arm
    kin = arm.centreline
    o = np.zeros(2, dtype=q.dtype)
    alpha = q[0] * 0.0
    pts, masses, rotors = [], [], []
    for ld in model.links:
        link = ld.link
        alpha = alpha + q[ld.index]
        R = np.array([[np.cos(alpha), -np.sin(alpha)], [np.sin(alpha), np.cos(alpha)]])
        rotors.append((link.hub_inertia, alpha))
        if ld.modes is None:
            pts.append(o + R @ np.array([link.com, 0.0]))
            masses.append(link.mass)
            rotors.append((link.inertia - link.mass * link.com**2, alpha))
            o = o + R @ np.array([link.length, 0.0])
            pts.append(o)
            masses.append(link.tip_mass)
            rotors.append((link.tip_inertia, alpha))
            continue
        bm = ld.modes
        e = q[ld.modal]
        x = np.append(bm.quadrature.x, link.length)
        rx, ry = centreline(bm, e[None, :], x, kin)
        local = np.stack([rx[0], ry[0]])  # (2, k)
        world = o[:, None] + R @ local
        pts.extend(world[:, :-1].T)
        masses.extend(link.mass_per_length * bm.quadrature.w)
        o = world[:, -1]
        pts.append(o)
        masses.append(link.tip_mass)
        tip_angle = alpha + bm.tip_slope @ e
        rotors.append((link.tip_inertia, tip_angle))
        if arm.tip_slope_coupling:
            alpha = tip_angle
    return np.array(pts), np.array(masses), rotors


def lagrangian_terms(model, q: NDArray, qd: NDArray, h: float = 1e-4) -> Terms:
    """M, c, g by differentiating the positions of the mass points (any ``arm.centreline``).

    The positions come from :func:`centreline` (a Gauss rule on [0, x] for every node, not the
    kernel's running-integral matrix); M = Σ m JᵀJ + Σ I aᵀa with J by complex steps; c = Σ m Jᵀ p̈|q̈=0
    where p̈|q̈=0 = d²p(q + s q̇)/ds² at s = 0 (complex step in s of the first derivative, central
    differences of steps ``h`` and h/2 for the second, Richardson-extrapolated: error O(h⁴)).
    """
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    nq = q.size
    cs = 1e-30
    p0, m, rot0 = _points(model, q)
    J = np.zeros((p0.shape[0], 2, nq))
    Ja = np.zeros((len(rot0), nq))
    for j in range(nq):
        dq = np.zeros(nq, complex)
        dq[j] = 1j * cs
        p, _, rot = _points(model, q + dq)
        J[:, :, j] = p.imag / cs
        Ja[:, j] = [np.imag(a) / cs for _, a in rot]
    inert = np.array([i for i, _ in rot0])

    def velocity(s):
        p, _, rot = _points(model, q + s * qd + 1j * cs * qd)
        return p.imag / cs

    def second(step):
        return (velocity(step) - velocity(-step)) / (2 * step)

    bias = (4.0 * second(0.5 * h) - second(h)) / 3.0  # d²p/ds² along q̇ (rotor angles are linear in q)
    M = np.einsum("k,kai,kaj->ij", m, J, J) + np.einsum("r,ri,rj->ij", inert, Ja, Ja)
    c = np.einsum("k,kai,ka->i", m, J, bias)
    g = model.arm.gravity * np.einsum("k,ki->i", m, J[:, 1, :])
    Vg = model.arm.gravity * float(m @ p0[:, 1])
    return Terms(M=M, c=c, g=g, V_gravity=Vg, tip=p0[-1])


def closed_loop_lsoda(plant, t_span, controller, reference, observer=None, y0=None, t_eval=None, outputs=None,
                      rtol=1e-7, atol=1e-10):
    """u = τ* − K (x̂ − x_ref(t)) on ``plant`` with the controller in Python and scipy's LSODA: the closed loop
    written out independently of the compiled feedback (``reference`` a callable t → x_ref in the design's
    state). Returns (t, Y) with Y the plant's states."""
    from scipy.integrate import solve_ivp
    from flexarm.analysis.linear import output_jacobian
    from flexarm.outputs import OutputMap
    from flexarm.simulation.result import state_labels

    labels = state_labels(plant)
    sel = np.array([labels.index(s) for s in controller.state_labels])
    ns = plant.n_state
    K, x0, tau0 = controller.K, controller.x0, controller.tau0
    ev = plant.evaluator()
    nx = 0
    if observer is not None:
        omap = outputs if outputs is not None else OutputMap(plant.full)
        lm = observer.design
        A, B, L, Cm = lm.A, lm.B, observer.L, observer.Cm
        nx = A.shape[0]
        nq = plant.full.n_q
        Gm = output_jacobian(omap, list(observer.measurements), np.zeros(nq), np.zeros(nq),
                             np.zeros(plant.n_joints))[:, : 2 * nq]
        y_op = np.zeros(ns)
        y_op[sel] = x0
        m_op = Gm @ np.concatenate(plant.embed(y_op))

    def fun(t, z):
        y = z[:ns]
        xhat = (x0 + z[ns:]) if observer is not None else y[sel]
        u = tau0 - K @ (xhat - reference(t))
        f, status = ev.rhs(y, u)
        if observer is None:
            return f
        dx = z[ns:]
        dm = Gm @ np.concatenate(plant.embed(y)) - m_op
        return np.concatenate([f, A @ dx + B @ (u - tau0) + L @ (dm - Cm @ dx)])

    z0 = np.concatenate([y0, (y0[sel] - x0) if observer is not None else np.zeros(0)])
    sol = solve_ivp(fun, t_span, z0, method="LSODA", t_eval=t_eval, rtol=rtol, atol=atol)
    return sol.t, sol.y[:ns], sol.y[ns:]
