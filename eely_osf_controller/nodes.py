"""The OSF controller node and the set-based supervisor node.

Controller (``eely_controller``): subscribes the state topics, the references of its tasks
and (with a set-based task) the supervisor status; publishes ``/eely/cmd/actuators``
(stamped with the state it answers) and ``/eely/controller/status``. Its inputs are paired
by :class:`~eely_osf_controller.loop.InputSync`: with ``lockstep`` (simulation) it computes
step k once every input stamped k has arrived; without (a real driver on wall time) it
answers each state at once with the latest references and supervisor decision, its scenario
time counted from the first state's stamp, and when no state has arrived for
``state_timeout`` seconds it commands zero and says so.

Estimator (``eely_estimator``, a run with ``estimation`` on; SPEC 15): from the state
topics (what the sensors give) and each command, the state estimate
(:class:`~eely_osf_controller.estimation.StateEstimator`) on ``/eely/estimate/odometry`` and
``/eely/estimate/joints``, stamped with the state it estimates; the controller and the
supervisor then take those instead of the state topics. The estimate of step k needs the
command of step k - 1 (the prediction's): it waits for it, and for a command the contract
rejects it applies the simulator's ``timeout_policy`` (``hold``: the last valid command).

Supervisor (``eely_supervisor``): from each joint state (sigma depends on the joint angles
alone, and ``J_sigma = [0, d sigma/dq]``, so the base odometry is not needed), the mode
and the filtered sigma reference (:class:`~eely_osf_controller.loop.SupervisorLoop`), in
one message per step (``/eely/supervisor/status``), the controller's only input from it.

Both build only their own core from the scenario, decode every input with the contract's
one decoder per message kind (NaN/Inf, lengths, names, frames, magnitudes, stamps) and
keep running on a bad message with a throttled warning.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from eely_model import ConstantCurrent, load_model
from eely_model.jit import check_kernel_cache
from eely_model.scenario import initial_state, seconds
from eely_msgs_py import MessageError, RunMessages
from eely_msgs_py import topics as T
from eely_msgs_py.cdr import header_stamp_ns
from eely_msgs_py.codec import (
    StateAssembler,
    decode_command,
    decode_reference,
    decode_supervisor,
)
from eely_msgs_py.ros import (
    COMMAND_LIMIT_PARAMS,
    END_PARAMS,
    SCENARIO_PARAMS,
    EelyNode,
    Param,
    one_of,
    positive,
    qos_profile,
    run_nodes,
)
from eely_osf_controller.controller import OSFController
from eely_osf_controller.errors import ControllerError
from eely_osf_controller.estimation import StateEstimator
from eely_osf_controller.gains import load_gains
from eely_osf_controller.loop import InputSync, SupervisorLoop, active_mask
from eely_osf_controller.plugins import check_law_name
from eely_reference.filter import FilterOutput

SIM_CLOCK = Param("state", "with use_sim_time, what drives the node's clock: the stamps of "
                  "the states it answers ('state'; in lockstep they are the /clock ticks, "
                  "one delivery less per step) or /clock itself ('clock')",
                  one_of("state", "clock"))


class StatePairer:
    """The state subscriptions of a node, feeding a :class:`StateAssembler`.

    With ``drive_clock`` the stamp of each valid state sets the node's simulated time.
    """

    def __init__(self, node: EelyNode, msgs: RunMessages,
                 on_state: Callable[[int, np.ndarray], None], drive_clock: bool = False,
                 estimated: bool = False) -> None:
        self.node = node
        self.drive_clock = drive_clock
        self.topics = T.ESTIMATE_TOPICS if estimated else (T.ODOMETRY, T.JOINTS)
        """The state's two topics: the sensors', or with ``estimated`` the estimate's."""
        self.assembler = StateAssembler(msgs, topics=self.topics)
        self.on_state = on_state
        qos = qos_profile(T.LOOP_SUB_QOS)
        self.subscriptions = [
            node.create_subscription(Odometry, self.topics[0], lambda d: self.receive(d, True),
                                     qos, raw=True),
            node.create_subscription(JointState, self.topics[1],
                                     lambda d: self.receive(d, False), qos, raw=True)]

    def receive(self, data: bytes, is_odom: bool) -> None:
        """One serialized half of a state; hands complete, valid states to ``on_state``."""
        try:
            got = self.assembler.add(data, is_odom)
        except MessageError as exc:
            self.node.reject(str(exc))
            return
        if got is not None:
            self.node.trace("state_recv", got.stamp_ns)
            if self.drive_clock:
                self.node.set_sim_time(got.stamp_ns)
            self.on_state(got.stamp_ns, got.x)


class ControllerNode(EelyNode):
    """The operational-space controller: a command per state (inputs paired: `InputSync`)."""

    NAME = "eely_controller"

    PARAMS = {
        **SCENARIO_PARAMS,
        **END_PARAMS,
        "controller": Param("gsta", "task law: any installed one (eely laws lists them)",
                            check_law_name),
        "gains_file": Param("", "gains YAML merged over the defaults ('' for none)"),
        "sim_clock": SIM_CLOCK,
        "lockstep": Param(True, "wait for every input of a stamp (simulation); false: answer "
                          "each state with the latest references (real driver)"),
        "state_timeout": Param(0.2, "wall seconds without a state before commanding zero",
                               positive, dynamic=True),
    }

    def __init__(self) -> None:
        super().__init__(self.NAME)
        scenario, gains_over = self.load_scenario()
        gains = load_gains(self.p("gains_file") or None, gains_over)
        self.ctrl = OSFController.from_scenario(scenario, self.p("controller"), gains)
        model = self.ctrl.model
        set_based = self.ctrl.set_based
        self.msgs = RunMessages(model.joint_names, model.thruster_names, self.ctrl.components,
                                set_based or ("sigma",))
        self.specs = self.ctrl.tasks
        self.n_u = model.n_inputs
        self.warm_up(initial_state(model, scenario))
        supervised = bool(set_based)
        self.sync = InputSync(scenario.scheduled_kinds, set_based, bool(self.p("lockstep")))
        estimated = scenario.estimation.on
        self.pairer = StatePairer(self, self.msgs, self.on_state, self.p("sim_clock") == "state"
                                  and self.take_over_sim_time(), estimated)
        sub_qos = qos_profile(T.LOOP_SUB_QOS)
        inputs = list(self.pairer.subscriptions)
        for kind in scenario.scheduled_kinds:
            inputs.append(self.create_subscription(
                JointTrajectory, T.REFERENCE_TOPICS[kind],
                lambda m, k=kind: self.on_reference(m, k), sub_qos, raw=True))
        if supervised:                        # mode and reference: one message per step
            inputs.append(self.create_subscription(JointState, T.SUPERVISOR_STATUS,
                                                   self.on_supervisor, sub_qos, raw=True))
        qos = qos_profile(T.CONTROL_QOS)
        self.cmd_pub = self.create_publisher(JointState, T.ACTUATORS, qos)
        self.status_pub = self.create_publisher(JointState, T.CONTROLLER_STATUS, qos)
        self.alloc_pub = self.create_publisher(JointState, T.ALLOCATION_STATUS, qos)
        self.last_state_wall = time.monotonic()
        self.last_state_ns: int | None = None
        """Stamp of the newest state [ns] (None: none yet)."""
        self.t0_ns = 0
        """Stamp of scenario time 0 [ns]: 0 in lockstep, the first state's off lockstep."""
        self.stale = False
        if not self.sync.lockstep:
            self.wall_timer(0.05, self.watchdog)
        else:                                 # in simulation every input has a known author
            state_author = ("eely_estimator",) if estimated else ("eely_sim",)
            self.watch_publishers({
                **dict.fromkeys(self.pairer.topics, state_author),
                **{T.REFERENCE_TOPICS[k]: ("eely_reference",) for k in scenario.scheduled_kinds},
                **({T.SUPERVISOR_STATUS: ("eely_supervisor",)} if supervised else {})})
        self.announce_when_connected(inputs, [self.cmd_pub, self.status_pub, self.alloc_pub])

    def warm_up(self, x0: np.ndarray) -> None:
        """One step on the initial state (loads every kernel), then a reset controller."""
        self.loading_kernels(lambda: self.ctrl.warm_up(x0))

    # -- inputs
    def on_state(self, stamp: int, x: np.ndarray) -> None:
        """A valid state: evaluate the model now, compute once the other inputs are there.

        The evaluation needs the state alone, so it runs while the supervisor decides.
        """
        self.last_state_wall = time.monotonic()
        if self.last_state_ns is None and not self.sync.lockstep:
            self.t0_ns = stamp                # a driver's clock may count from anywhere
        self.last_state_ns = stamp
        if self.stale:
            self.stale = False
            self.get_logger().info("state is fresh again: control resumed")
        t = seconds(stamp - self.t0_ns)
        try:
            ev = self.ctrl.evaluate(x, t)
        except Exception as exc:  # noqa: BLE001 - a bad state must not kill the node
            self.reject(f"model evaluation at t = {t:.3f} s failed: {exc}")
            return
        self.sync.add_state(stamp, x, ev)
        self.try_compute(stamp)

    def on_reference(self, data: bytes, kind: str) -> None:
        """A reference of one task (serialized)."""
        try:
            ref = decode_reference(self.msgs, T.REFERENCE_TOPICS[kind], data)
        except MessageError as exc:
            self.reject(str(exc))
            return
        self.trace(f"ref_recv_{kind}", ref.stamp_ns)
        self.sync.add_reference(kind, ref.stamp_ns, FilterOutput(ref.value, ref.rate, ref.accel))
        self.try_compute(ref.stamp_ns)

    def on_supervisor(self, data: bytes) -> None:
        """Each set-based task's mode and reference for a stamp (serialized)."""
        try:
            got = decode_supervisor(self.msgs, data)
        except MessageError as exc:
            self.reject(str(exc))
            return
        self.trace("sup_recv", got.stamp_ns)
        self.sync.add_supervisor(got.stamp_ns, [t.mode for t in got.tasks],
                                 [FilterOutput(*t.reference) for t in got.tasks],
                                 got.activation)
        self.try_compute(got.stamp_ns)

    # -- compute
    def try_compute(self, stamp: int) -> None:
        """Compute and publish the command of ``stamp`` if every input is there."""
        inp = self.sync.take(stamp)
        if inp is None:
            return
        t = seconds(inp.stamp_ns - self.t0_ns)
        try:
            out = self.ctrl.step(inp.stamp_ns, inp.x, inp.references,
                                 active_mask(self.specs, inp.mode), inp.evaluation, t=t,
                                 activation=inp.activation if self.ctrl.smooth else None)
        except Exception as exc:  # noqa: BLE001 - a bad step must not kill the node
            self.reject(f"control step at t = {t:.3f} s failed: {exc}")
            return
        self.cmd_pub.publish(self.msgs.actuators(inp.stamp_ns, out.u))
        self.trace("cmd_pub", inp.stamp_ns)
        self.status_pub.publish(self.msgs.controller(inp.stamp_ns, out.e, out.e_dot, out.sigma,
                                                     out.sigma_dot))
        a = out.allocation
        self.alloc_pub.publish(self.msgs.allocation(inp.stamp_ns, a.residual, a.saturated,
                                                    a.status, a.scale))

    def watchdog(self) -> None:
        """Off lockstep: command zero while the state is stale (once a state has come).

        The zero command is stamped on the driver's clock: the last state's stamp plus the
        wall time since it came.
        """
        waited = time.monotonic() - self.last_state_wall
        if self.last_state_ns is None or waited <= float(self.p("state_timeout")):
            return
        if not self.stale:
            self.stale = True
            self.get_logger().warning(
                f"state stale: none for more than {self.p('state_timeout')} s; commanding zero")
        stamp = self.last_state_ns + int(waited * 1e9)
        self.cmd_pub.publish(self.msgs.actuators(stamp, np.zeros(self.n_u)))


class SupervisorNode(EelyNode):
    """The set-based supervisor: each set-based task's mode and reference (`SupervisorLoop`)."""

    NAME = "eely_supervisor"

    PARAMS = {**SCENARIO_PARAMS, **END_PARAMS, "sim_clock": SIM_CLOCK}

    def __init__(self) -> None:
        super().__init__(self.NAME)
        scenario, _ = self.load_scenario()
        model = load_model()
        x0 = initial_state(model, scenario)
        self.loop = SupervisorLoop.from_scenario(scenario, model)
        self.msgs = RunMessages(model.joint_names, model.thruster_names,
                                set_based=self.loop.names)
        estimated = scenario.estimation.on
        self.pairer = StatePairer(self, self.msgs, self.on_state, self.p("sim_clock") == "state"
                                  and self.take_over_sim_time(), estimated)
        self.status_pub = self.create_publisher(JointState, T.SUPERVISOR_STATUS,
                                                qos_profile(T.CONTROL_QOS))
        self.loop.step(x0)
        self.loop.reset()                     # the kernels are loaded; start afresh
        if self.get_parameter("use_sim_time").value:
            self.watch_publishers(dict.fromkeys(
                self.pairer.topics, ("eely_estimator",) if estimated else ("eely_sim",)))
        self.announce_when_connected(list(self.pairer.subscriptions), [self.status_pub])

    def on_state(self, stamp: int, x: np.ndarray) -> None:
        """A valid state: each set-based task's mode and reference at it."""
        outs = self.loop.step(x)
        self.status_pub.publish(self.msgs.statuses(stamp, [
            (o.mode, o.setpoint, o.sigma, o.sigma_dot, o.reference, o.activation)
            for o in outs]))
        self.trace("sup_pub", stamp)


class EstimatorNode(EelyNode):
    """The state estimator: each state's estimate from the sensors and the command."""

    NAME = "eely_estimator"

    PARAMS = {
        **SCENARIO_PARAMS,
        **END_PARAMS,
        **COMMAND_LIMIT_PARAMS,
        "sim_clock": SIM_CLOCK,
        "timeout_policy": Param("hold", "for a step whose command the contract rejects, what "
                                "the prediction takes: the simulator's policy (hold the last "
                                "valid command, or zero)", one_of("hold", "zero")),
    }

    def __init__(self) -> None:
        super().__init__(self.NAME)
        scenario, _ = self.load_scenario()
        if not scenario.estimation.on:
            raise ControllerError("estimation.filter: the scenario has none (set "
                                  "estimation.filter: kalman to run the estimator)")
        model = load_model(current=ConstantCurrent())   # the controller's: still water
        self.est = StateEstimator(model, scenario.world.sensors if scenario.world else None,
                                  scenario.step, scenario.estimation)
        self.h_ns = scenario.step_ns
        self.n_t = model.n_thrusters
        self.msgs = RunMessages(model.joint_names, model.thruster_names)
        self.limits = self.command_limits()
        self.pairer = StatePairer(self, self.msgs, self.on_state, self.p("sim_clock") == "state"
                                  and self.take_over_sim_time())
        self.cmd_sub = self.create_subscription(JointState, T.ACTUATORS, self.on_command,
                                                qos_profile(T.LOOP_SUB_QOS), raw=True)
        qos = qos_profile(T.CONTROL_QOS)
        self.odom_pub = self.create_publisher(Odometry, T.ESTIMATE_ODOMETRY, qos)
        self.joints_pub = self.create_publisher(JointState, T.ESTIMATE_JOINTS, qos)
        self.states: dict[int, tuple[int, np.ndarray]] = {}   # step -> (stamp, reading)
        self.commands: dict[int, np.ndarray | None] = {}      # step -> command (None: refused)
        self.applied = np.zeros(model.n_inputs)             # the last command predicted with
        self.last_valid = np.zeros(model.n_inputs)
        x0 = initial_state(model, scenario)
        def load() -> None:                   # loads the kernels; then start afresh
            self.est.estimate(0, x0)
            self.est.command(self.applied)
            self.est.estimate(1, x0)

        self.loading_kernels(load)
        self.est.reset()
        if self.get_parameter("use_sim_time").value:
            self.watch_publishers({T.ODOMETRY: ("eely_sim",), T.JOINTS: ("eely_sim",),
                                   T.ACTUATORS: ("eely_controller",)})
        self.announce_when_connected([*self.pairer.subscriptions, self.cmd_sub],
                                     [self.odom_pub, self.joints_pub])

    def _step(self, stamp: int) -> int | None:
        k, rest = divmod(stamp, self.h_ns)
        if rest or k < 0:
            self.reject(f"estimation: stamp {stamp} ns is not on the run's step grid "
                        f"({self.h_ns} ns from 0)")
            return None
        return k

    def on_state(self, stamp: int, x: np.ndarray) -> None:
        """A valid reading of the sensors: estimated once the step before has its command."""
        k = self._step(stamp)
        if k is not None and k > self.est.k:
            self.states.setdefault(k, (stamp, x))
            self._advance()

    def on_command(self, data: bytes) -> None:
        """A command (serialized): the first valid one of a stamp is what was applied."""
        try:
            stamp, u = decode_command(self.msgs, data, self.limits)
        except MessageError as exc:
            self.reject(str(exc))
            try:
                k = self._step(header_stamp_ns(data))
            except MessageError:
                return
            if k is not None and k > self.est.k - 1:
                self.commands.setdefault(k, None)   # the simulator refuses it too
            return
        k = self._step(stamp)
        if k is not None and self.commands.get(k) is None and k > self.est.k - 1:
            self.commands[k] = u
            self._advance()

    def _advance(self) -> None:
        """Estimate every step whose reading and previous command are in, in order."""
        while (k := self.est.k + 1) in self.states:
            if k > 0:
                if k - 1 not in self.commands:
                    return
                u = self.commands.pop(k - 1)
                if u is None:                    # refused: the simulator's policy
                    u = self.last_valid if self.p("timeout_policy") == "hold" else \
                        np.zeros_like(self.last_valid)
                else:
                    self.last_valid = u
                self.applied = u
                self.est.command(u)
            stamp, y = self.states.pop(k)
            try:
                x = self.est.estimate(k, y)
            except ControllerError as exc:
                self.reject(str(exc))
                return
            self.odom_pub.publish(self.msgs.odometry(stamp, x, T.ESTIMATE_ODOMETRY))
            self.joints_pub.publish(self.msgs.joints(stamp, x, self.applied[self.n_t:],
                                                     T.ESTIMATE_JOINTS))
            self.trace("est_pub", stamp)
        for old in [s for s in self.states if s <= self.est.k]:
            del self.states[old]


def controller_main(args: Sequence[str] | None = None) -> int:
    """Console entry point ``eely-controller-node``."""
    check_kernel_cache()
    return run_nodes(lambda: [ControllerNode()], args)


def estimator_main(args: Sequence[str] | None = None) -> int:
    """Console entry point ``eely-estimator-node``."""
    check_kernel_cache()
    return run_nodes(lambda: [EstimatorNode()], args)


def supervisor_main(args: Sequence[str] | None = None) -> int:
    """Console entry point ``eely-supervisor-node``."""
    check_kernel_cache()
    return run_nodes(lambda: [SupervisorNode()], args)
