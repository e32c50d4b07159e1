"""Validation of messages that arrive from outside a node (SPEC 9; issue 4 faults).

Every function takes a message by its fields (an ``rclpy`` message, a ``rosbags`` message
or anything with the same attribute names), checks it and returns numpy values, or raises
:class:`~eely_msgs_py.errors.MessageError` naming the topic, the field and what is allowed.
Names may come in any order (they are matched to the contract's order); unknown, missing
or repeated names, wrong array lengths, NaN/Inf, absurd magnitudes, wrong frames and
stamps that do not increase are all rejected. Nodes log the message (throttled) and keep
running with their last valid input.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from eely_msgs_py import topics as T
from eely_msgs_py.errors import MessageError

NS = 1_000_000_000


@dataclass(frozen=True)
class InputLimits:
    """Magnitudes beyond which an input is absurd (rejected).

    Attributes
    ----------
    max_thrust : thruster force [N].
    max_torque : joint torque [N m].
    max_position : |position| of the base [m].
    max_speed : |linear or angular velocity| of the base and |joint rate| [m/s, rad/s].
    max_joint_angle : |joint angle| [rad].
    """

    max_thrust: float = 1000.0
    max_torque: float = 1000.0
    max_position: float = 1e4
    max_speed: float = 100.0
    max_joint_angle: float = 4.0 * math.pi


def stamp_ns(header: Any, topic: str) -> int:
    """``header.stamp`` as integer nanoseconds (sec >= 0, 0 <= nanosec < 1e9)."""
    sec = int(header.stamp.sec)
    nsec = int(header.stamp.nanosec)
    if sec < 0 or not 0 <= nsec < NS:
        raise MessageError(f"{topic}.header.stamp: must have sec >= 0 and nanosec in "
                           f"[0, 1e9), got sec={sec}, nanosec={nsec}")
    return sec * NS + nsec


class StampGuard:
    """Rejects stamps that do not increase strictly (per topic or message stream)."""

    def __init__(self, topic: str) -> None:
        self.topic = topic
        self.last: int | None = None

    def check(self, stamp: int) -> None:
        """Raise if ``stamp`` [ns] does not follow the last accepted one; else accept it."""
        if self.last is not None and stamp <= self.last:
            raise MessageError(f"{self.topic}.header.stamp: must increase, got {stamp} ns "
                               f"after {self.last} ns")
        self.last = stamp


def _order(names: Sequence[str], expected: Sequence[str], topic: str, field: str = "name"
           ) -> np.ndarray:
    """Index array mapping the contract's order onto the message's order."""
    names = [str(n) for n in names]
    seen = set()
    for n in names:
        if n in seen:
            raise MessageError(f"{topic}.{field}: {n!r} appears twice")
        seen.add(n)
        if n not in expected:
            raise MessageError(f"{topic}.{field}: unknown name {n!r}; expected "
                               f"{', '.join(expected)}")
    missing = [n for n in expected if n not in seen]
    if missing:
        raise MessageError(f"{topic}.{field}: missing {', '.join(missing)}")
    index = {n: i for i, n in enumerate(names)}
    return np.array([index[n] for n in expected], dtype=np.int64)


UNBOUNDED = 1e300
"""Stand-in bound of a finite but otherwise unbounded value: ``|v| <= UNBOUNDED`` is false
for NaN and Inf, so one comparison checks finiteness and magnitude together."""


def _within(a: np.ndarray, limit: float | np.ndarray) -> bool:
    """Whether every entry of ``a`` is finite and within ``limit`` (one vector comparison)."""
    return bool((np.abs(a) <= np.minimum(limit, UNBOUNDED)).all())


def _array(values: Any, n: int, topic: str, field: str, names: Sequence[str] | None = None,
           limit: float | Sequence[float] = math.inf) -> np.ndarray:
    a = np.asarray(values, dtype=float).reshape(-1)
    if a.size == n and _within(a, limit if isinstance(limit, float | int)
                               else np.asarray(limit)):
        return a                              # the common case; the checks below explain
    if a.size != n:
        raise MessageError(f"{topic}.{field}: expected {n} values, got {a.size}")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        i = int(bad[0])
        label = f" ({names[i]})" if names else ""
        raise MessageError(f"{topic}.{field}[{i}]{label}: must be finite, got {a[i]}")
    lim = np.broadcast_to(np.asarray(limit, dtype=float), a.shape)
    over = np.flatnonzero(np.abs(a) > lim)
    if over.size:
        i = int(over[0])
        label = f" ({names[i]})" if names else ""
        raise MessageError(f"{topic}.{field}[{i}]{label}: |{a[i]:g}| exceeds the allowed "
                           f"{lim[i]:g}")
    return a


def command_from_msg(msg: Any, thruster_names: Sequence[str], joint_names: Sequence[str],
                     limits: InputLimits = InputLimits()) -> tuple[int, np.ndarray]:
    """``(stamp_ns, u)`` of an actuator command (``sensor_msgs/JointState``, effort field).

    ``u`` is in the contract's order: thruster forces [N], then joint torques [N m].
    """
    topic = T.ACTUATORS
    expected = [*thruster_names, *joint_names]
    stamp = stamp_ns(msg.header, topic)
    order = _order(msg.name, expected, topic)
    effort = np.asarray(msg.effort, dtype=float).reshape(-1)
    if effort.size != len(msg.name):
        raise MessageError(f"{topic}.effort: expected {len(msg.name)} values (one per name), "
                           f"got {effort.size}")
    u = effort[order]
    lim = [limits.max_thrust] * len(thruster_names) + [limits.max_torque] * len(joint_names)
    return stamp, _array(u, len(expected), topic, "effort", expected, lim)


@functools.lru_cache(maxsize=8)
def _command_bounds(n_t: int, n_q: int, limits: InputLimits) -> np.ndarray:
    return np.concatenate([np.full(n_t, limits.max_thrust), np.full(n_q, limits.max_torque)])


def command_from_cdr(msgs: Any, data: bytes, limits: InputLimits = InputLimits()
                     ) -> tuple[int, np.ndarray] | None:
    """Fast path of :func:`command_from_msg` for a command in this run's exact layout.

    Returns None when the layout differs (names in another order, a frame id, ...): the
    caller then decodes the message field by field.
    """
    template = msgs.templates[T.ACTUATORS]
    if not template.matches(data):
        return None
    d = template.decode(data)
    u = np.array(d["effort"])
    n_t, n_q = len(msgs.thruster_names), len(msgs.joint_names)
    bounds = _command_bounds(n_t, n_q, limits)
    if not _within(u, bounds):                # explain which entry is bad
        _array(u, n_t + n_q, T.ACTUATORS, "effort",
               [*msgs.thruster_names, *msgs.joint_names], bounds.tolist())
    return int(d["stamp"]), u


def state_from_msgs(odom: Any, joints: Any, joint_names: Sequence[str],
                    limits: InputLimits = InputLimits()) -> tuple[int, np.ndarray]:
    """``(stamp_ns, x)`` from an odometry and a joint-state message of the same stamp.

    ``x = [t_b, p_b (w x y z, normalised), q, nu_b, q_dot]``.
    """
    t_o = stamp_ns(odom.header, T.ODOMETRY)
    t_j = stamp_ns(joints.header, T.JOINTS)
    if t_o != t_j:
        raise MessageError(f"{T.JOINTS}.header.stamp: {t_j} ns differs from the odometry "
                           f"stamp {t_o} ns")
    if odom.header.frame_id != T.WORLD_FRAME:
        raise MessageError(f"{T.ODOMETRY}.header.frame_id: must be {T.WORLD_FRAME!r}, got "
                           f"{odom.header.frame_id!r}")
    if odom.child_frame_id != T.BASE_FRAME:
        raise MessageError(f"{T.ODOMETRY}.child_frame_id: must be {T.BASE_FRAME!r}, got "
                           f"{odom.child_frame_id!r}")
    p = odom.pose.pose
    pos = _array([p.position.x, p.position.y, p.position.z], 3, T.ODOMETRY,
                 "pose.pose.position", ("x", "y", "z"), limits.max_position)
    quat = _array([p.orientation.w, p.orientation.x, p.orientation.y, p.orientation.z], 4,
                  T.ODOMETRY, "pose.pose.orientation", ("w", "x", "y", "z"))
    norm = float(np.linalg.norm(quat))
    if not 0.5 < norm < 2.0:
        raise MessageError(f"{T.ODOMETRY}.pose.pose.orientation: must be a unit quaternion "
                           f"(norm in (0.5, 2)), got norm {norm:g}")
    tw = odom.twist.twist
    nu = _array([tw.linear.x, tw.linear.y, tw.linear.z, tw.angular.x, tw.angular.y,
                 tw.angular.z], 6, T.ODOMETRY, "twist.twist", ("u", "v", "w", "p", "q", "r"),
                limits.max_speed)
    _, q, qd = joints_from_msg(joints, joint_names, limits)
    if abs(norm - 1.0) > 1e-12:              # leave a unit quaternion's bits untouched
        quat = quat / norm
    return t_o, np.concatenate([pos, quat, q, nu, qd])


def joints_from_msg(joints: Any, joint_names: Sequence[str],
                    limits: InputLimits = InputLimits()) -> tuple[int, np.ndarray, np.ndarray]:
    """``(stamp_ns, q, q_dot)`` of a joint-state message (names in any order) [rad, rad/s]."""
    stamp = stamp_ns(joints.header, T.JOINTS)
    n_q = len(joint_names)
    order = _order(joints.name, joint_names, T.JOINTS)
    n_msg = len(joints.name)
    q = _array(np.asarray(joints.position, dtype=float), n_msg, T.JOINTS, "position")
    qd = _array(np.asarray(joints.velocity, dtype=float), n_msg, T.JOINTS, "velocity")
    q = _array(q[order], n_q, T.JOINTS, "position", joint_names, limits.max_joint_angle)
    qd = _array(qd[order], n_q, T.JOINTS, "velocity", joint_names, limits.max_speed)
    return stamp, q, qd


@functools.lru_cache(maxsize=8)
def _joint_bounds(n_q: int, limits: InputLimits) -> np.ndarray:
    return np.concatenate([np.full(n_q, limits.max_joint_angle), np.full(n_q, limits.max_speed)])


def joints_from_cdr(msgs: Any, data: bytes, limits: InputLimits = InputLimits()
                    ) -> tuple[int, np.ndarray, np.ndarray] | None:
    """Fast path of :func:`joints_from_msg` (None when the layout differs)."""
    template = msgs.templates[T.JOINTS]
    if not template.matches(data):
        return None
    d = template.decode(data)
    q, qd = np.array(d["position"]), np.array(d["velocity"])   # writable, as kernels take
    names = msgs.joint_names
    if not _within(np.concatenate([q, qd]), _joint_bounds(len(names), limits)):
        _array(q, len(names), T.JOINTS, "position", names, limits.max_joint_angle)
        _array(qd, len(names), T.JOINTS, "velocity", names, limits.max_speed)
    return int(d["stamp"]), q, qd


def trajectory_from_msg(msg: Any, topic: str, names: Sequence[str]
                        ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """``(stamp_ns, value, rate, accel)`` of a one-point ``JointTrajectory`` reference."""
    stamp = stamp_ns(msg.header, topic)
    order = _order(msg.joint_names, names, topic, "joint_names")
    if len(msg.points) != 1:
        raise MessageError(f"{topic}.points: expected exactly 1 point, got {len(msg.points)}")
    pt = msg.points[0]
    n = len(msg.joint_names)
    out = []
    for field in ("positions", "velocities", "accelerations"):
        a = _array(getattr(pt, field), n, topic, f"points[0].{field}")
        out.append(a[order])
    return stamp, out[0], out[1], out[2]


class SupervisorStatus(NamedTuple):
    """A decoded ``/eely/supervisor/status`` (entries as in ``topics.SUPERVISOR_NAMES``).

    Attributes
    ----------
    stamp_ns : stamp of the state it answers [ns].
    mode : 1 (set-based task inactive) or 2 (active).
    setpoint, sigma, sigma_dot : filter set-point [-], measured sigma [-] and rate [1/s].
    reference : the filtered reference ``(value, rate, accel)``, each a (1,) array.
    """

    stamp_ns: int
    mode: int
    setpoint: float
    sigma: float
    sigma_dot: float
    reference: tuple[np.ndarray, np.ndarray, np.ndarray]


def _supervisor_status(stamp: int, values: np.ndarray) -> SupervisorStatus:
    mode = values[0]
    if mode not in (1.0, 2.0):
        raise MessageError(f"{T.SUPERVISOR_STATUS}.position[mode]: must be 1 or 2, got "
                           f"{mode:g}")
    return SupervisorStatus(stamp, int(mode), float(values[1]), float(values[2]),
                            float(values[3]),
                            (values[4:5].copy(), values[5:6].copy(), values[6:7].copy()))


def supervisor_from_msg(msg: Any) -> SupervisorStatus:
    """The decoded ``/eely/supervisor/status`` (names in any order)."""
    topic = T.SUPERVISOR_STATUS
    stamp = stamp_ns(msg.header, topic)
    order = _order(msg.name, T.SUPERVISOR_NAMES, topic)
    values = _array(msg.position, len(msg.name), topic, "position")[order]
    return _supervisor_status(stamp, values)


@functools.lru_cache(maxsize=8)
def _state_bounds(n_q: int, limits: InputLimits) -> np.ndarray:
    """Per-entry bounds of ``x = [t_b, p_b, q, nu_b, q_dot]`` (the quaternion: finite only)."""
    return np.concatenate([np.full(3, limits.max_position), np.full(4, UNBOUNDED),
                           np.full(n_q, limits.max_joint_angle),
                           np.full(6 + n_q, limits.max_speed)])


def state_from_cdr(msgs: Any, odom: bytes, joints: bytes,
                   limits: InputLimits = InputLimits()) -> tuple[int, np.ndarray] | None:
    """Fast path of :func:`state_from_msgs` for messages in this run's exact layout.

    ``msgs`` is the run's :class:`~eely_msgs_py.messages.RunMessages`. Frames, names and
    lengths are then fixed by the layout, so only stamps and values are checked (all values
    in one comparison; a failure is explained field by field). Returns None when a message
    has another layout (names in another order, other frames, ...): the caller then decodes
    it field by field.
    """
    t_odom, t_joints = msgs.templates[T.ODOMETRY], msgs.templates[T.JOINTS]
    if not (t_odom.matches(odom) and t_joints.matches(joints)):
        return None
    od = t_odom.decode(odom)
    js = t_joints.decode(joints)
    if od["stamp"] != js["stamp"]:
        raise MessageError(f"{T.JOINTS}.header.stamp: {js['stamp']} ns differs from the "
                           f"odometry stamp {od['stamp']} ns")
    pose = np.asarray(od["pose"])
    names = msgs.joint_names
    x = np.concatenate([pose[0:3], pose[[6, 3, 4, 5]], js["position"],
                        od["twist"], js["velocity"]])
    n_q = len(names)
    if not _within(x, _state_bounds(n_q, limits)):   # explain which field is bad
        _array(pose[0:3], 3, T.ODOMETRY, "pose.pose.position", ("x", "y", "z"),
               limits.max_position)
        _array(pose[[6, 3, 4, 5]], 4, T.ODOMETRY, "pose.pose.orientation",
               ("w", "x", "y", "z"))
        _array(od["twist"], 6, T.ODOMETRY, "twist.twist", ("u", "v", "w", "p", "q", "r"),
               limits.max_speed)
        _array(js["position"], n_q, T.JOINTS, "position", names, limits.max_joint_angle)
        _array(js["velocity"], n_q, T.JOINTS, "velocity", names, limits.max_speed)
        raise MessageError("/eely/state: a value is out of range")  # pragma: no cover
    norm = math.sqrt(float(x[3:7] @ x[3:7]))
    if not 0.5 < norm < 2.0:
        raise MessageError(f"{T.ODOMETRY}.pose.pose.orientation: must be a unit quaternion "
                           f"(norm in (0.5, 2)), got norm {norm:g}")
    if abs(norm - 1.0) > 1e-12:              # leave a unit quaternion's bits untouched
        x[3:7] /= norm
    return int(od["stamp"]), x


def trajectory_from_cdr(msgs: Any, topic: str, data: bytes
                        ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray] | None:
    """Fast path of :func:`trajectory_from_msg` (None when the layout differs)."""
    template = msgs.templates[topic]
    if not template.matches(data):
        return None
    d = template.decode(data)
    fields = ("positions", "velocities", "accelerations")
    out = [np.array(d[f]) for f in fields]          # writable copies, as kernels take
    if not _within(np.concatenate(out), math.inf):   # explain which field is bad
        for f, a in zip(fields, out, strict=True):
            _array(a, a.size, topic, f"points[0].{f}")
    return int(d["stamp"]), out[0], out[1], out[2]


def supervisor_from_cdr(msgs: Any, data: bytes) -> SupervisorStatus | None:
    """Fast path of :func:`supervisor_from_msg` (None when the layout differs)."""
    template = msgs.templates[T.SUPERVISOR_STATUS]
    if not template.matches(data):
        return None
    d = template.decode(data)
    values = _array(d["position"], len(T.SUPERVISOR_NAMES), T.SUPERVISOR_STATUS, "position")
    return _supervisor_status(int(d["stamp"]), values)
