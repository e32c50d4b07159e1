"""A joint-limit task: one joint's angle as a scalar task, set-based within its limits.

The study's set-based method (SPEC 6: the actuation index kept above sigma_min) applied to
a second kind of task: a joint j with limits ``[-q_max, q_max]`` is left free while its
angle is inside them or moving back in (the extended tangent cone), and inserted in the
hierarchy with its set-point at the limit it reached otherwise (Moe, Antonelli, Teel,
Pettersen and Schrimpf, "Set-based tasks within the singularity-robust multiple task-priority
inverse kinematics framework", Frontiers in Robotics and AI, 2016, joint limits as
set-based tasks). In a scenario::

    tasks:
      - kind: joint_limit
        options: {joint: 3}
        set_based: {lower_deg: -90.0, upper_deg: 90.0}

Its terms are those of the joints task's row j [6.19]: ``e = q_j - q_d``, ``J = e_(6+j)``
(a row of ``[0 I]``), ``h = -q_dd_d``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from eely_model import ModelEvaluation
from eely_osf_controller.errors import ControllerError
from eely_osf_controller.tasks import TaskKind, TaskTerms
from eely_reference.filter import FilterOutput


class JointLimitTask(TaskKind):
    """One joint's angle [rad]: a scalar task, meant to be set-based within its limits."""

    name = "joint_limit"
    channel = "joints"                 # scheduled: row j of the joints reference
    unit = "deg"
    measured_from_state = True         # the joint's angle and rate: the state alone
    # A set-based task's law keeps running while the task is off (SPEC 6), on a reference
    # that lags the measured angle (the filter's): an integral of that lag winds up over the
    # whole run and meets the task's activation with a torque no actuator gives. So no
    # integral action here: the joints task's gains (SPEC 4) otherwise.
    default_gains = {
        "pid": {"kp": 25.0, "kd": 2.5, "ki": 0.0, "k_dis": 4.0},
        "sta": {"alpha_m": 0.005, "eps1": 0.0, "omega1": 3.5, "lambda1": 0.0,
                "gamma1": 1.0},
        "gsta": {"k1": 2.0, "k2": 0.0, "beta": 15.0},
        "blsmc": {"k": 4.0, "phi": 0.5, "lam": 0.5, "mu": 0.0},
    }

    def configure(self, options: Mapping[str, Any]) -> tuple[str, ...]:
        """``options: {joint: j}``, j in 1 .. n_q; the component ``q<j>_limit``."""
        self.no_options(options, ("joint",))
        j = options.get("joint")
        if isinstance(j, bool) or not isinstance(j, int) or not 1 <= j <= self.n_joints:
            raise ControllerError(f"{self.field}.options.joint: must be an integer in "
                                  f"[1, {self.n_joints}], got {j!r}")
        self.joint = j - 1
        self.row = np.zeros((1, self.layout.n_zeta))
        self.row[0, 6 + self.joint] = 1.0
        self.row.flags.writeable = False
        return (f"q{j}_limit",)

    def reference(self, channel: FilterOutput) -> FilterOutput:
        """Row j of the joints reference."""
        j = self.joint
        return FilterOutput(channel.value[j:j + 1], channel.rate[j:j + 1],
                            channel.accel[j:j + 1])

    def terms(self, x: np.ndarray, ev: ModelEvaluation, ref: FilterOutput) -> TaskTerms:
        """``e = q_j - q_d``, ``e_dot = q_dot_j - q_d_dot``, ``J = e_(6+j)``, ``h = -q_dd_d``."""
        q, qd = self.measure(x, ev)
        return TaskTerms(np.array([q - ref.value[0]]), np.array([qd - ref.rate[0]]),
                         self.row, np.array([-ref.accel[0]]))

    def measure(self, x: np.ndarray, ev: ModelEvaluation | None) -> tuple[float, float]:
        """The joint's angle [rad] and rate [rad/s]."""
        lay = self.layout
        return float(x[lay.q.start + self.joint]), float(x[lay.q_dot.start + self.joint])
