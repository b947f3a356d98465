"""The arm rebuilt in Exudyn (nonlinear ANCF finite elements), and its comparison with flexarm.

The peer model is built from the same :class:`~flexarm.description.Arm` but shares no equations with
flexarm:

- a rigid link is one ``ObjectRigidBody2D`` whose node sits on its proximal joint, carrying the
  link, its hub (rotor) inertia and its tip body (mass, first moment and inertia about the joint);
- a flexible link is a hub body (``hub_inertia``, no mass) at its joint, a chain of ``n_elements``
  ``ObjectANCFCable2D`` elements (``NodePoint2DSlope1`` nodes, bending stiffness EI, axial
  stiffness EA, bending damping c·EI for Kelvin–Voigt c) clamped in position AND slope to the hub
  (``ObjectJointGeneric`` fixing x, y and the rotation), and, when it has a tip body or carries a
  next link, a tip body clamped the same way to the cable's end;
- joint i is an ``ObjectJointRevolute2D`` between the distal body of link i−1 (or ground) and the
  base body of link i; its torque τi is a pair of equal and opposite ``LoadTorqueVector``; its
  viscous friction b is an ``ObjectConnectorCoordinateSpringDamper`` on the two rotation
  coordinates (torque −b·θ̇ᵢ on the relative rate); gravity is ``LoadMassProportional`` along −y;
- the equations are integrated with Exudyn's generalized-α (index-3 constraints) at a fixed step.

Joint angles are read as in flexarm (``docs/conventions.md``): θᵢ = angle of link i's hub frame
minus the angle of the distal frame of link i−1 (for a flexible link, the clamped tip body, i.e.
the cable's tangent at the tip). The tip deflection of a flexible link is the component of
(tip − root) perpendicular to its hub frame. The peer is geometrically exact: it includes
foreshortening, large rotations of the cross-sections and axial stretching; flexarm's
``geometric_stiffening = false`` has no counterpart here (the peer always has the stiffening). Its
geometry is that of flexarm's ``beam_kinematics = "exact"`` (inextensible but for EA); flexarm's
second-order beam agrees with it to second order in |w|/L.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..description import Arm, FlexibleLink, RigidLink

__all__ = [
    "DEFAULT_EA_OVER_EI",
    "EXAMPLE_AXIAL_STIFFNESS",
    "axial_stiffness_for",
    "convergence_markdown",
    "flexarm_runner",
    "PeerResult",
    "Comparison",
    "peer_simulate",
    "peer_from_scenario",
    "compare",
    "compare_scenario",
    "convergence_study",
    "rms_max",
    "plot_comparison",
    "write_comparison_csv",
]

#: EA/EI (1/m²) used when no axial stiffness is given: 12/h² of a rectangular bar of depth
#: h ≈ 11 mm; the arms of the examples have 12/h² from 5.3e4 to 3.3e5 (``docs/validation.md``).
DEFAULT_EA_OVER_EI = 1.0e5

#: EA (N) of the example arms whose scenario files give the bar's cross-section (scenario name ->
#: {flexible link (1-based): EA}); used by :func:`axial_stiffness_for` before the EA/EI default.
EXAMPLE_AXIAL_STIFFNESS: dict[str, dict[int, float]] = {
    # seed 000: 300 x 20 x 15 mm bar bending about its 15 mm side: EA/EI = A/I = 12/h^2, h = 15 mm
    "seed000_constant_torque": {2: 26.055 * 12.0 / 0.015**2},
    "seed000_pulse": {2: 26.055 * 12.0 / 0.015**2},
    "seed000_pulse_short": {2: 26.055 * 12.0 / 0.015**2},
    "seed000_constant_torque_damped": {2: 26.055 * 12.0 / 0.015**2},
    # seed 002: aluminium bars 40 x 10 mm and 25 x 6 mm, E = 70 GPa
    "seed002_forward": {1: 70e9 * 0.04 * 0.01, 2: 70e9 * 0.025 * 0.006},
    "seed002_two_flexible": {1: 70e9 * 0.04 * 0.01, 2: 70e9 * 0.025 * 0.006},
    # spinning strip 40 x 3 mm, E = 70 GPa
    "spinning_beam": {1: 70e9 * 0.04 * 0.003},
    # large deflections: aluminium strips (E = 70 GPa, 2700 kg/m^3) with the links' rho and EI, A = rho/2700,
    # I = EI/E: De Luca's links (0.2 kg/m, 1 N m^2) are 48.7 x 1.52 mm, the pendulum (0.3 kg/m, 2.55 N m^2)
    # 54.2 x 2.05 mm; EA/EI = A/I = 5.2e6 and 3.0e6 1/m^2, beside which the default 1e5 is 2e-4 of range
    # too compliant for the bang-bang case (docs/validation.md, "Large deflections")
    "deluca_bang_bang": {1: 70e9 * 0.2 / 2700, 2: 70e9 * 0.2 / 2700},
    "flexible_pendulum": {1: 70e9 * 0.3 / 2700},
}


def axial_stiffness_for(scenario) -> dict[int, float] | None:
    """EA per flexible link for a scenario: the documented bar of an example, else None (default ratio)."""
    known = EXAMPLE_AXIAL_STIFFNESS.get(getattr(scenario, "name", ""))
    flex = [i + 1 for i in scenario.arm.flexible_indices]
    if known is None or sorted(known) != flex:
        return None
    return dict(known)


#: Spectral radius ρ∞ of generalized-α: close to 1 for little numerical damping (0.9 is the
#: Exudyn default); docs/validation.md measures the effect of 0.8 … 1.
DEFAULT_SPECTRAL_RADIUS = 0.95

#: Newton tolerances of each generalized-α step. Exudyn's defaults (1e-8 relative, 1e-10 absolute)
#: sit on the round-off floor of the stiff axial (EA) terms and fail at 16–32 elements; a residual of
#: 1e-6 (N, N m) moves the tip by ~1e-11 m here (checked: the same tip deflection to 1e-12 m).
NEWTON_RTOL = 1e-7
#: Sparse linear solver (Eigen) for the Newton steps: same result as the dense one, faster from
#: ~16 elements on.
SPARSE = True
NEWTON_ATOL = 1e-6


def _exudyn():
    try:
        import exudyn as exu  # noqa: F401
        from exudyn import itemInterface as items
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "the Exudyn peer needs the 'exudyn' package (pip install 'exudyn>=1.9,<2')"
        ) from exc
    return exu, items

# ============================================================================ results


@dataclass
class PeerResult:
    """Exudyn run sampled at the output times.

    Attributes
    ----------
    t : (nt,) output times (s).
    theta : (n_joints, nt) joint angles θᵢ (rad), relative as flexarm defines them.
    tip_deflection : (n_flexible, nt) tip deflection w(L) (m) of each flexible link in its hub frame.
    flexible_links : 1-based indices of the flexible links (rows of ``tip_deflection``).
    wall_time : seconds spent in Exudyn's solver (assembly excluded).
    settings : elements, step, spectral radius, EA per flexible link, …
    max_axial_strain : largest |(chord length)/L − 1| of the root-to-tip chord — a check on EA.
    curvature : {(link, x): (nt,) curvature w''(x) (1/m)} at the points ``curvature_at`` asked for: the
        cable's own curvature at that point of its element (cubic Hermite, so linear in an element).
    """

    t: NDArray
    theta: NDArray
    tip_deflection: NDArray
    flexible_links: list[int]
    wall_time: float
    settings: dict[str, Any]
    success: bool = True
    max_deflection_ratio: float = 0.0
    curvature: dict[tuple[int, float], NDArray] = field(default_factory=dict)

    def tip(self, link: int) -> NDArray:
        """(nt,) tip deflection of flexible link ``link`` (1-based)."""
        return self.tip_deflection[self.flexible_links.index(link)]

    def strain(self, link: int, x: float, y: float) -> NDArray:
        """(nt,) surface strain −y w''(x) of flexible link ``link`` (1-based) at ``x`` (one of ``curvature_at``), as
        flexarm's strain sensor defines it."""
        return -y * self.curvature[(link, float(x))]

    def save(self, path) -> None:
        """Write the run to ``path`` (NumPy ``.npz``; the settings as JSON, so integer keys become strings)."""
        import json

        from ..io import atomic_path

        keys = list(self.curvature)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, t=self.t, theta=self.theta, tip_deflection=self.tip_deflection,
                         flexible_links=np.asarray(self.flexible_links, dtype=np.int64),
                         curvature_at=np.asarray(keys, dtype=float).reshape(len(keys), 2),
                         curvature=np.asarray([self.curvature[k] for k in keys]).reshape(len(keys), self.t.size),
                         meta=json.dumps({"wall_time": self.wall_time, "success": self.success,
                                          "max_deflection_ratio": self.max_deflection_ratio,
                                          "settings": self.settings}, default=str))

    @classmethod
    def load(cls, path) -> PeerResult:
        """A run written by :meth:`save`."""
        import json

        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            curvature = {(int(k[0]), float(k[1])): np.array(v) for k, v in zip(z["curvature_at"], z["curvature"])}
            return cls(t=np.array(z["t"]), theta=np.array(z["theta"]), tip_deflection=np.array(z["tip_deflection"]),
                       flexible_links=[int(j) for j in z["flexible_links"]], wall_time=float(meta["wall_time"]),
                       settings=meta["settings"], success=bool(meta["success"]),
                       max_deflection_ratio=float(meta["max_deflection_ratio"]), curvature=curvature)

# ============================================================================ inputs


def _torque_function(torque: Any, n: int) -> tuple[NDArray | None, Callable[[float], NDArray] | None]:
    """(constant torques, None) or (None, f(t) -> torques); state-dependent laws are refused."""
    from ..inputs.torques import ExpressionTorque, PDController, PrescribedMotion, TabulatedTorque, ZeroTorque

    if torque is None or isinstance(torque, ZeroTorque):
        return np.zeros(n), None
    if isinstance(torque, PDController):
        raise ValueError("input.pd: a state-dependent torque (PD controller) is not supported by the Exudyn peer")
    if isinstance(torque, PrescribedMotion):
        raise ValueError("input.prescribed: inverse dynamics is not supported by the Exudyn peer")
    if isinstance(torque, ExpressionTorque):
        if torque._constant is not None:
            return np.asarray(torque._constant, dtype=float), None
        zero = np.zeros(n)
        return None, lambda t: torque.torque(t, zero, zero)
    if isinstance(torque, TabulatedTorque):
        zero = np.zeros(n)
        return None, lambda t: torque.torque(t, zero, zero)
    if hasattr(torque, "torque"):
        raise ValueError(f"input: torque law {type(torque).__name__} is not supported by the Exudyn peer "
                         "(use constant torques, expressions of t or a table)")
    if callable(torque):
        def f(t: float) -> NDArray:
            tau = np.asarray(torque(t), dtype=float).reshape(-1)
            if tau.size != n:
                raise ValueError(f"input: the torque function returned {tau.size} values; the arm has {n} joints")
            return tau
        f(0.0)
        return None, f
    arr = np.asarray(torque, dtype=float).reshape(-1)
    if arr.size != n or not np.all(np.isfinite(arr)):
        raise ValueError(f"input.torque = {torque!r} is not allowed; expected {n} finite constant torques (N m)")
    return arr, None


def _check_arm(arm: Arm) -> None:
    if not arm.tip_slope_coupling:
        raise ValueError(
            "arm.tip_slope_coupling = false is not supported by the Exudyn peer: a joint clamped to the "
            "deformed tip turns with the tip slope (flexarm's false is a kinematic approximation)"
        )
    for i, link in enumerate(arm.links):
        if isinstance(link, FlexibleLink) and link.damping_ratio is not None:
            raise ValueError(
                f"link {i + 1} (flexible): field 'damping_ratio' is not supported by the Exudyn peer "
                "(modal damping has no finite-element counterpart; use kelvin_voigt)"
            )


def _per_link(value: Any, arm: Arm, name: str, default: Callable[[FlexibleLink], float]) -> dict[int, float]:
    """A per-flexible-link number: None (default), one number, a sequence or {link (1-based): value}."""
    flex = [i + 1 for i in arm.flexible_indices]
    if value is None:
        return {j: float(default(arm.links[j - 1])) for j in flex}
    if isinstance(value, Mapping):
        out = {j: float(default(arm.links[j - 1])) for j in flex}
        for k, v in value.items():
            if int(k) not in flex:
                raise ValueError(f"{name}: link {k} is not flexible; flexible links are {flex}")
            out[int(k)] = float(v)
    elif isinstance(value, Sequence) and not isinstance(value, str):
        if len(value) != len(flex):
            raise ValueError(f"{name} = {value!r}: expected {len(flex)} values, one per flexible link {flex}")
        out = {j: float(v) for j, v in zip(flex, value)}
    else:
        out = {j: float(value) for j in flex}
    for j, v in out.items():
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} = {v!r} for link {j} is not allowed; expected a finite number > 0")
    return out

# ============================================================================ the model


def _set_solver(exu, settings, t_end: float, step: float, rho: float, verbose: int, atol: float) -> None:
    ti = settings.timeIntegration
    ti.endTime = t_end
    ti.numberOfSteps = int(round(t_end / step))
    ti.verboseMode = verbose
    ti.generalizedAlpha.spectralRadius = rho
    ti.generalizedAlpha.computeInitialAccelerations = True
    ti.newton.relativeTolerance = NEWTON_RTOL
    ti.newton.absoluteTolerance = atol
    ti.newton.useModifiedNewton = False
    ti.adaptiveStep = False  # a fixed step: a Newton failure is reported, not hidden by step cuts
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        if SPARSE:
            if hasattr(settings, "linearSolver"):
                settings.linearSolver.solverType = exu.LinearSolverType.EigenSparse
            else:  # pragma: no cover - Exudyn < 1.12
                settings.linearSolverType = exu.LinearSolverType.EigenSparse
        if hasattr(settings, "solution"):
            settings.solution.file.write = False
            settings.solution.sensors.writePeriod = step
        else:  # pragma: no cover - Exudyn < 1.12
            settings.solutionSettings.writeSolutionToFile = False
            settings.solutionSettings.sensorsWritePeriod = step


def peer_simulate(
    arm: Arm,
    torque: Any,
    t_end: float,
    *,
    t_eval: ArrayLike | None = None,
    theta0: ArrayLike | None = None,
    omega0: ArrayLike | None = None,
    n_elements: int = 8,
    step: float = 5e-4,
    spectral_radius: float = DEFAULT_SPECTRAL_RADIUS,
    axial_stiffness: Any = None,
    ea_over_ei: float = DEFAULT_EA_OVER_EI,
    verbose: int = 0,
    curvature_at: Mapping[int, Sequence[float]] | None = None,
) -> PeerResult:
    """Simulate ``arm`` in Exudyn from an undeformed state and return the sampled outputs.

    Parameters
    ----------
    arm : the arm (``tip_slope_coupling`` must be true; ``damping_ratio`` is refused).
    torque : constant torques, an :class:`~flexarm.inputs.torques.ExpressionTorque` /
        ``TabulatedTorque`` / ``ZeroTorque``, or a callable f(t) -> torques.
    t_end : end time (s); the run starts at t = 0.
    t_eval : output times (default: every 0.01 s); linearly interpolated between solver steps.
    theta0, omega0 : initial joint angles and rates (the links straight, moving rigidly).
    n_elements : ANCF cable elements per flexible link.
    step : fixed time step (s) of generalized-α.
    spectral_radius : ρ∞ of generalized-α (1: no numerical damping).
    axial_stiffness : EA (N) per flexible link: one number, one per flexible link, or
        {link (1-based): EA}; default ``ea_over_ei * EI``.
    curvature_at : {flexible link (1-based): positions x (m) from its base} where the curvature is recorded
        (:attr:`PeerResult.curvature`); a point on an element boundary is read in the element beyond it.
    """
    exu, it = _exudyn()
    _check_arm(arm)
    n = arm.n_links
    if not (isinstance(n_elements, int) and n_elements >= 1):
        raise ValueError(f"--elements {n_elements!r} is not allowed; expected an integer >= 1")
    if not (math.isfinite(step) and 0 < step <= t_end):
        raise ValueError(f"--step {step!r} is not allowed; expected 0 < step <= t_end = {t_end!r} (s)")
    if not 0.0 <= spectral_radius <= 1.0:
        raise ValueError(f"spectral_radius = {spectral_radius!r} is not allowed; expected 0 <= rho <= 1")
    const, tau_of_t = _torque_function(torque, n)
    th0 = np.zeros(n) if theta0 is None else np.asarray(theta0, dtype=float).reshape(-1)
    om0 = np.zeros(n) if omega0 is None else np.asarray(omega0, dtype=float).reshape(-1)
    if th0.size != n or om0.size != n:
        raise ValueError(f"initial.theta / initial.omega: expected {n} numbers")
    EA = _per_link(axial_stiffness, arm, "axial_stiffness", lambda lk: ea_over_ei * lk.EI)

    # Newton's residual floor grows with EA and the number of elements: when a step does not
    # converge at NEWTON_ATOL, the run is repeated with a 100x looser absolute tolerance (recorded).
    for atol in (NEWTON_ATOL, 100 * NEWTON_ATOL, 1e4 * NEWTON_ATOL):
        SC = exu.SystemContainer()
        mbs = SC.AddSystem()
        ground = mbs.AddObject(it.ObjectGround())
        ground_node = mbs.AddNode(it.NodePointGround())
        prev_marker = mbs.AddMarker(it.MarkerBodyRigid(bodyNumber=ground, localPosition=[0.0, 0.0, 0.0]))
        prev_angle = mbs.AddMarker(it.MarkerNodeCoordinate(nodeNumber=ground_node, coordinate=0))
        prev_body_is_ground = True
        grav = arm.gravity

        o = np.zeros(2)
        alpha = 0.0
        omega_abs = 0.0
        joints: list[tuple[NDArray, float]] = []  # (joint position, θ̇ of that joint)
        sensors: list[dict[str, Any]] = []  # per link: what to read back
        torque_pairs: list[tuple[int, int | None]] = []  # (marker of link i, marker of link i-1)

        def velocity(p: NDArray) -> NDArray:
            v = np.zeros(2)
            for oj, wj in joints:
                d = p - oj
                v += wj * np.array([-d[1], d[0]])
            return v

        def rigid_node(p: NDArray, angle: float) -> int:
            v = velocity(p)
            return mbs.AddNode(it.NodeRigidBody2D(referenceCoordinates=[p[0], p[1], angle],
                                                  initialVelocities=[v[0], v[1], omega_abs]))

        def add_gravity(body: int, mass: float) -> None:
            if grav != 0.0 and mass > 0.0:
                mm = mbs.AddMarker(it.MarkerBodyMass(bodyNumber=body))
                mbs.AddLoad(it.LoadMassProportional(markerNumber=mm, loadVector=[0.0, -grav, 0.0]))

        def add_sensor(node: int) -> int:
            return mbs.AddSensor(it.SensorNode(nodeNumber=node, outputVariableType=exu.OutputVariableType.Coordinates,
                                               storeInternal=True, writeToFile=False))

        for i, link in enumerate(arm.links):
            alpha += th0[i]
            omega_abs += om0[i]
            joints.append((o.copy(), om0[i]))
            ca, sa = math.cos(alpha), math.sin(alpha)
            axis = np.array([ca, sa])
            L = link.length
            rec: dict[str, Any] = {"kind": link.kind, "alpha0": alpha, "o0": o.copy(), "L": L}
            if isinstance(link, RigidLink):
                m_tot = link.mass + link.tip_mass
                first = link.mass * link.com + link.tip_mass * L
                inertia = link.inertia + link.hub_inertia + link.tip_mass * L**2 + link.tip_inertia
                node = rigid_node(o, alpha)
                body = mbs.AddObject(it.ObjectRigidBody2D(mass=m_tot, inertia=inertia,
                                                          centerOfMass=[first / m_tot if m_tot > 0 else 0.0, 0.0],
                                                          nodeNumber=node))
                add_gravity(body, m_tot)
                base_marker = mbs.AddMarker(it.MarkerBodyRigid(bodyNumber=body, localPosition=[0.0, 0.0, 0.0]))
                distal_marker = mbs.AddMarker(it.MarkerBodyRigid(bodyNumber=body, localPosition=[L, 0.0, 0.0]))
                base_node = distal_node = node
                rec.update(base_sensor=add_sensor(node), base_ref=np.array([o[0], o[1], alpha]))
                o = o + L * axis
            else:
                node = rigid_node(o, alpha)
                hub = mbs.AddObject(it.ObjectRigidBody2D(mass=0.0, inertia=link.hub_inertia, nodeNumber=node))
                base_marker = mbs.AddMarker(it.MarkerBodyRigid(bodyNumber=hub, localPosition=[0.0, 0.0, 0.0]))
                base_node = node
                ne = n_elements
                le = L / ne
                cable_nodes = []
                for k in range(ne + 1):
                    p = o + k * le * axis
                    v = velocity(p)
                    ds = omega_abs * np.array([-sa, ca])
                    cable_nodes.append(mbs.AddNode(it.NodePoint2DSlope1(
                        referenceCoordinates=[p[0], p[1], ca, sa], initialVelocities=[v[0], v[1], ds[0], ds[1]])))
                elems = []
                for k in range(ne):
                    elems.append(mbs.AddObject(it.ObjectANCFCable2D(
                        nodeNumbers=[cable_nodes[k], cable_nodes[k + 1]], length=le,
                        massPerLength=link.mass_per_length, bendingStiffness=link.EI,
                        axialStiffness=EA[i + 1], bendingDamping=link.kelvin_voigt * link.EI)))
                    add_gravity(elems[-1], link.mass_per_length * le)
                root = mbs.AddMarker(it.MarkerBodyRigid(bodyNumber=elems[0], localPosition=[0.0, 0.0, 0.0]))
                mbs.AddObject(it.ObjectJointGeneric(markerNumbers=[base_marker, root], constrainedAxes=[1, 1, 0, 0, 0, 1]))
                curv = {}
                for x in (curvature_at or {}).get(i + 1, ()):
                    if not 0.0 <= x <= L:
                        raise ValueError(f"curvature_at: x = {x!r} m is not on link {i + 1}; expected 0 <= x <= {L!r}")
                    k = min(int(x / le), ne - 1)
                    curv[float(x)] = mbs.AddSensor(it.SensorBody(
                        bodyNumber=elems[k], localPosition=[x - k * le, 0.0, 0.0], storeInternal=True,
                        writeToFile=False, outputVariableType=exu.OutputVariableType.CurvatureLocal))
                rec["curvature"] = curv
                tip_marker = mbs.AddMarker(it.MarkerBodyRigid(bodyNumber=elems[-1], localPosition=[le, 0.0, 0.0]))
                rec.update(base_sensor=add_sensor(node), base_ref=np.array([o[0], o[1], alpha]),
                           tip_sensor=add_sensor(cable_nodes[-1]),
                           tip_ref=np.array([*(o + L * axis), ca, sa]))
                o = o + L * axis
                has_next = i + 1 < n
                if link.tip_mass > 0 or link.tip_inertia > 0 or has_next:
                    tnode = rigid_node(o, alpha)
                    tbody = mbs.AddObject(it.ObjectRigidBody2D(mass=link.tip_mass, inertia=link.tip_inertia,
                                                               nodeNumber=tnode))
                    add_gravity(tbody, link.tip_mass)
                    distal_marker = mbs.AddMarker(it.MarkerBodyRigid(bodyNumber=tbody, localPosition=[0.0, 0.0, 0.0]))
                    mbs.AddObject(it.ObjectJointGeneric(markerNumbers=[tip_marker, distal_marker],
                                                        constrainedAxes=[1, 1, 0, 0, 0, 1]))
                    distal_node = tnode
                    rec.update(distal_sensor=add_sensor(tnode), distal_ref=np.array([o[0], o[1], alpha]))
                else:
                    distal_marker = tip_marker
                    distal_node = None
            # joint i: revolute, torque pair, viscous friction
            mbs.AddObject(it.ObjectJointRevolute2D(markerNumbers=[prev_marker, base_marker]))
            torque_pairs.append((base_marker, None if prev_body_is_ground else prev_marker))
            if link.joint_damping > 0:
                m_here = mbs.AddMarker(it.MarkerNodeCoordinate(nodeNumber=base_node, coordinate=2))
                mbs.AddObject(it.ObjectConnectorCoordinateSpringDamper(markerNumbers=[prev_angle, m_here],
                                                                       stiffness=0.0, damping=link.joint_damping))
            sensors.append(rec)
            prev_marker = distal_marker
            prev_body_is_ground = False
            if distal_node is not None:
                prev_angle = mbs.AddMarker(it.MarkerNodeCoordinate(nodeNumber=distal_node, coordinate=2))

        # torques: +τi on link i, −τi on link i−1
        cache: dict[str, Any] = {"t": None, "tau": None}

        def tau_at(t: float) -> NDArray:
            if cache["t"] != t:
                cache["t"], cache["tau"] = t, np.asarray(tau_of_t(t), dtype=float)
            return cache["tau"]

        for i, (mk, mk_prev) in enumerate(torque_pairs):
            for marker, sign in ((mk, 1.0), (mk_prev, -1.0)):
                if marker is None:
                    continue
                if tau_of_t is None:
                    if const[i] != 0.0:
                        mbs.AddLoad(it.LoadTorqueVector(markerNumber=marker, loadVector=[0.0, 0.0, sign * const[i]]))
                else:
                    def uf(mbs_, t, load, i=i, sign=sign):
                        return [0.0, 0.0, sign * float(tau_at(t)[i])]
                    mbs.AddLoad(it.LoadTorqueVector(markerNumber=marker, loadVector=[0.0, 0.0, 0.0],
                                                    loadVectorUserFunction=uf))

        mbs.Assemble()
        settings = exu.SimulationSettings()
        _set_solver(exu, settings, t_end, step, spectral_radius, verbose, atol)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            try:
                success = bool(exu.SolveDynamic(mbs, settings, solverType=exu.DynamicSolverType.GeneralizedAlpha))
            except getattr(exu, "SolverError", RuntimeError):
                success = False
        if success:
            break
    if not success:
        raise RuntimeError(f"Exudyn's Newton iteration did not converge ({n_elements} elements, h = {step:g} s, "
                           f"absolute tolerance up to {atol:g})")
    wall = time.perf_counter() - t0

    t_out = np.arange(0.0, t_end + 1e-12, 0.01) if t_eval is None else np.asarray(t_eval, dtype=float)

    def read(sensor: int, ref: NDArray) -> tuple[NDArray, NDArray]:
        data = np.asarray(mbs.GetSensorStoredData(sensor))
        ts, vals = data[:, 0], data[:, 1:] + ref[None, :]
        return ts, np.stack([np.interp(t_out, ts, v) for v in vals.T], axis=0)

    theta = np.zeros((n, t_out.size))
    tips = []
    flex_links = []
    prev_distal = np.zeros(t_out.size)
    ratio = 0.0
    t_last = 0.0
    curvature = {}
    for i, rec in enumerate(sensors):
        for x, sensor in rec.get("curvature", {}).items():
            data = np.asarray(mbs.GetSensorStoredData(sensor))
            curvature[(i + 1, x)] = np.interp(t_out, data[:, 0], data[:, 1])
        ts, base = read(rec["base_sensor"], rec["base_ref"])
        t_last = float(ts[-1])
        phi = base[2]
        theta[i] = phi - prev_distal
        if rec["kind"] == "rigid":
            prev_distal = phi
            continue
        _, tip = read(rec["tip_sensor"], rec["tip_ref"])
        d = tip[:2] - base[:2]
        c, s = np.cos(phi), np.sin(phi)
        w = -s * d[0] + c * d[1]
        tips.append(w)
        flex_links.append(i + 1)
        ratio = max(ratio, float(np.max(np.abs(w))) / rec["L"]) if w.size else ratio
        if "distal_sensor" in rec:
            _, dist = read(rec["distal_sensor"], rec["distal_ref"])
            prev_distal = dist[2]
        else:  # tangent of the cable at the tip, relative to the hub frame
            sx, sy = tip[2], tip[3]
            prev_distal = phi + np.arctan2(c * sy - s * sx, c * sx + s * sy)
    used = dict(n_elements=n_elements, step=step, t_end=t_end, spectral_radius=spectral_radius,
                axial_stiffness={j: EA[j] for j in EA}, integrator="generalized-alpha (index 3)", linear_solver="EigenSparse" if SPARSE else "dense",
                newton_rtol=NEWTON_RTOL, newton_atol=atol, exudyn=getattr(exu, "__version__", "?"))
    ok = success and t_last >= t_end - 0.5 * step
    return PeerResult(t=t_out, theta=theta, tip_deflection=np.array(tips).reshape(len(tips), t_out.size),
                      flexible_links=flex_links, wall_time=wall, settings=used, success=ok,
                      max_deflection_ratio=ratio, curvature=curvature)


def peer_from_scenario(scenario, *, t_end: float | None = None, t_eval: ArrayLike | None = None,
                       **kw: Any) -> PeerResult:
    """:func:`peer_simulate` for a :class:`~flexarm.scenario.Scenario` (forward dynamics from rest
    or from a rigid motion; an initial deflection or modal state is refused). The run ends at ``t_end``, by default
    the scenario's end, or the last of ``t_eval`` where that comes first."""
    parts = scenario._initial_parts()
    for key in ("modal", "deflection"):
        if parts[key]:
            raise ValueError(f"initial.{key}: an initial deflection is not supported by the Exudyn peer")
    if scenario.is_inverse:
        raise ValueError("input.prescribed: inverse dynamics is not supported by the Exudyn peer")
    s = scenario.simulation
    if s.t_start != 0.0:
        raise ValueError(f"simulation.t_start = {s.t_start!r} is not supported by the Exudyn peer; expected 0")
    if t_end is None:
        t_end = s.t_end
        if t_eval is not None and np.size(t_eval) and 0.0 < np.max(t_eval) < t_end:
            t_end = np.max(t_eval)
    t_end = float(t_end)
    if kw.get("axial_stiffness") is None:
        kw["axial_stiffness"] = axial_stiffness_for(scenario)
    return peer_simulate(scenario.arm, scenario.torque_law(), t_end, t_eval=t_eval, theta0=parts["theta"],
                         omega0=parts["omega"], **kw)


def richardson(coarse: PeerResult, fine: PeerResult, order: int = 2) -> PeerResult:
    """Extrapolate two Exudyn runs with steps h and h/2 to h → 0: fine + (fine − coarse)/(2^order − 1).

    Generalized-α is second order, so the extrapolated signals remove the leading step error of the
    fine run (``settings["richardson"]`` holds the two steps, ``settings["step_error_removed"]`` its size, RMS of fine − extrapolated per
    signal). Both runs must share the output times, element count and everything but the step.
    """
    if coarse.t.shape != fine.t.shape or not np.allclose(coarse.t, fine.t):
        raise ValueError("richardson: the two runs must share their output times")
    if not np.isclose(coarse.settings["step"], 2.0 * fine.settings["step"]):
        raise ValueError(f"richardson: expected steps h and h/2, got {coarse.settings['step']:g} and "
                         f"{fine.settings['step']:g} s")
    f = 1.0 / (2**order - 1)
    theta = fine.theta + f * (fine.theta - coarse.theta)
    tips = fine.tip_deflection + f * (fine.tip_deflection - coarse.tip_deflection)
    removed = {f"w_tip_{j}": float(np.sqrt(np.mean((tips[k] - fine.tip_deflection[k]) ** 2)) / np.ptp(tips[k]))
               for k, j in enumerate(fine.flexible_links)}
    curvature = {key: v + f * (v - coarse.curvature[key]) for key, v in fine.curvature.items()}
    settings = dict(fine.settings, richardson=(coarse.settings["step"], fine.settings["step"]),
                    step_error_removed=removed)
    return PeerResult(t=fine.t, theta=theta, tip_deflection=tips, flexible_links=list(fine.flexible_links),
                      wall_time=fine.wall_time + coarse.wall_time, settings=settings,
                      success=coarse.success and fine.success,
                      max_deflection_ratio=max(coarse.max_deflection_ratio, fine.max_deflection_ratio),
                      curvature=curvature)


# ============================================================================ comparison

def _pct(x: float) -> str:
    """A relative difference as a percentage with 3 significant digits (small values readable)."""
    return f"{100 * x:.3g} %"


def rms_max(a: NDArray, b: NDArray) -> tuple[float, float, float]:
    """(RMS of a − b, max |a − b|, range of b = max − min) over the window."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = a - b
    return float(np.sqrt(np.mean(d**2))), float(np.max(np.abs(d))), float(np.ptp(b))


@dataclass
class Comparison:
    """Differences of flexarm runs (one per mode count) from one Exudyn run.

    ``rows`` are dicts: modes, signal (``w_tip_j`` or ``theta_i``), rms, max, range, rms_rel, max_rel
    (relative to the Exudyn signal's range over the window), and flexarm's wall time.
    """

    scenario: str
    peer: PeerResult
    flexarm: dict[int, Any]
    rows: list[dict[str, Any]] = field(default_factory=list)

    def worst(self, modes: int, kind: str) -> dict[str, float]:
        """Largest rms_rel / max_rel over the signals of one kind ('w_tip' or 'theta')."""
        rs = [r for r in self.rows if r["modes"] == modes and r["signal"].startswith(kind)]
        return {"rms_rel": max(r["rms_rel"] for r in rs), "max_rel": max(r["max_rel"] for r in rs)}

    def to_markdown(self) -> str:
        s = self.peer.settings
        step = f"{s['step']:g}" if "richardson" not in s else "{:g} and {:g} extrapolated".format(*s["richardson"])
        out = [f"### {self.scenario}: flexarm vs Exudyn ({s['n_elements']} elements, h = {step} s, "
               f"ρ∞ = {s['spectral_radius']:g}; Exudyn {self.peer.wall_time:.2f} s)", "",
               "| modes | signal | unit | RMS diff | max diff | range (Exudyn) | RMS / range | max / range | "
               "flexarm wall (s) |",
               "|---:|:---|:---|---:|---:|---:|---:|---:|---:|"]
        for r in self.rows:
            unit = "m" if r["signal"].startswith("w_tip") else "rad"
            out.append(f"| {r['modes']} | {r['signal']} | {unit} | {r['rms']:.3e} | {r['max']:.3e} | {r['range']:.4g} | "
                       f"{_pct(r['rms_rel'])} | {_pct(r['max_rel'])} | {r['wall']:.2f} |")
        return "\n".join(out) + "\n"

    def to_csv_columns(self) -> dict[str, NDArray]:
        """Time series for the CSV: t, Exudyn θ/w, and flexarm θ/w per mode count."""
        p = self.peer
        cols: dict[str, NDArray] = {"t": p.t}
        for i in range(p.theta.shape[0]):
            cols[f"theta_{i + 1}_exudyn"] = p.theta[i]
        for j in p.flexible_links:
            cols[f"w_tip_{j}_exudyn"] = p.tip(j)
        for m, res in self.flexarm.items():
            for i in range(p.theta.shape[0]):
                cols[f"theta_{i + 1}_flexarm_{m}"] = res.theta[i]
            for j in p.flexible_links:
                cols[f"w_tip_{j}_flexarm_{m}"] = res.tip_deflection(j)
        return cols


def compare(arm: Arm, peer: PeerResult, run_flexarm: Callable[[Arm], Any], modes: Sequence[int],
            name: str = "scenario") -> Comparison:
    """Run flexarm with each mode count (``run_flexarm(arm.with_modes(m))`` sampled at ``peer.t``)
    and tabulate the differences from ``peer``."""
    cmp = Comparison(scenario=name, peer=peer, flexarm={})
    for m in modes:
        res = run_flexarm(arm.with_modes(m))
        if not res.success or res.t.size != peer.t.size:
            raise RuntimeError(f"flexarm with {m} modes failed: {res.message}")
        cmp.flexarm[m] = res
        for j in peer.flexible_links:
            rms, mx, rg = rms_max(res.tip_deflection(j), peer.tip(j))
            cmp.rows.append(dict(modes=m, signal=f"w_tip_{j}", rms=rms, max=mx, range=rg, rms_rel=rms / rg,
                                 max_rel=mx / rg, wall=res.wall_time))
        for i in range(peer.theta.shape[0]):
            rms, mx, rg = rms_max(res.theta[i], peer.theta[i])
            cmp.rows.append(dict(modes=m, signal=f"theta_{i + 1}", rms=rms, max=mx, range=rg, rms_rel=rms / rg,
                                 max_rel=mx / rg, wall=res.wall_time))
    return cmp


def flexarm_runner(scenario, t_end: float, t_eval: NDArray, method: str | None = None,
                   rtol: float | None = None, atol: float | None = None):
    """A function arm -> flexarm result for ``scenario``'s input and initial state over [0, t_end]."""
    from ..equations.model import Model
    from ..simulation.simulate import simulate

    s = scenario.simulation
    law = scenario.torque_law()

    def run(arm: Arm):
        sc = _replace_arm(scenario, arm)
        model = Model(arm)
        y0 = sc.initial_state(model)
        return simulate(model, (0.0, t_end), law, y0=y0, method=method or s.method, rtol=rtol or s.rtol,
                        atol=atol or s.atol, t_eval=t_eval, max_step=s.max_step)

    return run


def _replace_arm(scenario, arm: Arm):
    import dataclasses

    return dataclasses.replace(scenario, arm=arm)


def compare_scenario(scenario, *, modes: Sequence[int] = (1, 2, 3, 5), t_end: float | None = None,
                     dt_output: float = 0.01, flexarm_method: str | None = None, peer: PeerResult | None = None,
                     **peer_kw: Any) -> Comparison:
    """Exudyn run of ``scenario`` (or the given ``peer``) against flexarm with each mode count."""
    t_end = scenario.simulation.t_end if t_end is None else float(t_end)
    t_eval = np.round(np.arange(0.0, t_end + 0.5 * dt_output, dt_output), 12).clip(max=t_end)
    if peer is None:
        peer = peer_from_scenario(scenario, t_end=t_end, t_eval=t_eval, **peer_kw)
    run = flexarm_runner(scenario, t_end, peer.t, method=flexarm_method)
    return compare(scenario.arm, peer, run, modes, name=scenario.name)


def convergence_study(scenario, *, elements: Sequence[int] = (4, 8, 16), steps: Sequence[float] = (1e-3, 5e-4, 2.5e-4),
                      t_end: float | None = None, dt_output: float = 0.01, log: Callable[[str], None] | None = None,
                      **peer_kw: Any) -> list[dict[str, Any]]:
    """Refine elements and step together (level k uses elements[k], steps[k]) and report the
    change from the previous level: RMS and max of Δw_tip and Δθ, relative to the signal's range.

    Returns one dict per level: elements, step, wall, and per signal ``d_rms_rel``/``d_max_rel``
    (None on the first level); the last level's :class:`PeerResult` is under ``"result"``.
    """
    if len(elements) != len(steps):
        raise ValueError("elements and steps must have the same length (one refinement level each)")
    t_end = scenario.simulation.t_end if t_end is None else float(t_end)
    t_eval = np.round(np.arange(0.0, t_end + 0.5 * dt_output, dt_output), 12).clip(max=t_end)
    levels: list[dict[str, Any]] = []
    prev: PeerResult | None = None
    for ne, h in zip(elements, steps):
        res = peer_from_scenario(scenario, t_end=t_end, t_eval=t_eval, n_elements=int(ne), step=float(h), **peer_kw)
        row: dict[str, Any] = {"elements": int(ne), "step": float(h), "wall": res.wall_time, "result": res,
                               "changes": {}}
        if prev is not None:
            for j in res.flexible_links:
                rms, mx, rg = rms_max(prev.tip(j), res.tip(j))
                row["changes"][f"w_tip_{j}"] = (rms / rg, mx / rg)
            for i in range(res.theta.shape[0]):
                rms, mx, rg = rms_max(prev.theta[i], res.theta[i])
                row["changes"][f"theta_{i + 1}"] = (rms / rg, mx / rg)
        levels.append(row)
        if log:
            log(f"{scenario.name}: {ne} elements, h = {h:g} s: {res.wall_time:.2f} s")
        prev = res
    return levels


def convergence_markdown(name: str, levels: list[dict[str, Any]]) -> str:
    """The convergence levels as a Markdown table (change from the previous level / range)."""
    signals = list(levels[-1]["changes"]) or []
    out = [f"### {name}: Exudyn convergence (change from the previous level, relative to the range)", "",
           "| elements | step (s) | Exudyn wall (s) | " + " | ".join(f"{s} RMS / max" for s in signals) + " |",
           "|---:|---:|---:|" + "---:|" * len(signals)]
    for lv in levels:
        cells = [f"{_pct(lv['changes'][s][0])} / {_pct(lv['changes'][s][1])}" if s in lv["changes"]
                 else "–" for s in signals]
        out.append(f"| {lv['elements']} | {lv['step']:g} | {lv['wall']:.2f} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


# ============================================================================ files


#: Units of the difference panels of :func:`plot_comparison` (name, factor from SI), largest first.
_DIFFERENCE_UNITS = {"w": (("mm", 1e3), ("µm", 1e6), ("nm", 1e9)),
                    "theta": (("mrad", 1e3), ("µrad", 1e6), ("nrad", 1e9))}


def _difference_unit(kind: str, peak: float) -> tuple[str, float]:
    """The largest unit of ``_DIFFERENCE_UNITS`` in which ``peak`` (SI) reads at least 0.3 (else the smallest)."""
    for unit, factor in _DIFFERENCE_UNITS[kind]:
        if peak * factor >= 0.3:
            return unit, factor
    return _DIFFERENCE_UNITS[kind][-1]


def plot_comparison(cmp: Comparison, path) -> Any:
    """Overlay of tip deflections and joint angles, flexarm (each mode count) vs Exudyn, each with a
    difference panel below it (flexarm − Exudyn, per mode count, same time axis); PNG, atomic.

    Tip deflections are in mm, joint angles in rad; each difference panel in the largest of mm / µm /
    nm (mrad / µrad / nrad) in which its peak reads at least 0.3. A flexarm run sampled at other
    times than the peer is compared after linear interpolation of the peer onto its times.
    """
    from ..plots import new_figure, save_figure

    p = cmp.peer
    signals = [("w", j) for j in p.flexible_links] + [("theta", i + 1) for i in range(p.theta.shape[0])]
    colors = {m: f"C{i % 10}" for i, m in enumerate(cmp.flexarm)}
    # difference lines narrower for each further mode count: a converged one stays visible over the last
    widths = {m: max(0.9, 2.4 - 0.5 * i) for i, m in enumerate(cmp.flexarm)}
    names = {m: f"{m} mode" + ("" if m == 1 else "s") for m in cmp.flexarm}
    fig = new_figure(9.0, 4.4 * len(signals) + 0.4)
    axes = fig.subplots(2 * len(signals), 1, sharex=True, squeeze=False,
                        gridspec_kw={"height_ratios": [1.3, 1.0] * len(signals)})[:, 0]
    tags = iter("abcdefghijklmnopqrstuvwxyz" * 4)
    for n, (kind, k) in enumerate(signals):
        ax, ax_d = axes[2 * n], axes[2 * n + 1]
        if kind == "w":
            ref, scale, name, unit = p.tip(k), 1e3, f"w_tip link {k}", "mm"
        else:
            ref, scale, name, unit = p.theta[k - 1], 1.0, f"θ{k}", "rad"
        ax.plot(p.t, scale * ref, "k-", lw=2.2, label="Exudyn")
        diffs = []
        for m, res in cmp.flexarm.items():
            sig = res.tip_deflection(k) if kind == "w" else res.theta[k - 1]
            ax.plot(res.t, scale * sig, "--", lw=1.1, color=colors[m], label=f"flexarm, {names[m]}")
            same = res.t.shape == p.t.shape and np.allclose(res.t, p.t)
            diffs.append((m, res.t, sig - (ref if same else np.interp(res.t, p.t, ref))))
        peak = max((float(np.nanmax(np.abs(d))) for _, _, d in diffs if d.size), default=0.0)
        diff_unit, diff_scale = _difference_unit(kind, peak)
        for m, t_m, d in diffs:
            ax_d.plot(t_m, diff_scale * d, "-", lw=widths[m], color=colors[m], label=names[m])
        ax_d.axhline(0.0, color="0.5", lw=0.8)
        ax.set_ylabel(f"{name} ({unit})")
        ax_d.set_ylabel(f"Δ{name}\nflexarm − Exudyn ({diff_unit})")
        ax.set_title(f"({next(tags)}) {name}: flexarm and Exudyn", fontsize=9)
        ax_d.set_title(f"({next(tags)}) difference {name}, flexarm − Exudyn", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax_d.grid(True, alpha=0.3)
        ax_d.ticklabel_format(axis="y", style="sci", scilimits=(-3, 4), useOffset=False)
    axes[0].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.suptitle(f"{cmp.scenario}: flexarm vs Exudyn ({p.settings['n_elements']} ANCF elements, "
                 f"h = {p.settings['step']:g} s)", fontsize=10)
    axes[-1].set_xlabel("t (s)")
    return save_figure(fig, path)


def write_comparison_csv(cmp: Comparison, path) -> Any:
    """The overlay's time series as CSV (columns of :meth:`Comparison.to_csv_columns`), atomic."""
    import csv
    from pathlib import Path

    from ..io import atomic_path

    cols = cmp.to_csv_columns()
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(list(cols))
            for row in zip(*cols.values()):
                w.writerow([f"{v:.10g}" for v in row])
    return path
