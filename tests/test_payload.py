"""Tests of the payload study (flexarm.studies.payload)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexarm.description import Arm
from flexarm.modes.beam import frequency_equation
from flexarm.studies.payload import is_configuration_dependent, parse_payloads, payload_study

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SEED000 = EXAMPLES / "seed000_rigid_flexible.toml"
SEED002 = EXAMPLES / "seed002_two_flexible.toml"
PAYLOADS = np.array([0.0, 0.1, 0.25, 0.5])


@pytest.fixture(scope="module")
def study002():
    return payload_study(Arm.from_toml(SEED002), PAYLOADS, n_angles=37)


@pytest.fixture(scope="module")
def study000():
    return payload_study(Arm.from_toml(SEED000), PAYLOADS)


def test_shapes_and_links(study002, study000):
    assert study002.links == (1, 2)
    assert study000.links == (2,)
    for study in (study002, study000):
        for j in study.links:
            n = study.n_modes(j)
            assert study.f_min[j].shape == study.f_max[j].shape == (PAYLOADS.size, n)
            assert np.all(study.f_min[j] <= study.f_max[j])
    assert study002.dependent == {1: True, 2: False}
    assert study000.dependent == {2: False}


def test_frequencies_decrease_with_payload(study002, study000):
    for study in (study002, study000):
        for j in study.links:
            for f in (study.f_min[j], study.f_max[j]):
                assert np.all(np.diff(f, axis=0) < 0), (j, f)


def test_clamped_mass_min_equals_max(study002, study000):
    np.testing.assert_array_equal(study002.f_min[2], study002.f_max[2])
    np.testing.assert_array_equal(study000.f_min[2], study000.f_max[2])
    assert study000.f_min[2][0, 0] == study000.f_max[2][0, 0]  # zero payload


def test_clamped_body_link_depends_on_configuration(study002):
    lo, hi = study002.f_min[1], study002.f_max[1]
    assert np.all(lo[1:, 0] < hi[1:, 0] * (1 - 1e-3))  # mode 1 at nonzero payload: a real band


def test_payload_is_tip_mass_of_last_link(study000):
    """Seed 000, link 2 carries the payload: λ solves the classical tip-mass frequency equation."""
    rho, L = 0.4865, 0.30
    EI = 26.055
    for p, m in enumerate(PAYLOADS):
        lam = np.sqrt(2 * np.pi * study000.f_min[2][p] * np.sqrt(rho * L**4 / EI))
        f = frequency_equation(lam, m / (rho * L))
        assert np.all(np.abs(f) / np.cosh(lam) < 1e-9)


def test_markdown_and_rows(study002):
    md = study002.to_markdown()
    lines = [s for s in md.splitlines() if s.startswith("|")]
    assert len(lines) == 2 + PAYLOADS.size
    assert "link 1 mode 1 min – max (Hz)" in lines[0]
    assert "–" in lines[2].split("|")[2]  # dependent link: "min – max"
    assert "37 samples" in md
    rows = study002.to_rows()
    assert len(rows) == PAYLOADS.size * 4
    r = rows[-1]
    assert r["payload_kg"] == 0.5 and r["link"] == 2 and r["mode"] == 2
    assert r["f_min_hz"] == r["f_max_hz"] == study002.f_min[2][-1, 1]


def test_n_modes_and_configuration_flag():
    arm = Arm.from_toml(SEED002)
    s = payload_study(arm, [0.0, 0.2], n_modes=3, n_angles=5)
    assert s.n_modes(1) == s.n_modes(2) == 3
    assert is_configuration_dependent(arm, 0) and not is_configuration_dependent(arm, 1)


def test_parse_payloads():
    np.testing.assert_allclose(parse_payloads("0:1:11"), np.linspace(0, 1, 11))
    np.testing.assert_allclose(parse_payloads("0.1:0.5:3"), [0.1, 0.3, 0.5])
    for bad in ("0:1", "0:1:1", "1:0:3", "-1:1:3", "0:1:x", "0:1:2.5", "a:b:c", "0:inf:3", "0:1:3:4"):
        with pytest.raises(ValueError, match="--payload"):
            parse_payloads(bad)


def test_bad_payloads():
    arm = Arm.from_toml(SEED000)
    with pytest.raises(ValueError, match="payloads"):
        payload_study(arm, [-0.1, 0.2])
    with pytest.raises(ValueError, match="n_angles"):
        payload_study(arm, [0.1], n_angles=1)
