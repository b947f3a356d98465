"""The scenario-file registry (flexarm.schema) against the validators, and docs/scenario.md against it.

Every check parses dictionaries with ``Scenario.from_dict`` (no simulation): each documented key is
accepted with an example value, an unknown key is refused by name, the documented bounds are the
enforced ones (the boundary itself accepted or refused as documented, the next float beyond it
refused), the documented defaults are the resolved values, and the key sets are the validators'.
``[[sensors]]`` is checked against the parser once the parser accepts it. ``[[sensors]]`` and
``[controller]`` take keys by their ``type``: each probe builds an entry of a type that takes the key.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flexarm import schema
from flexarm import scenario as scn
from flexarm.control import experiment, plan, shaping
from flexarm.description import DescriptionError, FlexibleLink, RigidLink, load_toml
from flexarm.description import BEAM_KINEMATICS, MAX_MODES, MODE_SHAPES, _ARM_KEYS
from flexarm.scenario import Scenario, ScenarioError
from flexarm.inputs import expr
from flexarm.inputs import torques as inputs
from flexarm.inputs.torques import InputError, PrescribedMotion, TabulatedTorque
from flexarm.simulation.simulate import METHODS

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "scenario.md"
#: rigid link 1 (L = 0.33 m), flexible link 2 (L = 0.3 m, 3 modes), a gauge on link 2: the example's root strain
#: sensor written as the deprecated [[gauges]] table, which files may still use.
BASE: dict[str, Any] = load_toml(ROOT / "examples" / "seed000_pulse.toml")
_root = BASE.pop("sensors")[0]
BASE["gauges"] = [{"link": _root["link"], "x": _root["x"], "y_c": _root["y"]}]
try:
    from flexarm.outputs import SensorError
except ImportError:  # [[sensors]] not there yet

    class SensorError(ValueError):
        """Stand-in; never raised."""


ERRORS = (ScenarioError, DescriptionError, InputError, expr.ExpressionError, SensorError)
PD_BASE = {"target": [0.0, 0.0], "kp": 1.0, "kd": 0.1}
PRESCRIBED_BASE = {"theta": ["0", "0"]}
BOGUS = "bogus_key"


def _sensors_accepted() -> bool:
    """Whether the current parser accepts a ``[[sensors]]`` table."""
    try:
        Scenario.from_dict({**copy.deepcopy(BASE), "sensors": []}, base_dir=ROOT / "examples")
    except ScenarioError as exc:
        if "unknown table 'sensors'" in str(exc):
            return False
        raise
    return True


SENSORS = _sensors_accepted()
NO_SENSORS = pytest.mark.skipif(not SENSORS, reason="[[sensors]] is not accepted by the parser yet")


@pytest.fixture
def base_dir(tmp_path: Path) -> Path:
    """A folder holding the CSV files of the registry's examples."""
    for name, text in schema.EXAMPLE_FILES.items():
        (tmp_path / name).write_text(text)
    return tmp_path


def parse(data: dict[str, Any], base_dir: Path) -> Scenario:
    return Scenario.from_dict(data, base_dir=base_dir)


def word(name: str) -> re.Pattern[str]:
    """``name`` as a whole word (``x`` in ``gauges[0].x = ...``, not in ``expected``)."""
    return re.compile(rf"(?<![A-Za-z0-9_]){re.escape(name)}(?![A-Za-z0-9_])")


def typed_entry(sec: schema.Section, key: schema.Key | None, kind: str, **fixed: Any) -> dict[str, Any]:
    """A valid table of ``sec`` (whose keys depend on its ``type``), of a type that takes ``key``.

    The type is ``key``'s example when ``key`` is ``type``, else the first of its ``applies_to``, else
    ``kind``; every key required for that type is set to ``fixed``'s value or to its example.
    """
    if key is not None and key.name == "type":
        kind = key.example
    elif key is not None and key.applies_to:
        kind = key.applies_to[0]
    entry: dict[str, Any] = dict(fixed)
    for k in sec.keys:
        if k.required and k.name not in entry and (not k.applies_to or kind in k.applies_to):
            entry[k.name] = copy.deepcopy(k.example)
    entry["type"] = kind
    return entry


def plan_table(key: schema.Key | None = None) -> dict[str, Any]:
    """A valid ``[plan]`` in which ``key`` may be set: an energy objective for ``move_time`` (and for the
    objective ``energy`` itself), the PD stiffness beside its damping."""
    table: dict[str, Any] = {"target": [0.5, 0.3], "torque_limit": [1.0, 0.5]}
    name = key.name if key is not None else ""
    if name == "move_time" or (name == "objective" and key.example == "energy"):
        table.update(objective="energy", move_time=2.0)
    if name == "compare_kd":
        table["compare_kp"] = [20.0, 8.0]
    return table


def sensor_entry(key: schema.Key) -> dict[str, Any]:
    """A valid sensor of a type that takes ``key``, without ``key`` unless it is required."""
    return typed_entry(schema.section("sensors"), key, "strain", name="s1")


def controller_table(key: schema.Key | None = None) -> dict[str, Any]:
    """A valid ``[controller]`` of a type that takes ``key`` (pd for a key of every type).

    An lqg table gets the examples of ``measurements`` and ``noise``, which agree (one variance per
    measurement).
    """
    return typed_entry(schema.section("controller"), key, "pd")


def target(sec: schema.Section, data: dict[str, Any], key: schema.Key | None = None) -> dict[str, Any]:
    """The table of ``data`` that holds ``sec``'s keys, made valid for setting ``key``."""
    if sec.name == "":
        table = data
    elif sec.name == "arm":
        table = data["arm"]
    elif sec.name == "arm.links":
        table = data["arm"]["links"][0 if sec.variant == 'type = "rigid"' else 1]
    elif sec.name == "input":
        data["input"] = {}
        table = data["input"]
    elif sec.name == "input.pd":
        data["input"] = {"pd": dict(PD_BASE)}
        table = data["input"]["pd"]
    elif sec.name == "input.prescribed":
        data["input"] = {"prescribed": dict(PRESCRIBED_BASE)}
        table = data["input"]["prescribed"]
    elif sec.name in ("initial", "simulation", "reduction"):
        table = data.setdefault(sec.name, {})
        if sec.name == "reduction" and key is not None and key.name != "method":
            # a reduction's keys apply to its method: keep and of to tgm (and aim), variant and tau to aim, tau to
            # its euler variant; the parser refuses them elsewhere
            table.setdefault("method", "aim" if key.name in ("variant", "tau") else "tgm")
            if key.name in ("variant", "tau"):
                table.setdefault("keep", 1)
            else:  # the counts' whole documented range: a link of as many modes
                data["arm"]["links"][-1]["modes"] = 40
            if key.name == "tau":
                table.setdefault("variant", "euler")
    elif sec.name == "gauges":
        table = data["gauges"][0]
    elif sec.name == "sensors":
        data["sensors"] = [sensor_entry(key) if key is not None else {"name": "s1", "type": "tip_position",
                                                                       "link": 1}]
        table = data["sensors"][0]
    elif sec.name == "controller":
        data["controller"] = controller_table(key)
        table = data["controller"]
    elif sec.name == "plan":
        data["plan"] = plan_table(key)
        table = data["plan"]
    else:  # pragma: no cover - a new section needs a locator here
        raise AssertionError(f"no locator for {sec.header}")
    if key is not None and key.name in sec.one_of:
        for other in sec.one_of:
            table.pop(other, None)
    return table


def resolved(sec: schema.Section, sc: Scenario) -> Any:
    """The parsed object whose attributes are ``sec``'s keys, or None."""
    if sec.name == "arm":
        return sc.arm
    if sec.name == "arm.links":
        return sc.arm.links[0 if sec.variant == 'type = "rigid"' else 1]
    if sec.name in ("simulation", "reduction"):
        return getattr(sc, sec.name)
    if sec.name == "gauges":
        return sc.gauges[0]
    if sec.name == "sensors":
        return sc.sensors[len(sc.gauges)]  # the first [[sensors]] entry (the [[gauges]] come first)
    if sec.name == "controller":
        return sc.controller
    if sec.name == "plan":
        return sc.plan
    return None


def same(got: Any, value: Any) -> bool:
    """Whether a parsed value is the TOML ``value``: a number given for every joint (or mode) is a
    sequence of it, and a parsed sequence (tuple, numpy array) equals the list it was given as."""
    if isinstance(got, np.ndarray):
        got = tuple(got.tolist())
    if isinstance(got, tuple):
        if isinstance(value, list):
            return list(got) == value
        return got == (value,) * len(got)
    return got == value


def sec_id(sec: schema.Section) -> str:
    kind = sec.variant.split('"')[1] if sec.variant else ""
    return (sec.name or "top") + (f"[{kind}]" if kind else "")


def keys(pred=lambda s, k: True) -> list:
    out = []
    for s in schema.SECTIONS:
        for k in s.keys:
            if pred(s, k):
                marks = [NO_SENSORS] if s.name == "sensors" else []
                out.append(pytest.param(s, k, id=f"{sec_id(s)}.{k.name}", marks=marks))
    return out


def sections(pred=lambda s: True) -> list:
    return [pytest.param(s, id=sec_id(s), marks=[NO_SENSORS] if s.name == "sensors" else [])
            for s in schema.SECTIONS if pred(s)]


def is_table(k: schema.Key) -> bool:
    return k.type in ("table", "array of tables")


def outside_values(sec: schema.Section, k: schema.Key) -> list[tuple[str, Any]]:
    """(label, value) just outside each documented bound of ``k``."""
    r = k.range
    out = []
    if r.lo is not None:
        v = r.lo if r.lo_open else (int(r.lo) - 1 if k.integer else math.nextafter(float(r.lo), -math.inf))
        out.append(("below", v))
    hi = link_length(sec) if r.hi_ref == "L" else r.hi
    if hi is not None:
        v = hi if r.hi_open else (int(hi) + 1 if k.integer else math.nextafter(float(hi), math.inf))
        out.append(("above", v))
    return out


def boundary_values(sec: schema.Section, k: schema.Key) -> list[Any]:
    """The documented closed bounds of ``k`` (accepted)."""
    r = k.range
    out = []
    if r.lo is not None and not r.lo_open:
        out.append(int(r.lo) if k.integer else float(r.lo))
    hi = link_length(sec) if r.hi_ref == "L" else r.hi
    if hi is not None and not r.hi_open:
        out.append(int(hi) if k.integer else float(hi))
    return out


def contains(r: schema.Range | None, v: float) -> bool:
    if r is None:
        return True
    if r.lo is not None and (v <= r.lo if r.lo_open else v < r.lo):
        return False
    if r.hi is not None and (v >= r.hi if r.hi_open else v > r.hi):
        return False
    return not r.hi_ref or v == 0


def link_length(sec: schema.Section) -> float:
    assert sec.name in ("gauges", "sensors")  # both sit on link 2 of BASE
    return float(BASE["arm"]["links"][1]["length"])


# --------------------------------------------------------------------------
# The page
# --------------------------------------------------------------------------


def test_page_is_generated_from_the_registry():
    assert DOC.read_text(encoding="utf-8") == schema.render_markdown(), (
        "docs/scenario.md is out of date with src/flexarm/schema.py; regenerate it with "
        "`.venv/bin/python -m flexarm.schema --write`"
    )


def test_page_has_a_table_row_for_every_key():
    page = schema.render_markdown()
    for s in schema.SECTIONS:
        chunk = page.split(f'<a id="{schema._anchor(s)}"></a>', 1)[1].split("<a id=", 1)[0]
        assert f"## {s.title}" in chunk
        for k in s.keys:
            assert f"| `{k.name}` | {k.type} |" in chunk, (s.header, k.name)


def test_main_writes_the_page(tmp_path):
    out = tmp_path / "scenario.md"
    assert schema.main(["--write", str(out)]) == 0
    assert out.read_text(encoding="utf-8") == schema.render_markdown()


def test_sensors_pending_flag_matches_the_parser():
    assert schema.section("sensors").pending == (not SENSORS), (
        "the parser now accepts [[sensors]]: set pending=False on the sensors Section in "
        "src/flexarm/schema.py and regenerate docs/scenario.md" if SENSORS else
        "the parser refuses [[sensors]]: the registry must mark it pending"
    )


# --------------------------------------------------------------------------
# Key sets: the registry's are the validators'
# --------------------------------------------------------------------------


def test_top_level_keys_are_the_parsers():
    pending = {s.name for s in schema.SECTIONS if s.pending}
    assert set(schema.section("").names) - pending == set(scn._TOP)
    assert pending <= set(schema.section("").names)


@pytest.mark.parametrize(
    ("name", "variant", "code_keys"),
    [
        ("arm", "", _ARM_KEYS),
        ("arm.links", "rigid", ("type",) + tuple(f.name for f in dataclasses.fields(RigidLink))),
        ("arm.links", "flexible", ("type",) + tuple(f.name for f in dataclasses.fields(FlexibleLink))),
        ("input", "", inputs._KINDS),
        ("input.pd", "", inputs._PD_KEYS),
        ("input.prescribed", "", inputs._PRESCRIBED_KEYS),
        ("initial", "", scn._INITIAL_KEYS),
        ("simulation", "", scn._SIM_KEYS),
        ("reduction", "", scn._REDUCTION_KEYS),
        ("reduction", "", tuple(f.name for f in dataclasses.fields(scn.ReductionSettings))),
        ("simulation", "", tuple(f.name for f in dataclasses.fields(scn.SimulationSettings))),
        ("gauges", "", tuple(f.name for f in dataclasses.fields(scn.Gauge))),
        ("controller", "", experiment.CONTROLLER_KEYS),
        ("controller", "", tuple(f.name for f in dataclasses.fields(experiment.ControllerSettings))),
        ("plan", "", tuple(f.name for f in dataclasses.fields(plan.PlanSettings))),
    ],
    ids=lambda v: v if isinstance(v, str) else None,
)
def test_key_tuples_of_the_code(name, variant, code_keys):
    assert sorted(schema.section(name, variant).names) == sorted(code_keys)


def test_choices_and_bounds_of_the_code():
    from flexarm.reduction.reductors import VARIANTS

    flex = schema.section("arm.links", "flexible")
    assert flex.key("mode_shapes").choices == MODE_SHAPES
    assert schema.section("arm").key("beam_kinematics").choices == BEAM_KINEMATICS
    assert flex.key("modes").range == schema.Range(lo=1, hi=MAX_MODES)
    assert schema.section("simulation").key("method").choices == METHODS
    assert schema.section("reduction").key("variant").choices == VARIANTS
    assert schema.section("input").one_of == inputs._KINDS
    assert schema.section("input.prescribed").one_of == inputs._PRESCRIBED_KEYS


def test_expression_language_of_the_code():
    assert sorted(call.split("(")[0] for call, _ in schema.FUNCTION_DOCS) == sorted(expr.FUNCTIONS)
    assert set(schema.CONSTANTS) == set(expr.CONSTANTS)


def test_sensor_keys_of_the_sensor_module():
    try:
        from flexarm.outputs import sensors as mod
    except Exception as exc:  # the module is being written
        pytest.skip(f"flexarm.outputs.sensors is not importable: {exc}")
    sec = schema.section("sensors")
    assert sorted(sec.names) == sorted(mod.SENSOR_KEYS)
    assert sec.key("type").choices == tuple(mod.SENSOR_TYPES)
    assert tuple(t.name for t in schema.SENSOR_TYPES) == tuple(mod.SENSOR_TYPES)
    for kind, (required, optional, _unit, _meaning) in mod.SENSOR_TYPES.items():
        takes = [k for k in sec.keys if k.applies_to and kind in k.applies_to]
        assert sorted(k.name for k in takes if k.required) == sorted(required), kind
        assert sorted(k.name for k in takes if not k.required) == sorted(optional), kind


def test_controller_keys_of_the_experiment_module():
    sec = schema.section("controller")
    assert sorted(sec.names) == sorted(experiment.CONTROLLER_KEYS)
    assert sec.key("type").choices == experiment.CONTROLLER_TYPES
    assert sec.key("shaper").choices == shaping.KINDS
    assert {k.name: k.applies_to for k in sec.keys if k.applies_to} == experiment._ONLY
    for name in ("kp", "kd", "weights", "r", "measurements", "noise", "process_noise", "compare_pd"):
        assert sec.key(name).applies_to == experiment._ONLY[name], name
    assert all(set(k.applies_to) <= set(experiment.CONTROLLER_TYPES) for k in sec.keys)


@pytest.mark.parametrize("sec", sections())
def test_unknown_key_is_refused_and_the_allowed_list_is_the_registrys(sec, base_dir):
    data = copy.deepcopy(BASE)
    target(sec, data)[BOGUS] = 1
    with pytest.raises(ERRORS) as info:
        parse(data, base_dir)
    msg = str(info.value)
    assert f"'{BOGUS}'" in msg
    pending = {s.name for s in schema.SECTIONS if s.pending} if sec.name == "" else set()
    if sec.name == "":  # the top level lists its tables and its keys apart
        listed = re.search(r"allowed tables: ([A-Za-z0-9_, ]+); and the keys ([A-Za-z0-9_, ]+)$", msg)
        assert listed, msg
        names = set(listed.group(1).split(", ")) | set(listed.group(2).split(", "))
        assert set(listed.group(2).split(", ")) == {k.name for k in sec.keys if not is_table(k)}
    else:
        listed = re.search(r"allowed(?: fields)?: ([A-Za-z0-9_, ]+)$", msg)
        assert listed, msg
        names = set(listed.group(1).split(", "))
    assert names == set(sec.names) - pending


# --------------------------------------------------------------------------
# Every key: example accepted, bounds, defaults, required
# --------------------------------------------------------------------------


def test_every_key_is_documented_with_an_example_or_a_section():
    paths = {(s.name, s.array_of_tables) for s in schema.SECTIONS}
    for s in schema.SECTIONS:
        assert s.description
        for k in s.keys:
            assert k.description, (s.header, k.name)
            if is_table(k):
                path = f"{s.name}.{k.name}" if s.name else k.name
                assert (path, k.type == "array of tables") in paths, (s.header, k.name)
                assert k.example is None
            else:
                assert k.example is not None, (s.header, k.name)


@pytest.mark.parametrize(("sec", "key"), keys(lambda s, k: not is_table(k)))
def test_example_value_is_accepted(sec, key, base_dir):
    data = copy.deepcopy(BASE)
    target(sec, data, key)[key.name] = copy.deepcopy(key.example)
    sc = parse(data, base_dir)
    obj = resolved(sec, sc)
    if obj is not None and hasattr(obj, key.name):
        got = getattr(obj, key.name)
        assert same(got, key.example), (got, key.example)


@pytest.mark.parametrize(("sec", "key"), keys(lambda s, k: k.range is not None))
def test_value_just_outside_the_range_is_refused(sec, key, base_dir):
    for label, value in outside_values(sec, key):
        data = copy.deepcopy(BASE)
        target(sec, data, key)[key.name] = value
        with pytest.raises(ERRORS) as info:
            parse(data, base_dir)
        assert word(key.name).search(str(info.value)), (label, value, str(info.value))


@pytest.mark.parametrize(("sec", "key"), keys(lambda s, k: k.range is not None))
def test_closed_bounds_are_accepted(sec, key, base_dir):
    for value in boundary_values(sec, key):
        data = copy.deepcopy(BASE)
        target(sec, data, key)[key.name] = value
        parse(data, base_dir)


@pytest.mark.parametrize(("sec", "key"), keys(lambda s, k: bool(k.choices)))
def test_every_choice_is_accepted_and_others_refused(sec, key, base_dir):
    for value in key.choices:
        data = copy.deepcopy(BASE)
        table = target(sec, data, dataclasses.replace(key, example=value))
        table[key.name] = value
        if sec.name == "reduction" and value == "aim":
            table.setdefault("keep", 1)  # an inertial manifold needs its kept modes
        parse(data, base_dir)
    data = copy.deepcopy(BASE)
    target(sec, data, key)[key.name] = "no-such-choice"
    with pytest.raises(ERRORS) as info:
        parse(data, base_dir)
    assert word(key.name).search(str(info.value)), str(info.value)


NUMERIC = ("float", "integer", "float or array of float", "integer or array of integer")


@pytest.mark.parametrize(("sec", "key"), keys(lambda s, k: k.type in NUMERIC))
def test_booleans_are_not_numbers(sec, key, base_dir):
    data = copy.deepcopy(BASE)
    target(sec, data, key)[key.name] = True
    with pytest.raises(ERRORS) as info:
        parse(data, base_dir)
    assert word(key.name).search(str(info.value)), str(info.value)


@pytest.mark.parametrize(("sec", "key"), keys(lambda s, k: k.type == "float"
                                             and any(contains(k.range, v) for v in (0, 1))
                                             and k.name != "y"))  # (a gauge's 0 < |y| <= L/10: no integer in reach)
def test_float_keys_take_integers(sec, key, base_dir):
    value = next(v for v in (1, 0) if contains(key.range, v))
    data = copy.deepcopy(BASE)
    target(sec, data, key)[key.name] = value
    parse(data, base_dir)


@pytest.mark.parametrize(("sec", "key"), keys(lambda s, k: k.default is not None and not k.required))
def test_documented_default_is_the_resolved_value(sec, key, base_dir):
    data = copy.deepcopy(BASE)
    target(sec, data, key).pop(key.name, None)
    obj = resolved(sec, parse(data, base_dir))
    assert obj is not None, f"no parsed object for {sec.header}"
    got = getattr(obj, key.name)
    assert same(got, key.default), (got, key.default)


@pytest.mark.parametrize(("sec", "key"), keys(lambda s, k: not (s.one_required and k.name in s.one_of)))
def test_required_keys_are_required_and_others_optional(sec, key, base_dir):
    data = copy.deepcopy(BASE)
    table = target(sec, data, key)
    table.pop(key.name, None)
    if key.required:
        with pytest.raises(ERRORS) as info:
            parse(data, base_dir)
        assert word(key.name).search(str(info.value)), str(info.value)
    else:
        parse(data, base_dir)


def test_derived_defaults(base_dir, tmp_path):
    rigid = schema.section("arm.links", "rigid")
    assert (rigid.key("com").default_text, rigid.key("inertia").default_text) == (
        "`length/2`", "`mass*com^2` (a point mass)")
    data = copy.deepcopy(BASE)
    data["arm"]["links"][0] = {"type": "rigid", "length": 0.33, "mass": 2.0}
    link = parse(data, base_dir).arm.links[0]
    assert link.com == 0.165
    assert link.inertia == 2.0 * 0.165**2
    # the name defaults to the file name
    text = (ROOT / "examples" / "seed000_pulse.toml").read_text()
    path = tmp_path / "my_run.toml"
    path.write_text(text.replace('name = "seed000_pulse"\n', "", 1))
    assert Scenario.from_toml(path).name == "my_run"


# --------------------------------------------------------------------------
# Cross-key rules stated on the page
# --------------------------------------------------------------------------


def test_one_of_rules(base_dir):
    for sec in (schema.section("input"), schema.section("input.prescribed")):
        a, b = sec.one_of[:2]
        data = copy.deepcopy(BASE)
        table = target(sec, data)
        table.clear()
        table.update({a: copy.deepcopy(sec.key(a).example), b: copy.deepcopy(sec.key(b).example)})
        with pytest.raises(ERRORS, match=f"{a}.*{b}"):
            parse(data, base_dir)
        table.clear()
        if sec.one_required:
            with pytest.raises(ERRORS):
                parse(data, base_dir)
        else:
            assert isinstance(parse(data, base_dir).torque_law(), inputs.ZeroTorque)


def test_simulation_span_rules(base_dir):
    def sim(**kw):
        data = copy.deepcopy(BASE)
        data["simulation"] = kw
        return parse(data, base_dir)

    with pytest.raises(ScenarioError, match="t_end"):
        sim(t_start=5.0, t_end=5.0)
    sim(t_start=-5.0, t_end=1.0)
    sim(t_end=1.0, dt_output=1.0)  # one step: 2 output times
    with pytest.raises(ScenarioError, match="dt_output"):
        sim(t_end=1.0, dt_output=2.0)
    sim(t_end=5e6, dt_output=0.5)  # 10^7 steps
    with pytest.raises(ScenarioError, match="dt_output"):
        sim(t_end=5e6, dt_output=0.4999999)
    assert sim(max_step=math.inf).simulation.max_step == math.inf  # TOML's inf: no limit
    assert sim(t_start=-5.0, t_end=-1.0).simulation.t_end == -1.0  # a span before t = 0


def test_method_rules(base_dir):
    from flexarm.simulation.simulate import SCIPY_METHODS

    def run_with(method, input=None, reduction=None):
        data = copy.deepcopy(BASE)
        data["simulation"]["method"] = method
        if input is not None:
            data["input"] = input
        if reduction is not None:
            data["reduction"] = reduction
        return parse(data, base_dir)

    prescribed = {"prescribed": dict(PRESCRIBED_BASE)}
    for method in ("auto",) + SCIPY_METHODS:
        run_with(method, prescribed)
    for method in set(METHODS) - {"auto", *SCIPY_METHODS}:
        with pytest.raises(ScenarioError, match="method"):
            run_with(method, prescribed)
    aim = {"method": "aim", "keep": 1}
    with pytest.raises(ScenarioError, match="Rodas4"):
        run_with("Rodas4", reduction=aim)
    run_with("Rodas4", reduction={**aim, "variant": "postprocessed"})
    run_with("Rodas4", reduction={"method": "tgm", "keep": 1})


def test_gauge_output_name():
    assert scn.Gauge(2, 0.0, 1.0).name == "strain_2_0"


@NO_SENSORS
def test_sensor_rules(base_dir):
    def with_sensors(*entries):
        data = copy.deepcopy(BASE)
        data["sensors"] = [dict(e) for e in entries]
        return parse(data, base_dir)

    tip = {"name": "tip", "type": "tip_position", "link": 1}
    enc = {"name": "enc", "type": "encoder", "joint": 2}
    sc = with_sensors(tip, enc, {"name": "A_1", "type": "tip_deflection", "link": 2},
                      {"name": "m", "type": "moment", "link": 2, "x": 0.3})
    assert [s.name for s in sc.sensors] == ["strain_2_0", "tip", "enc", "A_1", "m"]  # the gauge first
    for name in ("1abc", "_a", "a-b", "", "t", "theta_1", "w_tip_2", "M_root_2", "energy_total", "strain_2_0"):
        with pytest.raises(ScenarioError, match="name"):
            with_sensors({**enc, "name": name})
    with_sensors({**tip, "name": "t"})  # its outputs are t_x and t_y
    with pytest.raises(ScenarioError, match="name"):
        with_sensors(enc, {**enc, "joint": 1})
    with pytest.raises(ScenarioError, match="name"):  # tip_position gives tip_x, tip_y
        with_sensors(tip, {**enc, "name": "tip_x"})
    with pytest.raises(ScenarioError, match="link"):  # a strain gauge needs a flexible link
        with_sensors({"name": "s", "type": "strain", "link": 1, "y": 0.001})
    for bad in ({**tip, "link": 3}, {**tip, "link": 0}):
        with pytest.raises(ScenarioError, match="link"):
            with_sensors(bad)
    for bad in ({**enc, "joint": 3}, {**enc, "joint": 0}):
        with pytest.raises(ScenarioError, match="joint"):
            with_sensors(bad)
    with pytest.raises(ScenarioError, match="'x'"):  # x does not apply to an encoder
        with_sensors({**enc, "x": 0.1})
    with pytest.raises(ScenarioError, match="'joint'"):
        with_sensors({**tip, "joint": 1})


@NO_SENSORS
def test_sensor_name_with_a_trailing_newline_is_refused(base_dir):
    data = copy.deepcopy(BASE)
    data["sensors"] = [{"name": "enc\n", "type": "encoder", "joint": 1}]
    with pytest.raises(ScenarioError, match="name"):
        parse(data, base_dir)


@NO_SENSORS
def test_sensor_names_are_unique_across_types(base_dir):
    data = copy.deepcopy(BASE)
    data["sensors"] = [{"name": "tip", "type": "tip_position", "link": 2},
                       {"name": "tip", "type": "encoder", "joint": 1}]
    with pytest.raises(ScenarioError, match="name"):
        parse(data, base_dir)


def test_controller_rules(base_dir):
    sec = schema.section("controller")

    def with_controller(**kw):
        data = copy.deepcopy(BASE)
        data["controller"] = kw
        return parse(data, base_dir).controller

    for k in sec.keys:  # a key that does not apply to the type is refused by name
        for kind in set(experiment.CONTROLLER_TYPES) - set(k.applies_to or experiment.CONTROLLER_TYPES):
            table = controller_table(schema.Key("type", "string", example=kind))
            table[k.name] = copy.deepcopy(k.example)
            with pytest.raises(ScenarioError, match=rf"controller\.{k.name}\b.*{kind}"):
                with_controller(**table)
    lqg = controller_table(schema.Key("type", "string", example="lqg"))
    assert lqg["measurements"] == ["theta_1", "theta_2"] and set(lqg["noise"]) == set(lqg["measurements"])
    cs = with_controller(**lqg)
    assert (cs.measurements, cs.noise) == (("theta_1", "theta_2"), {"theta_1": 1e-7, "theta_2": 1e-7})
    for noise in ({"theta_1": 1e-7}, {**lqg["noise"], "w_tip_2": 1e-7}, {"theta_1": 1e-7, "w_tip_2": 1e-7}):
        with pytest.raises(ScenarioError, match="controller.noise"):  # one variance per measurement
            with_controller(**{**lqg, "noise": noise})
    with pytest.raises(ScenarioError, match="noise.theta_1"):  # a variance is > 0
        with_controller(**{**lqg, "noise": {**lqg["noise"], "theta_1": 0.0}})
    with pytest.raises(ScenarioError, match="measurements"):  # at least one
        with_controller(**{**lqg, "measurements": [], "noise": {}})
    lqr = controller_table(schema.Key("type", "string", example="lqr"))
    with pytest.raises(ScenarioError, match="weights"):  # at least one entry
        with_controller(**{**lqr, "weights": {}})
    with pytest.raises(ScenarioError, match=r"weights\.w_tip_2.*>= 0"):
        with_controller(**{**lqr, "weights": {"w_tip_2": -1.0}})
    assert with_controller(**{**lqr, "weights": {"w_tip_2": 0, "theta_1": 1}}).weights == {"w_tip_2": 0.0,
                                                                                         "theta_1": 1.0}
    with pytest.raises(ScenarioError, match="every weight is 0"):  # at least one weight > 0
        with_controller(**{**lqr, "weights": {"w_tip_2": 0}})
    assert with_controller(**{**lqr, "r": [1.0, 2.0]}).r.tolist() == [1.0, 2.0]  # one per joint
    assert with_controller(**{**lqr, "target": 0.3}).target.tolist() == [0.3, 0.3]  # one for all
    for key, bad in (("target", [0.3]), ("r", [1.0, 1.0, 1.0])):  # not one per joint
        with pytest.raises(ScenarioError, match=f"controller.{key}"):
            with_controller(**{**lqr, key: bad})
    for key in ("move_time", "t_end"):  # a float key is not per joint
        with pytest.raises(ScenarioError, match=f"controller.{key}"):
            with_controller(**{**lqr, key: [1.0]})
    with pytest.raises(ScenarioError, match="process_noise"):
        with_controller(**{**lqg, "process_noise": [1e-2]})
    with pytest.raises(ScenarioError, match="weights.w_tip_2"):
        with_controller(**{**lqr, "weights": {"w_tip_2": [1e6]}})
    assert with_controller(**lqr).shaper is None  # no shaper by default
    assert BASE.get("controller") is None and parse(copy.deepcopy(BASE), base_dir).controller is None


def test_initial_deflection_is_an_expression_of_x(base_dir):
    data = copy.deepcopy(BASE)
    data["initial"] = {"deflection": "0.001*(x/0.3)^2"}  # one flexible link: no table needed
    parse(data, base_dir)
    data["initial"] = {"deflection": {"2": "0.001*t"}}
    with pytest.raises(ScenarioError, match="not t"):
        parse(data, base_dir)
    data["initial"] = {"deflection": {"1": 0.001}}
    with pytest.raises(ScenarioError, match="not flexible"):
        parse(data, base_dir)
    for text, message in (("x^", r"expression 'x\^': expected a number"),  # (as written, not the parser's t)
                          ("0.001*y", r"unknown name 'y' at column 7; allowed names: x, pi, e"),
                          ("sin x", r"e\.g\. sin\(x\)"), ("x x", r"unexpected name 'x' at column 3")):
        data["initial"] = {"deflection": {"2": text}}
        with pytest.raises(ScenarioError, match=message):
            parse(data, base_dir)


def test_gauge_and_link_rules(base_dir):
    data = copy.deepcopy(BASE)
    data["gauges"][0]["link"] = 1  # the rigid link
    with pytest.raises(ScenarioError, match="flexible links are"):
        parse(data, base_dir)
    data = copy.deepcopy(BASE)
    data["arm"]["links"][0].update(mass=2.0, inertia=2.0 * 0.165**2 * 0.99)  # below mass*com^2
    with pytest.raises(DescriptionError, match="parallel-axis"):
        parse(data, base_dir)
    data = copy.deepcopy(BASE)
    data["arm"]["links"][1].update(modes=3.0, damping_ratio=[0.01, 0.02, 0.03])
    parse(data, base_dir)
    data["arm"]["links"][1]["damping_ratio"] = [0.01, 0.02]
    with pytest.raises(DescriptionError, match="damping_ratio"):
        parse(data, base_dir)


# --------------------------------------------------------------------------
# Prose: expressions, tables, the complete example
# --------------------------------------------------------------------------


@pytest.mark.parametrize(("text", "t", "value"), schema.EXPRESSION_EXAMPLES)
def test_expression_examples(text, t, value):
    assert expr.parse(text)(t) == value


def test_no_implicit_multiplication():
    with pytest.raises(expr.ExpressionError):
        expr.parse("2t")
    with pytest.raises(expr.ExpressionError):
        expr.parse("2(t + 1)")


def test_torque_table_interpolation_and_past_the_end(base_dir):
    law = TabulatedTorque.from_csv(base_dir / "torque.csv")
    zero = np.zeros(2)
    for t, values in schema.TORQUE_TABLE_CLAIMS:
        assert law.torque(t, zero, zero).tolist() == list(values), t


def test_motion_table_outside_its_span(base_dir):
    motion = PrescribedMotion.from_csv(base_dir / "motion.csv")
    for t, theta, omega, alpha in schema.MOTION_TABLE_CLAIMS:
        assert motion.theta(t).tolist() == list(theta), t
        assert motion.omega(t).tolist() == list(omega), t
        assert motion.alpha(t).tolist() == list(alpha), t


def test_table_header_in_any_letter_case(tmp_path):
    (tmp_path / "upper.csv").write_text("T, TAU_1, Tau_2\n0, 1, 2\n1, 3, 4\n")
    assert TabulatedTorque.from_csv(tmp_path / "upper.csv").torque(1.0, None, None).tolist() == [3.0, 4.0]


def test_complete_example_is_a_valid_scenario(base_dir):
    data = tomllib.loads(schema.EXAMPLE_TOML)
    top = {s.name.split(".")[0] for s in schema.SECTIONS if s.name}
    assert top <= set(data), top - set(data)
    sensors = schema.section("sensors")
    for entry in data["sensors"]:  # the registry's own rules, while the parser has none
        assert set(entry) <= set(sensors.names)
        for k in sensors.keys:
            takes = not k.applies_to or entry["type"] in k.applies_to
            assert (k.name in entry) <= takes, (entry["name"], k.name)
            assert (k.required and takes) <= (k.name in entry), (entry["name"], k.name)
    controller = schema.section("controller")
    entry = data["controller"]  # the registry's own rules for [controller]
    assert set(entry) <= set(controller.names)
    for k in controller.keys:
        takes = not k.applies_to or entry["type"] in k.applies_to
        assert (k.name in entry) <= takes, k.name
        assert (k.required and takes) <= (k.name in entry), k.name
    if not SENSORS:
        del data["sensors"]
    sc = parse(data, base_dir)
    assert (sc.name, sc.reduction.method, sc.arm.n_links) == ("example", "aim", 2)
    assert (sc.controller.type, sc.controller.measurements) == ("lqg", tuple(entry["measurements"]))
    alternatives = [m for line in schema.EXAMPLE_TOML.splitlines()
                    if (m := re.match(r"# (table|pd|prescribed) = (.*?)\s*(#.*)?$", line))]
    assert [m.group(1) for m in alternatives] == ["table", "pd", "prescribed"]
    for m in alternatives:  # the commented alternatives of [input] are valid too
        alt = copy.deepcopy(data)
        alt["input"] = tomllib.loads(f"{m.group(1)} = {m.group(2)}")
        parse(alt, base_dir)


@pytest.mark.parametrize("reduction, message", [
    ({"method": "full", "keep": 1}, "reduction.keep does not apply to method = 'full'; it is a key of 'tgm' and 'aim'"),
    ({"method": "tgm", "keep": 1, "variant": "euler"}, "reduction.variant does not apply to method = 'tgm'"),
    ({"method": "aim", "keep": 1, "tau": 0.01}, "reduction.tau does not apply to variant = 'steady'"),
    ({"method": "aim", "keep": 3, "of": 3}, "so keep must be less than of on at least one link"),
])
def test_reduction_keys_that_do_not_apply_are_refused(reduction, message, base_dir):
    data = copy.deepcopy(BASE)
    data["reduction"] = reduction
    with pytest.raises(ScenarioError) as info:
        parse(data, base_dir)
    assert message in str(info.value)


def test_output_times_end_at_t_end_also_where_dt_output_does_not_divide_the_span():
    t = scn.SimulationSettings.from_dict({"t_end": 0.5, "dt_output": 0.3}).t_eval()
    np.testing.assert_array_equal(t, [0.0, 0.3, 0.5])
    t = scn.SimulationSettings.from_dict({"t_end": 20.0, "dt_output": 0.01}).t_eval()
    assert t.size == 2001 and t[-1] == 20.0 and np.all(np.diff(t) > 0)


@pytest.mark.parametrize("old, new, line_text, fragment", [
    ("t_end = 20.0", "t_ned = 20.0", "t_ned = 20.0",
     "[simulation]: unknown key 't_ned' (did you mean 't_end'?); allowed: t_start, t_end"),
    ("rtol = 1e-8", "rtol = 5", "rtol = 5", "simulation.rtol = 5.0 is not allowed; expected 0 < rtol < 1"),
    ("[input]", "[inptu]", "[inptu]", "unknown table 'inptu' (did you mean 'input'?); allowed tables: arm, input, "
     "initial, simulation, reduction, gauges, sensors, controller, plan; and the keys name, description"),
    ('torque = ["0.412*step(5 - t)", "0.412*step(5 - t)"]', 'torque = ["0.4*stp(t)", "0"]',
     'torque = ["0.4*stp(t)", "0"]', "unknown function 'stp' (did you mean 'step'?) at column 5"),
    ("x = 0.0", "x = 0.5", "x = 0.5", "sensors[0] (strain_2_0).x = 0.5 is not allowed; expected 0.0 <= x <= 0.3 (m)"),
    ("EI = 26.055", "Ei = 26.055", "Ei = 26.055", "link 2 (flexible): unknown field 'Ei' (did you mean 'EI'?)"),
])
def test_a_refused_scenario_file_names_the_line_and_the_close_name(tmp_path, old, new, line_text, fragment):
    text = (ROOT / "examples" / "seed000_pulse_realtime.toml").read_text()
    assert text.count(old) == 1
    path = tmp_path / "typo.toml"
    path.write_text(text.replace(old, new))
    with pytest.raises((ScenarioError, DescriptionError)) as info:
        Scenario.from_toml(path)
    m = re.match(rf"{re.escape(str(path))}:(\d+): (.*)$", str(info.value))
    assert m, str(info.value)
    assert path.read_text().splitlines()[int(m.group(1)) - 1].split("#")[0].strip() == line_text
    assert fragment in m.group(2)


def test_did_you_mean_only_for_a_close_name():
    assert schema.did_you_mean("Ei", ("EI", "length")) == " (did you mean 'EI'?)"
    assert schema.did_you_mean("t_ned", ("t_start", "t_end")) == " (did you mean 't_end'?)"
    assert schema.did_you_mean("payload", ("EI", "length")) == ""
