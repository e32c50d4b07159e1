"""Reference generation for the Eely tasks (SPEC 5): pure numpy, no ROS imports.

Third-order filters per coordinate (:class:`ThirdOrderFilter`), piecewise-constant
set-point schedules (:class:`SetpointSchedule`), the per-channel generator
(:class:`ReferenceGenerator`) and ZYX orientation references
(:func:`orientation_reference`). The ROS 2 node lives in :mod:`eely_reference.node`.
"""

from eely_model.scenario import ReferenceParameters
from eely_reference.errors import ReferenceError
from eely_reference.filter import FilterOutput, ThirdOrderFilter
from eely_reference.generator import CHANNEL_SIZES, ReferenceGenerator
from eely_reference.orientation import (
    body_acceleration,
    body_rate,
    orientation_reference,
    quat_to_rpy,
    rot_to_rpy,
    rpy_to_quat,
)
from eely_reference.schedule import SetpointSchedule

__all__ = [
    "CHANNEL_SIZES",
    "FilterOutput",
    "ReferenceError",
    "ReferenceGenerator",
    "ReferenceParameters",
    "SetpointSchedule",
    "ThirdOrderFilter",
    "body_acceleration",
    "body_rate",
    "orientation_reference",
    "quat_to_rpy",
    "rot_to_rpy",
    "rpy_to_quat",
]
