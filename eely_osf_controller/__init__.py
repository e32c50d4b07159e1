"""Operational-space task-priority control of the Eely (SPEC 2-4, 6, 14): pure numpy.

Task kinds (:mod:`.tasks`), operational-space matrices and projectors
(:mod:`.operational_space`), control laws with explicit state (:mod:`.laws`: the public
:class:`ControlLaw` API and the study's PID, STA, GSTA), gains (:mod:`.gains`), plugins
found through entry points (:mod:`.plugins`), the compiled step (:mod:`.step`), the
controller (:class:`OSFController`) and the set-based supervisor
(:class:`SetBasedSupervisor`). None of these import rclpy or message packages.
"""

from eely_model.scenario import seconds
from eely_osf_controller.controller import ControlOutput, OSFController, task_specs
from eely_osf_controller.errors import ControllerError, GainsError
from eely_osf_controller.gains import Gains, gains_from_dict, load_gains
from eely_osf_controller.laws import ControlLaw, LawInputs
from eely_osf_controller.supervisor import (
    MODE_ACTIVE,
    MODE_FREE,
    SetBasedSupervisor,
    SupervisorOutput,
    in_extended_tangent_cone,
)
from eely_osf_controller.tasks import TaskKind, TaskSpec, TaskTerms

__all__ = [
    "MODE_ACTIVE",
    "MODE_FREE",
    "ControlLaw",
    "ControlOutput",
    "ControllerError",
    "Gains",
    "GainsError",
    "LawInputs",
    "OSFController",
    "SetBasedSupervisor",
    "SupervisorOutput",
    "TaskKind",
    "TaskSpec",
    "TaskTerms",
    "gains_from_dict",
    "in_extended_tangent_cone",
    "load_gains",
    "seconds",
    "task_specs",
]
