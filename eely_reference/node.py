"""The reference generator node: filtered set-points, depending on time only.

With ``use_sim_time`` it answers each ``/clock`` tick with what
:class:`~eely_reference.loop.ReferenceTicker` gives for it (the object the in-process
runner drives too): the references of the tick and of the steps up to ``lead`` later
(tick k brings those of step k + lead; the first tick those of steps 0..lead), stamped
with their step, without waiting for any other node. The controller then has them before
it needs them, and the generator is off the loop's critical path. None is published past
the scenario's last step. On wall time (a real driver, no ``/clock``) each state
(``/eely/state/joints``) is the tick instead, its stamp counted from the first state's
(the driver's clock may count from anywhere) and put on the step grid: the references go
out stamped on the driver's clock, ``lead`` steps ahead of the state that brought them.
Publishes ``/eely/reference/head``, ``/eely/reference/joints`` and, for an equality sigma
task, ``/eely/reference/sigma`` (trajectory_msgs/JointTrajectory, one point; a set-based
sigma task gets its reference from the supervisor instead).

Parameters: ``scenario``, ``duration``, ``overrides`` (the node builds only the
generator), ``lead`` (steps); ``use_sim_time``.
"""

from __future__ import annotations

from collections.abc import Sequence

from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from eely_model import load_model, load_parameters
from eely_model.jit import check_kernel_cache
from eely_model.scenario import initial_state
from eely_msgs_py import MessageError, RunMessages
from eely_msgs_py import topics as T
from eely_msgs_py.cdr import header_stamp_ns
from eely_msgs_py.ros import (
    END_PARAMS,
    SCENARIO_PARAMS,
    EelyNode,
    Param,
    constrained,
    qos_profile,
    run_nodes,
)
from eely_reference.filter import FilterOutput
from eely_reference.generator import ReferenceGenerator
from eely_reference.loop import MAX_LEAD, ReferenceTicker


class ReferenceNode(EelyNode):
    """The reference generator: each scheduled task's filtered references (`ReferenceTicker`)."""

    NAME = "eely_reference"

    PARAMS = {
        **SCENARIO_PARAMS,
        **END_PARAMS,
        "lead": Param(1, "publish each reference this many steps ahead of the tick (the /clock "
                      "tick, or the driver's state on wall time)",
                      constrained(f"an integer in [0, {MAX_LEAD}]", (0, MAX_LEAD))(
                          lambda v: None if isinstance(v, int) and not isinstance(v, bool)
                          and 0 <= v <= MAX_LEAD
                          else f"must be an integer in [0, {MAX_LEAD}], got {v!r}")),
    }

    def __init__(self) -> None:
        super().__init__(self.NAME)
        scenario, _ = self.load_scenario()
        sigma0 = None
        if "sigma" in scenario.scheduled_kinds:     # an equality sigma task starts at sigma_0
            model = load_model()
            sigma0 = model.index_and_gradient(
                initial_state(model, scenario)[model.layout.q])[0]
        generator = ReferenceGenerator.from_scenario(scenario, sigma0)
        params = load_parameters()
        self.msgs = RunMessages([j.name for j in params.joints],
                                [t.name for t in params.thrusters])
        self.ticker = ReferenceTicker.from_scenario(scenario, generator, int(self.p("lead")))
        qos = qos_profile(T.CONTROL_QOS)
        self.pubs = {c: self.create_publisher(JointTrajectory, T.REFERENCE_TOPICS[c], qos)
                     for c in generator.channels}
        self.loading_kernels(lambda: generator.step(0.0))   # then start afresh
        self.ticker.reset()
        self.t0_ns: int | None = None
        inputs = []
        if self.get_parameter("use_sim_time").value:
            inputs.append(self.subscribe_clock(self.on_clock, repeats=True))
            self.watch_publishers({T.CLOCK: ("eely_sim",)})
        else:                                # the driver's states are the ticks
            inputs.append(self.create_subscription(JointState, T.JOINTS, self.on_state,
                                                   qos_profile(T.LOOP_SUB_QOS), raw=True))
        self.announce_when_connected(inputs, list(self.pubs.values()))

    def on_clock(self, stamp: int) -> None:
        """One simulator tick (a valid, increasing stamp [ns]): the references it brings."""
        self.trace("clock_recv", stamp)
        for st, refs in self.ticker.tick(stamp):
            self.publish(st, refs)
            self.trace("ref_pub", st)

    def on_state(self, data: bytes) -> None:
        """A driver's state (serialized): the tick of its stamp, from the first state's on."""
        try:
            stamp = header_stamp_ns(data)
        except MessageError as exc:
            self.reject(f"{T.JOINTS}: {exc}")
            return
        if self.t0_ns is None:
            self.t0_ns = stamp
        h_ns = self.ticker.h_ns
        k = (stamp - self.t0_ns + h_ns // 2) // h_ns
        if k < 0:
            return                           # before the first state: nothing to bring
        for st, refs in self.ticker.tick(k * h_ns):
            self.publish(self.t0_ns + st, refs)

    def publish(self, stamp_ns: int, refs: dict[str, FilterOutput]) -> None:
        """Publish each channel's reference stamped ``stamp_ns``."""
        for channel, ref in refs.items():
            topic = T.REFERENCE_TOPICS[channel]
            self.pubs[channel].publish(self.msgs.reference(topic, stamp_ns, ref.value, ref.rate,
                                                           ref.accel))


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point ``eely-reference-node``."""
    check_kernel_cache()
    return run_nodes(lambda: [ReferenceNode()], args)


if __name__ == "__main__":
    raise SystemExit(main())
