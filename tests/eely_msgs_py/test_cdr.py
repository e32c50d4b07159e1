import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from eely_msgs_py import MessageError, RunMessages
from eely_msgs_py import topics as T
from eely_msgs_py.codec import decode_state

STORE = get_typestore(Stores.ROS2_KILTED)
JOINTS = [f"joint{i}" for i in range(1, 9)]
THRUSTERS = [f"thruster{i}" for i in range(1, 8)]
COMPONENTS = ["x", "y", "z", "ex", "ey", "ez", "sigma"]


def _state(rng):
    x = rng.normal(size=29)
    x[3:7] /= np.linalg.norm(x[3:7])
    return x


@pytest.fixture()
def msgs():
    return RunMessages(JOINTS, THRUSTERS, COMPONENTS)


def _all(msgs, rng, stamp):
    x = _state(rng)
    return x, {
        T.CLOCK: msgs.clock(stamp),
        T.ODOMETRY: msgs.odometry(stamp, x),
        T.JOINTS: msgs.joints(stamp, x, rng.normal(size=8)),
        T.HEAD: msgs.head(stamp, x[0:3], x[3:7]),
        T.ACTUATORS: msgs.actuators(stamp, rng.normal(size=15)),
        T.REFERENCE_HEAD: msgs.reference(T.REFERENCE_HEAD, stamp, *rng.normal(size=(3, 6))),
        T.REFERENCE_JOINTS: msgs.reference(T.REFERENCE_JOINTS, stamp, *rng.normal(size=(3, 8))),
        T.REFERENCE_SIGMA: msgs.reference(T.REFERENCE_SIGMA, stamp, *rng.normal(size=(3, 1))),
        T.SUPERVISOR_STATUS: msgs.supervisor(stamp, 2, 0.1, 0.09, -0.01,
                                             (0.095, -0.002, 0.0004), 0.75),
        T.CONTROLLER_STATUS: msgs.controller(stamp, rng.normal(size=7), rng.normal(size=7),
                                             0.2, 0.01),
        T.SIM_STATUS: msgs.sim_status(stamp, 3, 1),
        T.SIM_TIMING: msgs.sim_timing(stamp, 1.25e-3, False, True, 2e-5),
        T.ALLOCATION_STATUS: msgs.allocation(stamp, 0.25, 2, 3, 0.5),
        T.GROUND_TRUTH_ODOMETRY: msgs.odometry(stamp, x, T.GROUND_TRUTH_ODOMETRY),
        T.GROUND_TRUTH_JOINTS: msgs.joints(stamp, x, rng.normal(size=8), T.GROUND_TRUTH_JOINTS),
        T.APPLIED_ACTUATORS: msgs.actuators(stamp, rng.normal(size=15), T.APPLIED_ACTUATORS),
        T.ESTIMATE_ODOMETRY: msgs.odometry(stamp, x, T.ESTIMATE_ODOMETRY),
        T.ESTIMATE_JOINTS: msgs.joints(stamp, x, rng.normal(size=8), T.ESTIMATE_JOINTS),
    }


def test_bytes_equal_a_standard_serializer(msgs):
    """Our fixed-layout encoding is byte for byte what rosbags' CDR serializer writes."""
    rng = np.random.default_rng(0)
    for stamp in (0, 2_000_000, 123_456_789_012):
        _, encoded = _all(msgs, rng, stamp)
        assert set(encoded) == set(T.TOPIC_TYPES)
        for topic, data in encoded.items():
            msg = STORE.deserialize_cdr(data, T.TOPIC_TYPES[topic])
            assert bytes(STORE.serialize_cdr(msg, T.TOPIC_TYPES[topic])) == data, topic
            assert len(data) == msgs.templates[topic].size


def test_decoded_fields_have_the_contract_meaning(msgs):
    rng = np.random.default_rng(1)
    x, enc = _all(msgs, rng, 5_002_000_001)
    odom = STORE.deserialize_cdr(enc[T.ODOMETRY], "nav_msgs/msg/Odometry")
    assert odom.header.frame_id == "world_ned" and odom.child_frame_id == "eely/base_link"
    assert (odom.header.stamp.sec, odom.header.stamp.nanosec) == (5, 2_000_001)
    q = odom.pose.pose.orientation
    np.testing.assert_allclose([q.w, q.x, q.y, q.z], x[3:7])
    np.testing.assert_allclose([odom.twist.twist.angular.x, odom.twist.twist.angular.z],
                               [x[18], x[20]])
    js = STORE.deserialize_cdr(enc[T.JOINTS], "sensor_msgs/msg/JointState")
    assert list(js.name) == JOINTS
    np.testing.assert_allclose(js.position, x[7:15])
    np.testing.assert_allclose(js.velocity, x[21:29])
    cmd = STORE.deserialize_cdr(enc[T.ACTUATORS], "sensor_msgs/msg/JointState")
    assert list(cmd.name) == THRUSTERS + JOINTS and len(cmd.position) == 0
    sample = decode_state(msgs, enc[T.ODOMETRY], enc[T.JOINTS])
    np.testing.assert_allclose(sample.x, x)
    assert sample.stamp_ns == 5_002_000_001


def test_round_trip_every_topic(msgs):
    rng = np.random.default_rng(2)
    u = rng.normal(size=15)
    got = msgs.decode(T.ACTUATORS, msgs.actuators(42, u))
    assert got["stamp"] == 42
    np.testing.assert_array_equal(got["effort"], u)
    ref = rng.normal(size=(3, 6))
    got = msgs.decode(T.REFERENCE_HEAD, msgs.reference(T.REFERENCE_HEAD, 7, *ref))
    for name, row in zip(("positions", "velocities", "accelerations"), ref, strict=True):
        np.testing.assert_array_equal(got[name], row)


def test_malformed_inputs_name_the_field(msgs):
    with pytest.raises(MessageError, match=r"/eely/cmd/actuators\.effort: expected 15"):
        msgs.actuators(0, np.zeros(14))
    with pytest.raises(MessageError, match="/eely/state/joints: the message does not have"):
        msgs.decode(T.JOINTS, b"\x00\x01\x00\x00" + b"\x00" * 20)
    with pytest.raises(MessageError, match="not a topic"):
        msgs.decode("/nope", b"")
    odom = msgs.odometry(1, _state(np.random.default_rng(3)))
    joints = msgs.joints(2, _state(np.random.default_rng(3)), np.zeros(8))
    with pytest.raises(MessageError, match="differs from the odometry stamp"):
        decode_state(msgs, odom, joints)


def test_encodings_are_independent_copies(msgs):
    """Each encode writes into the template's one image and copies it out: an earlier
    message's bytes do not change, and a value of the wrong size is refused by name."""
    rng = np.random.default_rng(5)
    first = _all(msgs, rng, 2_000_000)[1]
    kept = {topic: bytes(data) for topic, data in first.items()}
    second = _all(msgs, rng, 4_000_000)[1]
    assert first == kept
    assert all(second[t] != first[t] for t in first)          # new stamps, new values
    with pytest.raises(MessageError, match="effort: expected 15 values, got 3"):
        msgs.actuators(0, np.zeros(3))


def test_decode_rows_is_matches_and_decode_of_each_row(msgs):
    """The array codec of many messages against the one-message codec, every topic, with
    bytes flipped anywhere (layout, values, stamps) and up to 8 trailing bytes."""
    rng = np.random.default_rng(3)
    for topic, template in msgs.templates.items():
        datas = []
        for k in range(60):
            data = bytearray(_all(msgs, rng, 2_000_000 * k + 10**9 * int(rng.integers(3)))[1]
                             [topic])
            for _ in range(int(rng.integers(3))):
                data[int(rng.integers(len(data)))] ^= int(rng.integers(1, 256))
            datas.append(bytes(data))
        for extra in (0, 4, 8):
            rows = np.frombuffer(b"".join(d + bytes(extra) for d in datas),
                                 dtype=np.uint8).reshape(len(datas), -1)
            ok, values = template.decode_rows(rows)
            assert 0 < ok.sum() < len(datas), topic          # some broken, some not
            for i, data in enumerate(datas):
                data = data + bytes(extra)
                try:
                    one = template.decode(data, check=True)
                except MessageError:
                    one = None
                assert ok[i] == (one is not None), (topic, i)
                if one is None:
                    continue
                for name, v in one.items():
                    if isinstance(v, int):
                        assert values[name][i] == v
                    else:
                        assert np.array_equal(values[name][i], v, equal_nan=True)
        with pytest.raises(MessageError, match=topic):
            template.decode_rows(np.zeros((2, template.size + 9), dtype=np.uint8))


def _generic(msgs, stamp, topic, x, rng):
    """A message built by its template's generic encode, and the builder's same values."""
    tpl = msgs.templates[topic]
    if topic in (T.ODOMETRY, T.GROUND_TRUTH_ODOMETRY):
        pose = np.concatenate([x[0:3], x[4:7], x[3:4]])           # wxyz -> xyzw
        return (tpl.encode(stamp, pose, np.zeros(36), x[15:21], np.zeros(36)),
                msgs.odometry(stamp, x, topic))
    if topic == T.HEAD:
        return (tpl.encode(stamp, np.concatenate([x[0:3], x[4:7], x[3:4]])),
                msgs.head(stamp, x[0:3], x[3:7]))
    if topic == T.SUPERVISOR_STATUS:
        ref = (np.array([0.095]), -0.002, np.float64(0.0004))     # (1,) arrays or scalars
        return (tpl.encode(stamp, [2.0, 0.1, 0.09, -0.01, 0.095, -0.002, 0.0004, 0.75]),
                msgs.supervisor(stamp, 2, 0.1, 0.09, -0.01, ref, 0.75))
    if topic == T.CONTROLLER_STATUS:
        e, e_dot = rng.normal(size=(2, 7))
        return (tpl.encode(stamp, np.append(e, 0.2), np.append(e_dot, 0.01)),
                msgs.controller(stamp, e, e_dot, 0.2, 0.01))
    if topic == T.ALLOCATION_STATUS:
        return tpl.encode(stamp, [0.25, 2.0, 3.0, 0.5]), msgs.allocation(stamp, 0.25, 2, 3, 0.5)
    raise AssertionError(topic)


@pytest.mark.parametrize("topic", [T.ODOMETRY, T.GROUND_TRUTH_ODOMETRY, T.HEAD,
                                   T.SUPERVISOR_STATUS, T.CONTROLLER_STATUS,
                                   T.ALLOCATION_STATUS])
def test_builders_write_what_the_generic_encode_writes(msgs, topic):
    """The builders that place values themselves (the quaternion's order, the status
    entries) against their template's slot-by-slot encode of the same values."""
    rng = np.random.default_rng(6)
    for stamp in (0, 2_000_000, 123_456_789_012):
        generic, built = _generic(msgs, stamp, topic, _state(rng), rng)
        assert built == generic


def test_a_placed_message_is_the_encoded_one(msgs):
    """A message laid into a larger buffer at an odd offset, written slot by slot in place,
    holds the bytes encode builds from the same values; the bytes around it are untouched,
    a slot never written keeps zeros, and bad values or a buffer too small are refused."""
    rng = np.random.default_rng(7)
    tpl = msgs.templates[T.JOINTS]
    buf = bytearray(b"\xaa" * (tpl.size + 20))
    m = tpl.place(buf, 13)
    assert buf[:13] == b"\xaa" * 13 and buf[13 + tpl.size:] == b"\xaa" * 7
    assert m.tobytes() == tpl.encode(0, np.zeros(8), np.zeros(8), np.zeros(8))
    for stamp in (2_000_000, 5_000_000_001):
        q, q_dot, tau = rng.normal(size=(3, 8))
        m.put("position", q)
        m.put("velocity", q_dot.reshape(2, 4))                    # any shape of that size
        m.put("effort", list(tau))
        m.stamp(stamp)
        assert m.tobytes() == tpl.encode(stamp, q, q_dot, tau)
    assert buf[:13] == b"\xaa" * 13 and buf[13 + tpl.size:] == b"\xaa" * 7
    with pytest.raises(MessageError, match=r"/eely/state/joints\.effort: expected 8 values, "
                                           r"got 7"):
        m.put("effort", np.zeros(7))
    with pytest.raises(MessageError, match="do not fit at 21 of a buffer"):
        tpl.place(buf, 21)
    with pytest.raises(MessageError, match="a state of 29 values expected"):
        msgs.odometry(0, np.zeros(28))
    with pytest.raises(MessageError, match="task errors and rates of 7 values"):
        msgs.controller(0, np.zeros(6), np.zeros(6), 0.0, 0.0)
    with pytest.raises(MessageError, match=r"\(3,\) position and a \(4,\) quaternion"):
        msgs.head(0, np.zeros(3), np.zeros(3))
    with pytest.raises(MessageError, match="reference is .value, rate, accel., got 2"):
        msgs.supervisor(0, 2, 0.1, 0.1, 0.0, (0.1, 0.0), 1.0)
