"""One decoder per message kind of the contract: serialized bytes in, a validated sample out.

Every node, the replay tests and the fault tests use these and nothing else to read an
input. Each decoder has two ways in and one way out:

- the fast path: a message in the run's own layout (what our publishers and the
  in-process runner write; :class:`~eely_msgs_py.cdr.CdrTemplate`) is read at fixed
  offsets;
- the fallback: any other layout (names in another order, a frame id, a driver's
  serializer) is deserialized by ``rosbags`` (no ROS runtime needed) and its structure
  checked field by field (names matched to the contract's order, lengths, frames);
- then the values are checked once, whichever way they came (finite, within
  :class:`~eely_msgs_py.validation.InputLimits`, a unit quaternion), vectorised, with the
  offending field named when one fails.

Every failure raises :class:`~eely_msgs_py.errors.MessageError` naming the topic and the
field (``/eely/cmd/actuators.effort[9] (joint3): must be finite, got inf``), undecodable
bytes included: a caller needs one ``except``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from eely_model.linalg import all_within
from eely_msgs_py import topics as T
from eely_msgs_py.errors import MessageError
from eely_msgs_py.validation import (
    UNBOUNDED,
    InputLimits,
    StampGuard,
    checked_array,
    name_order,
    stamp_ns,
    within,
)

if TYPE_CHECKING:
    from eely_msgs_py.messages import RunMessages

DEFAULT_LIMITS = InputLimits()
MAX_FRAME_ID = 256
"""Longest ``header.frame_id`` a command may carry (ours carry none) [characters]."""


class Command(NamedTuple):
    """A decoded ``/eely/cmd/actuators``: stamp [ns] and u (thruster forces [N], torques [N m])."""

    stamp_ns: int
    u: np.ndarray


class JointSample(NamedTuple):
    """A decoded ``/eely/state/joints``: stamp [ns], q [rad], q_dot [rad/s], contract order."""

    stamp_ns: int
    q: np.ndarray
    q_dot: np.ndarray


class StateInput(NamedTuple):
    """A decoded state (odometry + joints of one stamp): stamp [ns] and x (n_x,)."""

    stamp_ns: int
    x: np.ndarray


class ReferenceSample(NamedTuple):
    """A decoded one-point reference: stamp [ns], value, rate, acceleration (contract order)."""

    stamp_ns: int
    value: np.ndarray
    rate: np.ndarray
    accel: np.ndarray


class TaskStatus(NamedTuple):
    """One set-based task's entries of ``/eely/supervisor/status``.

    Attributes
    ----------
    mode : 1 (set-based task inactive) or 2 (active).
    setpoint, value, rate : filter set-point, measured value and rate of the task's
        coordinate (sigma [-] and [1/s] for the actuation index).
    reference : the filtered reference ``(value, rate, accel)``, each a (1,) array.
    activation : A in [0, 1] (a status without it, from before it existed: the switch's).
    """

    mode: int
    setpoint: float
    value: float
    rate: float
    reference: tuple[np.ndarray, np.ndarray, np.ndarray]
    activation: float


class SupervisorStatus(NamedTuple):
    """A decoded ``/eely/supervisor/status`` (``topics.supervisor_names``).

    Attributes
    ----------
    stamp_ns : stamp of the state it answers [ns].
    mode, setpoint, sigma, sigma_dot, reference, activation : the first set-based task's
        entries (:class:`TaskStatus`; the actuation index's in the study's scenarios).
    tasks : every set-based task's, in priority order (the first included).
    """

    stamp_ns: int
    mode: int
    setpoint: float
    sigma: float
    sigma_dot: float
    reference: tuple[np.ndarray, np.ndarray, np.ndarray]
    activation: float = 1.0
    tasks: tuple[TaskStatus, ...] = ()


@functools.lru_cache(maxsize=1)
def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_KILTED)


def deserialize(data: bytes | memoryview, topic: str) -> Any:
    """The message of ``topic``'s type from CDR bytes (``rosbags``; the fallback path)."""
    try:
        return _typestore().deserialize_cdr(bytes(data), T.TOPIC_TYPES[topic])
    except Exception as exc:  # noqa: BLE001 - any undecodable bytes are a bad message
        raise MessageError(f"{topic}: cannot decode ({type(exc).__name__}: {exc})") from exc


DECODED = frozenset({T.ACTUATORS, T.JOINTS, T.SUPERVISOR_STATUS, *T.REFERENCE_TOPICS.values()})
"""Topics whose decoder takes the caller's ``decoded``: what ``msgs.templates[topic]``
decodes of a message it matches (the decoder would compute exactly that first)."""


def _fast(msgs: RunMessages, topic: str, data: bytes | memoryview) -> dict[str, Any] | None:
    template = msgs.templates[topic]
    return template.decode(data) if template.matches(data) else None


def _named_arrays(data: bytes | memoryview, topic: str, names: Sequence[str],
                  fields: Sequence[str], max_frame_id: int | None = None
                  ) -> tuple[int, list[np.ndarray]]:
    """Fallback for a ``sensor_msgs/JointState``: stamp and ``fields`` in ``names``' order.

    Every name must appear once, and each field must hold one value per name; with
    ``max_frame_id`` the header's frame id may be at most that long.
    """
    m = deserialize(data, topic)
    stamp = stamp_ns(m.header, topic)
    if max_frame_id is not None and len(m.header.frame_id) > max_frame_id:
        raise MessageError(f"{topic}.header.frame_id: at most {max_frame_id} characters, got "
                           f"{len(m.header.frame_id)}")
    order = name_order(m.name, names, topic)
    out = []
    for field in fields:
        a = np.asarray(getattr(m, field), dtype=float).reshape(-1)
        if a.size != len(m.name):
            raise MessageError(f"{topic}.{field}: expected {len(m.name)} values (one per "
                               f"name), got {a.size}")
        out.append(a[order])
    return stamp, out


# ---------------------------------------------------------------------- command

@functools.lru_cache(maxsize=8)
def _command_bounds(n_t: int, n_q: int, limits: InputLimits) -> np.ndarray:
    return np.concatenate([np.full(n_t, limits.max_thrust), np.full(n_q, limits.max_torque)])


@functools.lru_cache(maxsize=8)
def _capped_command_bounds(n_t: int, n_q: int, limits: InputLimits) -> np.ndarray:
    bound = np.minimum(_command_bounds(n_t, n_q, limits), UNBOUNDED)   # as within() bounds
    bound.flags.writeable = False
    return bound


def command_bounds(msgs: RunMessages, limits: InputLimits = DEFAULT_LIMITS) -> np.ndarray:
    """The bounds (n_u,) read-only that :func:`command_check` holds ``|u_i|`` to.

    For a caller that checks the commands in its own kernel
    (:func:`~eely_model.linalg.all_within` of ``u`` and these, as :func:`command_check`).
    """
    return _capped_command_bounds(len(msgs.thruster_names), len(msgs.joint_names), limits)


def command_accepted(msgs: RunMessages, u: np.ndarray, limits: InputLimits = DEFAULT_LIMITS
                     ) -> bool:
    """Whether the simulator accepts the command values ``u`` (finite, within ``limits``).

    What :func:`decode_command` checks of the values; the in-process runner asks it so
    that it rejects what the simulator node rejects (:func:`command_check`, made once).
    """
    return command_check(msgs, limits)(u)


def command_check(msgs: RunMessages, limits: InputLimits = DEFAULT_LIMITS
                  ) -> Callable[[np.ndarray], bool]:
    """:func:`command_accepted` of ``msgs`` and ``limits`` as one function of ``u``.

    The bounds are looked up once, where each :func:`command_accepted` call hashes the
    limits again.
    """
    shape = (len(msgs.thruster_names) + len(msgs.joint_names),)
    bounds = command_bounds(msgs, limits)

    def accepted(u: np.ndarray) -> bool:
        return u.shape == shape and all_within(        # within(), in one compiled loop
            np.ascontiguousarray(u, dtype=float), bounds)

    return accepted


def decode_command(msgs: RunMessages, data: bytes | memoryview,
                   limits: InputLimits = DEFAULT_LIMITS,
                   decoded: dict[str, Any] | None = None) -> Command:
    """``/eely/cmd/actuators`` (``sensor_msgs/JointState``, ``effort``; names in any order).

    ``decoded``: the topic template's decode of ``data`` when the caller has matched it
    already (:data:`DECODED`).
    """
    topic = T.ACTUATORS
    names = (*msgs.thruster_names, *msgs.joint_names)
    d = decoded if decoded is not None else _fast(msgs, topic, data)
    if d is not None:
        stamp, u = int(d["stamp"]), np.array(d["effort"])
    else:
        stamp, (u,) = _named_arrays(data, topic, names, ("effort",), MAX_FRAME_ID)
    bounds = _command_bounds(len(msgs.thruster_names), len(msgs.joint_names), limits)
    if not within(u, bounds):
        checked_array(u, len(names), topic, "effort", names, bounds)
    return Command(stamp, u)


# ---------------------------------------------------------------------- joints, state

def _joints_raw(msgs: RunMessages, data: bytes | memoryview,
                decoded: dict[str, Any] | None = None, topic: str = T.JOINTS
                ) -> tuple[int, np.ndarray, np.ndarray]:
    """Stamp, q, q_dot in the contract's order, structure checked (values not yet).

    ``topic``: the joint-state topic the message came on (its errors name it); every one
    has the layout of ``/eely/state/joints``.
    """
    d = decoded if decoded is not None else _fast(msgs, T.JOINTS, data)
    if d is not None:                      # writable copies, as the kernels take
        return int(d["stamp"]), np.array(d["position"]), np.array(d["velocity"])
    stamp, (q, qd) = _named_arrays(data, topic, msgs.joint_names, ("position", "velocity"))
    return stamp, q, qd


@functools.lru_cache(maxsize=8)
def _joint_bounds(n_q: int, limits: InputLimits) -> np.ndarray:
    return np.concatenate([np.full(n_q, limits.max_joint_angle), np.full(n_q, limits.max_speed)])


def _check_joints(names: Sequence[str], q: np.ndarray, qd: np.ndarray,
                  limits: InputLimits, topic: str = T.JOINTS) -> None:
    if not within(np.concatenate([q, qd]), _joint_bounds(len(names), limits)):
        checked_array(q, len(names), topic, "position", names, limits.max_joint_angle)
        checked_array(qd, len(names), topic, "velocity", names, limits.max_speed)


def decode_joints(msgs: RunMessages, data: bytes | memoryview,
                  limits: InputLimits = DEFAULT_LIMITS,
                  decoded: dict[str, Any] | None = None, topic: str = T.JOINTS
                  ) -> JointSample:
    """``/eely/state/joints`` alone (``sensor_msgs/JointState``; names in any order).

    ``decoded``: as for :func:`decode_command`. ``topic``: the joint-state topic it came on
    (the ground truth's, the estimate's: the same layout), named by its errors.
    """
    stamp, q, qd = _joints_raw(msgs, data, decoded, topic)
    _check_joints(msgs.joint_names, q, qd, limits, topic)
    return JointSample(stamp, q, qd)


def _odometry_raw(msgs: RunMessages, data: bytes | memoryview, topic: str = T.ODOMETRY
                  ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """Stamp, position (3,), quaternion wxyz (4,), twist (6,); frames checked.

    ``topic``: the odometry topic the message came on (its errors name it); every one has
    the layout of ``/eely/state/odometry``.
    """
    d = _fast(msgs, T.ODOMETRY, data)
    if d is not None:
        pose = np.asarray(d["pose"])
        return int(d["stamp"]), pose[0:3], pose[[6, 3, 4, 5]], np.asarray(d["twist"])
    m = deserialize(data, topic)
    stamp = stamp_ns(m.header, topic)
    if m.header.frame_id != T.WORLD_FRAME:
        raise MessageError(f"{topic}.header.frame_id: must be {T.WORLD_FRAME!r}, got "
                           f"{m.header.frame_id!r}")
    if m.child_frame_id != T.BASE_FRAME:
        raise MessageError(f"{topic}.child_frame_id: must be {T.BASE_FRAME!r}, got "
                           f"{m.child_frame_id!r}")
    p, o, tw = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist
    return (stamp, np.array([p.x, p.y, p.z], dtype=float),
            np.array([o.w, o.x, o.y, o.z], dtype=float),
            np.array([tw.linear.x, tw.linear.y, tw.linear.z,
                      tw.angular.x, tw.angular.y, tw.angular.z], dtype=float))


@functools.lru_cache(maxsize=8)
def _odometry_bounds(limits: InputLimits) -> np.ndarray:
    """Bounds of ``[t_b, p_b, nu_b]`` as one odometry carries them (quaternion: finite)."""
    return np.concatenate([np.full(3, limits.max_position), np.full(4, UNBOUNDED),
                           np.full(6, limits.max_speed)])


class OdometryHalf(NamedTuple):
    """A validated ``/eely/state/odometry``: stamp, position, unit-normed quaternion, twist."""

    stamp_ns: int
    position: np.ndarray
    quaternion: np.ndarray
    twist: np.ndarray


def decode_odometry(msgs: RunMessages, data: bytes | memoryview,
                    limits: InputLimits = DEFAULT_LIMITS, topic: str = T.ODOMETRY
                    ) -> OdometryHalf:
    """``/eely/state/odometry`` alone, validated.

    Frames, finite values within limits, a quaternion of norm in (0.5, 2) (normalised; a
    unit one is left bit for bit as it is). ``topic``: the odometry topic it came on (the
    ground truth's, the estimate's: the same layout), named by its errors.
    """
    stamp, pos, quat, nu = _odometry_raw(msgs, data, topic)
    if not within(np.concatenate([pos, quat, nu]), _odometry_bounds(limits)):
        checked_array(pos, 3, topic, "pose.pose.position", ("x", "y", "z"),
                      limits.max_position)
        checked_array(quat, 4, topic, "pose.pose.orientation", ("w", "x", "y", "z"))
        checked_array(nu, 6, topic, "twist.twist", ("u", "v", "w", "p", "q", "r"),
                      limits.max_speed)
    norm = math.sqrt(float(quat @ quat))
    if not 0.5 < norm < 2.0:
        raise MessageError(f"{topic}.pose.pose.orientation: must be a unit quaternion "
                           f"(norm in (0.5, 2)), got norm {norm:g}")
    if abs(norm - 1.0) > 1e-12:
        quat = quat / norm
    return OdometryHalf(stamp, pos, quat, nu)


def assemble_state(odometry: OdometryHalf, joints: JointSample, topic: str = T.JOINTS
                   ) -> StateInput:
    """``x = [t_b, p_b, q, nu_b, q_dot]`` from the two validated halves of one stamp.

    ``topic``: the joint-state half's topic, named if the stamps differ.
    """
    if odometry.stamp_ns != joints.stamp_ns:
        raise MessageError(f"{topic}.header.stamp: {joints.stamp_ns} ns differs from the "
                           f"odometry stamp {odometry.stamp_ns} ns")
    return StateInput(odometry.stamp_ns, np.concatenate(
        [odometry.position, odometry.quaternion, joints.q, odometry.twist, joints.q_dot]))


def decode_state(msgs: RunMessages, odometry: bytes | memoryview, joints: bytes | memoryview,
                 limits: InputLimits = DEFAULT_LIMITS) -> StateInput:
    """The state ``x = [t_b, p_b (wxyz, unit), q, nu_b, q_dot]`` of one stamp.

    From ``/eely/state/odometry`` (base pose in ``world_ned``, twist in ``eely/base_link``)
    and ``/eely/state/joints`` with the same stamp, each validated on its own
    (:func:`decode_odometry`, :func:`decode_joints`).
    """
    return assemble_state(decode_odometry(msgs, odometry, limits),
                          decode_joints(msgs, joints, limits))


# ---------------------------------------------------------------------- references, status

def decode_reference(msgs: RunMessages, topic: str, data: bytes | memoryview,
                     decoded: dict[str, Any] | None = None) -> ReferenceSample:
    """A one-point ``trajectory_msgs/JointTrajectory`` reference (names in any order).

    ``decoded``: as for :func:`decode_command`.
    """
    names = msgs.reference_names[topic]
    fields = ("positions", "velocities", "accelerations")
    d = decoded if decoded is not None else _fast(msgs, topic, data)
    if d is not None:
        stamp = int(d["stamp"])
        out = [np.array(d[f]) for f in fields]          # writable copies, as kernels take
    else:
        m = deserialize(data, topic)
        stamp = stamp_ns(m.header, topic)
        order = name_order(m.joint_names, names, topic, "joint_names")
        if len(m.points) != 1:
            raise MessageError(f"{topic}.points: expected exactly 1 point, got "
                               f"{len(m.points)}")
        pt = m.points[0]
        n = len(m.joint_names)
        out = []
        for f in fields:
            a = np.asarray(getattr(pt, f), dtype=float).reshape(-1)
            if a.size != n:
                raise MessageError(f"{topic}.points[0].{f}: expected {n} values, got {a.size}")
            out.append(a[order])
    if not within(np.concatenate(out), math.inf):   # explain which field is bad
        for f, a in zip(fields, out, strict=True):
            checked_array(a, a.size, topic, f"points[0].{f}", names)
    return ReferenceSample(stamp, out[0], out[1], out[2])


def decode_supervisor(msgs: RunMessages, data: bytes | memoryview,
                      decoded: dict[str, Any] | None = None) -> SupervisorStatus:
    """``/eely/supervisor/status`` (``sensor_msgs/JointState``, ``position``; any name order).

    ``decoded``: as for :func:`decode_command`.
    """
    topic = T.SUPERVISOR_STATUS
    names: tuple[str, ...] = msgs.supervisor_names
    d = decoded if decoded is not None else _fast(msgs, topic, data)
    if d is not None:
        stamp, values = int(d["stamp"]), np.asarray(d["position"])
    else:
        try:
            stamp, (values,) = _named_arrays(data, topic, names, ("position",))
        except MessageError:                  # a status from before ``activation``
            if names != T.SUPERVISOR_NAMES:
                raise
            names = T.LEGACY_SUPERVISOR_NAMES
            stamp, (values,) = _named_arrays(data, topic, names, ("position",))
    values = checked_array(values, len(names), topic, "position", names)
    tasks = []
    for at in range(0, len(names), T.STATUS_SIZE):
        v = values[at:at + T.STATUS_SIZE]
        mode = v[0]
        if mode not in (1.0, 2.0):
            raise MessageError(f"{topic}.position[{at}] ({names[at]}): must be 1 or 2, got "
                               f"{mode:g}")
        act = float(mode == 2.0) if len(v) == 7 else float(v[7])
        if not 0.0 <= act <= 1.0 or (act > 0.0) != (mode == 2.0):
            raise MessageError(f"{topic}.position[{at + 7}] (activation): must be in [0, 1], "
                               f"above 0 exactly in mode 2, got {act:g} in mode {mode:g}")
        tasks.append(TaskStatus(int(mode), float(v[1]), float(v[2]), float(v[3]),
                                (v[4:5].copy(), v[5:6].copy(), v[6:7].copy()), act))
    first = tasks[0]
    return SupervisorStatus(stamp, first.mode, first.setpoint, first.value, first.rate,
                            first.reference, first.activation, tuple(tasks))


class StateAssembler:
    """Pairs odometry and joint-state messages of one stamp into a validated state.

    Pure and stamp-driven (the nodes feed it serialized messages as they arrive). Each half
    is validated on arrival, so a malformed message (a foreign one with the awaited stamp,
    say) is rejected at once and never takes the place of the good half it would otherwise
    be paired with. A half whose partner has not come within ``max_wait_ns`` of newer
    stamps is dropped. Stamps of complete states must increase
    (:class:`~eely_msgs_py.validation.StampGuard`).

    ``topics``: the state's odometry and joint-state topics, named by the errors (the
    sensors' by default; the estimate's, :data:`~eely_msgs_py.topics.ESTIMATE_TOPICS`, have
    the same layout).
    """

    def __init__(self, msgs: RunMessages, limits: InputLimits = DEFAULT_LIMITS,
                 max_wait_ns: int = 1_000_000_000,
                 topics: tuple[str, str] = (T.ODOMETRY, T.JOINTS)) -> None:
        self.msgs = msgs
        self.limits = limits
        self.max_wait_ns = max_wait_ns
        self.topics = topics
        self.odometry: dict[int, OdometryHalf] = {}
        self.joints: dict[int, JointSample] = {}
        self.guard = StampGuard(topics[0].rsplit("/", 1)[0])

    def add(self, data: bytes, is_odometry: bool) -> StateInput | None:
        """Validate one serialized half; the state once both halves of a stamp are in.

        Raises :class:`MessageError` for a half that does not decode or validate, or a
        state whose stamp does not increase.
        """
        if is_odometry:
            odo = decode_odometry(self.msgs, data, self.limits, self.topics[0])
            partner_j = self.joints.pop(odo.stamp_ns, None)
            if partner_j is None:
                self._store(self.odometry, odo.stamp_ns, odo)
                return None
            got = assemble_state(odo, partner_j, self.topics[1])
        else:
            jnt = decode_joints(self.msgs, data, self.limits, topic=self.topics[1])
            partner_o = self.odometry.pop(jnt.stamp_ns, None)
            if partner_o is None:
                self._store(self.joints, jnt.stamp_ns, jnt)
                return None
            got = assemble_state(partner_o, jnt, self.topics[1])
        self.guard.check(got.stamp_ns)
        return got

    def _store(self, table: dict[int, Any], stamp: int, half: Any) -> None:
        table.setdefault(stamp, half)                # the first valid half of a stamp stays
        for old in [s for s in table if s < stamp - self.max_wait_ns]:
            del table[old]                           # a half never matched


# ---------------------------------------------------------------------- many at once

def _rows_within(a: np.ndarray, limit: float | np.ndarray = math.inf) -> np.ndarray:
    """Per row of (n, k) ``a``: finite and ``|v| <= limit`` throughout.

    What :func:`~eely_msgs_py.validation.within`, then ``checked_array``, accept of a row.
    """
    return np.isfinite(a).all(axis=1) & (np.abs(a) <= limit).all(axis=1)


def command_rows(msgs: RunMessages, effort: np.ndarray, limits: InputLimits = DEFAULT_LIMITS
                 ) -> np.ndarray:
    """Which rows of (n, n_u) ``effort`` :func:`decode_command` accepts (in the run's layout)."""
    return _rows_within(effort, _command_bounds(len(msgs.thruster_names),
                                                len(msgs.joint_names), limits))


def joints_rows(position: np.ndarray, velocity: np.ndarray,
                limits: InputLimits = DEFAULT_LIMITS) -> np.ndarray:
    """Which rows of q, q_dot (n, n_q) :func:`decode_joints` accepts (in the run's layout)."""
    return (_rows_within(position, limits.max_joint_angle)
            & _rows_within(velocity, limits.max_speed))


QUATERNION_MARGIN = 1e-9
"""A quaternion norm this close to a bound of (0.5, 2) is left to :func:`decode_odometry`
(:func:`odometry_rows` sums the squares in another order than its dot product)."""


def odometry_rows(pose: np.ndarray, twist: np.ndarray, limits: InputLimits = DEFAULT_LIMITS
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Which rows :func:`decode_odometry` accepts: ``(valid, unsure)``.

    ``pose`` (n, 7) ``[x, y, z, qx, qy, qz, qw]``, ``twist`` (n, 6), in the run's layout.
    A row marked ``unsure`` (a norm within :data:`QUATERNION_MARGIN` of a bound) must be
    asked of :func:`decode_odometry` itself.
    """
    quat = pose[:, 3:7]
    valid = (_rows_within(pose[:, :3], limits.max_position) & _rows_within(quat)
             & _rows_within(twist, limits.max_speed))
    with np.errstate(over="ignore", invalid="ignore"):
        norm = np.sqrt((quat * quat).sum(axis=1))
    unsure = valid & ((np.abs(norm - 0.5) <= QUATERNION_MARGIN)
                      | (np.abs(norm - 2.0) <= QUATERNION_MARGIN))
    return valid & (norm > 0.5) & (norm < 2.0) & ~unsure, unsure


def reference_rows(positions: np.ndarray, velocities: np.ndarray,
                   accelerations: np.ndarray) -> np.ndarray:
    """Which rows :func:`decode_reference` accepts (in the run's layout): finite ones."""
    return _rows_within(positions) & _rows_within(velocities) & _rows_within(accelerations)


def supervisor_rows(position: np.ndarray) -> np.ndarray:
    """Which rows of (n, 8 k) ``position`` :func:`decode_supervisor` accepts (the run's).

    Finite, and for each of the k set-based tasks: mode 1 or 2, activation in [0, 1] and
    above 0 exactly in mode 2.
    """
    ok = _rows_within(position)
    for at in range(0, position.shape[1], T.STATUS_SIZE):
        mode, act = position[:, at], position[:, at + 7]
        ok &= (((mode == 1.0) | (mode == 2.0)) & (act >= 0.0) & (act <= 1.0)
               & ((act > 0.0) == (mode == 2.0)))
    return ok
