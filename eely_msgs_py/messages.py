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
from typing import Any

import numpy as np

from eely_model.layout import layout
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
