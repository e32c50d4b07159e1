"""Replay a recorded bag on its original topics with its original timing.

Every selected message is published again as recorded (serialized bytes), at its log time
divided by ``rate`` after the start, ``/clock`` included, so that nodes on
``use_sim_time`` follow the recorded time.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import rclpy
from rclpy.node import Node

from eely_msgs_py import topics as T
from eely_msgs_py.bag import read_messages
from eely_msgs_py.errors import BagError
from eely_msgs_py.ros import announced_nodes, message_class, qos_profile


def bag_topics(path: str | Path) -> dict[str, str]:
    """Topic -> type of a bag (from its ``metadata.yaml``)."""
    import yaml

    meta = Path(path) / "metadata.yaml"
    if not meta.exists():
        raise BagError(f"{path}: no metadata.yaml (an unfinished bag? try `eely bag recover`)")
    doc = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
    return {t["topic_metadata"]["name"]: t["topic_metadata"]["type"]
            for t in doc["topics_with_message_count"]}


def replay(path: str | Path, rate: float = 1.0, topics: Sequence[str] | None = None,
           wait_for_subscribers: int = 0, wait_timeout: float = 30.0,
           args: Sequence[str] | None = None, wait_for_nodes: Sequence[str] = ()) -> int:
    """Publish a bag again; returns the number of messages published.

    ``wait_for_subscribers`` counts our publishers' matched subscriptions; the loop nodes
    subscribe best effort, and a best-effort reader takes samples only once it has matched
    the writer too, so ``wait_for_nodes`` also waits until those nodes have announced
    themselves on ``/eely/ready`` (which they do once each of their inputs is matched).
    """
    if not rate > 0:
        raise BagError(f"rate: must be in (0, inf), got {rate}")
    path = Path(path)
    bag = path / "bag" if (path / "bag").is_dir() else path
    available = bag_topics(bag)
    chosen = list(available) if not topics else list(topics)
    unknown = [t for t in chosen if t not in available]
    if unknown:
        raise BagError(f"topics: {unknown} not in the bag; it has {', '.join(available)}")
    rclpy.init(args=list(args) if args is not None else None)
    count = 0
    try:
        node = Node("eely_replayer")
        pubs: dict[str, Any] = {t: node.create_publisher(message_class(available[t]), t,
                                         qos_profile(T.TOPIC_QOS.get(t, T.CONTROL_QOS)))
                for t in chosen}
        deadline = time.monotonic() + wait_timeout
        # matched subscriptions of our own publishers (DDS-level matching, not just the
        # graph), so that nothing published at the start is lost
        while time.monotonic() < deadline and not (all(
                pubs[t].get_subscription_count() >= wait_for_subscribers for t in chosen
                if t != T.CLOCK) and set(wait_for_nodes) <= announced_nodes(node)):
            rclpy.spin_once(node, timeout_sec=0.05)
        time.sleep(0.5 if wait_for_subscribers or wait_for_nodes else 0.0)
        t0_log: int | None = None
        t0_wall = time.monotonic()
        for topic, log_ns, data in read_messages(bag, set(chosen)):
            if t0_log is None:
                t0_log = log_ns
            target = t0_wall + (log_ns - t0_log) / 1e9 / rate
            delay = target - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            pubs[topic].publish(bytes(data))
            count += 1
        time.sleep(0.2)
        node.destroy_node()
    except KeyboardInterrupt:
        pass
    finally:
        rclpy.try_shutdown()
    return count
