"""numpy <-> message conversions for every topic of a run (SPEC 9).

:class:`RunMessages` holds one :class:`~eely_msgs_py.cdr.CdrTemplate` per topic, laid out
for a run's joint, thruster and task-component names, and converts between numpy values
and serialized CDR messages; the validated decoding of each input kind is
:mod:`eely_msgs_py.codec`'s. Nothing else in the project builds or parses messages.

Conventions: quaternions are ``[w, x, y, z]`` on the numpy side and ``(x, y, z, w)`` in the
messages; stamps are integer nanoseconds of simulated (or driver) time.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from eely_model.errors import StateError
from eely_model.jit import kernel
from eely_model.kinematics import head_pose_of_state
from eely_model.layout import POSE_SIZE, POSITION_SIZE, TWIST_SIZE, layout
from eely_model.linalg import all_finite
from eely_msgs_py import topics as T
from eely_msgs_py.cdr import CdrTemplate, PlacedMessage
from eely_msgs_py.errors import MessageError


def _header(t: CdrTemplate, frame: str) -> CdrTemplate:
    return t.add_time("stamp").add_string(frame)


def _joint_state(topic: str, names: Sequence[str], n_pos: int, n_vel: int, n_eff: int,
                 frame: str = "") -> CdrTemplate:
    t = _header(CdrTemplate(topic), frame).add_strings(names)
    return t.add_f64("position", n_pos).add_f64("velocity", n_vel).add_f64("effort", n_eff)


def _odometry(topic: str) -> CdrTemplate:
    return (_header(CdrTemplate(topic), T.WORLD_FRAME).add_string(T.BASE_FRAME)
            .add_f64("pose", 7, sequence=False).add_f64("pose_covariance", 36, sequence=False)
            .add_f64("twist", 6, sequence=False).add_f64("twist_covariance", 36, sequence=False))


def _trajectory(topic: str, names: Sequence[str], frame: str = "") -> CdrTemplate:
    n = len(names)
    t = _header(CdrTemplate(topic), frame).add_strings(names).add_u32(1)
    t.add_f64("positions", n).add_f64("velocities", n).add_f64("accelerations", n)
    t.add_f64("effort", 0)
    return t.add_u32(0).add_u32(0)          # time_from_start = 0 (int32 sec, uint32 nanosec)


class RunMessages:
    """Per-run codecs of every topic.

    Parameters
    ----------
    joint_names : e.g. ``joint1``..``joint8``.
    thruster_names : e.g. ``thruster1``..``thruster7``.
    components : controller task components (``x y z ex ey ez``, ``q1``.., ``sigma``).
    set_based : the set-based tasks' components, in priority order (the supervisor's
        status, :func:`~eely_msgs_py.topics.supervisor_names`).
    """

    def __init__(self, joint_names: Sequence[str], thruster_names: Sequence[str],
                 components: Sequence[str] = (), set_based: Sequence[str] = ("sigma",)
                 ) -> None:
        self.joint_names = tuple(joint_names)
        self.thruster_names = tuple(thruster_names)
        self.components = tuple(components)
        self.set_based = tuple(set_based)
        self.supervisor_names = T.supervisor_names(self.set_based)
        n_q = len(self.joint_names)
        self.n_q = n_q
        n_u = len(self.thruster_names) + n_q
        self.templates: dict[str, CdrTemplate] = {
            T.CLOCK: CdrTemplate(T.CLOCK).add_time("clock"),
            T.ODOMETRY: _odometry(T.ODOMETRY),
            T.JOINTS: _joint_state(T.JOINTS, self.joint_names, n_q, n_q, n_q),
            T.GROUND_TRUTH_ODOMETRY: _odometry(T.GROUND_TRUTH_ODOMETRY),
            T.GROUND_TRUTH_JOINTS: _joint_state(T.GROUND_TRUTH_JOINTS, self.joint_names, n_q,
                                                n_q, n_q),
            T.APPLIED_ACTUATORS: _joint_state(T.APPLIED_ACTUATORS,
                                              self.thruster_names + self.joint_names, 0, 0, n_u),
            T.HEAD: _header(CdrTemplate(T.HEAD), T.WORLD_FRAME).add_f64("pose", 7, False),
            T.ACTUATORS: _joint_state(T.ACTUATORS, self.thruster_names + self.joint_names, 0, 0,
                                      len(self.thruster_names) + n_q),
            T.REFERENCE_HEAD: _trajectory(T.REFERENCE_HEAD, T.HEAD_REFERENCE_NAMES,
                                          T.WORLD_FRAME),
            T.REFERENCE_JOINTS: _trajectory(T.REFERENCE_JOINTS, self.joint_names),
            T.REFERENCE_SIGMA: _trajectory(T.REFERENCE_SIGMA, ("sigma",)),
            T.SUPERVISOR_STATUS: _joint_state(T.SUPERVISOR_STATUS, self.supervisor_names,
                                              len(self.supervisor_names), 0, 0),
            T.CONTROLLER_STATUS: _joint_state(
                T.CONTROLLER_STATUS, (*self.components, T.ACTUATION_INDEX_NAME),
                len(self.components) + 1, len(self.components) + 1, 0),
            T.ALLOCATION_STATUS: _joint_state(T.ALLOCATION_STATUS, T.ALLOCATION_NAMES,
                                              len(T.ALLOCATION_NAMES), 0, 0),
            T.SIM_STATUS: _joint_state(T.SIM_STATUS, T.SIM_STATUS_NAMES,
                                       len(T.SIM_STATUS_NAMES), 0, 0),
            T.SIM_TIMING: _joint_state(T.SIM_TIMING, T.SIM_TIMING_NAMES,
                                       len(T.SIM_TIMING_NAMES), 0, 0),
            T.ESTIMATE_ODOMETRY: _odometry(T.ESTIMATE_ODOMETRY),
            T.ESTIMATE_JOINTS: _joint_state(T.ESTIMATE_JOINTS, self.joint_names, n_q, n_q, n_q),
        }
        self._own = {topic: t.place() for topic, t in self.templates.items()}
        self.layout = layout(n_q)
        self.reference_names: dict[str, tuple[str, ...]] = {
            T.REFERENCE_HEAD: T.HEAD_REFERENCE_NAMES, T.REFERENCE_JOINTS: self.joint_names,
            T.REFERENCE_SIGMA: ("sigma",)}
        """Coordinate names of each reference topic."""

    # ------------------------------------------------------------------ encode
    # Each message kind has a ``put_*`` that writes its values into a laid-out message
    # (:class:`~eely_msgs_py.cdr.PlacedMessage`: one of this object's own, or one of the
    # in-process runner's batch, :class:`~eely_msgs_py.bag.RecordBatch`), and a builder that
    # puts them into its own and returns the bytes: the same bytes for the same values.
    def _encoded(self, m: PlacedMessage, stamp_ns: int) -> bytes:
        m.stamp(stamp_ns)
        return m.tobytes()

    def clock(self, stamp_ns: int) -> bytes:
        """``rosgraph_msgs/Clock``."""
        return self._encoded(self._own[T.CLOCK], stamp_ns)

    def put_odometry(self, m: PlacedMessage, x: np.ndarray) -> PlacedMessage:
        """Write the odometry of state ``x`` into ``m`` (see :meth:`odometry`)."""
        lay = self.layout
        if x.shape != (lay.n_x,):
            raise MessageError(f"{m.template.name}: a state of {lay.n_x} values expected, got "
                               f"shape {x.shape}")
        odometry_into(m.views["pose"], m.views["twist"], np.ascontiguousarray(x, dtype=float),
                      self.n_q)
        return m

    def odometry(self, stamp_ns: int, x: np.ndarray, topic: str = T.ODOMETRY) -> bytes:
        """``nav_msgs/Odometry``: base pose in world_ned, body twist in eely/base_link.

        ``topic``: the state topic, or :data:`~eely_msgs_py.topics.GROUND_TRUTH_ODOMETRY`.
        The covariances are zero.
        """
        return self._encoded(self.put_odometry(self._own[topic], x), stamp_ns)

    def put_joints(self, m: PlacedMessage, x: np.ndarray, effort: np.ndarray) -> PlacedMessage:
        """Write the joint state of ``x`` and the joint torques into ``m`` (:meth:`joints`)."""
        lay = self.layout
        m.put("position", x[lay.q])
        m.put("velocity", x[lay.q_dot])
        m.put("effort", effort)
        return m

    def joints(self, stamp_ns: int, x: np.ndarray, effort: np.ndarray,
               topic: str = T.JOINTS) -> bytes:
        """``sensor_msgs/JointState``: positions [rad], velocities [rad/s], torques [N m].

        ``topic``: the state topic, :data:`~eely_msgs_py.topics.GROUND_TRUTH_JOINTS` or
        :data:`~eely_msgs_py.topics.ESTIMATE_JOINTS`.
        """
        return self._encoded(self.put_joints(self._own[topic], x, effort), stamp_ns)

    def put_head(self, m: PlacedMessage, position: np.ndarray,
                 quaternion: np.ndarray) -> PlacedMessage:
        """Write the head pose into ``m`` (see :meth:`head`)."""
        if position.shape != (3,) or quaternion.shape != (4,):
            raise MessageError(f"{m.template.name}.pose: a (3,) position and a (4,) "
                               f"quaternion expected, got {position.shape} and "
                               f"{quaternion.shape}")
        head_into(m.views["pose"], np.ascontiguousarray(position, dtype=float),
                  np.ascontiguousarray(quaternion, dtype=float))
        return m

    def head(self, stamp_ns: int, position: np.ndarray, quaternion: np.ndarray) -> bytes:
        """``geometry_msgs/PoseStamped``: head pose in world_ned (quaternion wxyz in)."""
        return self._encoded(self.put_head(self._own[T.HEAD], position, quaternion), stamp_ns)

    def put_actuators(self, m: PlacedMessage, u: np.ndarray) -> PlacedMessage:
        """Write the actuator values into ``m`` (see :meth:`actuators`)."""
        m.put("effort", u)
        return m

    def actuators(self, stamp_ns: int, u: np.ndarray, topic: str = T.ACTUATORS) -> bytes:
        """``sensor_msgs/JointState`` command: thruster forces [N] then joint torques [N m].

        ``topic``: the command, or :data:`~eely_msgs_py.topics.APPLIED_ACTUATORS` (what the
        actuators delivered).
        """
        return self._encoded(self.put_actuators(self._own[topic], u), stamp_ns)

    def put_reference(self, m: PlacedMessage, value: np.ndarray, rate: np.ndarray,
                      accel: np.ndarray) -> PlacedMessage:
        """Write a one-point reference into ``m`` (see :meth:`reference`)."""
        m.put("positions", value)
        m.put("velocities", rate)
        m.put("accelerations", accel)
        return m

    def reference(self, topic: str, stamp_ns: int, value: np.ndarray, rate: np.ndarray,
                  accel: np.ndarray) -> bytes:
        """``trajectory_msgs/JointTrajectory`` with one point (value, rate, acceleration)."""
        return self._encoded(self.put_reference(self._own[topic], value, rate, accel),
                             stamp_ns)

    def put_supervisor(self, m: PlacedMessage, mode: int, setpoint: float, sigma: float,
                       sigma_dot: float, reference: Sequence[Any],
                       activation: float | None = None, slot: int = 0) -> PlacedMessage:
        """Write set-based task ``slot``'s status into ``m`` (see :meth:`supervisor`)."""
        if len(reference) != 3:
            raise MessageError(f"{m.template.name}: the reference is (value, rate, accel), "
                               f"got {len(reference)} entries")
        if not 0 <= slot < len(self.set_based):
            raise MessageError(f"{m.template.name}: set-based task {slot} of "
                               f"{len(self.set_based)}")
        value, rate, accel = (float(np.asarray(r).reshape(-1)[0]) for r in reference)
        at = slot * T.STATUS_SIZE
        supervisor_into(m.views["position"][at:at + T.STATUS_SIZE], float(mode),
                        float(setpoint), float(sigma), float(sigma_dot), value, rate, accel,
                        float(mode == 2) if activation is None else float(activation))
        return m

    def supervisor(self, stamp_ns: int, mode: int, setpoint: float, sigma: float,
                   sigma_dot: float, reference: Sequence[Any],
                   activation: float | None = None) -> bytes:
        """``sensor_msgs/JointState`` status of one set-based task (:meth:`statuses`)."""
        return self.statuses(stamp_ns, [(mode, setpoint, sigma, sigma_dot, reference,
                                         activation)])

    def statuses(self, stamp_ns: int, tasks: Sequence[Sequence[Any]]) -> bytes:
        """``sensor_msgs/JointState`` status of every set-based task (``supervisor_names``).

        ``tasks``: per set-based task ``(mode, setpoint, value, rate, reference,
        activation)``: mode 1 or 2, the filter's set-point, the measured value and rate,
        the filtered ``(value, rate, accel)`` (scalars or (1,) arrays), and the activation
        A in [0, 1] (None: the switch's, 1 in mode 2 and 0 in mode 1).
        """
        if len(tasks) != len(self.set_based):
            raise MessageError(f"{T.SUPERVISOR_STATUS}: {len(self.set_based)} set-based "
                               f"tasks' statuses expected, got {len(tasks)}")
        m = self._own[T.SUPERVISOR_STATUS]
        for slot, (mode, setpoint, value, rate, reference, activation) in enumerate(tasks):
            self.put_supervisor(m, mode, setpoint, value, rate, reference, activation, slot)
        return self._encoded(m, stamp_ns)

    def put_controller(self, m: PlacedMessage, e: np.ndarray, e_dot: np.ndarray,
                       sigma: float, sigma_dot: float) -> PlacedMessage:
        """Write the controller's status into ``m`` (see :meth:`controller`)."""
        position, velocity = m.views["position"], m.views["velocity"]
        if e.shape != (position.size - 1,) or e_dot.shape != e.shape:
            raise MessageError(f"{m.template.name}: task errors and rates of "
                               f"{position.size - 1} values expected, got {e.shape} and "
                               f"{e_dot.shape}")
        controller_into(position, velocity, np.ascontiguousarray(e, dtype=float),
                        np.ascontiguousarray(e_dot, dtype=float), float(sigma),
                        float(sigma_dot))
        return m

    def controller(self, stamp_ns: int, e: np.ndarray, e_dot: np.ndarray, sigma: float,
                   sigma_dot: float) -> bytes:
        """``sensor_msgs/JointState`` status: task errors (position), rates (velocity)."""
        return self._encoded(self.put_controller(self._own[T.CONTROLLER_STATUS], e, e_dot,
                                                 sigma, sigma_dot), stamp_ns)

    def put_allocation(self, m: PlacedMessage, residual: float, saturated: int, status: int,
                       scale: float) -> PlacedMessage:
        """Write the allocation's status into ``m`` (see :meth:`allocation`)."""
        allocation_into(m.views["position"], float(residual), float(saturated),
                        float(status), float(scale))
        return m

    def allocation(self, stamp_ns: int, residual: float, saturated: int, status: int,
                   scale: float) -> bytes:
        """``sensor_msgs/JointState`` allocation status (``topics.ALLOCATION_NAMES``)."""
        return self._encoded(self.put_allocation(self._own[T.ALLOCATION_STATUS], residual,
                                                 saturated, status, scale), stamp_ns)

    def sim_status(self, stamp_ns: int, timeouts: int, rejected: int,
                   foreign_publishers: int = 0) -> bytes:
        """``sensor_msgs/JointState`` status of the simulator (``topics.SIM_STATUS_NAMES``).

        Command timeouts, rejected commands, foreign publishers on control topics.
        """
        m = self._own[T.SIM_STATUS]
        m.put("position", np.array([float(timeouts), float(rejected),
                                    float(foreign_publishers)]))
        return self._encoded(m, stamp_ns)

    def sim_timing(self, stamp_ns: int, latency_s: float, held: bool, answered: bool,
                   tick_delay_s: float) -> bytes:
        """``sensor_msgs/JointState`` timing of one real-time step (``topics.SIM_TIMING_NAMES``)."""
        m = self._own[T.SIM_TIMING]
        m.put("position", np.array([latency_s, float(held), float(answered), tick_delay_s]))
        return self._encoded(m, stamp_ns)

    # ------------------------------------------------------------------ decode
    def decode(self, topic: str, data: bytes | memoryview, check: bool = False
               ) -> dict[str, object]:
        """Slot values of a message on ``topic`` (see :class:`CdrTemplate.decode`)."""
        try:
            template = self.templates[topic]
        except KeyError:
            raise MessageError(f"{topic}: not a topic of this run") from None
        return template.decode(data, check)


_NONE = np.zeros((1, 0))


class StepRows(NamedTuple):
    """What a run records at each of up to n steps: row i is a step's values.

    Filled by the in-process runner (its blocks of steps, or one step at a time) and
    written into the messages by :class:`StepMessages`.

    Attributes
    ----------
    x : (n, n_x) the measured state (what the state topics carry).
    truth : (n, n_x) the true state (the ground-truth topics; the head pose).
    effort, true_effort : (n, n_q) the joint torques commanded and delivered over the step
        before [N m].
    head_ref, joint_ref, sigma_ref : (n, 3, 6), (n, 3, n_q), (n, 3, 1) the scheduled
        references (value, rate, accel) of each channel.
    supervisor : (n, 8 k) ``/eely/supervisor/status``'s entries of the k set-based tasks
        (:func:`~eely_msgs_py.topics.supervisor_names`, :func:`supervisor_into`).
    e, e_dot : (n, m) the task errors and rates; sigma, sigma_dot : (n,) the controller's
        actuation index and its rate.
    u : (n, n_u) the command. allocation : (n, 4) ``/eely/controller/allocation``'s
        entries (:func:`allocation_into`).
    delivered : (n, n_u) what the actuators delivered over the step.
    estimate : (n, n_x) the state estimate the controller took (``estimation`` on).
    """

    x: np.ndarray
    truth: np.ndarray
    effort: np.ndarray
    true_effort: np.ndarray
    head_ref: np.ndarray
    joint_ref: np.ndarray
    sigma_ref: np.ndarray
    supervisor: np.ndarray
    e: np.ndarray
    e_dot: np.ndarray
    sigma: np.ndarray
    sigma_dot: np.ndarray
    u: np.ndarray
    allocation: np.ndarray
    delivered: np.ndarray
    estimate: np.ndarray


def step_rows(n: int, n_q: int, n_t: int, m: int, set_based: int = 1) -> StepRows:
    """Zeroed :class:`StepRows` of ``n`` steps.

    ``n_q`` joints, ``n_t`` thrusters, ``m`` task rows and ``set_based`` set-based tasks.
    """
    lay = layout(n_q)
    n_x, n_u = lay.n_x, n_t + n_q
    return StepRows(np.zeros((n, n_x)), np.zeros((n, n_x)), np.zeros((n, n_q)),
                    np.zeros((n, n_q)), np.zeros((n, 3, 6)), np.zeros((n, 3, n_q)),
                    np.zeros((n, 3, 1)), np.zeros((n, T.STATUS_SIZE * set_based)),
                    np.zeros((n, m)), np.zeros((n, m)), np.zeros(n), np.zeros(n),
                    np.zeros((n, n_u)), np.zeros((n, len(T.ALLOCATION_NAMES))),
                    np.zeros((n, n_u)), np.zeros((n, n_x)))


class MessageViews(NamedTuple):
    """The float fields of steps' messages, where :func:`put_row` writes them.

    (n, size) arrays, a row per step (one row: a laid-out message's own values; more: the
    rows the analysis reads, :mod:`eely_bringup.run_records`); both as plain tuples.

    Each (n, 0) for a message the run does not record. ``odometry_*``,
    ``joints_*``, ``head_pose``: the state topics and the head; ``true_*``: the ground
    truth; ``head_ref_*``, ``joint_ref_*``, ``sigma_ref_*``: the references' positions,
    velocities and accelerations; ``supervisor``, ``controller_*``, ``actuators``,
    ``allocation``: the statuses and the command; ``estimate_*``: the state estimate.
    """

    odometry_pose: np.ndarray
    odometry_twist: np.ndarray
    joints_position: np.ndarray
    joints_velocity: np.ndarray
    joints_effort: np.ndarray
    head_pose: np.ndarray
    true_pose: np.ndarray
    true_twist: np.ndarray
    true_position: np.ndarray
    true_velocity: np.ndarray
    true_effort: np.ndarray
    head_ref_value: np.ndarray
    head_ref_rate: np.ndarray
    head_ref_accel: np.ndarray
    joint_ref_value: np.ndarray
    joint_ref_rate: np.ndarray
    joint_ref_accel: np.ndarray
    sigma_ref_value: np.ndarray
    sigma_ref_rate: np.ndarray
    sigma_ref_accel: np.ndarray
    supervisor: np.ndarray
    controller_position: np.ndarray
    controller_velocity: np.ndarray
    actuators: np.ndarray
    allocation: np.ndarray
    estimate_pose: np.ndarray
    estimate_twist: np.ndarray
    estimate_position: np.ndarray
    estimate_velocity: np.ndarray
    estimate_effort: np.ndarray


_HEAD_REF, _JOINT_REF, _SIGMA_REF = (T.REFERENCE_TOPICS[k] for k in ("head", "joints", "sigma"))
VIEW_SLOTS: tuple[tuple[str, str], ...] = (
    (T.ODOMETRY, "pose"), (T.ODOMETRY, "twist"), (T.JOINTS, "position"),
    (T.JOINTS, "velocity"), (T.JOINTS, "effort"), (T.HEAD, "pose"),
    (T.GROUND_TRUTH_ODOMETRY, "pose"), (T.GROUND_TRUTH_ODOMETRY, "twist"),
    (T.GROUND_TRUTH_JOINTS, "position"), (T.GROUND_TRUTH_JOINTS, "velocity"),
    (T.GROUND_TRUTH_JOINTS, "effort"), (_HEAD_REF, "positions"), (_HEAD_REF, "velocities"),
    (_HEAD_REF, "accelerations"), (_JOINT_REF, "positions"), (_JOINT_REF, "velocities"),
    (_JOINT_REF, "accelerations"), (_SIGMA_REF, "positions"), (_SIGMA_REF, "velocities"),
    (_SIGMA_REF, "accelerations"), (T.SUPERVISOR_STATUS, "position"),
    (T.CONTROLLER_STATUS, "position"), (T.CONTROLLER_STATUS, "velocity"),
    (T.ACTUATORS, "effort"), (T.ALLOCATION_STATUS, "position"),
    (T.ESTIMATE_ODOMETRY, "pose"), (T.ESTIMATE_ODOMETRY, "twist"),
    (T.ESTIMATE_JOINTS, "position"), (T.ESTIMATE_JOINTS, "velocity"),
    (T.ESTIMATE_JOINTS, "effort"))
"""``(topic, slot)`` of each :class:`MessageViews` field, in its order."""


class StepMessages:
    """Writes :class:`StepRows` rows into a run's laid-out messages, a step per call.

    Each message gets what its :class:`RunMessages` ``put_*`` writes (the same per-message
    kernels), for every message of a step in one compiled call (:func:`put_row`).

    Parameters
    ----------
    msgs : the run's codecs.
    messages : topic -> the laid-out message it is written into (a
        :class:`~eely_msgs_py.bag.RecordBatch`'s): the state, head, controller, actuators
        and allocation topics, and those of the ground truth, the references and the
        supervisor where the run records them.
    axes, lengths : the model's joint axes and link lengths (the head pose's kinematics).
    rows : the rows it writes from; their sizes are checked against the messages here.
    """

    def __init__(self, msgs: RunMessages, messages: dict[str, PlacedMessage],
                 axes: np.ndarray, lengths: np.ndarray, rows: StepRows) -> None:
        self.msgs = msgs
        self.messages = messages
        self.axes = np.ascontiguousarray(axes, dtype=float)
        self.lengths = np.ascontiguousarray(lengths, dtype=float)

        views = MessageViews(*(
            _NONE if messages.get(topic) is None else messages[topic].views[name].reshape(1, -1)
            for topic, name in VIEW_SLOTS))
        n = rows.x.shape[0]
        wanted = {"supervisor": rows.supervisor.shape[1],
                  "head_ref_value": rows.head_ref.shape[2],
                  "joint_ref_value": rows.joint_ref.shape[2],
                  "sigma_ref_value": rows.sigma_ref.shape[2],
                  "controller_position": rows.e.shape[1] + 1, "actuators": rows.u.shape[1],
                  "joints_position": rows.effort.shape[1]}
        for name, size in wanted.items():
            got = getattr(views, name)
            if got.size not in (0, size):
                raise MessageError(f"{name}: the run's rows hold {size} values a step, its "
                                   f"message {got.size}")
        self.views = views
        self.rows = rows
        self._args = (tuple(views), tuple(rows))
        self.size = n

    def put(self, i: int) -> None:
        """Write row ``i`` of the rows into the messages.

        Raises :class:`~eely_model.errors.StateError` if its true state is not finite.
        """
        if not put_row(*self._args, i, 0, self.axes, self.lengths):
            raise StateError(f"x: every entry must be finite, got {self.rows.truth[i]}")


@kernel
def fill(dst: np.ndarray, src: np.ndarray) -> None:
    """``dst[:] = src`` (an empty ``dst``: a message not recorded, nothing)."""
    for i in range(dst.shape[0]):
        dst[i] = src[i]


@kernel
def odometry_into(pose: np.ndarray, twist: np.ndarray, x: np.ndarray, n_q: int) -> None:
    """The odometry of ``x`` (layout t_b, p_b, q, nu_b, q_dot): pose (7,), twist (6,)."""
    for i in range(POSITION_SIZE):
        pose[i] = x[i]
    pose[3] = x[4]                               # wxyz -> xyzw
    pose[4] = x[5]
    pose[5] = x[6]
    pose[6] = x[3]
    for i in range(TWIST_SIZE):
        twist[i] = x[POSE_SIZE + n_q + i]


@kernel
def joints_into(position: np.ndarray, velocity: np.ndarray, effort_out: np.ndarray,
                x: np.ndarray, effort: np.ndarray, n_q: int) -> None:
    """A joint state: q and q_dot of ``x``, the joint torques ``effort``."""
    q0 = POSE_SIZE
    qd0 = POSE_SIZE + n_q + TWIST_SIZE
    for i in range(n_q):
        position[i] = x[q0 + i]
        velocity[i] = x[qd0 + i]
        effort_out[i] = effort[i]


@kernel
def head_into(pose: np.ndarray, position: np.ndarray, quaternion: np.ndarray) -> None:
    """A pose (7,): position, then the quaternion wxyz as xyzw."""
    for i in range(3):
        pose[i] = position[i]
    pose[3] = quaternion[1]                      # wxyz -> xyzw
    pose[4] = quaternion[2]
    pose[5] = quaternion[3]
    pose[6] = quaternion[0]


@kernel
def supervisor_into(status: np.ndarray, mode: float, setpoint: float, sigma: float,
                    sigma_dot: float, value: float, rate: float, accel: float,
                    activation: float) -> None:
    """One set-based task's status entries (8,): topics.SUPERVISOR_NAMES in order."""
    status[0] = mode
    status[1] = setpoint
    status[2] = sigma
    status[3] = sigma_dot
    status[4] = value
    status[5] = rate
    status[6] = accel
    status[7] = activation


@kernel
def controller_into(position: np.ndarray, velocity: np.ndarray, e: np.ndarray,
                    e_dot: np.ndarray, sigma: float, sigma_dot: float) -> None:
    """``/eely/controller/status``: the task errors (m,) then sigma, and their rates."""
    m = e.shape[0]
    for i in range(m):
        position[i] = e[i]
        velocity[i] = e_dot[i]
    position[m] = sigma
    velocity[m] = sigma_dot


@kernel
def allocation_into(status: np.ndarray, residual: float, saturated: float, code: float,
                    scale: float) -> None:
    """``/eely/controller/allocation``'s entries (4,): topics.ALLOCATION_NAMES in order."""
    status[0] = residual
    status[1] = saturated
    status[2] = code
    status[3] = scale


@kernel
def put_row(views: tuple[Any, ...], rows: tuple[Any, ...], i: int, j: int, axes: np.ndarray,
            lengths: np.ndarray) -> bool:
    """Write row ``i`` of a :class:`StepRows` into row ``j`` of a :class:`MessageViews`.

    Each message as its ``put_*`` writes it; the head pose is the true state's. False
    (nothing written) if the true state is not finite.
    """
    v = MessageViews(*views)
    r = StepRows(*rows)
    n_q = lengths.shape[0] - 1
    truth = r.truth[i]
    if not all_finite(truth):
        return False
    x = r.x[i]
    odometry_into(v.odometry_pose[j], v.odometry_twist[j], x, n_q)
    joints_into(v.joints_position[j], v.joints_velocity[j], v.joints_effort[j], x, r.effort[i],
                n_q)
    p_h, q_h = head_pose_of_state(truth, axes, lengths)
    head_into(v.head_pose[j], p_h, q_h)
    if v.true_pose.shape[1] != 0:
        odometry_into(v.true_pose[j], v.true_twist[j], truth, n_q)
        joints_into(v.true_position[j], v.true_velocity[j], v.true_effort[j], truth,
                    r.true_effort[i], n_q)
    fill(v.head_ref_value[j], r.head_ref[i, 0])
    fill(v.head_ref_rate[j], r.head_ref[i, 1])
    fill(v.head_ref_accel[j], r.head_ref[i, 2])
    fill(v.joint_ref_value[j], r.joint_ref[i, 0])
    fill(v.joint_ref_rate[j], r.joint_ref[i, 1])
    fill(v.joint_ref_accel[j], r.joint_ref[i, 2])
    fill(v.sigma_ref_value[j], r.sigma_ref[i, 0])
    fill(v.sigma_ref_rate[j], r.sigma_ref[i, 1])
    fill(v.sigma_ref_accel[j], r.sigma_ref[i, 2])
    fill(v.supervisor[j], r.supervisor[i])
    fill(v.actuators[j], r.u[i])
    fill(v.allocation[j], r.allocation[i])
    controller_into(v.controller_position[j], v.controller_velocity[j], r.e[i], r.e_dot[i],
                    r.sigma[i], r.sigma_dot[i])
    if v.estimate_pose.shape[1] != 0:
        odometry_into(v.estimate_pose[j], v.estimate_twist[j], r.estimate[i], n_q)
        joints_into(v.estimate_position[j], v.estimate_velocity[j], v.estimate_effort[j],
                    r.estimate[i], r.effort[i], n_q)
    return True


@kernel
def put_rows(views: tuple[Any, ...], rows: tuple[Any, ...], first: int, stride: int,
             count: int, at: int, axes: np.ndarray, lengths: np.ndarray) -> int:
    """:func:`put_row` of rows ``first + r stride`` into rows ``at + r``, r < ``count``.

    Returns how many were written: ``count``, or the place of the first row whose true
    state is not finite (it and the rows after it are not written).
    """
    for r in range(count):
        if not put_row(views, rows, first + r * stride, at + r, axes, lengths):
            return r
    return count
