"""rosbag2 bags with MCAP storage: rosbags' writer, a crash-safe flush, a reader, recovery.

:class:`BagWriter` writes serialized CDR messages with ``rosbags``' rosbag2 ``Writer`` and
its MCAP storage plugin (zstd chunks, the ``ros2msg`` schema and type hash of every type,
each topic's offered QoS, ``metadata.yaml`` with ``custom_data``, refusing to overwrite).
What that writer cannot do is kept here:

- a periodic flush: the open chunk is closed and written at least every
  ``flush_interval_ns`` of log time (rosbags closes a chunk only at 1 MiB), so that a killed
  writer loses at most that much (:func:`recover` rebuilds the bag from the complete
  chunks);
- the run description survives a kill: rosbag2's ``custom_data`` is written only on close,
  so it is also kept beside the MCAP file in ``eely_run.json`` from the start
  (:func:`read_run_info` merges both; :func:`update_run_info` adds to a finished bag
  without editing ``metadata.yaml``).

Only the chunk index stays in memory, so memory does not grow with the run. Every message's
log time is its stamp in simulated time. ``rosbags`` (``AnyReader``) and ``mcap`` +
``mcap-ros2-support`` read the result; tests check both.
"""

from __future__ import annotations

import functools
import heapq
import json
import struct
from array import array
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import yaml
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, ChunkIndex

from eely_model.jit import kernel
from eely_msgs_py.cdr import CdrTemplate, PlacedMessage, stamp_to_time
from eely_msgs_py.errors import BagError
from eely_msgs_py.topics import TOPIC_QOS, TOPIC_TYPES, QosSpec

if TYPE_CHECKING:                   # rosbags is imported where a bag is written or typed
    from rosbags.rosbag2.metadata import Qos

ROSBAG2_VERSION: Literal[9] = 9
RUN_INFO = "eely_run"
"""``custom_data`` key (and sidecar file stem) describing the run."""
RUN_INFO_FILE = "eely_run.json"
"""The run description beside the MCAP file, written when the bag opens."""
FLUSH_INTERVAL_NS = 500_000_000
"""A chunk is closed and written at least every 0.5 s of log time."""


@functools.lru_cache(maxsize=1)
def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_KILTED)


_MESSAGE_OPCODE = 0x05
_MESSAGE_HEAD = struct.Struct("<HIQQ")
"""A Message record's fixed part (MCAP spec): channel id, sequence, log time, publish time."""
_RECORD_HEAD = struct.Struct("<BQ")
"""Every record's opcode and content length."""
_MESSAGE_HEAD_SIZE = _MESSAGE_HEAD.size
_RECORD_HEAD_SIZE = _RECORD_HEAD.size
_MESSAGE_RECORD = struct.Struct("<BQHIQQ")
"""A Message record up to its data: opcode, length, then :data:`_MESSAGE_HEAD`."""
_ROSBAGS_CHUNK_BYTES = 2**20
"""rosbags closes a chunk beyond this many bytes."""
_CHUNK_OPCODE = 0x06
_MESSAGE_INDEX_OPCODE = 0x07
_CHUNK_HEAD = struct.Struct("<QQQII")
"""A Chunk record up to its compression's name: start and end time, uncompressed size and
CRC (0: none, as rosbags), then the name's length."""
_INDEX_HEAD = struct.Struct("<HI")
"""A MessageIndex record up to its entries: channel id, the entries' length in bytes."""
_INDEX_OFFSET = struct.Struct("<HQ")
"""A ChunkIndex's message index offset: channel id, the MessageIndex record's offset."""
_CHUNK_INDEX_HEAD = struct.Struct("<QQQQI")
"""A ChunkIndex up to its offsets: start and end time, the chunk's offset and length, the
offsets' length in bytes."""
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")


def _fast_path_fits(writer: Any) -> bool:
    """Whether rosbags' MCAP storage has the fields :meth:`BagWriter.write` fills itself.

    Checked once per bag (a rosbags release that changes them gets the public ``write``).
    """
    from rosbags.rosbag2.enums import CompressionMode

    storage = getattr(writer, "storage", None)
    chunk = getattr(storage, "chunk", None)
    return (writer.compression_mode != CompressionMode.MESSAGE
            and all(hasattr(storage, a) for a in ("message_start_time", "message_end_time",
                                                  "channel_stats", "close_chunk", "chunks",
                                                  "compressor", "compression", "bio"))
            and all(hasattr(chunk, a) for a in ("message_start_time", "message_end_time",
                                                "bio", "msgs"))
            and isinstance(getattr(writer, "counts", None), dict)
            and all(hasattr(writer, a) for a in ("min_timestamp", "max_timestamp")))


def message_definition(msgtype: str) -> str:
    """The ``ros2msg`` definition text (with dependencies) of a standard message type."""
    store = _typestore()
    if msgtype not in store.types:
        raise BagError(f"type {msgtype!r}: not a known ROS 2 message type")
    text, _ = store.generate_msgdef(msgtype, ros_version=2)
    return str(text)


def rosbags_qos(spec: QosSpec) -> Qos:
    """The rosbags ``Qos`` of a :class:`QosSpec` (offered QoS in ``metadata.yaml``)."""
    from rosbags.rosbag2.metadata import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    infinite = QosTime(sec=2147483647, nsec=4294967295)
    return Qos(history=QosHistory.KEEP_LAST, depth=spec.depth,
               reliability=(QosReliability.RELIABLE if spec.reliability == "reliable"
                            else QosReliability.BEST_EFFORT),
               durability=(QosDurability.TRANSIENT_LOCAL
                           if spec.durability == "transient_local" else QosDurability.VOLATILE),
               deadline=infinite, lifespan=infinite, liveliness=QosLiveliness.AUTOMATIC,
               liveliness_lease_duration=infinite, avoid_ros_namespace_conventions=False)


class BagWriter:
    """Streaming rosbag2/MCAP writer of serialized messages (rosbags); a context manager.

    Parameters
    ----------
    path : the bag directory; must not exist (a bag is never overwritten).
    topics : topic -> message type (default: every topic of SPEC 9 and this package).
    qos : topic -> offered QoS (default: :data:`~eely_msgs_py.topics.TOPIC_QOS`).
    flush_interval_ns : the open chunk is closed and the file flushed at least this often in
        log time [ns], so that a killed writer loses at most this much (see ``eely bag
        recover``).
    """

    def __init__(self, path: str | Path, topics: Mapping[str, str] | None = None,
                 qos: Mapping[str, QosSpec] | None = None,
                 flush_interval_ns: int = FLUSH_INTERVAL_NS) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path}: already exists (a bag is never overwritten)")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
        from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

        self._writer = Writer(self.path, version=ROSBAG2_VERSION,
                              storage_plugin=StoragePlugin.MCAP)
        self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        try:
            self._writer.open()
        except WriterError as exc:
            raise BagError(f"{self.path}: {exc}") from exc
        self._connections: dict[str, Any] = {}
        self._storage: Any = self._writer.storage if _fast_path_fits(self._writer) else None
        self._index: dict[int, array[int]] = {}
        """The open chunk's message index: channel id -> (log time, offset) pairs."""
        self._pending: RecordBatch | None = None
        self._pending_at: array[int] = array("Q")
        """(log time, offset) of each write of the pending batch not yet in the index."""
        self._pending_channels: frozenset[int] = frozenset()
        self.info: dict[str, Any] = {}
        self.closed = False
        self.flush_interval_ns = int(flush_interval_ns)
        self._last_flush_ns: int | None = None
        try:
            for topic, msgtype in (topics or TOPIC_TYPES).items():
                self.add_topic(topic, msgtype, (qos or TOPIC_QOS).get(topic, QosSpec()))
        except BaseException:
            self._writer.close()
            raise

    def add_topic(self, topic: str, msgtype: str, qos: QosSpec) -> None:
        """Register a topic (connection) with its type and offered QoS."""
        if topic in self._connections:
            raise BagError(f"{topic}: already registered")
        message_definition(msgtype)                          # a known type, or say so
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=_typestore(), offered_qos_profiles=[rosbags_qos(qos)])

    def write(self, topic: str, stamp_ns: int, data: bytes | memoryview) -> None:
        """Append one serialized message, logged at ``stamp_ns``."""
        conn = self._connections.get(topic)
        if conn is None:
            raise BagError(f"{topic}: not a registered topic of this bag")
        if self._storage is None:
            self._writer.write(conn, stamp_ns, data)
        else:
            if conn.id in self._pending_channels:    # its index entries stay in write order
                self._settle()
            self._append(stamp_ns, ((conn.id, 0),),
                         _MESSAGE_RECORD.pack(_MESSAGE_OPCODE, _MESSAGE_HEAD.size + len(data),
                                              conn.id, 0, stamp_ns, stamp_ns), data)
        self._flush_due(stamp_ns)

    def write_batch(self, batch: RecordBatch, stamp_ns: int) -> None:
        """Append every message of ``batch`` (made for this bag), logged at ``stamp_ns``.

        The same records as :meth:`write` of each message in the batch's order; the batch's
        buffer is appended to the open chunk at once. Call :meth:`RecordBatch.write`, which
        stamps the messages first.
        """
        if batch.bag is not self:
            raise BagError("a record batch is written only to the bag it was made for")
        if self._storage is None:
            for topic, m in batch.messages.items():
                self._writer.write(self._connections[topic], stamp_ns, m.tobytes())
        else:
            if batch is not self._pending:
                self._settle()
                self._pending = batch
                self._pending_channels = frozenset(cid for cid, _ in batch.records)
            at = self._pending_at
            if not at:                             # the chunk's index keeps channels in
                for cid, _ in batch.records:       # the order they first come
                    self._index.setdefault(cid, array("Q"))
            bio = self._storage.chunk.bio
            at.append(stamp_ns)
            at.append(bio.tell())
            bio.write(batch.buffer)
            if bio.tell() > _ROSBAGS_CHUNK_BYTES:
                self._close_chunk()
        self._flush_due(stamp_ns)

    def _settle(self) -> None:
        """Put the pending batch's writes into the counts, times and the chunk's index.

        What :meth:`_append` keeps of each record, for every write of the batch at once:
        the batch's records lie at fixed offsets from where each write began.
        """
        at = self._pending_at
        batch = self._pending
        if not at or batch is None:
            return
        pairs = np.frombuffer(at, dtype=np.uint64).reshape(-1, 2)
        stamps = pairs[:, 0]
        n = pairs.shape[0]
        self._span(int(stamps.min()), int(stamps.max()))
        stats, counts = self._storage.channel_stats, self._writer.counts
        entries = pairs.copy()
        for cid, offset in batch.records:
            stats[cid] += n
            counts[cid] += n
            entries[:, 1] = pairs[:, 1] + np.uint64(offset)
            self._index[cid].frombytes(entries.tobytes())      # native uint64, as "Q"
        self._pending_at = array("Q")

    def _span(self, lo: int, hi: int) -> None:
        """Widen the storage's, the open chunk's and the writer's log-time spans [ns]."""
        storage = self._storage
        storage.message_start_time = min(lo, storage.message_start_time)
        storage.message_end_time = max(hi, storage.message_end_time)
        chunk = storage.chunk
        chunk.message_start_time = min(lo, chunk.message_start_time)
        chunk.message_end_time = max(hi, chunk.message_end_time)
        writer = self._writer
        writer.min_timestamp = min(lo, writer.min_timestamp)
        writer.max_timestamp = max(hi, writer.max_timestamp)

    def _append(self, stamp_ns: int, records: Iterable[tuple[int, int]],
                *parts: bytes | bytearray | memoryview) -> None:
        """Append Message records as rosbags' write does, without its per-call overheads.

        ``records``: (channel id, offset in ``parts``) of each Message record; ``parts``:
        the records' bytes. The storage's and writer's counts and times, and the chunk's
        message index, are kept as rosbags keeps them: the same bytes.
        """
        self._span(stamp_ns, stamp_ns)
        storage = self._storage
        bio = storage.chunk.bio
        base = bio.tell()
        stats, counts, index = storage.channel_stats, self._writer.counts, self._index
        for cid, offset in records:
            stats[cid] += 1
            counts[cid] += 1
            entries = index.get(cid)
            if entries is None:
                entries = index[cid] = array("Q")
            entries.append(stamp_ns)
            entries.append(base + offset)
        for part in parts:
            bio.write(part)
        if bio.tell() > _ROSBAGS_CHUNK_BYTES:
            self._close_chunk()

    def _close_chunk(self) -> None:
        """Write the open chunk, its message indexes, and keep its chunk index (MCAP spec).

        The records rosbags' ``close_chunk`` writes, byte for byte (a test compares), from
        this writer's own message index: (log time, offset) pairs kept as they come and
        packed by one call, where rosbags writes each number by a Python call.
        """
        self._settle()
        storage = self._storage
        chunk = storage.chunk
        data = chunk.bio.getvalue()
        compressed = storage.compressor(data)
        compression = storage.compression.encode()
        out = storage.bio
        chunk_start = out.tell()
        head = _CHUNK_HEAD.pack(chunk.message_start_time, chunk.message_end_time, len(data), 0,
                                len(compression))
        tail = _U64.pack(len(compressed))
        out.write(_RECORD_HEAD.pack(_CHUNK_OPCODE, len(head) + len(compression) + len(tail)
                                    + len(compressed)))
        for part in (head, compression, tail, compressed):
            out.write(part)
        chunk_end = out.tell()
        offsets = []
        for cid, entries in self._index.items():
            offsets.append(_INDEX_OFFSET.pack(cid, out.tell()))
            pairs = struct.pack(f"<{len(entries)}Q", *entries)     # little endian
            out.write(_RECORD_HEAD.pack(_MESSAGE_INDEX_OPCODE, _INDEX_HEAD.size + len(pairs)))
            out.write(_INDEX_HEAD.pack(cid, len(pairs)))
            out.write(pairs)
        index = BytesIO()
        index.write(_CHUNK_INDEX_HEAD.pack(chunk.message_start_time, chunk.message_end_time,
                                           chunk_start, chunk_end - chunk_start,
                                           _INDEX_OFFSET.size * len(offsets)))
        for entry in offsets:
            index.write(entry)
        index.write(_U64.pack(out.tell() - chunk_end))
        index.write(_U32.pack(len(compression)))
        index.write(compression)
        index.write(_U64.pack(len(compressed)))
        index.write(_U64.pack(len(data)))
        storage.chunks.append(index)
        self._index = {}
        chunk.message_start_time = 2**63 - 1          # an empty chunk, as rosbags starts one
        chunk.message_end_time = 0
        chunk.bio = BytesIO()
        chunk.msgs.clear()

    def _flush_due(self, stamp_ns: int) -> None:
        if self._last_flush_ns is None:
            self._last_flush_ns = stamp_ns
        elif stamp_ns - self._last_flush_ns >= self.flush_interval_ns:
            self.flush()
            self._last_flush_ns = stamp_ns

    def channel_id(self, topic: str) -> int:
        """The MCAP channel id of a registered topic."""
        conn = self._connections.get(topic)
        if conn is None:
            raise BagError(f"{topic}: not a registered topic of this bag")
        return int(conn.id)

    def flush(self) -> None:
        """Close the open chunk and push it to the file (what rosbags does only at 1 MiB)."""
        storage: Any = self._writer.storage
        if storage.chunk.bio.tell():
            if self._storage is None:
                storage.close_chunk()
            else:
                self._close_chunk()
        storage.bio.flush()

    def add_run_info(self, info: Mapping[str, object]) -> None:
        """Store (or extend) the run description.

        ``eely_run.json`` at once, ``custom_data`` of ``metadata.yaml`` on close.
        """
        self.info.update(info)
        _write_run_info(self.path, self.info)

    def close(self) -> None:
        """Finish the MCAP file (summary, index) and ``metadata.yaml`` (rosbags)."""
        if self.closed:
            return
        self.closed = True
        if self.info:
            self._writer.set_custom_data(RUN_INFO, json.dumps(self.info))
        if self._storage is not None and self._storage.chunk.bio.tell():
            self._close_chunk()      # settles the pending batch; rosbags finds no open chunk
        self._writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class MemoryBag:
    """What :class:`BagWriter` would write, kept in memory (runs that keep only metrics).

    The analysis reads it as it reads a bag (:meth:`messages`: the same bytes, in the same
    log-time order), so the metrics are those of the bag, bit for bit, without writing,
    compressing and reading back an MCAP file.
    """

    def __init__(self, topics: Mapping[str, str] | None = None) -> None:
        self.topics = frozenset(topics or TOPIC_TYPES)
        self.info: dict[str, Any] = {}
        self.closed = False
        self._items: list[tuple[int, int, Any]] = []
        """(log time, layout, what) in write order: layout -1 and (topic, bytes) for a
        message written alone, else the index in :attr:`_layouts` and the batch's bytes."""
        self._layouts: list[tuple[tuple[str, int, int], ...]] = []
        """Per batch: (topic, start, size) of each message in its buffer, in write order."""
        self._layout_of: dict[RecordBatch, int] = {}     # held: a batch keeps its place
        self._count = 0

    def write(self, topic: str, stamp_ns: int, data: bytes | memoryview) -> None:
        """Keep one serialized message (a copy: encoders reuse their buffers)."""
        if topic not in self.topics:
            raise BagError(f"{topic}: not a registered topic of this bag")
        self._items.append((stamp_ns, -1, (topic, bytes(data))))
        self._count += 1

    def write_batch(self, batch: RecordBatch, stamp_ns: int) -> None:
        """Keep every message of ``batch`` (made for this bag), logged at ``stamp_ns``.

        One copy of the batch's buffer; :meth:`messages` cuts the messages out of it.
        """
        if batch.bag is not self:
            raise BagError("a record batch is written only to the bag it was made for")
        layout = self._layout_of.get(batch)
        if layout is None:
            layout = self._layout_of[batch] = len(self._layouts)
            self._layouts.append(tuple((topic, m.start, m.template.size)
                                       for topic, m in batch.messages.items()))
        self._items.append((stamp_ns, layout, bytes(batch.buffer)))
        self._count += len(self._layouts[layout])

    def channel_id(self, topic: str) -> int:
        """A registered topic's place in the bag's topics (what a channel id is to MCAP)."""
        if topic not in self.topics:
            raise BagError(f"{topic}: not a registered topic of this bag")
        return sorted(self.topics).index(topic)

    def add_run_info(self, info: Mapping[str, object]) -> None:
        """Store (or extend) the run description."""
        self.info.update(info)

    def close(self) -> None:
        """Nothing to finish; the messages stay readable."""
        self.closed = True

    def messages(self, topics: set[str] | None = None) -> Iterator[tuple[str, int, bytes]]:
        """``(topic, log_time_ns, data)`` in log-time order (ties in write order, as MCAP)."""
        items = self._items
        order = sorted(range(len(items)), key=lambda i: items[i][0])
        layouts = self._layouts
        for i in order:
            stamp, layout, what = items[i]
            if layout < 0:
                if topics is None or what[0] in topics:
                    yield what[0], stamp, what[1]
                continue
            for topic, start, size in layouts[layout]:
                if topics is None or topic in topics:
                    yield topic, stamp, what[start:start + size]

    def __len__(self) -> int:
        return self._count


_RECORD_TIMES = struct.Struct("<QQ")
"""A Message record's log and publish times [ns]."""
_RECORD_TIMES_AT = _MESSAGE_RECORD.size - _RECORD_TIMES.size
"""Where they lie in the record (after opcode, length, channel id, sequence)."""


class RecordBatch:
    """The messages a run records together at a stamp, laid out once as MCAP Message records.

    Each message lies in one buffer behind its record's header
    (:class:`~eely_msgs_py.cdr.PlacedMessage`): the caller writes its values in place
    (``batch[topic]``, e.g. through :class:`~eely_msgs_py.messages.RunMessages`'
    ``put_*``), and :meth:`write` stamps every message and record and hands the buffer to
    the bag at once: the records :meth:`BagWriter.write` would append for the same
    messages one by one, without building each message's bytes and record again.

    Parameters
    ----------
    bag : where the batch is written (:class:`BagWriter` or :class:`MemoryBag`).
    templates : ``(topic, layout)`` of each message, in write order; each topic once, and
        registered in ``bag``.
    """

    def __init__(self, bag: BagWriter | MemoryBag,
                 templates: Sequence[tuple[str, CdrTemplate]]) -> None:
        topics = [topic for topic, _ in templates]
        if len(set(topics)) != len(topics):
            raise BagError(f"a record batch has each topic once, got {topics}")
        self.bag = bag
        self.buffer = bytearray(sum(_MESSAGE_RECORD.size + t.size for _, t in templates))
        self.messages: dict[str, PlacedMessage] = {}
        records: list[tuple[int, int]] = []
        pos = 0
        for topic, template in templates:
            cid = bag.channel_id(topic)
            _MESSAGE_RECORD.pack_into(self.buffer, pos, _MESSAGE_OPCODE,
                                      _MESSAGE_HEAD.size + template.size, cid, 0, 0, 0)
            self.messages[topic] = template.place(self.buffer, pos + _MESSAGE_RECORD.size)
            records.append((cid, pos))
            pos += _MESSAGE_RECORD.size + template.size
        self.records = tuple(records)
        """(channel id, offset in :attr:`buffer`) of each record."""
        self._bytes = np.frombuffer(self.buffer, dtype=np.uint8)     # the buffer, writable
        self._stamps = np.array([offset for m in self.messages.values() for offset in m.times],
                                dtype=np.int64)
        self._record_times = np.array([offset + _RECORD_TIMES_AT for _, offset in records],
                                      dtype=np.int64)

    def __getitem__(self, topic: str) -> PlacedMessage:
        return self.messages[topic]

    def write(self, stamp_ns: int) -> None:
        """Stamp every message (header and record times) and write the batch to its bag."""
        if not 0 <= stamp_ns < 2**63:
            raise BagError(f"stamp_ns: must be in [0, 2^63) ns, got {stamp_ns}")
        sec, nsec = stamp_to_time(stamp_ns)
        stamp_batch(self._bytes, self._stamps, self._record_times, sec, nsec, stamp_ns)
        self.bag.write_batch(self, stamp_ns)


@kernel
def stamp_batch(buffer: np.ndarray, stamps: np.ndarray, record_times: np.ndarray, sec: int,
                nsec: int, stamp_ns: int) -> None:
    """Write a time into a batch's bytes ``buffer`` (uint8) at every offset, in one call.

    At ``stamps``: a ``builtin_interfaces/Time`` (int32 ``sec``, uint32 ``nsec``, little
    endian: :data:`~eely_msgs_py.cdr.TIME`); at ``record_times``: a Message record's log
    and publish time, ``stamp_ns`` twice as uint64 (:data:`_RECORD_TIMES`).
    """
    for o in stamps:
        for i in range(4):
            buffer[o + i] = (sec >> (8 * i)) & 0xFF
            buffer[o + 4 + i] = (nsec >> (8 * i)) & 0xFF
    for o in record_times:
        for i in range(8):
            b = (stamp_ns >> (8 * i)) & 0xFF
            buffer[o + i] = b
            buffer[o + 8 + i] = b


def _write_run_info(bag: Path, info: Mapping[str, object]) -> None:
    tmp = bag / f".{RUN_INFO_FILE}.tmp"
    tmp.write_text(json.dumps(dict(info), indent=1) + "\n")
    tmp.replace(bag / RUN_INFO_FILE)                  # never a half-written description


def update_run_info(path: str | Path, more: Mapping[str, object]) -> None:
    """Add entries to the run description of a bag (finished or not): ``eely_run.json``."""
    bag = Path(path)
    _write_run_info(bag, {**read_run_info(bag), **more})


def mcap_file(path: str | Path) -> Path:
    """The MCAP file of a bag directory (or the file itself)."""
    p = Path(path)
    if p.is_file():
        return p
    files = sorted(p.glob("*.mcap"))
    if not files:
        raise BagError(f"{p}: no .mcap file in this bag directory")
    return files[0]


def read_messages(path: str | Path, topics: set[str] | None = None
                  ) -> Iterator[tuple[str, int, bytes]]:
    """``(topic, log_time_ns, data)`` of every message of a bag, in log-time order.

    Ties in log time come in file order: the order of ``mcap``'s
    ``iter_messages(log_time_order=True)``, merged here over the chunk index with plain
    tuple keys (cheaper per message). A bag without a chunk index (an
    unfinished file) is read by ``mcap`` itself.
    """
    try:
        with mcap_file(path).open("rb") as fh:
            reader = make_reader(fh)
            summary = reader.get_summary()
            if summary is None or not summary.chunk_indexes:
                for _, channel, message in reader.iter_messages(
                        topics=list(topics) if topics else None, log_time_order=True):
                    yield channel.topic, message.log_time, message.data
                return
            yield from _merge_chunks(fh, summary, topics)
    except BagError:
        raise
    except Exception as exc:  # mcap raises plain exceptions on truncated files
        raise BagError(f"{path}: cannot read the bag ({exc}); try `eely bag recover`") from exc




def _merge_chunks(fh: Any, summary: Any, topics: set[str] | None
                  ) -> Iterator[tuple[str, int, bytes]]:
    """Messages of the wanted channels in (log time, chunk offset, position) order.

    A chunk enters the heap at its first message's log time and is opened when it comes
    to the top, so only chunks that overlap in time are held at once.
    """
    names = {cid: ch.topic for cid, ch in summary.channels.items()
             if topics is None or ch.topic in topics}
    heap: list[tuple[int, int, int, Any]] = [
        (ci.message_start_time, ci.chunk_start_offset, -1, ci)
        for ci in summary.chunk_indexes
        if not ci.message_index_offsets or names.keys() & ci.message_index_offsets.keys()]
    heapq.heapify(heap)
    while heap:
        log_time, offset, index, item = heapq.heappop(heap)
        if index >= 0:
            yield item[0], log_time, item[1]
            continue
        assert isinstance(item, ChunkIndex)
        fh.seek(item.chunk_start_offset + 1 + 8)
        chunk = Chunk.read(ReadDataStream(fh))
        got = [(t, offset, i, (names[cid], data))
               for i, (cid, t, data) in enumerate(_chunk_messages(chunk)) if cid in names]
        if not got:
            continue
        if (not heap or got[-1] < heap[0][:3]) and all(
                a[0] <= b[0] for a, b in zip(got, got[1:], strict=False)):  # in order, first:
            for t, _, _, (topic, data) in got:                # no need of the heap
                yield topic, t, data
            continue
        for entry in got:
            heapq.heappush(heap, entry)


@dataclass(frozen=True)
class ChunkMessages:
    """The wanted Message records of one chunk as arrays, in log-time order.

    Ties in log time in file order.

    Attributes
    ----------
    topic : channel id -> topic of the wanted channels.
    raw : the chunk's records (uint8).
    channel, log_time, start, size : (n,) int64 each message's channel id, log time [ns],
        and where its data lies in ``raw``.
    """

    topic: Mapping[int, str]
    raw: np.ndarray
    channel: np.ndarray
    log_time: np.ndarray
    start: np.ndarray
    size: np.ndarray


def bag_summary(path: str | Path) -> Any:
    """The MCAP summary of a bag (``mcap``'s), None for a file without one.

    Read once per file content (kept for the bag file's path, size and modification time).
    """
    file = mcap_file(path)
    st = file.stat()
    return _summary(str(file), st.st_size, st.st_mtime_ns)


@functools.lru_cache(maxsize=4)
def _summary(file: str, size: int, mtime_ns: int) -> Any:
    with open(file, "rb") as fh:
        try:
            return make_reader(fh).get_summary()
        except Exception:  # noqa: BLE001 - an unfinished file: read_messages says why
            return None


def read_message_chunks(path: str | Path, topics: set[str] | None = None
                        ) -> Iterator[ChunkMessages] | None:
    """The wanted messages of a bag chunk by chunk, as arrays (:class:`ChunkMessages`).

    Concatenated, the chunks' messages are :func:`read_messages`' in its order. None when
    that order is not the chunks' own: a bag without a chunk index, or whose chunks overlap
    in log time (:func:`read_messages` merges those).
    """
    summary = bag_summary(path)
    if summary is None or not summary.chunk_indexes:
        return None
    index = sorted(summary.chunk_indexes,
                   key=lambda ci: (ci.message_start_time, ci.chunk_start_offset))
    for a, b in zip(index, index[1:], strict=False):
        if a.message_end_time > b.message_start_time or (
                a.message_end_time == b.message_start_time
                and a.chunk_start_offset > b.chunk_start_offset):
            return None
    names = {cid: ch.topic for cid, ch in summary.channels.items()
             if topics is None or ch.topic in topics}
    return _chunks(mcap_file(path), index, names)


CHUNKS_BYTES = 1 << 22
"""Bytes of records :func:`read_message_chunks` gathers from consecutive chunks at once."""
_CHUNK_HEAD = struct.Struct("<QQQII")
"""A Chunk record up to its compression name: start and end time, uncompressed size and
CRC, the name's length."""


def _chunks(file: Path, index: Sequence[ChunkIndex], names: Mapping[int, str]
            ) -> Iterator[ChunkMessages]:
    wanted = np.array(sorted(names), dtype=np.int64)
    held: list[tuple[np.ndarray, tuple[np.ndarray, ...]]] = []
    size = 0
    with file.open("rb") as fh:
        for ci in index:
            if ci.message_index_offsets and not names.keys() & ci.message_index_offsets.keys():
                continue
            fh.seek(ci.chunk_start_offset + _RECORD_HEAD_SIZE)
            raw = np.frombuffer(_chunk_bytes(_read_chunk(fh.read(ci.chunk_length
                                                                 - _RECORD_HEAD_SIZE))),
                                dtype=np.uint8)
            cid, log_time, start, length, whole = message_records(raw)
            if not whole:
                raise BagError(f"{file}: a chunk at byte {ci.chunk_start_offset} ends inside "
                               f"a record; try `eely bag recover`")
            keep = np.isin(cid, wanted)
            if not keep.any():
                continue
            got: tuple[np.ndarray, ...] = (cid[keep], log_time[keep], start[keep], length[keep])
            if (np.diff(got[1]) < 0).any():                   # in log-time order, stably
                order = np.argsort(got[1], kind="stable")
                got = tuple(a[order] for a in got)
            held.append((raw, got))
            size += raw.size
            if size >= CHUNKS_BYTES:
                yield _joined_chunks(names, held)
                held, size = [], 0
    if held:
        yield _joined_chunks(names, held)


def _joined_chunks(names: Mapping[int, str],
                   held: Sequence[tuple[np.ndarray, tuple[np.ndarray, ...]]]) -> ChunkMessages:
    """Consecutive chunks' messages as one :class:`ChunkMessages` (their records joined)."""
    if len(held) == 1:
        raw, (cid, log_time, start, size) = held[0]
        return ChunkMessages(names, raw, cid, log_time, start, size)
    offsets = np.cumsum([0] + [raw.size for raw, _ in held[:-1]])
    return ChunkMessages(names, np.concatenate([raw for raw, _ in held]),
                         np.concatenate([g[0] for _, g in held]),
                         np.concatenate([g[1] for _, g in held]),
                         np.concatenate([g[2] + o for (_, g), o in zip(held, offsets,
                                                                      strict=True)]),
                         np.concatenate([g[3] for _, g in held]))


def _read_chunk(body: bytes) -> Any:
    """A Chunk record's content as :class:`mcap.records.Chunk`."""
    start, end, size, crc, name_length = _CHUNK_HEAD.unpack_from(body, 0)
    at = _CHUNK_HEAD.size
    compression = body[at:at + name_length].decode()
    at += name_length
    (data_length,) = struct.unpack_from("<Q", body, at)
    at += 8
    if at + data_length > len(body):
        raise BagError("a chunk's records run past its end; try `eely bag recover`")
    return Chunk(compression=compression, data=body[at:at + data_length],
                 message_start_time=start, message_end_time=end, uncompressed_crc=crc,
                 uncompressed_size=size)


@kernel
def message_records(raw: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """Each Message record of a chunk's records ``raw`` (uint8), in file order.

    Channel id, log time, data start and data size (int64 arrays), and whether every record
    head lay inside ``raw``. A record running past the end is cut there.
    """
    capacity = raw.shape[0] // _RECORD_HEAD_SIZE + 1
    cid = np.empty(capacity, np.int64)
    log_time = np.empty(capacity, np.int64)
    start = np.empty(capacity, np.int64)
    size = np.empty(capacity, np.int64)
    n, pos, end = 0, 0, raw.shape[0]
    while pos < end:
        if pos + _RECORD_HEAD_SIZE > end:
            return cid[:n], log_time[:n], start[:n], size[:n], False
        length = np.int64(0)
        for i in range(8):
            length |= np.int64(raw[pos + 1 + i]) << (8 * i)
        at = pos + _RECORD_HEAD_SIZE
        if raw[pos] == _MESSAGE_OPCODE:
            if at + _MESSAGE_HEAD_SIZE > end:
                return cid[:n], log_time[:n], start[:n], size[:n], False
            cid[n] = np.int64(raw[at]) | (np.int64(raw[at + 1]) << 8)
            t = np.int64(0)
            for i in range(8):
                t |= np.int64(raw[at + 6 + i]) << (8 * i)
            log_time[n] = t
            start[n] = at + _MESSAGE_HEAD_SIZE
            stop = end if length < 0 or length > end - at else at + length
            size[n] = max(0, stop - start[n])
            n += 1
        if length < 0 or length > end - at:
            break
        pos = at + int(length)
    return cid[:n], log_time[:n], start[:n], size[:n], True


@kernel
def message_rows(raw: np.ndarray, start: np.ndarray, length: int) -> np.ndarray:
    """The ``length`` bytes from each of ``start`` (n,) in ``raw`` (uint8): (n, length)."""
    out = np.empty((start.shape[0], length), np.uint8)
    for i in range(start.shape[0]):
        out[i, :] = raw[start[i]:start[i] + length]
    return out


def _chunk_bytes(chunk: Any) -> bytes:
    """A chunk's records, decompressed."""
    if chunk.compression == "zstd":
        import zstandard

        return bytes(zstandard.decompress(chunk.data, chunk.uncompressed_size))
    if chunk.compression == "":
        return bytes(chunk.data)
    from mcap.stream_reader import get_chunk_data_stream  # lz4, or what mcap supports next

    stream, size = get_chunk_data_stream(chunk)
    return bytes(stream.read(size))


def _chunk_messages(chunk: Any) -> Iterator[tuple[int, int, bytes]]:
    """``(channel id, log time, data)`` of a chunk's Message records, in file order."""
    raw = _chunk_bytes(chunk)
    cid, log_time, start, size, whole = message_records(np.frombuffer(raw, dtype=np.uint8))
    if not whole:
        raise BagError("a chunk ends inside a record; try `eely bag recover`")
    for c, t, a, n in zip(cid.tolist(), log_time.tolist(), start.tolist(), size.tolist(),
                          strict=True):
        yield c, t, raw[a:a + n]


def read_run_info(path: str | Path) -> dict[str, Any]:
    """The run description of a bag.

    ``custom_data`` of ``metadata.yaml``, then ``eely_run.json`` (the newest, with status and
    wall time once the run ended) laid over it; bags of the oldest layout keep it in
    an MCAP metadata record, which is read first.
    """
    info: dict[str, Any] = {}
    try:
        summary = bag_summary(path)
        if summary is not None and any(m.name == RUN_INFO for m in summary.metadata_indexes):
            with mcap_file(path).open("rb") as fh:
                for record in make_reader(fh).iter_metadata():
                    if record.name == RUN_INFO:
                        info.update(json.loads(record.metadata["json"]))
    except BagError:
        raise
    except Exception:  # noqa: BLE001 - an unfinished file has no metadata index
        pass
    meta = Path(path) / "metadata.yaml"
    if meta.exists():
        with meta.open() as fh:
            doc = yaml.safe_load(fh) or {}
        custom = doc.get("rosbag2_bagfile_information", {}).get("custom_data") or {}
        if RUN_INFO in custom:
            info.update(json.loads(custom[RUN_INFO]))
    side = Path(path) / RUN_INFO_FILE
    if side.exists():
        info.update(json.loads(side.read_text()))
    return info


@dataclass(frozen=True)
class Recovery:
    """What :func:`recover` salvaged: messages per topic and the last log time [ns]."""

    counts: dict[str, int]
    last_ns: int
    broken: Path


def recover(path: str | Path) -> Recovery:
    """Rebuild a readable bag from an MCAP file whose writer was killed.

    Reads the file front to back, keeps every complete chunk (schemas, channels with their
    offered QoS, messages, the run description) and stops at the first truncated record.
    The broken file is kept as ``<bag>.broken/``; the rebuilt bag takes its place.
    """
    import shutil

    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    bag = Path(path) / "bag" if (Path(path) / "bag").is_dir() else Path(path)
    source = mcap_file(bag)
    broken = bag.with_name(bag.name + ".broken")
    if broken.exists():
        raise BagError(f"{broken}: already exists; move it away first")
    work = bag.with_name(bag.name + ".recovering")
    if work.exists():
        shutil.rmtree(work)
    tmp = work / bag.name                 # the same name, so rosbags names the file the same
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str, QosSpec]] = {}
    info: dict[str, Any] = read_run_info(bag)
    counts: dict[str, int] = {}
    last_ns = 0
    out: BagWriter | None = None
    with source.open("rb") as fh:
        try:                                  # streamed: memory stays flat for any size
            for record in StreamReader(fh, skip_magic=False, emit_chunks=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    qos = _qos_spec(record.metadata.get("offered_qos_profiles", ""))
                    channels[record.id] = (record.topic, schemas.get(record.schema_id, ""), qos)
                    counts.setdefault(record.topic, 0)
                    if out is not None:
                        out.add_topic(record.topic, channels[record.id][1], qos)
                elif isinstance(record, Metadata) and record.name == RUN_INFO:
                    info = {**json.loads(record.metadata.get("json", "{}")), **info}
                elif isinstance(record, Message) and record.channel_id in channels:
                    if out is None:
                        out = BagWriter(tmp, {t: ty for t, ty, _ in channels.values()},
                                        {t: q for t, _, q in channels.values()})
                    topic = channels[record.channel_id][0]
                    out.write(topic, record.log_time, record.data)
                    counts[topic] += 1
                    last_ns = max(last_ns, record.log_time)
        except Exception:  # noqa: BLE001, S110 - the truncated tail ends the salvage
            pass
    if out is None:
        shutil.rmtree(work, ignore_errors=True)
        raise BagError(f"{source}: nothing recoverable (no complete message)")
    out.add_run_info({**info, "status": "recovered"})
    out.close()
    bag.rename(broken)
    tmp.rename(bag)
    work.rmdir()
    return Recovery(counts, last_ns, broken)


def _qos_spec(offered: str) -> QosSpec:
    """The :class:`QosSpec` of an ``offered_qos_profiles`` YAML text (first profile).

    rosbag2 writes the policies as names (``reliable``) since format 9 and as numbers
    (1 = reliable / transient local, 2 = best effort / volatile) before; both are read.
    """
    try:
        first = (yaml.safe_load(offered) or [])[0]
        rel = str(first.get("reliability", "reliable"))
        dur = str(first.get("durability", "volatile"))
        return QosSpec("best_effort" if rel in ("best_effort", "2") else "reliable",
                       "transient_local" if dur in ("transient_local", "1") else "volatile",
                       int(first.get("depth", 10)) or 10)
    except (yaml.YAMLError, IndexError, KeyError, TypeError, ValueError, AttributeError):
        return QosSpec()
