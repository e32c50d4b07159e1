"""The reference generator node: filtered set-points, depending on time only.

With ``use_sim_time`` it produces the references of each ``/clock`` tick (one per step of
the simulator), stamped with that time, without waiting for any other node. Since they
depend on time alone, it publishes them ``lead`` steps ahead (tick k brings the references
of step k + lead; the first tick those of steps 0..lead): the controller then has them
before it needs them, and the generator is off the loop's critical path. None is
published past the scenario's last step. On wall time
(a real driver, no ``/clock``) a timer of the scenario's step does the same. Publishes
``/eely/reference/head``, ``/eely/reference/joints`` and, for an equality sigma task,
``/eely/reference/sigma`` (trajectory_msgs/JointTrajectory, one point; a set-based sigma
task gets its reference from the supervisor instead).

Parameters: ``scenario``, ``overrides`` (JSON), ``lead`` (steps, simulated time only);
``use_sim_time``.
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
        "lead": Param(1, "simulated time: publish each reference this many steps ahead",
                      lambda v: None if isinstance(v, int) and not isinstance(v, bool)
                      and 0 <= v <= 1000 else f"must be an integer in [0, 1000], got {v!r}"),
    }

    def __init__(self) -> None:
        super().__init__("eely_reference")
        objs = run_config(self.p("scenario"), self.p("overrides"))
        self.generator = objs.generator
        self.msgs = objs.messages
        self.h_ns = objs.plant.h_ns
        self.end_ns = objs.scenario.steps * self.h_ns       # no reference from here on
        self.lead = int(self.p("lead"))
        self.next_ns: int | None = None                     # the next stamp to publish
        qos = qos_profile(T.CONTROL_QOS)
        self.pubs = {c: self.create_publisher(JointTrajectory, T.REFERENCE_TOPICS[c], qos)
                     for c in self.generator.channels}
        self.generator.step(0.0)             # load the kernels once, then start afresh
        self.generator.reset()
        self.t0_ns: int | None = None
        inputs = []
        if self.get_parameter("use_sim_time").value:
            inputs.append(self.subscribe_clock(self.on_clock))
        else:
            self.create_timer(objs.plant.h, self.on_timer)
        self.announce_when_connected(inputs, list(self.pubs.values()))

    def on_clock(self, stamp: int) -> None:
        """One simulator tick (a valid, increasing stamp [ns]): the references it brings.

        Those of the tick itself and of the steps up to ``lead`` later (within the
        scenario) that are not out yet.
        """
        self.trace("clock_recv", stamp)
        upto = max(stamp, min(stamp + self.lead * self.h_ns, self.end_ns - self.h_ns))
        nxt = stamp if self.next_ns is None else max(self.next_ns, stamp)
        while nxt <= upto:
            self.publish(nxt, nxt)
            self.trace("ref_pub", nxt)
            nxt += self.h_ns
        self.next_ns = nxt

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
