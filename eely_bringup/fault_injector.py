"""A hostile node for robustness tests: malformed traffic on a run's topics.

``python -m eely_bringup.fault_injector [--rate N] [--duration S]`` (with the run's
``ROS_DOMAIN_ID``; loopback only) joins the run's domain as the node ``eely_fault_injector``,
watches ``/eely/state/joints`` to learn each step's stamp and, at ``--rate`` messages a
second spread over the input topics, publishes what a careless or hostile node could:
commands with the awaited stamp but NaN, Inf, wrong lengths (14 and 20 000 values), unknown
or repeated names, 1e12 and -1e300 magnitudes or a 1000-character frame id; joint states and
odometry with NaN, 7 values, a zero quaternion or the frame ``map``; references with NaN; a
supervisor status with mode 3; a ``/clock`` of 0. Every one of them must be rejected by the
nodes (field named), kept by the recorder, skipped and counted by the analysis; the
injector is itself a foreign publisher the simulator notices.

It is a tool of the robustness tests and of ``bench/flood_rtf.py``, not part of a run.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from eely_msgs_py import topics as T
from eely_msgs_py.cdr import header_stamp_ns
from eely_msgs_py.ros import qos_profile

THRUSTERS = tuple(f"thruster{i}" for i in range(1, 8))
JOINTS = tuple(f"joint{i}" for i in range(1, 9))
NAN, INF = math.nan, math.inf


def _stamp(msg: Any, stamp_ns: int) -> Any:
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return msg


def _command(stamp: int, effort: Sequence[float], names: Sequence[str] = THRUSTERS + JOINTS,
             frame: str = "") -> JointState:
    msg = _stamp(JointState(), stamp)
    msg.header.frame_id = frame
    msg.name = list(names)
    msg.effort = [float(v) for v in effort]
    return msg


def _joints(stamp: int, q: Sequence[float], n: int = 8) -> JointState:
    msg = _stamp(JointState(), stamp)
    msg.name = list(JOINTS[:n])
    msg.position = [float(v) for v in q]
    msg.velocity = [0.0] * len(q)
    msg.effort = [0.0] * len(q)
    return msg


def _odometry(stamp: int, w: float = 1.0, frame: str = T.WORLD_FRAME,
              x: float = 0.0) -> Odometry:
    msg = _stamp(Odometry(), stamp)
    msg.header.frame_id = frame
    msg.child_frame_id = T.BASE_FRAME
    msg.pose.pose.orientation.w = w
    msg.pose.pose.position.x = x
    return msg


def _reference(stamp: int) -> JointTrajectory:
    msg = _stamp(JointTrajectory(), stamp)
    msg.header.frame_id = T.WORLD_FRAME
    msg.joint_names = list(T.HEAD_REFERENCE_NAMES)
    msg.points = [JointTrajectoryPoint(positions=[NAN] * 6, velocities=[0.0] * 6,
                                       accelerations=[0.0] * 6)]
    return msg


def _supervisor(stamp: int) -> JointState:
    msg = _stamp(JointState(), stamp)
    msg.name = list(T.SUPERVISOR_NAMES)
    msg.position = [3.0, 0.1, 0.1, 0.0, 0.1, 0.0, 0.0]
    return msg


def _clock(_stamp_ns: int) -> Clock:
    return Clock()                                    # a /clock of 0


MALFORMED: list[tuple[str, type, Callable[[int], Any]]] = [
    (T.ACTUATORS, JointState, lambda s: _command(s, [NAN] + [0.0] * 14)),
    (T.ACTUATORS, JointState, lambda s: _command(s, [0.0] * 14 + [INF])),
    (T.ACTUATORS, JointState, lambda s: _command(s, [0.0] * 14)),
    (T.ACTUATORS, JointState, lambda s: _command(s, [0.0] * 20_000)),
    (T.ACTUATORS, JointState, lambda s: _command(s, [0.0] * 15, ("thruster0",) + THRUSTERS[1:]
                                                 + JOINTS)),
    (T.ACTUATORS, JointState, lambda s: _command(s, [0.0] * 15, THRUSTERS[:1] * 2
                                                 + THRUSTERS[2:] + JOINTS)),
    (T.ACTUATORS, JointState, lambda s: _command(s, [1e12] + [0.0] * 14)),
    (T.ACTUATORS, JointState, lambda s: _command(s, [0.0] * 7 + [-1e300] + [0.0] * 7)),
    (T.ACTUATORS, JointState, lambda s: _command(s, [0.0] * 15, frame="f" * 1000)),
    (T.JOINTS, JointState, lambda s: _joints(s, [NAN] + [0.0] * 7)),
    (T.JOINTS, JointState, lambda s: _joints(s, [0.0] * 7, n=7)),
    (T.ODOMETRY, Odometry, lambda s: _odometry(s, w=0.0)),
    (T.ODOMETRY, Odometry, lambda s: _odometry(s, frame="map")),
    (T.ODOMETRY, Odometry, lambda s: _odometry(s, x=NAN)),
    (T.REFERENCE_HEAD, JointTrajectory, _reference),
    (T.SUPERVISOR_STATUS, JointState, _supervisor),
    (T.CLOCK, Clock, _clock),
]
"""(topic, type, stamp -> malformed message) of every kind the injector sends, in turn."""


def run(rate: float, duration: float, args: Sequence[str] | None = None) -> int:
    """Publish malformed messages at ``rate`` a second for ``duration`` wall seconds.

    Returns the number of messages published.
    """
    import rclpy

    rclpy.init(args=list(args) if args is not None else None)
    sent = 0
    try:
        node = rclpy.create_node("eely_fault_injector")
        qos = qos_profile(T.CONTROL_QOS)
        pubs: dict[str, Any] = {topic: node.create_publisher(cls, topic, qos)
                                for topic, cls, _ in MALFORMED}
        latest = [0]

        def on_joints(data: bytes) -> None:
            try:
                latest[0] = max(latest[0], header_stamp_ns(data))
            except ValueError:
                pass

        node.create_subscription(JointState, T.JOINTS, on_joints, qos_profile(T.LOOP_SUB_QOS),
                                 raw=True)
        period = 0.01
        per_tick = max(1, round(rate * period))
        end = time.monotonic() + duration
        k = 0
        next_t = time.monotonic()
        while time.monotonic() < end and rclpy.ok():
            rclpy.spin_once(node, timeout_sec=max(0.0, next_t - time.monotonic()))
            if time.monotonic() < next_t:
                continue
            next_t += period
            for _ in range(per_tick):
                topic, _, make = MALFORMED[k % len(MALFORMED)]
                pubs[topic].publish(make(latest[0]))       # at the awaited step's stamp
                k += 1
                sent += 1
        node.destroy_node()
    except KeyboardInterrupt:
        pass
    finally:
        rclpy.try_shutdown()
    return sent


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m eely_bringup.fault_injector``; prints how many messages it sent."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=850.0, help="messages per second")
    parser.add_argument("--duration", type=float, default=60.0, help="wall seconds")
    args, ros = parser.parse_known_args(argv)
    if not (0 < args.rate <= 100_000 and 0 < args.duration <= 86_400):
        parser.error("--rate must be in (0, 100000] and --duration in (0, 86400]")
    sent = run(args.rate, args.duration, ros)
    import sys

    sys.stdout.write(f"eely_fault_injector: sent {sent} malformed messages\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
