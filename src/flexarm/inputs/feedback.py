"""Linear feedback as data for the compiled loops: a controller that reads the plant's state.

A :class:`LinearFeedback` adds to a torque law the output of a linear time-invariant controller

    x_c' = A x_c + B m + E r(t)          (continuous: x_c is integrated with the plant)
    u    = C x_c + D m + F r(t)          τ = τ_law(t, θ, ω) + u,  clipped to [lo, hi] when limits are given

or, with a sample time T, its sampled form x_c[k+1] = A x_c[k] + B m_k + E r_k, u_k = C x_c[k] + D m_k + F r_k,
held from t_k = t0 + k T to t_{k+1} (zero-order hold). The measurement is linear in the plant's state y,
m = G y − m0, each entry optionally quantized to a step (an encoder's counts: m = step·rint(G y / step) − m0,
sampled controllers only, since a continuous one would see a discontinuous right-hand side); the
reference r(t) = ρ(t) − r0 is a vector of expressions of t (a step, a minimum-jerk move, a shaped move) with
their exact derivatives (for the Rosenbrock method's ∂f/∂t).

An LQR is D = −K on measured states and F = K; an LQG is a Kalman observer with A − BK − L C_m, B = L,
E = B K, C = −K (:mod:`flexarm.control.closed_loop` builds them).
:func:`flexarm.inputs.laws.compile_closed_loop` turns a law and its feedback into the law's data (the
reference programs among its own) and :class:`FeedbackData`, which the run's buffers carry and the loops of
:mod:`flexarm.simulation.integrators` evaluate; sample instants are breakpoints of the run, so the steps
land on them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple, Sequence

import numpy as np
from numpy.typing import NDArray

from .expr import Expression, parse

__all__ = ["LinearFeedback", "FeedbackData", "FeedbackError", "no_feedback", "sample_times"]


class FeedbackError(ValueError):
    """Matrices of the wrong shape, a non-finite entry, a sample time that is not positive (one line)."""


class FeedbackData(NamedTuple):
    """A :class:`LinearFeedback` as arrays (``nx`` controller states, ``nm`` measurements, ``nr`` reference
    channels, ``nj`` joints, ``ny`` plant states). ``ref``/``dref`` address programs of the law's
    ``ops``/``vals`` (see :mod:`flexarm.inputs.laws`)."""

    active: bool
    sample: float  # 0: continuous; > 0: sampled every `sample` seconds from t0
    t0: float
    nz: int  # controller states carried in the integrated state (nx when continuous, else 0)
    A: NDArray  # (nx, nx)
    B: NDArray  # (nx, nm)
    C: NDArray  # (nj, nx)
    D: NDArray  # (nj, nm)
    E: NDArray  # (nx, nr)
    F: NDArray  # (nj, nr)
    G: NDArray  # (nm, ny)
    m0: NDArray  # (nm,)
    qstep: NDArray  # (nm,) quantization steps (0: none)
    DG: NDArray  # (nj, ny) D G: ∂u/∂y
    BG: NDArray  # (nx, ny) B G: ∂x_c'/∂y
    ref: NDArray  # (nr, 2) int64 programs of ρ(t)
    dref: NDArray  # (nr, 2) int64 programs of ρ'(t)
    r0: NDArray  # (nr,)
    saturate: bool
    lo: NDArray  # (nj,) torque limits (N m)
    hi: NDArray
    x0: NDArray  # (nx,) the controller's initial state


def readonly(a, dtype: type = np.float64, shape: tuple[int, ...] | None = None) -> NDArray:
    """A C-contiguous, read-only copy of ``a`` (the compiled laws' and feedbacks' arrays)."""
    out = np.array(a, dtype=dtype, order="C")
    if shape is not None:
        out = out.reshape(shape)
    out.flags.writeable = False
    return out


def no_feedback(nj: int) -> FeedbackData:
    """The empty feedback of an open-loop law."""
    z = lambda *s: readonly(np.zeros(s))  # noqa: E731
    ri = readonly(np.zeros((0, 2)), np.int64)
    return FeedbackData(active=False, sample=0.0, t0=0.0, nz=0, A=z(0, 0), B=z(0, 0), C=z(nj, 0), D=z(nj, 0),
                        E=z(0, 0), F=z(nj, 0), G=z(0, 0), m0=z(0), qstep=z(0), DG=z(nj, 0), BG=z(0, 0), ref=ri,
                        dref=ri, r0=z(0), saturate=False, lo=z(0), hi=z(0), x0=z(0))


@dataclass(frozen=True, eq=False)
class LinearFeedback:
    """A linear controller on measurements of the plant's state (see the module text).

    Parameters
    ----------
    A, B, C, D, E, F : controller matrices (shapes (nx, nx), (nx, nm), (nj, nx), (nj, nm), (nx, nr), (nj, nr)).
    G : (nm, ny) measurement rows on the plant's state y; m0 : (nm,) the measurement at the operating point.
    reference : nr expressions of t (ρ(t)); r0 : (nr,) subtracted from them.
    sample : sample time (s), 0 for a continuous controller; t0 : the first sample instant.
    qstep : (nm,) quantization steps of the measurements (0: none; sampled controllers only).
    limits : (lo, hi) torque limits per joint (N m) on the total torque, or None.
    x0 : the controller's initial state (default zeros).
    """

    A: NDArray
    B: NDArray
    C: NDArray
    D: NDArray
    E: NDArray
    F: NDArray
    G: NDArray
    m0: NDArray
    reference: tuple[Expression, ...] = ()
    r0: NDArray = field(default_factory=lambda: np.zeros(0))
    sample: float = 0.0
    t0: float = 0.0
    qstep: NDArray | None = None
    limits: tuple[NDArray, NDArray] | None = None
    x0: NDArray | None = None

    def __post_init__(self) -> None:
        mats = {k: np.atleast_2d(np.asarray(getattr(self, k), dtype=float)) for k in "ABCDEFG"}
        nx, nm, nj, nr = mats["A"].shape[0], mats["G"].shape[0], mats["C"].shape[0], len(self.reference)
        if nx == 0:
            mats["A"] = np.zeros((0, 0))
        want = {"A": (nx, nx), "B": (nx, nm), "C": (nj, nx), "D": (nj, nm), "E": (nx, nr), "F": (nj, nr)}
        for k, shape in want.items():
            m = mats[k]
            if m.size == 0:
                m = np.zeros(shape)
            if m.shape != shape:
                raise FeedbackError(f"feedback matrix {k} has shape {m.shape}, expected {shape}")
            if not np.all(np.isfinite(m)):
                raise FeedbackError(f"feedback matrix {k} has entries that are not finite")
            mats[k] = m
        for k, v in mats.items():
            object.__setattr__(self, k, v)
        object.__setattr__(self, "reference", tuple(e if isinstance(e, Expression) else parse(str(e))
                                                    for e in self.reference))
        vec = lambda v, n, name: _vector(v, n, name)  # noqa: E731
        object.__setattr__(self, "m0", vec(self.m0, nm, "m0"))
        object.__setattr__(self, "r0", vec(self.r0 if np.size(self.r0) else np.zeros(nr), nr, "r0"))
        object.__setattr__(self, "qstep", vec(np.zeros(nm) if self.qstep is None else self.qstep, nm, "qstep"))
        object.__setattr__(self, "x0", vec(np.zeros(nx) if self.x0 is None else self.x0, nx, "x0"))
        if not (isinstance(self.sample, (int, float)) and np.isfinite(self.sample) and self.sample >= 0):
            raise FeedbackError(f"sample_time = {self.sample!r} is not allowed; expected a number > 0 (s), "
                                "or 0 for a continuous controller")
        if np.any(self.qstep < 0) or (self.sample == 0 and np.any(self.qstep > 0)):
            raise FeedbackError("quantized measurements need a sampled controller (sample_time > 0) and steps >= 0")
        if self.limits is not None:
            lo, hi = (vec(np.broadcast_to(np.asarray(v, dtype=float), (nj,)), nj, "limits") if np.all(np.isfinite(v))
                      else np.broadcast_to(np.asarray(v, dtype=float), (nj,)).copy() for v in self.limits)
            if np.any(~(lo < hi)):
                raise FeedbackError(f"torque limits {lo.tolist()}..{hi.tolist()} are not allowed; expected lo < hi")
            object.__setattr__(self, "limits", (lo, hi))

    @property
    def n_states(self) -> int:
        return int(self.A.shape[0])

    @property
    def n_joints(self) -> int:
        return int(self.C.shape[0])

    @property
    def n_plant_states(self) -> int:
        return int(self.G.shape[1])


def _vector(v, n: int, name: str) -> NDArray:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.size != n or not np.all(np.isfinite(a)):
        raise FeedbackError(f"feedback {name} must be {n} finite numbers, got {a.tolist()}")
    return a


def sample_times(sample: float, t0: float, t1: float) -> NDArray:
    """The sample instants t0 + k T inside [t0, t1] (computed as the compiled loop computes them)."""
    if sample <= 0:
        return np.zeros(0)
    k = np.arange(int(np.floor((t1 - t0) / sample + 1e-9)) + 1, dtype=float)
    t = t0 + k * sample
    return t[t <= t1]
