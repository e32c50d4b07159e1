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
        T.ALLOCATION_STATUS: msgs.allocation(stamp, 0.25, 2, 3, 0.5),
        T.GROUND_TRUTH_ODOMETRY: msgs.odometry(stamp, x, T.GROUND_TRUTH_ODOMETRY),
        T.GROUND_TRUTH_JOINTS: msgs.joints(stamp, x, rng.normal(size=8), T.GROUND_TRUTH_JOINTS),
        T.APPLIED_ACTUATORS: msgs.actuators(stamp, rng.normal(size=15), T.APPLIED_ACTUATORS),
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
