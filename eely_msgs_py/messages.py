"""numpy <-> message conversions for every topic of a run (SPEC 9).

:class:`RunMessages` holds one :class:`~eely_msgs_py.cdr.CdrTemplate` per topic, laid out
for a run's joint, thruster and task-component names, and converts between numpy values
and serialized CDR messages; the validated decoding of each input kind is
:mod:`eely_msgs_py.codec`'s. Nothing else in the project builds or parses messages.

Conventions: quaternions are ``[w, x, y, z]`` on the numpy side and ``(x, y, z, w)`` in the
messages; stamps are integer nanoseconds of simulated (or driver) time.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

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
    """

    def __init__(self, joint_names: Sequence[str], thruster_names: Sequence[str],
                 components: Sequence[str] = ()) -> None:
        self.joint_names = tuple(joint_names)
        self.thruster_names = tuple(thruster_names)
        self.components = tuple(components)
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
            T.SUPERVISOR_STATUS: _joint_state(T.SUPERVISOR_STATUS, T.SUPERVISOR_NAMES,
                                              len(T.SUPERVISOR_NAMES), 0, 0),
            T.CONTROLLER_STATUS: _joint_state(
                T.CONTROLLER_STATUS, (*self.components, T.ACTUATION_INDEX_NAME),
                len(self.components) + 1, len(self.components) + 1, 0),
            T.ALLOCATION_STATUS: _joint_state(T.ALLOCATION_STATUS, T.ALLOCATION_NAMES,
                                              len(T.ALLOCATION_NAMES), 0, 0),
            T.SIM_STATUS: _joint_state(T.SIM_STATUS, T.SIM_STATUS_NAMES,
                                       len(T.SIM_STATUS_NAMES), 0, 0),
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
        pose = m.views["pose"]
        pose[:3] = x[lay.t_b]
        quat = x[lay.p_b]                                  # wxyz -> xyzw
        pose[3:6] = quat[1:]
        pose[6] = quat[0]
        m.views["twist"][:] = x[lay.nu_b]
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

        ``topic``: the state topic, or :data:`~eely_msgs_py.topics.GROUND_TRUTH_JOINTS`.
        """
        return self._encoded(self.put_joints(self._own[topic], x, effort), stamp_ns)

    def put_head(self, m: PlacedMessage, position: np.ndarray,
                 quaternion: np.ndarray) -> PlacedMessage:
        """Write the head pose into ``m`` (see :meth:`head`)."""
        pose = m.views["pose"]
        if position.shape != (3,) or quaternion.shape != (4,):
            raise MessageError(f"{m.template.name}.pose: a (3,) position and a (4,) "
                               f"quaternion expected, got {position.shape} and "
                               f"{quaternion.shape}")
        pose[:3] = position
        pose[3:6] = quaternion[1:]                         # wxyz -> xyzw
        pose[6] = quaternion[0]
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
                       activation: float | None = None) -> PlacedMessage:
        """Write the supervisor's status into ``m`` (see :meth:`supervisor`)."""
        if len(reference) != 3:
            raise MessageError(f"{m.template.name}: the reference is (value, rate, accel), "
                               f"got {len(reference)} entries")
        v = m.views["position"]                  # topics.SUPERVISOR_NAMES
        v[0] = float(mode)
        v[1] = setpoint
        v[2] = sigma
        v[3] = sigma_dot
        for i, r in enumerate(reference):
            if type(r) is float:
                v[4 + i] = r
            elif type(r) is np.ndarray and r.shape == (1,):   # the filter's (1,) arrays
                v[4 + i] = r[0]
            else:
                v[4 + i] = float(np.asarray(r).reshape(-1)[0])
        v[7] = float(mode == 2) if activation is None else float(activation)
        return m

    def supervisor(self, stamp_ns: int, mode: int, setpoint: float, sigma: float,
                   sigma_dot: float, reference: Sequence[Any],
                   activation: float | None = None) -> bytes:
        """``sensor_msgs/JointState`` status (``topics.SUPERVISOR_NAMES``).

        ``reference`` is the filtered ``(value, rate, accel)``, scalars or (1,) arrays;
        ``activation`` A in [0, 1] (default: the switch's, 1 in mode 2 and 0 in mode 1).
        """
        return self._encoded(self.put_supervisor(self._own[T.SUPERVISOR_STATUS], mode,
                                                 setpoint, sigma, sigma_dot, reference,
                                                 activation), stamp_ns)

    def put_controller(self, m: PlacedMessage, e: np.ndarray, e_dot: np.ndarray,
                       sigma: float, sigma_dot: float) -> PlacedMessage:
        """Write the controller's status into ``m`` (see :meth:`controller`)."""
        position, velocity = m.views["position"], m.views["velocity"]
        if e.shape != (position.size - 1,) or e_dot.shape != e.shape:
            raise MessageError(f"{m.template.name}: task errors and rates of "
                               f"{position.size - 1} values expected, got {e.shape} and "
                               f"{e_dot.shape}")
        position[:-1] = e                        # then the actuation index sigma
        position[-1] = sigma
        velocity[:-1] = e_dot
        velocity[-1] = sigma_dot
        return m

    def controller(self, stamp_ns: int, e: np.ndarray, e_dot: np.ndarray, sigma: float,
                   sigma_dot: float) -> bytes:
        """``sensor_msgs/JointState`` status: task errors (position), rates (velocity)."""
        return self._encoded(self.put_controller(self._own[T.CONTROLLER_STATUS], e, e_dot,
                                                 sigma, sigma_dot), stamp_ns)

    def put_allocation(self, m: PlacedMessage, residual: float, saturated: int, status: int,
                       scale: float) -> PlacedMessage:
        """Write the allocation's status into ``m`` (see :meth:`allocation`)."""
        v = m.views["position"]                  # topics.ALLOCATION_NAMES
        v[0] = residual
        v[1] = float(saturated)
        v[2] = float(status)
        v[3] = scale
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

    # ------------------------------------------------------------------ decode
    def decode(self, topic: str, data: bytes | memoryview, check: bool = False
               ) -> dict[str, object]:
        """Slot values of a message on ``topic`` (see :class:`CdrTemplate.decode`)."""
        try:
            template = self.templates[topic]
        except KeyError:
            raise MessageError(f"{topic}: not a topic of this run") from None
        return template.decode(data, check)


_NONE = np.zeros(0)


class StepMessages:
    """The messages the in-process runner records at a step, written by one compiled call.

    What :class:`RunMessages`' ``put_odometry``, ``put_joints``, ``put_head`` (the head pose
    of the true state), the ground truth's ``put_odometry`` and ``put_joints``,
    ``put_reference`` of the head and joints references, ``put_supervisor``,
    ``put_controller``, ``put_actuators`` and ``put_allocation`` write, byte for byte, in
    one call (:func:`put_step`) where they take about 30 us of Python a step. A reference
    of another kind (sigma) is written by ``put_reference``. When a value's size does not
    fit its message, the ``put_*`` are called to say which, as they would have.

    Parameters
    ----------
    msgs : the run's codecs.
    messages : topic -> the laid-out message it is written into (a
        :class:`~eely_msgs_py.bag.RecordBatch`'s): the state, head, controller, actuators
        and allocation topics, and those of the ground truth, the references and the
        supervisor where the run records them.
    axes, lengths : the model's joint axes and link lengths (the head pose's kinematics).
    """

    def __init__(self, msgs: RunMessages, messages: dict[str, PlacedMessage],
                 axes: np.ndarray, lengths: np.ndarray) -> None:
        self.msgs = msgs
        self.messages = messages
        self.axes = np.ascontiguousarray(axes, dtype=float)
        self.lengths = np.ascontiguousarray(lengths, dtype=float)

        def view(topic: str, name: str) -> np.ndarray:
            m = messages.get(topic)
            return _NONE if m is None else m.views[name]

        self.truth = T.GROUND_TRUTH_ODOMETRY in messages
        self.supervised = T.SUPERVISOR_STATUS in messages
        self.other_references = [(kind, messages[topic]) for kind, topic
                                 in T.REFERENCE_TOPICS.items()
                                 if kind not in ("head", "joints") and topic in messages]
        self._state = (view(T.ODOMETRY, "pose"), view(T.ODOMETRY, "twist"),
                       view(T.JOINTS, "position"), view(T.JOINTS, "velocity"),
                       view(T.JOINTS, "effort"), view(T.HEAD, "pose"))
        self._truth = (view(T.GROUND_TRUTH_ODOMETRY, "pose"),
                       view(T.GROUND_TRUTH_ODOMETRY, "twist"),
                       view(T.GROUND_TRUTH_JOINTS, "position"),
                       view(T.GROUND_TRUTH_JOINTS, "velocity"),
                       view(T.GROUND_TRUTH_JOINTS, "effort"))
        head, joints = T.REFERENCE_TOPICS["head"], T.REFERENCE_TOPICS["joints"]
        self._references = (view(head, "positions"), view(head, "velocities"),
                            view(head, "accelerations"), view(joints, "positions"),
                            view(joints, "velocities"), view(joints, "accelerations"))
        self._status = (view(T.SUPERVISOR_STATUS, "position"),
                        view(T.CONTROLLER_STATUS, "position"),
                        view(T.CONTROLLER_STATUS, "velocity"), view(T.ACTUATORS, "effort"),
                        view(T.ALLOCATION_STATUS, "position"))

    def put(self, x: np.ndarray, truth: np.ndarray, effort: np.ndarray,
            true_effort: np.ndarray, references: Mapping[str, Sequence[np.ndarray]],
            supervisor: tuple[int, float, float, float, Sequence[Any], float | None] | None,
            e: np.ndarray, e_dot: np.ndarray, sigma: float, sigma_dot: float, u: np.ndarray,
            allocation: tuple[float, int, int, float]) -> None:
        """Write a step's values into the messages (the ``put_*`` arguments).

        Parameters
        ----------
        x, truth : (n_x,) measured and true state; the head pose is the true state's.
        effort, true_effort : (n_q,) joint torques commanded and delivered [N m]
            (``true_effort`` is written only with the ground truth).
        references : kind -> ``(value, rate, accel)`` of each recorded reference.
        supervisor : ``(mode, setpoint, sigma, sigma_dot, reference, activation)`` as
            ``put_supervisor`` takes them (None without a supervisor).
        e, e_dot, sigma, sigma_dot : the controller's status. u : the command.
        allocation : ``(residual, saturated, status, scale)``.
        """
        head = references.get("head", _NO_REFERENCE)
        joints = references.get("joints", _NO_REFERENCE)
        sup = (0, 0.0, 0.0, 0.0, _NO_REFERENCE, None) if supervisor is None else supervisor
        mode, setpoint, s_sigma, s_sigma_dot, (r0, r1, r2), activation = sup
        fits = (type(r0) is np.ndarray and type(r1) is np.ndarray and type(r2) is np.ndarray
                and type(head[0]) is np.ndarray and type(joints[0]) is np.ndarray)
        code = 1
        if fits:
            o_pose, o_twist, j_pos, j_vel, j_eff, h_pose = self._state
            t_pose, t_twist, t_pos, t_vel, t_eff = self._truth
            hr_pos, hr_vel, hr_acc, jr_pos, jr_vel, jr_acc = self._references
            v_sup, c_pos, c_vel, v_act, v_alloc = self._status
            head_v, head_r, head_a = head
            joint_v, joint_r, joint_a = joints
            code = put_step(
                o_pose, o_twist, j_pos, j_vel, j_eff, h_pose, x, effort, self.axes,
                self.lengths, t_pose, t_twist, t_pos, t_vel, t_eff, truth, true_effort, hr_pos,
                hr_vel, hr_acc, jr_pos, jr_vel, jr_acc, head_v, head_r, head_a, joint_v,
                joint_r, joint_a, v_sup, c_pos, c_vel, v_act, v_alloc, float(mode), setpoint,
                s_sigma, s_sigma_dot, r0, r1, r2,
                float(mode == 2) if activation is None else float(activation), e, e_dot,
                sigma, sigma_dot, u, allocation[0], float(allocation[1]),
                float(allocation[2]), allocation[3])
        if code == 2:
            raise StateError(f"x: every entry must be finite, got {truth}")
        if code == 1:                    # a size that does not fit: the put_* say which
            self._put_each(x, truth, effort, true_effort, references, supervisor, e, e_dot,
                           sigma, sigma_dot, u, allocation)
        for kind, m in self.other_references:
            self.msgs.put_reference(m, *references[kind])

    def _put_each(self, x: np.ndarray, truth: np.ndarray, effort: np.ndarray,
                  true_effort: np.ndarray, references: Mapping[str, Sequence[np.ndarray]],
                  supervisor: tuple[int, float, float, float, Sequence[Any], float | None] | None,
                  e: np.ndarray, e_dot: np.ndarray, sigma: float, sigma_dot: float,
                  u: np.ndarray, allocation: tuple[float, int, int, float]) -> None:
        msgs, m = self.msgs, self.messages
        msgs.put_odometry(m[T.ODOMETRY], x)
        msgs.put_joints(m[T.JOINTS], x, effort)
        p_h, q_h = head_pose_of_state(np.ascontiguousarray(truth, dtype=float), self.axes,
                                      self.lengths)
        msgs.put_head(m[T.HEAD], p_h, q_h)
        if self.truth:
            msgs.put_odometry(m[T.GROUND_TRUTH_ODOMETRY], truth)
            msgs.put_joints(m[T.GROUND_TRUTH_JOINTS], truth, true_effort)
        for kind in ("head", "joints"):
            topic = T.REFERENCE_TOPICS[kind]
            if topic in m:
                msgs.put_reference(m[topic], *references[kind])
        if supervisor is not None and self.supervised:
            msgs.put_supervisor(m[T.SUPERVISOR_STATUS], *supervisor)
        msgs.put_controller(m[T.CONTROLLER_STATUS], e, e_dot, sigma, sigma_dot)
        msgs.put_actuators(m[T.ACTUATORS], u)
        msgs.put_allocation(m[T.ALLOCATION_STATUS], *allocation)


_NO_REFERENCE = (_NONE, _NONE, _NONE)


@kernel
def _fits(dst: np.ndarray, src: np.ndarray) -> bool:
    """Whether ``src`` fills ``dst`` (an empty ``dst``: a message not recorded)."""
    return dst.shape[0] == 0 or src.shape[0] == dst.shape[0]


@kernel
def _fill(dst: np.ndarray, src: np.ndarray) -> None:
    """``dst[:] = src`` (sizes checked by :func:`_fits`; an empty ``dst``: nothing)."""
    for i in range(dst.shape[0]):
        dst[i] = src[i]


@kernel
def _odometry_into(pose: np.ndarray, twist: np.ndarray, x: np.ndarray, n_q: int) -> None:
    """:meth:`RunMessages.put_odometry`'s writes (x's layout: t_b, p_b, q, nu_b, q_dot)."""
    for i in range(POSITION_SIZE):
        pose[i] = x[i]
    pose[3] = x[4]                               # wxyz -> xyzw
    pose[4] = x[5]
    pose[5] = x[6]
    pose[6] = x[3]
    for i in range(TWIST_SIZE):
        twist[i] = x[POSE_SIZE + n_q + i]


@kernel
def _joints_into(position: np.ndarray, velocity: np.ndarray, effort_out: np.ndarray,
                 x: np.ndarray, effort: np.ndarray, n_q: int) -> None:
    """:meth:`RunMessages.put_joints`' writes: q and q_dot of ``x``, the joint torques."""
    q0 = POSE_SIZE
    qd0 = POSE_SIZE + n_q + TWIST_SIZE
    for i in range(n_q):
        position[i] = x[q0 + i]
        velocity[i] = x[qd0 + i]
        effort_out[i] = effort[i]


@kernel
def put_step(odo_pose: np.ndarray, odo_twist: np.ndarray, j_pos: np.ndarray,
             j_vel: np.ndarray, j_eff: np.ndarray, head_pose: np.ndarray, x: np.ndarray,
             effort: np.ndarray, axes: np.ndarray, lengths: np.ndarray, t_pose: np.ndarray,
             t_twist: np.ndarray, t_pos: np.ndarray, t_vel: np.ndarray, t_eff: np.ndarray,
             truth: np.ndarray, true_effort: np.ndarray, hr_pos: np.ndarray,
             hr_vel: np.ndarray, hr_acc: np.ndarray, jr_pos: np.ndarray, jr_vel: np.ndarray,
             jr_acc: np.ndarray, head_v: np.ndarray, head_r: np.ndarray, head_a: np.ndarray,
             joint_v: np.ndarray, joint_r: np.ndarray, joint_a: np.ndarray, sup: np.ndarray,
             c_pos: np.ndarray, c_vel: np.ndarray, act: np.ndarray, alloc: np.ndarray,
             mode: float, setpoint: float, s_sigma: float, s_sigma_dot: float,
             r0: np.ndarray, r1: np.ndarray, r2: np.ndarray, activation: float,
             e: np.ndarray, e_dot: np.ndarray, sigma: float, sigma_dot: float, u: np.ndarray,
             residual: float, saturated: float, status: float, scale: float) -> int:
    """:class:`StepMessages`' writes in one call: 0 written, else nothing is written.

    1: a size that does not fit; 2: the true state is not finite. The destinations are
    the messages' float views (an empty one: that message is not recorded); the values are
    written as the ``put_*`` write them.
    """
    n_q = lengths.shape[0] - 1
    n_x = POSE_SIZE + TWIST_SIZE + 2 * n_q
    m = e.shape[0]
    if (x.shape[0] != n_x or truth.shape[0] != n_x or effort.shape[0] != n_q
            or (t_eff.shape[0] != 0 and true_effort.shape[0] != n_q)
            or (c_pos.shape[0] != m + 1) or e_dot.shape[0] != m
            or u.shape[0] != act.shape[0]
            or (sup.shape[0] != 0 and (r0.shape[0] != 1 or r1.shape[0] != 1
                                       or r2.shape[0] != 1))):
        return 1
    if not (_fits(hr_pos, head_v) and _fits(hr_vel, head_r) and _fits(hr_acc, head_a)
            and _fits(jr_pos, joint_v) and _fits(jr_vel, joint_r) and _fits(jr_acc, joint_a)):
        return 1
    if not all_finite(truth):
        return 2
    _odometry_into(odo_pose, odo_twist, x, n_q)
    _joints_into(j_pos, j_vel, j_eff, x, effort, n_q)
    p_h, q_h = head_pose_of_state(truth, axes, lengths)
    for i in range(3):
        head_pose[i] = p_h[i]
    head_pose[3] = q_h[1]                        # wxyz -> xyzw
    head_pose[4] = q_h[2]
    head_pose[5] = q_h[3]
    head_pose[6] = q_h[0]
    if t_pose.shape[0] != 0:
        _odometry_into(t_pose, t_twist, truth, n_q)
        _joints_into(t_pos, t_vel, t_eff, truth, true_effort, n_q)
    _fill(hr_pos, head_v)
    _fill(hr_vel, head_r)
    _fill(hr_acc, head_a)
    _fill(jr_pos, joint_v)
    _fill(jr_vel, joint_r)
    _fill(jr_acc, joint_a)
    if sup.shape[0] != 0:                        # topics.SUPERVISOR_NAMES
        sup[0] = mode
        sup[1] = setpoint
        sup[2] = s_sigma
        sup[3] = s_sigma_dot
        sup[4] = r0[0]
        sup[5] = r1[0]
        sup[6] = r2[0]
        sup[7] = activation
    for i in range(m):                           # then the actuation index sigma
        c_pos[i] = e[i]
        c_vel[i] = e_dot[i]
    c_pos[m] = sigma
    c_vel[m] = sigma_dot
    for i in range(u.shape[0]):
        act[i] = u[i]
    alloc[0] = residual                          # topics.ALLOCATION_NAMES
    alloc[1] = saturated
    alloc[2] = status
    alloc[3] = scale
    return 0
