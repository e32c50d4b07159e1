"""The interface contract: topic names, message types, frames and QoS (SPEC 9).

The driver-facing part (``/eely/state/odometry``, ``/eely/state/joints``,
``/eely/cmd/actuators``) is fixed because a real Eely driver implements it. Internal topics
use standard ROS 2 message types only, so any ROS 2 install, ``rosbags`` and Foxglove
decode them without this package.
"""

from __future__ import annotations

from dataclasses import dataclass

WORLD_FRAME = "world_ned"
"""Inertial frame: x north, y east, z down."""
BASE_FRAME = "eely/base_link"
"""Base (tail) link frame, the odometry child frame."""
HEAD_FRAME = "eely/head_link"
"""End-effector (head) frame, at joint 8."""

CLOCK = "/clock"
ODOMETRY = "/eely/state/odometry"
JOINTS = "/eely/state/joints"
HEAD = "/eely/state/head"
ACTUATORS = "/eely/cmd/actuators"
REFERENCE_HEAD = "/eely/reference/head"
REFERENCE_JOINTS = "/eely/reference/joints"
REFERENCE_SIGMA = "/eely/reference/sigma"
SUPERVISOR_STATUS = "/eely/supervisor/status"
CONTROLLER_STATUS = "/eely/controller/status"
ALLOCATION_STATUS = "/eely/controller/allocation"
SIM_STATUS = "/eely/sim/status"
SIM_TIMING = "/eely/sim/timing"
"""The real-time driver's record of every step (``--realtime``): what answered the state
and when (:data:`SIM_TIMING_NAMES`). Published by the simulator in real-time mode only."""
GROUND_TRUTH_ODOMETRY = "/eely/ground_truth/odometry"
GROUND_TRUTH_JOINTS = "/eely/ground_truth/joints"
APPLIED_ACTUATORS = "/eely/sim/actuators"
WORLD_TOPICS = (GROUND_TRUTH_ODOMETRY, GROUND_TRUTH_JOINTS, APPLIED_ACTUATORS)
"""Published by the simulator of a run with a ``world`` (SPEC 11): the true base odometry
and joint state (the state topics then carry what the sensors give; ``/eely/state/head``
stays ground truth), and what the actuators delivered over each step (``effort``: thruster
forces [N], then joint torques [N m]; the command is ``/eely/cmd/actuators``). The
ground-truth joints' ``effort`` is the delivered joint torque."""
ESTIMATE_ODOMETRY = "/eely/estimate/odometry"
ESTIMATE_JOINTS = "/eely/estimate/joints"
ESTIMATE_TOPICS = (ESTIMATE_ODOMETRY, ESTIMATE_JOINTS)
"""Published in a run with ``estimation`` on (SPEC 15): the state estimate the controller and
the supervisor take instead of the state topics, in their layout (the joints' ``effort``:
the joint torques of the command the prediction took, the step before's, as the state's),
stamped with the state it estimates."""
REFERENCE_TOPICS = {"head": REFERENCE_HEAD, "joints": REFERENCE_JOINTS, "sigma": REFERENCE_SIGMA}
"""The reference topic of each task kind."""
ROBOT_DESCRIPTION = "/robot_description"
"""std_msgs/String: the URDF (:mod:`eely_model.urdf`), latched by the simulator (the driver's
contract: a real driver may publish its own). Not recorded (``eely viz`` writes it into
``viz.mcap``)."""
READY = "/eely/ready"
RECORDER_PROGRESS = "/eely/recorder/progress"
"""rosgraph_msgs/Clock: the stamp up to which the recorder holds every per-step topic (sent
every 20 ms wall time). The simulator never runs more than ``max_record_lag`` ahead of it,
so that a recorder that falls behind (a loaded machine) loses nothing. Not recorded."""

TOPIC_TYPES: dict[str, str] = {
    CLOCK: "rosgraph_msgs/msg/Clock",
    ODOMETRY: "nav_msgs/msg/Odometry",
    JOINTS: "sensor_msgs/msg/JointState",
    HEAD: "geometry_msgs/msg/PoseStamped",
    ACTUATORS: "sensor_msgs/msg/JointState",
    REFERENCE_HEAD: "trajectory_msgs/msg/JointTrajectory",
    REFERENCE_JOINTS: "trajectory_msgs/msg/JointTrajectory",
    REFERENCE_SIGMA: "trajectory_msgs/msg/JointTrajectory",
    SUPERVISOR_STATUS: "sensor_msgs/msg/JointState",
    CONTROLLER_STATUS: "sensor_msgs/msg/JointState",
    ALLOCATION_STATUS: "sensor_msgs/msg/JointState",
    SIM_STATUS: "sensor_msgs/msg/JointState",
    SIM_TIMING: "sensor_msgs/msg/JointState",
    GROUND_TRUTH_ODOMETRY: "nav_msgs/msg/Odometry",
    GROUND_TRUTH_JOINTS: "sensor_msgs/msg/JointState",
    APPLIED_ACTUATORS: "sensor_msgs/msg/JointState",
    ESTIMATE_ODOMETRY: "nav_msgs/msg/Odometry",
    ESTIMATE_JOINTS: "sensor_msgs/msg/JointState",
}
"""Every topic of a run and its ROS 2 message type."""

HEAD_REFERENCE_NAMES = ("x", "y", "z", "roll", "pitch", "yaw")
"""Coordinates of ``/eely/reference/head`` [m, m, m, rad, rad, rad] (ZYX angles)."""
SUPERVISOR_NAMES = ("mode", "setpoint", "sigma", "sigma_dot", "sigma_d", "sigma_d_dot",
                    "sigma_d_ddot", "activation")
"""Entries of ``/eely/supervisor/status`` (``position`` field): mode 1/2, filter set-point,
measured actuation index and its rate [1/s], the filtered reference of the set-based
task with its rate [1/s] and acceleration [1/s^2], and its activation A in [0, 1] (the
switch: 0 in mode 1, 1 in mode 2; smooth: SPEC 13). The status is the supervisor's only
output, so that the controller waits for one message per step, not two."""
LEGACY_SUPERVISOR_NAMES = SUPERVISOR_NAMES[:7]
"""``/eely/supervisor/status`` entries before ``activation`` existed (a switch's status)."""
SET_BASED_NAMES = ("mode", "setpoint", "value", "rate", "reference", "reference_rate",
                   "reference_accel", "activation")
"""The entries of any other set-based task in ``/eely/supervisor/status``, each name
prefixed with the task's component and a slash (``q3_limit/mode``): the same eight as
:data:`SUPERVISOR_NAMES` in the same order, for the task's own coordinate."""
STATUS_SIZE = len(SUPERVISOR_NAMES)
"""Entries of ``/eely/supervisor/status`` per set-based task."""


def supervisor_names(set_based: tuple[str, ...] = ("sigma",)) -> tuple[str, ...]:
    """``/eely/supervisor/status``'s entries for the set-based tasks ``set_based``.

    In priority order, :data:`STATUS_SIZE` per task: the actuation index's (``sigma``) are
    :data:`SUPERVISOR_NAMES`, another task's :data:`SET_BASED_NAMES` prefixed with its name.
    """
    out: list[str] = []
    for name in set_based:
        out += (SUPERVISOR_NAMES if name == "sigma"
                else [f"{name}/{entry}" for entry in SET_BASED_NAMES])
    return tuple(out)
ALLOCATION_NAMES = ("residual", "saturated", "status", "scale")
"""Entries of ``/eely/controller/allocation`` (``position`` field), one message per step:
``||B u - tau||`` (N and N m), the number of actuators at or beyond a limit, the status code
(0 inside the limits, 1 beyond them (``dls``), 2 redistributed within them, 3 scaled by
priority, 4 solver fallback) and the smallest task scale alpha (1: every task met)."""
SIM_STATUS_NAMES = ("command_timeouts", "rejected_commands", "foreign_publishers")
"""Entries of ``/eely/sim/status`` (``position`` field): counters since the start (the
publishers of a control topic that are not the run's own: :data:`CONTROL_PUBLISHERS`)."""
LEGACY_SIM_STATUS_NAMES = ("command_timeouts", "rejected_commands")
"""``/eely/sim/status`` entries of bags recorded before ``foreign_publishers`` existed."""
SIM_TIMING_NAMES = ("latency", "held", "answered", "tick_delay")
"""Entries of ``/eely/sim/timing`` (``position`` field), one message per step k, stamped with
the state of step k: the latency [s] from that stamp (the state's sample instant on the
driver's clock) to the arrival of the command answering it (0 if none came); 1 if the step
applied the previous command because that answer had not arrived when the step was taken
(else 0); 1 if the answer arrived at all (within :data:`TIMING_WINDOW_STEPS` steps); and
how late [s] the driver took the step, after its instant on the wall clock."""
TIMING_WINDOW_STEPS = 50
"""Steps the real-time driver waits for a late answer before it records the step unanswered
(``/eely/sim/timing`` trails the state by this many steps)."""
CONTROL_PUBLISHERS = {ACTUATORS: ("eely_controller",), ODOMETRY: ("eely_sim",),
                      JOINTS: ("eely_sim",), CLOCK: ("eely_sim",)}
"""The control topics and the nodes of a run that publish them: any other publisher on one
of them is a foreign publisher (noticed, logged and counted by the simulator)."""
ACTUATION_INDEX_NAME = "actuation_index"
"""Last entry of ``/eely/controller/status``: sigma (position) and sigma_dot (velocity)."""


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile as data (converted to ``rclpy.qos.QoSProfile`` by the nodes).

    Attributes
    ----------
    reliability : ``reliable`` or ``best_effort``.
    durability : ``volatile`` or ``transient_local``.
    depth : history depth (keep-last).
    """

    reliability: str = "reliable"
    durability: str = "volatile"
    depth: int = 10


CONTROL_QOS = QosSpec("reliable", "volatile", 1000)
"""State, command, reference and status topics: reliable, keep last 1000 (2 s at full rate),
so that a subscriber that falls behind for a moment (the recorder on a loaded machine)
loses nothing."""
CLOCK_QOS = QosSpec("reliable", "volatile", 1000)
"""``/clock``: reliable, as deep as the others."""
LOOP_SUB_QOS = QosSpec("best_effort", "volatile", 1000)
"""What the nodes of the lockstep loop subscribe with (state, command, references, supervisor
status, ``/clock``): best effort, as ROS 2 subscribes sensor data. Every publisher offers
reliable delivery (the recorder and any tool can have it), but a reliable subscription costs
acknowledgements on every message.
These subscribers keep up with the loop by construction (nothing is queued beyond the step
in flight), and on one machine the samples go through shared memory, so none is lost; a
lost one would show as a command timeout, logged and counted. A best-effort subscription
also matches a best-effort publisher (a driver that sends sensor-data QoS)."""

TOPIC_QOS: dict[str, QosSpec] = {t: (CLOCK_QOS if t == CLOCK else CONTROL_QOS)
                                 for t in TOPIC_TYPES}
"""The QoS each topic is offered with."""
DESCRIPTION_QOS = QosSpec("reliable", "transient_local", 1)
"""``/robot_description``: latched, as robot_state_publisher offers it, so that a viewer or
tool started at any time gets it."""
READY_QOS = QosSpec("reliable", "transient_local", 1)
"""``/eely/ready`` (std_msgs/String, the node's name): each node latches it once it is
warmed up and subscribed (the recorder once its bag is open); the simulator starts when
every expected node has announced itself."""

TOPIC_CONTENT: dict[str, str] = {
    CLOCK: "simulated time (the simulator only; a real driver publishes none)",
    ODOMETRY: f"base (tail) pose in `{WORLD_FRAME}` (x north, y east, z down), twist in the "
              f"base frame [m/s, rad/s], `child_frame_id` `{BASE_FRAME}`; with a world, what "
              "the sensors give",
    JOINTS: "`joint1`..`joint8`: position [rad], velocity [rad/s], effort = applied torque "
            "[N m]",
    HEAD: f"head (end-effector) pose, ground truth, `{WORLD_FRAME}`",
    ACTUATORS: "`thruster1`..`thruster7` then `joint1`..`joint8` in `effort` [N, N m]; "
               "`header.stamp` = the stamp of the state it answers",
    REFERENCE_HEAD: f"one point: `{' '.join(HEAD_REFERENCE_NAMES)}` [m, rad] with rates and "
                    "accelerations (filtered)",
    REFERENCE_JOINTS: "one point: `joint1`..`joint8` [rad] with rates and accelerations",
    REFERENCE_SIGMA: "one point: `sigma` with rate and acceleration (only for an equality "
                     "sigma task)",
    SUPERVISOR_STATUS: f"`position` = [{', '.join(SUPERVISOR_NAMES)}] per set-based task "
                       "(another task's entries prefixed with its name): its mode, set-point, "
                       "value, rate, filtered reference and activation (A in [0, 1]; the "
                       "switch: 0 or 1); bags of an older layout have the first seven, read "
                       "as the switch",
    CONTROLLER_STATUS: f"names = task components (`x y z ex ey ez`, `q1`.., `sigma`) and "
                       f"`{ACTUATION_INDEX_NAME}`; `position` = errors (m, quaternion vector "
                       "part, rad, -) and sigma; `velocity` = their rates",
    ALLOCATION_STATUS: f"`position` = [{', '.join(ALLOCATION_NAMES)}]: `||B u - tau||`, "
                       "actuators at a limit, status (0 inside the limits, 1 beyond them with "
                       "dls, 2 redistributed, 3 scaled, 4 solver fallback), smallest task scale",
    SIM_STATUS: f"`position` = [{', '.join(SIM_STATUS_NAMES)}] counted since the start; at "
                "the first step, whenever a count changes, and at the end (stamped one step "
                "after the last state); bags of an older layout have the first two",
    SIM_TIMING: f"real-time mode only: `position` = [{', '.join(SIM_TIMING_NAMES)}] per step",
    GROUND_TRUTH_ODOMETRY: "only with a `world`: the true base state",
    GROUND_TRUTH_JOINTS: "only with a `world`: the true joint state; effort = delivered "
                         "torques",
    APPLIED_ACTUATORS: "only with a `world`: what the actuators delivered over the step, "
                       "laid out as the command [N, N m]",
    ESTIMATE_ODOMETRY: "only with `estimation.filter: kalman`: the base state estimate the "
                       "controller and supervisor take, in the state topic's layout",
    ESTIMATE_JOINTS: "only with `estimation.filter: kalman`: the joint state estimate; effort "
                     "= the torques the prediction took",
    ROBOT_DESCRIPTION: "std_msgs/String: the URDF, latched by the simulator (not recorded)",
    READY: "std_msgs/String: each node's name, latched once it is warmed up and its "
           "endpoints are matched (not recorded)",
    RECORDER_PROGRESS: "rosgraph_msgs/Clock: the stamp up to which the recorder holds every "
                       "per-step topic, every 20 ms (not recorded)",
}
"""What each topic carries, its units and frames (the documentation's topic reference)."""
