"""The kernel's own code on symbols: a model's equations as CasADi functions, from the one source.

:func:`pure` turns a compiled kernel function back into Python — its ``py_func``, whose compiled callees are
made pure in turn — and the kernel, being dtype-generic, then runs on object arrays of ``casadi.SX`` (or of
SymPy symbols) exactly as it runs on float64 and complex128 states: no line of the physics is written again.
:func:`to_casadi` builds on it:

- ``f(x, u) → ẋ`` with x = (q_s, q̇_s) the model's state and u the joint torques:
  q̈_s = M_ss⁻¹ (B τ − h)_s, solved by the kernel's own Cholesky solve on the symbols (the same operations
  as the compiled evaluation, so the two agree to round-off even where M is ill-conditioned; a symbolic M's
  pivots cannot be tested and are taken as positive);
- an AIM model's fast coordinates r solve the manifold F(r; x, u) = M_fs s̈ + h_f − f_f (+ the implicit
  Euler terms) = 0, the same residual as the compiled evaluation (:mod:`~flexarm.equations.dynamics`),
  through a ``casadi.rootfinder`` (Newton) inside ``f``: its derivatives are the implicit function's;
- ``M(q)``, ``h(q, q̇)`` over the kernel's coordinates (all of them for an AIM model, whose fast ones are r);
- ``outputs(x, u)``: the tip deflection ``w_tip_j`` of every flexible link, the link-tip positions ``x_tip_i``,
  ``y_tip_i`` in the base frame (from the kernel's frames), and ``strain(link, x, y)`` for a gauge,
  −y w''(x), linear in the modal coordinates (its coefficients are the model's own strain map).

CasADi is imported when it is needed, not with flexarm.
"""

from __future__ import annotations

import types
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from numba.core.registry import CPUDispatcher

from . import kernel as kn
from .dynamics import EULER, NONE

__all__ = ["pure", "kernel_terms", "spd_solve", "CasadiModel", "to_casadi"]

_PURE: dict[Any, Callable] = {}


def pure(fn: Callable) -> Callable:
    """The pure-Python twin of a compiled function (its ``py_func``), with every compiled function it calls made
    pure too; a plain function's callees are made pure the same way."""
    if fn in _PURE:
        return _PURE[fn]
    py = fn.py_func if isinstance(fn, CPUDispatcher) else fn
    glob = dict(py.__globals__)
    out = types.FunctionType(py.__code__, glob, py.__name__, py.__defaults__, py.__closure__)
    _PURE[fn] = out
    for name in py.__code__.co_names:
        if isinstance(glob.get(name), CPUDispatcher):
            glob[name] = pure(glob[name])
    return out


def _always(_s) -> bool:
    return True


def spd_solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x = A⁻¹ b for symbolic object arrays, by the kernel's :func:`~flexarm.equations.kernel.chol_solve`."""
    solve = pure(kn.chol_solve)
    solve.__globals__["positive_pivot"] = _always  # a symbol has no sign to test
    A, x = np.array(A, dtype=object), np.array(b, dtype=object)
    solve(A, x)
    return x


def kernel_terms(kd: kn.KernelData, q, qd) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M, h, frames) of the kernel at symbolic ``q``, ``qd`` (sequences of scalars of one symbolic type): the
    compiled :func:`~flexarm.equations.kernel.forces`, run as Python on object arrays."""
    w = kn.work(kd, object)
    qa = np.empty(kd.nq, dtype=object)
    qda = np.empty(kd.nq, dtype=object)
    for i in range(kd.nq):
        qa[i], qda[i] = q[i], qd[i]
    pure(kn.forces)(qa, qda, kd, w)
    return w.M, w.vq[kn.VH], w.frame


@dataclass(frozen=True)
class CasadiModel:
    """A model's equations as CasADi functions (module notes)."""

    f: Any  # casadi.Function (x, u) -> xdot
    M: Any  # casadi.Function q -> M, over the kernel's coordinates
    h: Any  # casadi.Function (q, qd) -> h
    outputs: Any  # casadi.Function (x, u) -> named outputs
    output_names: tuple[str, ...]
    state_names: tuple[str, ...]
    description: str
    _strain: Callable[[int, float, float], Any]

    def strain(self, link: int, x: float, y: float):
        """casadi.Function (x, u) -> ε = −y w''(x) of flexible link ``link`` (1-based) at ``x`` (m from its base)."""
        return self._strain(link, x, y)


def _matrix(ca, rows) -> Any:
    rows = np.asarray(rows, dtype=object)
    if rows.ndim == 1:
        return ca.vertcat(*[ca.SX(v) for v in rows])
    return ca.vertcat(*[ca.horzcat(*[ca.SX(v) for v in r]) for r in rows])


def to_casadi(model) -> CasadiModel:
    """The equations of ``model`` (full, TGM or AIM; second-order or exact beam) as CasADi functions."""
    import casadi as ca

    form = model.form
    kd = form.kd
    slow, fast = np.asarray(form.slow), np.asarray(form.fast)
    ns, nf, nj, nk = slow.size, fast.size, kd.nj, kd.nq
    x = ca.SX.sym("x", 2 * ns)
    u = ca.SX.sym("u", nj)
    r = ca.SX.sym("r", nf)
    q, qd, f = [ca.SX(0)] * nk, [ca.SX(0)] * nk, [ca.SX(0)] * nk
    for i, k in enumerate(slow):
        q[k], qd[k] = x[i], x[ns + i]
    for i, k in enumerate(fast):
        q[k] = r[i]  # the fast rates are 0 on the manifold, as in the compiled evaluation
    for i in range(nj):
        f[i] = u[i]
    M, h, frame = kernel_terms(kd, q, qd)
    Mm, hv, fv = _matrix(ca, M), _matrix(ca, h), ca.vertcat(*f)
    fo = np.empty(nk, dtype=object)
    fo[:] = f
    sdd = _matrix(ca, spd_solve(M[np.ix_(slow, slow)], fo[slow] - h[slow]))
    frames = _matrix(ca, frame)
    if form.manifold != NONE:
        F = Mm[fast.tolist(), slow.tolist()] @ sdd + hv[fast.tolist()] - fv[fast.tolist()]
        if form.manifold == EULER:
            KD = np.asarray(kd.KD[1])[np.ix_(fast, fast)]
            F = F + (Mm[fast.tolist(), fast.tolist()] * form.inv_tau**2 + ca.DM(KD) * form.inv_tau) @ r
        p = ca.vertcat(x, u)
        solve = ca.rootfinder("manifold", "newton", ca.Function("F", [r, p], [F]), {"abstol": 1e-13})
        r_of = solve(ca.DM.zeros(nf), p)
        sub = lambda e: ca.substitute(e, r, r_of)  # noqa: E731
    else:
        sub = lambda e: e  # noqa: E731
    xdot = ca.vertcat(x[ns:], sub(sdd))
    qsym, qdsym = ca.SX.sym("q", nk), ca.SX.sym("qd", nk)
    Mq, hq, _ = kernel_terms(kd, [qsym[i] for i in range(nk)], [qdsym[i] for i in range(nk)])
    names, values = [], []
    flexible = {ld.index: ld for ld in model.flexible}
    for li in range(nj):
        if li in flexible:
            names.append(f"w_tip_{li + 1}")
            values.append(sub(frames[li, kn.FTY]))
        names += [f"x_tip_{li + 1}", f"y_tip_{li + 1}"]
        values += [sub(frames[li + 1, kn.FOX]), sub(frames[li + 1, kn.FOY])]
    full = model.full
    own = np.asarray(model.kernel_index)

    def strain(link: int, xs: float, y: float):
        if link - 1 not in flexible:
            raise ValueError(f"strain: link {link} is not a flexible link of the model; its flexible links are "
                             f"{', '.join(str(i + 1) for i in flexible) or 'none'}")
        basis = np.zeros((nk, full.n_q))
        basis[np.arange(nk), own] = 1.0  # the strain map is linear in the modal coordinates
        coef = np.asarray(full.strain(basis, link, [xs], y), dtype=float)[:, 0]
        eps = sum(float(coef[k]) * q[k] for k in range(nk) if coef[k] != 0.0)
        return ca.Function(f"strain_{link}", [x, u], [sub(ca.SX(eps))], ["x", "u"], ["strain"])

    state_names = tuple(f"q{k}" for k in slow) + tuple(f"qd{k}" for k in slow)
    return CasadiModel(
        f=ca.Function("f", [x, u], [xdot], ["x", "u"], ["xdot"]),
        M=ca.Function("M", [qsym], [_matrix(ca, Mq)], ["q"], ["M"]),
        h=ca.Function("h", [qsym, qdsym], [_matrix(ca, hq)], ["q", "qd"], ["h"]),
        outputs=ca.Function("outputs", [x, u], values, ["x", "u"], names),
        output_names=tuple(names), state_names=state_names, description=model.describe(), _strain=strain)
