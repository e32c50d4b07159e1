"""The OSF controller node and the set-based supervisor node.

Controller (``eely_controller``): subscribes the state topics, the references of its tasks
and (with a set-based task) the supervisor status; publishes ``/eely/cmd/actuators``
(stamped with the state it answers) and ``/eely/controller/status``. With ``lockstep``
(simulation) it computes step k once every input stamped k has arrived; without (a real
driver on wall time) it answers each state with the latest references, and when no state
has arrived for ``state_timeout`` seconds it commands zero and says so.

Supervisor (``eely_supervisor``): from each joint state (sigma depends on the joint angles
alone, and ``J_sigma = [0, d sigma/dq]``, so the base odometry is not needed), sigma and
sigma_dot with its own model; publishes the mode and the filtered sigma reference in one
message per step (``/eely/supervisor/status``), the controller's only input from it.

Both validate every input (NaN/Inf, lengths, names, frames, magnitudes, stamps) and keep
running on a bad message with a throttled warning.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from eely_bringup.runner import run_config
from eely_msgs_py import MessageError
from eely_msgs_py import topics as T
from eely_msgs_py.cdr import header_stamp_ns
from eely_msgs_py.messages import RunMessages
from eely_msgs_py.ros import EelyNode, Param, one_of, positive, qos_profile, run_nodes
from eely_msgs_py.validation import (
    StampGuard,
    joints_from_cdr,
    joints_from_msg,
    state_from_cdr,
    state_from_msgs,
    supervisor_from_cdr,
    supervisor_from_msg,
    trajectory_from_cdr,
    trajectory_from_msg,
)
from eely_osf_controller.supervisor import MODE_ACTIVE, index_rate
from eely_reference.filter import FilterOutput

REFERENCE_TOPICS = T.REFERENCE_TOPICS
COMMON = {
    "scenario": Param("III", "scenario id or YAML file"),
    "overrides": Param("{}", "JSON object of dotted scenario (and gains.) overrides"),
    "controller": Param("gsta", "task law: pid, sta or gsta",
                        lambda v: None if v in ("pid", "sta", "gsta")
                        else f"must be one of pid, sta, gsta, got {v!r}"),
    "gains_file": Param("", "gains YAML merged over the defaults ('' for none)"),
    "sim_clock": Param("state", "with use_sim_time, what drives the node's clock: the stamps "
                       "of the states it answers ('state'; in lockstep they are the /clock "
                       "ticks, one delivery less per step) or /clock itself ('clock')",
                       one_of("state", "clock")),
}


class StatePairer:
    """Pairs odometry and joint-state messages of the same stamp into a validated state.

    Messages arrive serialized (raw subscriptions). Those in the run's own layout take a
    fast path (:func:`~eely_msgs_py.validation.state_from_cdr`); any other layout (a driver
    that orders names differently, say) is decoded field by field and validated the same.
    With ``drive_clock`` the stamp of each valid state sets the node's simulated time.
    """

    def __init__(self, node: EelyNode, msgs: RunMessages,
                 on_state: Callable[[int, np.ndarray], None], drive_clock: bool = False) -> None:
        self.node = node
        self.drive_clock = drive_clock
        self.msgs = msgs
        self.joint_names = msgs.joint_names
        self.odom: dict[int, bytes] = {}
        self.joints: dict[int, bytes] = {}
        self.guard = StampGuard("/eely/state")
        self.on_state = on_state
        qos = qos_profile(T.LOOP_SUB_QOS)
        self.subscriptions = [
            node.create_subscription(Odometry, T.ODOMETRY, lambda d: self.receive(d, True),
                                     qos, raw=True),
            node.create_subscription(JointState, T.JOINTS, lambda d: self.receive(d, False),
                                     qos, raw=True)]

    def receive(self, data: bytes, is_odom: bool) -> None:
        """One serialized half of a state; hands complete, valid states to ``on_state``."""
        got = self.add(data, is_odom)
        if got is not None:
            self.node.trace("state_recv", got[0])
            if self.drive_clock:
                self.node.set_sim_time(got[0])
            self.on_state(*got)

    def add(self, data: bytes, is_odom: bool) -> tuple[int, np.ndarray] | None:
        """Store a message; return ``(stamp, x)`` once both halves of a stamp are there."""
        try:
            stamp = header_stamp_ns(data)
        except MessageError as exc:
            self.node.reject(str(exc))
            return None
        mine, other = (self.odom, self.joints) if is_odom else (self.joints, self.odom)
        partner = other.pop(stamp, None)
        if partner is None:
            mine[stamp] = data
            for old in [s for s in mine if s < stamp - 1_000_000_000]:
                del mine[old]                     # a half never matched: drop after 1 s
            return None
        odom, joints = (data, partner) if is_odom else (partner, data)
        try:
            got = state_from_cdr(self.msgs, odom, joints)
            if got is None:
                got = state_from_msgs(deserialize_message(odom, Odometry),
                                      deserialize_message(joints, JointState),
                                      self.joint_names)
            self.guard.check(got[0])
        except MessageError as exc:
            self.node.reject(str(exc))
            return None
        except Exception as exc:  # noqa: BLE001 - undecodable bytes must not kill the node
            self.node.reject(f"/eely/state: cannot decode ({exc})")
            return None
        return got


class ControllerNode(EelyNode):
    """Operational-space controller node (module docstring)."""

    PARAMS = {
        **COMMON,
        "lockstep": Param(True, "wait for every input of a stamp (simulation); false: answer "
                          "each state with the latest references (real driver)"),
        "state_timeout": Param(0.2, "wall seconds without a state before commanding zero",
                               positive),
    }

    def __init__(self) -> None:
        super().__init__("eely_controller")
        objs = run_config(self.p("scenario"), self.p("overrides"), self.p("controller"),
                          self.p("gains_file"))
        self.ctrl = objs.controller
        self.msgs = objs.messages
        self.specs = objs.task_specs
        self.sigma_idx = next((i for i, t in enumerate(self.specs) if t.set_based), None)
        model = self.ctrl.model
        self.n_u = model.n_inputs
        self.lockstep = bool(self.p("lockstep"))
        self.warm_up(objs.plant.x0)
        qos = qos_profile(T.CONTROL_QOS)
        self.pairer = StatePairer(self, self.msgs, self.on_state, self.p("sim_clock") == "state"
                                  and self.take_over_sim_time())
        self.ref_names = {"head": T.HEAD_REFERENCE_NAMES, "joints": model.joint_names,
                          "sigma": ("sigma",)}
        self.refs: dict[str, dict[int, FilterOutput]] = {}
        sub_qos = qos_profile(T.LOOP_SUB_QOS)
        inputs = list(self.pairer.subscriptions)
        for spec in self.specs:
            if spec.set_based:
                continue
            self.refs[spec.kind] = {}
            inputs.append(self.create_subscription(
                JointTrajectory, REFERENCE_TOPICS[spec.kind],
                lambda m, k=spec.kind: self.on_reference(m, k), sub_qos, raw=True))
        if self.sigma_idx is not None:        # mode and reference: one message per step
            self.refs["sigma"] = {}
            inputs.append(self.create_subscription(JointState, T.SUPERVISOR_STATUS,
                                                   self.on_supervisor, sub_qos, raw=True))
        self.states: dict[int, tuple[np.ndarray, Any]] = {}
        self.cmd_pub = self.create_publisher(JointState, T.ACTUATORS, qos)
        self.status_pub = self.create_publisher(JointState, T.CONTROLLER_STATUS, qos)
        self.last_state_wall = time.monotonic()
        self.last_stamp = 0
        self.stale = False
        self.modes: dict[int, int] = {}
        if not self.lockstep:
            self.wall_timer(0.05, self.watchdog)
        self.announce_when_connected(inputs, [self.cmd_pub, self.status_pub])

    def warm_up(self, x0: np.ndarray) -> None:
        """One step on the initial state (loads every kernel), then a reset controller."""
        n_q = self.ctrl.n_q
        sizes = {"head": 6, "joints": n_q, "sigma": 1}
        refs = {s.kind: FilterOutput(np.zeros(sizes[s.kind]), np.zeros(sizes[s.kind]),
                                     np.zeros(sizes[s.kind])) for s in self.specs}
        self.ctrl.step(0, x0, refs, None, self.ctrl.evaluate(x0))
        self.ctrl.reset()

    # -- inputs
    def on_state(self, stamp: int, x: np.ndarray) -> None:
        """A valid state: evaluate the model now, compute once the other inputs are there.

        The evaluation needs the state alone, so it runs while the supervisor decides.
        """
        self.last_state_wall = time.monotonic()
        if self.stale:
            self.stale = False
            self.get_logger().info("state is fresh again: control resumed")
        t = stamp / 1e9
        try:
            ev = self.ctrl.evaluate(x, t)
        except Exception as exc:  # noqa: BLE001 - a bad state must not kill the node
            self.reject(f"model evaluation at t = {t:.3f} s failed: {exc}")
            return
        self.states[stamp] = (x, ev)
        self.try_compute(stamp)

    def on_reference(self, data: bytes, kind: str) -> None:
        """A reference of one task (serialized)."""
        topic = REFERENCE_TOPICS[kind]
        try:
            got = trajectory_from_cdr(self.msgs, topic, data)
            if got is None:
                got = trajectory_from_msg(deserialize_message(data, JointTrajectory), topic,
                                          self.ref_names[kind])
            stamp, v, r, a = got
        except Exception as exc:  # noqa: BLE001 - a bad message never kills the node
            self.reject(str(exc))
            return
        self.trace(f"ref_recv_{kind}", stamp)
        self.refs[kind][stamp] = FilterOutput(v, r, a)
        self.try_compute(stamp)

    def on_supervisor(self, data: bytes) -> None:
        """The supervisor's mode and sigma reference for a stamp (serialized)."""
        try:
            got = supervisor_from_cdr(self.msgs, data)
            if got is None:
                got = supervisor_from_msg(deserialize_message(data, JointState))
        except Exception as exc:  # noqa: BLE001 - a bad message never kills the node
            self.reject(str(exc))
            return
        stamp = got.stamp_ns
        self.trace("sup_recv", stamp)
        self.modes[stamp] = got.mode
        self.refs["sigma"][stamp] = FilterOutput(*got.reference)
        self.try_compute(stamp)

    # -- compute
    def _latest(self, table: dict[int, Any], stamp: int) -> Any:
        if stamp in table:
            return table[stamp]
        if self.lockstep or not table:
            return None
        return table[max(table)]

    def try_compute(self, stamp: int) -> None:
        """Compute the command of ``stamp`` if every input is there."""
        got = self.states.get(stamp)
        if got is None:
            if self.lockstep or not self.states:
                return
            stamp = max(self.states)
            got = self.states[stamp]
        x, ev = got
        refs = {}
        for kind, table in self.refs.items():
            ref = self._latest(table, stamp)
            if ref is None:
                return
            refs[kind] = ref
        active = None
        if self.sigma_idx is not None:
            mode = self._latest(self.modes, stamp)
            if mode is None:
                return
            active = [True] * len(self.specs)
            active[self.sigma_idx] = mode == MODE_ACTIVE
        t = stamp / 1e9
        try:
            out = self.ctrl.step(stamp, x, refs, active, ev, t=t)
        except Exception as exc:  # noqa: BLE001 - a bad step must not kill the node
            self.reject(f"control step at t = {t:.3f} s failed: {exc}")
            self._forget(stamp)
            return
        self.cmd_pub.publish(self.msgs.actuators(stamp, out.u))
        self.trace("cmd_pub", stamp)
        self.status_pub.publish(self.msgs.controller(stamp, out.e, out.e_dot, out.sigma,
                                                     out.sigma_dot))
        self.last_stamp = stamp
        self._forget(stamp)

    def _forget(self, stamp: int) -> None:
        """Drop inputs up to ``stamp`` (wall mode keeps the newest reference and mode)."""
        for s in [s for s in self.states if s <= stamp]:
            del self.states[s]
        tables: list[dict[int, Any]] = [self.modes, *self.refs.values()]
        for table in tables:
            keep = None if self.lockstep or not table else max(table)
            for s in [s for s in table if s <= stamp and s != keep]:
                del table[s]

    def watchdog(self) -> None:
        """Wall mode: command zero while the state is stale."""
        if time.monotonic() - self.last_state_wall <= float(self.p("state_timeout")):
            return
        if not self.stale:
            self.stale = True
            self.get_logger().warning(
                f"state stale: none for more than {self.p('state_timeout')} s; commanding zero")
        now = self.get_clock().now().nanoseconds
        self.cmd_pub.publish(self.msgs.actuators(now, np.zeros(self.n_u)))


class SupervisorNode(EelyNode):
    """Set-based actuation-index supervisor node (module docstring)."""

    PARAMS = dict(COMMON)

    def __init__(self) -> None:
        super().__init__("eely_supervisor")
        objs = run_config(self.p("scenario"), self.p("overrides"), self.p("controller"),
                          self.p("gains_file"))
        if objs.supervisor is None:
            raise MessageError("scenario: has no set-based task, so no supervisor is needed")
        self.sup = objs.supervisor
        self.model = objs.controller.model
        self.msgs = objs.messages
        self.n_q = self.model.n_joints
        self.first = True
        self.drive_clock = self.p("sim_clock") == "state" and self.take_over_sim_time()
        self.guard = StampGuard(T.JOINTS)
        joints = self.create_subscription(JointState, T.JOINTS, self.on_joints,
                                          qos_profile(T.LOOP_SUB_QOS), raw=True)
        self.status_pub = self.create_publisher(JointState, T.SUPERVISOR_STATUS,
                                                qos_profile(T.CONTROL_QOS))
        self.sup.step(self.model.index_and_gradient(objs.plant.x0[7:7 + self.n_q])[0], 0.0)
        self.sup.reset()                     # the kernels are loaded; start afresh
        self.announce_when_connected([joints], [self.status_pub])

    def on_joints(self, data: bytes) -> None:
        """A joint state (serialized): validated, then the step's mode and reference."""
        try:
            got = joints_from_cdr(self.msgs, data)
            if got is None:
                got = joints_from_msg(deserialize_message(data, JointState),
                                      self.msgs.joint_names)
            stamp, q, qd = got
            self.guard.check(stamp)
        except MessageError as exc:
            self.reject(str(exc))
            return
        except Exception as exc:  # noqa: BLE001 - undecodable bytes must not kill the node
            self.reject(f"{T.JOINTS}: cannot decode ({exc})")
            return
        self.trace("state_recv", stamp)
        if self.drive_clock:
            self.set_sim_time(stamp)
        sigma, grad = self.model.index_and_gradient(q)
        if self.first:                       # the filter starts at the first measured sigma
            self.sup.reset(sigma)
            self.first = False
        so = self.sup.step(sigma, index_rate(grad, qd))
        self.status_pub.publish(self.msgs.supervisor(stamp, so.mode, so.setpoint, so.sigma,
                                                     so.sigma_dot, so.reference))
        self.trace("sup_pub", stamp)


def controller_main(args: Sequence[str] | None = None) -> int:
    """Console entry point ``eely-controller-node``."""
    return run_nodes(lambda: [ControllerNode()], args)


def supervisor_main(args: Sequence[str] | None = None) -> int:
    """Console entry point ``eely-supervisor-node``."""
    return run_nodes(lambda: [SupervisorNode()], args)
