"""Outputs: named signals with units computed from a run's (t, q, q̇, τ), sensors, and the drawn arm.

:class:`OutputMap` is the one map every run goes through; positions come from the kernel's geometry
(:meth:`~flexarm.equations.model.Model.frames`, :meth:`~flexarm.equations.model.Model.points`);
:mod:`.sensors` holds the ``[[sensors]]`` of a scenario.
"""

from .kinematics import arm_points
from .sensors import SENSOR_TYPES, Sensor, SensorError, sensor_from_dict, sensors_from_list
from .signals import (LINEAR_OUTPUTS, LINEAR_SENSORS, SIGNALS, OutputMap, Signal, builtin_names, linear_outputs,
                      outputs_markdown)

__all__ = ["OutputMap", "Signal", "SIGNALS", "builtin_names", "outputs_markdown", "Sensor", "SensorError",
           "SENSOR_TYPES", "sensor_from_dict", "sensors_from_list", "arm_points", "linear_outputs", "LINEAR_SENSORS",
           "LINEAR_OUTPUTS"]
