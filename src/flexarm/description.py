"""Arm description: immutable, validated data for a planar flexible-link arm.

A planar serial arm has ``n >= 1`` revolute joints, each driving one link.
A link is either a :class:`RigidLink` or a :class:`FlexibleLink` (an
Euler-Bernoulli beam discretised with assumed modes).  The :class:`Arm`
collects the links and a few global options.

Descriptions are built in Python or read from the ``[arm]`` table of a TOML
file (:meth:`Arm.from_toml`); both paths apply the same validation rules and
every rejected value raises a :class:`DescriptionError` with a one-line
message naming the link, the field, the value and what is allowed, e.g.::

    arm.toml:14: link 2 (flexible): field 'EI' = -3.0 is not allowed; expected a finite number > 0 (N m^2)

TOML layout (keys are the dataclass field names, ``type`` selects the class)::

    [arm]
    gravity = 0.0
    geometric_stiffening = true
    tip_slope_coupling = true

    [[arm.links]]
    type = "rigid"
    length = 0.33
    inertia = 0.0812
    tip_mass = 0.721

    [[arm.links]]
    type = "flexible"
    length = 0.30
    mass_per_length = 0.4865
    EI = 26.055
    modes = 3
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

from .schema import BEAM_KINEMATICS, MAX_MODES, MODE_SHAPES, did_you_mean

__all__ = [
    "Arm",
    "DescriptionError",
    "FlexibleLink",
    "Link",
    "MAX_MODES",
    "MODE_SHAPES",
    "BEAM_KINEMATICS",
    "RigidLink",
    "load_toml",
]

# MAX_MODES (assumed modes per flexible link), MODE_SHAPES (values of FlexibleLink.mode_shapes) and
# BEAM_KINEMATICS (values of Arm.beam_kinematics, docs/derivation.md "Exact beam kinematics") come from the
# registry flexarm.schema.

# Relative slack of the parallel-axis check, so that an inertia typed as the
# rounded value of mass*com**2 is not rejected for the last bit.
_PARALLEL_AXIS_RTOL = 1e-9


# --------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------


class DescriptionError(ValueError):
    """Invalid arm description (one-line message).

    Parameters
    ----------
    body : str
        The message without its location prefix.
    field : str, optional
        Name of the offending field (used to find the line in a TOML file).
    link : int, optional
        0-based index of the offending link, when known.
    kind : str, optional
        Link type (``"rigid"``/``"flexible"``), when known.
    scope : str, optional
        Prefix for errors that are not about a link (e.g. ``"arm"``).
    location : str, optional
        Source prefix such as ``"path"`` or ``"path:12"``.

    Notes
    -----
    ``str(err)`` is ``"<location>: <link or scope prefix>: <body>"`` with the
    absent parts left out, e.g. ``"link 2 (flexible): field 'EI' = ..."``.
    """

    def __init__(
        self,
        body: str,
        *,
        field: str | None = None,
        link: int | None = None,
        kind: str | None = None,
        scope: str | None = None,
        location: str | None = None,
    ) -> None:
        self.body = body
        self.field = field
        self.link = link
        self.kind = kind
        self.scope = scope
        self.location = location
        super().__init__(self._compose())

    def _compose(self) -> str:
        if self.link is not None:
            who = f"link {self.link + 1}" + (f" ({self.kind})" if self.kind else "")
        elif self.kind is not None:
            who = f"{self.kind} link"
        else:
            who = self.scope
        msg = f"{who}: {self.body}" if who else self.body
        if self.location:
            msg = f"{self.location}: {msg}"
        return msg.replace("\n", " ")

    def with_context(self, **changes: Any) -> DescriptionError:
        """Return a copy with some of ``link``, ``kind``, ``scope``, ``location`` changed."""
        attrs = dict(
            field=self.field,
            link=self.link,
            kind=self.kind,
            scope=self.scope,
            location=self.location,
        )
        attrs.update(changes)
        return DescriptionError(self.body, **attrs)


def _show(value: Any) -> str:
    """One-line, bounded ``repr`` of a user value."""
    text = repr(value)
    if isinstance(value, list | tuple) and len(text) > 80:
        text = text[:76].rstrip(", ") + (", ...]" if isinstance(value, list) else ", ...)")
    elif len(text) > 80:
        text = text[:77] + "..."
    return text


def _bad(name: str, value: Any, expected: str, *, kind: str | None = None) -> DescriptionError:
    return DescriptionError(
        f"field {name!r} = {_show(value)} is not allowed; {expected}", field=name, kind=kind
    )


# --------------------------------------------------------------------------
# Field checks
# --------------------------------------------------------------------------


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _number(
    name: str,
    value: Any,
    *,
    minimum: float | None = None,
    strict: bool = False,
    unit: str = "",
    kind: str | None = None,
) -> float:
    """Check a finite real number with an optional lower bound; return a ``float``."""
    if minimum is None:
        expected = "expected a finite number"
    else:
        expected = f"expected a finite number {'>' if strict else '>='} {minimum:g}"
    if unit:
        expected += f" ({unit})"
    if not _is_number(value):
        raise _bad(name, value, expected, kind=kind)
    x = float(value)
    if not math.isfinite(x):
        raise _bad(name, value, expected, kind=kind)
    if minimum is not None and (x <= minimum if strict else x < minimum):
        raise _bad(name, value, expected, kind=kind)
    return x


def _flag(name: str, value: Any, *, kind: str | None = None) -> bool:
    if not isinstance(value, bool):
        raise _bad(name, value, "expected true or false", kind=kind)
    return value


def _modes(name: str, value: Any, *, kind: str | None = None) -> int:
    expected = f"expected an integer from 1 to {MAX_MODES}"
    if not _is_number(value):
        raise _bad(name, value, expected, kind=kind)
    if isinstance(value, numbers.Integral):
        n = int(value)
    else:
        x = float(value)
        if not (math.isfinite(x) and x.is_integer()):
            raise _bad(name, value, expected, kind=kind)
        n = int(x)
    if not 1 <= n <= MAX_MODES:
        raise _bad(name, value, expected, kind=kind)
    return n


# --------------------------------------------------------------------------
# Links
# --------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class RigidLink:
    """Rigid link driven by a revolute joint at its proximal end.

    Parameters
    ----------
    length : float
        Joint-to-joint length (m), > 0.
    mass : float
        Link mass (kg), >= 0.
    inertia : float, optional
        Inertia about the proximal joint (kg m^2), >= ``mass*com**2``
        (parallel-axis theorem).  ``None`` gives ``mass*com**2`` (point mass).
    com : float, optional
        Distance of the centre of mass from the joint (m), finite.
        ``None`` gives ``length/2``.
    hub_inertia : float
        Rotor inertia at the proximal joint, turning with the link (kg m^2), >= 0.
    tip_mass : float
        Body at the distal end, e.g. the next joint's motor or a payload (kg), >= 0.
    tip_inertia : float
        That body's inertia about its own centre, located at the tip (kg m^2), >= 0.
    joint_damping : float
        Viscous friction of the proximal joint (N m s/rad), >= 0: a torque −joint_damping·θ̇.

    Notes
    -----
    After construction ``inertia`` and ``com`` are resolved and every number is
    a Python ``float``.
    """

    length: float
    mass: float = 0.0
    inertia: float | None = None
    com: float | None = None
    hub_inertia: float = 0.0
    tip_mass: float = 0.0
    tip_inertia: float = 0.0
    joint_damping: float = 0.0
    kind: ClassVar[str] = "rigid"

    def __post_init__(self) -> None:
        k = self.kind
        set_ = object.__setattr__
        length = _number("length", self.length, minimum=0.0, strict=True, unit="m", kind=k)
        mass = _number("mass", self.mass, minimum=0.0, unit="kg", kind=k)
        com = length / 2.0 if self.com is None else _number("com", self.com, unit="m", kind=k)
        point = mass * com**2
        if self.inertia is None:
            inertia = point
        else:
            inertia = _number("inertia", self.inertia, minimum=0.0, unit="kg m^2", kind=k)
            if inertia < point * (1.0 - _PARALLEL_AXIS_RTOL):
                raise _bad(
                    "inertia",
                    self.inertia,
                    "parallel-axis theorem: inertia about the joint >= "
                    f"mass*com^2 = {point:.6g} (kg m^2)",
                    kind=k,
                )
        set_(self, "length", length)
        set_(self, "mass", mass)
        set_(self, "com", com)
        set_(self, "inertia", inertia)
        for name in ("hub_inertia", "tip_mass", "tip_inertia", "joint_damping"):
            unit = {"tip_mass": "kg", "joint_damping": "N m s/rad"}.get(name, "kg m^2")
            set_(self, name, _number(name, getattr(self, name), minimum=0.0, unit=unit, kind=k))


@dataclass(frozen=True, kw_only=True)
class FlexibleLink:
    """Uniform Euler-Bernoulli beam link, discretised with assumed modes.

    Parameters
    ----------
    length : float
        Beam length (m), > 0.
    mass_per_length : float
        Linear density (kg/m), > 0.
    EI : float
        Flexural rigidity (N m^2), > 0.
    modes : int
        Number of assumed modes, 1..40 (an integral float such as ``3.0`` is accepted).
    mode_shapes : str
        Assumed-mode family: one of :data:`MODE_SHAPES`.
    kelvin_voigt : float
        Kelvin-Voigt coefficient ``c`` (s), >= 0; modal damping ``D = c*K``.
    damping_ratio : float or sequence of float, optional
        Modal damping ratios in [0, 1): one number for all modes or exactly
        ``modes`` numbers.  Stored as a tuple of length ``modes`` (or ``None``).
    hub_inertia : float
        Rotor inertia at the proximal joint (kg m^2), >= 0.
    tip_mass : float
        Body at the distal end (kg), >= 0.
    tip_inertia : float
        That body's inertia about its own centre (kg m^2), >= 0.
    joint_damping : float
        Viscous friction of the proximal joint (N m s/rad), >= 0: a torque −joint_damping·θ̇.
    """

    length: float
    mass_per_length: float
    EI: float
    modes: int
    mode_shapes: str = "clamped-mass"
    kelvin_voigt: float = 0.0
    damping_ratio: tuple[float, ...] | None = None
    hub_inertia: float = 0.0
    tip_mass: float = 0.0
    tip_inertia: float = 0.0
    joint_damping: float = 0.0
    kind: ClassVar[str] = "flexible"

    def __post_init__(self) -> None:
        k = self.kind
        set_ = object.__setattr__
        set_(self, "length", _number("length", self.length, minimum=0.0, strict=True, unit="m", kind=k))
        set_(
            self,
            "mass_per_length",
            _number("mass_per_length", self.mass_per_length, minimum=0.0, strict=True, unit="kg/m", kind=k),
        )
        set_(self, "EI", _number("EI", self.EI, minimum=0.0, strict=True, unit="N m^2", kind=k))
        n = _modes("modes", self.modes, kind=k)
        set_(self, "modes", n)
        if not (isinstance(self.mode_shapes, str) and self.mode_shapes in MODE_SHAPES):
            allowed = ", ".join(repr(s) for s in MODE_SHAPES)
            raise _bad("mode_shapes", self.mode_shapes, f"expected one of {allowed}", kind=k)
        set_(self, "kelvin_voigt", _number("kelvin_voigt", self.kelvin_voigt, minimum=0.0, unit="s", kind=k))
        set_(self, "damping_ratio", _damping(self.damping_ratio, n, kind=k))
        for name in ("hub_inertia", "tip_mass", "tip_inertia", "joint_damping"):
            unit = {"tip_mass": "kg", "joint_damping": "N m s/rad"}.get(name, "kg m^2")
            set_(self, name, _number(name, getattr(self, name), minimum=0.0, unit=unit, kind=k))

    @property
    def mass(self) -> float:
        """Beam mass ``mass_per_length*length`` (kg), excluding hub and tip bodies."""
        return self.mass_per_length * self.length


def _damping(value: Any, n: int, *, kind: str | None) -> tuple[float, ...] | None:
    expected = f"expected a number in [0, 1) or a list of exactly {n} numbers in [0, 1)"
    if value is None:
        return None
    if _is_number(value):
        items: list[Any] = [value] * n
    elif (isinstance(value, Sequence) and not isinstance(value, str | bytes)) or (
        hasattr(value, "__array__") and getattr(value, "ndim", None) == 1
    ):
        items = list(value)
        if len(items) != n:
            raise _bad("damping_ratio", value, expected, kind=kind)
    else:
        raise _bad("damping_ratio", value, expected, kind=kind)
    out = []
    for z in items:
        if not _is_number(z) or not (0.0 <= float(z) < 1.0):  # NaN fails the range test
            raise _bad("damping_ratio", value, expected, kind=kind)
        out.append(float(z))
    return tuple(out)


Link = RigidLink | FlexibleLink

_LINK_CLASSES: dict[str, type[RigidLink] | type[FlexibleLink]] = {
    "rigid": RigidLink,
    "flexible": FlexibleLink,
}


def _field_names(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))


def _required(cls: type) -> tuple[str, ...]:
    return tuple(
        f.name
        for f in dataclasses.fields(cls)
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    )


_REQUIRED_HINT = {
    "length": "expected a finite number > 0 (m)",
    "mass_per_length": "expected a finite number > 0 (kg/m)",
    "EI": "expected a finite number > 0 (N m^2)",
    "modes": f"expected an integer from 1 to {MAX_MODES}",
}


def _link_to_dict(link: Link) -> dict[str, Any]:
    out: dict[str, Any] = {"type": link.kind}
    for name in _field_names(type(link)):
        value = getattr(link, name)
        if value is None:  # TOML has no null: leave the key out
            continue
        out[name] = list(value) if isinstance(value, tuple) else value
    return out


def _link_from_dict(data: Any, index: int) -> Link:
    """Build link ``index`` (0-based) from a TOML-like table."""
    if not isinstance(data, Mapping):
        raise DescriptionError(
            f"expected a table with a 'type' key, got {_show(data)}", link=index
        )
    if "type" not in data:
        raise DescriptionError(
            "missing required field 'type'; expected one of 'rigid', 'flexible'",
            field=None,
            link=index,
        )
    kind = data["type"]
    if not (isinstance(kind, str) and kind in _LINK_CLASSES):
        raise _bad("type", kind, "expected one of 'rigid', 'flexible'").with_context(link=index)
    cls = _LINK_CLASSES[kind]
    names = _field_names(cls)
    unknown = [key for key in data if key != "type" and key not in names]
    if unknown:
        label = "field" if len(unknown) == 1 else "fields"
        raise DescriptionError(
            f"unknown {label} {', '.join(repr(str(u)) for u in unknown)}{did_you_mean(str(unknown[0]), names)}; "
            f"allowed fields: type, {', '.join(names)}",
            field=str(unknown[0]),
            link=index,
            kind=kind,
        )
    for name in _required(cls):
        if name not in data:
            raise DescriptionError(
                f"missing required field {name!r}; {_REQUIRED_HINT[name]}",
                link=index,
                kind=kind,
            )
    kwargs = {key: value for key, value in data.items() if key != "type"}
    try:
        return cls(**kwargs)
    except DescriptionError as err:
        raise err.with_context(link=index, kind=kind) from None


# --------------------------------------------------------------------------
# Arm
# --------------------------------------------------------------------------

_ARM_KEYS: tuple[str, ...] = ("links", "gravity", "geometric_stiffening", "tip_slope_coupling", "beam_kinematics")


@dataclass(frozen=True, kw_only=True)
class Arm:
    """Planar serial arm: link ``i`` is driven by revolute joint ``i``.

    Parameters
    ----------
    links : sequence of RigidLink or FlexibleLink
        At least one link, base to tip; stored as a tuple.
    gravity : float
        Gravity magnitude (m/s^2), >= 0, acting along -y of the base frame.
    geometric_stiffening : bool
        Include the centrifugal (geometric) stiffening of flexible links.
    tip_slope_coupling : bool
        Let the elastic slope at a link's tip rotate the next link's base.
    beam_kinematics : str
        Centreline of a flexible link, one of :data:`BEAM_KINEMATICS`: ``"second-order"`` (transverse
        w = φ·e and foreshortening u = −½∫w'²) or ``"exact"`` (slope angle ψ = φ'·e, centreline
        ∫(cos ψ, sin ψ)), for large deflections. ``"exact"`` needs ``geometric_stiffening``.
    """

    links: tuple[Link, ...]
    gravity: float = 0.0
    geometric_stiffening: bool = True
    tip_slope_coupling: bool = True
    beam_kinematics: str = "second-order"

    def __post_init__(self) -> None:
        links = self.links
        if isinstance(links, Sequence) and not isinstance(links, str | bytes):
            links = tuple(links)
        else:
            raise _bad("links", links, "expected a non-empty list of links").with_context(scope="arm")
        if not links:
            raise _bad("links", self.links, "expected at least one link").with_context(scope="arm")
        for i, link in enumerate(links):
            if not isinstance(link, RigidLink | FlexibleLink):
                raise DescriptionError(
                    f"expected a RigidLink or FlexibleLink, got {type(link).__name__} {_show(link)}",
                    link=i,
                )
        object.__setattr__(self, "links", links)
        object.__setattr__(self, "gravity", _arm_number("gravity", self.gravity))
        for name in ("geometric_stiffening", "tip_slope_coupling"):
            try:
                _flag(name, getattr(self, name))
            except DescriptionError as err:
                raise err.with_context(scope="arm") from None
        if not (isinstance(self.beam_kinematics, str) and self.beam_kinematics in BEAM_KINEMATICS):
            allowed = ", ".join(repr(s) for s in BEAM_KINEMATICS)
            raise _bad("beam_kinematics", self.beam_kinematics, f"expected one of {allowed}").with_context(scope="arm")
        if self.beam_kinematics == "exact" and not self.geometric_stiffening:
            raise _bad("beam_kinematics", self.beam_kinematics,
                       "the exact centreline includes the foreshortening; it needs geometric_stiffening = true "
                       "(geometric_stiffening = false is the linear beam)").with_context(scope="arm")
        carried = False  # (whether a link beyond the joint has mass or inertia)
        for i in reversed(range(len(links))):
            link = links[i]
            own = isinstance(link, FlexibleLink) or any(
                v > 0.0 for v in (link.inertia, link.hub_inertia, link.tip_mass, link.tip_inertia))
            if not (own or carried):
                raise DescriptionError(
                    "its joint turns no inertia: inertia, hub_inertia, tip_mass and tip_inertia are all 0 and no "
                    "link beyond it has mass, so the mass matrix is singular; give an inertia about the joint "
                    "(kg m^2), a mass off the joint (mass and com) or a tip_mass (kg)",
                    field="inertia", link=i, kind="rigid")
            carried = carried or own or link.mass > 0.0

    # ---- derived ---------------------------------------------------------

    @property
    def centreline(self) -> str:
        """The beam geometry in effect: ``"linear"`` (no stiffening), ``"second-order"`` or ``"exact"``."""
        return self.beam_kinematics if self.geometric_stiffening else "linear"

    @property
    def n_links(self) -> int:
        """Number of links (= number of joints)."""
        return len(self.links)

    @property
    def flexible_indices(self) -> tuple[int, ...]:
        """0-based indices of the flexible links."""
        return tuple(i for i, link in enumerate(self.links) if isinstance(link, FlexibleLink))

    # ---- copies ----------------------------------------------------------

    def with_modes(self, n: int) -> Arm:
        """Copy with every flexible link's ``modes`` set to ``n``.

        A per-mode ``damping_ratio`` is carried over when all its entries are
        equal (that value is used for the ``n`` modes); distinct entries
        cannot be re-sized and raise :class:`DescriptionError`.
        """
        try:
            n = _modes("modes", n)
        except DescriptionError as err:
            raise err.with_context(scope="with_modes") from None
        links: list[Link] = []
        for i, link in enumerate(self.links):
            if isinstance(link, FlexibleLink):
                zeta = link.damping_ratio
                if zeta is not None:
                    if any(z != zeta[0] for z in zeta):
                        raise DescriptionError(
                            f"cannot change 'modes' to {n}: field 'damping_ratio' = "
                            f"{_show(list(zeta))} has distinct per-mode values; set it explicitly",
                            field="damping_ratio",
                            link=i,
                            kind=link.kind,
                        )
                    zeta = zeta[0]
                link = dataclasses.replace(link, modes=n, damping_ratio=zeta)
            links.append(link)
        return dataclasses.replace(self, links=tuple(links))

    def rigid(self) -> Arm:
        """The same arm with every flexible link made rigid: a uniform bar of the beam's length and mass
        (centre of mass at L/2, inertia ρL³/3 about its joint), with its hub, tip body and joint friction.

        It is the flexible arm's undeformed rigid body: its mass matrix is the flexible model's joint block
        at zero deflection (the rigid-arm bound of ``flexarm plan``).
        """
        links: list[Link] = []
        for link in self.links:
            if isinstance(link, FlexibleLink):
                m, L = link.mass_per_length * link.length, link.length
                link = RigidLink(length=L, mass=m, com=L / 2.0, inertia=m * L * L / 3.0,
                                 hub_inertia=link.hub_inertia, tip_mass=link.tip_mass, tip_inertia=link.tip_inertia,
                                 joint_damping=link.joint_damping)
            links.append(link)
        return dataclasses.replace(self, links=tuple(links))

    def replace(self, **changes: Any) -> Arm:
        """Copy with some fields changed (``links``, ``gravity``, ...); validated."""
        unknown = [k for k in changes if k not in _ARM_KEYS]
        if unknown:
            raise DescriptionError(
                f"unknown field {unknown[0]!r}{did_you_mean(unknown[0], _ARM_KEYS)}; allowed fields: "
                f"{', '.join(_ARM_KEYS)}",
                field=unknown[0],
                scope="arm",
            )
        return dataclasses.replace(self, **changes)

    # ---- dict / TOML -----------------------------------------------------

    def _link_text(self, i: int) -> str:
        ln = self.links[i]
        if isinstance(ln, FlexibleLink):
            text = f"flexible L = {ln.length:g} m, EI = {ln.EI:g} N m², {ln.modes} modes"
        else:
            text = f"rigid L = {ln.length:g} m"
        return text + (f", tip {ln.tip_mass:g} kg" if ln.tip_mass else "")

    def __repr__(self) -> str:
        links = "; ".join(self._link_text(i) for i in range(self.n_links))
        return f"Arm({self.n_links} link{'s' if self.n_links != 1 else ''}: {links}; gravity {self.gravity:g} m/s²)"

    def _repr_html_(self) -> str:
        from .display import html_table

        rows = []
        for i, ln in enumerate(self.links):
            flex = isinstance(ln, FlexibleLink)
            rows.append([i + 1, "flexible" if flex else "rigid", ln.length, ln.EI if flex else "—",
                         ln.modes if flex else "—", ln.tip_mass, ln.joint_damping])
        return html_table(f"Arm: {self.n_links} links, gravity {self.gravity:g} m/s², kinematics "
                          f"{self.beam_kinematics}", rows,
                          ["link", "type", "L (m)", "EI (N m²)", "modes", "tip mass (kg)", "joint damping (N m s/rad)"])

    def to_dict(self) -> dict[str, Any]:
        """Content of the ``[arm]`` table; ``Arm.from_dict(arm.to_dict()) == arm``.

        Every field is written with its resolved value; ``None`` values are
        left out (TOML has no null) and tuples become lists.
        """
        return {
            "gravity": self.gravity,
            "geometric_stiffening": self.geometric_stiffening,
            "tip_slope_coupling": self.tip_slope_coupling,
            "beam_kinematics": self.beam_kinematics,
            "links": [_link_to_dict(link) for link in self.links],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str | None = None) -> Arm:
        """Build an arm from the content of an ``[arm]`` table.

        Parameters
        ----------
        data : mapping
            Keys ``links`` (list of link tables, each with ``type``),
            ``gravity``, ``geometric_stiffening``, ``tip_slope_coupling``.
        source : str, optional
            Prefix for error messages (e.g. a file name).
        """
        try:
            return cls._from_dict(data)
        except DescriptionError as err:
            if source is None:
                raise
            raise err.with_context(location=source) from None

    @classmethod
    def _from_dict(cls, data: Any) -> Arm:
        if not isinstance(data, Mapping):
            raise DescriptionError(f"expected a table, got {_show(data)}", scope="arm")
        unknown = [key for key in data if key not in _ARM_KEYS]
        if unknown:
            label = "field" if len(unknown) == 1 else "fields"
            raise DescriptionError(
                f"unknown {label} {', '.join(repr(str(u)) for u in unknown)}"
                f"{did_you_mean(str(unknown[0]), _ARM_KEYS)}; allowed fields: {', '.join(_ARM_KEYS)}",
                field=str(unknown[0]),
                scope="arm",
            )
        if "links" not in data:
            raise DescriptionError(
                "missing required field 'links'; expected at least one [[arm.links]] table",
                scope="arm",
            )
        raw = data["links"]
        if not isinstance(raw, list | tuple) or not raw:
            raise _bad("links", raw, "expected at least one [[arm.links]] table").with_context(scope="arm")
        links = tuple(_link_from_dict(item, i) for i, item in enumerate(raw))
        options = {key: data[key] for key in _ARM_KEYS[1:] if key in data}
        return cls(links=links, **options)

    @classmethod
    def from_toml(cls, path: str | os.PathLike[str]) -> Arm:
        """Read the ``[arm]`` table of a TOML file; other tables are ignored.

        Errors are prefixed with ``path:line:`` pointing at the offending key.
        """
        data, text = _read_toml(path)
        if "arm" not in data:
            raise DescriptionError(
                "no [arm] table; an arm description needs an [arm] table "
                "with at least one [[arm.links]] table",
                location=str(path),
            )
        arm = data["arm"]
        if not isinstance(arm, dict):
            line = _find_key_line(text.splitlines(), 0, "arm")
            raise DescriptionError(
                f"'arm' must be a table, got {_show(arm)}",
                location=f"{path}:{line}" if line else str(path),
            )
        try:
            return cls._from_dict(arm)
        except DescriptionError as err:
            line = _error_line(text, err)
            raise err.with_context(location=f"{path}:{line}" if line else str(path)) from None


def _arm_number(name: str, value: Any) -> float:
    try:
        return _number(name, value, minimum=0.0, unit="m/s^2")
    except DescriptionError as err:
        raise err.with_context(scope="arm") from None


# --------------------------------------------------------------------------
# TOML reading and line lookup
# --------------------------------------------------------------------------

_TOML_LINE = re.compile(r"at line (\d+)")
_HEADER = re.compile(r"^\s*\[\[?\s*[A-Za-z0-9_\-\"'. ]+\s*\]\]?\s*(#.*)?$")


def _read_toml(path: str | os.PathLike[str]) -> tuple[dict[str, Any], str]:
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except FileNotFoundError:
        raise DescriptionError("no such file", location=str(path)) from None
    except OSError as exc:
        raise DescriptionError(f"cannot read file: {exc.strerror or exc}", location=str(path)) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DescriptionError(f"invalid TOML: not UTF-8 text ({exc.reason})", location=str(path)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc).splitlines()[0] if str(exc) else "parse error"
        match = _TOML_LINE.search(msg)
        location = f"{path}:{match.group(1)}" if match else str(path)
        raise DescriptionError(f"invalid TOML: {msg}", location=location) from None
    return data, text


def load_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Parse a TOML file with :mod:`tomllib`.

    Raises
    ------
    DescriptionError
        ``"path: no such file"`` or ``"path:LINE: invalid TOML: <message>"``.
    """
    return _read_toml(path)[0]


def _block_end(lines: list[str], start: int) -> int:
    """Index one past the last line of the table whose header is ``lines[start]``."""
    for j in range(start + 1, len(lines)):
        if _HEADER.match(lines[j]):
            return j
    return len(lines)


def toml_line(text: str, table: str, key: str | None = None, index: int = 0) -> int | None:
    """1-based line of ``key =`` in the ``index``-th ``[table]`` or ``[[table]]`` of a TOML file's ``text``, else of
    that table's header (None when the file has no such table)."""
    name = r"\s*\.\s*".join(re.escape(part) for part in table.split("."))
    pattern = re.compile(r"^\s*\[\[?\s*" + name + r"\s*\]\]?\s*(#.*)?$")
    lines = text.splitlines()
    headers = [j for j, s in enumerate(lines) if pattern.match(s)]
    if index >= len(headers):
        return None
    h = headers[index]
    found = _find_key_line(lines, h + 1, key, _block_end(lines, h)) if key else None
    return found or h + 1


def _find_key_line(lines: list[str], start: int, key: str, stop: int | None = None) -> int | None:
    """1-based line of the first ``key =`` in ``lines[start:stop]``."""
    pattern = re.compile(r"^\s*(?:" + re.escape(key) + r"|\"" + re.escape(key) + r"\"|'" + re.escape(key) + r"')\s*=")
    for j in range(start, len(lines) if stop is None else stop):
        if pattern.match(lines[j]):
            return j + 1
    return None


def _error_line(text: str, err: DescriptionError) -> int | None:
    """Line of the key an error is about (see :meth:`Arm.from_toml`)."""
    if err.link is not None:  # its [[arm.links]] entry, else (links written inline, links = [...]) the 'links' key
        return toml_line(text, "arm.links", err.field, err.link) or toml_line(text, "arm", "links")
    return toml_line(text, "arm", err.field) or toml_line(text, "arm.links")
