"""flexarm: dynamics and order reduction of planar flexible-link manipulators.

The names below are loaded on first use (PEP 562), so ``import flexarm`` and the command line's
``--help`` do not pay for numba, SciPy or the compiled kernels until a model is built.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

#: public name -> module (relative to the package) that defines it
_EXPORTS: dict[str, str] = {
    "Arm": ".description", "RigidLink": ".description", "FlexibleLink": ".description",
    "DescriptionError": ".description",
    "BeamModes": ".modes.beam", "TipBody": ".modes.beam", "beam_modes": ".modes.beam",
    "frequency_roots": ".modes.beam",
    "link_modes": ".modes.loads", "tip_load": ".modes.loads", "frequency_range": ".modes.loads",
    "Model": ".equations.model",
    "TGM": ".reduction", "AIM": ".reduction",
    "Scenario": ".scenario",
    "ExpressionTorque": ".inputs.torques", "PDController": ".inputs.torques",
    "PrescribedMotion": ".inputs.torques", "TabulatedTorque": ".inputs.torques",
    "inverse_dynamics": ".simulation.inverse",
    "SimulationResult": ".simulation.simulate", "initial_state": ".simulation.simulate",
    "simulate": ".simulation.simulate",
    "linearize": ".analysis", "natural_frequencies": ".analysis", "LinearModel": ".analysis",
    "lqr": ".control", "kalman": ".control", "simulate_closed_loop": ".control",
    "read_log": ".measurements", "compare": ".measurements", "identify": ".measurements",
    "run_sweep": ".sweep.run",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str) -> Any:
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'flexarm' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


if TYPE_CHECKING:  # for type checkers and IDEs: the same names, imported eagerly
    from .description import Arm, DescriptionError, FlexibleLink, RigidLink
    from .equations.model import Model
    from .inputs.torques import ExpressionTorque, PDController, PrescribedMotion, TabulatedTorque
    from .modes.beam import BeamModes, TipBody, beam_modes, frequency_roots
    from .modes.loads import frequency_range, link_modes, tip_load
    from .reduction import AIM, TGM
    from .scenario import Scenario
    from .simulation.inverse import inverse_dynamics
    from .simulation.simulate import SimulationResult, initial_state, simulate
    from .analysis import LinearModel, linearize, natural_frequencies
    from .control import kalman, lqr, simulate_closed_loop
    from .measurements import compare, identify, read_log
    from .sweep.run import run_sweep
