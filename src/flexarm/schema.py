"""Registry of every section and key of a scenario file, and the reference page made from it.

The registry is data: :data:`SECTIONS` holds one :class:`Section` per TOML table, each with its
:class:`Key` entries (type, SI unit, default, allowed values, meaning) as the validators in
:mod:`flexarm.scenario`, :mod:`flexarm.description` and :mod:`flexarm.inputs.torques` enforce
them (``[controller]``: :mod:`flexarm.control.experiment`). ``docs/scenario.md`` is generated from it and tests/test_schema.py checks both the page and
the registry against those validators::

    python -m flexarm.schema            # print the page
    python -m flexarm.schema --write    # write docs/scenario.md
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

__all__ = [
    "parameter_unit",
    "close_name",
    "did_you_mean",
    "unknown_key",
    "AIM_VARIANTS",
    "BEAM_KINEMATICS",
    "COMPILED_METHODS",
    "CONSTANTS",
    "CONTROLLER_TYPES",
    "DIVERGENCE_LIMIT",
    "EXAMPLE_FILES",
    "EXAMPLE_TOML",
    "EXPRESSION_EXAMPLES",
    "FUNCTION_DOCS",
    "Key",
    "MAX_MODES",
    "METHODS",
    "MODE_SHAPES",
    "MOTION_TABLE_CLAIMS",
    "REDUCTION_METHODS",
    "Range",
    "SCIPY_METHODS",
    "SECTIONS",
    "SMALL_DEFLECTION_LIMIT",
    "SENSOR_KINDS",
    "SENSOR_TYPES",
    "SensorType",
    "Section",
    "TORQUE_TABLE_CLAIMS",
    "main",
    "render_markdown",
    "section",
]

#: Where ``--write`` puts the page (the repository's docs folder).
DOC_PATH: Path = Path(__file__).resolve().parents[2] / "docs" / "scenario.md"


# --------------------------------------------------------------------------
# Registry types
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class Range:
    """Numeric bounds of a key (of each element, for a list).

    Parameters
    ----------
    lo, hi : float, optional
        Lower and upper bounds; ``None`` means unbounded.
    lo_open, hi_open : bool
        Whether the bound itself is excluded.
    hi_ref : str
        Symbolic upper bound (e.g. ``"L"``, the link's length) when it depends on other values.
    """

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    hi_ref: str = ""

    def text(self) -> str:
        """The bounds in words, e.g. ``"> 0"`` or ``"0 <= value < 1"``."""
        hi = self.hi_ref or (None if self.hi is None else _num_text(self.hi))
        lo = None if self.lo is None else _num_text(self.lo)
        lo_op, hi_op = ("<" if self.lo_open else "<="), ("<" if self.hi_open else "<=")
        if lo is not None and hi is not None:
            return f"{lo} {lo_op} value {hi_op} {hi}"
        if lo is not None:
            return f"{'>' if self.lo_open else '>='} {lo}"
        if hi is not None:
            return f"{hi_op} {hi}"
        return ""


@dataclass(frozen=True)
class Key:
    """One key of a scenario table.

    Parameters
    ----------
    name : str
        The TOML key.
    type : str
        TOML type in words (``"float"``, ``"integer"``, ``"string"``, ``"boolean"``, ``"table"``,
        ``"array of tables"``, ``"float or array of float"``, ...).
    unit : str
        SI unit of the value (``""`` when it has none, ``"1"`` when dimensionless).
    default : Any
        Value used when the key is left out (``None``: none, or see ``default_text``).
    allowed : str
        Constraints in words beyond ``range`` and ``choices``.
    description : str
        Meaning of the key.
    required : bool
        Whether the key must be given (for sensors: for every type in ``applies_to``).
    range : Range, optional
        Numeric bounds, as the validator checks them.
    choices : tuple of str
        The allowed strings, when the key is an enumeration.
    default_text : str
        Default shown on the page instead of ``default`` (a derived value, or words).
    example : Any
        A valid value for the arm of ``EXAMPLE_TOML`` (rigid link 1, flexible link 2 of 0.3 m);
        ``None`` for tables, which are documented by their own section.
    applies_to : tuple of str
        For ``[[sensors]]``, ``[controller]`` and ``[reduction]``: the sensor or controller types, or the
        reduction methods, that take this key (empty: all); the parsers refuse it elsewhere.
    """

    name: str
    type: str
    unit: str = ""
    default: Any = None
    allowed: str = ""
    description: str = ""
    required: bool = False
    range: Range | None = None
    choices: tuple[str, ...] = ()
    default_text: str = ""
    example: Any = None
    applies_to: tuple[str, ...] = ()

    @property
    def integer(self) -> bool:
        """Whether the value (or each element) is an integer."""
        return self.type.startswith("integer")

    def default_cell(self) -> str:
        """The default as shown on the page."""
        if self.required:
            return "required"
        if self.default_text:
            return self.default_text
        if self.default is None:
            return "none"
        return f"`{_literal(self.default)}`"

    def allowed_cell(self) -> str:
        """Choices, range and other constraints as shown on the page."""
        parts = []
        if self.choices:
            parts.append("one of " + ", ".join(f"`{_literal(c)}`" for c in self.choices))
        if self.range is not None:
            parts.append(self.range.text())
        if self.allowed:
            parts.append(self.allowed)
        if not parts and self.type == "boolean":
            parts.append("`true` or `false`")
        return "; ".join(parts) if parts else "—"


@dataclass(frozen=True)
class Section:
    """One table of a scenario file.

    Parameters
    ----------
    name : str
        Dotted TOML path of the table (``""`` for the top level, ``"arm.links"``, ``"input.pd"``).
    keys : tuple of Key
        Every key the table accepts.
    description : str
        What the table is for (Markdown).
    array_of_tables : bool
        Whether the table is written ``[[name]]`` and may repeat.
    variant : str
        Which of several key sets of the same table this is (``'type = "rigid"'``).
    one_of : tuple of str
        Keys of which at most one may be given.
    one_required : bool
        Whether exactly one of ``one_of`` must be given.
    pending : bool
        The table is being added: the current parser does not accept it yet.
    """

    name: str
    keys: tuple[Key, ...]
    description: str
    array_of_tables: bool = False
    variant: str = ""
    one_of: tuple[str, ...] = ()
    one_required: bool = False
    pending: bool = False

    @property
    def header(self) -> str:
        """The TOML header, e.g. ``[[arm.links]]``, or ``top level``."""
        if not self.name:
            return "top level"
        return f"[[{self.name}]]" if self.array_of_tables else f"[{self.name}]"

    @property
    def title(self) -> str:
        """Heading of the section on the page."""
        if not self.name:
            return "Top level"
        return f"`{self.header}`" + (f" with `{self.variant}`" if self.variant else "")

    @property
    def names(self) -> tuple[str, ...]:
        """The key names, in order."""
        return tuple(k.name for k in self.keys)

    def key(self, name: str) -> Key:
        """The key called ``name``."""
        for k in self.keys:
            if k.name == name:
                return k
        raise KeyError(f"{self.header} has no key {name!r}")


@dataclass(frozen=True)
class SensorType:
    """One value of ``[[sensors]] type``: its output columns, unit and meaning."""

    name: str
    columns: str
    unit: str
    meaning: str


def _num_text(x: float) -> str:
    if isinstance(x, int) or float(x).is_integer():
        return str(int(x))
    return repr(float(x))


def _literal(value: Any) -> str:
    """A value written as TOML."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float):
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_literal(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_literal(v)}" for k, v in value.items()) + "}"
    return str(value)


# --------------------------------------------------------------------------
# The registry
# --------------------------------------------------------------------------

_NONNEG = Range(lo=0.0)
_POS = Range(lo=0.0, lo_open=True)

MODE_SHAPES: tuple[str, ...] = ("clamped-mass", "clamped-body", "clamped-free", "projected-mass")
BEAM_KINEMATICS: tuple[str, ...] = ("second-order", "exact")
MAX_MODES: int = 40
#: |w|/L above which the small-deflection (linear-curvature) model is no longer trustworthy: a run warns.
SMALL_DEFLECTION_LIMIT: float = 0.05
#: |w|/L at which a run of the second-order beam is stopped as diverged (the exact beam's limit is
#: flexarm.equations.kernel.PANEL_TURN_LIMIT); see flexarm.equations.kernel.divergence_margin.
DIVERGENCE_LIMIT: float = 1.0
_MODES = Range(lo=1, hi=MAX_MODES)
#: the compiled loops (flexarm.simulation.integrators) and scipy's solve_ivp methods; "auto" chooses by cost
COMPILED_METHODS: tuple[str, ...] = ("RK45-compiled", "DOP853-compiled", "Rodas4", "ROS34PW2")
SCIPY_METHODS: tuple[str, ...] = ("RK45", "DOP853", "RK23", "Radau", "BDF", "LSODA")
METHODS: tuple[str, ...] = ("auto",) + COMPILED_METHODS + SCIPY_METHODS
#: [reduction] method: the reductors of flexarm.reduction.REDUCTORS and "full"; AIM's manifold variants
REDUCTION_METHODS: tuple[str, ...] = ("full", "tgm", "aim")
AIM_VARIANTS: tuple[str, ...] = ("steady", "postprocessed", "euler")
#: [controller] type
CONTROLLER_TYPES: tuple[str, ...] = ("pd", "lqr", "lqg", "mpc")
#: [plan] objective
PLAN_OBJECTIVES: tuple[str, ...] = ("time", "energy")
SENSOR_KINDS: tuple[str, ...] = ("strain", "encoder", "tip_position", "tip_deflection", "moment")
#: how identification fits a quantized encoder (flexarm.measurements.identify): at the instants its count
#: changes, or sample by sample; and, sample by sample, the rounding error's model in the covariance
ENCODER_FITS: tuple[str, ...] = ("crossings", "samples")
ENCODER_NOISE: tuple[str, ...] = ("quantized", "white")


def _body_keys() -> tuple[Key, ...]:
    """Hub, tip body and joint friction: the keys rigid and flexible links share."""
    return (
        Key("hub_inertia", "float", "kg m^2", 0.0, description=(
            "Rotor inertia at the proximal joint, turning with the link."), range=_NONNEG, example=0.138),
        Key("tip_mass", "float", "kg", 0.0, description=(
            "Body at the distal end: the next joint's motor or a payload (a point mass at the tip)."),
            range=_NONNEG, example=0.5),
        Key("tip_inertia", "float", "kg m^2", 0.0, description=(
            "That body's inertia about its own centre, located at the tip."), range=_NONNEG, example=1e-4),
        Key("joint_damping", "float", "N m s/rad", 0.0, description=(
            "Viscous friction of the proximal joint: a torque −joint_damping·θ̇ on the relative joint rate."),
            range=_NONNEG, example=0.2),
    )


_TOP_SECTION = Section(
    name="",
    description=(
        "Keys outside any table, and the tables a scenario file may contain. Only `[arm]` is required; "
        "everything else has a default."
    ),
    keys=(
        Key("name", "string", default_text="the file name without `.toml`", example="demo",
            allowed="any value (converted to a string)",
            description="Name of the run, stored in the results' attribute `scenario`."),
        Key("description", "string", default_text="none", example="A two-link arm.", allowed="any value",
            description="Free text about the scenario; accepted and not used."),
        Key("arm", "table", required=True, description="The arm: see [`[arm]`](#arm)."),
        Key("input", "table", default_text="zero torque",
            description="Joint torques or prescribed motion: see [`[input]`](#input)."),
        Key("initial", "table", default_text="at rest, undeformed",
            description="Initial state: see [`[initial]`](#initial)."),
        Key("simulation", "table", default_text="all defaults",
            description="Time span, output step, integrator: see [`[simulation]`](#simulation)."),
        Key("reduction", "table", default_text="the full model",
            description="Order reduction: see [`[reduction]`](#reduction)."),
        Key("gauges", "array of tables", default_text="none",
            description="Strain gauges shown in the run summary: see [`[[gauges]]`](#gauges)."),
        Key("sensors", "array of tables", default_text="none",
            description="Named sensor outputs: see [`[[sensors]]`](#sensors)."),
        Key("controller", "table", default_text="none",
            description="A controller for `flexarm control`: see [`[controller]`](#controller)."),
        Key("plan", "table", default_text="none",
            description="An optimal rest-to-rest move for `flexarm plan`: see [`[plan]`](#plan)."),
    ),
)

_ARM = Section(
    name="arm",
    description=(
        "A planar serial arm: link *i* is driven by revolute joint *i* at its proximal end, links are "
        "numbered 1, 2, … from the base. Angles are counter-clockwise, the base frame has x to the right "
        "and y up (docs/conventions.md)."
    ),
    keys=(
        Key("links", "array of tables", required=True, allowed="at least one",
            description="The links, base to tip: see [`[[arm.links]]`](#arm-links-rigid)."),
        Key("gravity", "float", "m/s^2", 0.0, range=_NONNEG, example=9.81,
            description="Gravity magnitude, acting along −y of the base frame (0: a horizontal arm)."),
        Key("geometric_stiffening", "boolean", default=True, example=False, description=(
            "Include the axial foreshortening u(x) = −½∫₀ˣ w'² dξ of flexible links, hence their "
            "centrifugal (geometric) stiffening.")),
        Key("tip_slope_coupling", "boolean", default=True, example=False, description=(
            "Rotate the next link's base by the elastic slope w'(L) at a flexible link's tip "
            "(false: the next joint sits at the deflected tip but its angle ignores the slope).")),
        Key("beam_kinematics", "string", default="second-order", choices=BEAM_KINEMATICS, example="exact",
            description=(
                "Centreline of the flexible links. `second-order`: transverse deflection w = φ·e and the "
                "foreshortening above (good to |w|/L of about 1 %). `exact`: the modes give the slope angle "
                "ψ = φ'·e and the centreline is ∫₀ˣ (cos ψ, sin ψ) dξ, exact for any deflection of an "
                "inextensible beam (docs/derivation.md); it needs `geometric_stiffening = true`.")),
    ),
)

_RIGID = Section(
    name="arm.links",
    array_of_tables=True,
    variant='type = "rigid"',
    description=(
        "A rigid link. `inertia` is about the proximal joint and includes the link's own mass "
        "distribution; the hub and tip bodies are added to it."
    ),
    keys=(
        Key("type", "string", required=True, choices=("rigid",), example="rigid",
            allowed='`"flexible"` selects the keys of the next section',
            description="Selects the kind of link, hence its keys."),
        Key("length", "float", "m", required=True, range=_POS, example=0.33,
            description="Joint-to-joint length."),
        Key("mass", "float", "kg", 0.0, range=_NONNEG, example=0.5, description="Mass of the link itself."),
        Key("inertia", "float", "kg m^2", range=_NONNEG, default_text="`mass*com^2` (a point mass)",
            allowed="also >= `mass*com^2` (parallel-axis theorem)", example=0.0812,
            description="Inertia of the link about its proximal joint."),
        Key("com", "float", "m", default_text="`length/2`", allowed="any finite number", example=0.1,
            description="Distance of the centre of mass from the joint, along the link."),
    ) + _body_keys(),
)

_FLEXIBLE = Section(
    name="arm.links",
    array_of_tables=True,
    variant='type = "flexible"',
    description=(
        "A uniform Euler–Bernoulli beam clamped to its hub, discretised with `modes` assumed modes "
        "(mass-normalized, tip body included; docs/modes.md). Its deflection w(x) is measured in the "
        "link's base frame, 0 <= x <= length."
    ),
    keys=(
        Key("type", "string", required=True, choices=("flexible",), example="flexible",
            allowed='`"rigid"` selects the keys of the previous section',
            description="Selects the kind of link, hence its keys."),
        Key("length", "float", "m", required=True, range=_POS, example=0.3, description="Beam length."),
        Key("mass_per_length", "float", "kg/m", required=True, range=_POS, example=0.4865,
            description="Linear density ρA."),
        Key("EI", "float", "N m^2", required=True, range=_POS, example=26.055,
            description="Flexural rigidity."),
        Key("modes", "integer", required=True, range=_MODES, example=3,
            allowed="an integral float such as `3.0` is accepted",
            description="Number of assumed modes."),
        Key("mode_shapes", "string", default="clamped-mass", choices=MODE_SHAPES, example="clamped-body",
            description=(
                "Tip load of the assumed modes: all outboard mass (`clamped-mass`), the full rigid-body "
                "load of the outboard links with the arm straight, every joint angle 0 (`clamped-body`; in "
                "Python `Model(arm, theta_ref=...)` takes other angles), none (`clamped-free`), or the "
                "seed paper's cos² projection (`projected-mass`); docs/modes.md.")),
        Key("kelvin_voigt", "float", "s", 0.0, range=_NONNEG, example=2e-4,
            description="Kelvin–Voigt coefficient c: modal damping D = c·K (mode n gets the ratio c·ωn/2)."),
        Key("damping_ratio", "float or array of float", "1", range=Range(lo=0.0, hi=1.0, hi_open=True),
            default_text="none", example=0.01,
            allowed="one number for every mode, or exactly `modes` numbers",
            description="Modal damping ratios ζn: adds diag(2 ζn ωn) to the modal damping."),
    ) + _body_keys(),
)

_INPUT = Section(
    name="input",
    one_of=("torque", "table", "pd", "prescribed"),
    description=(
        "What drives the joints. An empty or absent `[input]` means zero torque on every joint. Every "
        "per-joint list has exactly one entry "
        "per joint. `prescribed` switches the run to inverse dynamics: the joint motion is given and the "
        "torques that produce it are computed."
    ),
    keys=(
        Key("torque", "array of (float or string)", "N m", default_text="none",
            allowed="one entry per joint: a finite number or an [expression](#expression-language) of t",
            example=[0.412, "0.412*step(5 - t)"],
            description="Joint torques as functions of time."),
        Key("table", "string (path)", default_text="none", example="torque.csv",
            allowed="a CSV file with header `t, tau_1, ..., tau_n` (n = number of joints)",
            description=(
                "Tabulated joint torques (N m), linearly interpolated and held at the end values "
                "outside the table: see [Tables](#torque-and-motion-tables). A relative path is taken "
                "from the scenario file's folder.")),
        Key("pd", "table", default_text="none",
            description="Joint-space PD control: see [`[input.pd]`](#input-pd)."),
        Key("prescribed", "table", default_text="none",
            description="Prescribed joint motion (inverse dynamics): see [`[input.prescribed]`](#input-prescribed)."),
    ),
)

_PD = Section(
    name="input.pd",
    description=(
        "Joint-space PD control: τ = kp·(target(t) − θ) − kd·θ̇ + feedforward(t), per joint. The "
        "damping acts on the absolute joint rate, not on the tracking-error rate, so a moving target is "
        "tracked with some lag."
    ),
    keys=(
        Key("target", "array of (float or string)", "rad", required=True, example=[0.5, "0.2*sin(t)"],
            allowed="one entry per joint: a finite number or an [expression](#expression-language) of t",
            description="Target joint angles θ_target(t)."),
        Key("kp", "float or array of float", "N m/rad", required=True, range=_NONNEG, example=2.0,
            allowed="one number for every joint, or one per joint",
            description="Proportional gains."),
        Key("kd", "float or array of float", "N m s/rad", required=True, range=_NONNEG, example=0.3,
            allowed="one number for every joint, or one per joint",
            description="Derivative gains (on the joint rate θ̇)."),
        Key("feedforward", "array of (float or string)", "N m", default_text="none", example=[0.1, "0"],
            allowed="one entry per joint: a finite number or an [expression](#expression-language) of t",
            description="Torques added to the PD torques."),
    ),
)

_PRESCRIBED = Section(
    name="input.prescribed",
    one_of=("theta", "table"),
    one_required=True,
    description=(
        "Prescribed joint motion for inverse dynamics: the run computes the joint torques under which "
        "the arm's joints follow it, the elastic coordinates moving freely."
    ),
    keys=(
        Key("theta", "array of (float or string)", "rad", default_text="none",
            example=["1*sin(2*pi*t/1)", "1*sin(2*pi*t/0.5)"],
            allowed="one entry per joint: a finite number or an [expression](#expression-language) of t",
            description="Joint angles θ(t); their rates and accelerations are the exact symbolic derivatives. A motion whose "
                        "angle or rate jumps (a `step` of θ, an `abs` kink) is refused: no finite torque makes them jump; "
                        "its acceleration may."),
        Key("table", "string (path)", default_text="none", example="motion.csv",
            allowed="a CSV file with header `t, theta_1, ..., theta_n` (n = number of joints)",
            description=(
                "Tabulated joint angles (rad), interpolated by a natural cubic spline; outside the table "
                "the motion is held at the end values with zero rate and acceleration, so a table that "
                "starts or ends inside the run must start or end at rest (refused otherwise). A relative path "
                "is taken from the scenario file's folder.")),
    ),
)

_INITIAL = Section(
    name="initial",
    description=(
        "The initial state; anything left out is zero. Link numbers are 1-based and must be flexible "
        "links; written as TOML keys, e.g. `deflection = {2 = \"0.001*(x/0.3)^2\"}`. When a link has "
        "both, `deflection` replaces `modal`."
    ),
    keys=(
        Key("theta", "array of float", "rad", default_text="all 0", example=[0.1, -0.2],
            allowed="exactly one number per joint", description="Initial joint angles."),
        Key("omega", "array of float", "rad/s", default_text="all 0", example=[0.0, 30.0],
            allowed="exactly one number per joint", description="Initial joint rates."),
        Key("deflection", "table {link = float or string}", "m", default_text="undeformed",
            example={"2": "0.001*(x/0.3)^2"},
            allowed=("per flexible link: a number (a constant) or an expression of x (m), not of t; with one "
                     "flexible link the value may be given without the table"),
            description=(
                "Initial deflection w0(x), projected on the link's modes in the mass inner product "
                "(tip body included); with `beam_kinematics = \"exact\"` its slope w0' becomes the slope angle, "
                "so the transverse shape is w0 to first order.")),
        Key("modal", "table {link = float or array of float}", "kg^(1/2) m", default_text="all 0",
            example={"2": [1e-4, 0.0]},
            allowed=("per flexible link: at most `modes` numbers (checked when the run starts), a single "
                     "number sets mode 1; with one flexible link the value may be given without the table"),
            description="Initial modal coordinates e_k (w = Σ φ_k e_k, modes mass-normalized)."),
    ),
)

_SIMULATION = Section(
    name="simulation",
    description="The time span, the output times t_start, t_start + dt_output, …, t_end, and the integrator.",
    keys=(
        Key("t_start", "float", "s", 0.0, allowed="any finite number", example=0.5, description="Start time."),
        Key("t_end", "float", "s", 1.0, allowed="finite, > `t_start`", example=10.0,
            description="End time."),
        Key("dt_output", "float", "s", 0.01, range=_POS,
            allowed="1 <= (t_end − t_start)/dt_output <= 10^7", example=0.001,
            description="Spacing of the output times; t_end is an output time too (the last interval is "
                        "shorter where dt_output does not divide the span)."),
        Key("method", "string", default="auto", choices=METHODS, example="Radau",
            allowed=("with `[input.prescribed]` only `auto` and scipy's methods (`RK45` … `LSODA`); not "
                     "`Rodas4` or `ROS34PW2` with `[reduction] method = \"aim\"` unless "
                     "`variant = \"postprocessed\"`"),
            description=(
                "Integrator: `auto` picks a compiled explicit or implicit loop from the model's stiffness; "
                "`RK45-compiled`, `DOP853-compiled`, `Rodas4` and `ROS34PW2` (a Rosenbrock–W method that "
                "keeps its Jacobian over many steps) are compiled loops; the others are scipy's `solve_ivp` "
                "methods.")),
        Key("rtol", "float", "1", 1e-8, range=Range(lo=0.0, hi=1.0, lo_open=True, hi_open=True), example=1e-6,
            description="Relative error tolerance of the integrator."),
        Key("atol", "float", "state units", 1e-10, range=Range(lo=0.0, hi=1.0, lo_open=True, hi_open=True),
            example=1e-9, description="Absolute error tolerance (rad, rad/s and modal coordinates)."),
        Key("max_step", "float", "s", math.inf, default_text="no limit", range=_POS,
            allowed="or `inf` (no limit)", example=0.01,
            description="Largest integration step."),
    ),
)

_REDUCTION = Section(
    name="reduction",
    description=(
        "Which model to simulate: the full model, its Galerkin truncation (TGM) or an approximate "
        "inertial manifold (AIM). Modes 1..keep of each flexible link are integrated; with AIM the modes "
        "keep+1..of are slaved to them. Results are always given in the coordinates of the full model."
    ),
    keys=(
        Key("method", "string", default="full", choices=REDUCTION_METHODS, example="tgm",
            description="`full`: no reduction; `tgm`: drop the fast modes; `aim`: slave them."),
        Key("keep", "integer or array of integer", range=_MODES, example=1, applies_to=("tgm", "aim"),
            default_text="`tgm`: every mode; `aim`: required",
            allowed="one number for every flexible link or one per flexible link, each <= `of`",
            description="Retained (slow) modes per flexible link."),
        Key("of", "integer or array of integer", range=_MODES, example=3, default_text="each link's `modes`",
            applies_to=("tgm", "aim"),
            allowed="one number for every flexible link or one per flexible link",
            description="Modes of the full model the reduction starts from (re-discretizes each flexible link)."),
        Key("variant", "string", default="steady", choices=AIM_VARIANTS, applies_to=("aim",),
            example="euler", description=(
                "AIM only: `steady` solves the fast rows with r̈ = ṙ = 0 at every step; `euler` takes one "
                "implicit Euler step of length `tau`; `postprocessed` integrates TGM(keep) and evaluates "
                "the manifold only at the output times.")),
        Key("tau", "float", "s", range=_POS, example=0.01, default_text="the period of mode keep+1",
            allowed="finite; with `variant = \"euler\"` only", applies_to=("aim",),
            description="Step length of the `euler` variant."),
    ),
)

_GAUGES = Section(
    name="gauges",
    array_of_tables=True,
    description=(
        "Deprecated: write a `[[sensors]]` entry of type `strain` instead (files with `[[gauges]]` keep "
        "working; each gauge is read as that sensor, named `strain_LINK_X`). "
        "Strain gauges: each gives the output `strain_LINK_X` (e.g. `strain_2_0`, X written with `%g`), "
        "the strain ε = −y_c·w''(x), and the run summary lists its peak and final value. Without `y_c` "
        "(1 m) the \"strain\" is the curvature −w''(x) in 1/m. A `[[sensors]]` entry of type `strain` "
        "does the same under a name of your choice."
    ),
    keys=(
        Key("link", "integer", required=True, allowed="a flexible link (1-based)", example=2,
            description="The link the gauge is on."),
        Key("x", "float", "m", 0.0, range=Range(lo=0.0, hi_ref="L"), allowed="L = the link's length",
            example=0.1, description="Position along the link, from its base."),
        Key("y_c", "float", "m", 1.0, allowed="any finite number", example=0.0075,
            description="Distance of the gauge from the neutral axis, positive toward +y of the link."),
    ),
)

_SENSORS = Section(
    name="sensors",
    array_of_tables=True,
    description=(
        "Named sensors: each adds output columns (CSV) / variables (NetCDF) to the results; see "
        "[Sensor types](#sensor-types) for what each type measures. A key that does not apply to the "
        "sensor's type is refused. Link and joint numbers are 1-based."
    ),
    keys=(
        Key("name", "string", required=True, example="sg1",
            allowed=("letters, digits and `_`, starting with a letter; unique; not the name of a built-in "
                     "output (`t`, `theta_1`, `w_tip_2`, `x_tip_2`, `M_root_2`, `energy_total`, …) or of a "
                     "gauge's output (`strain_2_0`)"),
            description="The output's column / variable name (a `tip_position` sensor gives NAME_x and NAME_y)."),
        Key("type", "string", required=True, choices=SENSOR_KINDS, example="strain",
            description="What the sensor measures."),
        Key("link", "integer", required=True, applies_to=("strain", "tip_position", "tip_deflection", "moment"),
            allowed="1 <= link <= number of links; a flexible link except for `tip_position`", example=2,
            description="The link the sensor is on."),
        Key("joint", "integer", required=True, applies_to=("encoder",), example=1,
            allowed="1 <= joint <= number of joints", description="The joint an encoder reads."),
        Key("x", "float", "m", 0.0, range=Range(lo=0.0, hi_ref="L"), applies_to=("strain", "moment"),
            allowed="L = the link's length", example=0.05, description="Position along the link, from its base."),
        Key("y", "float", "m", required=True, applies_to=("strain",), allowed="0 < |y| <= L/10 of its link",
            example=0.0075, description="Distance from the neutral axis (half the link's thickness): strain = "
            "−y·w''(x)."),
        Key("counts_per_rev", "integer", range=Range(lo=1), applies_to=("encoder",), default_text="no quantization",
            example=4096, description="Encoder resolution: the angle is rounded to a multiple of 2π/counts_per_rev."),
        Key("bridge", "table {type, gauge_factor, excitation, gain, offset}", default_text="none (the log is in strain)",
            applies_to=("strain",),
            example={"type": "half", "gauge_factor": 2.1, "excitation": 5.0, "gain": 1000.0, "offset": 0.0},
            allowed=("`type` one of `quarter`, `half`, `full`; `gauge_factor` > 0 and `excitation` > 0 (V) required; "
                     "`gain` > 0 (default 1); `offset` (V, default 0)"),
            description="The bridge a log of this gauge was recorded through: its column is then in volts, "
                        "ε = (V − offset)/(gain·excitation·k), k = GF/4, GF/2, GF for a quarter, half, full bridge."),
    ),
)

_CONTROLLER = Section(
    name="controller",
    description=(
        "A controller designed on the scenario's model (`[reduction]`, linearized at `target` with free "
        "joints) and checked by `flexarm control` on the full nonlinear arm with `plant_modes` modes, "
        "starting from `[initial]` and over `[simulation]`'s span and output times (docs/control.md). "
        "A key that does not apply to the controller's type is refused."
    ),
    keys=(
        Key("type", "string", required=True, choices=CONTROLLER_TYPES, example="pd",
            description="`pd`: joint PD on the (shaped) reference; `lqr`: full-state LQR; `lqg`: LQR with a "
                        "Kalman observer; `mpc`: nonlinear MPC on the scenario's model (real-time iterations, "
                        "docs/control.md)."),
        Key("target", "float or array of float", "rad", required=True, example=[0.3, 0.3],
            allowed="one per joint (or one for all)", description="Final joint angles."),
        Key("move_time", "float", "s", 0.0, range=_NONNEG, example=0.05, applies_to=("pd", "lqr", "lqg"),
            description="0: the reference steps to the target at t = 0; > 0: a minimum-jerk move of this length."),
        Key("shaper", "string", default_text="none", choices=("zv", "zvd", "ei"), example="zvd",
            applies_to=("pd", "lqr", "lqg"),
            description="Shape the reference with a shaper designed from the closed loop's first flexible mode."),
        Key("kp", "float or array of float", "N m/rad", required=True, range=_POS, applies_to=("pd",),
            example=[20.0, 8.0], allowed="one number for every joint, or one per joint",
            description="PD stiffness per joint (a joint without it could not be brought to its target)."),
        Key("kd", "float or array of float", "N m s/rad", required=True, range=_NONNEG, applies_to=("pd",),
            example=[5.0, 2.0], allowed="one number for every joint, or one per joint",
            description="PD damping per joint (on the joint rates)."),
        Key("weights", "table {name = float}", required=True, applies_to=("lqr", "lqg", "mpc"), example={"w_tip_2": 1e6},
            allowed=("{output or state name = weight >= 0}, at least one weight > 0; the names are checked when "
                     "the scenario is read (a state the reduced design model lacks, when the design is made)"),
            description="LQR state weight Q = Σ w·cᵀc over outputs (their rows of C) or states, as given; only "
                        "when a mode that neither decays nor is weighted leaves no stabilizing LQR, 1e-9 of Q's "
                        "largest diagonal is added on every state."),
        Key("r", "float or array of float", "1/(N m)^2", 1.0, range=_POS, applies_to=("lqr", "lqg", "mpc"), example=1.0,
            allowed="one number for every joint, or one per joint", description="LQR torque weight(s)."),
        Key("measurements", "array of string", required=True, applies_to=("lqg", "mpc"), example=["theta_1", "theta_2"],
            allowed=("required for lqg, optional for mpc (then an extended Kalman filter); at least one: joint "
                     "angles/rates, modal coordinates, tip deflections, root moments, or sensors of type strain, "
                     "moment, tip_deflection, encoder; checked when the scenario is read"),
            description="What the observer reads (an mpc's encoders rounded to their counts)."),
        Key("noise", "table {measurement = float}", "measurement units^2", required=True, applies_to=("lqg", "mpc"), example={"theta_1": 1e-7, "theta_2": 1e-7},
            allowed="{measurement = variance > 0}, exactly one entry per measurement",
            description="Measurement noise variances."),
        Key("process_noise", "float", "N^2 m^2", 1e-2, range=_POS, applies_to=("lqg", "mpc"), example=0.01,
            description="Variance of the torque noise the observer assumes."),
        Key("plant_modes", "integer", default_text="each link's `modes`", range=_MODES, example=10,
            description="Modes of the full plant the design is checked on."),
        Key("compare_pd", "boolean", default=True, applies_to=("lqr", "lqg"), example=False,
            description="Also run the PD controller of equal joint bandwidth."),
        Key("t_end", "float", "s", default_text="`[simulation] t_end`", range=_POS, example=2.0,
            allowed="the outputs are `[simulation]`'s output times up to this time",
            description="End of the closed-loop run."),
        Key("sample_time", "float", "s", default_text="continuous", range=_POS, applies_to=("lqr", "lqg"),
            example=0.001,
            description="A sampled controller: the design discretized by python-control's `c2d` (zero-order "
                        "hold), its torque held between samples; the integration steps land on the samples. "
                        "A sampled LQG reads its encoders quantized to their counts."),
        Key("torque_limit", "float or array of float", "N m", default_text="none", range=_POS,
            applies_to=("lqr", "lqg", "mpc"), example=[1.0, 0.5], allowed="one number for every joint, or one per joint",
            description="|τ| limits on the applied torques (lqr, lqg: the design does not know of them; mpc: hard "
                        "constraints of every solve)."),
        Key("dt", "float", "s", 0.01, range=_POS, applies_to=("mpc",), example=0.01,
            description="The MPC's control period: one solve per period, its torque held over it."),
        Key("horizon", "integer", "", 40, range=Range(lo=2, hi=400), applies_to=("mpc",), example=40,
            description="Intervals of the MPC's prediction (of `dt` each)."),
        Key("tip_limit", "float", "m", default_text="none", range=_POS, applies_to=("mpc",), example=1e-3,
            description="|w_tip| bound of every flexible link at the end of each predicted interval, soft with an "
                        "exact penalty on its violation."),
    ),
)

_PLAN = Section(
    name="plan",
    description=(
        "An optimal rest-to-rest move for `flexarm plan` (docs/control.md): planned by direct collocation and "
        "ipopt on the scenario's model (`[reduction]`), from `[initial] theta` at rest to `target` at rest, "
        "initialised from the rigid arm's time-optimal move, and checked by simulating its torques on the full "
        "nonlinear arm with `plant_modes` modes (`[simulation]`'s dt_output, rtol, atol). A plan that ipopt does "
        "not solve, or that misses `residual_vibration` or `angle_tolerance` on the plant, is reported with "
        "success false and the reason."
    ),
    keys=(
        Key("target", "float or array of float", "rad", required=True, example=[0.5, 0.3],
            allowed="one per joint (or one for all)", description="Final joint angles."),
        Key("torque_limit", "float or array of float", "N m", required=True, range=_POS, example=[1.0, 0.5],
            allowed="one number for every joint, or one per joint", description="|τ| limits, hard."),
        Key("objective", "string", default="time", choices=PLAN_OBJECTIVES, example="time",
            description="`time`: the least move time; `energy`: the least ∫|τ|² dt in `move_time`."),
        Key("move_time", "float", "s", default_text="1.5 × the rigid arm's minimum time", range=_POS, example=2.0,
            allowed="with objective = `energy` only", description="Time of the move."),
        Key("residual_vibration", "float", "m", 5e-5, range=_POS, example=5e-5,
            description="Largest tip deflection allowed on the plant after the move (over `check_time`)."),
        Key("tip_limit", "float", "m", default_text="none", range=_POS, example=1e-3,
            description="|w_tip| bound of every flexible link during the move (planning model, collocation "
                        "points)."),
        Key("rate_limit", "float or array of float", "rad/s", default_text="none", range=_POS, example=5.0,
            allowed="one number for every joint, or one per joint", description="|θ̇| bound per joint, at the knots."),
        Key("plant_modes", "integer", default_text="each link's `modes`", range=_MODES, example=10,
            description="Modes of the full plant the plan is checked on."),
        Key("intervals", "integer", "", 100, range=Range(lo=4, hi=2000), example=100,
            description="Intervals of the plan: a constant torque on each, Radau collocation of degree 3."),
        Key("check_time", "float", "s", 1.0, range=_POS, example=1.0,
            description="How long after the move the plant is simulated for the residual vibration."),
        Key("angle_tolerance", "float", "rad", 1e-3, range=_POS, example=1e-3,
            description="How close to the target the joints must stay after the move on the plant."),
        Key("compare_kp", "float or array of float", "N m/rad", default_text="none (no comparison)", range=_POS,
            example=[20.0, 8.0], allowed="one number for every joint, or one per joint",
            description="PD stiffness of the ZVD-shaped PD move the plan is compared with: the shortest "
                        "minimum-jerk move whose PD torques keep within `torque_limit`, shaped by a ZVD shaper "
                        "of the closed loop's first flexible mode."),
        Key("compare_kd", "float or array of float", "N m s/rad",
            default_text="critically damped: 2·sqrt(compare_kp·J), J the rigid arm's joint inertia at the target",
            range=_POS, example=[5.0, 2.0], allowed="only with compare_kp; one number for every joint, or one per joint",
            description="PD damping of that move."),
        Key("max_iter", "integer", "", 3000, range=Range(lo=1, hi=100_000), example=3000,
            description="ipopt's `max_iter`."),
        Key("tol", "float", "1", 1e-8, range=Range(lo=0.0, lo_open=True, hi=1e-2), example=1e-8,
            description="ipopt's `tol` (its scaled NLP error)."),
    ),
)

#: Every table of a scenario file, in the order of the page.
SECTIONS: tuple[Section, ...] = (
    _TOP_SECTION, _ARM, _RIGID, _FLEXIBLE, _INPUT, _PD, _PRESCRIBED, _INITIAL, _SIMULATION, _REDUCTION,
    _GAUGES, _SENSORS, _CONTROLLER, _PLAN,
)
#: the keys of [plan]
PLAN_KEYS: tuple[str, ...] = tuple(k.name for k in _PLAN.keys)

#: The values of ``[[sensors]] type``.
SENSOR_TYPES: tuple[SensorType, ...] = (
    SensorType("strain", "NAME", "1 (m/m)", "surface strain −y·w''(x) of a flexible link"),
    SensorType("encoder", "NAME", "rad", "joint angle θ, rounded to a multiple of 2π/counts_per_rev if given"),
    SensorType("tip_position", "NAME_x, NAME_y", "m", "base-frame position of the link's tip"),
    SensorType("tip_deflection", "NAME", "m", "tip deflection w(L) of a flexible link in its base frame"),
    SensorType("moment", "NAME", "N m", "bending moment EI·w''(x) of a flexible link"),
)


def close_name(name: str, allowed: Sequence[str]) -> str | None:
    """The name of ``allowed`` closest to a misspelled ``name`` (a case-insensitive close match), if one is close."""
    import difflib

    folded = {str(a).lower(): str(a) for a in allowed}
    close = difflib.get_close_matches(str(name).lower(), list(folded), n=1, cutoff=0.6)
    return folded[close[0]] if close and folded[close[0]] != name else None


def did_you_mean(name: str, allowed: Sequence[str]) -> str:
    """``" (did you mean 'EI'?)"`` for a misspelled ``name`` among ``allowed`` (:func:`close_name`), else ``""``:
    the tail of a message that refuses an unknown key, field, table or function."""
    close = close_name(name, allowed)
    return f" (did you mean {close!r}?)" if close else ""


def unknown_key(key: str, allowed: Sequence[str]) -> str:
    """``"unknown key 'x' (did you mean …?); allowed: a, b"``: how a table's validator refuses a key."""
    return f"unknown key {key!r}{did_you_mean(key, allowed)}; allowed: {', '.join(allowed)}"


def section(name: str, variant: str = "") -> Section:
    """The section with dotted path ``name`` (``""``: top level) and, for ``arm.links``, ``variant``.

    Parameters
    ----------
    name : str
        E.g. ``"simulation"``, ``"input.pd"``, ``"arm.links"``.
    variant : str
        ``'type = "rigid"'`` or ``'type = "flexible"'`` for ``arm.links``; a bare ``"rigid"`` works too.
    """
    for s in SECTIONS:
        if s.name == name and (s.variant == variant or s.variant == f'type = "{variant}"'):
            return s
    raise KeyError(f"no section {name!r}" + (f" ({variant})" if variant else ""))


# --------------------------------------------------------------------------
# Expression language and tables
# --------------------------------------------------------------------------

#: The named constants of the expression language.
CONSTANTS: tuple[str, ...] = ("pi", "e")

#: The functions of the expression language: (call, meaning).
FUNCTION_DOCS: tuple[tuple[str, str], ...] = (
    ("abs(x)", "absolute value"),
    ("cos(x)", "cosine (x in rad)"),
    ("cosh(x)", "hyperbolic cosine"),
    ("exp(x)", "exponential"),
    ("log(x)", "natural logarithm"),
    ("max(a, b, ...)", "largest argument (2 or more)"),
    ("min(a, b, ...)", "smallest argument (2 or more)"),
    ("ramp(x)", "max(x, 0)"),
    ("sign(x)", "−1, 0 or 1"),
    ("sin(x)", "sine (x in rad)"),
    ("sinh(x)", "hyperbolic sine"),
    ("sqrt(x)", "square root"),
    ("step(x)", "1 for x >= 0, else 0 (so step(0) = 1)"),
    ("tan(x)", "tangent (x in rad)"),
    ("tanh(x)", "hyperbolic tangent"),
)

#: Worked expressions: (text, t, value), evaluated exactly so by the parser.
EXPRESSION_EXAMPLES: tuple[tuple[str, float, float], ...] = (
    ("0.412*step(5 - t)", 4.0, 0.412),
    ("0.412*step(5 - t)", 5.0, 0.412),
    ("0.412*step(5 - t)", 6.0, 0.0),
    ("-t^2", 3.0, -9.0),
    ("2^3^2", 0.0, 512.0),
    ("2**-1", 0.0, 0.5),
    ("min(t, 1, 0.5)", 2.0, 0.5),
    ("ramp(t - 1)", 0.5, 0.0),
    ("1.0*sin(pi*t/0.05)*step(0.05 - t)", 0.025, 1.0),
)

#: Files the examples refer to (written beside the scenario file).
EXAMPLE_FILES: dict[str, str] = {
    "torque.csv": (
        "# joint torques (N m)\n"
        "t, tau_1, tau_2\n"
        "0.0, 0.0, 0.0\n"
        "1.0, 0.4, 0.2\n"
        "2.0, 0.4, 0.0\n"
    ),
    "motion.csv": (
        "# joint angles (rad)\n"
        "t, theta_1, theta_2\n"
        "0.0, 0.0, 0.0\n"
        "1.0, 0.5, 0.25\n"
        "2.0, 1.0, 0.0\n"
    ),
}

#: Torques of ``torque.csv`` at some times: (t, [tau_1, tau_2]).
TORQUE_TABLE_CLAIMS: tuple[tuple[float, tuple[float, ...]], ...] = (
    (-1.0, (0.0, 0.0)),
    (0.5, (0.2, 0.1)),
    (1.5, (0.4, 0.1)),
    (2.0, (0.4, 0.0)),
    (3.0, (0.4, 0.0)),
)

#: Motion of ``motion.csv`` past its end: (t, theta, omega, alpha).
MOTION_TABLE_CLAIMS: tuple[tuple[float, tuple[float, ...], tuple[float, ...], tuple[float, ...]], ...] = (
    (3.0, (1.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
    (-1.0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
)

#: A complete annotated scenario (a valid file).
EXAMPLE_TOML: str = '''\
# A rigid link driving a flexible one, pushed for 5 s and released.  SI units throughout.
name = "example"                     # default: the file name
description = "Seed 000 arm, 5 s torque pulse"

[arm]
gravity = 0.0                        # m/s^2 along -y; 0: the arm moves in a horizontal plane
geometric_stiffening = true
tip_slope_coupling = true

[[arm.links]]                        # link 1, driven by joint 1
type = "rigid"
length = 0.33                        # m
inertia = 0.0812                     # kg m^2 about joint 1
joint_damping = 0.2                  # N m s/rad
tip_mass = 0.721                     # kg: the joint-2 motor

[[arm.links]]                        # link 2, driven by joint 2
type = "flexible"
length = 0.30                        # m
mass_per_length = 0.4865             # kg/m
EI = 26.055                          # N m^2
modes = 3
mode_shapes = "clamped-mass"
hub_inertia = 0.138                  # kg m^2
tip_mass = 0.5                       # kg: the payload
kelvin_voigt = 2e-4                  # s: D = c K

[input]                              # one of torque, table, pd, prescribed
torque = ["0.412*step(5 - t)", "0.412*step(5 - t)"]    # N m, expressions of t
# table = "torque.csv"               # header t, tau_1, tau_2
# pd = {target = [0.5, "0.2*sin(t)"], kp = 2.0, kd = 0.3}
# prescribed = {theta = ["sin(2*pi*t)", "0"]}          # inverse dynamics

[initial]
theta = [0.0, 0.0]                   # rad
omega = [0.0, 0.0]                   # rad/s
deflection = {2 = "0.001*(x/0.3)^2"} # m, an expression of x (m) on link 2

[simulation]
t_start = 0.0                        # s
t_end = 10.0                         # s
dt_output = 0.01                     # s: 1001 output times
method = "auto"
rtol = 1e-8
atol = 1e-10

[reduction]
method = "aim"                       # "full" | "tgm" | "aim"
keep = 1                             # slow modes of link 2 ...
of = 3                               # ... of 3
variant = "steady"

[[gauges]]                           # root strain gauge, 7.5 mm from the neutral axis
link = 2
x = 0.0                              # m
y_c = 0.0075                         # m

[[sensors]]                          # a strain gauge as an output column "sg_root"
name = "sg_root"
type = "strain"
link = 2
x = 0.0                              # m
y = 0.0075                           # m

[[sensors]]                          # a 4096-count encoder on joint 2
name = "enc2"
type = "encoder"
joint = 2
counts_per_rev = 4096

[[sensors]]                          # columns "tip_x", "tip_y"
name = "tip"
type = "tip_position"
link = 2

[controller]                         # for `flexarm control`: designed on the AIM model above
type = "lqg"                         # "pd" | "lqr" | "lqg" | "mpc"
target = [0.3, 0.3]                  # rad
move_time = 0.2                      # s: a minimum-jerk move (0: a step)
weights = {w_tip_2 = 1e6, theta_1 = 100.0, theta_2 = 100.0}   # outputs or states
r = 1.0                              # 1/(N m)^2
measurements = ["theta_1", "enc2", "sg_root"]                 # outputs or sensors
noise = {theta_1 = 1e-7, enc2 = 2e-7, sg_root = 1e-12}        # their variances
plant_modes = 10                     # the design is checked on a 10-mode link 2

[plan]                               # for `flexarm plan`: planned on the AIM model above
target = [0.5, 0.3]                  # rad, from [initial] theta at rest to rest
torque_limit = [1.0, 0.5]            # N m, hard
objective = "time"                   # "time" | "energy" (then move_time = ... s)
residual_vibration = 5e-5            # m, the largest tip deflection after the move, on the plant
plant_modes = 10                     # the plan is checked on a 10-mode link 2
'''


# --------------------------------------------------------------------------
# The page
# --------------------------------------------------------------------------


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _anchor(s: Section) -> str:
    """Unique HTML id of a section: ``arm-links-rigid``, ``input-pd``, ``top-level``."""
    if not s.name:
        return "top-level"
    kind = s.variant.split('"')[1] if '"' in s.variant else ""
    return s.name.replace(".", "-") + (f"-{kind}" if kind else "")


def _section_markdown(s: Section) -> list[str]:
    out = [f'<a id="{_anchor(s)}"></a>', "", f"## {s.title}", ""]
    if s.pending:
        out += [f"> **Being added.** The current parser does not accept this table yet "
                f"(`unknown table '{s.name}'`).", ""]
    out += [s.description, ""]
    if s.one_of:
        how = "exactly" if s.one_required else "at most"
        out += [f"Give {how} one of " + ", ".join(f"`{k}`" for k in s.one_of) + ".", ""]
    out += ["| key | type | unit | default | allowed | meaning |", "|---|---|---|---|---|---|"]
    for k in s.keys:
        meaning = k.description
        if k.applies_to:
            meaning += (" Methods: " if s.name == "reduction" else " Types: ") + ", ".join(
                f"`{t}`" for t in k.applies_to) + "."
        cells = [f"`{k.name}`", k.type, k.unit or "—", k.default_cell(), k.allowed_cell(), meaning]
        out.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    out.append("")
    if s is _SENSORS:
        out += ["### Sensor types", "", "| type | columns | unit | measures |", "|---|---|---|---|"]
        for t in SENSOR_TYPES:
            out.append(f"| `{t.name}` | {t.columns} | {t.unit} | {_cell(t.meaning)} |")
        out.append("")
    return out


def _code(text: str, lang: str = "") -> list[str]:
    return [f"```{lang}", text.rstrip("\n"), "```", ""]


def render_markdown() -> str:
    """The reference page of scenario files (the content of docs/scenario.md).

    Returns
    -------
    str
        Markdown: introduction, one table per section, the expression language, tables, an example.
    """
    out = [
        "# Scenario files",
        "",
        "<!-- Generated from src/flexarm/schema.py by `python -m flexarm.schema --write`; do not edit. -->",
        "",
        "A scenario file is a [TOML](https://toml.io) file that describes an arm, what drives it, its "
        "initial state and how to simulate it; `flexarm simulate SCENARIO.toml` runs it "
        "(`Scenario.from_toml` in Python). The files in `examples/` are scenario files.",
        "",
        "- Units are SI: m, kg, s, rad, N m for torques and moments, kg m^2 for inertias, N m^2 for EI.",
        "- Links and joints are numbered from 1 at the base; joint *i* drives link *i*.",
        "- A `float` key also takes a TOML integer (`length = 1`); booleans are never numbers; numbers "
        "must be finite.",
        "- Unknown tables and keys are refused, and every rejected value gives a one-line message that "
        "names the file, the table or link, the key and what is allowed.",
        "- \"required\" keys must be given; any other key may be left out and takes its default.",
        "",
        "Sections:",
        "",
    ]
    for s in SECTIONS:
        out.append(f"- [{s.title}](#{_anchor(s)})")
    out += [
        "- [Expression language](#expression-language)",
        "- [Torque and motion tables](#torque-and-motion-tables)",
        "- [Complete example](#complete-example)",
        "",
    ]
    for s in SECTIONS:
        out += _section_markdown(s)

    out += [
        "## Expression language",
        "",
        "Torques, PD targets and feed-forwards, prescribed angles and initial deflections may be given as "
        "strings: expressions of one variable, parsed safely (never passed to Python's `eval`).",
        "",
        "- Variable: `t`, the time in s; in `[initial] deflection` it is `x`, the position along the link "
        "in m, and `t` is refused.",
        "- Constants: " + ", ".join(f"`{c}`" for c in CONSTANTS) + ". Numbers: `2`, `0.5`, `.5`, `1e-3`.",
        "- Operators, loosest first: `+ -`; `* /`; unary `-` and `+`; `^` (same as `**`), right-associative "
        "and binding tighter than a unary minus on its left: `-t^2` is −(t²), `2^3^2` is 2⁹, `2^-1` is 0.5.",
        "- Parentheses group; implicit multiplication (`2t`, `2(t+1)`) is not supported: write `2*t`.",
        "- Invalid operations (`log` or `sqrt` of a negative number, division by zero) give nan or inf.",
        "- Prescribed motion uses the exact symbolic derivatives of the expressions.",
        "",
        "| function | value |",
        "|---|---|",
    ]
    out += [f"| `{call}` | {_cell(meaning)} |" for call, meaning in FUNCTION_DOCS]
    out += ["", "Examples:", "", "| expression | t | value |", "|---|---|---|"]
    out += [f"| `{text}` | {_num_text(t)} | {_num_text(v)} |" for text, t, v in EXPRESSION_EXAMPLES]
    out += [
        "",
        "## Torque and motion tables",
        "",
        "`[input] table` and `[input.prescribed] table` name CSV files (relative paths are taken from the "
        "scenario file's folder). The header is `t, tau_1, ..., tau_n` (torques, N m) or "
        "`t, theta_1, ..., theta_n` (angles, rad), with one column per joint, in any letter case; blank "
        "lines and lines starting with `#` are skipped. The table needs at least 2 data rows, finite values "
        "and increasing finite times: strictly for angles, while a torque table may give a time twice, a step "
        "there.",
        "",
        "- **Torques** are interpolated linearly between rows. Before the first time they are the first "
        "row's values, and **past the end of the table they are held at the last row's values** (not "
        "zero): end a pulse with a row of zeros.",
        "- **Prescribed angles** are interpolated by a natural cubic spline, whose derivatives give the "
        "rates and accelerations. Outside the table the angles are held at the end values, with zero rate "
        "and acceleration.",
        "",
        "`torque.csv`:",
        "",
    ]
    out += _code(EXAMPLE_FILES["torque.csv"], "csv")
    out += ["gives", "", "| t (s) | tau_1 (N m) | tau_2 (N m) |", "|---|---|---|"]
    out += [f"| {_num_text(t)} | {_num_text(v[0])} | {_num_text(v[1])} |" for t, v in TORQUE_TABLE_CLAIMS]
    out += ["", "`motion.csv`:", ""]
    out += _code(EXAMPLE_FILES["motion.csv"], "csv")
    out += ["gives", "", "| t (s) | theta (rad) | omega (rad/s) | alpha (rad/s^2) |", "|---|---|---|---|"]
    out += [f"| {_num_text(t)} | {', '.join(map(_num_text, th))} | {', '.join(map(_num_text, om))} | "
            f"{', '.join(map(_num_text, al))} |" for t, th, om, al in MOTION_TABLE_CLAIMS]
    out += [
        "",
        "## Complete example",
        "",
        "Every section, with the alternatives of `[input]` as comments:",
        "",
    ]
    out += _code(EXAMPLE_TOML, "toml")
    return "\n".join(out).rstrip("\n") + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Print the page, or write it with ``--write [PATH]`` (default docs/scenario.md)."""
    parser = argparse.ArgumentParser(prog="python -m flexarm.schema", description=__doc__.splitlines()[0])
    parser.add_argument("--write", nargs="?", const=str(DOC_PATH), default=None, metavar="PATH",
                        help=f"write the page to PATH (default {DOC_PATH})")
    args = parser.parse_args(argv)
    text = render_markdown()
    if args.write is None:
        sys.stdout.write(text)
    else:
        Path(args.write).write_text(text, encoding="utf-8")
        print(f"wrote {args.write}", file=sys.stderr)
    return 0


def parameter_unit(name: str) -> str:
    """The unit of a parameter (a sweep's, a fit's) from the registry: ``link2.EI`` → N m^2,
    ``initial.theta_2`` → rad."""
    if name.startswith("initial.theta_"):
        return "rad"
    if name == "arm.gravity":
        return section("arm").key("gravity").unit
    field = name.split(".", 1)[-1]
    for variant in ("flexible", "rigid"):
        try:
            return section("arm.links", variant).key(field).unit
        except (KeyError, ValueError, StopIteration):
            continue
    return ""


if __name__ == "__main__":
    raise SystemExit(main())

