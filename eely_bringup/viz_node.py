"""Live markers during a graph run (``ros2 run eely_bringup viz_node``).

Subscribes (reliable, as the recorder: it loses nothing) to the state topics (odometry and
joints, paired and validated as every node pairs them; only the shown stamps are decoded)
and, where the run has them, the command, the head reference and the supervisor's status;
publishes ``/eely/viz/markers`` (visualization_msgs/MarkerArray) for every ``every``-th
state: the same bytes ``eely viz`` writes into ``viz.mcap`` for that state
(:class:`eely_bringup.viz.MarkerMaker`, world_ned coordinates: no tf needed; the simulator
latches ``/robot_description``).

The states shown are those whose step index is a multiple of ``every`` (so a lost message
never shifts the choice). The markers of a stamp go out once its command (and reference
and supervisor status, if the run has them) have arrived, or, with what there is, once a
state :data:`PATIENCE` steps newer has come. It is not part of the loop: nobody waits for
it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from eely_bringup.runner import run_messages
from eely_bringup.viz import MARKERS, MarkerMaker, VizState
from eely_model import load_model
from eely_model.jit import check_kernel_cache
from eely_msgs_py import MessageError
from eely_msgs_py import topics as T
from eely_msgs_py.cdr import header_stamp_ns
from eely_msgs_py.codec import (
    StateAssembler,
    decode_command,
    decode_reference,
    decode_supervisor,
)
from eely_msgs_py.ros import (
    END_PARAMS,
    SCENARIO_PARAMS,
    EelyNode,
    Param,
    constrained,
    qos_profile,
    run_nodes,
)
from eely_msgs_py.topics import QosSpec

MARKER_QOS = QosSpec("reliable", "volatile", 50)
"""``/eely/viz/markers``: reliable, keep last 50 (a viewer that falls behind drops old ones)."""
KEEP = 1000
"""Stamps of inputs kept while waiting for their state (references may run ahead of it)."""
PATIENCE = 250
"""Steps (0.5 s of a 2 ms run) a shown state waits for its other inputs before its markers
go out with what there is: they come from other publishers, and one executor takes the
subscriptions' messages in any order."""


@constrained("an integer >= 1", (1, 2 ** 62))
def _every(v: Any) -> str | None:
    return None if isinstance(v, int) and v >= 1 else f"must be an integer >= 1, got {v!r}"


class VizNode(EelyNode):
    """The live marker publisher (module docstring)."""

    NAME = "eely_viz"

    PARAMS = {**SCENARIO_PARAMS, **END_PARAMS,
              "every": Param(25, "publish the markers of every N-th state (25: 20 Hz of a "
                             "500 Hz run)", _every)}

    def __init__(self) -> None:
        super().__init__(self.NAME)
        scenario, _ = self.load_scenario()
        model = load_model()
        sb = scenario.set_based_task
        self.maker = MarkerMaker(model, None if sb is None else sb.sigma_min)
        self.maker.markers(VizState(0, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]),
                                    np.zeros(model.n_joints)))       # loads the kernels
        self.msgs = run_messages(scenario, model.params)
        self.sigma_slot = (self.msgs.set_based.index("sigma") if "sigma" in self.msgs.set_based
                           else 0)
        self.layout = model.layout
        self.every = int(self.p("every"))
        self.step_ns = scenario.step_ns
        self.needs = {"command": True, "reference": scenario.task("head") is not None
                      and not scenario.task("head").set_based,      # type: ignore[union-attr]
                      "supervisor": sb is not None}
        self.inputs: dict[str, dict[int, Any]] = {k: {} for k in self.needs}
        self.pending: dict[int, np.ndarray] = {}
        self.count = 0
        self.published = 0
        self.incomplete = 0
        # reliable, as the recorder: a monitor that loses nothing (the publishers offer it);
        # only the shown stamps are decoded (the stamp is read from the bytes first)
        self.assembler = StateAssembler(self.msgs)
        qos = qos_profile(T.CONTROL_QOS)
        self.create_subscription(Odometry, T.ODOMETRY, lambda d: self.on_half(d, True), qos,
                                 raw=True)
        self.create_subscription(JointState, T.JOINTS, lambda d: self.on_half(d, False), qos,
                                 raw=True)
        inputs = (("command", JointState, T.ACTUATORS, self._command),
                  ("reference", JointTrajectory, T.REFERENCE_HEAD, self._reference),
                  ("supervisor", JointState, T.SUPERVISOR_STATUS, self._supervisor))
        for kind, msgtype, topic, decode in inputs:
            if self.needs[kind]:
                self.create_subscription(
                    msgtype, topic, lambda d, k=kind, f=decode: self.on_input(k, f, d), qos,
                    raw=True)
        self.pub = self.create_publisher(MarkerArray, MARKERS, qos_profile(MARKER_QOS))
        self.get_logger().info(f"publishing {MARKERS} for every {self.every}-th state")

    # -- inputs
    def shown(self, data: bytes) -> bool:
        """Whether the message's stamp is one whose markers are shown (cheap: no decoding)."""
        try:
            return (header_stamp_ns(data) // self.step_ns) % self.every == 0
        except (MessageError, ValueError, IndexError):
            return True                      # let the decoder say what is wrong with it

    def on_half(self, data: bytes, is_odometry: bool) -> None:
        """Odometry or joints (serialized): a complete valid state of a shown stamp is kept."""
        self.count += int(not is_odometry)
        if not self.shown(data):
            return
        try:
            got = self.assembler.add(data, is_odometry)
        except MessageError as exc:
            self.reject(str(exc))
            return
        if got is not None:
            self.on_state(got.stamp_ns, got.x)

    def on_state(self, stamp: int, x: np.ndarray) -> None:
        """A valid state of a shown stamp: pending until its inputs are there."""
        for old in [s for s in self.pending if s <= stamp - PATIENCE * self.step_ns]:
            self.publish(old)
        self.pending[stamp] = x
        self.try_publish(stamp)

    def _command(self, data: bytes) -> tuple[int, Any]:
        got = decode_command(self.msgs, data)
        return got.stamp_ns, got.u

    def _reference(self, data: bytes) -> tuple[int, Any]:
        got = decode_reference(self.msgs, T.REFERENCE_HEAD, data)
        return got.stamp_ns, got.value

    def _supervisor(self, data: bytes) -> tuple[int, Any]:
        got = decode_supervisor(self.msgs, data)
        return got.stamp_ns, got.tasks[self.sigma_slot].mode

    def on_input(self, kind: str, decode: Callable[[bytes], tuple[int, Any]],
                 data: bytes) -> None:
        """A command, head reference or supervisor status (serialized) of a shown stamp."""
        if not self.shown(data):
            return
        try:
            stamp, value = decode(data)
        except MessageError as exc:
            self.reject(str(exc))
            return
        table = self.inputs[kind]
        table[stamp] = value
        while len(table) > KEEP:              # drop the first kept (stamps come in order)
            del table[next(iter(table))]
        self.try_publish(stamp)

    # -- output
    def try_publish(self, stamp: int) -> None:
        """Publish the markers of ``stamp`` if its state and every needed input are there."""
        if stamp in self.pending and all(stamp in self.inputs[k]
                                         for k, need in self.needs.items() if need):
            self.publish(stamp)

    def publish(self, stamp: int) -> None:
        """Publish the markers of a pending stamp with what there is, then forget it."""
        x = self.pending.pop(stamp)
        lay = self.layout
        mode = self.inputs["supervisor"].get(stamp)
        data = self.maker.markers(VizState(
            stamp, x[lay.t_b], x[lay.p_b], x[lay.q], self.inputs["command"].get(stamp), None,
            self.inputs["reference"].get(stamp), None if mode is None else int(mode)))
        self.pub.publish(data)
        self.published += 1
        if any(stamp not in self.inputs[k] for k, need in self.needs.items() if need):
            self.incomplete += 1

    def close(self) -> None:
        """Say what was shown, then close."""
        self.get_logger().info(f"published {self.published} marker arrays for {self.count} "
                               f"states ({self.incomplete} without every input)")
        super().close()


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point ``eely-viz-node``."""
    check_kernel_cache()
    return run_nodes(lambda: [VizNode()], args)


if __name__ == "__main__":
    raise SystemExit(main())
