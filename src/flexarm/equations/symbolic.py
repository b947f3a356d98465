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
from functools import cached_property
from typing import Any, Callable

import numpy as np
from numba.core.registry import CPUDispatcher

from ..compiled import PURE, native
from . import kernel as kn
from .dynamics import EULER, NONE

__all__ = ["pure", "kernel_terms", "spd_solve", "CasadiModel", "to_casadi", "SymbolicEquations",
           "symbolic_equations", "SYMBOLIC_MAX_COORDINATES"]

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
    if glob.get("np") is np:
        glob["np"] = _NUMPY
    for name in py.__code__.co_names:
        if isinstance(glob.get(name), CPUDispatcher):
            glob[name] = pure(glob[name])
        elif glob.get(name) is native:  # a native call: the callee made pure too, however it is named
            glob[name] = _native_pure
        elif any(glob.get(name) is f for f in PURE):  # by_ref, deref, field_ref: the value is its own reference
            glob[name] = PURE[glob[name]]
    return out


def _native_pure(fn: Callable, *args):
    """:func:`~flexarm.compiled.native` in a pure twin: the callee's pure twin, called."""
    return pure(fn)(*args) if isinstance(fn, CPUDispatcher) else fn(*args)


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
    compiled :func:`~flexarm.equations.kernel.forces`, run as Python on object arrays. The model's float arrays
    become object arrays of Python floats: a symbol times a Python float is one operation, times a NumPy float a
    round through NumPy's ufunc dispatch (on CasADi's symbols, the exact beam's node sums took 3 times as long)."""
    kd = kd._replace(**{name: v.astype(object) for name, v in kd._asdict().items()
                        if isinstance(v, np.ndarray) and v.dtype == np.float64})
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
    #: casadi.Function (x, u, r) -> (xdot, F, outputs…): the same equations with an AIM model's fast
    #: coordinates r free and its manifold residual F (size ``n_fast``; 0 for full and TGM models), for
    #: solvers that keep r as algebraic unknowns (collocation, flexarm.control.plan)
    implicit: Any = None
    n_fast: int = 0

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
        F = ca.SX(0, 1)
        sub = lambda e: e  # noqa: E731
    xdot_r = ca.vertcat(x[ns:], sdd)
    xdot = sub(xdot_r)
    qsym, qdsym = ca.SX.sym("q", nk), ca.SX.sym("qd", nk)
    Mq, hq, _ = kernel_terms(kd, [qsym[i] for i in range(nk)], [qdsym[i] for i in range(nk)])
    names, raw = [], []
    flexible = {ld.index: ld for ld in model.flexible}
    for li in range(nj):
        if li in flexible:
            names.append(f"w_tip_{li + 1}")
            raw.append(frames[li, kn.FTY])
        names += [f"x_tip_{li + 1}", f"y_tip_{li + 1}"]
        raw += [frames[li + 1, kn.FOX], frames[li + 1, kn.FOY]]
    values = [sub(v) for v in raw]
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
    implicit = ca.Function("implicit", [x, u, r], [xdot_r, F] + raw, ["x", "u", "r"], ["xdot", "F"] + names)
    return CasadiModel(
        f=ca.Function("f", [x, u], [xdot], ["x", "u"], ["xdot"]),
        M=ca.Function("M", [qsym], [_matrix(ca, Mq)], ["q"], ["M"]),
        h=ca.Function("h", [qsym, qdsym], [_matrix(ca, hq)], ["q", "qd"], ["h"]),
        outputs=ca.Function("outputs", [x, u], values, ["x", "u"], names),
        output_names=tuple(names), state_names=state_names, description=model.describe(), _strain=strain,
        implicit=implicit, n_fast=nf)


# ====================================================================== SymPy: the equations in named symbols


class _Numpy:
    """NumPy for the pure kernel, whose cos, sin and sqrt also take SymPy and CasADi expressions (each its own
    library's function: NumPy's ufuncs on a CasADi value are a deprecated legacy path of CasADi 3.8)."""

    def __getattr__(self, name: str) -> Any:
        return getattr(np, name)

    @staticmethod
    def _on(name: str, x: Any) -> Any:
        if type(x).__module__.startswith("sympy"):
            import sympy

            return getattr(sympy, name)(x)
        if type(x).__module__.startswith("casadi"):
            import casadi

            return getattr(casadi, name)(x)
        return getattr(np, name)(x)

    def cos(self, x):
        return self._on("cos", x)

    def sin(self, x):
        return self._on("sin", x)

    def sqrt(self, x):
        return self._on("sqrt", x)


_NUMPY = _Numpy()

#: SymPy names of the kernel's constants: (KernelData field, row index or None) → name stem
#: (docs/derivation.md): L length, m mass moving with the link's frame, s its first moment, I the constant part of
#: the inertia about the joint, m^{t} and J^{t} the tip body, J^{h} hub + tip inertia; P = ∫φ, Q = ∫xφ (+ the tip
#: body's), φ^{L} = φ(L), φ^{L'} = φ'(L); M^{φ} = ∫φφᵀ, M^{e} (+ the tip body's), Γ = ∫G, Γ^{x} = ∫xG, G^{L} = G(L),
#: Λ = ∫φG, T = ∫GG (per unit of the link's mass measure)
_NAMES = {("link", kn.LEN): "L", ("link", kn.M0): "m", ("link", kn.M1): "s", ("link", kn.IAA): "I",
          ("link", kn.TIPM): "m^{t}", ("link", kn.TIPJ): "J^{t}", ("link", kn.HUBJ): "J^{h}",
          ("vec", kn.VP): "P", ("vec", kn.VQA): "Q", ("vec", kn.VTV): r"\phi^{L}", ("vec", kn.VTS): r"\phi^{L'}",
          ("mat", kn.XMPHI): r"M^{\phi}", ("mat", kn.XMEE): "M^{e}", ("mat", kn.XGAM): r"\Gamma",
          ("mat", kn.XGAMX): r"\Gamma^{x}", ("mat", kn.XGL): "G^{L}"}


def _plain_name(name: str) -> str:
    """A symbol's LaTeX name as a Python identifier: ``\\theta_{1}`` → ``theta_1``, ``e_{2,1}`` → ``e_2_1``,
    ``\\dot{\\theta_{1}}`` → ``dtheta_1``, ``M^{\\phi}_{2,1,1}`` → ``M_phi_2_1_1``, ``\\phi^{L'}_{2,1}`` →
    ``phi_Lp_2_1``."""
    import re

    out = re.sub(r"\\dot\{(.*)\}$", r"d\1", name)
    out = out.replace("'", "p").replace("\\", "").replace("^", "_")
    out = re.sub(r"[{},]", "_", out)
    return re.sub(r"_+", "_", out).strip("_")


@dataclass(frozen=True)
class SymbolicEquations:
    """M(q) q̈ + h(q, q̇) = B τ of a model in SymPy, with h = c + D q̇ + K q + g: the coordinates, the matrices,
    and the value of every named constant (the kernel's modal integrals, K, D, g)."""

    q: tuple
    qd: tuple
    M: Any  # sympy.Matrix
    h: Any
    K: Any
    D: Any
    constants: dict

    def text(self, latex: bool = True) -> str:
        """The equations, every nonzero entry of M (upper triangle), h, K and D, then the constants' values: in
        LaTeX, or as plain SymPy expressions."""
        import sympy

        if latex:
            show = sympy.latex
        else:  # Python names (theta_1, e_2_1, dtheta_1, M_phi_2_1_1, …): the text can be read back by SymPy
            syms = set(self.constants) | set(self.q) | set(self.qd)
            plain = {x: sympy.Symbol(_plain_name(x.name)) for x in syms}
            if len(set(plain.values())) < len(plain):  # (two LaTeX names on one Python name: keep LaTeX's)
                plain = {}

            def show(e):
                return sympy.sstr(sympy.sympify(e).xreplace(plain))
        c = "%" if latex else "#"
        lines = [f"{c} flexarm: M(q) q'' + h(q, q') = B tau, with h = c(q, q') + D q' + K q + g(q)",
                 f"{c} q = (" + ", ".join(show(v) for v in self.q) + ")"]
        entry = (lambda n, *ij: f"{n}_{{{''.join(str(k) for k in ij)}}}") if latex else \
            (lambda n, *ij: f"{n}_{'_'.join(str(k) for k in ij)}")
        for name, mat in (("M", self.M), ("K", self.K), ("D", self.D)):
            for i in range(mat.rows):
                for j in range(i, mat.cols):
                    if mat[i, j] != 0:
                        lines.append(f"{entry(name, i + 1, j + 1)} = {show(mat[i, j])}")
        for i in range(self.h.rows):
            if self.h[i] != 0:
                lines.append(f"{entry('h', i + 1)} = {show(self.h[i])}")
        lines.append(f"{c} constants (SI units)")
        lines += [f"{show(s)} = {v:.10g}" for s, v in self.constants.items()]
        return "\n".join(lines) + "\n"

    def numeric(self, q, qd) -> tuple[np.ndarray, np.ndarray]:
        """(M, h) at the state (q, q̇) and the constants' values, in floating point: the kernel's values, for a
        check. The expressions are translated to NumPy once (``sympy.lambdify``; substituting into them each time
        takes seconds)."""
        fn, values = self._numeric
        M, h = fn(np.asarray(q, dtype=float), np.asarray(qd, dtype=float), values)
        return np.array(M, dtype=float), np.array(h, dtype=float).ravel()

    @cached_property
    def _numeric(self):
        import sympy

        consts = list(self.constants)
        fn = sympy.lambdify([list(self.q), list(self.qd), consts], [self.M, self.h], modules="numpy", cse=True)
        return fn, np.array([self.constants[c] for c in consts], dtype=float)


#: the most coordinates :func:`symbolic_equations` takes (the expressions grow fast with the modes).
SYMBOLIC_MAX_COORDINATES = 6


def _tidy(theta):
    """A simplifier for the kernel's expressions: the products of sines and cosines (of the absolute angles, and of
    the tip slopes φ'(L)·e a link's frame turns by) reduced by cos² + sin² = 1, and decimal coefficients made
    rational. The expression is expanded as a polynomial in the sines, cosines and every other symbol (numbers as
    coefficients, in SymPy's sparse polynomial ring), and each sⁿ becomes s^(n mod 2) (1 − c²)^⌊n/2⌋: its normal
    form modulo {c² + s² − 1}, a Gröbner basis in any order that puts each s before its c."""
    from math import comb

    import sympy

    pairs: dict = {}  # argument → (its cosine's dummy, its sine's)
    for i, t in enumerate(theta):
        pairs[t] = (sympy.Dummy(f"c{i}"), sympy.Dummy(f"s{i}"))

    def polynomial(e, gens):
        """e as an element of the sparse polynomial ring in ``gens`` over the rationals, or the floats where e has
        any (products expanded there, not by SymPy's expand), or None when it is not a polynomial in them."""
        from sympy.polys.domains import QQ, RR
        from sympy.polys.rings import ring

        domain = RR if e.atoms(sympy.Float) else QQ  # (exact rationals stay exact)
        R, *g = ring(gens, domain)
        index = {x: g[i] for i, x in enumerate(gens)}
        memo: dict = {}

        def walk(x):
            got = memo.get(x)
            if got is not None:
                return got
            if x in index:
                v = index[x]
            elif x.is_Number:
                v = R(domain.convert(x))
            elif x.is_Add:
                v = R.zero
                for a in x.args:
                    v += walk(a)
            elif x.is_Mul:
                v = R.one
                for a in x.args:
                    v *= walk(a)
            elif x.is_Pow and x.exp.is_Integer and x.exp >= 0:
                v = walk(x.base) ** int(x.exp)
            else:
                raise ValueError(x)
            memo[x] = v
            return v

        try:
            return R, walk(e)
        except ValueError:
            return None

    def reduce_squares(d, n):
        """The monomials d (generators s_1..s_n, c_1..c_n, others) with every s_i² replaced by 1 − c_i²."""
        out: dict = {}
        for mono, coeff in d.items():
            terms = [(list(mono), coeff)]
            for i in range(n):
                nxt = []
                for m, cf in terms:
                    k, r = divmod(m[i], 2)
                    if k == 0:
                        nxt.append((m, cf))
                        continue
                    for j in range(k + 1):  # (1 − c²)^k = Σ_j C(k, j) (−1)^j c^{2j}
                        mm = list(m)
                        mm[i] = r
                        mm[n + i] += 2 * j
                        nxt.append((mm, cf * comb(k, j) * (-1) ** j))
                terms = nxt
            for m, cf in terms:
                key = tuple(m)
                out[key] = out.get(key, 0) + cf
        return {m: c for m, c in out.items() if c != 0}

    def tidy(e):
        e = sympy.expand_trig(sympy.sympify(e))
        for f in e.atoms(sympy.sin, sympy.cos):
            if f.args[0] not in pairs:
                k = len(pairs)
                pairs[f.args[0]] = (sympy.Dummy(f"c{k}"), sympy.Dummy(f"s{k}"))
        to_cs = {**{sympy.cos(a): c for a, (c, _s) in pairs.items()}, **{sympy.sin(a): s for a, (_c, s) in pairs.items()}}
        e = e.xreplace(to_cs)
        used = [(c, s) for c, s in pairs.values() if c in e.free_symbols or s in e.free_symbols]
        S, C = [s for _, s in used], [c for c, _ in used]
        others = sorted(e.free_symbols - set(C + S), key=str)
        gens = [*S, *C, *others]
        got = polynomial(e, gens) if gens else None
        if got is not None:
            R, P = got
            e = R.from_dict(reduce_squares(dict(P), len(S))).as_expr()
        elif gens:  # (not a polynomial in them: SymPy's own expansion and division)
            e = sympy.expand(e)
            if S:
                e = sympy.reduced(e, [c**2 + s**2 - 1 for c, s in used], *gens)[1]
        back = {**{c: sympy.cos(a) for a, (c, _s) in pairs.items()}, **{s: sympy.sin(a) for a, (_c, s) in pairs.items()}}
        e = e.xreplace(back)  # (a sum of monomials already)
        return e.xreplace({f: sympy.nsimplify(f, rational=True) for f in e.atoms(sympy.Float)
                           if abs(float(f) * 64 - round(float(f) * 64)) < 1e-12})

    return tidy


def symbolic_equations(model) -> SymbolicEquations:
    """The equations of a full second-order ``model`` (at most :data:`SYMBOLIC_MAX_COORDINATES` coordinates) in
    SymPy, the kernel's constants as named symbols: the kernel's own code run on SymPy objects."""
    import sympy

    form = model.form
    kd = form.kd
    if form.manifold != NONE or model.n_q != kd.nq:
        raise ValueError("equations: a full model is printed (a reduced model's equations are its kernel's)")
    if kd.exact:
        raise ValueError("equations: the exact beam's link sums are node sums, not polynomials in the modal "
                         "coordinates; use beam_kinematics = \"second-order\" to print them")
    if kd.nq > SYMBOLIC_MAX_COORDINATES:
        raise ValueError(f"equations: the arm has {kd.nq} coordinates; at most {SYMBOLIC_MAX_COORDINATES} are "
                         "printed (fewer modes, e.g. modes = 1)")
    constants: dict = {}

    def named(value: float, name: str):
        if value == 0.0:
            return sympy.Integer(0)
        s = sympy.Symbol(name)
        constants[s] = float(value)
        return s

    arrays = {}
    t_order: dict = {}
    for fieldname in ("link", "vec", "mat", "Lam", "T"):
        a = np.asarray(getattr(kd, fieldname))
        out = np.empty(a.shape, dtype=object)
        for idx in np.ndindex(a.shape):
            li, rest = idx[0] + 1, idx[1:]
            if fieldname in ("link", "vec", "mat"):
                stem = _NAMES.get((fieldname, rest[0]), f"{fieldname}{rest[0]}")
                sub = [str(li)] + [str(k + 1) for k in rest[1:]]
                if fieldname == "mat":  # symmetric in its two modal indices: one name per pair
                    sub = [str(li)] + [str(k + 1) for k in sorted(rest[1:])]
                    key = (fieldname, idx[0], rest[0], tuple(sorted(rest[1:])))
            elif fieldname == "Lam":  # stored [k, b, a]: named Λ_{k,a,b}
                stem = r"\Lambda"
                sub = [str(li)] + [str(rest[0] + 1), str(rest[2] + 1), str(rest[1] + 1)]
                key = None
            else:  # packed (kernel.pack_t): named T_{k,a,l,b}
                stem = "T"
                n = int(kd.ilink[idx[0], kn.NMODES])
                if n not in t_order:
                    t_order[n] = kn.t_index(n)
                order = t_order[n]
                kalb = order[rest[0]] if rest[0] < len(order) else (0, 0, 0, 0)  # (past the link's own: padding, 0)
                sub = [str(li)] + [str(int(v) + 1) for v in kalb]
                key = None
            name = f"{stem}_{{{','.join(sub)}}}"
            if fieldname == "mat":
                prev = arrays.get(key)
                out[idx] = prev if prev is not None and a[idx] != 0.0 else named(float(a[idx]), name)
                arrays[key] = out[idx]
            else:
                out[idx] = named(float(a[idx]), name)
        arrays[fieldname] = out
    nq = kd.nq
    KD = np.empty((2, nq, nq), dtype=object)
    for k, stem in enumerate(("K", "D")):
        for i in range(nq):
            for j in range(nq):
                v = float(kd.KD[k, i, j])
                a, b = sorted((i, j))
                KD[k, i, j] = KD[k, a, b] if j < i else named(v, f"{stem}_{{{a + 1}{b + 1}}}")
    g = named(float(kd.grav), "g")
    skd = kd._replace(grav=g, link=arrays["link"], vec=arrays["vec"], mat=arrays["mat"], Lam=arrays["Lam"],
                      T=arrays["T"], KD=KD)
    names = []
    for ld in model.links:
        names.append(sympy.Symbol(rf"\theta_{{{ld.index + 1}}}"))
    for ld in model.flexible:
        names += [sympy.Symbol(f"e_{{{ld.index + 1},{k + 1}}}") for k in range(ld.n_modes)]
    q = tuple(names)
    qd = tuple(sympy.Symbol(rf"\dot{{{sympy.latex(s)}}}") for s in q)
    M, h, _ = kernel_terms(skd, list(q), list(qd))
    tidy = _tidy(q[: kd.nj])
    Mm = sympy.Matrix(nq, nq, lambda i, j: tidy(M[i, j]))
    hv = sympy.Matrix(nq, 1, lambda i, _j: tidy(h[i]))
    return SymbolicEquations(q=q, qd=qd, M=Mm, h=hv, K=sympy.Matrix(KD[0]), D=sympy.Matrix(KD[1]),
                             constants=constants)
