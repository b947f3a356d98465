"""Beam modes with tip bodies: published roots, limits, orthonormality, loads of inner links."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexarm.description import Arm, FlexibleLink, RigidLink
from flexarm.modes.beam import TipBody, beam_modes, frequency_equation, frequency_roots
from flexarm.modes.loads import frequency_range, link_modes, outboard_body, tip_load

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

# shared/reference: roots of 1 + cos λ cosh λ = 0
CLAMPED_FREE = [1.87510407, 4.69409113, 7.85475744, 10.99554073, 14.13716839]
# shared/reference: a = 1, no tip inertia (Math. Probl. Eng. 2017, 1568019, Table 1): λ²
TIP_MASS_A1 = [1.557298, 16.25009, 50.89584, 105.1983, 179.2320]
CLAMPED_PINNED = [3.92660, 7.06858, 10.21018]


def test_clamped_free_roots_match_published_values():
    lam = frequency_roots(5)
    np.testing.assert_allclose(lam, CLAMPED_FREE, atol=5e-9)


def test_clamped_free_roots_tend_to_odd_half_pi():
    lam = frequency_roots(40)
    n = np.arange(1, 41)
    asym = (2 * n - 1) * np.pi / 2
    assert np.all(np.abs(lam[5:] - asym[5:]) < 1e-6)
    # none skipped, none doubled: consecutive roots about π apart
    np.testing.assert_allclose(np.diff(lam[4:]), np.pi, atol=1e-5)


def test_tip_mass_a1_matches_published_table():
    lam = frequency_roots(5, a=1.0)
    np.testing.assert_allclose(lam**2, TIP_MASS_A1, rtol=2e-6)


@pytest.mark.parametrize("a,b", [(0.0, 0.0), (1.0, 0.0), (0.3, 0.05), (5.0, 0.2), (0.0, 1.0)])
def test_roots_satisfy_the_classical_frequency_equation(a, b):
    lam = frequency_roots(8, a, b)
    # the literal equation grows like cosh λ: compare relative to that scale
    assert np.all(np.abs(frequency_equation(lam, a, b)) / (np.cosh(lam) * (1 + a * lam + b * lam**3 + a * b * lam**4)) < 1e-11)
    # and it changes sign at each root (a root, not a tangency)
    left, right = frequency_equation(lam - 1e-4, a, b), frequency_equation(lam + 1e-4, a, b)
    assert np.all(left * right < 0)


def test_heavy_tip_limits():
    # a → ∞: λ1 → 0 like (3/a)^(1/4) (massless-beam spring-mass), λ2.. → clamped–pinned roots
    for a in (1e3, 1e5):
        lam = frequency_roots(4, a)
        assert lam[0] == pytest.approx((3.0 / (a + 33 / 140)) ** 0.25, rel=2e-3)
        np.testing.assert_allclose(lam[1:], CLAMPED_PINNED, atol=20.0 / a)
    lam = frequency_roots(4, 1e8)
    np.testing.assert_allclose(lam[1:], CLAMPED_PINNED, atol=2e-5)


def test_orthonormality_at_40_modes_with_tip_body():
    m = beam_modes(0.3, 0.4865, 26.055, 40, TipBody(mass=0.5, first_moment=0.01, inertia=2e-3))
    I = m.integrals
    np.testing.assert_allclose(I.gram_total, np.eye(40), atol=1e-9)
    w2 = np.outer(m.omega, m.omega)
    np.testing.assert_allclose(I.stiffness / w2, np.eye(40), atol=1e-9)


def test_bare_beam_orthonormal_and_nodes():
    m = beam_modes(1.0, 2.0, 3.0, 40)
    np.testing.assert_allclose(m.integrals.gram_total, np.eye(40), atol=1e-9)
    assert list(m.nodes()) == list(range(40))
    assert np.all(m.tip_value > 0)
    # clamped at the root, free at the tip: w'' and w''' vanish at L
    assert np.all(np.abs(m.shape([0.0])) < 1e-10)
    assert np.all(np.abs(m.shape([0.0], 1)) < 1e-9 * m.beta)
    tip2 = m.shape([1.0], 2)[:, 0] / m.beta**2
    tip3 = m.shape([1.0], 3)[:, 0] / m.beta**3
    assert np.max(np.abs(tip2)) < 1e-9 and np.max(np.abs(tip3)) < 1e-9


def test_tip_boundary_conditions_with_body():
    tip = TipBody(mass=0.4, first_moment=0.02, inertia=0.003)
    m = beam_modes(0.5, 0.3, 10.0, 6, tip)
    w2 = m.omega**2
    EI = m.EI
    phi, d1 = m.tip_value, m.tip_slope
    d2, d3 = m.shape([0.5], 2)[:, 0], m.shape([0.5], 3)[:, 0]
    np.testing.assert_allclose(EI * d2, w2 * (tip.inertia * d1 + tip.first_moment * phi), rtol=1e-8)
    np.testing.assert_allclose(EI * d3, -w2 * (tip.mass * phi + tip.first_moment * d1), rtol=1e-8)


def test_frequency_units():
    m = beam_modes(0.3, 0.4865, 26.055, 3)
    np.testing.assert_allclose(m.omega, np.array(CLAMPED_FREE[:3]) ** 2 * np.sqrt(26.055 / (0.4865 * 0.3**4)), rtol=1e-8)
    np.testing.assert_allclose(m.frequency_hz, m.omega / (2 * np.pi))


def test_frequencies_fall_with_payload():
    masses = np.linspace(0, 2, 9)
    lams = np.array([frequency_roots(4, a=M / (0.4865 * 0.3)) for M in masses])
    assert np.all(np.diff(lams, axis=0) < 0)


def test_slope_gram_is_cumulative():
    m = beam_modes(1.0, 1.0, 1.0, 8)
    G = m.slope_gram_at(np.array([0.0, 0.37, 1.0]))
    assert np.abs(G[0]).max() == 0.0
    np.testing.assert_allclose(G[-1], m.integrals.slope_gram, atol=1e-11 * np.abs(m.integrals.slope_gram).max())
    from scipy.integrate import quad

    for i, j in [(0, 0), (2, 5), (7, 7)]:
        ref = quad(lambda x: m.shape([x], 1)[i, 0] * m.shape([x], 1)[j, 0], 0, 0.37, epsabs=1e-13, limit=200)[0]
        assert G[1, i, j] == pytest.approx(ref, abs=1e-10 * max(1.0, abs(ref)))


# ---------------------------------------------------------------- tip loads of inner links
def _two_flex(mode_shapes: str) -> Arm:
    return Arm(links=(
        FlexibleLink(length=0.4, mass_per_length=1.0, EI=50.0, modes=3, mode_shapes=mode_shapes,
                     tip_mass=0.25, tip_inertia=1e-4),
        FlexibleLink(length=0.5, mass_per_length=0.5, EI=20.0, modes=3, hub_inertia=2e-3, tip_mass=0.2,
                     tip_inertia=1e-3),
    ))


def test_outboard_body_of_two_link_arm():
    arm = _two_flex("clamped-body")
    th2 = 0.7
    body = outboard_body(arm, 0, [0.0, th2])
    m2 = 0.25  # link 2 beam mass
    assert body.mass == pytest.approx(0.25 + m2 + 0.2)
    d = np.array([np.cos(th2), np.sin(th2)])
    np.testing.assert_allclose(body.first_moment, (m2 * 0.25 + 0.2 * 0.5) * d)
    J = 1e-4 + 2e-3 + m2 * 0.5**2 / 3 + 1e-3 + 0.2 * 0.5**2
    assert body.inertia == pytest.approx(J)


def test_mode_shape_choices():
    th = [0.0, 1.1]
    for kind in ("clamped-mass", "clamped-body", "projected-mass", "clamped-free"):
        tl = tip_load(_two_flex(kind), 0, th)
        if kind == "clamped-free":
            assert tl == TipBody()
        elif kind == "clamped-mass":
            assert tl.first_moment == 0 and tl.mass == pytest.approx(0.7)
        elif kind == "clamped-body":
            assert tl.first_moment == pytest.approx((0.25 * 0.25 + 0.2 * 0.5) * np.cos(1.1))
        else:
            assert tl.mass == pytest.approx(0.25 + 0.45 * np.cos(1.1) ** 2)
    # the outer link sees only its own tip body
    assert tip_load(_two_flex("clamped-body"), 1, th) == TipBody(0.2, 0.0, 1e-3)


def test_configuration_dependent_frequencies():
    arm = _two_flex("clamped-body")
    th2 = np.linspace(0, 2 * np.pi, 37)
    thetas = np.column_stack([np.zeros_like(th2), th2])
    rng = frequency_range(arm, thetas)
    lo, hi = rng[0]
    assert np.all(lo < hi)  # link 1 depends on θ2
    lo2, hi2 = rng[1]
    np.testing.assert_allclose(lo2, hi2)  # link 2 does not
    # the clamped-mass choice is configuration independent
    lo, hi = frequency_range(_two_flex("clamped-mass"), thetas)[0]
    np.testing.assert_allclose(lo, hi)


def test_seed_arm_modal_table():
    arm = Arm.from_toml(EXAMPLES / "seed000_rigid_flexible.toml")
    m = link_modes(arm)[1]
    a = 0.5 / (0.4865 * 0.30)
    lam = frequency_roots(3, a)
    np.testing.assert_allclose(m.lam, lam)
    # first frequency against the Rayleigh estimate with 33/140 of the beam mass at the tip
    k = 3 * 26.055 / 0.3**3
    est = np.sqrt(k / (0.5 + 33 / 140 * 0.4865 * 0.3))
    assert m.omega[0] == pytest.approx(est, rel=2e-3)


def test_rigid_links_are_outboard_mass():
    arm = Arm(links=(
        FlexibleLink(length=0.5, mass_per_length=1.0, EI=10.0, modes=2),
        RigidLink(length=0.3, mass=0.6, com=0.1, inertia=0.02, hub_inertia=1e-3, tip_mass=0.1),
    ))
    body = outboard_body(arm, 0, [0.0, 0.0])
    assert body.mass == pytest.approx(0.7)
    assert body.inertia == pytest.approx(0.02 + 1e-3 + 0.1 * 0.09)


def test_bad_modes_request():
    with pytest.raises(ValueError, match="modes"):
        frequency_roots(41)
    with pytest.raises(ValueError, match="EI"):
        beam_modes(1.0, 1.0, -1.0, 3)
    with pytest.raises(ValueError, match="first_moment"):
        TipBody(mass=1.0, first_moment=2.0, inertia=1.0)


def test_brackets_refined_together_reach_round_off():
    """The roots of cos in brackets around (k + ½)π, all refined at once, to the tolerance; an end that is itself
    within the tolerance of its root closes the bracket at once."""
    from flexarm.modes.beam import _refine

    k = np.arange(40)
    exact = (k + 0.5) * np.pi
    lo, hi = exact - 0.05 - 0.25 * np.cos(k) ** 2, exact + 0.01 + 0.2 * np.sin(k) ** 2
    calls = []

    def f(x):
        calls.append(x.size)
        return np.cos(x)

    roots = _refine(lo, hi, np.cos(lo), np.cos(hi), f)
    assert np.all(np.abs(roots - exact) <= 1e-15 + 1e-15 * exact)
    assert len(calls) <= 6 and calls[0] == 40  # one call per step on every open bracket (measured: 4)
    near = _refine(np.array([exact[0] - 1e-16]), np.array([exact[0] + 0.1]), np.cos([exact[0] - 1e-16]),
                   np.cos([exact[0] + 0.1]), np.cos)
    assert abs(near[0] - exact[0]) <= 2e-15


def test_a_link_whose_modes_cannot_be_found_is_named():
    """A beam of next to no mass under its tip load: the frequency equation's error names the link and its fields."""
    arm = Arm(links=(RigidLink(length=0.33, inertia=0.08, tip_mass=0.7),
                     FlexibleLink(length=0.3, mass_per_length=1e-30, EI=26.0, modes=3, tip_mass=0.5)))
    with pytest.raises(ValueError, match=r"link 2: its modes cannot be computed for mass_per_length = 1e-30 kg/m over "
                                         r"length = 0.3 m with the 0.5 kg outboard of it: frequency equation: found"):
        link_modes(arm)
