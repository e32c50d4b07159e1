"""The recorder node: every topic of a run, as received, into a rosbag2/MCAP bag.

Raw subscriptions: the serialized bytes are stored as they arrive (no re-serialisation),
each message logged at its own header stamp (simulated time in a simulation). The bag is
created once every expected topic has a matched publisher, with each one's offered QoS in
``metadata.yaml``; the recorder then latches ``/eely/ready`` so that the simulator
starts only when nothing can be lost. On shutdown (Ctrl-C, SIGTERM) the bag is finalised. If
the recorder is killed (SIGKILL) the chunks written so far survive (at most 0.5 s of log
time is lost) and ``eely bag recover DIR`` rebuilds a readable bag.

With ``complete_at`` (a stamp [ns], set by the launcher to the last step's) the recorder
ends by itself once every topic has reached that stamp (``/eely/sim/status``: its final
message, one step later), so a recorder that lags behind the run loses nothing at the end.

Parameters: ``out`` (bag directory, must not exist), ``topics`` (default: every topic of
the contract), ``run_info`` (JSON stored in the bag for ``eely report``), ``complete_at``
(-1: record until shutdown).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from typing import Any

from rosgraph_msgs.msg import Clock

from eely_msgs_py import topics as T
from eely_msgs_py.bag import RUN_INFO, BagWriter
from eely_msgs_py.cdr import header_stamp_ns
from eely_msgs_py.errors import MessageError
from eely_msgs_py.messages import RunMessages
from eely_msgs_py.ros import EelyNode, Param, message_class, qos_profile, qos_to_spec, run_nodes


def _topics(v: Any) -> str | None:
    bad = [t for t in v if t not in T.TOPIC_TYPES]
    return f"unknown topics {bad}; allowed: {', '.join(T.TOPIC_TYPES)}" if bad else None


class RecorderNode(EelyNode):
    """Raw MCAP recorder (module docstring)."""

    PARAMS = {
        "out": Param("bag", "bag directory to write (must not exist)",
                     lambda v: None if v else "must be a directory path"),
        "topics": Param(list(T.TOPIC_TYPES), "topics to record", _topics),
        "run_info": Param("{}", "JSON run description stored in the bag"),
        "ready_delay": Param(0.3, "wall seconds between all publishers matched and ready"),
        "complete_at": Param(-1, "stamp [ns] of the run's last step: finish once every topic "
                             "has reached it (-1: record until shutdown)",
                             lambda v: None if isinstance(v, int) and v >= -1
                             else f"must be an integer >= -1, got {v!r}"),
    }

    def __init__(self) -> None:
        super().__init__("eely_recorder")
        self.topic_list = list(self.p("topics"))
        self.step_topics = set(self.topic_list) - {T.SIM_STATUS}   # the others: on change
        self.info = json.loads(self.p("run_info") or "{}")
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
        self.complete_at = int(self.p("complete_at"))
        self.ends_run = self.complete_at >= 0
        self.pending = set(self.topic_list)         # topics that have not reached the end
        self.last_stamp: dict[str, int] = {}        # per-step topics: latest stamp held
        self.progress_pub = self.create_publisher(Clock, T.RECORDER_PROGRESS,
                                                  qos_profile(T.CONTROL_QOS))
        self.wall_timer(0.02, self.publish_progress)
        self.progress_msgs = RunMessages((), ())

    def publish_progress(self) -> None:
        """``/eely/recorder/progress``: every per-step topic is held up to this stamp."""
        if self.bag is None or len(self.last_stamp) < len(self.step_topics):
            return
        self.progress_pub.publish(self.progress_msgs.clock(min(self.last_stamp.values())))

    def check_ready(self) -> None:
        """Create the bag once every subscription is matched to a publisher; announce it."""
        if self.bag is not None:
            return
        if not all(s.get_publisher_count() >= 1 for s in self.subs.values()):
            self.matched_at = None
            return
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
            qos[t] = qos_to_spec(infos[0].qos_profile) if infos else T.TOPIC_QOS[t]
        self.bag = BagWriter(self.p("out"), {t: T.TOPIC_TYPES[t] for t in self.topic_list}, qos)
        self.bag.add_run_info(self.info)
        for topic, stamp, data in self.buffer:
            self.bag.write(topic, stamp, data)
        self.buffer.clear()

    def on_message(self, topic: str, data: bytes) -> None:
        """Store one serialized message at its header stamp."""
        try:
            stamp = header_stamp_ns(data)
        except MessageError as exc:
            self.reject(f"{topic}: {exc}")
            return
        self.count += 1
        if topic in self.step_topics:
            self.last_stamp[topic] = stamp
        if self.bag is None:
            self.buffer.append((topic, stamp, bytes(data)))
        else:
            self.bag.write(topic, stamp, data)
        if self.ends_run and topic in self.pending and (
                stamp > self.complete_at if topic == T.SIM_STATUS else stamp >= self.complete_at):
            self.pending.discard(topic)
            if not self.pending:
                self.finished = True
                self.get_logger().info(f"complete: every topic reached t = "
                                       f"{self.complete_at / 1e9:.3f} s ({self.count} messages)")

    def close(self) -> None:
        """Finalise the bag (summary, index, metadata.yaml)."""
        if self.bag is None and self.buffer:
            self.open_bag()
        if self.bag is not None:
            self.bag.set_custom_data({RUN_INFO: json.dumps(self.info)})
            self.bag.close()


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point ``eely-recorder``."""
    return run_nodes(lambda: [RecorderNode()], args)


if __name__ == "__main__":
    raise SystemExit(main())
