import json
import struct

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from eely_msgs_py import BagError, RunMessages
from eely_msgs_py import topics as T
from eely_msgs_py.bag import (
    BagWriter,
    MemoryBag,
    RecordBatch,
    mcap_file,
    message_records,
    read_message_chunks,
    read_messages,
    read_run_info,
    recover,
    update_run_info,
)
from tests.eely_msgs_py.test_cdr import COMPONENTS, JOINTS, THRUSTERS, _all


@pytest.fixture()
def bag(tmp_path):
    msgs = RunMessages(JOINTS, THRUSTERS, COMPONENTS)
    rng = np.random.default_rng(4)
    path = tmp_path / "bag"
    with BagWriter(path) as w:
        w.add_run_info({"scenario": "test"})
        for k in range(50):
            _, enc = _all(msgs, rng, k * 2_000_000)
            for topic, data in enc.items():
                w.write(topic, k * 2_000_000, data)
    return path


def test_rosbags_anyreader_decodes_every_message(bag):
    counts = {}
    with AnyReader([bag]) as reader:
        assert {c.topic for c in reader.connections} == set(T.TOPIC_TYPES)
        for conn, _stamp, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            assert msg is not None
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
        for conn in reader.connections:
            assert "reliability" in str(conn.ext.offered_qos_profiles)
    assert counts == dict.fromkeys(T.TOPIC_TYPES, 50)


def test_mcap_ros2_decodes_every_message(bag):
    n = 0
    with (bag / "bag.mcap").open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary.statistics.message_count == 50 * len(T.TOPIC_TYPES)
        assert all(c.compression == "zstd" for c in summary.chunk_indexes)
        for _, _channel, message, decoded in reader.iter_decoded_messages():
            assert decoded is not None and message.log_time % 2_000_000 == 0
            n += 1
    assert n == 50 * len(T.TOPIC_TYPES)


def test_metadata_and_run_info(bag):
    import yaml
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap" and meta["message_count"] == 50 * len(T.TOPIC_TYPES)
    assert meta["duration"]["nanoseconds"] == 49 * 2_000_000
    info = read_run_info(bag)
    assert info["scenario"] == "test"
    assert json.loads(meta["custom_data"]["eely_run"]) == {"scenario": "test"}   # rosbags'
    assert all(t["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
               for t in meta["topics_with_message_count"])
    update_run_info(bag, {"status": "completed"})          # metadata.yaml stays rosbags'
    assert read_run_info(bag) == {"scenario": "test", "status": "completed"}
    stamps = [s for t, s, _ in read_messages(bag, {T.CLOCK})]
    assert stamps == [k * 2_000_000 for k in range(50)]


def test_writer_refuses_to_overwrite_and_unknown_topics(bag, tmp_path):
    with pytest.raises(BagError, match="already exists"):
        BagWriter(bag)
    with BagWriter(tmp_path / "b2", {T.CLOCK: "rosgraph_msgs/msg/Clock"}) as w:
        with pytest.raises(BagError, match="not a registered topic"):
            w.write("/x", 0, b"")
    with pytest.raises(BagError, match="not a known ROS 2 message type"):
        BagWriter(tmp_path / "b3", {"/x": "nope_msgs/msg/Nope"})


def test_a_killed_writer_loses_at_most_the_flush_interval_and_is_recovered(tmp_path):
    """The chunk is flushed every 0.5 s of log time (rosbags alone would wait for 1 MiB);
    the run description is on disk from the start; recover() rebuilds a readable bag."""
    msgs = RunMessages(JOINTS, THRUSTERS, COMPONENTS)
    rng = np.random.default_rng(9)
    path = tmp_path / "bag"
    w = BagWriter(path, {T.CLOCK: "rosgraph_msgs/msg/Clock", T.JOINTS: "sensor_msgs/msg/JointState"})
    w.add_run_info({"scenario": "killed"})
    sizes = []
    for k in range(1500):                                  # 3 s of log time
        _, enc = _all(msgs, rng, k * 2_000_000)
        w.write(T.CLOCK, k * 2_000_000, enc[T.CLOCK])
        w.write(T.JOINTS, k * 2_000_000, enc[T.JOINTS])
        sizes.append((path / "bag.mcap").stat().st_size)
    # never closed: as if the process were killed here
    assert sizes[300] > sizes[200] and sizes[-1] > sizes[1100]  # flushed while writing
    assert not (path / "metadata.yaml").exists()
    assert read_run_info(path) == {"scenario": "killed"}
    got = recover(path)
    assert got.last_ns >= (1500 - 1) * 2_000_000 - 500_000_000
    assert min(got.counts.values()) >= 1250
    assert abs(got.counts[T.CLOCK] - got.counts[T.JOINTS]) <= 1
    assert read_run_info(path)["status"] == "recovered"
    assert read_run_info(path)["scenario"] == "killed"
    with AnyReader([path]) as reader:
        assert sum(1 for _ in reader.messages()) == sum(got.counts.values())
    assert (tmp_path / "bag.broken" / "bag.mcap").exists()
    import yaml
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"][0]
           for t in meta["topics_with_message_count"]}
    assert qos[T.JOINTS]["reliability"] == "reliable" and qos[T.JOINTS]["depth"] == 1000


def test_memory_bag_keeps_copies_in_log_time_order_as_mcap_does(tmp_path):
    """The same messages written to an MCAP bag and to a MemoryBag read back the same: the
    same bytes, log-time order, ties in write order (an encoder's reused buffer is copied)."""
    from eely_msgs_py import topics as T
    from eely_msgs_py.bag import BagError, BagWriter, MemoryBag, read_messages

    topics = {T.CLOCK: T.TOPIC_TYPES[T.CLOCK], T.HEAD: T.TOPIC_TYPES[T.HEAD]}
    mem, disk = MemoryBag(topics), BagWriter(tmp_path / "bag", topics)
    buf = bytearray(8)
    for stamp, topic in ((2, T.HEAD), (1, T.CLOCK), (2, T.CLOCK), (1, T.HEAD), (3, T.HEAD)):
        buf[:] = bytes([stamp, len(topic)]) * 4
        for bag in (mem, disk):
            bag.write(topic, stamp, memoryview(buf))
    disk.close()
    got = list(mem.messages())
    assert got == list(read_messages(tmp_path / "bag"))
    assert [(t, s) for t, s, _ in got] == [(T.CLOCK, 1), (T.HEAD, 1), (T.HEAD, 2), (T.CLOCK, 2),
                                           (T.HEAD, 3)]
    assert list(mem.messages({T.CLOCK})) == [m for m in got if m[0] == T.CLOCK]
    with pytest.raises(BagError, match="not a registered topic"):
        mem.write(T.ODOMETRY, 4, b"x")


def test_read_messages_merges_chunks_in_mcaps_log_time_order(tmp_path):
    """Messages written out of log-time order across many chunks that overlap in time read
    back as mcap's own ``iter_messages(log_time_order=True)`` reads them: the same bytes,
    log-time order, ties in file order; with a topic filter, that order's subsequence."""
    topics = {t: T.TOPIC_TYPES[t] for t in (T.CLOCK, T.HEAD, T.JOINTS)}
    rng = np.random.default_rng(11)
    with BagWriter(tmp_path / "bag", topics, flush_interval_ns=40) as w:
        for k in range(3000):
            stamp = int(10 * (k // 7) + rng.integers(-60, 60))          # late and early
            topic = list(topics)[int(rng.integers(0, 3))]
            w.write(topic, max(stamp, 0), rng.bytes(int(rng.integers(1, 40))))
    with (tmp_path / "bag" / "bag.mcap").open("rb") as fh:
        reader = make_reader(fh)
        assert len(reader.get_summary().chunk_indexes) > 50
        ref = [(c.topic, m.log_time, m.data) for _, c, m in reader.iter_messages(
            log_time_order=True)]
    got = list(read_messages(tmp_path / "bag"))
    assert len(got) == 3000 and got == ref
    assert [m[1] for m in got] == sorted(m[1] for m in got)
    assert list(read_messages(tmp_path / "bag", {T.HEAD, T.CLOCK})) == \
        [m for m in ref if m[0] in (T.HEAD, T.CLOCK)]


def _chunk_list(path, topics=None):
    chunks = read_message_chunks(path, topics)
    if chunks is None:
        return None
    return [(c.topic[int(cid)], int(t), c.raw[a:a + n].tobytes()) for c in chunks
            for cid, t, a, n in zip(c.channel, c.log_time, c.start, c.size, strict=True)]


@pytest.mark.parametrize("flush_ns", [1, 40, 10**12])
def test_message_chunks_are_read_messages_where_the_chunks_are_in_order(tmp_path, flush_ns):
    """Chunks that follow each other in log time, each in order or not, read as arrays:
    read_messages' messages, order (ties in file order) and bytes, with a topic filter
    too; chunks that overlap in time are left to read_messages."""
    topics = {t: T.TOPIC_TYPES[t] for t in (T.CLOCK, T.HEAD, T.JOINTS)}
    rng = np.random.default_rng(12)
    with BagWriter(tmp_path / "bag", topics, flush_interval_ns=flush_ns) as w:
        for k in range(2000):
            topic = list(topics)[int(rng.integers(0, 3))]
            late = int(rng.integers(0, 3)) if flush_ns > 10**9 else 0   # in one chunk
            w.write(topic, 10 * (k // 5) - late + 2, rng.bytes(int(rng.integers(0, 300))))
    got = _chunk_list(tmp_path / "bag")
    assert got is not None and len(got) == 2000
    assert got == list(read_messages(tmp_path / "bag"))
    assert _chunk_list(tmp_path / "bag", {T.HEAD}) == list(read_messages(tmp_path / "bag",
                                                                         {T.HEAD}))
    with BagWriter(tmp_path / "late", topics, flush_interval_ns=40) as w:
        for k in range(200):
            w.write(T.HEAD, 1000 - 5 * k if k % 50 == 0 else 10 * k, b"x")
    assert _chunk_list(tmp_path / "late") is None
    assert len(list(read_messages(tmp_path / "late"))) == 200


def test_a_chunk_cut_inside_a_record_is_refused():
    rec = struct.pack("<BQHIQQ", 5, 22 + 4, 1, 0, 7, 7) + b"abcd"
    cid, t, start, size, whole = message_records(np.frombuffer(rec * 2, dtype=np.uint8))
    assert whole and cid.tolist() == [1, 1] and t.tolist() == [7, 7]
    assert size.tolist() == [4, 4] and start.tolist() == [31, 31 + len(rec)]
    assert not message_records(np.frombuffer(rec + rec[:5], dtype=np.uint8))[4]
    cut = message_records(np.frombuffer(rec + rec[:-2], dtype=np.uint8))   # data cut short
    assert cut[4] and cut[3].tolist() == [4, 2]


def test_the_writers_fast_path_writes_rosbags_bytes(tmp_path):
    """BagWriter fills rosbags' MCAP storage itself (no per-message connection search or
    record buffers): the file and metadata.yaml are byte for byte those of rosbags' own
    ``Writer.write``, chunk boundaries (flushes and 1 MiB) included."""
    msgs = RunMessages(JOINTS, THRUSTERS, COMPONENTS)
    files = {}
    for name, fast in (("fast", True), ("public", False)):
        rng = np.random.default_rng(8)
        with BagWriter(tmp_path / name / "bag", flush_interval_ns=30_000_000) as w:
            assert w._storage is not None             # this rosbags has the fields
            if not fast:
                w._storage = None                     # rosbags' Writer.write for each one
            w.add_run_info({"scenario": "test"})
            for k in range(400):
                _, enc = _all(msgs, rng, k * 2_000_000)
                for topic, data in enc.items():
                    w.write(topic, k * 2_000_000, data)
            w.write(T.HEAD, 0, bytes(3_000_000))       # one message beyond a chunk's size
        files[name] = (mcap_file(tmp_path / name / "bag").read_bytes(),
                       (tmp_path / name / "bag" / "metadata.yaml").read_bytes())
    assert files["fast"] == files["public"]
    assert len(list(read_messages(tmp_path / "fast" / "bag"))) == 400 * len(T.TOPIC_TYPES) + 1


def _batch_steps(msgs, batch, rng, steps, single):
    """Fill and write ``steps`` batches; the per-message bytes of each step for ``single``.

    Between batches, ``single`` also receives a message of a topic outside the batch (as
    the runner writes the simulator's status when its counts change)."""
    for k in range(steps):
        stamp = k * 2_000_000
        x = rng.normal(size=29)
        u, tau = rng.normal(size=15), rng.normal(size=8)
        ref = rng.normal(size=(3, 6))
        msgs.put_odometry(batch[T.ODOMETRY], x)
        msgs.put_joints(batch[T.JOINTS], x, tau)
        msgs.put_reference(batch[T.REFERENCE_HEAD], *ref)
        msgs.put_actuators(batch[T.ACTUATORS], u)
        msgs.put_allocation(batch[T.ALLOCATION_STATUS], 0.5, k % 3, 2, 1.0)
        batch.write(stamp)
        for topic, data in ((T.CLOCK, msgs.clock(stamp)), (T.ODOMETRY, msgs.odometry(stamp, x)),
                            (T.JOINTS, msgs.joints(stamp, x, tau)),
                            (T.REFERENCE_HEAD, msgs.reference(T.REFERENCE_HEAD, stamp, *ref)),
                            (T.ACTUATORS, msgs.actuators(stamp, u)),
                            (T.ALLOCATION_STATUS, msgs.allocation(stamp, 0.5, k % 3, 2, 1.0))):
            single.write(topic, stamp, data)
        if k % 7 == 3:
            status = msgs.sim_status(stamp, k, 0)
            batch.bag.write(T.SIM_STATUS, stamp, status)
            single.write(T.SIM_STATUS, stamp, status)


BATCHED = (T.CLOCK, T.ODOMETRY, T.JOINTS, T.REFERENCE_HEAD, T.ACTUATORS, T.ALLOCATION_STATUS)


@pytest.mark.parametrize("flush_ns", [30_000_000, 10**15])
def test_a_record_batch_writes_the_messages_write_writes(tmp_path, flush_ns):
    """A step's messages laid out once as MCAP records (RecordBatch) and written at once
    against each message built and written by itself: the same messages read back (bytes,
    log times, order) through our reader, rosbags and mcap, the same message counts in
    metadata.yaml and the MCAP statistics, with flushes (or 1 MiB chunks) between steps; and
    a MemoryBag keeps the same."""
    msgs = RunMessages(JOINTS, THRUSTERS, COMPONENTS)
    with (BagWriter(tmp_path / "batch", flush_interval_ns=flush_ns) as batched,
          BagWriter(tmp_path / "single", flush_interval_ns=flush_ns) as single):
        batch = RecordBatch(batched, [(t, msgs.templates[t]) for t in BATCHED])
        _batch_steps(msgs, batch, np.random.default_rng(9), 3000, single)
    mem, mem_single = MemoryBag(), MemoryBag()
    _batch_steps(msgs, RecordBatch(mem, [(t, msgs.templates[t]) for t in BATCHED]),
                 np.random.default_rng(9), 300, mem_single)
    assert list(mem.messages()) == list(mem_single.messages())
    assert len(mem) == len(mem_single) == 300 * 6 + 43        # a batch's messages counted
    some = {T.ODOMETRY, T.SIM_STATUS}                          # cut out of the batch's bytes
    assert list(mem.messages(some)) == list(mem_single.messages(some))
    assert all(type(data) is bytes for _, _, data in mem.messages())
    assert list(mem.messages()) == list(read_messages(tmp_path / "single"))[:len(mem)]

    got = list(read_messages(tmp_path / "batch"))
    assert got == list(read_messages(tmp_path / "single"))
    for name in ("batch", "single"):
        _check_message_indexes(mcap_file(tmp_path / name))
    assert len(got) == 3000 * 6 + 429
    summaries = []
    for name in ("batch", "single"):
        with mcap_file(tmp_path / name).open("rb") as fh:
            reader = make_reader(fh)
            summary = reader.get_summary()
            assert len(summary.chunk_indexes) > 5
            summaries.append(summary.statistics.channel_message_counts)
            assert [(c.topic, m.log_time, m.data) for _, c, m in reader.iter_messages()] == got
        with AnyReader([tmp_path / name]) as reader:
            assert [(c.topic, t, bytes(d)) for c, t, d in reader.messages()] == got
    assert summaries[0] == summaries[1]
    meta = [yaml.safe_load((tmp_path / n / "metadata.yaml").read_text())
            ["rosbag2_bagfile_information"] for n in ("batch", "single")]
    assert meta[0]["topics_with_message_count"] == meta[1]["topics_with_message_count"]
    assert meta[0]["message_count"] == len(got)


def _check_message_indexes(path):
    """Each chunk's MessageIndex records (MCAP spec), read against the chunk's own records:
    one per channel in the chunk, in the order the channels first come in it, each listing
    (log time, offset) of every Message record of its channel in write order."""
    import struct

    from mcap.records import Chunk, MessageIndex
    from mcap.stream_reader import StreamReader

    try:
        from compression import zstd
    except ImportError:
        from backports import zstd
    chunks = 0
    with path.open("rb") as fh:
        records = list(StreamReader(fh, emit_chunks=True).records)
    for i, r in enumerate(records):
        if not isinstance(r, Chunk):
            continue
        data = zstd.decompress(r.data)
        assert len(data) == r.uncompressed_size
        seen: dict[int, list[tuple[int, int]]] = {}
        pos = 0
        while pos < len(data):                  # opcode, length, then the record's content
            opcode, length = struct.unpack_from("<BQ", data, pos)
            if opcode == 0x05:                  # Message: channel id, sequence, log time
                cid, _, log_time = struct.unpack_from("<HIQ", data, pos + 9)
                seen.setdefault(cid, []).append((log_time, pos))
            pos += 9 + length
        indexes = []
        for r2 in records[i + 1:]:
            if not isinstance(r2, MessageIndex):
                break
            indexes.append(r2)
        assert [m.channel_id for m in indexes] == list(seen)
        for m in indexes:
            assert m.records == seen[m.channel_id]
        chunks += 1
    assert chunks > 5


def test_a_record_batch_refuses_what_it_cannot_write(tmp_path):
    msgs = RunMessages(JOINTS, THRUSTERS, COMPONENTS)
    topics = {T.CLOCK: T.TOPIC_TYPES[T.CLOCK]}
    with BagWriter(tmp_path / "bag", topics) as bag:
        with pytest.raises(BagError, match="not a registered topic"):
            RecordBatch(bag, [(T.JOINTS, msgs.templates[T.JOINTS])])
        with pytest.raises(BagError, match="each topic once"):
            RecordBatch(bag, [(T.CLOCK, msgs.templates[T.CLOCK])] * 2)
        other = RecordBatch(MemoryBag(topics), [(T.CLOCK, msgs.templates[T.CLOCK])])
        with pytest.raises(BagError, match="only to the bag it was made for"):
            bag.write_batch(other, 0)
    assert list(read_messages(tmp_path / "bag")) == []
