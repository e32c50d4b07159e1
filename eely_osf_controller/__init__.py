"""Operational-space task-priority control of the Eely (SPEC 2-4, 6): pure numpy.

Tasks (:mod:`.tasks`), operational-space matrices and projectors (:mod:`.operational_space`),
PID / STA / GSTA laws with explicit state (:mod:`.laws`), gains (:mod:`.gains`), the
controller (:class:`OSFController`) and the set-based supervisor
(:class:`SetBasedSupervisor`). None of these import rclpy or message packages.
"""

from eely_model.scenario import seconds
from eely_osf_controller.controller import ControlOutput, OSFController, task_specs
from eely_osf_controller.errors import ControllerError, GainsError
from eely_osf_controller.gains import Gains, default_gains_path, gains_from_dict, load_gains
from eely_osf_controller.laws import LAWS
from eely_osf_controller.supervisor import (
    MODE_ACTIVE,
    MODE_FREE,
    SetBasedSupervisor,
    SupervisorOutput,
    in_extended_tangent_cone,
)
from eely_osf_controller.tasks import TASK_KINDS, TaskSpec, TaskTerms

__all__ = [
    "LAWS",
    "MODE_ACTIVE",
    "MODE_FREE",
    "TASK_KINDS",
    "ControlOutput",
    "ControllerError",
    "Gains",
    "GainsError",
    "OSFController",
    "SetBasedSupervisor",
    "SupervisorOutput",
    "TaskSpec",
    "TaskTerms",
    "default_gains_path",
    "gains_from_dict",
    "in_extended_tangent_cone",
    "load_gains",
    "seconds",
    "task_specs",
]
