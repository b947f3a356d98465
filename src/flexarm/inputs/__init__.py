"""The input language: what drives an arm's joints, parsed once and compiled to data the loops run.

- :mod:`.expr`: safe expressions of ``t`` with a public tree (parse, evaluate, differentiate);
- :mod:`.torques`: the torque laws (constant, expressions, tables, PD, prescribed motion) and their
  scenario form (``input_from_dict``);
- :mod:`.laws`: every law as :class:`~flexarm.inputs.laws.LawData` for the compiled integrators (a
  stack machine for expressions) and the input's breakpoints.

Each input kind compiles itself in :func:`~flexarm.inputs.laws.compile_law`; :mod:`flexarm.simulation`
keeps only the integrators and the front end.
"""

from .expr import Expression, ExpressionError, parse
from .torques import (ExpressionTorque, InputError, PDController, PrescribedMotion, TabulatedTorque, TorqueLaw,
                      ZeroTorque, input_from_dict)

__all__ = ["Expression", "ExpressionError", "parse", "ExpressionTorque", "InputError", "PDController",
           "PrescribedMotion", "TabulatedTorque", "TorqueLaw", "ZeroTorque", "input_from_dict"]
