"""A run's metrics accumulated as it runs, from the runner's step rows (``record: metrics``).

The in-process runner fills :class:`~eely_msgs_py.messages.StepRows`; :class:`RunRecords`
turns each block of them into the windows the analysis reads from a bag
(:class:`~eely_bringup.run_data.RunData`: the same topics, slots and values) without
messages: the values are written by the kernel that writes them into the messages
(:func:`~eely_msgs_py.messages.put_rows`), each window's rows are checked by the contract's
row checks the bag's reader applies (:func:`~eely_bringup.run_data.check_rows`), and the
windows go to the one :class:`~eely_bringup.analysis.MetricsAccumulator`. The metrics are
those of the run's bag read back, bit for bit, and memory is a window of rows, the
accumulator's per-step series and every k-th row kept for the figures.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from eely_bringup.analysis import PLOT_ROWS, MetricsAccumulator, concatenate_rows
from eely_bringup.errors import RunError
from eely_bringup.run_data import (
    EVENT_TOPICS,
    GAPPED_TOPICS,
    SINGLE_PASS_STEPS,
    WINDOW_STEPS,
    RunData,
    Window,
    check_rows,
    is_run_message,
    recorded_steps_planned,
    skipped_topics,
    step_ns,
)
from eely_model.errors import StateError
from eely_msgs_py import RunMessages
from eely_msgs_py import topics as T
from eely_msgs_py.messages import VIEW_SLOTS, StepRows, put_rows, step_rows

RECORD_WINDOW = 1024
"""Rows of one window of :class:`RunRecords` (a divisor of
:data:`~eely_bringup.run_data.WINDOW_STEPS`, so that a long run's sums are grouped as a
bag's windows group them)."""


def _slot_shapes(msgs: RunMessages, topic: str) -> dict[str, tuple[int, ...]]:
    """Each float slot of ``topic``'s messages and the shape of one message's value."""
    template = msgs.templates[topic]
    decoded = template.decode(template.place().tobytes())
    return {k: np.asarray(v).shape for k, v in decoded.items() if k not in ("stamp", "clock")}


class RunRecords:
    """Where a run records its steps when it keeps only its metrics (no bag).

    The in-process runner binds its step rows (:meth:`bind`), then calls :meth:`put` where
    it would write a step's messages into a bag, :meth:`applied` where it would write what
    the actuators delivered, :meth:`status` where the simulator's status goes out;
    :meth:`result` gives the metrics and the rows kept for the figures.

    Parameters
    ----------
    msgs : the run's codecs.
    topics : the topics the run records (:func:`~eely_bringup.runner.run_topics`).
    info : the run description (its ``steps`` and ``record_every`` plan the rows).
    axes, lengths : the model's joint axes and link lengths (the head pose).
    plot_rows : rows kept for the figures, every k-th (0: none).
    window : rows per window (a divisor of ``block``).
    single_pass, block : as the bag's reader (:func:`~eely_bringup.analysis.measure_run`'s
        ``single_pass`` and ``window``): a run of more recorded steps than ``single_pass``
        has its sums grouped by blocks of ``block`` rows.
    """

    def __init__(self, msgs: RunMessages, topics: dict[str, str], info: dict[str, Any],
                 axes: np.ndarray, lengths: np.ndarray, plot_rows: int = PLOT_ROWS,
                 window: int = RECORD_WINDOW, single_pass: int = SINGLE_PASS_STEPS,
                 block: int = WINDOW_STEPS) -> None:
        if window < 1 or block % window:
            raise RunError(f"window: must divide the block of {block} steps, got {window}")
        self.single_pass, self.block = single_pass, block
        self.msgs, self.info, self.window = msgs, info, window
        self.axes, self.lengths = axes, lengths
        self.h_ns = step_ns(info)
        planned = recorded_steps_planned(info) or 0
        self.acc = MetricsAccumulator(info, None, block)
        self.stride = max(1, -(-planned // plot_rows)) if plot_rows > 0 else 0
        self.topics = [t for t in topics if t not in EVENT_TOPICS and t != T.CLOCK]
        self.skipped = skipped_topics(info)
        written = {*VIEW_SLOTS, (T.APPLIED_ACTUATORS, "effort")}
        self.series: dict[str, dict[str, np.ndarray]] = {}
        for topic in self.topics:
            for k, shape in _slot_shapes(msgs, topic).items():
                if (topic, k) in written:
                    self.series.setdefault(topic, {})[k] = np.empty((window, *shape))
                elif k.endswith("_covariance"):         # an odometry's: zero in every message
                    self.series.setdefault(topic, {})[k] = np.zeros((window, *shape))
                elif topic not in self.skipped:
                    raise RunError(f"{topic}: its slot {k!r} is not written from the step "
                                   f"rows")
        empty = np.zeros((window, 0))
        self.views = tuple(self.series.get(t, {}).get(k, empty) for t, k in VIEW_SLOTS)
        self.rows = step_rows(1, 0, 0, 0)
        self.rows_args: tuple[np.ndarray, ...] = ()
        self.stamps = np.empty(window, dtype=np.int64)
        self.n = 0                               # rows in the window
        self.offset = 0                          # the run's rows before the window
        self.written = 0                         # rows written, every window
        self.foreign: dict[str, int] = {}
        self.kept: list[RunData] = []
        self._status: list[tuple[int, tuple[int, int, int]]] = []
        self._applied = self.series.get(T.APPLIED_ACTUATORS, {}).get("effort")
        self._last = -1                          # the window row of the last row written

    # ------------------------------------------------------------------ recording
    def bind(self, rows: StepRows) -> None:
        """The runner's step rows, which :meth:`put` reads."""
        self.rows, self.rows_args = rows, tuple(rows)

    def put(self, first: int, stride: int, count: int, stamp0: int,
            delivered: bool = False) -> None:
        """Record rows ``first + r stride`` (r < ``count``) of the step rows.

        Stamped ``stamp0 + r stride h``; ``delivered``: with what the actuators delivered
        at each (else :meth:`applied` gives it for the last row).

        Raises :class:`~eely_model.errors.StateError` at a row whose true state is not
        finite (the rows before it are kept).
        """
        done = 0
        while done < count:
            if self.n == self.window:
                self._flush()
            take = min(count - done, self.window - self.n)
            at, i0 = self.n, first + done * stride
            got = put_rows(self.views, self.rows_args, i0, stride, take, at, self.axes,
                           self.lengths)
            self.stamps[at:at + got] = stamp0 + (done + np.arange(got)) * stride * self.h_ns
            if delivered and self._applied is not None:
                self._applied[at:at + got] = self.rows.delivered[i0:i0 + got * stride:stride]
            self.n += got
            self.written += got
            self._last = self.n - 1
            if got < take:
                bad = self.rows.truth[i0 + got * stride]
                raise StateError(f"x: every entry must be finite, got {bad}")
            done += take

    def applied(self, i: int) -> None:
        """Record what the actuators delivered at the last row written (step row ``i``)."""
        if self._applied is not None and self._last >= 0:
            self._applied[self._last] = self.rows.delivered[i]

    def status(self, stamp_ns: int, counts: tuple[int, int, int]) -> None:
        """The simulator's status ``(timeouts, rejected, foreign publishers)`` at a stamp."""
        self._status.append((stamp_ns, counts))

    # ------------------------------------------------------------------ windows
    def _flush(self) -> None:
        """The window's rows, checked as a bag's reader checks them, into the metrics."""
        n = self.n
        if n == 0:
            return
        keep = np.ones(n, dtype=bool)
        gaps: dict[str, np.ndarray] = {}
        for topic in self.topics:
            vals = {k: v[:n] for k, v in self.series[topic].items()}
            ok = self._valid(topic, vals)
            if not ok.all():
                self.foreign[topic] = self.foreign.get(topic, 0) + int(n - ok.sum())
            if topic in GAPPED_TOPICS:
                gaps[topic] = ok
            elif topic not in self.skipped:      # counted, but a step's without them too
                keep &= ok
        series: dict[str, dict[str, np.ndarray]] = {}
        for topic in self.topics:
            if topic in self.skipped:
                continue
            gap = gaps.get(topic)
            series[topic] = {
                k: (v[:n][keep] if gap is None else
                    np.where(gap[keep].reshape(-1, *([1] * (v.ndim - 1))), v[:n][keep], np.nan))
                for k, v in self.series[topic].items()}
        t = self.stamps[:n][keep] / 1e9
        w = RunData(self.info, t, series, {}, {}, Window(self.offset, 0, None))
        start, end = self.offset, self.offset + t.size
        cuts = [start, *range((start // self.block + 1) * self.block, end, self.block), end]
        for a, b in zip(cuts, cuts[1:], strict=False):    # a block's rows apart, as the
            piece = w if len(cuts) == 2 else w.rows(slice(a - start, b - start))  # reader
            piece.window = Window(a, 0, None)                                     # sums them
            self.acc.add(piece)
        if self.stride:
            first = -self.offset % self.stride
            self.kept.append(w.rows(slice(first, None, self.stride)))
        self.offset += t.size
        self.n = 0
        if self.offset > self.single_pass and self.acc.block is None:
            self.acc.by_blocks(self.block)        # a bag's reader reads it in windows

    def _valid(self, topic: str, vals: dict[str, np.ndarray]) -> np.ndarray:
        """Which rows of ``topic`` the bag's reader keeps as the run's (:data:`ROW_CHECKS`).

        A row its check leaves unsure is written as a message and read as the bag's reader
        reads it.
        """
        good, unsure = check_rows(self.msgs, topic, vals)
        good = good.copy()
        for i in np.flatnonzero(unsure).tolist():
            m = self.msgs.templates[topic].place()
            for k, v in vals.items():
                m.put(k, v[i])
            m.stamp(int(self.stamps[i]))
            good[i] = is_run_message(self.msgs, topic, m.tobytes(), self.h_ns)
        return good

    def _events(self) -> dict[str, dict[str, np.ndarray]]:
        """The simulator's status messages as the bag's reader gives its event topics."""
        if not self._status:
            return {}
        slots = _slot_shapes(self.msgs, T.SIM_STATUS)
        stamps = np.array([s for s, _ in self._status], dtype=np.int64)
        order = np.argsort(stamps, kind="stable")
        values = np.array([c for _, c in self._status], dtype=float)[order]
        return {T.SIM_STATUS: {"stamp": stamps[order],
                               **{k: values if k == "position"
                                  else np.zeros((stamps.size, *shape))
                                  for k, shape in slots.items()}}}

    def result(self, info: dict[str, Any]) -> tuple[dict[str, Any], RunData]:
        """The run's metrics and the rows kept for its figures, once it has ended.

        ``info``: the final run description (its status, reason and wall time).

        Raises
        ------
        RunError
            if the run recorded no step.
        """
        self._flush()
        self.info.update(info)
        if (recorded_steps_planned(self.info) or 0) > self.single_pass:
            self.acc.by_blocks(self.block)
        if self.written == 0:
            raise RunError(f"in-process run: no {T.HEAD} messages recorded")
        foreign = dict(sorted(self.foreign.items()))
        events = self._events()
        metrics = self.acc.result(events, foreign)
        kept = concatenate_rows(self.kept) if self.kept else RunData(self.info, np.zeros(0), {})
        kept.events, kept.foreign = events, foreign
        return metrics, kept
