"""The kernel's own code on CasADi symbols: the same ẏ, Jacobians, mass matrix and geometry as the compiled kernel."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest

ca = pytest.importorskip("casadi")

from flexarm.equations.model import Model  # noqa: E402
from flexarm.reduction import AIM, TGM  # noqa: E402
from flexarm.scenario import Scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ARM = Scenario.from_toml(ROOT / "examples" / "deluca_bang_bang.toml").arm  # De Luca–Siciliano, 6 + 6 modes


def _models():
    out = {}
    for kin in ("second-order", "exact"):
        full = Model(ARM.replace(beam_kinematics=kin))
        three = Model(ARM.replace(beam_kinematics=kin, links=tuple(dataclasses.replace(lk, modes=3)
                                                                   for lk in ARM.links)))
        out[f"{kin} full"] = full
        out[f"{kin} TGM(2)"] = TGM(2).reduce(full)
        out[f"{kin} AIM(1 of 3)"] = AIM(1).reduce(three)
    return out


MODELS = _models()


def _state(m, rng):
    """A state of the arm's motion: joint angles and rates of order one, deflections of a few mm."""
    y = np.zeros(m.n_state)
    nj, nq = m.n_joints, m.n_q
    y[:nj] = rng.uniform(-1.0, 1.0, nj)
    y[nq : nq + nj] = rng.uniform(-2.0, 2.0, nj)
    y[nj:nq] = rng.normal(size=nq - nj) * 2e-3
    y[nq + nj :] = rng.normal(size=nq - nj) * 2e-2
    return y


@pytest.fixture(scope="module")
def symbolic():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        return {name: m.to_casadi() for name, m in MODELS.items()}


@pytest.mark.parametrize("name", list(MODELS))
def test_the_casadi_equations_are_the_kernels(name, symbolic):
    m, cm = MODELS[name], symbolic[name]
    x, u = ca.SX.sym("x", m.n_state), ca.SX.sym("u", m.n_joints)
    jac = ca.Function("derivatives", [x, u], [ca.jacobian(cm.f(x, u), x), ca.jacobian(cm.f(x, u), u)])
    rng = np.random.default_rng(7)
    for _ in range(4):
        y, tau = _state(m, rng), rng.normal(size=m.n_joints)
        a = m.rhs(0.0, y, tau)
        b = np.asarray(cm.f(y, tau)).ravel()
        assert np.max(np.abs(a - b)) <= 1e-10 * np.max(np.abs(a)), name
        Jy, Jtau = m.state_jacobian(y, tau)
        Jx, Ju = (np.asarray(v) for v in jac(y, tau))
        assert np.max(np.abs(Jx - Jy)) <= 1e-7 * np.max(np.abs(Jy)), name
        assert np.max(np.abs(Ju[m.n_q :] - Jtau)) <= 1e-7 * np.max(np.abs(Jtau)), name


def test_mass_matrix_velocity_terms_and_outputs_are_the_kernels(symbolic):
    m, cm = MODELS["exact full"], symbolic["exact full"]
    rng = np.random.default_rng(3)
    y, tau = _state(m, rng), np.zeros(m.n_joints)
    q, qd = y[: m.n_q], y[m.n_q :]
    M = np.asarray(cm.M(q))
    np.testing.assert_allclose(M, m.mass_matrix(q), rtol=0, atol=1e-13 * np.abs(M).max())
    assert np.all(np.linalg.eigvalsh(M) > 0) and np.allclose(M, M.T, atol=0)
    out = cm.outputs(x=y, u=tau)
    fr = m.frames(q)
    for li in range(m.n_joints):
        assert float(out[f"w_tip_{li + 1}"]) == pytest.approx(fr.tips[li, 1], abs=1e-15)
        assert float(out[f"x_tip_{li + 1}"]) == pytest.approx(fr.origins[li + 1, 0], abs=1e-14)
        assert float(out[f"y_tip_{li + 1}"]) == pytest.approx(fr.origins[li + 1, 1], abs=1e-14)
    eps = float(cm.strain(2, 0.1, 0.005)(y, tau))
    assert eps == pytest.approx(m.strain(q, 2, [0.1], 0.005)[0], rel=1e-12)
    with pytest.raises(ValueError, match="link 3 is not a flexible link"):
        cm.strain(3, 0.1, 0.005)


def test_the_aim_manifold_is_solved_inside_f(symbolic):
    """The AIM model's f solves its fast coordinates: the same r as the compiled manifold."""
    m, cm = MODELS["second-order AIM(1 of 3)"], symbolic["second-order AIM(1 of 3)"]
    y, tau = _state(m, np.random.default_rng(5)), np.array([0.4, -0.3])
    q_full, _ = m.coordinates(y, tau)
    out = cm.outputs(x=y, u=tau)
    fr = m.full.frames(q_full)
    assert float(out["w_tip_2"]) == pytest.approx(fr.tips[1, 1], rel=1e-9)


@pytest.mark.parametrize("name", ["second-order AIM(1 of 3)", "exact AIM(1 of 3)", "second-order TGM(2)"])
def test_the_implicit_form_with_its_manifold_solved_is_the_kernels(name, symbolic):
    """``implicit(x, u, r)`` keeps an AIM model's fast coordinates free: at the root of its F, ẋ is the compiled
    rhs and the tip the compiled manifold's (a TGM model has no F, and ẋ is f)."""
    m, cm = MODELS[name], symbolic[name]
    y, tau = _state(m, np.random.default_rng(11)), np.array([0.4, -0.3])
    r = ca.SX.sym("r", cm.n_fast)
    if cm.n_fast:
        F = ca.Function("F", [r], [cm.implicit(y, tau, r)[1]])
        root = np.asarray(ca.rootfinder("root", "newton", F, {"abstol": 1e-14})(np.zeros(cm.n_fast))).ravel()
        scale = np.max(np.abs(np.asarray(F(np.zeros(cm.n_fast)))))
        assert np.max(np.abs(np.asarray(F(root)))) <= 1e-10 * scale
    else:
        root = np.zeros(0)
    out = cm.implicit(y, tau, root)
    a = m.rhs(0.0, y, tau)
    assert np.max(np.abs(np.asarray(out[0]).ravel() - a)) <= 1e-10 * np.max(np.abs(a))
    w = float(out[2 + cm.output_names.index("w_tip_2")])
    assert w == pytest.approx(m.full.frames(m.coordinates(y, tau)[0]).tips[1, 1], rel=1e-9)


def _small(path: str, modes: int):
    sc = Scenario.from_toml(ROOT / "examples" / path)
    links = tuple(dataclasses.replace(lk, modes=modes) if hasattr(lk, "EI") else lk for lk in sc.arm.links)
    return Model(sc.arm.replace(links=links))


@pytest.mark.parametrize("path, modes", [("seed000_rigid_flexible.toml", 2), ("seed002_two_flexible.toml", 1)])
def test_the_sympy_equations_are_the_kernels(path, modes):
    """M and h in named symbols (the kernel's code on SymPy), evaluated with the constants' values, equal the
    compiled kernel's; M is symmetric and, like h without gravity, does not depend on the first joint's angle."""
    import sympy

    from flexarm.equations import kernel as kn
    from flexarm.equations.symbolic import symbolic_equations

    m = _small(path, modes)
    eq = symbolic_equations(m)
    rng = np.random.default_rng(2)
    for _ in range(3):
        q, qd = rng.normal(size=m.n_q), rng.normal(size=m.n_q)
        q[m.n_joints :] *= 0.01  # deflections of a few mm
        M, h = eq.numeric(q, qd)
        w = kn.work(m.form.kd)
        kn.forces(q, qd, m.form.kd, w)
        np.testing.assert_allclose(M, w.M, rtol=0, atol=1e-12 * np.abs(w.M).max())
        np.testing.assert_allclose(h, w.vq[kn.VH], rtol=0, atol=1e-12 * np.abs(w.vq[kn.VH]).max())
    assert sympy.expand(eq.M - eq.M.T) == sympy.zeros(m.n_q, m.n_q)
    theta1 = eq.q[0]
    assert all(sympy.expand(v.diff(theta1)) == 0 for v in eq.M) and all(v.diff(theta1) == 0 for v in eq.h)
    assert eq.K == eq.K.T and all(eq.K[i, j] == 0 for i in range(m.n_joints) for j in range(m.n_q))
    # in normal form modulo sin² + cos² = 1, for the angles and the inner link's tip slope alike: no sine of any
    # argument squared (the slope's had been left expanded, sin²(a) sin²(b) + sin²(a) cos²(b) + …: 31 MB for seed002)
    assert not any(p.base.func is sympy.sin and p.exp >= 2 for v in (*eq.M, *eq.h) for p in v.atoms(sympy.Pow))


def test_cli_equations(tmp_path):
    from typer.testing import CliRunner

    from flexarm.cli import app

    out = tmp_path / "eq.tex"
    res = CliRunner().invoke(app, ["equations", str(ROOT / "examples" / "seed000_rigid_flexible.toml"), "--latex",
                                   "--out", str(out)])
    assert res.exit_code == 0, res.output
    text = out.read_text()
    assert r"\theta_{2}" in text and "M_{13} = " in text and "e_{2,3}" in text and "% constants" in text
    plain = CliRunner().invoke(app, ["equations", str(ROOT / "examples" / "seed000_pulse_free.toml")])
    assert plain.exit_code == 0 and "M_1_1 = " in plain.stdout and "cos(" in plain.stdout and "\\" not in plain.stdout
    # plain text is SymPy's own: read back, each entry is the equations' (the names as Python identifiers)
    import sympy

    from flexarm.equations.symbolic import _plain_name, symbolic_equations
    from flexarm.scenario import Scenario

    eq = symbolic_equations(Scenario.from_toml(ROOT / "examples" / "seed000_pulse_free.toml").model().full)
    import re

    rows = dict(line.split(" = ", 1) for line in plain.stdout.splitlines()
                if re.match(r"(M_\d+_\d+|h_\d+) = ", line))
    assert len(rows) == 15 + 5  # M's upper triangle over (θ₁, θ₂, e₂₁, e₂₂, e₂₃), and h
    syms = sorted(set(eq.constants) | set(eq.q) | set(eq.qd), key=str)
    rng = np.random.default_rng(0)
    point = dict(zip(syms, rng.uniform(0.1, 1.0, len(syms))))
    by_plain = {_plain_name(x.name): v for x, v in point.items()}
    for key, text in rows.items():
        i, *j = (int(k) - 1 for k in key.split("_")[1:])
        mine = (eq.M[i, j[0]] if key[0] == "M" else eq.h[i]).xreplace(point)
        back = sympy.sympify(text, locals={n: sympy.Symbol(n) for n in by_plain})
        assert float(back.xreplace({sympy.Symbol(n): v for n, v in by_plain.items()})) == pytest.approx(float(mine),
                                                                                                     rel=1e-12)
    for args, message in (([str(ROOT / "examples" / "deluca_bang_bang.toml")], "exact beam"),
                          ([str(ROOT / "examples" / "seed000_pd_move.toml"), "--out", str(tmp_path / "e.pdf")],
                           "the extension must be")):
        bad = CliRunner().invoke(app, ["equations", *args])
        assert bad.exit_code == 2 and message in bad.output
