"""Passing named tuples by reference in compiled calls (flexarm.compiled): the value read back is the value
stored, a field reference reaches the same field, and the equations evaluated through references are those
evaluated by value, bit for bit."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest
from numba import njit
from numba.core.errors import TypingError

from flexarm import AIM, Arm, Model
from flexarm.compiled import by_ref, deref, field_ref
from flexarm.equations import dynamics as dy
from flexarm.equations import kernel as kn
from flexarm.equations.symbolic import pure

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def seed_arm(modes: int) -> Arm:
    return Arm.from_toml(EXAMPLES / "seed000_rigid_flexible.toml").with_modes(modes)


class Inner(NamedTuple):
    a: np.ndarray
    n: int


class Outer(NamedTuple):
    x: np.ndarray
    inner: Inner
    flag: bool


@njit(_nrt=False)
def _read(ref):
    v = deref(ref)
    return v.x[1] + v.inner.a[2, 0] + v.inner.n + (100.0 if v.flag else 0.0)


@njit(_nrt=False)
def _write_through(ref, value):
    v = deref(ref)
    v.inner.a[0, 1] = value  # the arrays are the caller's: the reference copies their descriptors, not their data


@njit(_nrt=False)
def _via_refs(o):
    r = by_ref(o)
    inner_by_name = deref(field_ref(r, "inner"))
    inner_by_position = deref(field_ref(r, 1))
    _write_through(r, 7.0)
    return _read(r), inner_by_name.a[1, 1], inner_by_position.n


def test_a_value_read_through_its_reference_is_the_value_stored():
    o = Outer(x=np.array([0.5, 1.5]), inner=Inner(a=np.arange(6.0).reshape(3, 2), n=3), flag=True)
    total, a11, n = _via_refs(o)
    assert total == 1.5 + 4.0 + 3 + 100.0
    assert a11 == 3.0 and n == 3
    assert o.inner.a[0, 1] == 7.0  # written through the reference into the caller's array


def test_a_field_reference_refuses_a_name_the_tuple_does_not_have():
    @njit(_nrt=False)
    def bad(o):
        return deref(field_ref(by_ref(o), "missing")).n

    with pytest.raises(TypingError, match="missing"):
        bad(Outer(x=np.zeros(2), inner=Inner(a=np.zeros((3, 2)), n=0), flag=False))


def test_the_equations_through_references_are_those_by_value():
    """The kernel called with its data by reference (``kernel.forces``) gives the M and h of the same code run as
    Python on the named tuples themselves (``symbolic.pure``: a reference is its value), to round-off; ẏ of the
    model (``dynamics``: the form and workspace by reference, the
    kernel's parts by field reference) has the rates as its first half and M⁻¹(τ − h) as its second, on random
    deflected, moving states; AIM(1 of 3) through the same path leaves its fast rows' residual at round-off."""
    model = Model(seed_arm(3))
    aim = AIM(1).reduce(model)
    rng = np.random.default_rng(7)
    kd = model.form.kd
    n = model.n_q
    for _ in range(5):
        q = rng.normal(size=n) * np.r_[1.0, 1.0, 0.01 * np.ones(n - 2)]
        qd = rng.normal(size=n) * 3.0
        w1, w2 = kn.work(kd), kn.work(kd)
        kn.forces(q, qd, kd, w1)
        pure(kn.forces)(q, qd, kd, w2)
        for a, b in ((w1.M, w2.M), (w1.vq, w2.vq), (w1.frame, w2.frame)):
            assert np.allclose(a, b, rtol=1e-13, atol=1e-13 * np.abs(b).max())
        tau = rng.normal(size=model.n_joints)
        out = np.zeros(2 * n)
        assert dy.dynamics(np.r_[q, qd], tau, out, model.form, dy.scratch(model.form)) == 0
        f = np.zeros(n)
        f[: model.n_joints] = tau
        qdd = np.linalg.solve(w2.M, f - w2.vq[kn.VH])
        assert np.array_equal(out[:n], qd)
        assert np.allclose(out[n:], qdd, rtol=1e-12, atol=1e-12 * np.abs(qdd).max())
        ns = aim.n_state // 2
        y = np.r_[q[:ns], qd[:ns]]
        ws, out = dy.scratch(aim.form), np.zeros(aim.n_state)
        assert dy.dynamics(y, tau, out, aim.form, ws) == 0
        slow, fast = aim.form.slow, aim.form.fast
        qk, qdk = ws.y3[0].copy(), ws.y3[1].copy()  # the kernel's coordinates, the slaved ones solved
        assert np.array_equal(qk[slow], y[:ns]) and np.all(qdk[fast] == 0.0)
        w = kn.work(aim.form.kd)
        kn.forces(qk, qdk, aim.form.kd, w)
        residual = w.M[np.ix_(fast, slow)] @ out[ns:] + w.vq[kn.VH][fast]  # the fast rows, r̈ = ṙ = 0, no input
        stiffness = np.abs(aim.form.kd.KD[0][np.ix_(fast, fast)] @ qk[fast]).max()
        assert np.abs(residual).max() <= 1e-9 * stiffness
