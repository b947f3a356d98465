"""flexarm: dynamics and order reduction of planar flexible-link manipulators."""

from .description import Arm, DescriptionError, FlexibleLink, RigidLink
from .equations.model import Model
from .modes.beam import BeamModes, TipBody, beam_modes, frequency_roots
from .modes.loads import frequency_range, link_modes, tip_load
from .reduction import AIM, TGM
from .scenario import Scenario
from .inputs.torques import ExpressionTorque, PDController, PrescribedMotion, TabulatedTorque
from .simulation.inverse import inverse_dynamics
from .simulation.simulate import SimulationResult, initial_state, simulate

__version__ = "0.1.0"

__all__ = [
    "Arm", "RigidLink", "FlexibleLink", "DescriptionError",
    "BeamModes", "TipBody", "beam_modes", "frequency_roots", "link_modes", "tip_load", "frequency_range",
    "Model", "TGM", "AIM", "Scenario",
    "simulate", "inverse_dynamics", "initial_state", "SimulationResult",
    "ExpressionTorque", "PDController", "PrescribedMotion", "TabulatedTorque",
]
