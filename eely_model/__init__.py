"""Eely vehicle model: articulated hydrodynamic dynamics and actuation geometry.

Pure numpy/scipy (kernels compiled with numba); never imports rclpy or message packages.

>>> from eely_model import load_model
>>> model = load_model()
>>> round(model.actuation_index([0.5236, 0, 0.5236, 0, 0.5236, 0, 0.5236, 0]), 3)
0.285
"""

from eely_model.errors import EelyModelError, ParameterError, StateError
from eely_model.model import (
    ConstantCurrent,
    CurrentFunction,
    EelyModel,
    ModelEvaluation,
    load_model,
)
from eely_model.parameters import (
    Environment,
    HydroCoefficients,
    Joint,
    Link,
    ModelParameters,
    Thruster,
    default_parameter_path,
    load_parameters,
    parameters_from_dict,
)

__all__ = [
    "ConstantCurrent",
    "CurrentFunction",
    "EelyModel",
    "EelyModelError",
    "Environment",
    "HydroCoefficients",
    "Joint",
    "Link",
    "ModelEvaluation",
    "ModelParameters",
    "ParameterError",
    "StateError",
    "Thruster",
    "default_parameter_path",
    "load_model",
    "load_parameters",
    "parameters_from_dict",
]
