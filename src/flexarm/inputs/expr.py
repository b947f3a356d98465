"""Safe expressions of one variable ``t`` (time).

A small recursive-descent parser turns text such as ``"0.412*step(5 - t)"``
into a tree that is evaluated with numpy and differentiated symbolically.
Nothing is passed to ``eval``/``exec``/``compile``: the only names an
expression can reach are the variable ``t``, the constants ``pi`` and ``e``
and the functions listed in :data:`FUNCTIONS`.

Grammar (``^`` and ``**`` are the same operator)::

    expr   := term (('+' | '-') term)*
    term   := unary (('*' | '/') unary)*
    unary  := ('+' | '-') unary | power
    power  := atom (('^' | '**') unary)?        # right-associative
    atom   := NUMBER | 't' | 'pi' | 'e' | NAME '(' expr (',' expr)* ')'
            | '(' expr ')'

so ``-t^2 == -(t^2)``, ``2^3^2 == 2^(3^2)`` and ``2^-1 == 0.5``.
"""

from __future__ import annotations

import functools
import math
import operator
import re
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..schema import did_you_mean

__all__ = [
    "CONSTANTS",
    "FUNCTIONS",
    "Expression",
    "ExpressionError",
    "as_function",
    "parse",
    "replace_t",
    "Node",
    "Num",
    "Var",
    "Neg",
    "Bin",
    "Call",
    "evaluate",
    "has_t",
]


class ExpressionError(ValueError):
    """An expression string that cannot be parsed (one-line message)."""


# --------------------------------------------------------------------------
# Expression tree (public: the compiled laws walk it)
# --------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Num:
    value: float
    name: str | None = None  # "pi" / "e" when written by name


@dataclass(frozen=True, slots=True)
class Var:
    pass


@dataclass(frozen=True, slots=True)
class Neg:
    a: "Node"


@dataclass(frozen=True, slots=True)
class Bin:
    op: str  # one of + - * / ^
    a: "Node"
    b: "Node"


@dataclass(frozen=True, slots=True)
class Call:
    name: str
    args: tuple["Node", ...]


Node = Num | Var | Neg | Bin | Call

_T = Var()
_ZERO = Num(0.0)
_ONE = Num(1.0)
_TWO = Num(2.0)

CONSTANTS: dict[str, float] = {"pi": math.pi, "e": math.e}
"""Named constants an expression may use."""


def _min(*xs):
    out = xs[0]
    for x in xs[1:]:
        out = np.minimum(out, x)
    return out


def _max(*xs):
    out = xs[0]
    for x in xs[1:]:
        out = np.maximum(out, x)
    return out


# name -> (numpy implementation, minimum arity, maximum arity or None)
_FUNCS: dict[str, tuple[Callable, int, int | None]] = {
    "sin": (np.sin, 1, 1),
    "cos": (np.cos, 1, 1),
    "tan": (np.tan, 1, 1),
    "exp": (np.exp, 1, 1),
    "log": (np.log, 1, 1),
    "sqrt": (np.sqrt, 1, 1),
    "abs": (np.abs, 1, 1),
    "tanh": (np.tanh, 1, 1),
    "sinh": (np.sinh, 1, 1),
    "cosh": (np.cosh, 1, 1),
    "step": (lambda x: np.heaviside(x, 1.0), 1, 1),
    "ramp": (lambda x: np.maximum(x, 0.0), 1, 1),
    "sign": (np.sign, 1, 1),
    "min": (_min, 2, None),
    "max": (_max, 2, None),
}

FUNCTIONS: tuple[str, ...] = tuple(sorted(_FUNCS))
"""Names of the functions an expression may call."""

# Python's operators on numpy float64 scalars and arrays: the same IEEE results as np.add … np.true_divide, without
# a ufunc call's overhead on a scalar; "^" is numpy's power itself (an array's ** takes shortcuts for some exponents)
_BINOPS: dict[str, Callable] = {
    "+": operator.add,
    "-": operator.sub,
    "*": operator.mul,
    "/": operator.truediv,
    "^": np.power,
}

_MAX_NESTING = 100  # parser recursion (parentheses, unary signs, exponents)
_MAX_DEPTH = 250  # depth of the finished tree (e.g. long sums)


def evaluate(node: Node, t):
    """Evaluate the tree ``node`` at ``t`` (numpy semantics; call inside ``np.errstate``)."""
    return function_of(node)(t)


@functools.lru_cache(maxsize=1024)
def function_of(node: Node) -> Callable:
    """The tree ``node`` as one Python function of t, built once: nested closures over numpy float64 constants,
    so that a scalar t is computed in numpy's scalar arithmetic (the same IEEE results as its ufuncs on arrays,
    and the same inf/nan where they give them) without walking the tree at each call (about 1 µs instead of
    7–10 µs for the derivatives of a sine)."""
    if isinstance(node, Num):
        v = np.float64(node.value)
        return lambda t: v
    if isinstance(node, Var):
        return lambda t: t
    if isinstance(node, Neg):
        a = function_of(node.a)
        return lambda t: -a(t)
    if isinstance(node, Bin):
        a, b, op = function_of(node.a), function_of(node.b), _BINOPS[node.op]
        return lambda t: op(a(t), b(t))
    f = _FUNCS[node.name][0]
    args = tuple(function_of(x) for x in node.args)
    if len(args) == 1:
        a = args[0]
        return lambda t: f(a(t))
    return lambda t: f(*[g(t) for g in args])


def has_t(node: Node) -> bool:
    """True when the tree ``node`` depends on ``t``."""
    if isinstance(node, Var):
        return True
    if isinstance(node, Num):
        return False
    if isinstance(node, Neg):
        return has_t(node.a)
    if isinstance(node, Bin):
        return has_t(node.a) or has_t(node.b)
    return any(has_t(a) for a in node.args)


def _depth(node: Node) -> int:
    """Tree depth, computed without recursion."""
    best = 0
    stack = [(node, 1)]
    while stack:
        n, d = stack.pop()
        best = max(best, d)
        if isinstance(n, Neg):
            stack.append((n.a, d + 1))
        elif isinstance(n, Bin):
            stack.extend(((n.a, d + 1), (n.b, d + 1)))
        elif isinstance(n, Call):
            stack.extend((a, d + 1) for a in n.args)
    return best


# --------------------------------------------------------------------------
# Tokenizer and parser
# --------------------------------------------------------------------------

_TOKEN = re.compile(
    r"(?P<ws>\s+)"
    r"|(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)"
    r"|(?P<name>[A-Za-z_][A-Za-z_0-9]*)"
    r"|(?P<op>\*\*|[-+*/^(),])"
)


@dataclass(frozen=True, slots=True)
class _Tok:
    kind: str  # num, name, op, end, bad (an invalid character)
    text: str
    pos: int  # 0-based index into the text


def _describe(tok: _Tok) -> str:
    if tok.kind == "end":
        return "end of expression"
    if tok.kind == "num":
        return f"number '{tok.text}'"
    if tok.kind == "name":
        return f"name '{tok.text}'"
    if tok.kind == "bad":
        return f"character {tok.text!r}"
    return f"'{tok.text}'"


class _Parser:
    def __init__(self, text: str):
        self.text = text
        self.toks = self._tokenize(text)
        self.i = 0
        self.nesting = 0

    # -- helpers ---------------------------------------------------------
    def error(self, msg: str, pos: int | None = None, hint: str = "") -> ExpressionError:
        where = "" if pos is None else f" at column {pos + 1}"
        return ExpressionError(f"expression {self.text!r}: {msg}{where}{hint}")

    def _tokenize(self, text: str) -> list[_Tok]:
        toks: list[_Tok] = []
        pos = 0
        while pos < len(text):
            m = _TOKEN.match(text, pos)
            if m is None:  # reported when the parser reaches it
                toks.append(_Tok("bad", text[pos], pos))
                break
            kind = m.lastgroup
            if kind != "ws":
                toks.append(_Tok(kind, m.group(), pos))
            pos = m.end()
        toks.append(_Tok("end", "", len(text)))
        return toks

    @property
    def tok(self) -> _Tok:
        return self.toks[self.i]

    def take(self) -> _Tok:
        tok = self.toks[self.i]
        if tok.kind == "bad":
            raise self.error(f"unexpected character {tok.text!r}", tok.pos)
        self.i += 1
        return tok

    def at_op(self, *ops: str) -> bool:
        return self.tok.kind == "op" and self.tok.text in ops

    # -- grammar ---------------------------------------------------------
    def parse(self) -> Node:
        if self.tok.kind == "end":
            raise self.error("empty expression")
        if self.tok.kind == "bad":
            self.take()
        node = self.expr()
        tok = self.tok
        if tok.kind != "end":
            if tok.kind == "bad":
                self.take()
            if tok.kind == "op" and tok.text == ")":
                raise self.error("unbalanced ')'", tok.pos)
            hint = " (missing operator?)" if tok.kind != "op" or tok.text == "(" else ""
            raise self.error(f"unexpected {_describe(tok)}", tok.pos, hint)
        if _depth(node) > _MAX_DEPTH:
            raise self.error(f"expression is too long or too deeply nested (depth > {_MAX_DEPTH})")
        return node

    def expr(self) -> Node:
        node = self.term()
        while self.at_op("+", "-"):
            op = self.take().text
            node = Bin(op, node, self.term())
        return node

    def term(self) -> Node:
        node = self.unary()
        while self.at_op("*", "/"):
            op = self.take().text
            node = Bin(op, node, self.unary())
        return node

    def unary(self) -> Node:
        self.nesting += 1
        if self.nesting > _MAX_NESTING:
            raise self.error(f"expression is nested too deeply (more than {_MAX_NESTING} levels)", self.tok.pos)
        try:
            if self.at_op("-"):
                self.take()
                return Neg(self.unary())
            if self.at_op("+"):
                self.take()
                return self.unary()
            return self.power()
        finally:
            self.nesting -= 1

    def power(self) -> Node:
        node = self.atom()
        if self.at_op("^", "**"):
            self.take()
            node = Bin("^", node, self.unary())
        return node

    def atom(self) -> Node:
        tok = self.take()
        if tok.kind == "num":
            value = float(tok.text)
            if not math.isfinite(value):
                raise self.error(f"number '{tok.text}' is too large", tok.pos)
            return Num(value)
        if tok.kind == "name":
            return self.name(tok)
        if tok.kind == "op" and tok.text == "(":
            node = self.expr()
            if not self.at_op(")"):
                raise self.missing_close(tok)
            self.take()
            return node
        raise self.error(f"expected a number, name or '(' but found {_describe(tok)}", tok.pos)

    def missing_close(self, open_tok: _Tok) -> ExpressionError:
        tok = self.tok
        if tok.kind == "end":
            return self.error(f"missing ')' for the '(' at column {open_tok.pos + 1}")
        return self.error(f"expected ',' or ')' but found {_describe(tok)}", tok.pos)

    def name(self, tok: _Tok) -> Node:
        name = tok.text
        is_call = self.at_op("(")
        if not is_call:
            if name == "t":
                return _T
            if name in CONSTANTS:
                return Num(CONSTANTS[name], name)
            if name in _FUNCS:
                raise self.error(f"function '{name}' must be called with parentheses", tok.pos, f", e.g. {name}(t)")
            raise self.error(f"unknown name '{name}'", tok.pos, "; allowed names: t, pi, e")
        if name not in _FUNCS:
            if name == "t" or name in CONSTANTS:
                raise self.error(
                    f"'{name}' is not a function", tok.pos, " (implicit multiplication is not supported; use '*')"
                )
            raise self.error(f"unknown function '{name}'{did_you_mean(name, FUNCTIONS)}", tok.pos,
                             f"; allowed: {', '.join(FUNCTIONS)}")
        open_tok = self.take()
        args: list[Node] = []
        if not self.at_op(")"):
            args.append(self.expr())
            while self.at_op(","):
                self.take()
                args.append(self.expr())
        if not self.at_op(")"):
            raise self.missing_close(open_tok)
        self.take()
        _, lo, hi = _FUNCS[name]
        if len(args) < lo or (hi is not None and len(args) > hi):
            want = f"exactly {lo} argument" + ("s" if lo != 1 else "") if hi == lo else f"at least {lo} arguments"
            raise self.error(f"function '{name}' takes {want}, got {len(args)}", tok.pos)
        return Call(name, tuple(args))


# --------------------------------------------------------------------------
# Simplifying constructors (used by the derivative)
# --------------------------------------------------------------------------


def _is_num(node: Node, value: float | None = None) -> bool:
    return isinstance(node, Num) and (value is None or node.value == value)


def _fold(fn: Callable, *args: Num) -> Num | None:
    """Fold a constant operation; ``None`` when the result is not finite."""
    with np.errstate(all="ignore"):
        value = float(fn(*(a.value for a in args)))
    return Num(value) if math.isfinite(value) else None


def _neg(a: Node) -> Node:
    if isinstance(a, Num):
        return Num(-a.value)
    if isinstance(a, Neg):
        return a.a
    if isinstance(a, Bin):
        if a.op in "*/" and isinstance(a.a, Num):
            return _mul(Num(-a.a.value), a.b) if a.op == "*" else _div(Num(-a.a.value), a.b)
        if a.op == "-":
            return _sub(a.b, a.a)
    return Neg(a)


def _add(a: Node, b: Node) -> Node:
    if isinstance(a, Num) and isinstance(b, Num):
        folded = _fold(np.add, a, b)
        if folded is not None:
            return folded
    if _is_num(a, 0.0):
        return b
    if _is_num(b, 0.0):
        return a
    if isinstance(b, Neg):
        return _sub(a, b.a)
    if isinstance(b, Num) and b.value < 0:
        return _sub(a, Num(-b.value))
    if isinstance(a, Neg):
        return _sub(b, a.a)
    if a == b:
        return _mul(_TWO, a)
    return Bin("+", a, b)


def _sub(a: Node, b: Node) -> Node:
    if isinstance(a, Num) and isinstance(b, Num):
        folded = _fold(np.subtract, a, b)
        if folded is not None:
            return folded
    if _is_num(b, 0.0):
        return a
    if _is_num(a, 0.0):
        return _neg(b)
    if isinstance(b, Neg):
        return _add(a, b.a)
    if isinstance(b, Num) and b.value < 0:
        return _add(a, Num(-b.value))
    if a == b:
        return _ZERO
    return Bin("-", a, b)


def _mul(a: Node, b: Node) -> Node:
    if isinstance(a, Num) and isinstance(b, Num):
        folded = _fold(np.multiply, a, b)
        if folded is not None:
            return folded
    if _is_num(a, 0.0) or _is_num(b, 0.0):
        return _ZERO
    if _is_num(a, 1.0):
        return b
    if _is_num(b, 1.0):
        return a
    if isinstance(b, Num) and not isinstance(a, Num):
        a, b = b, a  # constants in front
    if isinstance(a, Num):
        if a.value == -1.0:
            return _neg(b)
        if isinstance(b, Neg):
            return _mul(Num(-a.value), b.a)
        if isinstance(b, Bin) and b.op in "*/" and isinstance(b.a, Num):
            folded = _fold(np.multiply, a, b.a)
            if folded is not None:
                return _mul(folded, b.b) if b.op == "*" else _div(folded, b.b)
        return Bin("*", a, b)
    if isinstance(a, Neg) and isinstance(b, Neg):
        return _mul(a.a, b.a)
    if isinstance(a, Neg):
        return _neg(_mul(a.a, b))
    if isinstance(b, Neg):
        return _neg(_mul(a, b.a))
    # pull a leading constant factor out: (c*x)*y -> c*(x*y), x*(c*y) -> c*(x*y)
    if isinstance(a, Bin) and a.op == "*" and isinstance(a.a, Num):
        return _mul(a.a, _mul(a.b, b))
    if isinstance(b, Bin) and b.op == "*" and isinstance(b.a, Num):
        return _mul(b.a, _mul(a, b.b))
    return Bin("*", a, b)


def _div(a: Node, b: Node) -> Node:
    if isinstance(a, Num) and isinstance(b, Num):
        folded = _fold(np.true_divide, a, b)
        if folded is not None:
            return folded
    if _is_num(a, 0.0) and not _is_num(b, 0.0):
        return _ZERO
    if _is_num(b, 1.0):
        return a
    if _is_num(b, -1.0):
        return _neg(a)
    if a == b:
        return _ONE
    if isinstance(a, Neg):
        return _neg(_div(a.a, b))
    if isinstance(b, Neg):
        return _neg(_div(a, b.a))
    if isinstance(b, Num) and isinstance(a, Bin) and a.op == "*" and isinstance(a.a, Num):
        folded = _fold(np.true_divide, a.a, b)
        if folded is not None:
            return _mul(folded, a.b)
    if isinstance(a, Num) and isinstance(b, Bin) and b.op == "*" and isinstance(b.a, Num):
        folded = _fold(np.true_divide, a, b.a)
        if folded is not None:
            return _div(folded, b.b)
    return Bin("/", a, b)


def _pow(a: Node, b: Node) -> Node:
    if isinstance(a, Num) and isinstance(b, Num):
        folded = _fold(np.power, a, b)
        if folded is not None:
            return folded
    if _is_num(b, 0.0):
        return _ONE
    if _is_num(b, 1.0):
        return a
    if _is_num(a, 1.0):
        return _ONE
    return Bin("^", a, b)


def _call(name: str, *args: Node) -> Node:
    if all(isinstance(a, Num) for a in args):
        folded = _fold(_FUNCS[name][0], *args)
        if folded is not None:
            return folded
    return Call(name, tuple(args))


def _simplify(node: Node) -> Node:
    """Rebuild ``node`` through the simplifying constructors (folds constants)."""
    if isinstance(node, (Num, Var)):
        return node
    if isinstance(node, Neg):
        return _neg(_simplify(node.a))
    if isinstance(node, Bin):
        a, b = _simplify(node.a), _simplify(node.b)
        return {"+": _add, "-": _sub, "*": _mul, "/": _div, "^": _pow}[node.op](a, b)
    return _call(node.name, *(_simplify(a) for a in node.args))


# --------------------------------------------------------------------------
# Symbolic derivative
# --------------------------------------------------------------------------


def _minmax_derivative(name: str, args: tuple[Node, ...]) -> Node:
    """d/dt of min/max via step functions (ties pick the first argument)."""
    a = args[0]
    rest = args[1] if len(args) == 2 else Call(name, args[1:])
    # s = 1 where a is the selected argument
    s = _call("step", _sub(rest, a) if name == "min" else _sub(a, rest))
    return _add(_mul(s, _d(a)), _mul(_sub(_ONE, s), _d(rest)))


def _d(node: Node) -> Node:
    """Exact derivative of a (simplified) tree with respect to t."""
    if isinstance(node, Num):
        return _ZERO
    if isinstance(node, Var):
        return _ONE
    if isinstance(node, Neg):
        return _neg(_d(node.a))
    if isinstance(node, Bin):
        a, b, op = node.a, node.b, node.op
        if op == "+":
            return _add(_d(a), _d(b))
        if op == "-":
            return _sub(_d(a), _d(b))
        if op == "*":
            return _add(_mul(_d(a), b), _mul(a, _d(b)))
        if op == "/":
            if not has_t(b):
                return _div(_d(a), b)
            return _div(_sub(_mul(_d(a), b), _mul(a, _d(b))), _pow(b, _TWO))
        # power
        if not has_t(b):  # u^c -> c*u^(c-1)*u'
            return _mul(_mul(b, _pow(a, _sub(b, _ONE))), _d(a))
        if not has_t(a):  # c^v -> c^v*log(c)*v'
            return _mul(_mul(node, _call("log", a)), _d(b))
        # u^v = exp(v log u) -> u^v * (v' log u + v u'/u)
        return _mul(node, _add(_mul(_d(b), _call("log", a)), _div(_mul(b, _d(a)), a)))

    name, args = node.name, node.args
    if name in ("min", "max"):
        return _minmax_derivative(name, args)
    (u,) = args
    du = _d(u)
    if _is_num(du, 0.0) or name in ("step", "sign"):
        return _ZERO
    if name == "sin":
        outer = _call("cos", u)
    elif name == "cos":
        outer = _neg(_call("sin", u))
    elif name == "tan":
        return _div(du, _pow(_call("cos", u), _TWO))
    elif name == "exp":
        outer = node
    elif name == "log":
        return _div(du, u)
    elif name == "sqrt":
        return _div(du, _mul(_TWO, node))
    elif name == "abs":
        outer = _call("sign", u)
    elif name == "tanh":
        outer = _sub(_ONE, _pow(node, _TWO))
    elif name == "sinh":
        outer = _call("cosh", u)
    elif name == "cosh":
        outer = _call("sinh", u)
    elif name == "ramp":
        outer = _call("step", u)
    else:  # pragma: no cover - every function is handled above
        raise AssertionError(name)
    return _mul(outer, du)


# --------------------------------------------------------------------------
# Printing (re-parseable text for derived expressions)
# --------------------------------------------------------------------------

_PREC = {"+": 1, "-": 1, "*": 2, "/": 2}
_PREC_NEG = 3
_PREC_POW = 4
_PREC_ATOM = 5


def _fmt_number(value: float) -> str:
    value = abs(value)
    if value == int(value) and value < 1e15:
        return str(int(value))
    return repr(value)


def _prec(node: Node) -> int:
    if isinstance(node, Num):
        return _PREC_NEG if node.value < 0 else _PREC_ATOM
    if isinstance(node, Neg):
        return _PREC_NEG
    if isinstance(node, Bin):
        return _PREC_POW if node.op == "^" else _PREC[node.op]
    return _PREC_ATOM


def _wrap(node: Node, min_prec: int) -> str:
    text = _to_text(node)
    return f"({text})" if _prec(node) < min_prec else text


def _to_text(node: Node) -> str:
    if isinstance(node, Num):
        if node.name is not None:
            return node.name
        return ("-" if node.value < 0 else "") + _fmt_number(node.value)
    if isinstance(node, Var):
        return "t"
    if isinstance(node, Neg):
        # -(x*y) == (-x)*y exactly, so only sums need parentheses
        return "-" + _wrap(node.a, 2)
    if isinstance(node, Bin):
        if node.op == "^":
            return f"{_wrap(node.a, _PREC_ATOM)}^{_wrap(node.b, _PREC_POW)}"
        p = _PREC[node.op]
        sep = f" {node.op} " if p == 1 else node.op
        return f"{_wrap(node.a, p)}{sep}{_wrap(node.b, p + 1)}"
    return f"{node.name}({', '.join(_to_text(a) for a in node.args)})"


# --------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------


class Expression:
    """A parsed, safe function of time ``t``.

    Parameters
    ----------
    text : str
        Expression text, e.g. ``"0.412*step(5 - t)"``.

    Raises
    ------
    ExpressionError
        If ``text`` is not a valid expression.

    Examples
    --------
    >>> f = Expression("sin(2*pi*t)")
    >>> float(f(0.25))
    1.0
    >>> f.derivative().text
    '6.283185307179586*cos(6.283185307179586*t)'
    """

    __slots__ = ("text", "_node", "_derivative", "_fn")

    text: str

    def __init__(self, text: str):
        if not isinstance(text, str):
            raise ExpressionError(f"expression must be a string, got {type(text).__name__} {text!r}")
        self.text = text
        self._node: Node = _Parser(text).parse()
        self._derivative: Expression | None = None
        self._fn = function_of(self._node)

    @property
    def node(self) -> Node:
        """The expression's tree (:class:`Num`, :class:`Var`, :class:`Neg`, :class:`Bin`, :class:`Call`)."""
        return self._node

    @classmethod
    def from_node(cls, node: Node, text: str | None = None) -> "Expression":
        """An expression of the tree ``node`` (its text written from the tree unless given)."""
        return cls._from_node(node, text)

    @classmethod
    def _from_node(cls, node: Node, text: str | None = None) -> "Expression":
        obj = cls.__new__(cls)
        obj.text = _to_text(node) if text is None else text
        obj._node = node
        obj._derivative = None
        obj._fn = function_of(node)
        return obj

    def __call__(self, t: float | np.ndarray) -> float | np.ndarray:
        """Evaluate at ``t`` (scalar -> float, array -> float ndarray of the same shape).

        Invalid operations (``log``/``sqrt`` of negatives, division by zero)
        give ``nan``/``inf`` silently; callers check finiteness.
        """
        scalar = isinstance(t, float)  # (and numpy's float64: no array conversion for the common case)
        ta = t if scalar else np.asarray(t, dtype=float)
        with np.errstate(all="ignore"):
            if scalar or ta.ndim == 0:
                return float(self._fn(np.float64(ta)))
            out = self._fn(ta)
        return np.array(np.broadcast_to(out, ta.shape), dtype=float)

    def derivative(self) -> "Expression":
        """Exact symbolic derivative d/dt, trivially simplified.

        Returns
        -------
        Expression
            The derivative; its ``text`` is re-parseable.
        """
        if self._derivative is None:
            self._derivative = Expression._from_node(_d(_simplify(self._node)))
        return self._derivative

    def is_constant(self) -> bool:
        """Whether the expression does not depend on ``t``."""
        return not has_t(self._node)

    def __repr__(self) -> str:
        return f"Expression({self.text!r})"

    def __str__(self) -> str:
        return self.text


def parse(text: str) -> Expression:
    """Parse ``text`` into an :class:`Expression` (see module docstring for the grammar).

    Raises
    ------
    ExpressionError
        On unknown names or functions, wrong argument counts, unbalanced
        parentheses, trailing input or an empty string.
    """
    return Expression(text)


def as_function(value: float | int | str | Expression) -> Expression:
    """Turn a number or an expression string into an :class:`Expression`.

    Parameters
    ----------
    value : float, int, str or Expression
        A finite number becomes a constant expression; a string is parsed;
        an Expression is returned unchanged.

    Raises
    ------
    ExpressionError
        For bools, non-finite numbers, other types and invalid strings.
    """
    if isinstance(value, Expression):
        return value
    if isinstance(value, (bool, np.bool_)):
        raise ExpressionError(f"expected a number or an expression string of t, got bool {value!r}")
    if isinstance(value, (int, float, np.integer, np.floating)):
        try:
            x = float(value)
        except OverflowError:
            x = math.inf
        if not math.isfinite(x):
            raise ExpressionError(f"expected a finite number, got {value!r}")
        return Expression._from_node(Num(x), repr(value) if isinstance(value, (int, float)) else repr(x))
    if isinstance(value, str):
        return Expression(value)
    raise ExpressionError(f"expected a number or an expression string of t, got {type(value).__name__} {value!r}")


def replace_t(text: str, replacement: str) -> str:
    """The expression ``text`` with each whole token ``t`` replaced by ``replacement`` (names such as ``tan``
    are kept); ``text`` must parse."""
    parse(text)
    out: list[str] = []
    pos = 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        token = m.group()
        out.append(replacement if m.lastgroup == "name" and token == "t" else token)
        pos = m.end()
    return "".join(out)
