"""Tests of flexarm.description: arm data, TOML loading and validation messages."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import pytest

from flexarm.description import (
    Arm,
    DescriptionError,
    FlexibleLink,
    RigidLink,
    load_toml,
)

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SEED000 = EXAMPLES / "seed000_rigid_flexible.toml"
SEED002 = EXAMPLES / "seed002_two_flexible.toml"


def seed000_python() -> Arm:
    return Arm(
        links=[
            RigidLink(length=0.33, inertia=0.0812, tip_mass=0.721),
            FlexibleLink(
                length=0.30,
                mass_per_length=0.4865,
                EI=26.055,
                modes=3,
                hub_inertia=0.138,
                tip_mass=0.5,
            ),
        ],
        gravity=0.0,
    )


def seed002_python() -> Arm:
    # 0.4 m x 25 mm x 6 mm aluminium bars; the values are checked against
    # density*b*h and E*b*h^3/12 in test_seed002_values
    bar = dict(length=0.4, mass_per_length=0.405, EI=31.5, modes=2)
    bar1 = dict(bar, mass_per_length=1.08, EI=233.33333333333334)
    return Arm(
        links=(
            FlexibleLink(**bar1, mode_shapes="clamped-body", hub_inertia=0.005, tip_mass=0.25, tip_inertia=1e-4),
            FlexibleLink(**bar, hub_inertia=0.0005, tip_mass=0.05),
        )
    )


# --------------------------------------------------------------------------
# Examples and construction
# --------------------------------------------------------------------------


def test_seed000_values() -> None:
    arm = Arm.from_toml(SEED000)
    assert arm.n_links == 2
    assert arm.flexible_indices == (1,)
    assert arm.gravity == 0.0 and arm.geometric_stiffening and arm.tip_slope_coupling
    r, f = arm.links
    assert isinstance(r, RigidLink) and r.kind == "rigid"
    assert (r.length, r.inertia, r.tip_mass) == (0.33, 0.0812, 0.721)
    assert (r.mass, r.com, r.hub_inertia, r.tip_inertia) == (0.0, 0.165, 0.0, 0.0)
    assert isinstance(f, FlexibleLink) and f.kind == "flexible"
    assert (f.length, f.mass_per_length, f.EI, f.modes) == (0.30, 0.4865, 26.055, 3)
    assert (f.hub_inertia, f.tip_mass, f.tip_inertia) == (0.138, 0.5, 0.0)
    assert f.mode_shapes == "clamped-mass" and f.kelvin_voigt == 0.0 and f.damping_ratio is None
    assert f.mass == pytest.approx(0.4865 * 0.30)


def test_seed002_values() -> None:
    arm = Arm.from_toml(SEED002)
    assert arm.n_links == 2 and arm.flexible_indices == (0, 1)
    l1, l2 = arm.links
    for link, (b, h) in zip(arm.links, [(0.04, 0.01), (0.025, 0.006)]):
        assert link.length == 0.4 and link.modes == 2
        assert link.mass_per_length == pytest.approx(2700 * b * h, rel=1e-12)
        assert link.EI == pytest.approx(70e9 * b * h**3 / 12, rel=1e-12)
    assert (l1.hub_inertia, l1.tip_mass, l1.tip_inertia) == (0.005, 0.25, 1e-4)
    assert (l2.hub_inertia, l2.tip_mass, l2.tip_inertia) == (0.0005, 0.05, 0.0)
    assert (l1.mode_shapes, l2.mode_shapes) == ("clamped-body", "clamped-mass")
    assert arm.gravity == 0.0


@pytest.mark.parametrize(("path", "build"), [(SEED000, seed000_python), (SEED002, seed002_python)])
def test_python_equals_toml(path: Path, build) -> None:
    loaded, built = Arm.from_toml(path), build()
    assert loaded == built
    assert hash(loaded) == hash(built)


def test_immutable() -> None:
    arm = seed000_python()
    assert isinstance(arm.links, tuple)
    with pytest.raises(dataclasses.FrozenInstanceError):
        arm.gravity = 9.81  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        arm.links[0].length = 1.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        arm.links[1].modes = 5  # type: ignore[misc]


def test_defaults_resolved_and_floats() -> None:
    r = RigidLink(length=2, mass=3)
    assert r.com == 1.0 and r.inertia == 3.0
    assert all(type(getattr(r, k)) is float for k in ("length", "mass", "inertia", "com", "tip_mass"))
    r2 = RigidLink(length=0.4, mass=2.0, com=0.1, inertia=0.02)  # exactly mass*com^2
    assert r2.inertia == 0.02
    f = FlexibleLink(length=1, mass_per_length=2, EI=3, modes=3.0, damping_ratio=0.02)
    assert type(f.modes) is int and f.modes == 3
    assert f.damping_ratio == (0.02, 0.02, 0.02)
    assert type(f.EI) is float and type(f.tip_mass) is float
    g = FlexibleLink(length=1, mass_per_length=2, EI=3, modes=2, damping_ratio=[0.01, 0])
    assert g.damping_ratio == (0.01, 0.0) and all(type(z) is float for z in g.damping_ratio)


def test_to_dict_round_trip() -> None:
    arm = Arm(
        links=[
            RigidLink(length=0.4, mass=1.2, com=0.15, inertia=0.05, hub_inertia=1e-3),
            FlexibleLink(
                length=0.6,
                mass_per_length=0.3,
                EI=2.0,
                modes=2,
                mode_shapes="projected-mass",
                kelvin_voigt=1e-3,
                damping_ratio=[0.01, 0.03],
                tip_mass=0.2,
                tip_inertia=1e-4,
            ),
        ],
        gravity=9.81,
        geometric_stiffening=False,
        tip_slope_coupling=False,
    )
    d = arm.to_dict()
    assert d["links"][0]["type"] == "rigid" and d["links"][1]["damping_ratio"] == [0.01, 0.03]
    assert Arm.from_dict(d) == arm
    for path in (SEED000, SEED002):
        a = Arm.from_toml(path)
        assert Arm.from_dict(a.to_dict()) == a
        assert "damping_ratio" not in a.to_dict()["links"][-1]  # None is left out (no TOML null)


def test_to_dict_through_toml_text(tmp_path: Path) -> None:
    arm = Arm.from_toml(SEED000).replace(gravity=9.81)

    def fmt(v: object) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, list):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        return repr(v)

    d = arm.to_dict()
    out = ["[arm]"] + [f"{k} = {fmt(v)}" for k, v in d.items() if k != "links"]
    for link in d["links"]:
        out += ["", "[[arm.links]]"] + [f"{k} = {fmt(v)}" for k, v in link.items()]
    p = tmp_path / "arm.toml"
    p.write_text("\n".join(out) + "\n")
    assert Arm.from_toml(p) == arm


def test_with_modes() -> None:
    arm = Arm.from_toml(SEED000)
    a5 = arm.with_modes(5)
    assert a5.links[1].modes == 5 and a5.links[0] == arm.links[0]
    assert a5.with_modes(3) == arm
    damped = arm.replace(links=(arm.links[0], dataclasses.replace(arm.links[1], damping_ratio=0.05)))
    assert damped.with_modes(4).links[1].damping_ratio == (0.05,) * 4
    distinct = arm.replace(
        links=(arm.links[0], dataclasses.replace(arm.links[1], damping_ratio=[0.01, 0.02, 0.03]))
    )
    with pytest.raises(DescriptionError, match=r"link 2 \(flexible\): .*'damping_ratio'"):
        distinct.with_modes(2)
    for bad in (0, 41, 2.5, True):
        with pytest.raises(DescriptionError, match="'modes'"):
            arm.with_modes(bad)


def test_replace_validates() -> None:
    arm = seed000_python()
    assert arm.replace(gravity=9.81).gravity == 9.81
    assert arm.replace(gravity=9.81) != arm
    with pytest.raises(DescriptionError, match=r"^arm: field 'gravity' = -1 is not allowed"):
        arm.replace(gravity=-1)
    with pytest.raises(DescriptionError, match="unknown field 'gravty'"):
        arm.replace(gravty=1.0)


def test_other_tables_ignored_and_load_toml(tmp_path: Path) -> None:
    text = SEED000.read_text() + '\n[input]\nkind = "step"\n\n[simulation]\nt_end = 2.0\n'
    p = tmp_path / "scenario.toml"
    p.write_text(text)
    assert Arm.from_toml(p) == Arm.from_toml(SEED000)
    assert load_toml(p)["simulation"]["t_end"] == 2.0


# --------------------------------------------------------------------------
# Bad input: Python construction
# --------------------------------------------------------------------------

R = dict(length=0.33)
F = dict(length=0.3, mass_per_length=0.4865, EI=26.055, modes=3)

PYTHON_CASES = [
    (RigidLink, {"length": 0.0}, "length", "0.0"),
    (RigidLink, {"length": -0.33}, "length", "-0.33"),
    (RigidLink, {"length": float("nan")}, "length", "nan"),
    (RigidLink, {"length": math.inf}, "length", "inf"),
    (RigidLink, {"length": "0.33"}, "length", "'0.33'"),
    (RigidLink, {"length": True}, "length", "True"),
    (RigidLink, {**R, "mass": -1.0}, "mass", "-1.0"),
    (RigidLink, {**R, "inertia": -0.1}, "inertia", "-0.1"),
    (RigidLink, {**R, "mass": 10.0, "inertia": 0.0812}, "inertia", "0.0812"),
    (RigidLink, {**R, "com": math.inf}, "com", "inf"),
    (RigidLink, {**R, "hub_inertia": -1e-3}, "hub_inertia", "-0.001"),
    (RigidLink, {**R, "tip_mass": -0.721}, "tip_mass", "-0.721"),
    (RigidLink, {**R, "tip_inertia": None}, "tip_inertia", "None"),
    (FlexibleLink, {**F, "EI": -3.0}, "EI", "-3.0"),
    (FlexibleLink, {**F, "EI": 0}, "EI", "0"),
    (FlexibleLink, {**F, "mass_per_length": 0.0}, "mass_per_length", "0.0"),
    (FlexibleLink, {**F, "length": -1}, "length", "-1"),
    (FlexibleLink, {**F, "modes": 0}, "modes", "0"),
    (FlexibleLink, {**F, "modes": 41}, "modes", "41"),
    (FlexibleLink, {**F, "modes": 3.5}, "modes", "3.5"),
    (FlexibleLink, {**F, "modes": True}, "modes", "True"),
    (FlexibleLink, {**F, "modes": "3"}, "modes", "'3'"),
    (FlexibleLink, {**F, "mode_shapes": "pinned"}, "mode_shapes", "'pinned'"),
    (FlexibleLink, {**F, "kelvin_voigt": -0.1}, "kelvin_voigt", "-0.1"),
    (FlexibleLink, {**F, "damping_ratio": [0.1, 0.2]}, "damping_ratio", "[0.1, 0.2]"),
    (FlexibleLink, {**F, "damping_ratio": 1.0}, "damping_ratio", "1.0"),
    (FlexibleLink, {**F, "damping_ratio": (0.1, -0.1, 0.1)}, "damping_ratio", "(0.1, -0.1, 0.1)"),
    (FlexibleLink, {**F, "damping_ratio": "0.1"}, "damping_ratio", "'0.1'"),
    (FlexibleLink, {**F, "tip_mass": -0.5}, "tip_mass", "-0.5"),
]


@pytest.mark.parametrize(("cls", "kwargs", "field", "value"), PYTHON_CASES)
def test_python_bad_values(cls, kwargs, field: str, value: str) -> None:
    with pytest.raises(DescriptionError) as info:
        cls(**kwargs)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{cls.kind} link: field '{field}' = {value} is not allowed; ")
    assert isinstance(info.value, ValueError) and info.value.field == field


def test_python_messages_exact() -> None:
    with pytest.raises(DescriptionError) as info:
        FlexibleLink(**{**F, "EI": -3.0})
    assert str(info.value) == (
        "flexible link: field 'EI' = -3.0 is not allowed; expected a finite number > 0 (N m^2)"
    )
    with pytest.raises(DescriptionError) as info:
        RigidLink(length=0.33, mass=10.0, inertia=0.0812)
    assert "parallel-axis theorem: inertia about the joint >= mass*com^2 = 0.27225" in str(info.value)
    with pytest.raises(DescriptionError) as info:
        FlexibleLink(**{**F, "mode_shapes": "pinned"})
    for allowed in ("clamped-mass", "clamped-body", "clamped-free", "projected-mass"):
        assert allowed in str(info.value)


RIGID = RigidLink(length=0.33, inertia=0.08)

ARM_PY_CASES = [
    ({"links": []}, r"^arm: field 'links' = \[\] is not allowed"),
    ({"links": RIGID}, r"^arm: field 'links'"),
    ({"links": [RIGID, {"type": "rigid"}]}, r"^link 2: expected a RigidLink or FlexibleLink"),
    ({"links": [RIGID], "gravity": -9.81}, r"^arm: field 'gravity' = -9.81 is not allowed; expected a finite number >= 0"),
    ({"links": [RIGID], "gravity": math.nan}, r"^arm: field 'gravity' = nan"),
    ({"links": [RIGID], "gravity": "9.81"}, r"^arm: field 'gravity' = '9.81'"),
    ({"links": [RIGID], "geometric_stiffening": 1}, r"^arm: field 'geometric_stiffening' = 1 is not allowed; expected true or false"),
    ({"links": [RIGID], "tip_slope_coupling": "yes"}, r"^arm: field 'tip_slope_coupling' = 'yes'"),
    # a joint that turns nothing (no inertia of its own, nothing beyond it): M singular in every configuration
    ({"links": [RigidLink(length=0.3)]}, r"^link 1 \(rigid\): its joint turns no inertia: .* the mass matrix is "
     r"singular"),
    ({"links": [RIGID, RigidLink(length=0.3, mass=1.0, com=0.0)]}, r"^link 2 \(rigid\): its joint turns no inertia"),
]


@pytest.mark.parametrize(("kwargs", "pattern"), ARM_PY_CASES)
def test_python_bad_arm(kwargs: dict, pattern: str) -> None:
    with pytest.raises(DescriptionError, match=pattern) as info:
        Arm(**kwargs)
    assert "\n" not in str(info.value)


def test_from_dict_messages() -> None:
    d = seed000_python().to_dict()
    d["links"][1]["EI"] = -3.0
    with pytest.raises(DescriptionError) as info:
        Arm.from_dict(d)
    assert str(info.value) == (
        "link 2 (flexible): field 'EI' = -3.0 is not allowed; expected a finite number > 0 (N m^2)"
    )
    with pytest.raises(DescriptionError) as info:
        Arm.from_dict(d, source="arm.json")
    assert str(info.value).startswith("arm.json: link 2 (flexible): field 'EI' = -3.0")
    with pytest.raises(DescriptionError, match=r"^link 1: expected a table"):
        Arm.from_dict({"links": [3]})
    with pytest.raises(DescriptionError, match=r"^arm: missing required field 'links'"):
        Arm.from_dict({"gravity": 0.0})


# --------------------------------------------------------------------------
# Bad input: TOML files (path:line: prefix)
# --------------------------------------------------------------------------

ARM_KEYS = [("gravity", "0.0"), ("geometric_stiffening", "true"), ("tip_slope_coupling", "true")]
RIGID_KEYS = [("type", '"rigid"'), ("length", "0.33"), ("inertia", "0.0812"), ("tip_mass", "0.721")]
FLEX_KEYS = [
    ("type", '"flexible"'),
    ("length", "0.30"),
    ("mass_per_length", "0.4865"),
    ("EI", "26.055"),
    ("modes", "3"),
    ("hub_inertia", "0.138"),
    ("tip_mass", "0.5"),
]


def render(where: str | int, key: str, raw: str | None) -> tuple[str, int]:
    """Seed-000 TOML with ``key`` set to ``raw`` (None: removed) in ``where``.

    ``where`` is ``"arm"`` or a 1-based link index.  Returns the text and the
    line the error must point at (the key's line, or the table header).
    """
    tables = [("[arm]", ARM_KEYS), ("[[arm.links]]", RIGID_KEYS), ("[[arm.links]]", FLEX_KEYS)]
    target = 0 if where == "arm" else int(where)
    lines: list[str] = ["# test file"]
    expected = -1
    for t, (header, keys) in enumerate(tables):
        lines += ["", header]
        if t == target:
            expected = len(lines)
        keys = list(keys)
        if t == target:
            names = [k for k, _ in keys]
            if key in names:
                i = names.index(key)
                if raw is None:
                    del keys[i]
                else:
                    keys[i] = (key, raw)
            elif raw is not None:
                keys.append((key, raw))
        for k, v in keys:
            lines.append(f"{k} = {v}")
            if t == target and k == key:
                expected = len(lines)
    return "\n".join(lines) + "\n", expected


TOML_CASES = [
    # (where, key, raw value or None to remove, shown value, fragment of the message)
    (2, "EI", "-3.0", "-3.0", "expected a finite number > 0 (N m^2)"),
    (2, "EI", "0.0", "0.0", "> 0"),
    (2, "EI", "nan", "nan", "finite"),
    (2, "EI", "inf", "inf", "finite"),
    (2, "EI", "-inf", "-inf", "finite"),
    (2, "EI", '"26.055"', "'26.055'", "finite number"),
    (2, "EI", "true", "True", "finite number"),
    (2, "length", "0", "0", "> 0 (m)"),
    (1, "length", "-0.33", "-0.33", "> 0 (m)"),
    (2, "mass_per_length", "-0.4865", "-0.4865", "> 0 (kg/m)"),
    (1, "mass", "-1.0", "-1.0", ">= 0 (kg)"),
    (1, "inertia", "-0.1", "-0.1", ">= 0"),
    (1, "com", "nan", "nan", "finite"),
    (1, "tip_mass", "-0.721", "-0.721", ">= 0 (kg)"),
    (1, "tip_inertia", "-1e-3", "-0.001", ">= 0 (kg m^2)"),
    (2, "hub_inertia", "-0.138", "-0.138", ">= 0"),
    (2, "tip_mass", "-0.5", "-0.5", ">= 0"),
    (2, "kelvin_voigt", "-1e-4", "-0.0001", ">= 0 (s)"),
    (2, "modes", "0", "0", "integer from 1 to 40"),
    (2, "modes", "41", "41", "integer from 1 to 40"),
    (2, "modes", "3.5", "3.5", "integer from 1 to 40"),
    (2, "modes", '"3"', "'3'", "integer from 1 to 40"),
    (2, "modes", "false", "False", "integer from 1 to 40"),
    (2, "mode_shapes", '"pinned"', "'pinned'", "'clamped-mass', 'clamped-body', 'clamped-free', 'projected-mass'"),
    (2, "damping_ratio", "[0.01, 0.02]", "[0.01, 0.02]", "exactly 3 numbers in [0, 1)"),
    (2, "damping_ratio", "[0.01, 0.02, 1.0]", "[0.01, 0.02, 1.0]", "[0, 1)"),
    (2, "damping_ratio", "-0.1", "-0.1", "[0, 1)"),
    (2, "damping_ratio", "nan", "nan", "[0, 1)"),
    (2, "damping_ratio", '"low"', "'low'", "[0, 1)"),
    (1, "lenght", "0.33", None, "allowed fields: type, length, mass, inertia, com"),
    (2, "mass", "0.15", None, "allowed fields: type, length, mass_per_length, EI, modes"),
    (2, "type", '"beam"', "'beam'", "expected one of 'rigid', 'flexible'"),
    (2, "type", "2", "2", "expected one of 'rigid', 'flexible'"),
    (2, "type", None, None, "missing required field 'type'"),
    (1, "length", None, None, "missing required field 'length'"),
    (2, "length", None, None, "missing required field 'length'"),
    (2, "mass_per_length", None, None, "missing required field 'mass_per_length'"),
    (2, "EI", None, None, "missing required field 'EI'"),
    (2, "modes", None, None, "missing required field 'modes'"),
    ("arm", "gravity", "-9.81", "-9.81", "expected a finite number >= 0 (m/s^2)"),
    ("arm", "gravity", "inf", "inf", "finite"),
    ("arm", "gravity", '"down"', "'down'", "finite number"),
    ("arm", "geometric_stiffening", "1", "1", "expected true or false"),
    ("arm", "tip_slope_coupling", '"yes"', "'yes'", "expected true or false"),
    ("arm", "colour", '"red"', None, "allowed fields: links, gravity, geometric_stiffening, tip_slope_coupling"),
]


@pytest.mark.parametrize(("where", "key", "raw", "shown", "fragment"), TOML_CASES)
def test_toml_bad_values(tmp_path: Path, where, key: str, raw, shown, fragment) -> None:
    text, line = render(where, key, raw)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(DescriptionError) as info:
        Arm.from_toml(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}:{line}: "), (msg, line)
    if where == "arm":
        assert msg.startswith(f"{path}:{line}: arm: ")
    elif key == "type":
        assert msg.startswith(f"{path}:{line}: link {where}: ")
    else:
        kind = "rigid" if where == 1 else "flexible"
        assert msg.startswith(f"{path}:{line}: link {where} ({kind}): ")
    assert f"'{key}'" in msg
    if shown is not None:
        assert f"field '{key}' = {shown} is not allowed" in msg
    assert fragment in msg


def test_toml_parallel_axis(tmp_path: Path) -> None:
    # mass*com^2 = 10*0.165^2 = 0.27225 > inertia 0.0812: the inertia key is the culprit
    text, _ = render(1, "mass", "10.0")
    line = text.splitlines().index("inertia = 0.0812") + 1
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(DescriptionError) as info:
        Arm.from_toml(path)
    assert str(info.value) == (
        f"{path}:{line}: link 1 (rigid): field 'inertia' = 0.0812 is not allowed; "
        "parallel-axis theorem: inertia about the joint >= mass*com^2 = 0.27225 (kg m^2)"
    )


def test_toml_exact_message(tmp_path: Path) -> None:
    text, line = render(2, "EI", "-3.0")
    path = tmp_path / "arm.toml"
    path.write_text(text)
    with pytest.raises(DescriptionError) as info:
        Arm.from_toml(path)
    assert str(info.value) == (
        f"{path}:{line}: link 2 (flexible): field 'EI' = -3.0 is not allowed; "
        "expected a finite number > 0 (N m^2)"
    )


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "arm.toml"
    p.write_text(text)
    return p


def _error(path: Path) -> str:
    with pytest.raises(DescriptionError) as info:
        Arm.from_toml(path)
    msg = str(info.value)
    assert "\n" not in msg
    return msg


def test_toml_links_missing_or_empty(tmp_path: Path) -> None:
    p = _write(tmp_path, "# no links\n[arm]\ngravity = 0.0\n")
    assert _error(p).startswith(f"{p}:2: arm: missing required field 'links'")
    p = _write(tmp_path, "[arm]\ngravity = 0.0\nlinks = []\n")
    assert _error(p).startswith(f"{p}:3: arm: field 'links' = [] is not allowed")


def test_toml_inline_links_point_at_links_key(tmp_path: Path) -> None:
    p = _write(tmp_path, '[arm]\n\nlinks = [{type = "rigid", length = -1.0}]\n')
    assert _error(p).startswith(f"{p}:3: link 1 (rigid): field 'length' = -1.0")


def test_toml_missing_field_does_not_look_into_other_tables(tmp_path: Path) -> None:
    text = '[arm]\n\n[[arm.links]]\ntype = "rigid"\n\n[input]\nlength = 3.0\n'
    p = _write(tmp_path, text)
    assert _error(p).startswith(f"{p}:3: link 1 (rigid): missing required field 'length'")


def test_toml_links_without_arm_header(tmp_path: Path) -> None:
    text = '# only links\n[[arm.links]]\ntype = "rigid"\nlength = 0.3\n\n[[arm.links]]\ntype = "rigid"\nlength = -0.3\n'
    p = _write(tmp_path, text)
    assert _error(p).startswith(f"{p}:8: link 2 (rigid): field 'length' = -0.3")
    p = _write(tmp_path, '[[arm.links]]\ntype = "rigid"\nlength = 0.3\n\n[arm.extra]\nx = 1\n')
    assert "unknown field 'extra'" in _error(p)


def test_toml_syntax_error(tmp_path: Path) -> None:
    p = _write(tmp_path, "[arm]\ngravity = 0.0\nEI = \n")
    msg = _error(p)
    assert msg.startswith(f"{p}:3: invalid TOML: ")
    assert "line 3" in msg
    with pytest.raises(DescriptionError, match="invalid TOML"):
        load_toml(p)


def test_toml_missing_file(tmp_path: Path) -> None:
    p = tmp_path / "nope.toml"
    assert _error(p) == f"{p}: no such file"
    with pytest.raises(DescriptionError, match="no such file"):
        load_toml(p)


def test_toml_no_arm_table(tmp_path: Path) -> None:
    p = _write(tmp_path, '[input]\nkind = "step"\n')
    assert _error(p).startswith(f"{p}: no [arm] table")
    p = _write(tmp_path, "title = 'x'\narm = 3\n")
    assert _error(p).startswith(f"{p}:2: 'arm' must be a table")


@pytest.mark.parametrize("cls,extra", [(RigidLink, {}), (FlexibleLink, {"mass_per_length": 1.0, "EI": 2.0, "modes": 2})])
def test_joint_damping_field(cls, extra) -> None:
    link = cls(length=0.5, joint_damping=0.2, **extra)
    assert link.joint_damping == 0.2 and cls(length=0.5, **extra).joint_damping == 0.0
    with pytest.raises(DescriptionError, match=r"field 'joint_damping' = -0.1 .*>= 0 \(N m s/rad\)"):
        cls(length=0.5, joint_damping=-0.1, **extra)


def test_the_rigid_arm_is_the_flexible_arms_undeformed_body():
    """Arm.rigid(): each beam a uniform bar of its mass (inertia ρL³/3 about its joint); the rigid arm's mass matrix
    is the flexible model's joint block at zero deflection, at any joint angles."""
    import numpy as np

    from flexarm.equations.model import Model
    from flexarm.scenario import Scenario

    arm = Scenario.from_toml(Path(__file__).resolve().parents[1] / "examples" / "seed002_two_flexible.toml").arm
    rigid = arm.rigid()
    assert all(link.kind == "rigid" for link in rigid.links)
    flex, bar = Model(arm), Model(rigid)
    beam = arm.links[1]
    assert rigid.links[1].inertia == pytest.approx(beam.mass_per_length * beam.length**3 / 3, rel=1e-15)
    for theta in ([0.0, 0.0], [0.7, -1.2], [2.0, 2.5]):
        q = np.zeros(flex.n_q)
        q[:2] = theta
        np.testing.assert_allclose(bar.mass_matrix(np.array(theta)), flex.mass_matrix(q)[:2, :2], rtol=1e-12,
                                   atol=1e-15)


def test_a_massless_arm_end_is_refused_when_read_and_a_mass_beyond_it_is_enough(tmp_path) -> None:
    # nothing beyond the first joint but a massless rigid link: refused at the link's inertia line
    assert Arm(links=(RigidLink(length=0.3), RigidLink(length=0.3, mass=0.1))).n_links == 2  # (link 2's mass turns
    # with joint 1 and joint 2 alike: com = L/2 by default)
    path = tmp_path / "arm.toml"
    path.write_text("[arm]\n\n[[arm.links]]\ntype = \"rigid\"\nlength = 0.3\ninertia = 0.0\n")
    with pytest.raises(DescriptionError, match=rf"^{re.escape(str(path))}:6: link 1 \(rigid\): its joint turns no "
                                               "inertia"):
        Arm.from_toml(path)
