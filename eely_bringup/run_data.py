"""A run's messages as aligned time series, read from its bag (SPEC 8, 10).

Two readers give the same rows:

* :func:`load_run` reads the bag once and holds the whole run (:class:`RunData`): what a
  run of up to :data:`SINGLE_PASS_STEPS` recorded steps is analysed from, and what tests
  and figures use.
* :func:`iter_windows` reads it twice and yields the run as consecutive windows of at most
  ``window`` steps, each a :class:`RunData` of its own: the first pass finds which messages
  belong to the run (every check of the first reader) and the steps every topic recorded,
  the second decodes only those into the window they fall in. Memory is bounded by a
  window, whatever the run's length.

Both keep one value per topic and step: the first message of the run at that stamp (the
run's layout, finite values, a stamp on the step grid; anything else is counted as foreign).
A step belongs to the run when every per-step topic recorded it (:data:`GAPPED_TOPICS`
may miss a step: NaN there).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from eely_bringup.errors import RunError
from eely_msgs_py import RunMessages
from eely_msgs_py import topics as T
from eely_msgs_py.bag import (
    MemoryBag,
    bag_summary,
    message_rows,
    read_message_chunks,
    read_messages,
    read_run_info,
)
from eely_msgs_py.cdr import header_stamp_ns, header_stamps
from eely_msgs_py.codec import (
    DECODED,
    command_rows,
    decode_command,
    decode_joints,
    decode_odometry,
    decode_reference,
    decode_supervisor,
    joints_rows,
    odometry_rows,
    reference_rows,
    supervisor_rows,
)
from eely_msgs_py.errors import MessageError
from eely_msgs_py.validation import InputLimits

EVENT_TOPICS = {T.SIM_STATUS, T.SIM_TIMING}
"""Topics kept whole in their own stamp order, not aligned with t: published when their
content changes (the simulator's status), or a record of every step that counts the steps
the other topics miss (the real-time driver's timing)."""
GAPPED_TOPICS = frozenset({T.ACTUATORS, T.APPLIED_ACTUATORS})
"""Per-step topics that may miss a step without taking it out of the run's time line: a
command the simulator rejected (beyond its limits, counted in ``rejected_commands``) is
not the run's, and the step it answered stays; its row is NaN."""
SKIPPED_TOPICS = frozenset({T.CLOCK, T.ODOMETRY, T.GROUND_TRUTH_ODOMETRY})
"""Checked and counted, not kept: no metric or figure reads them (but see
:func:`skipped_topics`)."""


def skipped_topics(info: Mapping[str, Any]) -> frozenset[str]:
    """:data:`SKIPPED_TOPICS` of a run: with a state estimate the true base odometry is kept.

    The estimate's error against it is a metric (SPEC 15).
    """
    if info.get("estimation"):
        return SKIPPED_TOPICS - {T.GROUND_TRUTH_ODOMETRY}
    return SKIPPED_TOPICS
SINGLE_PASS_STEPS = 1 << 17
"""Runs of at most this many recorded steps (262 s at 2 ms) are read whole, in one pass."""
WINDOW_STEPS = 1 << 15
"""Steps per window of a longer run (:func:`iter_windows`): about 32 MiB of decoded rows."""


@dataclass(frozen=True)
class Window:
    """Where a window lies in its run: its first row, the run's rows, the run's last time."""

    offset: int
    total: int
    last_t: float | None
    """Time of the run's last recorded step [s] (None: the run recorded no step)."""


@dataclass
class RunData:
    """Decoded time series of a run, or of a window of it (one row per recorded step).

    Attributes
    ----------
    info : the run description stored in the bag.
    t : (N,) time [s].
    series : topic -> slot -> (N, n) arrays, aligned with ``t``.
    events : topics sent on change (``EVENT_TOPICS``) -> slot -> (M, n) arrays, in stamp
        order, with their own stamps [ns] under ``"stamp"`` (the whole run's, in every
        window).
    """

    info: dict[str, Any]
    t: np.ndarray
    series: dict[str, dict[str, np.ndarray]]
    events: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    foreign: dict[str, int] = field(default_factory=dict)
    """Per topic, messages in the bag that do not belong to the run (skipped)."""
    window: Window | None = None
    """Set on a window of a run (:func:`iter_windows`); None: the whole run."""

    @property
    def last_t(self) -> float | None:
        """Time of the run's last recorded step [s] (None: no step), window or not."""
        if self.window is not None:
            return self.window.last_t
        return float(self.t[-1]) if self.t.size else None

    def has(self, topic: str) -> bool:
        """Whether the run recorded ``topic``."""
        return topic in self.series or topic in self.events

    @property
    def true_joints(self) -> str:
        """The topic of the true joint state: the ground truth in a world, else the state."""
        return T.GROUND_TRUTH_JOINTS if self.has(T.GROUND_TRUTH_JOINTS) else T.JOINTS

    def rows(self, index: np.ndarray | slice) -> RunData:
        """The same run at the rows ``index`` of ``t`` and of every series.

        Copies: a window's arrays are not kept alive by the rows taken from it.
        """
        return RunData(self.info, np.array(self.t[index]),
                       {topic: {k: np.array(v[index]) for k, v in slots.items()}
                        for topic, slots in self.series.items()},
                       self.events, self.foreign, self.window)


class StepSet:
    """A set of stamps [ns] on a step grid of ``h_ns``: a bitmap of step indices.

    One byte per step up to the largest step seen (the bitmap doubles as the run goes on);
    a stamp more than 2^20 steps beyond it, or before 0 (a foreign publisher's), is kept in
    a plain set instead, so that no stamp makes the bitmap huge. Every stamp added must be
    a multiple of ``h_ns``.
    """

    def __init__(self, h_ns: int, capacity: int = 4096) -> None:
        self.h_ns = h_ns
        self._bits = np.zeros(capacity, dtype=bool)
        self._far: set[int] = set()

    def __contains__(self, stamp: int) -> bool:
        k = stamp // self.h_ns
        if 0 <= k < self._bits.size:
            return bool(self._bits[k])
        return stamp in self._far

    def add(self, stamp: int) -> None:
        """Add a stamp on the grid."""
        k = stamp // self.h_ns
        size = self._bits.size
        if 0 <= k < size + (1 << 20):             # at most 1 MiB more for any stamp
            if k >= size:
                self._grow(k)
            self._bits[k] = True
        else:
            self._far.add(stamp)

    def add_many(self, stamps: np.ndarray) -> None:
        """Add stamps on the grid (int64 [ns]): the set :meth:`add` of each would give."""
        if stamps.size == 0:
            return
        k = stamps // self.h_ns
        top = int(k.max())
        if int(k.min()) >= 0 and top < self._bits.size + (1 << 20):
            if top >= self._bits.size:
                self._grow(top)
            self._bits[k] = True
            return
        for stamp in sorted(stamps.tolist()):     # far stamps among them: one by one
            self.add(int(stamp))

    def _grow(self, k: int) -> None:
        """Extend the bitmap past step ``k`` (at least doubling it)."""
        size = self._bits.size
        grow = max(size, k + 1 - size)
        self._bits = np.concatenate([self._bits, np.zeros(grow, dtype=bool)])
        for far in [f for f in self._far if 0 <= f // self.h_ns < self._bits.size]:
            self._far.discard(far)                # now within the bitmap: kept there
            self._bits[far // self.h_ns] = True

    def __and__(self, other: StepSet) -> StepSet:
        """The stamps in both sets (bitmaps and'ed: no stamp array built)."""
        out = StepSet(self.h_ns, 1)
        m = min(self._bits.size, other._bits.size)
        out._bits = self._bits[:m] & other._bits[:m]
        for stamp in (*self._far, *other._far):
            if stamp in self and stamp in other:
                out.add(stamp)
        return out

    def contains(self, stamps: np.ndarray) -> np.ndarray:
        """Whether each of ``stamps`` (int64 [ns], on the grid) is in the set (bool array)."""
        k = stamps // self.h_ns
        near = (k >= 0) & (k < self._bits.size)
        hit = np.zeros(stamps.size, dtype=bool)
        hit[near] = self._bits[k[near]]
        if self._far:
            for i in np.flatnonzero(~near):
                hit[i] = int(stamps[i]) in self._far
        return hit

    def stamps(self) -> np.ndarray:
        """Every stamp of the set, ascending (int64 [ns])."""
        near = np.flatnonzero(self._bits).astype(np.int64) * self.h_ns
        if not self._far:
            return near
        return np.union1d(near, np.array(sorted(self._far), dtype=np.int64))


def step_ns(info: Mapping[str, Any]) -> int:
    """The run's step [ns] (2 ms when the description predates the field)."""
    return round(float(info.get("step_s", 0.002)) * 1e9)


def messages_of_run(bag: Path | MemoryBag, info: dict[str, Any],
                    foreign: dict[str, int] | None = None,
                    topics: set[str] | None = None, decode_skip: frozenset[str] = frozenset(),
                    seen: dict[str, StepSet] | None = None
                    ) -> Iterator[tuple[str, int, dict[str, np.ndarray] | None]]:
    """``(topic, stamp, slot values)`` of the bag's messages that belong to the run.

    A message of the run has the run's layout (every constant byte), finite values, a stamp
    on the step grid and a stamp the topic has not had yet in the run; any other is
    skipped and counted per topic in ``foreign``. Topics in ``decode_skip`` are checked
    but not returned decoded (``None``). ``seen`` receives, per topic, the stamps of the
    run's messages. Reads the bag once, streaming.
    """
    msgs = run_codecs(info)
    h_ns = step_ns(info)
    seen = {} if seen is None else seen
    legacy = _legacy_templates()
    counts = foreign if foreign is not None else {}
    for topic, _, data in _source(bag, topics):
        stamps = seen.get(topic)
        if stamps is None:
            stamps = seen[topic] = StepSet(h_ns)
        got = _one_of_run(msgs, topic, legacy.get(topic), data, h_ns,
                          topic not in decode_skip)
        if got is None or got[0] in stamps:        # the first valid message of a stamp
            counts[topic] = counts.get(topic, 0) + 1
            continue
        stamp, vals = got
        stamps.add(stamp)
        yield topic, stamp, None if topic in decode_skip else vals


def set_based_names(info: dict[str, Any]) -> tuple[str, ...]:
    """The run's set-based tasks' names, as its supervisor status holds them.

    The run description lists them when a plugin's task is among them; a run without
    that list (the study's, and bags from before plugins) holds the actuation index's.
    """
    return tuple(e["name"] for e in info.get("set_based") or ()) or ("sigma",)


def run_codecs(info: dict[str, Any]) -> RunMessages:
    """The codecs of the run described by ``info`` (its names, components, set-based tasks)."""
    return RunMessages(info["joint_names"], info["thruster_names"], info["components"],
                       set_based_names(info))


def _source(bag: Path | MemoryBag, topics: set[str] | None
            ) -> Iterable[tuple[str, int, bytes | memoryview]]:
    wanted = topics or set(T.TOPIC_TYPES)
    return bag.messages(wanted) if isinstance(bag, MemoryBag) else read_messages(bag, wanted)


def _legacy_templates() -> dict[str, Any]:
    return {T.SIM_STATUS: _legacy_status_template(T.SIM_STATUS, T.LEGACY_SIM_STATUS_NAMES),
            T.SUPERVISOR_STATUS: _legacy_status_template(T.SUPERVISOR_STATUS,
                                                         T.LEGACY_SUPERVISOR_NAMES)}


def _with_last_entry(topic: str, vals: dict[str, Any]) -> None:
    """Give a legacy status's values the entry it lacks (the run's columns).

    A supervisor's activation is its switch's; a simulator's foreign-publisher count 0.
    """
    pos = np.asarray(vals["position"])
    new = float(pos[0] == 2.0) if topic == T.SUPERVISOR_STATUS else 0.0
    vals["position"] = np.append(pos, new)


BATCH_MESSAGES = 2048
"""Messages of one topic :func:`batches_of_run` checks and decodes at once."""


def batches_of_run(bag: Path | MemoryBag, info: dict[str, Any],
                   foreign: dict[str, int] | None = None,
                   topics: set[str] | None = None, decode_skip: frozenset[str] = frozenset(),
                   seen: dict[str, StepSet] | None = None, batch: int = BATCH_MESSAGES,
                   trusted: frozenset[str] = frozenset()
                   ) -> Iterator[tuple[str, np.ndarray, dict[str, np.ndarray] | None]]:
    """:func:`messages_of_run`'s messages a topic's batch at a time: ``(topic, stamps, values)``.

    The same messages with the same values, foreign counts and stamps seen; ``stamps``
    (n,) int64 [ns] and each slot's values (n, ...) in the topic's arrival order (the
    topics' batches are not in log-time order with each other: each topic's messages are
    gathered ``batch`` at a time). A message in the run's own layout is checked and decoded
    with its batch as arrays (:meth:`~eely_msgs_py.cdr.CdrTemplate.decode_rows`, the
    contract's row checks ``codec.*_rows``); any other (another serializer's bytes, a
    status from before its last entry, a quaternion norm at a bound) is checked alone, as
    :func:`messages_of_run` does. Reads the bag once, streaming; a bag file whose chunks
    are in log-time order is read chunk by chunk as arrays
    (:func:`~eely_msgs_py.bag.read_message_chunks`), no message handled alone.
    ``trusted``: topics a reading of this bag found to hold only the run's messages, one
    per stamp (no foreign message): decoded without their checks (their stamps are not
    added to ``seen``).
    """
    msgs = run_codecs(info)
    h_ns = step_ns(info)
    seen = {} if seen is None else seen
    legacy = _legacy_templates()
    counts = foreign if foreign is not None else {}

    def flush(topic: str, pending: _Pending
              ) -> tuple[str, np.ndarray, dict[str, np.ndarray] | None] | None:
        if topic in trusted and topic not in decode_skip:
            fast = _trusted_batch(msgs.templates[topic], pending.groups())
            if fast is not None:
                return topic, *fast
        stamps = seen.get(topic)
        if stamps is None:
            stamps = seen[topic] = StepSet(h_ns)
        got = _batch_of_run(msgs, topic, pending.n, pending.groups(), h_ns, stamps,
                            legacy.get(topic), topic not in decode_skip)
        if got[0].size < pending.n:
            counts[topic] = counts.get(topic, 0) + pending.n - got[0].size
        if not got[0].size:
            return None
        return topic, got[0], None if topic in decode_skip else got[1]

    pending: dict[str, _Pending] = {}
    for topic, part in _parts(bag, topics or set(T.TOPIC_TYPES)):
        p = pending.get(topic)
        if p is None:
            p = pending[topic] = _Pending()
        p.add(part)
        if p.n >= batch:
            del pending[topic]
            out = flush(topic, p)
            if out is not None:
                yield out
    for topic, p in pending.items():
        out = flush(topic, p)
        if out is not None:
            yield out


_Group = tuple[np.ndarray, np.ndarray]
"""Messages of one length L: (k,) their places in a batch, (k, L) uint8 their bytes."""


def _parts(bag: Path | MemoryBag, wanted: set[str]) -> Iterator[tuple[str, list[_Group]]]:
    """The bag's wanted messages in log-time order, as runs of one topic's messages.

    Each part: the topic, and its messages grouped by length (places counted from the
    part's first message).
    """
    chunks = None if isinstance(bag, MemoryBag) else read_message_chunks(bag, wanted)
    if chunks is None:
        source = _source(bag, wanted)
        for topic, group in itertools.groupby(source, key=lambda m: m[0]):
            yield topic, _by_length([data for _, _, data in group])
        return
    for chunk in chunks:
        for cid in np.unique(chunk.channel).tolist():
            sel = chunk.channel == cid
            start, size = chunk.start[sel], chunk.size[sel]
            groups = []
            for length in np.unique(size).tolist():
                idx = np.flatnonzero(size == length)
                rows = message_rows(chunk.raw, start[idx], length)
                groups.append((idx, rows))
            yield chunk.topic[cid], groups


def _by_length(datas: Sequence[bytes | memoryview]) -> list[_Group]:
    """Messages grouped by length (:data:`_Group`)."""
    lengths = np.fromiter(map(len, datas), dtype=np.int64, count=len(datas))
    groups = []
    for length in np.unique(lengths).tolist():
        idx = np.flatnonzero(lengths == length)
        rows = np.frombuffer(b"".join([datas[i] for i in idx.tolist()]),
                             dtype=np.uint8).reshape(idx.size, length)
        groups.append((idx, rows))
    return groups


class _Pending:
    """One topic's messages gathered for a batch, in arrival order."""

    def __init__(self) -> None:
        self.n = 0
        self._parts: list[tuple[int, list[_Group]]] = []

    def add(self, groups: list[_Group]) -> None:
        self._parts.append((self.n, groups))
        self.n += sum(idx.size for idx, _ in groups)

    def groups(self) -> list[_Group]:
        """The batch's messages grouped by length, places counted from its first."""
        by_length: dict[int, list[_Group]] = {}
        for offset, groups in self._parts:
            for idx, rows in groups:
                by_length.setdefault(rows.shape[1], []).append((idx + offset, rows))
        return [(np.concatenate([i for i, _ in g]), np.concatenate([r for _, r in g]))
                if len(g) > 1 else g[0] for g in by_length.values()]


def _trusted_batch(template: Any, groups: Sequence[_Group]
                   ) -> tuple[np.ndarray, dict[str, np.ndarray]] | None:
    """Stamps and values of a batch of messages known to be the run's (``trusted``).

    None if some message is not in ``template``'s layout (a legacy status, another
    serializer's bytes): the batch is then read as any other.
    """
    if len(groups) != 1:
        return None
    idx, rows = groups[0]
    if not template.size <= rows.shape[1] <= template.size + 8:
        return None
    ok, decoded = template.decode_rows(rows)
    if not ok.all() or not (np.diff(idx) > 0).all():
        return None
    return header_stamps(rows), {k: v for k, v in decoded.items() if k not in ("stamp", "clock")}


def _batch_of_run(msgs: RunMessages, topic: str, n: int, groups: Sequence[_Group],
                  h_ns: int, seen: StepSet, legacy: Any, values: bool
                  ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Stamps and values of the messages of a batch that belong to the run.

    ``n`` messages of ``topic``, in arrival order, grouped by length (:data:`_Group`);
    ``seen`` gets the stamps (:func:`batches_of_run`).
    """
    template = msgs.templates[topic]
    stamps = np.zeros(n, dtype=np.int64)
    valid = np.zeros(n, dtype=bool)
    slow = np.ones(n, dtype=bool)
    decoded_groups: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []
    size = template.size
    for idx, rows in groups:
        if not size <= rows.shape[1] <= size + 8:
            continue
        ok, decoded = template.decode_rows(rows)
        vals = {k: v for k, v in decoded.items() if k not in ("stamp", "clock")}
        good, unsure = check_rows(msgs, topic, vals) if vals else _all(np.ones(idx.size,
                                                                                dtype=bool))
        fast = ok & ~unsure                       # the rest: one by one, below
        slow[idx[fast]] = False
        valid[idx[fast]] = good[fast]
        stamps[idx] = header_stamps(rows)
        decoded_groups.append((idx[fast], {k: v[fast] for k, v in vals.items()}))
    alone: dict[int, dict[str, np.ndarray]] = {}
    for idx, rows in groups:                      # one by one, as messages_of_run
        for j in np.flatnonzero(slow[idx]).tolist():
            i = int(idx[j])
            got = _one_of_run(msgs, topic, legacy, rows[j].tobytes(), h_ns, values)
            if got is not None:
                stamps[i], valid[i], alone[i] = got[0], True, got[1]
    cand = np.flatnonzero(valid & (stamps % h_ns == 0))
    _, first = np.unique(stamps[cand], return_index=True)     # a stamp's first message
    acc = cand[np.sort(first)]
    acc = acc[~seen.contains(stamps[acc])]
    seen.add_many(stamps[acc])
    row = np.full(n, -1, dtype=np.int64)
    row[acc] = np.arange(acc.size)
    out: dict[str, np.ndarray] = {}
    if not values:
        return stamps[acc], out
    for idx, vals in decoded_groups:
        r = row[idx]
        keep = r >= 0
        for k, v in vals.items():
            col = out.get(k)
            if col is None:
                col = out[k] = np.empty((acc.size, *v.shape[1:]), v.dtype)
            col[r[keep]] = v[keep]
    for i, vals in alone.items():
        if row[i] < 0:
            continue
        for k, v in vals.items():
            col = out.get(k)
            if col is None:
                a = np.asarray(v)
                col = out[k] = np.empty((acc.size, *a.shape), a.dtype)
            col[row[i]] = v
    return stamps[acc], out


def _legacy_status_template(topic: str, names: Sequence[str]) -> Any:
    """A status layout of bags recorded before its last entry existed."""
    from eely_msgs_py.cdr import CdrTemplate

    t = CdrTemplate(topic).add_time("stamp").add_string("").add_strings(names)
    return t.add_f64("position", len(names)).add_f64("velocity", 0).add_f64("effort", 0)


ANALYSIS_LIMITS = InputLimits(max_position=math.inf, max_speed=math.inf,
                              max_joint_angle=math.inf)
"""A diverging run's states are its own whatever their size: for states only finiteness,
names, frames and unit quaternions decide what belongs to the run. A command beyond the
simulator's limits (1000 N, 1000 N m) could never have been applied: it is not the run's."""


def is_run_message(msgs: RunMessages, topic: str, data: bytes | memoryview, h_ns: int) -> bool:
    """Whether one serialized message is a message of the run as the analysis reads a bag.

    The run's layout, a stamp on the step grid (``h_ns``) and values the contract's decoder
    accepts (what :func:`messages_of_run` keeps, but for its repeated stamps).
    """
    return _one_of_run(msgs, topic, None, data, h_ns, values=False) is not None


def _one_of_run(msgs: RunMessages, topic: str, legacy: Any, data: bytes | memoryview,
                h_ns: int, values: bool = True) -> tuple[int, dict[str, np.ndarray]] | None:
    """Stamp and slot values (no time slot) of a message of the run; None if foreign.

    The run's layout (or ``legacy``'s, a status recorded before its last entry, which is
    then added), a stamp on the step grid and values the contract's decoder of that kind
    accepts (finite values elsewhere), whatever stamps came before: the readers keep the
    first valid message of a stamp (publishers' messages may interleave in any order).
    ``values=False``: checked the same, an empty dict returned where a decoder checks.
    """
    template = msgs.templates[topic]
    if not template.matches(data):
        if legacy is None or not legacy.matches(data):
            return None
        template = legacy                          # a bag from before the last entry
    stamp = header_stamp_ns(data)
    if stamp % h_ns:
        return None
    got = _valid(msgs, topic, template, data, stamp, values)
    if got is not None and template is legacy:
        _with_last_entry(topic, got[1])
    return got


def _valid(msgs: RunMessages, topic: str, template: Any, data: bytes | memoryview, stamp: int,
           values: bool = True) -> tuple[int, dict[str, np.ndarray]] | None:
    """:func:`_one_of_run` of a message in ``template``'s layout."""
    check = _VALIDATORS.get(topic)
    try:
        if not values and check is not None:
            check(msgs, topic, data)
            return stamp, {}
        decoded = template.decode(data)            # a time out of range: not the run's
        vals = {k: v for k, v in decoded.items() if k not in ("stamp", "clock")}
        if check is not None:                # the contract's decoder, told what it would
            check(msgs, topic, data,         # decode first when it is that template's
                  decoded if topic in DECODED and template is msgs.templates[topic] else None)
        elif not all(np.isfinite(v).all() for v in vals.values()):
            return None
    except MessageError:
        return None
    return stamp, vals


_VALIDATORS: dict[str, Any] = {
    T.ODOMETRY: lambda m, t, d, _=None: decode_odometry(m, d, ANALYSIS_LIMITS),
    T.JOINTS: lambda m, t, d, pre=None: decode_joints(m, d, ANALYSIS_LIMITS, pre),
    T.GROUND_TRUTH_ODOMETRY: lambda m, t, d, _=None: decode_odometry(m, d, ANALYSIS_LIMITS, t),
    T.GROUND_TRUTH_JOINTS: lambda m, t, d, _=None: decode_joints(m, d, ANALYSIS_LIMITS, topic=t),
    T.ACTUATORS: lambda m, t, d, pre=None: decode_command(m, d, ANALYSIS_LIMITS, pre),
    T.SUPERVISOR_STATUS: lambda m, t, d, pre=None: decode_supervisor(m, d, pre),
    **{topic: (lambda m, t, d, pre=None: decode_reference(m, t, d, pre))
       for topic in T.REFERENCE_TOPICS.values()},
}
"""The contract's decoder of each input kind (the same the nodes use); the fourth argument
is the template's decode of the message where :data:`~eely_msgs_py.codec.DECODED` allows."""


def _all(valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return valid, np.zeros(valid.size, dtype=bool)


def _finite_rows(msgs: RunMessages, vals: Mapping[str, np.ndarray]
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The rows' check of a topic without a decoder (as :func:`_valid`): all finite."""
    return _all(np.logical_and.reduce([np.isfinite(v).all(axis=1) for v in vals.values()]))


ROW_CHECKS: dict[str, Any] = {
    **{topic: (lambda m, v: odometry_rows(v["pose"], v["twist"], ANALYSIS_LIMITS))
       for topic in (T.ODOMETRY, T.GROUND_TRUTH_ODOMETRY)},
    **{topic: (lambda m, v: _all(joints_rows(v["position"], v["velocity"], ANALYSIS_LIMITS)))
       for topic in (T.JOINTS, T.GROUND_TRUTH_JOINTS)},
    T.ACTUATORS: lambda m, v: _all(command_rows(m, v["effort"], ANALYSIS_LIMITS)),
    T.SUPERVISOR_STATUS: lambda m, v: _all(supervisor_rows(v["position"])),
    **{topic: (lambda m, v: _all(reference_rows(v["positions"], v["velocities"],
                                                v["accelerations"])))
       for topic in T.REFERENCE_TOPICS.values()},
}
""":data:`_VALIDATORS` of many messages in the run's layout at once: ``(valid, unsure)``
per row (an unsure row is asked of the decoder itself)."""


def check_rows(msgs: RunMessages, topic: str, vals: Mapping[str, np.ndarray]
               ) -> tuple[np.ndarray, np.ndarray]:
    """``(valid, unsure)`` of rows of ``topic``'s slot values (n, ...) in the run's layout.

    The topic's :data:`ROW_CHECKS`, else every value finite; an unsure row is left to
    :func:`is_run_message` on its message.
    """
    check = ROW_CHECKS.get(topic)
    return _finite_rows(msgs, vals) if check is None else check(msgs, vals)


class _Columns:
    """One topic's messages as they arrive: stamps and one growing array per slot."""

    def __init__(self) -> None:
        self.n = 0
        self._stamps = np.empty(1024, dtype=np.int64)
        self._slots: dict[str, np.ndarray] = {}

    def extend(self, stamps: np.ndarray, vals: Mapping[str, np.ndarray]) -> None:
        """Append many messages: (m,) stamps, slot -> (m, ...) values."""
        m = stamps.size
        if self.n + m > self._stamps.size:
            cap = max(2 * self._stamps.size, self.n + m)
            grow = cap - self._stamps.size
            self._stamps = np.concatenate([self._stamps, np.empty(grow, np.int64)])
            self._slots = {k: np.concatenate([v, np.empty((grow, *v.shape[1:]), v.dtype)])
                           for k, v in self._slots.items()}
        self._stamps[self.n:self.n + m] = stamps
        for k, v in vals.items():
            col = self._slots.get(k)
            if col is None:
                col = self._slots[k] = np.empty((self._stamps.size, *v.shape[1:]), v.dtype)
            col[self.n:self.n + m] = v
        self.n += m

    @property
    def stamps(self) -> np.ndarray:
        return self._stamps[:self.n]

    def slots(self) -> dict[str, np.ndarray]:
        return {k: v[:self.n] for k, v in self._slots.items()}


def _keep(cols: dict[str, _Columns], topic: str, stamps: np.ndarray,
          vals: Mapping[str, np.ndarray]) -> None:
    """Append a topic's messages to its columns (made at its first)."""
    c = cols.get(topic)
    if c is None:
        c = cols[topic] = _Columns()
    c.extend(stamps, vals)


def run_description(run_dir: str | Path | MemoryBag) -> tuple[Path | MemoryBag, dict[str, Any]]:
    """The bag of a run directory (or a bag directory, or a memory bag) and its description."""
    if isinstance(run_dir, MemoryBag):
        bag: Path | MemoryBag = run_dir
        info = dict(run_dir.info)
    else:
        run_dir = Path(run_dir)
        bag = run_dir / "bag" if (run_dir / "bag").is_dir() else run_dir
        info = read_run_info(bag)
    if "joint_names" not in info:
        raise RunError(f"{bag}: no eely run description in this bag")
    return bag, info


def _events(cols: Mapping[str, _Columns]) -> dict[str, dict[str, np.ndarray]]:
    """The event topics' messages in stamp order (ties in arrival order)."""
    events: dict[str, dict[str, np.ndarray]] = {}
    for topic in sorted(EVENT_TOPICS & set(cols)):
        c = cols[topic]
        order = np.argsort(c.stamps, kind="stable")
        events[topic] = {"stamp": c.stamps[order], **{k: v[order] for k, v in c.slots().items()}}
    return events


def _common(seen: Mapping[str, StepSet], topics: Iterable[str]) -> np.ndarray:
    """The steps every per-step topic of ``topics`` recorded (ascending stamps [ns]).

    On the step bitmaps (and'ed): no stamp array per topic is built.
    """
    both = seen[T.HEAD]
    for topic in topics:
        if topic not in GAPPED_TOPICS:
            both = both & seen[topic]
    return both.stamps()


def load_run(run_dir: str | Path | MemoryBag) -> RunData:
    """Decode the bag of a run directory (or a bag directory, or a run's memory bag), whole."""
    bag, info = run_description(run_dir)
    cols: dict[str, _Columns] = {}
    foreign: dict[str, int] = {}
    seen: dict[str, StepSet] = {}
    for topic, stamps, vals in batches_of_run(bag, info, foreign,
                                              decode_skip=skipped_topics(info), seen=seen):
        if vals is not None:                      # else checked and counted, not decoded
            _keep(cols, topic, stamps, vals)
    if T.HEAD not in cols:
        raise RunError(f"{bag}: no {T.HEAD} messages recorded")
    events = _events(cols)
    steps = {topic: c for topic, c in cols.items() if topic not in EVENT_TOPICS}
    common = _common(seen, steps)
    series: dict[str, dict[str, np.ndarray]] = {}
    for topic, c in steps.items():
        st = c.stamps                             # in arrival order: sort, then align
        order = np.argsort(st, kind="stable")
        pos = np.minimum(np.searchsorted(st[order], common), max(st.size - 1, 0))
        idx = order[pos]
        if topic in GAPPED_TOPICS:                # a step without one: NaN
            hit = st[idx] == common
            series[topic] = {k: np.where(hit.reshape(-1, *([1] * (v.ndim - 1))), v[idx], np.nan)
                             for k, v in c.slots().items()}
        else:
            series[topic] = {k: v[idx] for k, v in c.slots().items()}
    return RunData(info, common / 1e9, series, events, dict(sorted(foreign.items())))


def recorded_steps_planned(info: Mapping[str, Any]) -> int | None:
    """How many steps the run description says were recorded (None if it does not say)."""
    steps = info.get("steps")
    if steps is None:
        return None
    return -(-int(steps) // max(1, int(info.get("record_every", 1))))


_Shapes = dict[str, dict[str, tuple[tuple[int, ...], np.dtype[Any]]]]
"""Topic -> slot -> (shape of one message's value, dtype)."""


def _first_pass(bag: Path | MemoryBag, info: dict[str, Any]
                ) -> tuple[dict[str, StepSet], dict[str, int],
                           dict[str, dict[str, np.ndarray]], _Shapes]:
    """``(seen, foreign, events, shapes)``: which messages are the run's, read once.

    Each topic's stamps of the run, the foreign messages counted per topic, the event
    topics' series, and the per-step topics' slot shapes (their values are not kept).
    """
    seen: dict[str, StepSet] = {}
    foreign: dict[str, int] = {}
    kept: dict[str, _Columns] = {}
    shapes: _Shapes = {}
    for topic, stamps, vals in batches_of_run(bag, info, foreign,
                                              decode_skip=skipped_topics(info), seen=seen):
        if vals is None:
            continue
        if topic in EVENT_TOPICS:
            _keep(kept, topic, stamps, vals)
        elif topic not in shapes:
            shapes[topic] = {k: (v.shape[1:], v.dtype) for k, v in vals.items()}
    if T.HEAD not in shapes:
        raise RunError(f"{bag}: no {T.HEAD} messages recorded")
    return seen, foreign, _events(kept), shapes


ONE_PASS_HELD = 4
"""Windows' (or batches') worth of rows per topic :func:`one_pass_windows` may hold, waiting
for a topic that has not spoken yet, before it gives up."""


def topics_with_messages(bag: Path | MemoryBag) -> set[str] | None:
    """The topics a bag file holds messages of, from its summary (None: it does not say)."""
    if isinstance(bag, MemoryBag):
        return None
    summary = bag_summary(bag)
    if summary is None or summary.statistics is None:
        return None
    counts = summary.statistics.channel_message_counts
    return {ch.topic for cid, ch in summary.channels.items() if counts.get(cid, 0) > 0}


class _Stream:
    """One per-step topic's messages of the run not yet placed in a window, in stamp order."""

    def __init__(self) -> None:
        self.stamps = np.empty(0, dtype=np.int64)
        self.vals: dict[str, np.ndarray] = {}
        self.last = -1 << 62                     # the last stamp received

    def extend(self, stamps: np.ndarray, vals: Mapping[str, np.ndarray]) -> bool:
        """Append; False if the stamps do not follow the ones before in increasing order."""
        if stamps.size and (stamps[0] <= self.last or (np.diff(stamps) <= 0).any()):
            return False
        self.stamps = np.concatenate([self.stamps, stamps])
        self.vals = {k: np.concatenate([self.vals[k], v]) if k in self.vals else v
                     for k, v in vals.items()}
        if stamps.size:
            self.last = int(stamps[-1])
        return True

    def take(self, upto: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Remove and return the messages stamped up to ``upto``."""
        n = int(np.searchsorted(self.stamps, upto, side="right"))
        out = self.stamps[:n], {k: v[:n] for k, v in self.vals.items()}
        self.stamps = self.stamps[n:]
        self.vals = {k: v[n:] for k, v in self.vals.items()}
        return out


def one_pass_windows(run_dir: str | Path | MemoryBag, window: int,
                     each: Callable[[RunData], None]
                     ) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, int]] | None:
    """:func:`iter_windows`' windows from one reading of the bag, handed to ``each``.

    For a bag whose every per-step topic brings its run's messages in increasing stamp
    order (what the in-process runner and a recorder in lockstep write): a step is placed
    once every topic has passed its stamp, so the windows are :func:`iter_windows`' (the
    same rows and values) without a first pass. Their ``events``, ``foreign`` and
    ``window`` (``total``, ``last_t``) are not known before the end: each window has empty
    ones. Returns the run's events and foreign counts, or None, having stopped, when the
    bag is not such a bag (a late message, more than :data:`ONE_PASS_HELD` windows held
    waiting for a topic that has not spoken yet or has gone silent): the caller then reads
    it with
    :func:`iter_windows`.
    """
    bag, info = run_description(run_dir)
    expected = topics_with_messages(bag)
    if expected is None:
        return None
    steps = sorted(expected - EVENT_TOPICS - skipped_topics(info))
    if T.HEAD not in steps:
        return None
    streams = {topic: _Stream() for topic in steps}
    foreign: dict[str, int] = {}
    events: dict[str, _Columns] = {}
    rows: list[tuple[np.ndarray, dict[str, dict[str, np.ndarray]]]] = []
    held = 0
    offset = 0
    spoken: set[str] = set()

    def place(upto: int) -> None:
        nonlocal held
        parts = {topic: streams[topic].take(upto) for topic in steps if topic in spoken}
        common = parts[T.HEAD][0]
        for topic, (stamps, _) in parts.items():
            if topic not in GAPPED_TOPICS and topic != T.HEAD:
                common = common[np.isin(common, stamps, assume_unique=True)]
        series: dict[str, dict[str, np.ndarray]] = {}
        for topic, (stamps, vals) in parts.items():
            pos = np.minimum(np.searchsorted(stamps, common), max(stamps.size - 1, 0))
            if topic in GAPPED_TOPICS:
                hit = stamps[pos] == common if stamps.size else np.zeros(common.size, bool)
                series[topic] = {k: np.where(hit.reshape(-1, *([1] * (v.ndim - 1))), v[pos],
                                             np.nan) if v.shape[0] else
                                 np.full((common.size, *v.shape[1:]), np.nan)
                                 for k, v in vals.items()}
            else:
                series[topic] = {k: v[pos] for k, v in vals.items()}
        rows.append((common, series))
        held += common.size
        while held >= window or (upto == _END and held):
            cut(min(window, held))

    def cut(n: int) -> None:
        nonlocal held, offset
        stamps = np.concatenate([c for c, _ in rows])
        series = {topic: {k: np.concatenate([r[1][topic][k] for r in rows])
                          for k in rows[0][1][topic]} for topic in rows[0][1]}
        each(RunData(info, stamps[:n] / 1e9,
                     {t: {k: v[:n] for k, v in slots.items()} for t, slots in series.items()},
                     {}, {}, Window(offset, 0, None)))
        offset += n
        held -= n
        rows.clear()
        if held:
            rows.append((stamps[n:], {t: {k: v[n:] for k, v in slots.items()}
                                      for t, slots in series.items()}))

    for topic, stamps, vals in batches_of_run(bag, info, foreign,
                                              decode_skip=skipped_topics(info)):
        if vals is None:
            continue
        if topic in EVENT_TOPICS:
            _keep(events, topic, stamps, vals)
            continue
        if topic not in streams or not streams[topic].extend(stamps, vals):
            return None
        spoken.add(topic)
        if (sum(s.stamps.size for s in streams.values())      # waiting for a topic that
                > ONE_PASS_HELD * max(window, BATCH_MESSAGES) * len(steps)):  # is silent
            return None
        if spoken != set(steps):
            continue
        frontier = min(s.last for s in streams.values())
        if frontier >= (streams[T.HEAD].stamps[0] if streams[T.HEAD].stamps.size else _END):
            place(frontier)
    if T.HEAD not in spoken:
        raise RunError(f"{bag}: no {T.HEAD} messages recorded")
    place(_END)
    if offset == 0:                               # no step of the run: one empty window
        each(RunData(info, np.zeros(0), {topic: {k: v[:0] for k, v in streams[topic].vals.items()}
                                          for topic in steps if topic in spoken},
                     {}, {}, Window(0, 0, None)))
    return _events(events), dict(sorted(foreign.items()))


_END = (1 << 63) - 1


def iter_windows(run_dir: str | Path | MemoryBag, window: int = WINDOW_STEPS
                 ) -> Iterator[RunData]:
    """The run of a bag as consecutive windows of at most ``window`` steps, in time order.

    Concatenated, the windows' rows are :func:`load_run`'s, value for value. The bag is
    read twice (the first pass decides which messages and steps are the run's); at most
    the windows whose messages are still arriving are held (one or two: the bag is in
    log-time order).
    """
    if window < 1:
        raise RunError(f"window: must be at least 1 step, got {window}")
    bag, info = run_description(run_dir)
    seen, foreign, events, shapes = _first_pass(bag, info)
    common = _common(seen, shapes)
    n = common.size
    starts = np.arange(0, n, window)
    expected = np.zeros(starts.size, dtype=np.int64)
    for topic in shapes:
        hit = seen[topic].contains(common) if topic in GAPPED_TOPICS else np.ones(n, dtype=bool)
        if n:
            expected += np.add.reduceat(hit.astype(np.int64), starts)
    del seen, hit
    foreign = dict(sorted(foreign.items()))
    if n == 0:                                    # no step of the run: one empty window
        yield RunData(info, common / 1e9,
                      {topic: {k: np.empty((0, *shape), dtype) for k, (shape, dtype)
                               in slots.items()} for topic, slots in shapes.items()},
                      events, foreign, Window(0, 0, None))
        return
    last_t = float((common[-1:] / 1e9)[0])
    open_: dict[int, tuple[dict[str, dict[str, np.ndarray]], list[int]]] = {}
    done: dict[int, RunData] = {}
    next_w = 0

    def new_window(w: int) -> tuple[dict[str, dict[str, np.ndarray]], list[int]]:
        rows = min(window, n - w * window)
        return ({topic: {k: np.full((rows, *shape), np.nan, dtype)
                         for k, (shape, dtype) in slots.items()}
                 for topic, slots in shapes.items()}, [0])

    trusted = frozenset(topic for topic in shapes if not foreign.get(topic))
    for topic, stamps, vals in batches_of_run(bag, info, topics=set(shapes), trusted=trusted):
        if vals is None:
            continue
        pos = np.minimum(np.searchsorted(common, stamps), n - 1)
        src = np.flatnonzero(common[pos] == stamps)   # not: a step not every topic recorded
        pos = pos[src]
        ws = pos // window
        for w in np.unique(ws).tolist():
            sel = ws == w
            rows, take = pos[sel] - w * window, src[sel]
            got = open_.get(w)
            if got is None:
                got = open_[w] = new_window(w)
            for k, v in vals.items():
                got[0][topic][k][rows] = v[take]
            got[1][0] += rows.size
            if got[1][0] == expected[w]:
                del open_[w]
                t = common[w * window:(w + 1) * window] / 1e9
                done[w] = RunData(info, t, got[0], events, foreign,
                                  Window(w * window, n, last_t))
        while next_w in done:
            yield done.pop(next_w)
            next_w += 1
    if next_w != starts.size:
        raise RunError(f"{bag}: the bag changed while it was read (window {next_w} of "
                       f"{starts.size} incomplete)")
