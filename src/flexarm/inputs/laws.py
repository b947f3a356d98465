"""Torque laws as data for compiled integration loops.

:func:`compile_law` turns a flexarm torque law (:class:`~flexarm.inputs.torques.ZeroTorque`,
constant torques, :class:`~flexarm.inputs.torques.ExpressionTorque`,
:class:`~flexarm.inputs.torques.TabulatedTorque`, :class:`~flexarm.inputs.torques.PDController`)
into a :class:`LawData`, a named tuple of numpy arrays that the numba functions :func:`torque` and
:func:`torque_rate` read. Every law has the form

    τ(t, θ, ω) = τ0 + table(t) + kp (θ*(t) − θ) − kd ω + τ_ff(t),

linear in θ and ω, so ∂τ/∂θ = −diag(kp) and ∂τ/∂ω = −diag(kd).

Expressions of ``t`` (feed-forward torques, PD targets, and their exact symbolic derivatives from
:meth:`~flexarm.inputs.expr.Expression.derivative`) are compiled to *postfix programs* for a small
stack machine. Each instruction is an opcode (``LawData.ops``, int64) with one float operand
(``LawData.vals``); all programs of a law share these two arrays and a program is addressed by
``(start, length)`` (rows of ``LawData.ff``, ``target``, ``dff``, ``dtarget``; length 0 means "absent").
The interpreter walks the program once, pushing constants and ``t`` on a caller-provided scratch stack
and replacing the top one or two entries by the result of each operator; the value left at the bottom
is the program's result. Sub-trees without ``t`` are folded with numpy at compile time, and a binary
operator with a constant operand becomes one fused instruction (``x*c``, ``c - x``, ...).

Because the law is data rather than code, numba compiles :func:`torque` once for every law: a new
expression never triggers a recompile. Evaluation follows ``Expression.__call__`` operation by
operation (numpy semantics: ``step(0) = 1``, ``sign``, left-to-right ``min``/``max`` over several
arguments with nan propagation, ``^`` is ``power``, division by zero gives inf/nan silently). The
arithmetic is identical; transcendental functions come from the C library here while numpy may use its
own SIMD versions, so those can differ in the last bit (about 1e-16 relative).

:func:`breakpoints` lists the times where τ or dτ/dt can jump (table knots, zeros of the arguments of
``step``/``sign``/``abs``/``ramp``, branch switches of ``min``/``max``) so that an integrator can stop
there.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ..compiled import by_ref, deref, native
from .expr import Bin, Call, Expression, Neg, Node, Var, evaluate, has_t
from .feedback import FeedbackData, LinearFeedback, readonly
from .torques import ExpressionTorque, HeldTorque, PDController, TabulatedTorque, ZeroTorque

__all__ = ["LawData", "LawError", "breakpoints", "compile_law", "compile_closed_loop", "stack_size", "torque", "torque_ref", "torque_rate"]


class LawError(ValueError):
    """A torque law that cannot be compiled (one-line message)."""


class LawData(NamedTuple):
    """A torque law as immutable arrays for :func:`torque` / :func:`torque_rate`.

    ``n`` joints, ``m`` table rows (0: no table), ``L`` program instructions. Program references are
    ``(start, length)`` rows into ``ops``/``vals``; length 0 means the term is absent.

    Attributes
    ----------
    tau0 : ndarray, shape (n,)
        Constant torques (N m).
    kp, kd : ndarray, shape (n,)
        PD gains (zeros without feedback): ∂τ/∂θ = −diag(kp), ∂τ/∂ω = −diag(kd).
    table_t : ndarray, shape (m,)
        Table times (strictly increasing), empty without a table.
    table_v : ndarray, shape (m, n)
        Table torques, linearly interpolated, held outside the table.
    ops : ndarray of int64, shape (L,)
        Opcodes of all programs.
    vals : ndarray of float64, shape (L,)
        Constant operand of each instruction (0 where unused).
    ff, target, dff, dtarget : ndarray of int64, shape (n, 2)
        Programs of the feed-forward torque τ_ff(t), the PD target θ*(t) (present exactly for the PD
        joints) and their time derivatives.
    depth : int
        Largest stack depth of the programs (see :func:`stack_size`).
    held : bool
        The law adds a held input u to τ, set by the caller between calls of the compiled loop (the
        run's ``Buffers.hold``; :class:`~flexarm.inputs.torques.HeldTorque`): an environment's action, or a
        sampled controller's output.
    """

    tau0: NDArray[np.float64]
    kp: NDArray[np.float64]
    kd: NDArray[np.float64]
    table_t: NDArray[np.float64]
    table_v: NDArray[np.float64]
    ops: NDArray[np.int64]
    vals: NDArray[np.float64]
    ff: NDArray[np.int64]
    target: NDArray[np.int64]
    dff: NDArray[np.int64]
    dtarget: NDArray[np.int64]
    depth: int
    held: bool = False


# --------------------------------------------------------------------------
# Opcodes
# --------------------------------------------------------------------------

# push
_PUSH_C, _PUSH_T = 0, 1
# a op b (both on the stack)
_ADD, _SUB, _MUL, _DIV, _POW, _MIN, _MAX = 2, 3, 4, 5, 6, 7, 8
# x op c (c the operand)
_ADD_C, _SUB_C, _MUL_C, _DIV_C, _POW_C = 9, 10, 11, 12, 13
# c op x (c + x and c * x use the commutative forms above)
_C_SUB, _C_DIV, _C_POW = 14, 15, 16
# unary
_NEG, _SIN, _COS, _TAN, _EXP, _LOG, _SQRT, _ABS = 17, 18, 19, 20, 21, 22, 23, 24
_TANH, _SINH, _COSH, _STEP, _RAMP, _SIGN = 25, 26, 27, 28, 29, 30

_BIN = {"+": _ADD, "-": _SUB, "*": _MUL, "/": _DIV, "^": _POW}
_BIN_C = {"+": _ADD_C, "-": _SUB_C, "*": _MUL_C, "/": _DIV_C, "^": _POW_C}
_C_BIN = {"+": _ADD_C, "-": _C_SUB, "*": _MUL_C, "/": _C_DIV, "^": _C_POW}
_UNARY = {
    "sin": _SIN, "cos": _COS, "tan": _TAN, "exp": _EXP, "log": _LOG, "sqrt": _SQRT, "abs": _ABS,
    "tanh": _TANH, "sinh": _SINH, "cosh": _COSH, "step": _STEP, "ramp": _RAMP, "sign": _SIGN,
}  # fmt: skip
_STACK_EFFECT = {_PUSH_C: 1, _PUSH_T: 1, **{op: -1 for op in (_ADD, _SUB, _MUL, _DIV, _POW, _MIN, _MAX)}}


# --------------------------------------------------------------------------
# Expression -> postfix program
# --------------------------------------------------------------------------


def _constant(node: Node) -> float:
    """Value of a sub-tree without ``t``, folded exactly as ``Expression.__call__`` would compute it."""
    with np.errstate(all="ignore"):
        return float(evaluate(node, np.float64(0.0)))


def _emit(node: Node, ops: list[int], vals: list[float]) -> None:
    """Append the postfix program of ``node`` (folding sub-trees without ``t``)."""
    if not has_t(node):
        ops.append(_PUSH_C)
        vals.append(_constant(node))
    elif isinstance(node, Var):
        ops.append(_PUSH_T)
        vals.append(0.0)
    elif isinstance(node, Neg):
        _emit(node.a, ops, vals)
        ops.append(_NEG)
        vals.append(0.0)
    elif isinstance(node, Bin):
        if not has_t(node.b):
            _emit(node.a, ops, vals)
            ops.append(_BIN_C[node.op])
            vals.append(_constant(node.b))
        elif not has_t(node.a):
            _emit(node.b, ops, vals)
            ops.append(_C_BIN[node.op])
            vals.append(_constant(node.a))
        else:
            _emit(node.a, ops, vals)
            _emit(node.b, ops, vals)
            ops.append(_BIN[node.op])
            vals.append(0.0)
    elif isinstance(node, Call):
        if node.name in ("min", "max"):  # left fold, as expr._min/_max
            _emit(node.args[0], ops, vals)
            for arg in node.args[1:]:
                _emit(arg, ops, vals)
                ops.append(_MIN if node.name == "min" else _MAX)
                vals.append(0.0)
        else:
            (arg,) = node.args
            _emit(arg, ops, vals)
            ops.append(_UNARY[node.name])
            vals.append(0.0)
    else:  # pragma: no cover - the parser builds only these nodes
        raise LawError(f"cannot compile expression node {node!r}")


def _depth(ops: Sequence[int]) -> int:
    """Largest stack depth reached by a program."""
    sp = best = 0
    for op in ops:
        sp += _STACK_EFFECT.get(op, 0)
        best = max(best, sp)
    return best


class _Builder:
    """Collects the programs of one law into shared arrays."""

    def __init__(self, n: int):
        self.ops: list[int] = []
        self.vals: list[float] = []
        self.depth = 0
        self.refs = {k: np.zeros((n, 2), dtype=np.int64) for k in ("ff", "target", "dff", "dtarget")}

    def add(self, kind: str, i: int, expr: Expression, *, skip_zero: bool = False) -> None:
        """Compile ``expr`` as program ``kind`` of joint ``i`` (omitted when ``skip_zero`` and it is 0)."""
        node = expr.node
        if skip_zero and not has_t(node) and _constant(node) == 0.0:
            return
        self.refs[kind][i] = self.program(expr)

    def program(self, expr: Expression) -> tuple[int, int]:
        """Append the program of ``expr``; returns its (start, length)."""
        ops: list[int] = []
        vals: list[float] = []
        _emit(expr.node, ops, vals)
        ref = (len(self.ops), len(ops))
        self.ops += ops
        self.vals += vals
        self.depth = max(self.depth, _depth(ops))
        return ref


def _name(law: Any) -> str:
    """``type value`` for messages, e.g. ``function <lambda>``."""
    name = getattr(law, "__name__", None)
    text = name if isinstance(name, str) else repr(law)
    text = text if len(text) <= 60 else text[:57] + "..."
    return f"{type(law).__name__} {text}"


def _constants(law: Any, n: int | None) -> np.ndarray | None:
    """``law`` as ``n`` finite constant torques, or None when it is not a sequence of numbers."""
    if callable(law) or hasattr(law, "torque") or isinstance(law, (str, bytes)):
        return None
    try:
        arr = np.asarray(law)
    except (TypeError, ValueError):
        return None
    if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        return None
    arr = arr.astype(float).reshape(-1)
    if n is not None and arr.size != n:
        raise LawError(f"constant torques: expected {n} values (one per joint), got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise LawError(f"constant torques: values must be finite, got {arr.tolist()}")
    return arr


def _as_law(law: Any, n: int | None = None) -> Any:
    """Normalise ``law`` to None, a constant array or one of the flexarm law classes (``n`` checked if given)."""
    if isinstance(law, (ZeroTorque, ExpressionTorque, TabulatedTorque, PDController, HeldTorque)):
        if n is not None and law.n != n:
            raise LawError(f"torque law {_name(law)} has {law.n} joints, expected {n}")
        return law
    if law is None:
        return None
    arr = _constants(law, n)
    if arr is not None:
        return arr
    if isinstance(law, (list, tuple)) and law and all(isinstance(v, (str, Expression, int, float)) for v in law):
        try:
            return _as_law(ExpressionTorque(law), n)
        except ValueError as exc:
            raise LawError(f"torque expressions: {exc}") from None
    raise LawError(
        f"cannot compile torque law {_name(law)}: use None, ZeroTorque, n constant torques, "
        "ExpressionTorque, TabulatedTorque or PDController"
    )


def compile_closed_loop(law: Any, n: int, feedback: LinearFeedback) -> tuple[LawData, FeedbackData]:
    """:func:`compile_law` of ``law`` with a feedback: the law (its programs include the feedback's reference, and
    a sampled feedback's output is its held input) and the feedback's arrays, which the compiled run carries
    (``Buffers.fb``) so that an open-loop law's torque calls carry nothing of it."""
    if not isinstance(feedback, LinearFeedback):
        raise LawError(f"feedback = {feedback!r} is not allowed; expected a LinearFeedback")
    if isinstance(law, LawData):
        raise LawError("a closed loop compiles the torque law itself (its programs take the feedback's), not a "
                       "LawData")
    out: list = []
    data = _compile(law, n, feedback, out)
    return data, out[0]


def compile_law(law: Any, n: int) -> LawData:
    """Translate a torque law into :class:`LawData` for :func:`torque` and :func:`torque_rate`.

    Parameters
    ----------
    law : None, ZeroTorque, sequence of float, ExpressionTorque, TabulatedTorque or PDController
        The law (subclasses included); None means zero torque. A list of ``n`` numbers or expression
        strings is taken as an :class:`ExpressionTorque`.
    n : int
        Number of joints; the law must have ``n`` joints.

    Returns
    -------
    LawData
        Read-only arrays; always of the same numba type, so compiled code is reused for every law.

    Raises
    ------
    LawError
        For anything else (e.g. an arbitrary Python callable) or a joint count other than ``n``.

    Examples
    --------
    >>> law = compile_law(["0.412*step(5 - t)", 0.0], 2)
    >>> stack, out = np.empty(stack_size(law)), np.empty(2)
    >>> torque(1.0, np.zeros(2), np.zeros(2), law, stack, out)
    >>> out.tolist()
    [0.412, 0.0]
    """
    return _compile(law, n, None, None)


def _compile(law: Any, n: int, feedback: LinearFeedback | None, feedback_out: list | None) -> LawData:
    """:func:`compile_law`, and with ``feedback`` its reference programs appended and its arrays put in
    ``feedback_out``."""
    n = int(n)
    if n < 1:
        raise LawError(f"number of joints must be >= 1, got {n}")
    if isinstance(law, LawData):
        if law.tau0.size != n:
            raise LawError(f"LawData has {law.tau0.size} joints, expected {n}")
        return law
    if feedback is not None and feedback.n_joints != n:
        raise LawError(f"the feedback has {feedback.n_joints} joints, expected {n}")
    law = _as_law(law, n)
    tau0 = np.zeros(n)
    kp = np.zeros(n)
    kd = np.zeros(n)
    table_t = np.zeros(0)
    table_v = np.zeros((0, n))
    prog = _Builder(n)
    if isinstance(law, np.ndarray):
        tau0 = law
    elif isinstance(law, ExpressionTorque):
        for i, f in enumerate(law.expressions):
            if f.is_constant():
                tau0[i] = _constant(f.node)
            else:
                prog.add("ff", i, f)
                prog.add("dff", i, f.derivative(), skip_zero=True)
    elif isinstance(law, TabulatedTorque):
        table_t, table_v = law.t, law.values
    elif isinstance(law, PDController):
        kp, kd = law.kp, law.kd
        for i, f in enumerate(law.target):
            prog.add("target", i, f)
            prog.add("dtarget", i, f.derivative(), skip_zero=True)
        for i, f in enumerate(law.feedforward or ()):
            if f.is_constant():  # tau0 + pd == pd + ff exactly
                tau0[i] = _constant(f.node)
            else:
                prog.add("ff", i, f)
                prog.add("dff", i, f.derivative(), skip_zero=True)
    if feedback is not None and feedback_out is not None:
        feedback_out.append(_feedback_data(feedback, prog))
    return LawData(
        tau0=readonly(tau0, np.float64, (n,)),
        kp=readonly(kp, np.float64, (n,)),
        kd=readonly(kd, np.float64, (n,)),
        table_t=readonly(table_t, np.float64),
        table_v=readonly(table_v, np.float64, (-1, n)),
        ops=readonly(prog.ops, np.int64, (-1,)),
        vals=readonly(prog.vals, np.float64, (-1,)),
        ff=readonly(prog.refs["ff"], np.int64),
        target=readonly(prog.refs["target"], np.int64),
        dff=readonly(prog.refs["dff"], np.int64),
        dtarget=readonly(prog.refs["dtarget"], np.int64),
        depth=int(prog.depth),
        held=isinstance(law, HeldTorque) or (feedback is not None and feedback.sample > 0),
    )


def _feedback_data(fb: LinearFeedback, prog: "_Builder") -> FeedbackData:
    """The arrays of a feedback, its reference programs appended to the law's."""
    nr = len(fb.reference)
    ref, dref = np.zeros((nr, 2), np.int64), np.zeros((nr, 2), np.int64)
    for j, e in enumerate(fb.reference):
        ref[j] = prog.program(e)
        d = e.derivative()
        if has_t(d.node) or _constant(d.node) != 0.0:
            dref[j] = prog.program(d)
    ro = readonly
    if fb.limits is None:
        lo = hi = np.zeros(0)
    else:
        lo, hi = fb.limits
    sampled = fb.sample > 0
    return FeedbackData(
        active=True, sample=float(fb.sample), t0=float(fb.t0), nz=0 if sampled else fb.n_states,
        A=ro(fb.A), B=ro(fb.B), C=ro(fb.C), D=ro(fb.D), E=ro(fb.E), F=ro(fb.F), G=ro(fb.G), m0=ro(fb.m0),
        qstep=ro(fb.qstep), DG=ro(fb.D @ fb.G), BG=ro((fb.B @ fb.G).reshape(fb.n_states, fb.n_plant_states)),
        ref=readonly(ref, np.int64), dref=readonly(dref, np.int64), r0=ro(fb.r0),
        saturate=fb.limits is not None, lo=ro(lo), hi=ro(hi), x0=ro(fb.x0))


def stack_size(law: LawData) -> int:
    """Length of the float64 scratch ``stack`` that :func:`torque` / :func:`torque_rate` need (>= 1)."""
    return max(1, int(law.depth))


# --------------------------------------------------------------------------
# Compiled evaluation
# --------------------------------------------------------------------------


# Performance note: numba reference-counts the arrays a function holds (its arguments, and locals such
# as ``ops = law.ops``) and relies on LLVM's refcount pruning to remove the atomic increments. Locals
# that live across branches, or a second kind of exit (a ``raise``, an early return after a store),
# defeat the pruning and cost two atomic operations per array per call: about 150 ns on top of ~20-40
# ns for a torque call. Any decref in mid-function (an array's last use inside a branch) blocks it too.
# So the functions below read the fields in place (``law.ops[k]``), have one exit, touch every
# argument array in the entry block, and report bad arguments as nan instead of raising.


@njit(cache=True, error_model="numpy", no_cpython_wrapper=True)
def _run(ops, vals, start, length, t, stack):
    """Value at ``t`` of the program ``ops/vals[start:start + length]`` (a law's ``ops`` and ``vals``; numpy
    semantics)."""
    sp = 0
    for k in range(start, start + length):
        op = ops[k]
        if op == 0:  # _PUSH_C
            stack[sp] = vals[k]
            sp += 1
        elif op == 1:  # _PUSH_T
            stack[sp] = t
            sp += 1
        elif op <= 8:  # a op b
            sp -= 1
            a = stack[sp - 1]
            b = stack[sp]
            if op == 2:
                r = a + b
            elif op == 3:
                r = a - b
            elif op == 4:
                r = a * b
            elif op == 5:
                r = a / b
            elif op == 6:
                r = np.power(a, b)
            elif op == 7:  # np.minimum
                r = a if (a <= b or a != a) else b
            else:  # np.maximum
                r = a if (a >= b or a != a) else b
            stack[sp - 1] = r
        elif op <= 16:  # with the constant operand c
            x = stack[sp - 1]
            c = vals[k]
            if op == 9:
                r = x + c
            elif op == 10:
                r = x - c
            elif op == 11:
                r = x * c
            elif op == 12:
                r = x / c
            elif op == 13:
                r = np.power(x, c)
            elif op == 14:
                r = c - x
            elif op == 15:
                r = c / x
            else:
                r = np.power(c, x)
            stack[sp - 1] = r
        else:  # unary
            x = stack[sp - 1]
            if op == 17:
                r = -x
            elif op == 18:
                r = np.sin(x)
            elif op == 19:
                r = np.cos(x)
            elif op == 20:
                r = np.tan(x)
            elif op == 21:
                r = np.exp(x)
            elif op == 22:
                r = np.log(x)
            elif op == 23:
                r = np.sqrt(x)
            elif op == 24:
                r = np.abs(x)
            elif op == 25:
                r = np.tanh(x)
            elif op == 26:
                r = np.sinh(x)
            elif op == 27:
                r = np.cosh(x)
            elif op == 28:  # step = heaviside(x, 1)
                r = x if x != x else (0.0 if x < 0.0 else 1.0)
            elif op == 29:  # ramp = maximum(x, 0)
                r = x if (x >= 0.0 or x != x) else 0.0
            else:  # sign
                r = 1.0 if x > 0.0 else (-1.0 if x < 0.0 else (0.0 if x == 0.0 else x))
            stack[sp - 1] = r
    return stack[0]


#: the value at t of one program of a law (for the feedback's reference, :mod:`flexarm.simulation.integrators`).
run_program = _run


@njit(cache=True, no_cpython_wrapper=True)
def _segment(law, t):
    """Index k with t_k <= t < t_k+1 of the table, for t_0 <= t < t_m-1."""
    lo = 0
    hi = law.table_t.size - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if law.table_t[mid] <= t:
            lo = mid
        else:
            hi = mid
    return lo


@njit(cache=True, _nrt=False, error_model="numpy")
def torque(t, theta, omega, law, stack, out):
    """Joint torques τ(t, θ, ω) into ``out``.

    Parameters
    ----------
    t : float
        Time (s); pass a float (an int compiles a second specialisation).
    theta, omega : ndarray of float64, shape (n,)
        Joint angles (rad) and rates (rad/s).
    law : LawData
        From :func:`compile_law`.
    stack : ndarray of float64
        Scratch of length ``stack_size(law)``, allocated once by the caller.
    out : ndarray of float64, shape (n,)
        Receives the torques (N m); all nan if an array has the wrong size (``stack`` shorter than
        ``stack_size(law)``, or ``theta``, ``omega``, ``out`` not of size n). Nothing is allocated.
    """
    native(torque_ref, t, theta, omega, by_ref((law,)), stack, out)


@njit(cache=True, _nrt=False, error_model="numpy", no_cpython_wrapper=True)
def torque_ref(t, theta, omega, law_ref, stack, out):
    """:func:`torque` with the law by reference (``law_ref = by_ref((law,))``, :mod:`flexarm.compiled`): what the
    integration loops call, once per evaluation (the law is about 90 words, copied at each call by value)."""
    law, = deref(law_ref)
    n = law.tau0.size
    # one basic block, no short-circuit: theta/omega may be dead after it (see the performance note)
    bad = (stack.size < law.depth) | (out.size != n) | (theta.size != n) | (omega.size != n)
    if bad:
        for i in range(out.size):  # bad call: nan, not raise (see the performance note)
            out[i] = np.nan
        n = 0
    for i in range(n):
        out[i] = law.tau0[i]
    m = law.table_t.size
    if m > 0:
        if t != t:
            for i in range(n):
                out[i] += t
        elif t <= law.table_t[0]:
            for i in range(n):
                out[i] += law.table_v[0, i]
        elif t >= law.table_t[m - 1]:
            for i in range(n):
                out[i] += law.table_v[m - 1, i]
        else:
            k = _segment(law, t)
            w = (t - law.table_t[k]) / (law.table_t[k + 1] - law.table_t[k])
            for i in range(n):
                out[i] += (1.0 - w) * law.table_v[k, i] + w * law.table_v[k + 1, i]
    if law.ops.size == 0:
        return
    for i in range(n):
        if law.target[i, 1] > 0:
            target = _run(law.ops, law.vals, law.target[i, 0], law.target[i, 1], t, stack)
            out[i] += law.kp[i] * (target - theta[i]) - law.kd[i] * omega[i]
        if law.ff[i, 1] > 0:
            out[i] += _run(law.ops, law.vals, law.ff[i, 0], law.ff[i, 1], t, stack)


@njit(cache=True, _nrt=False, error_model="numpy")
def torque_rate(t, theta, omega, law, stack, out):
    """∂τ/∂t at fixed θ, ω into ``out`` (same arguments as :func:`torque`).

    Expressions use their exact symbolic derivatives; a table gives the slope of the segment
    ``[t_k, t_k+1)`` holding ``t`` (the right derivative at a knot) and 0 for ``t < t_0`` or
    ``t >= t_m-1``. The state enters only through ∂τ/∂θ = −diag(kp), ∂τ/∂ω = −diag(kd).
    """
    n = law.tau0.size
    # one basic block, no short-circuit: theta/omega may be dead after it (see the performance note)
    bad = (stack.size < law.depth) | (out.size != n) | (theta.size != n) | (omega.size != n)
    if bad:
        for i in range(out.size):  # bad call: nan, not raise (see the performance note)
            out[i] = np.nan
        n = 0
    for i in range(n):
        out[i] = 0.0
    m = law.table_t.size
    if m > 0:
        if t != t:
            for i in range(n):
                out[i] = t
        elif t >= law.table_t[0] and t < law.table_t[m - 1]:
            k = _segment(law, t)
            h = law.table_t[k + 1] - law.table_t[k]
            for i in range(n):
                out[i] = (law.table_v[k + 1, i] - law.table_v[k, i]) / h
    if law.ops.size == 0:
        return
    for i in range(n):
        if law.dtarget[i, 1] > 0:
            out[i] += law.kp[i] * _run(law.ops, law.vals, law.dtarget[i, 0], law.dtarget[i, 1], t, stack)
        if law.dff[i, 1] > 0:
            out[i] += _run(law.ops, law.vals, law.dff[i, 0], law.dff[i, 1], t, stack)


# --------------------------------------------------------------------------
# Breakpoints
# --------------------------------------------------------------------------


def _switches(node: Node, out: list[Node]) -> None:
    """Functions of t whose sign changes mark jumps or kinks of ``node`` (step/sign/abs/ramp, min/max)."""
    if not has_t(node) or isinstance(node, Var):
        return
    if isinstance(node, Neg):
        _switches(node.a, out)
    elif isinstance(node, Bin):
        _switches(node.a, out)
        _switches(node.b, out)
    elif isinstance(node, Call):
        for arg in node.args:
            _switches(arg, out)
        if node.name in ("step", "sign", "abs", "ramp"):
            out.append(node.args[0])
        elif node.name in ("min", "max"):  # left fold: acc = op(acc, arg)
            acc = node.args[0]
            for arg in node.args[1:]:
                diff = Bin("-", acc, arg)
                if has_t(diff):
                    out.append(diff)
                acc = Call(node.name, (acc, arg))


def _expressions(law: Any) -> list[Expression]:
    if isinstance(law, ExpressionTorque):
        return list(law.expressions)
    if isinstance(law, PDController):
        return list(law.target) + list(law.feedforward or ())
    return []


def _snap(f, x: float, before: float, after: float, a: float, b: float) -> float:
    """The double at which the sign of f switches, near brentq's root x: the exact zero if f has one there,
    else the first double on the ``after`` side. An integrator that stops there and reads the input one
    double before and one after then sees the two sides of the switch, whatever step(0) is."""
    y = x
    for _ in range(16):  # back to the side before the switch
        if not (a < y) or np.sign(f(y)) == before:
            break
        y = float(np.nextafter(y, -np.inf))
    for _ in range(32):  # forward to the zero, or to the first double after it
        z = float(np.nextafter(y, np.inf))
        if z > b:
            return x
        fz = f(z)
        if fz == 0.0 or np.sign(fz) == after:
            return z
        y = z
    return x


@functools.lru_cache(maxsize=256)
def _zeros(g: Node, t0: float, t1: float, samples: int) -> tuple[float, ...]:
    """Where the sign of g (-1, 0 or +1) changes on [t0, t1].

    Kept for the expression and interval (nodes compare by value): the cases of a sweep share their input.

    Sign changes between samples are located by ``brentq`` (opposite signs) or by bisection to the last
    double where g is 0 (an isolated zero on a sample, or the edge of an interval where g vanishes).
    Samples where g is nan are skipped.
    """
    from scipy.optimize import brentq  # deferred: scipy is slow to import

    def f(t: float) -> float:
        with np.errstate(all="ignore"):
            return float(evaluate(g, np.float64(t)))

    grid = np.linspace(t0, t1, samples)
    with np.errstate(all="ignore"):
        s = np.sign(np.broadcast_to(np.asarray(evaluate(g, grid), dtype=float), grid.shape))
    change = (s[:-1] != s[1:]) & ~np.isnan(s[:-1]) & ~np.isnan(s[1:])
    roots: list[float] = []
    for k in np.flatnonzero(change):
        a, b = float(grid[k]), float(grid[k + 1])
        if s[k] != 0.0 and s[k + 1] != 0.0:
            try:
                x = brentq(f, a, b, xtol=1e-15 * max(abs(a), abs(b), 1e-300), rtol=4 * np.finfo(float).eps,
                           maxiter=500)  # fmt: skip
            except (RuntimeError, ValueError):  # e.g. nan inside the bracket: keep the middle
                x = 0.5 * (a + b)
            else:
                x = _snap(f, x, s[k], s[k + 1], a, b)
        else:  # bisect to the boundary of {g == 0}, returning its zero side
            zero_at_a = s[k] == 0.0
            while True:
                m = 0.5 * (a + b)
                if not a < m < b:
                    break
                if (f(m) == 0.0) == zero_at_a:
                    a = m
                else:
                    b = m
            x = a if zero_at_a else b
        roots.append(float(x))
    return tuple(roots)


def breakpoints(law: Any, t0: float, t1: float, *, samples: int | None = None) -> NDArray[np.float64]:
    """Times strictly inside (t0, t1) where τ or dτ/dt can jump.

    Parameters
    ----------
    law : torque law
        The Python law object (anything :func:`compile_law` accepts).
    t0, t1 : float
        The interval, ``t0 < t1``.
    samples : int, optional
        Grid size for locating sign changes (default: 10001, or 1000 per second of span, at most
        2 000 001).

    Returns
    -------
    ndarray of float64
        Sorted unique times: a table's knots; for expressions the zeros of the arguments of
        step/sign/abs/ramp and the branch switches of min/max: sign changes on the sampling grid,
        refined by ``scipy.optimize.brentq`` (or bisection at exact zeros) to machine precision. Zeros
        that do not change the sign (touching) are found only when they fall on the grid; a zero of
        an inner min/max argument that the outer function does not select is still reported (an extra
        stop, harmless for an integrator). Empty when there are none.
    """
    t0, t1 = float(t0), float(t1)
    if not (math.isfinite(t0) and math.isfinite(t1)) or t1 <= t0:
        raise ValueError(f"breakpoints: need finite t0 < t1, got ({t0}, {t1})")
    if isinstance(law, LawData):
        raise LawError("breakpoints: pass the Python torque law, not its LawData")
    law = _as_law(law)
    found: list[float] = []
    if isinstance(law, TabulatedTorque):
        found = law.t.tolist()
    if samples is None:
        samples = int(min(2_000_001, max(10_001, math.ceil((t1 - t0) * 1000) + 1)))
    for f in _expressions(law):
        switches: list[Node] = []
        _switches(f.node, switches)
        for g in dict.fromkeys(switches):  # unique, in order
            found += _zeros(g, t0, t1, samples)
    x = np.array(sorted(v for v in found if t0 < v < t1), dtype=float)
    if x.size > 1:  # merge roots of different switch functions that agree to rounding
        keep = np.concatenate(([True], np.diff(x) > 1e-13 * np.maximum(1.0, np.abs(x[1:]))))
        x = x[keep]
    return x
