"""The reference generator node: filtered set-points, depending on time only.

With ``use_sim_time`` it produces the references of each ``/clock`` tick (one per step of
the simulator), stamped with that time, without waiting for any other node. On wall time
(a real driver, no ``/clock``) a timer of the scenario's step does the same. Publishes
``/eely/reference/head``, ``/eely/reference/joints`` and, for an equality sigma task,
``/eely/reference/sigma`` (trajectory_msgs/JointTrajectory, one point; a set-based sigma
task gets its reference from the supervisor instead).

Parameters: ``scenario``, ``overrides`` (JSON); ``use_sim_time``.
"""

from __future__ import annotations

from collections.abc import Sequence

from trajectory_msgs.msg import JointTrajectory

from eely_bringup.runner import run_config
from eely_msgs_py import topics as T
from eely_msgs_py.ros import EelyNode, Param, qos_profile, run_nodes


class ReferenceNode(EelyNode):
    """Publishes the filtered references of every scheduled task (module docstring)."""

    PARAMS = {
        "scenario": Param("III", "scenario id or YAML file"),
        "overrides": Param("{}", "JSON object of dotted scenario overrides"),
    }

    def __init__(self) -> None:
        super().__init__("eely_reference")
        objs = run_config(self.p("scenario"), self.p("overrides"))
        self.generator = objs.generator
        self.msgs = objs.messages
        self.h_ns = objs.plant.h_ns
        qos = qos_profile(T.CONTROL_QOS)
        self.pubs = {c: self.create_publisher(JointTrajectory, T.REFERENCE_TOPICS[c], qos)
                     for c in self.generator.channels}
        self.generator.step(0.0)             # load the kernels once, then start afresh
        self.generator.reset()
        self.t0_ns: int | None = None
        if self.get_parameter("use_sim_time").value:
            self.subscribe_clock(self.on_clock)
        else:
            self.create_timer(objs.plant.h, self.on_timer)
        self.announce_ready()

    def on_clock(self, stamp: int) -> None:
        """One simulator tick (a valid, increasing stamp [ns]): the references at that time."""
        self.trace("clock_recv", stamp)
        self.publish(stamp, stamp)
        self.trace("ref_pub", stamp)

    def on_timer(self) -> None:
        """Wall-clock tick (no simulator): scenario time counts from the first tick."""
        now = self.get_clock().now().nanoseconds
        if self.t0_ns is None:
            self.t0_ns = now
        self.publish(now, now - self.t0_ns)

    def publish(self, stamp_ns: int, scenario_ns: int) -> None:
        """Step the generator at scenario time and publish each channel stamped ``stamp_ns``."""
        refs = self.generator.step(scenario_ns / 1e9)
        for channel, ref in refs.items():
            topic = T.REFERENCE_TOPICS[channel]
            self.pubs[channel].publish(self.msgs.reference(topic, stamp_ns, ref.value, ref.rate,
                                                           ref.accel))


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point ``eely-reference-node``."""
    return run_nodes(lambda: [ReferenceNode()], args)


if __name__ == "__main__":
    raise SystemExit(main())
