"""Bad input is rejected with the field named (at least 20 variants), good input passes."""

import copy
import math

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from eely_msgs_py import MessageError, RunMessages
from eely_msgs_py import topics as T
from eely_msgs_py.validation import (
    StampGuard,
    command_from_cdr,
    command_from_msg,
    joints_from_cdr,
    joints_from_msg,
    state_from_msgs,
    supervisor_from_cdr,
    supervisor_from_msg,
    trajectory_from_msg,
)

STORE = get_typestore(Stores.ROS2_KILTED)
JOINTS = tuple(f"joint{i}" for i in range(1, 9))
THRUSTERS = tuple(f"thruster{i}" for i in range(1, 8))
MSGS = RunMessages(JOINTS, THRUSTERS, ("x", "y", "z", "ex", "ey", "ez"))


def _decode(topic, data):
    return STORE.deserialize_cdr(data, T.TOPIC_TYPES[topic])


def good_command(stamp=2_000_000):
    return _decode(T.ACTUATORS, MSGS.actuators(stamp, np.arange(15, dtype=float)))


def good_state(stamp=2_000_000):
    x = np.zeros(29)
    x[3] = 1.0
    x[7:15] = 0.1
    return (_decode(T.ODOMETRY, MSGS.odometry(stamp, x)),
            _decode(T.JOINTS, MSGS.joints(stamp, x, np.zeros(8))))


def _cmd(mutate):
    msg = copy.deepcopy(good_command())
    mutate(msg)
    return msg


def _set(obj, field, value):
    setattr(obj, field, value)


COMMAND_VARIANTS = [
    ("NaN thrust", lambda m: m.effort.__setitem__(0, math.nan), r"effort\[0\] \(thruster1\): must be finite"),
    ("+Inf torque", lambda m: m.effort.__setitem__(9, math.inf), r"effort\[9\] \(joint3\): must be finite"),
    ("-Inf torque", lambda m: m.effort.__setitem__(14, -math.inf), r"joint8\): must be finite"),
    ("absurd thrust", lambda m: m.effort.__setitem__(3, 1e7), r"thruster4\): \|1e\+07\| exceeds"),
    ("absurd torque", lambda m: m.effort.__setitem__(7, -5e4), r"joint1\): \|-50000\| exceeds"),
    ("short effort", lambda m: _set(m, "effort", m.effort[:14]), r"effort: expected 15 values"),
    ("long effort", lambda m: _set(m, "effort", np.append(m.effort, 1.0)), r"effort: expected 15"),
    ("empty effort", lambda m: _set(m, "effort", np.zeros(0)), r"effort: expected 15 values"),
    ("unknown name", lambda m: m.name.__setitem__(0, "thruster9"), r"unknown name 'thruster9'"),
    ("missing name", lambda m: _set(m, "name", m.name[:-1]), r"name: missing joint8"),
    ("repeated name", lambda m: m.name.__setitem__(1, "thruster1"), r"'thruster1' appears twice"),
    ("no names", lambda m: _set(m, "name", []), r"name: missing thruster1"),
    ("bad nanosec", lambda m: _set(m.header.stamp, "nanosec", 2_000_000_000), r"header.stamp"),
    ("negative sec", lambda m: _set(m.header.stamp, "sec", -1), r"header.stamp: must have sec >= 0"),
]


@pytest.mark.parametrize("name,mutate,match", COMMAND_VARIANTS, ids=[v[0] for v in COMMAND_VARIANTS])
def test_bad_commands_are_rejected_naming_the_field(name, mutate, match):
    with pytest.raises(MessageError, match=match):
        command_from_msg(_cmd(mutate), THRUSTERS, JOINTS)


@pytest.mark.parametrize("name,mutate,match", COMMAND_VARIANTS, ids=[v[0] for v in COMMAND_VARIANTS])
def test_bad_command_bytes_are_rejected_the_same_on_the_fast_path(name, mutate, match):
    """What the simulator node does with the bytes it receives: the fast path for the run's
    own layout, field-by-field decoding for any other; either names the same field."""
    data = bytes(STORE.serialize_cdr(_cmd(mutate), T.TOPIC_TYPES[T.ACTUATORS]))
    with pytest.raises(MessageError, match=match):
        got = command_from_cdr(MSGS, data)
        if got is None:
            command_from_msg(_decode(T.ACTUATORS, data), THRUSTERS, JOINTS)


def test_fast_command_path_agrees_with_the_field_by_field_one():
    data = MSGS.actuators(4_000_000, np.linspace(-3.0, 3.0, 15))
    fast = command_from_cdr(MSGS, data)
    assert fast is not None
    slow = command_from_msg(_decode(T.ACTUATORS, data), THRUSTERS, JOINTS)
    assert fast[0] == slow[0] == 4_000_000
    np.testing.assert_array_equal(fast[1], slow[1])
    reordered = good_command()
    reordered.name = [*reordered.name[7:], *reordered.name[:7]]
    other = bytes(STORE.serialize_cdr(reordered, T.TOPIC_TYPES[T.ACTUATORS]))
    assert command_from_cdr(MSGS, other) is None          # another layout: decoded by fields


def test_commands_in_any_name_order_are_reordered():
    msg = good_command()
    perm = np.random.default_rng(0).permutation(15)
    msg.name = [msg.name[i] for i in perm]
    msg.effort = msg.effort[perm]
    stamp, u = command_from_msg(msg, THRUSTERS, JOINTS)
    assert stamp == 2_000_000
    np.testing.assert_array_equal(u, np.arange(15.0))


def _state(mutate_odom=None, mutate_joints=None):
    odom, joints = copy.deepcopy(good_state())
    if mutate_odom:
        mutate_odom(odom)
    if mutate_joints:
        mutate_joints(joints)
    return odom, joints


STATE_VARIANTS = [
    ("NaN position", lambda o: _set(o.pose.pose.position, "x", math.nan), None, r"position\[0\] \(x\): must be finite"),
    ("absurd position", lambda o: _set(o.pose.pose.position, "z", 1e9), None, r"position\[2\] \(z\): \|1e\+09\| exceeds"),
    ("zero quaternion", lambda o: _set(o.pose.pose.orientation, "w", 0.0), None, r"orientation: must be a unit quaternion"),
    ("Inf twist", lambda o: _set(o.twist.twist.angular, "y", math.inf), None, r"twist.twist\[4\] \(q\): must be finite"),
    ("absurd speed", lambda o: _set(o.twist.twist.linear, "x", 1e3), None, r"twist.twist\[0\] \(u\)"),
    ("wrong frame", lambda o: _set(o.header, "frame_id", "map"), None, r"frame_id: must be 'world_ned'"),
    ("wrong child frame", lambda o: _set(o, "child_frame_id", "base"), None, r"child_frame_id"),
    ("stamps differ", lambda o: _set(o.header.stamp, "nanosec", 4_000_000), None, r"differs from the odometry"),
    ("NaN joint", None, lambda j: j.position.__setitem__(2, math.nan), r"position\[2\]: must be finite"),
    ("short velocity", None, lambda j: _set(j, "velocity", j.velocity[:7]), r"velocity: expected 8"),
    ("unknown joint", None, lambda j: j.name.__setitem__(0, "elbow"), r"unknown name 'elbow'"),
    ("missing joint", None, lambda j: _set(j, "name", j.name[1:]), r"missing joint1"),
    ("absurd joint rate", None, lambda j: j.velocity.__setitem__(5, 1e4), r"velocity\[5\] \(joint6\)"),
]


@pytest.mark.parametrize("name,mo,mj,match", STATE_VARIANTS, ids=[v[0] for v in STATE_VARIANTS])
def test_bad_states_are_rejected_naming_the_field(name, mo, mj, match):
    with pytest.raises(MessageError, match=match):
        state_from_msgs(*_state(mo, mj), JOINTS)


def test_good_state_round_trips_bit_for_bit():
    stamp, x = state_from_msgs(*good_state(), JOINTS)
    assert stamp == 2_000_000 and x[3] == 1.0 and np.all(x[7:15] == 0.1)


def test_non_monotonic_stamps_are_rejected():
    guard = StampGuard("/eely/state")
    guard.check(10)
    guard.check(12)
    with pytest.raises(MessageError, match=r"must increase, got 12 ns after 12 ns"):
        guard.check(12)
    with pytest.raises(MessageError, match="got 5 ns"):
        guard.check(5)


def test_references_and_supervisor_status_are_validated():
    ref = _decode(T.REFERENCE_HEAD, MSGS.reference(T.REFERENCE_HEAD, 4, *np.ones((3, 6))))
    stamp, v, r, a = trajectory_from_msg(ref, T.REFERENCE_HEAD, T.HEAD_REFERENCE_NAMES)
    assert stamp == 4 and np.all(v == 1.0)
    bad = ref.points[0].positions.copy()
    bad[2] = math.nan
    ref.points[0].positions = bad
    with pytest.raises(MessageError, match=r"positions\[2\]: must be finite"):
        trajectory_from_msg(ref, T.REFERENCE_HEAD, T.HEAD_REFERENCE_NAMES)
    ref.points = []
    with pytest.raises(MessageError, match="expected exactly 1 point"):
        trajectory_from_msg(ref, T.REFERENCE_HEAD, T.HEAD_REFERENCE_NAMES)
    sup = _decode(T.SUPERVISOR_STATUS, MSGS.supervisor(6, 2, 0.1, 0.09, -0.01,
                                                       (0.095, -0.002, 4e-4)))
    got = supervisor_from_msg(sup)
    assert got[:5] == (6, 2, 0.1, 0.09, -0.01)
    assert [float(r[0]) for r in got.reference] == [0.095, -0.002, 4e-4]
    fast = supervisor_from_cdr(MSGS, MSGS.supervisor(6, 2, 0.1, 0.09, -0.01,
                                                     (0.095, -0.002, 4e-4)))
    assert fast is not None and fast[:5] == got[:5]
    assert [float(r[0]) for r in fast.reference] == [0.095, -0.002, 4e-4]
    sup.name = [*sup.name[4:], *sup.name[:4]]               # any order of names
    sup.position = np.concatenate([sup.position[4:], sup.position[:4]])
    assert supervisor_from_msg(sup)[:5] == got[:5]
    sup.name, sup.position = list(T.SUPERVISOR_NAMES), np.array([3.0, 0.1, 0.09, -0.01, 0, 0, 0])
    with pytest.raises(MessageError, match="mode.*must be 1 or 2"):
        supervisor_from_msg(sup)


def test_at_least_twenty_variants():
    assert len(COMMAND_VARIANTS) + len(STATE_VARIANTS) >= 20


JOINT_VARIANTS = [
    ("NaN angle", lambda j: j.position.__setitem__(2, math.nan), r"position\[2\].*must be finite"),
    ("Inf rate", lambda j: j.velocity.__setitem__(0, -math.inf), r"velocity\[0\].*must be finite"),
    ("absurd angle", lambda j: j.position.__setitem__(4, 40.0), r"position\[4\] \(joint5\): \|40\| exceeds"),
    ("absurd rate", lambda j: j.velocity.__setitem__(5, 1e4), r"velocity\[5\] \(joint6\)"),
    ("short position", lambda j: _set(j, "position", j.position[:7]), r"position: expected 8"),
    ("unknown joint", lambda j: j.name.__setitem__(0, "elbow"), r"unknown name 'elbow'"),
    ("missing joint", lambda j: _set(j, "name", j.name[1:]), r"missing joint1"),
    ("negative sec", lambda j: _set(j.header.stamp, "sec", -3), r"header.stamp: must have sec >= 0"),
]


@pytest.mark.parametrize("name,mutate,match", JOINT_VARIANTS, ids=[v[0] for v in JOINT_VARIANTS])
def test_bad_joint_states_are_rejected_on_either_path(name, mutate, match):
    """The supervisor's input (the joint state alone): fast path for the run's layout,
    field by field otherwise; both name the field."""
    _, joints = _state(mutate_joints=mutate)
    data = bytes(STORE.serialize_cdr(joints, T.TOPIC_TYPES[T.JOINTS]))
    with pytest.raises(MessageError, match=match):
        got = joints_from_cdr(MSGS, data)
        if got is None:
            joints_from_msg(_decode(T.JOINTS, data), JOINTS)


def test_joint_state_paths_agree_and_return_writable_arrays():
    _, joints = good_state(6_000_000)
    data = bytes(STORE.serialize_cdr(joints, T.TOPIC_TYPES[T.JOINTS]))
    fast = joints_from_cdr(MSGS, data)
    slow = joints_from_msg(joints, JOINTS)
    assert fast is not None and fast[0] == slow[0] == 6_000_000
    for a, b in zip(fast[1:], slow[1:], strict=True):
        np.testing.assert_array_equal(a, b)
        assert a.flags.writeable                  # kernels are compiled for writable arrays
