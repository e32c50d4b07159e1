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
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import yaml
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, ChunkIndex
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.rosbag2.metadata import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.typesys import Stores, get_typestore

from eely_msgs_py.errors import BagError
from eely_msgs_py.topics import TOPIC_QOS, TOPIC_TYPES, QosSpec

ROSBAG2_VERSION: Literal[9] = 9
RUN_INFO = "eely_run"
"""``custom_data`` key (and sidecar file stem) describing the run."""
RUN_INFO_FILE = "eely_run.json"
"""The run description beside the MCAP file, written when the bag opens."""
FLUSH_INTERVAL_NS = 500_000_000
"""A chunk is closed and written at least every 0.5 s of log time."""


@functools.lru_cache(maxsize=1)
def _typestore() -> Any:
    return get_typestore(Stores.ROS2_KILTED)


_MESSAGE_OPCODE = 0x05
_MESSAGE_HEAD = struct.Struct("<HIQQ")
"""A Message record's fixed part (MCAP spec): channel id, sequence, log time, publish time."""
_RECORD_HEAD = struct.Struct("<BQ")
"""Every record's opcode and content length."""
_MESSAGE_RECORD = struct.Struct("<BQHIQQ")
"""A Message record up to its data: opcode, length, then :data:`_MESSAGE_HEAD`."""
_ROSBAGS_CHUNK_BYTES = 2**20
"""rosbags closes a chunk beyond this many bytes."""


def _fast_path_fits(writer: Any) -> bool:
    """Whether rosbags' MCAP storage has the fields :meth:`BagWriter.write` fills itself.

    Checked once per bag (a rosbags release that changes them gets the public ``write``).
    """
    storage = getattr(writer, "storage", None)
    chunk = getattr(storage, "chunk", None)
    return (writer.compression_mode != CompressionMode.MESSAGE
            and all(hasattr(storage, a) for a in ("message_start_time", "message_end_time",
                                                  "channel_stats", "close_chunk"))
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


_INFINITE = QosTime(sec=2147483647, nsec=4294967295)


def rosbags_qos(spec: QosSpec) -> Qos:
    """The rosbags ``Qos`` of a :class:`QosSpec` (offered QoS in ``metadata.yaml``)."""
    return Qos(history=QosHistory.KEEP_LAST, depth=spec.depth,
               reliability=(QosReliability.RELIABLE if spec.reliability == "reliable"
                            else QosReliability.BEST_EFFORT),
               durability=(QosDurability.TRANSIENT_LOCAL
                           if spec.durability == "transient_local" else QosDurability.VOLATILE),
               deadline=_INFINITE, lifespan=_INFINITE, liveliness=QosLiveliness.AUTOMATIC,
               liveliness_lease_duration=_INFINITE, avoid_ros_namespace_conventions=False)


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
        self._writer = Writer(self.path, version=ROSBAG2_VERSION,
                              storage_plugin=StoragePlugin.MCAP)
        self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        try:
            self._writer.open()
        except WriterError as exc:
            raise BagError(f"{self.path}: {exc}") from exc
        self._connections: dict[str, Any] = {}
        self._storage: Any = self._writer.storage if _fast_path_fits(self._writer) else None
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
        storage = self._storage
        if storage is None:
            self._writer.write(conn, stamp_ns, data)
        else:                                   # rosbags' own write, without its per-call
            cid = conn.id                       # connection search and record buffers:
            storage.message_start_time = min(stamp_ns, storage.message_start_time)  # the
            storage.message_end_time = max(stamp_ns, storage.message_end_time)      # same
            storage.channel_stats[cid] += 1                                         # bytes
            chunk = storage.chunk
            chunk.message_start_time = min(stamp_ns, chunk.message_start_time)
            chunk.message_end_time = max(stamp_ns, chunk.message_end_time)
            bio = chunk.bio
            chunk.msgs[cid].append((stamp_ns, bio.tell()))
            bio.write(_MESSAGE_RECORD.pack(_MESSAGE_OPCODE, _MESSAGE_HEAD.size + len(data), cid,
                                           0, stamp_ns, stamp_ns))
            bio.write(data)
            writer = self._writer
            writer.counts[cid] += 1
            writer.min_timestamp = min(stamp_ns, writer.min_timestamp)
            writer.max_timestamp = max(stamp_ns, writer.max_timestamp)
            if bio.tell() > _ROSBAGS_CHUNK_BYTES:
                storage.close_chunk()
        if self._last_flush_ns is None:
            self._last_flush_ns = stamp_ns
        elif stamp_ns - self._last_flush_ns >= self.flush_interval_ns:
            self.flush()
            self._last_flush_ns = stamp_ns

    def flush(self) -> None:
        """Close the open chunk and push it to the file (what rosbags does only at 1 MiB)."""
        storage: Any = self._writer.storage
        if storage.chunk.bio.tell():
            storage.close_chunk()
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
        self._items: list[tuple[str, int, bytes]] = []

    def write(self, topic: str, stamp_ns: int, data: bytes | memoryview) -> None:
        """Keep one serialized message (a copy: encoders reuse their buffers)."""
        if topic not in self.topics:
            raise BagError(f"{topic}: not a registered topic of this bag")
        self._items.append((topic, stamp_ns, bytes(data)))

    def add_run_info(self, info: Mapping[str, object]) -> None:
        """Store (or extend) the run description."""
        self.info.update(info)

    def close(self) -> None:
        """Nothing to finish; the messages stay readable."""
        self.closed = True

    def messages(self, topics: set[str] | None = None) -> Iterator[tuple[str, int, bytes]]:
        """``(topic, log_time_ns, data)`` in log-time order (ties in write order, as MCAP)."""
        order = sorted(range(len(self._items)), key=lambda i: self._items[i][1])
        for i in order:
            item = self._items[i]
            if topics is None or item[0] in topics:
                yield item

    def __len__(self) -> int:
        return len(self._items)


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
    tuple keys (a tenth of its cost per message). A bag without a chunk index (an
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


def _chunk_messages(chunk: Any) -> Iterator[tuple[int, int, bytes]]:
    """``(channel id, log time, data)`` of a chunk's Message records, in file order."""
    if chunk.compression == "zstd":
        import zstandard

        raw = zstandard.decompress(chunk.data, chunk.uncompressed_size)
    elif chunk.compression == "":
        raw = chunk.data
    else:                                         # lz4, or what mcap supports next
        from mcap.stream_reader import get_chunk_data_stream

        stream, size = get_chunk_data_stream(chunk)
        raw = stream.read(size)
    pos, end = 0, len(raw)
    while pos < end:
        opcode, length = _RECORD_HEAD.unpack_from(raw, pos)
        start = pos + _RECORD_HEAD.size
        if opcode == _MESSAGE_OPCODE:
            cid, _, log_time, _ = _MESSAGE_HEAD.unpack_from(raw, start)
            yield cid, log_time, raw[start + _MESSAGE_HEAD.size:start + length]
        pos = start + length


def read_run_info(path: str | Path) -> dict[str, Any]:
    """The run description of a bag.

    ``custom_data`` of ``metadata.yaml``, then ``eely_run.json`` (the newest, with status and
    wall time once the run ended) laid over it; bags written before the redesign kept it in
    an MCAP metadata record, which is read first.
    """
    info: dict[str, Any] = {}
    try:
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
