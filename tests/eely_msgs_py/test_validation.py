"""Bad input is rejected with the field named (at least 20 variants), good input passes.

Every case goes through the contract's one decoder per message kind, as bytes, as a node
receives it: a mutated message that keeps the run's layout takes the fast path, any other
the field-by-field fallback; both name the same field."""

import copy
import math

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from eely_msgs_py import MessageError, RunMessages
from eely_msgs_py import topics as T
from eely_msgs_py.codec import (
    StateAssembler,
    decode_command,
    decode_joints,
    decode_reference,
    decode_state,
    decode_supervisor,
)
from eely_msgs_py.validation import StampGuard

STORE = get_typestore(Stores.ROS2_KILTED)
JOINTS = tuple(f"joint{i}" for i in range(1, 9))
THRUSTERS = tuple(f"thruster{i}" for i in range(1, 8))
MSGS = RunMessages(JOINTS, THRUSTERS, ("x", "y", "z", "ex", "ey", "ez"))


def _decode(topic, data):
    return STORE.deserialize_cdr(data, T.TOPIC_TYPES[topic])


def _bytes(msg, topic):
    return bytes(STORE.serialize_cdr(msg, T.TOPIC_TYPES[topic]))


def _fast(topic, data):
    return MSGS.templates[topic].matches(data)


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
    ("1000-char frame", lambda m: _set(m.header, "frame_id", "f" * 1000), r"frame_id: at most 256 characters, got 1000"),
]


@pytest.mark.parametrize("name,mutate,match", COMMAND_VARIANTS, ids=[v[0] for v in COMMAND_VARIANTS])
def test_bad_commands_are_rejected_naming_the_field(name, mutate, match):
    with pytest.raises(MessageError, match=match):
        decode_command(MSGS, _bytes(_cmd(mutate), T.ACTUATORS))


def test_both_paths_are_exercised_by_the_command_variants():
    paths = {_fast(T.ACTUATORS, _bytes(_cmd(m), T.ACTUATORS)) for _, m, _ in COMMAND_VARIANTS}
    assert paths == {True, False}


def test_fast_command_path_agrees_with_the_field_by_field_one():
    data = MSGS.actuators(4_000_000, np.linspace(-3.0, 3.0, 15))
    assert _fast(T.ACTUATORS, data)
    fast = decode_command(MSGS, data)
    msg = _decode(T.ACTUATORS, data)
    msg.header.frame_id = "somewhere"                     # another layout: the fallback
    other = _bytes(msg, T.ACTUATORS)
    assert not _fast(T.ACTUATORS, other)
    slow = decode_command(MSGS, other)
    assert fast.stamp_ns == slow.stamp_ns == 4_000_000
    assert fast.u.tobytes() == slow.u.tobytes()


def test_commands_in_any_name_order_are_reordered():
    msg = good_command()
    perm = np.random.default_rng(0).permutation(15)
    msg.name = [msg.name[i] for i in perm]
    msg.effort = msg.effort[perm]
    stamp, u = decode_command(MSGS, _bytes(msg, T.ACTUATORS))
    assert stamp == 2_000_000
    np.testing.assert_array_equal(u, np.arange(15.0))


def test_undecodable_bytes_are_a_message_error():
    with pytest.raises(MessageError, match=r"/eely/cmd/actuators: cannot decode"):
        decode_command(MSGS, b"\x00\x01\x00\x00" + b"\xff" * 40)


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
    ("NaN joint", None, lambda j: j.position.__setitem__(2, math.nan), r"joints.position\[2\] \(joint3\): must be finite"),
    ("short velocity", None, lambda j: _set(j, "velocity", j.velocity[:7]), r"velocity: expected 8"),
    ("unknown joint", None, lambda j: j.name.__setitem__(0, "elbow"), r"unknown name 'elbow'"),
    ("missing joint", None, lambda j: _set(j, "name", j.name[1:]), r"missing joint1"),
    ("absurd joint rate", None, lambda j: j.velocity.__setitem__(5, 1e4), r"velocity\[5\] \(joint6\)"),
]


@pytest.mark.parametrize("name,mo,mj,match", STATE_VARIANTS, ids=[v[0] for v in STATE_VARIANTS])
def test_bad_states_are_rejected_naming_the_field(name, mo, mj, match):
    odom, joints = _state(mo, mj)
    with pytest.raises(MessageError, match=match):
        decode_state(MSGS, _bytes(odom, T.ODOMETRY), _bytes(joints, T.JOINTS))


def test_good_state_round_trips_bit_for_bit_on_both_paths():
    odom, joints = good_state()
    stamp, x = decode_state(MSGS, _bytes(odom, T.ODOMETRY), _bytes(joints, T.JOINTS))
    assert stamp == 2_000_000 and x[3] == 1.0 and np.all(x[7:15] == 0.1)
    joints.name = list(reversed(joints.name))              # another layout: the fallback
    joints.position = joints.position[::-1].copy()
    joints.velocity = joints.velocity[::-1].copy()
    joints.effort = joints.effort[::-1].copy()
    assert not _fast(T.JOINTS, _bytes(joints, T.JOINTS))
    _, y = decode_state(MSGS, _bytes(odom, T.ODOMETRY), _bytes(joints, T.JOINTS))
    assert x.tobytes() == y.tobytes()


def test_state_assembler_pairs_halves_by_stamp():
    asm = StateAssembler(MSGS)
    x = np.zeros(29)
    x[3] = 1.0
    o1, j1 = MSGS.odometry(2, x), MSGS.joints(2, x, np.zeros(8))
    o2, j2 = MSGS.odometry(4, x), MSGS.joints(4, x, np.zeros(8))
    assert asm.add(j1, False) is None
    assert asm.add(o2, True) is None                      # halves of two stamps interleave
    got = asm.add(o1, True)
    assert got is not None and got.stamp_ns == 2
    got = asm.add(j2, False)
    assert got is not None and got.stamp_ns == 4
    assert asm.add(MSGS.joints(2, x, np.zeros(8)), False) is None
    with pytest.raises(MessageError, match="must increase, got 2 ns after 4 ns"):
        asm.add(MSGS.odometry(2, x), True)


def test_non_monotonic_stamps_are_rejected():
    guard = StampGuard("/eely/state")
    guard.check(10)
    guard.check(12)
    with pytest.raises(MessageError, match=r"must increase, got 12 ns after 12 ns"):
        guard.check(12)
    with pytest.raises(MessageError, match="got 5 ns"):
        guard.check(5)


def test_references_and_supervisor_status_are_validated():
    data = MSGS.reference(T.REFERENCE_HEAD, 4, *np.ones((3, 6)))
    stamp, v, r, a = decode_reference(MSGS, T.REFERENCE_HEAD, data)
    assert stamp == 4 and np.all(v == 1.0) and v.flags.writeable
    ref = _decode(T.REFERENCE_HEAD, data)
    bad = ref.points[0].positions.copy()
    bad[2] = math.nan
    ref.points[0].positions = bad
    with pytest.raises(MessageError, match=r"positions\[2\] \(z\): must be finite"):
        decode_reference(MSGS, T.REFERENCE_HEAD, _bytes(ref, T.REFERENCE_HEAD))
    ref.points = []
    with pytest.raises(MessageError, match="expected exactly 1 point"):
        decode_reference(MSGS, T.REFERENCE_HEAD, _bytes(ref, T.REFERENCE_HEAD))
    data = MSGS.supervisor(6, 2, 0.1, 0.09, -0.01, (0.095, -0.002, 4e-4))
    got = decode_supervisor(MSGS, data)
    assert got[:5] == (6, 2, 0.1, 0.09, -0.01)
    assert [float(r[0]) for r in got.reference] == [0.095, -0.002, 4e-4]
    sup = _decode(T.SUPERVISOR_STATUS, data)
    sup.name = [*sup.name[4:], *sup.name[:4]]               # any order of names
    sup.position = np.concatenate([sup.position[4:], sup.position[:4]])
    assert not _fast(T.SUPERVISOR_STATUS, _bytes(sup, T.SUPERVISOR_STATUS))
    assert decode_supervisor(MSGS, _bytes(sup, T.SUPERVISOR_STATUS))[:5] == got[:5]
    sup.name, sup.position = list(T.SUPERVISOR_NAMES), np.array([3.0, 0.1, 0.09, -0.01, 0, 0, 0,
                                                                  1.0])
    with pytest.raises(MessageError, match=r"position\[0\] \(mode\): must be 1 or 2"):
        decode_supervisor(MSGS, _bytes(sup, T.SUPERVISOR_STATUS))
    for mode, act in ((2.0, 1.5), (1.0, 0.3), (2.0, 0.0)):
        sup.position = np.array([mode, 0.1, 0.09, -0.01, 0, 0, 0, act])
        with pytest.raises(MessageError, match=r"position\[7\] \(activation\)"):
            decode_supervisor(MSGS, _bytes(sup, T.SUPERVISOR_STATUS))
    assert decode_supervisor(MSGS, MSGS.supervisor(8, 2, 0.1, 0.09, -0.01, (0, 0, 0),
                                                   0.25)).activation == 0.25


def test_a_supervisor_status_from_before_the_activation_is_the_switch():
    """Bags recorded before ``activation`` existed (seven entries) still replay."""
    data = MSGS.supervisor(6, 2, 0.1, 0.09, -0.01, (0.095, -0.002, 4e-4))
    sup = _decode(T.SUPERVISOR_STATUS, data)
    sup.name, sup.position = list(T.LEGACY_SUPERVISOR_NAMES), sup.position[:7]
    got = decode_supervisor(MSGS, _bytes(sup, T.SUPERVISOR_STATUS))
    assert got[:5] == (6, 2, 0.1, 0.09, -0.01) and got.activation == 1.0
    sup.position = np.array([1.0, 0.1, 0.09, -0.01, 0, 0, 0])
    assert decode_supervisor(MSGS, _bytes(sup, T.SUPERVISOR_STATUS)).activation == 0.0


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
    """The supervisor's input (the joint state alone), as bytes."""
    _, joints = _state(mutate_joints=mutate)
    with pytest.raises(MessageError, match=match):
        decode_joints(MSGS, _bytes(joints, T.JOINTS))


def test_joint_state_paths_agree_and_return_writable_arrays():
    _, joints = good_state(6_000_000)
    fast = decode_joints(MSGS, _bytes(joints, T.JOINTS))
    joints.header.frame_id = "eely"                         # another layout: the fallback
    slow = decode_joints(MSGS, _bytes(joints, T.JOINTS))
    assert fast.stamp_ns == slow.stamp_ns == 6_000_000
    for a, b in zip(fast[1:], slow[1:], strict=True):
        np.testing.assert_array_equal(a, b)
        assert a.flags.writeable and b.flags.writeable   # kernels take writable arrays


def test_a_malformed_half_with_the_awaited_stamp_cannot_take_a_good_halfs_place():
    """A foreign odometry (zero quaternion) stamped like the real one arrives first: it is
    rejected at once, and the real halves of that stamp still make the state."""
    asm = StateAssembler(MSGS)
    odom, joints = good_state(8_000_000)
    bad = copy.deepcopy(odom)
    bad.pose.pose.orientation.w = 0.0
    with pytest.raises(MessageError, match="unit quaternion"):
        asm.add(_bytes(bad, T.ODOMETRY), True)
    assert asm.add(_bytes(joints, T.JOINTS), False) is None
    got = asm.add(_bytes(odom, T.ODOMETRY), True)
    assert got is not None and got.stamp_ns == 8_000_000


@pytest.mark.parametrize("topics", [(T.ODOMETRY, T.JOINTS), T.ESTIMATE_TOPICS])
def test_a_states_errors_name_the_topics_it_came_on(topics):
    """The estimate's halves (``/eely/estimate/*``, the sensors' layout) are named as such in
    every error: a value out of range on the fast path and on the fallback, a frame, the
    stamps' order. The sensors' assembler names ``/eely/state/*``."""
    odometry, joints = topics
    asm = StateAssembler(MSGS, topics=topics)
    odom, joint = good_state(8_000_000)
    bad = copy.deepcopy(odom)
    bad.pose.pose.position.y = math.nan
    with pytest.raises(MessageError, match=rf"^{odometry}\.pose\.pose\.position"):
        asm.add(_bytes(bad, T.ODOMETRY), True)
    bad = copy.deepcopy(odom)
    bad.child_frame_id = "elsewhere"
    with pytest.raises(MessageError, match=rf"^{odometry}\.child_frame_id"):
        asm.add(_bytes(bad, T.ODOMETRY), True)
    bad_j = copy.deepcopy(joint)
    bad_j.velocity[2] = 1e9
    assert _fast(T.JOINTS, _bytes(bad_j, T.JOINTS))
    with pytest.raises(MessageError, match=rf"^{joints}\.velocity"):
        asm.add(_bytes(bad_j, T.JOINTS), False)
    bad_j.name = list(reversed(bad_j.name))                # the fallback names it too
    bad_j.velocity = bad_j.velocity[::-1].copy()
    assert not _fast(T.JOINTS, _bytes(bad_j, T.JOINTS))
    with pytest.raises(MessageError, match=rf"^{joints}\.velocity"):
        asm.add(_bytes(bad_j, T.JOINTS), False)
    assert asm.add(_bytes(odom, T.ODOMETRY), True) is None
    assert asm.add(_bytes(joint, T.JOINTS), False) is not None
    later_odom, later_joint = good_state(8_000_000)
    asm.add(_bytes(later_odom, T.ODOMETRY), True)
    prefix = odometry.rsplit("/", 1)[0]
    with pytest.raises(MessageError, match=rf"^{prefix}\.header\.stamp: must increase"):
        asm.add(_bytes(later_joint, T.JOINTS), False)
