"""The recorder node: every topic of a run, as received, into a rosbag2/MCAP bag.

Raw subscriptions: the serialized bytes are stored as they arrive (no re-serialisation),
each message logged at its own header stamp (simulated time in a simulation). The bag is
created once every expected topic has a matched publisher, with each one's offered QoS in
``metadata.yaml``; the recorder then latches ``/eely/ready`` so that the simulator
starts only when nothing can be lost. On SIGINT or SIGTERM (once or more) the bag is
finalised, its status ``interrupted`` with the steps it holds. If the recorder is killed
(SIGKILL) the chunks written so far survive (at most 0.5 s of log time is lost) and ``eely
bag recover DIR`` rebuilds a readable bag.

In a namespace (``--ros-args -r __ns:=/a``) it records that run's topics (``/a/eely/...``,
``/a/clock``) under the suite's names (``/eely/...``, ``/clock``), the namespace in the run
info, so that a namespaced bag reads as a plain one.

What it records, when the run is complete and the run's description all come from the
scenario (``scenario``, ``duration``, ``overrides``, ``controller``, as every node takes
them), so that the recorder started on its own with the shipped parameter file records
exactly what that scenario's run publishes: no reference topic the scenario has no task
for, no supervisor status without a set-based task. The launcher sets the same values
explicitly (``topics``, ``complete_at``, ``run_info``).

It ends by itself once every topic has reached the last step's stamp (``complete_at``;
``/eely/sim/status``: its final message, one step later), so a recorder that lags behind
the run loses nothing at the end; ``until_shutdown`` records until Ctrl-C instead. While
some topic has no publisher yet it says which, every few seconds. What ends the recording
and what moves its progress must be the run's own (:mod:`eely_bringup.recording`): another
node publishing on a recorded topic, even at the stamps the run awaits, cannot end the
recording before the run's last messages are in. A run that ends early (the simulator's
run diverged) ends the recording at its last state.

Parameters: ``out`` (bag directory, must not exist), ``topics`` (empty: the scenario's),
``run_info`` (JSON stored in the bag for ``eely report``; empty: described from the
scenario), ``complete_at`` (-1: the scenario's last step), ``until_shutdown``, ``realtime``
(the simulator runs as a real-time driver: the default topics are that run's).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from typing import Any

from rosgraph_msgs.msg import Clock

from eely_bringup.recording import TopicCoverage
from eely_bringup.run_data import is_run_message
from eely_bringup.runner import describe_run, run_messages, run_topics
from eely_model.jit import check_kernel_cache
from eely_msgs_py import topics as T
from eely_msgs_py.bag import BagWriter
from eely_msgs_py.cdr import header_stamp_ns
from eely_msgs_py.errors import MessageError, NodeParameterError
from eely_msgs_py.messages import RunMessages
from eely_msgs_py.ros import (
    SCENARIO_PARAMS,
    EelyNode,
    Param,
    constrained,
    message_class,
    non_negative,
    qos_profile,
    qos_to_spec,
    run_nodes,
)
from eely_osf_controller.plugins import check_law_name


def _topics(v: Any) -> str | None:
    if not isinstance(v, list | tuple):
        return f"must be a list of topic names, got {v!r}"
    bad = [t for t in v if t not in T.TOPIC_TYPES]
    return f"unknown topics {bad}; allowed: {', '.join(T.TOPIC_TYPES)}" if bad else None


class RecorderNode(EelyNode):
    """Raw MCAP recorder (module docstring)."""

    NAME = "eely_recorder"

    PARAMS = {
        "out": Param("bag", "bag directory to write (must not exist)",
                     lambda v: None if v else "must be a directory path"),
        **SCENARIO_PARAMS,
        "controller": Param("gsta", "the run's task law, an installed one (for the run "
                            "description)", check_law_name),
        "topics": Param([""], "topics to record ([''] or []: those the scenario's run "
                        "publishes)", lambda v: None if list(v) in ([""], [])
                        else _topics(v)),
        "run_info": Param("", "JSON run description stored in the bag ('': described from "
                          "the scenario)"),
        "ready_delay": Param(0.3, "wall seconds between all publishers matched and ready",
                             non_negative, dynamic=True),
        "complete_at": Param(-1, "stamp [ns] of the run's last step: finish once every topic "
                             "has reached it (-1: the scenario's last step)",
                             constrained("an integer >= -1", (-1, 2 ** 62))(
                                 lambda v: None if isinstance(v, int) and v >= -1
                                 else f"must be an integer >= -1, got {v!r}")),
        "until_shutdown": Param(False, "record until Ctrl-C instead of ending once complete"),
        "realtime": Param(False, "the run's simulator is a real-time driver: by default no "
                          "/clock and its /eely/sim/timing are recorded"),
    }

    def __init__(self) -> None:
        super().__init__(self.NAME)
        scenario, _ = self.load_scenario()
        chosen = [t for t in self.p("topics") if t]
        self.topic_list = chosen or list(run_topics(scenario, bool(self.p("realtime"))))
        self.step_topics = set(self.topic_list) - {T.SIM_STATUS}   # the others: on change
        text = self.p("run_info")
        try:
            self.info = json.loads(text) if text else describe_run(
                scenario, self.p("controller"), run_messages(scenario), scenario.steps)
        except json.JSONDecodeError as exc:
            raise NodeParameterError(f"parameter run_info: not valid JSON ({exc})") from exc
        self.buffer: list[tuple[str, int, bytes]] = []
        self.bag: BagWriter | None = None
        self.matched_at: float | None = None
        self.subs = {}
        for topic in self.topic_list:
            cls = message_class(T.TOPIC_TYPES[topic])
            self.subs[topic] = self.create_subscription(
                cls, topic, lambda data, t=topic: self.on_message(t, data),
                qos_profile(T.TOPIC_QOS[topic]), raw=True)
        self.timer = self.wall_timer(0.05, self.check_ready)
        self.count = 0
        at = int(self.p("complete_at"))
        self.complete_at = scenario.last_stamp_ns if at < 0 else at
        self.ends_run = not self.p("until_shutdown")
        self.pending = set(self.topic_list)         # topics that have not reached the end
        self.h_ns = scenario.step_ns
        msgs = run_messages(scenario)

        def check(topic: str) -> Callable[[bytes | memoryview], bool]:
            return lambda data: is_run_message(msgs, topic, data, self.h_ns)

        self.coverage = {t: TopicCoverage(
            self.h_ns, self.complete_at + self.h_ns if t == T.SIM_STATUS else self.complete_at,
            check(t)) for t in self.topic_list}
        self.progress_pub = self.create_publisher(Clock, T.RECORDER_PROGRESS,
                                                  qos_profile(T.CONTROL_QOS))
        self.wall_timer(0.02, self.publish_progress)
        self.progress_msgs = RunMessages((), ())
        self.progress_sent = -1
        self.end_ns = self.complete_at              # the run's last step (earlier if it ended)
        self.early_mark: tuple[int, int] | None = None
        if self.ends_run:
            self.wall_timer(0.2, self.check_early_end)

    def publish_progress(self) -> None:
        """``/eely/recorder/progress``: every per-step topic is held up to this stamp.

        Each topic holds up to its last message of the run (:mod:`eely_bringup.recording`):
        what other nodes publish on the recorded topics moves it by at most a step ahead of
        the run's, and it never goes back.
        """
        if self.bag is None:
            return
        held = min(self.coverage[t].held_ns for t in self.step_topics)
        if held >= 0 and held >= self.progress_sent:
            self.progress_sent = held
            self.progress_pub.publish(self.progress_msgs.clock(held))

    def check_ready(self) -> None:
        """Create the bag once every subscription is matched to a publisher; announce it."""
        if self.bag is not None:
            return
        missing = [t for t, s in self.subs.items() if s.get_publisher_count() < 1]
        if missing:
            self.matched_at = None
            self.report_wait(f"a publisher of {', '.join(missing)} (the bag opens once every "
                             f"recorded topic has one)")
            return
        self.wait_over()
        now = time.monotonic()
        if self.matched_at is None:
            self.matched_at = now
        if now - self.matched_at < float(self.p("ready_delay")):
            return
        self.open_bag()
        self.announce_ready()
        self.get_logger().info(f"recording {len(self.topic_list)} topics into {self.p('out')}")
        self.timer.cancel()

    def open_bag(self) -> None:
        """The bag, with the offered QoS of each topic's first publisher."""
        qos = {}
        for t in self.topic_list:
            infos = self.get_publishers_info_by_topic(t)
            qos[t] = (qos_to_spec(infos[0].qos_profile, T.TOPIC_QOS[t].depth) if infos
                      else T.TOPIC_QOS[t])
        self.bag = BagWriter(self.p("out"), {t: T.TOPIC_TYPES[t] for t in self.topic_list}, qos)
        ns = self.get_namespace()
        self.bag.add_run_info({**self.info, **({"namespace": ns} if ns != "/" else {})})
        for topic, stamp, data in self.buffer:
            self.bag.write(topic, stamp, data)
        self.buffer.clear()

    def on_message(self, topic: str, data: bytes) -> None:
        """Store one serialized message at its header stamp (every message: a bag is evidence).

        Only the run's messages move the progress and the completion
        (:class:`~eely_bringup.recording.TopicCoverage`); the others are kept, counted per
        topic and reported (throttled). A message too short to hold a stamp is logged at
        the topic's last stamp of the run.
        """
        cov = self.coverage[topic]
        try:
            stamp: int | None = header_stamp_ns(data)
        except MessageError:
            stamp = None
        ours = cov.add(stamp, data)
        at = stamp if stamp is not None else max(cov.held_ns, 0)
        self.count += 1
        if self.bag is None:
            self.buffer.append((topic, at, bytes(data)))
        else:
            self.bag.write(topic, at, data)
        if not ours:
            self.warn_every(5.0, "foreign", lambda: (
                f"{topic}: a message stamped {stamp} ns is not of this run (off the step grid, "
                f"outside the run, out of order, or not valid): kept in the bag, not counted "
                f"({sum(c.foreign for c in self.coverage.values())} so far)"))
            return
        if self.ends_run and topic in self.pending and cov.complete:
            self.update_pending()

    def update_pending(self) -> None:
        """Drop the topics that are complete; finish once none is left."""
        self.pending = {t for t in self.pending if not self.coverage[t].complete}
        if not self.pending and not self.finished:
            self.finished = True
            self.get_logger().info(f"complete: every topic reached t = "
                                   f"{self.end_ns / 1e9:.3f} s ({self.count} messages)")

    def check_early_end(self) -> None:
        """Notice a run that ended before its last step (it diverged, or was stopped).

        The simulator ends a run with its final status and leaves once every sample it
        sent is acknowledged, i.e. in this recorder's queues. Once the simulator status has
        no publisher left and the state topics have not moved for two checks (the queues
        drained), the run's last state is the last one held (its final status is stamped
        with it, or one step later): every topic is complete when it reaches that stamp.
        """
        sim = self.coverage.get(T.SIM_STATUS)
        if self.finished or self.bag is None or sim is None or sim.last < 0:
            return
        gone = self.subs[T.SIM_STATUS].get_publisher_count() == 0
        states = [self.coverage[t].held_ns for t in (T.JOINTS, T.ODOMETRY, T.CLOCK)
                  if t in self.coverage]
        held = max(states) if states else sim.last - self.h_ns
        mark = (held, sim.last)
        if not gone or mark != self.early_mark:
            self.early_mark = mark if gone else None
            return
        if held >= self.complete_at or not held <= sim.last <= held + self.h_ns:
            return           # the full length, or the final status is not of the last state
        if self.end_ns != held:
            self.get_logger().info(f"the simulator ended the run at t = {held / 1e9:.3f} s "
                                   f"(before its last step): waiting for every topic up to it")
        self.end_ns = held
        for t, cov in self.coverage.items():
            cov.end_at(sim.last if t == T.SIM_STATUS else held)
        self.update_pending()

    def close(self) -> None:
        """Finalise the bag (summary, index, metadata.yaml) and say how the recording ended.

        ``completed`` once every topic reached the last step, ``ended_early`` once every
        topic reached the end of a run the simulator ended early, ``interrupted`` (with the
        steps held) when SIGINT or SIGTERM stopped the recording before that, else
        ``incomplete`` with the topics that did not (a launcher that knows more overwrites
        it afterwards).
        """
        if self.bag is None and self.buffer:
            self.open_bag()
        if self.bag is not None:
            foreign = {t: c.foreign for t, c in sorted(self.coverage.items()) if c.foreign}
            self.bag.add_run_info({"recorder_foreign_messages": foreign})
            if self.stop_signal and not self.finished:
                held = max([0, *(c.held_ns for c in self.coverage.values())])
                self.bag.add_run_info({"status": "interrupted", "reason": (
                    f"the recorder was stopped by {self.stop_signal} at t = "
                    f"{held / 1e9:.3f} s ({held // self.h_ns} steps recorded)")})
            elif self.ends_run and not self.finished:
                self.bag.add_run_info({"status": "incomplete", "reason": (
                    f"the recording stopped before {', '.join(sorted(self.pending))} "
                    f"reached t = {self.end_ns / 1e9:.3f} s")})
            elif self.ends_run and self.end_ns < self.complete_at:
                self.bag.add_run_info({"status": "ended_early", "reason": (
                    f"the simulator ended the run at t = {self.end_ns / 1e9:.3f} s, before "
                    f"its last step (t = {self.complete_at / 1e9:.3f} s)")})
            elif self.ends_run:
                self.bag.add_run_info({"status": "completed", "reason": ""})
            self.bag.close()


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point ``eely-recorder``."""
    check_kernel_cache()
    return run_nodes(lambda: [RecorderNode()], args)


if __name__ == "__main__":
    raise SystemExit(main())
