"""The recorder node: every topic of a run, as received, into a rosbag2/MCAP bag.

Raw subscriptions: the serialized bytes are stored as they arrive (no re-serialisation),
each message logged at its own header stamp (simulated time in a simulation). The bag is
created once every expected topic has a matched publisher, with each one's offered QoS in
``metadata.yaml``; the recorder then latches ``/eely/ready`` so that the simulator
starts only when nothing can be lost. On shutdown (Ctrl-C, SIGTERM) the bag is finalised. If
the recorder is killed (SIGKILL) the chunks written so far survive (at most 0.5 s of log
time is lost) and ``eely bag recover DIR`` rebuilds a readable bag.

What it records, when the run is complete and the run's description all come from the
scenario (``scenario``, ``duration``, ``overrides``, ``controller``, as every node takes
them), so that the recorder started on its own with the shipped parameter file records
exactly what that scenario's run publishes: no reference topic the scenario has no task
for, no supervisor status without a set-based task. The launcher sets the same values
explicitly (``topics``, ``complete_at``, ``run_info``).

It ends by itself once every topic has reached the last step's stamp (``complete_at``;
``/eely/sim/status``: its final message, one step later), so a recorder that lags behind
the run loses nothing at the end; ``until_shutdown`` records until Ctrl-C instead. While
some topic has no publisher yet it says which, every few seconds.

Parameters: ``out`` (bag directory, must not exist), ``topics`` (empty: the scenario's),
``run_info`` (JSON stored in the bag for ``eely report``; empty: described from the
scenario), ``complete_at`` (-1: the scenario's last step), ``until_shutdown``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from typing import Any

from rosgraph_msgs.msg import Clock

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
    message_class,
    non_negative,
    one_of,
    qos_profile,
    qos_to_spec,
    run_nodes,
)
from eely_osf_controller import LAWS


def _topics(v: Any) -> str | None:
    if not isinstance(v, list | tuple):
        return f"must be a list of topic names, got {v!r}"
    bad = [t for t in v if t not in T.TOPIC_TYPES]
    return f"unknown topics {bad}; allowed: {', '.join(T.TOPIC_TYPES)}" if bad else None


class RecorderNode(EelyNode):
    """Raw MCAP recorder (module docstring)."""

    PARAMS = {
        "out": Param("bag", "bag directory to write (must not exist)",
                     lambda v: None if v else "must be a directory path"),
        **SCENARIO_PARAMS,
        "controller": Param("gsta", "the run's task law (for the run description)",
                            one_of(*LAWS)),
        "topics": Param([""], "topics to record ([''] or []: those the scenario's run "
                        "publishes)", lambda v: None if list(v) in ([""], [])
                        else _topics(v)),
        "run_info": Param("", "JSON run description stored in the bag ('': described from "
                          "the scenario)"),
        "ready_delay": Param(0.3, "wall seconds between all publishers matched and ready",
                             non_negative),
        "complete_at": Param(-1, "stamp [ns] of the run's last step: finish once every topic "
                             "has reached it (-1: the scenario's last step)",
                             lambda v: None if isinstance(v, int) and v >= -1
                             else f"must be an integer >= -1, got {v!r}"),
        "until_shutdown": Param(False, "record until Ctrl-C instead of ending once complete"),
    }

    def __init__(self) -> None:
        super().__init__("eely_recorder")
        scenario, _ = self.load_scenario()
        chosen = [t for t in self.p("topics") if t]
        self.topic_list = chosen or list(run_topics(scenario))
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
        self.last_of_run: dict[str, int] = {}       # per topic: the latest stamp of the run
        self.foreign: dict[str, int] = {}           # per topic: messages not of the run
        self.progress_pub = self.create_publisher(Clock, T.RECORDER_PROGRESS,
                                                  qos_profile(T.CONTROL_QOS))
        self.wall_timer(0.02, self.publish_progress)
        self.progress_msgs = RunMessages((), ())

    def publish_progress(self) -> None:
        """``/eely/recorder/progress``: every per-step topic is held up to this stamp.

        It never goes back: it counts only messages of the run (:meth:`of_run`), whose
        stamps increase per topic, whatever else is published on the recorded topics.
        """
        if self.bag is None or not all(t in self.last_of_run for t in self.step_topics):
            return
        self.progress_pub.publish(self.progress_msgs.clock(
            min(self.last_of_run[t] for t in self.step_topics)))

    def of_run(self, topic: str, stamp: int) -> bool:
        """Whether a message stamped ``stamp`` [ns] can belong to the run on ``topic``.

        On the step grid, within the run (the simulator's last status comes one step after
        the last step) and after the topic's last message of the run.
        """
        return (stamp % self.h_ns == 0 and 0 <= stamp <= self.complete_at + self.h_ns
                and stamp > self.last_of_run.get(topic, -1))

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
        self.bag.add_run_info(self.info)
        for topic, stamp, data in self.buffer:
            self.bag.write(topic, stamp, data)
        self.buffer.clear()

    def on_message(self, topic: str, data: bytes) -> None:
        """Store one serialized message at its header stamp (every message: a bag is evidence).

        Only messages of the run (:meth:`of_run`) move the progress and the completion; the
        others are kept, counted per topic and reported (throttled). A message too short to
        hold a stamp is logged at the topic's last stamp of the run.
        """
        try:
            stamp = header_stamp_ns(data)
            ours = self.of_run(topic, stamp)
        except MessageError:
            stamp, ours = self.last_of_run.get(topic, 0), False
        self.count += 1
        if self.bag is None:
            self.buffer.append((topic, stamp, bytes(data)))
        else:
            self.bag.write(topic, stamp, data)
        if not ours:
            self.foreign[topic] = self.foreign.get(topic, 0) + 1
            self.warn_every(5.0, "foreign", lambda: (
                f"{topic}: a message stamped {stamp} ns is not of this run (off the step grid, "
                f"outside the run or out of order): kept in the bag, not counted "
                f"({sum(self.foreign.values())} so far)"))
            return
        self.last_of_run[topic] = stamp
        if self.ends_run and topic in self.pending and (
                stamp > self.complete_at if topic == T.SIM_STATUS else stamp >= self.complete_at):
            self.pending.discard(topic)
            if not self.pending:
                self.finished = True
                self.get_logger().info(f"complete: every topic reached t = "
                                       f"{self.complete_at / 1e9:.3f} s ({self.count} messages)")

    def close(self) -> None:
        """Finalise the bag (summary, index, metadata.yaml) and say how the recording ended.

        ``completed`` once every topic reached the last step, else ``incomplete`` with the
        topics that did not (a launcher that knows more overwrites it afterwards).
        """
        if self.bag is None and self.buffer:
            self.open_bag()
        if self.bag is not None:
            self.bag.add_run_info({"recorder_foreign_messages": dict(sorted(self.foreign.items()))})
            if self.ends_run and not self.finished:
                self.bag.add_run_info({"status": "incomplete", "reason": (
                    f"the recording stopped before {', '.join(sorted(self.pending))} "
                    f"reached t = {self.complete_at / 1e9:.3f} s")})
            elif self.ends_run:
                self.bag.add_run_info({"status": "completed", "reason": ""})
            self.bag.close()


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point ``eely-recorder``."""
    check_kernel_cache()
    return run_nodes(lambda: [RecorderNode()], args)


if __name__ == "__main__":
    raise SystemExit(main())
