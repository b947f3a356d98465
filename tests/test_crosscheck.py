"""Cross-check of ``Model.forces`` against SymPy Lagrange equations (tests/symbolic_lagrange.py).

The equations of motion M q̈ + h = B τ, h = c + D q̇ + K q + g, of flexarm (Kane's form, Gauss
sums over beam nodes) are compared with a second formulation derived from the energies: T from
the positions of every mass of the arm with the beam integrals done per monomial of the mode
functions, V_g = Σ m g p_y, then M = ∂²T/∂q̇², c = (∂²T/∂q̇∂q) q̇ − ∂T/∂q, g = ∂V_g/∂q.
Agreement is required to 1e-10 relative to the largest entry, at random states with angles
O(1), modal coordinates O(1e-2) and rates O(1); the kernel must agree with the node-sum oracle
(tests/oracle.py) to 1e-13.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from flexarm.description import Arm, FlexibleLink, RigidLink
from flexarm.equations.model import Model

from oracle import node_sum_terms
from symbolic_lagrange import SymbolicModel, derive

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SEED000 = EXAMPLES / "seed000_rigid_flexible.toml"
SEED002 = EXAMPLES / "seed002_two_flexible.toml"

RTOL = 1e-10  # symbolic Lagrange vs flexarm
RTOL_ORACLE = 1e-13  # modal-tensor kernel vs node sums
N_STATES = 4


def _rigid_flexible_rigid() -> Arm:
    return Arm(
        links=[
            RigidLink(length=0.25, mass=0.3, com=0.1, inertia=0.01, hub_inertia=0.002,
                      tip_mass=0.4, tip_inertia=3e-4),
            FlexibleLink(length=0.35, mass_per_length=0.6, EI=40.0, modes=1, hub_inertia=0.003,
                         tip_mass=0.2, tip_inertia=2e-4, kelvin_voigt=1e-3, damping_ratio=0.02),
            RigidLink(length=0.2, mass=0.15, com=0.12, inertia=0.004, hub_inertia=0.001,
                      tip_mass=0.1, tip_inertia=1e-4),
        ],
        gravity=9.81,
        geometric_stiffening=True,
        tip_slope_coupling=True,
    )


ARMS = {
    "seed000-2modes-stiffening": lambda: Arm.from_toml(SEED000).with_modes(2).replace(
        gravity=9.81, geometric_stiffening=True),
    "seed000-2modes-no-stiffening": lambda: Arm.from_toml(SEED000).with_modes(2).replace(
        gravity=9.81, geometric_stiffening=False),
    "seed002-1mode-slope-coupling": lambda: Arm.from_toml(SEED002).with_modes(1).replace(
        gravity=9.81, geometric_stiffening=True, tip_slope_coupling=True),
    "seed002-1mode-no-slope-coupling": lambda: Arm.from_toml(SEED002).with_modes(1).replace(
        gravity=9.81, geometric_stiffening=True, tip_slope_coupling=False),
    "rigid-flexible-rigid-1mode": _rigid_flexible_rigid,
}
CASES = list(ARMS)


@dataclass(frozen=True)
class Case:
    arm: Arm
    model: Model
    symbolic: SymbolicModel
    states: tuple[tuple[np.ndarray, np.ndarray], ...]


@lru_cache(maxsize=None)
def case(name: str) -> Case:
    """The arm, its flexarm model, its symbolic Lagrange model and random states (cached)."""
    arm = ARMS[name]()
    model = Model(arm)
    modes = {ld.index: ld.modes for ld in model.links if ld.modes is not None}
    symbolic = derive(arm, modes)
    assert symbolic.n_q == model.n_q
    rng = np.random.default_rng(1000 + CASES.index(name))
    nj, nq = arm.n_links, model.n_q
    states = tuple(
        (np.concatenate([rng.uniform(-2.0, 2.0, nj), rng.normal(0.0, 1e-2, nq - nj)]),
         rng.normal(0.0, 1.0, nq))
        for _ in range(N_STATES)
    )
    return Case(arm, model, symbolic, states)


def rel(a, b) -> float:
    """Largest difference relative to the largest entry of the reference ``b``."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = np.max(np.abs(b))
    assert scale > 0.0
    return float(np.max(np.abs(a - b)) / scale)


# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", CASES)
def test_lagrange_matches_model(name: str) -> None:
    """M, c, g and h of flexarm equal the Lagrange equations derived from T and V_g."""
    cs = case(name)
    worst = {"M": 0.0, "c": 0.0, "g": 0.0, "h": 0.0, "V_g": 0.0}
    for q, qd in cs.states:
        M_s, c_s, g_s, V_s = cs.symbolic.terms(q, qd)
        _, h_s = cs.symbolic.forces(q, qd)
        M_m, h_m = cs.model.forces(q, qd)
        diffs = {
            "M": max(rel(M_m, M_s), rel(cs.model.mass_matrix(q), M_s)),
            "c": rel(cs.model.velocity_terms(q, qd), c_s),
            "g": rel(cs.model.gravity_terms(q), g_s),
            "h": rel(h_m, h_s),
            "V_g": rel(cs.model.energy(q, qd)["gravity"], V_s),
        }
        for key, d in diffs.items():
            worst[key] = max(worst[key], d)
    bad = {k: v for k, v in worst.items() if not v <= RTOL}
    assert not bad, f"{name}: relative differences above {RTOL:g}: {bad} (all: {worst})"


@pytest.mark.parametrize("name", CASES)
def test_stiffness_and_damping_match_own_integrals(name: str) -> None:
    """K = ∫EI φ''φ'' and D = kelvin_voigt·K + diag(2ζω) (constant matrices of h)."""
    cs = case(name)
    assert rel(cs.model.K, cs.symbolic.K) <= RTOL
    if np.any(cs.symbolic.D):
        assert rel(cs.model.D, cs.symbolic.D) <= RTOL
    else:
        assert not np.any(cs.model.D)


@pytest.mark.parametrize("name", CASES)
def test_mass_matrix_symmetric_positive_definite(name: str) -> None:
    cs = case(name)
    for q, qd in cs.states:
        for M in (cs.model.forces(q, qd)[0], cs.symbolic.terms(q, qd)[0]):
            assert np.all(np.isfinite(M))
            assert np.max(np.abs(M - M.T)) <= 1e-14 * np.max(np.abs(M))
            assert np.min(np.linalg.eigvalsh(M)) > 0.0
            np.linalg.cholesky(M)


@pytest.mark.parametrize("name", CASES)
def test_kernel_matches_node_sum_oracle(name: str) -> None:
    cs = case(name)
    for q, qd in cs.states:
        ref = node_sum_terms(cs.model, q, qd)
        M_c, h_c = cs.model.forces(q, qd)
        assert rel(M_c, ref.M) <= RTOL_ORACLE
        assert rel(h_c, ref.c + cs.model.D @ qd + cs.model.K @ q + ref.g) <= RTOL_ORACLE


@pytest.mark.parametrize(
    "on, off",
    [("seed000-2modes-stiffening", "seed000-2modes-no-stiffening"),
     ("seed002-1mode-slope-coupling", "seed002-1mode-no-slope-coupling")],
)
def test_options_change_the_equations_well_beyond_the_tolerance(on: str, off: str) -> None:
    """The flags are visible at these states, so the 1e-10 agreement tests each of them."""
    a, b = case(on), case(off)
    for q, qd in a.states:
        M_a, c_a, _, _ = a.symbolic.terms(q, qd)
        M_b, c_b, _, _ = b.symbolic.terms(q, qd)
        assert max(rel(M_b, M_a), rel(c_b, c_a)) > 1e4 * RTOL
        assert max(rel(b.model.mass_matrix(q), M_a), rel(b.model.velocity_terms(q, qd), c_a)) > 1e4 * RTOL
