"""Measurements: experiment logs, their comparison with the model, and identification of parameters.

:mod:`.logs` reads and checks a log (and converts strain-gauge bridge voltages); :mod:`.compare`
compares a run with it sensor by sensor; :mod:`.identify` fits a scenario's uncertain parameters
with their uncertainties; :mod:`.synthetic` makes logs with flexarm itself, at known parameters.
"""

from .compare import Comparison, compare, dominant_mode, fit_percent
from .identify import Identification, IdentificationError, identify, parse_parameters, scenario_with, write_fitted
from .logs import (Log, LogError, bridge_strain, check_time_step, check_time_span, column_warnings, read_log, scenario_with_log_input,
                   to_strain)
from .synthetic import synthetic_log, write_log

__all__ = ["Log", "LogError", "read_log", "bridge_strain", "to_strain", "Comparison", "compare", "dominant_mode",
           "fit_percent", "Identification", "IdentificationError", "identify", "parse_parameters", "scenario_with",
           "write_fitted", "scenario_with_log_input", "column_warnings", "check_time_step", "check_time_span", "synthetic_log", "write_log"]
