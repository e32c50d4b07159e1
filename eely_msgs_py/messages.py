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
from eely_msgs_py.cdr import CdrTemplate
from eely_msgs_py.errors import MessageError


def _wxyz_to_xyzw(p: np.ndarray) -> np.ndarray:
    return np.array([p[1], p[2], p[3], p[0]])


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
        self._zeros36 = np.zeros(36)
        self.layout = layout(n_q)
        self.reference_names: dict[str, tuple[str, ...]] = {
            T.REFERENCE_HEAD: T.HEAD_REFERENCE_NAMES, T.REFERENCE_JOINTS: self.joint_names,
            T.REFERENCE_SIGMA: ("sigma",)}
        """Coordinate names of each reference topic."""

    # ------------------------------------------------------------------ encode
    def clock(self, stamp_ns: int) -> bytes:
        """``rosgraph_msgs/Clock``."""
        return self.templates[T.CLOCK].encode(stamp_ns)

    def odometry(self, stamp_ns: int, x: np.ndarray, topic: str = T.ODOMETRY) -> bytes:
        """``nav_msgs/Odometry``: base pose in world_ned, body twist in eely/base_link.

        ``topic``: the state topic, or :data:`~eely_msgs_py.topics.GROUND_TRUTH_ODOMETRY`.
        """
        lay = self.layout
        pose = np.concatenate([x[lay.t_b], _wxyz_to_xyzw(x[lay.p_b])])
        return self.templates[topic].encode(stamp_ns, pose, self._zeros36, x[lay.nu_b],
                                            self._zeros36)

    def joints(self, stamp_ns: int, x: np.ndarray, effort: np.ndarray,
               topic: str = T.JOINTS) -> bytes:
        """``sensor_msgs/JointState``: positions [rad], velocities [rad/s], torques [N m].

        ``topic``: the state topic, or :data:`~eely_msgs_py.topics.GROUND_TRUTH_JOINTS`.
        """
        lay = self.layout
        return self.templates[topic].encode(stamp_ns, x[lay.q], x[lay.q_dot], effort)

    def head(self, stamp_ns: int, position: np.ndarray, quaternion: np.ndarray) -> bytes:
        """``geometry_msgs/PoseStamped``: head pose in world_ned (quaternion wxyz in)."""
        return self.templates[T.HEAD].encode(
            stamp_ns, np.concatenate([position, _wxyz_to_xyzw(quaternion)]))

    def actuators(self, stamp_ns: int, u: np.ndarray, topic: str = T.ACTUATORS) -> bytes:
        """``sensor_msgs/JointState`` command: thruster forces [N] then joint torques [N m].

        ``topic``: the command, or :data:`~eely_msgs_py.topics.APPLIED_ACTUATORS` (what the
        actuators delivered).
        """
        return self.templates[topic].encode(stamp_ns, u)

    def reference(self, topic: str, stamp_ns: int, value: np.ndarray, rate: np.ndarray,
                  accel: np.ndarray) -> bytes:
        """``trajectory_msgs/JointTrajectory`` with one point (value, rate, acceleration)."""
        return self.templates[topic].encode(stamp_ns, value, rate, accel)

    def supervisor(self, stamp_ns: int, mode: int, setpoint: float, sigma: float,
                   sigma_dot: float, reference: Sequence[Any],
                   activation: float | None = None) -> bytes:
        """``sensor_msgs/JointState`` status (``topics.SUPERVISOR_NAMES``).

        ``reference`` is the filtered ``(value, rate, accel)``, scalars or (1,) arrays;
        ``activation`` A in [0, 1] (default: the switch's, 1 in mode 2 and 0 in mode 1).
        """
        r = [float(np.asarray(v).reshape(-1)[0]) for v in reference]
        act = float(mode == 2) if activation is None else float(activation)
        return self.templates[T.SUPERVISOR_STATUS].encode(
            stamp_ns, np.array([float(mode), setpoint, sigma, sigma_dot, *r, act]))

    def controller(self, stamp_ns: int, e: np.ndarray, e_dot: np.ndarray, sigma: float,
                   sigma_dot: float) -> bytes:
        """``sensor_msgs/JointState`` status: task errors (position), rates (velocity)."""
        return self.templates[T.CONTROLLER_STATUS].encode(
            stamp_ns, np.append(e, sigma), np.append(e_dot, sigma_dot))

    def allocation(self, stamp_ns: int, residual: float, saturated: int, status: int,
                   scale: float) -> bytes:
        """``sensor_msgs/JointState`` allocation status (``topics.ALLOCATION_NAMES``)."""
        return self.templates[T.ALLOCATION_STATUS].encode(
            stamp_ns, np.array([residual, float(saturated), float(status), scale]))

    def sim_status(self, stamp_ns: int, timeouts: int, rejected: int,
                   foreign_publishers: int = 0) -> bytes:
        """``sensor_msgs/JointState`` status of the simulator (``topics.SIM_STATUS_NAMES``).

        Command timeouts, rejected commands, foreign publishers on control topics.
        """
        return self.templates[T.SIM_STATUS].encode(stamp_ns, np.array(
            [float(timeouts), float(rejected), float(foreign_publishers)]))

    # ------------------------------------------------------------------ decode
    def decode(self, topic: str, data: bytes | memoryview, check: bool = False
               ) -> dict[str, object]:
        """Slot values of a message on ``topic`` (see :class:`CdrTemplate.decode`)."""
        try:
            template = self.templates[topic]
        except KeyError:
            raise MessageError(f"{topic}: not a topic of this run") from None
        return template.decode(data, check)
