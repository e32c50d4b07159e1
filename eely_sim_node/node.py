"""The plant simulator node: owns simulated time and steps in lockstep with the command.

With ``realtime`` it is the vehicle's driver instead
(:class:`~eely_sim_node.realtime.RealtimeLoop`): it steps on the wall clock at the
scenario's rate, applies the newest command it has, publishes no ``/clock``, and records
on ``/eely/sim/timing`` how long each state took to be answered. The rest of this
docstring describes the lockstep simulator.

It publishes ``/clock`` and the state of step k (odometry, joints, head ground truth; in a
scenario with a ``world``, the state topics carry what the sensors give, and the true state
and the delivered actuation go out on :data:`~eely_msgs_py.topics.WORLD_TOPICS`), and
integrates to k + 1 only when the actuator command stamped with step k's stamp has arrived
(:class:`~eely_sim_node.lockstep.LockstepPlant`, the object the in-process runner drives
too). A command that does not arrive within ``command_timeout`` wall seconds is handled by
``timeout_policy``: ``hold`` applies the last valid command, ``zero`` applies none; either
way it is logged and counted (``/eely/sim/status``, and the run's ``metrics.json``). The
status (command timeouts and rejected commands so far) is published at the first step,
whenever a count changes, and at the end (stamped one step after the last state).
Invalid commands (NaN/Inf, wrong lengths, unknown or missing names, absurd magnitudes, a
stamp that is not the awaited one) are rejected with a throttled warning; the simulator
keeps waiting and keeps its last valid command.

Parameters: ``scenario``, ``duration``, ``overrides`` (the scenario; the node builds only
the plant), ``steps`` (-1: the scenario's), ``command_timeout`` [s], ``timeout_policy``,
``wait_for_subscribers`` (start once every state topic has that many subscribers),
``wait_for_nodes``, ``start_delay`` [s], ``max_thrust``, ``max_torque``,
``max_record_lag`` [s], ``max_record_wait`` [s], ``start_timeout`` [s], ``realtime``; and
every node's ``expect_matches`` and ``rt_priority``. Every wait has a bound: the start
(``start_timeout``, then exit 1), a command (``command_timeout``, then the policy), the
recorder's progress (``max_record_wait``, then the run goes on without waiting for it).
Exit status: 0 after the run's steps, 1 a start that never came, 4 stopped for a foreign
publisher, 5 the run diverged (its final status stamped one step after its last sane state).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from eely_model.jit import check_kernel_cache
from eely_model.urdf import urdf_xml
from eely_msgs_py import MessageError, RunMessages
from eely_msgs_py import topics as T
from eely_msgs_py.cdr import header_stamp_ns
from eely_msgs_py.codec import decode_command
from eely_msgs_py.ros import (
    COMMAND_LIMIT_PARAMS,
    SCENARIO_PARAMS,
    EelyNode,
    Param,
    announced_nodes,
    constrained,
    non_negative,
    one_of,
    positive,
    qos_profile,
    run_nodes,
)
from eely_sim_node.lockstep import (
    DIVERGED_EXIT,
    FOREIGN_STOP_EXIT,
    TIMEOUT_POLICIES,
    LockstepPlant,
)
from eely_sim_node.plant import Plant
from eely_sim_node.realtime import RealtimeLoop

PUBLISHER_CHECK_S = 0.5
"""How often the simulator looks at the publishers of the control topics [s]."""


def publisher_lists(v: object) -> str | None:
    """Validator: a JSON object mapping control topics to lists of node names."""
    try:
        got = json.loads(str(v) or "{}")
    except json.JSONDecodeError as exc:
        return f"must be a JSON object of topic -> [node names], got {v!r} ({exc})"
    if not isinstance(got, dict) or not all(
            t in T.CONTROL_PUBLISHERS and isinstance(n, list)
            and all(isinstance(x, str) for x in n) for t, n in got.items()):
        return (f"must be a JSON object of control topic ({', '.join(T.CONTROL_PUBLISHERS)}) "
                f"-> list of node names, got {v!r}")
    return None


SUPERVISOR_NODE = "eely_supervisor"
"""The supervisor's node name: a run without a set-based task has none to wait for."""


class SimNode(EelyNode):
    """The plant simulator: owns simulated time, steps on each command (:class:`LockstepPlant`)."""

    NAME = "eely_sim"

    ends_run = True

    PARAMS = {
        **SCENARIO_PARAMS,
        "command_timeout": Param(2.0, "wall seconds to wait for a step's command", positive,
                                 dynamic=True),
        "timeout_policy": Param("hold", "on a timeout: hold the last command, or zero",
                                one_of(*TIMEOUT_POLICIES), dynamic=True),
        "wait_for_subscribers": Param(0, "start once each state topic has this many "
                                      "subscribers", non_negative),
        "wait_for_nodes": Param("", "comma-separated node names whose /eely/ready must have "
                                "arrived before the first step ('' for none)"),
        "start_delay": Param(0.3, "wall seconds to wait after the graph is ready",
                             non_negative, dynamic=True),
        "steps": Param(-1, "steps to run (-1: the scenario's duration)",
                       constrained("-1 or an integer >= 1")(
                           lambda v: None if isinstance(v, int) and not isinstance(v, bool)
                           and (v == -1 or v >= 1)
                           else f"must be -1 or an integer >= 1, got {v!r}")),
        **COMMAND_LIMIT_PARAMS,
        "max_record_lag": Param(0.0, "simulated seconds the run may be ahead of what the "
                                "recorder holds (/eely/recorder/progress) before the next step "
                                "waits for it (0: do not wait)", non_negative),
        "max_record_wait": Param(30.0, "wall seconds a step may wait for the recorder's "
                                 "progress; then the run goes on without waiting for it again "
                                 "(warned; the bag may miss steps)", positive, dynamic=True),
        "start_timeout": Param(300.0, "wall seconds to wait for the graph before giving up "
                               "(exit 1, saying what never came; 0: wait without limit)",
                               non_negative, dynamic=True),
        "foreign_publishers": Param("warn", "a publisher on a control topic that is not the "
                                    "run's own: warn (log and count it), or stop the run "
                                    "(exit 4)", one_of("warn", "stop"), dynamic=True),
        "realtime": Param(False, "be the vehicle's driver: step on the wall clock at the "
                          "scenario's rate with the newest command, publish no /clock, record "
                          "each step's answer on /eely/sim/timing (max_record_lag is not "
                          "waited for)"),
        "expected_publishers": Param("{}", "JSON object: control topic -> list of further node "
                                     "names allowed to publish it (a driver, a test tool)",
                                     publisher_lists),
    }

    def __init__(self) -> None:
        super().__init__(self.NAME)
        scenario, _ = self.load_scenario()
        self.plant = Plant.from_scenario(scenario)
        model = self.plant.model
        self.msgs = RunMessages(model.joint_names, model.thruster_names)
        self.n_t = model.n_thrusters
        steps = int(self.p("steps"))
        self.steps = scenario.steps if steps < 0 else steps
        self.limits = self.command_limits()
        qos = qos_profile(T.CONTROL_QOS)
        realtime = bool(self.p("realtime"))
        self.pub = {
            T.ODOMETRY: self.create_publisher(Odometry, T.ODOMETRY, qos),
            T.JOINTS: self.create_publisher(JointState, T.JOINTS, qos),
            T.HEAD: self.create_publisher(PoseStamped, T.HEAD, qos),
            T.SIM_STATUS: self.create_publisher(JointState, T.SIM_STATUS, qos),
        }
        if realtime:                          # a driver: no /clock; its timing record
            self.pub[T.SIM_TIMING] = self.create_publisher(JointState, T.SIM_TIMING, qos)
        else:
            self.pub[T.CLOCK] = self.create_publisher(Clock, T.CLOCK, qos_profile(T.CLOCK_QOS))
        self.world = scenario.world is not None     # ground truth and delivered actuators
        if self.world:
            self.pub[T.GROUND_TRUTH_ODOMETRY] = self.create_publisher(
                Odometry, T.GROUND_TRUTH_ODOMETRY, qos)
            self.pub[T.GROUND_TRUTH_JOINTS] = self.create_publisher(
                JointState, T.GROUND_TRUTH_JOINTS, qos)
            self.pub[T.APPLIED_ACTUATORS] = self.create_publisher(
                JointState, T.APPLIED_ACTUATORS, qos)
        self.description_pub = self.create_publisher(String, T.ROBOT_DESCRIPTION,
                                                     qos_profile(T.DESCRIPTION_QOS))
        self.description_pub.publish(String(data=urdf_xml(model.params)))   # latched
        self.command_sub = self.create_subscription(JointState, T.ACTUATORS, self.on_command,
                                                    qos_profile(T.LOOP_SUB_QOS), raw=True)
        self.waiting = {n.strip() for n in str(self.p("wait_for_nodes")).split(",") if n.strip()}
        if not scenario.set_based_tasks and SUPERVISOR_NODE in self.waiting:
            self.waiting.discard(SUPERVISOR_NODE)   # the scenario's run has no supervisor
            self.get_logger().info(f"scenario {scenario.id} has no set-based task: not "
                                   f"waiting for {SUPERVISOR_NODE}")
        self.create_subscription(String, T.READY, self.on_ready, qos_profile(T.READY_QOS))
        self.max_lag_ns = int(round(float(self.p("max_record_lag")) * 1e9))
        if realtime and self.max_lag_ns > 0:
            self.get_logger().warning("realtime: a driver does not wait for the recorder "
                                      "(max_record_lag ignored)")
            self.max_lag_ns = 0
        self.recorded_ns = 0                  # what the recorder holds (nothing yet)
        self.held = False                     # the next state waits for the recorder
        if self.max_lag_ns > 0:
            self.create_subscription(Clock, T.RECORDER_PROGRESS, self.on_progress,
                                     qos_profile(T.LOOP_SUB_QOS), raw=True)
        self.warm_up()
        self.loop = LockstepPlant(self.plant, self.steps, self.p("timeout_policy"))
        self.rt = RealtimeLoop(self.loop) if realtime else None
        self.started = False
        self.created_at = time.monotonic()
        self.held_since = 0.0                 # when the recorder last moved during a wait
        self.hold_began = 0.0                 # when the current wait for the recorder began
        self.holds = 0                        # waits for the recorder so far
        self.held_s = 0.0                     # wall seconds spent in them
        self.ready_since: float | None = None
        self.published_at = 0.0
        self.timer = self.wall_timer(0.01, self.on_timer)
        extra = json.loads(self.p("expected_publishers"))
        self.foreign_seen = self.watch_publishers(
            {t: set(names) | set(extra.get(t, [])) for t, names in T.CONTROL_PUBLISHERS.items()},
            self.on_foreign_publisher, PUBLISHER_CHECK_S)

    # -- start
    def warm_up(self) -> None:
        """Load every kernel once (first step, head pose), then back to the initial state."""
        def load() -> None:
            self.plant.advance(np.zeros(self.plant.model.n_inputs))
            self.plant.model.head_pose_of_state(self.plant.x)
            self.plant.reset()

        self.loading_kernels(load)

    def on_ready(self, msg: String) -> None:
        """A node has announced itself."""
        if msg.data in self.waiting:
            self.waiting.discard(msg.data)
            self.get_logger().info(f"{msg.data} is ready")

    def graph_missing(self) -> str:
        """What the start still waits for ('' once the graph is ready).

        Every expected node must have announced itself (read from the graph,
        :func:`~eely_msgs_py.ros.announced_nodes`); each publisher needs
        ``wait_for_subscribers`` matched subscribers (the state topics) or its
        ``expect_matches`` count; the command subscription its ``expect_matches`` count of
        publishers (default 0).
        """
        n = int(self.p("wait_for_subscribers"))
        missing = []
        for t, pub in self.pub.items():
            need = self.expected_matches(t, n if t in (T.ODOMETRY, T.JOINTS) else 0)
            if pub.get_subscription_count() < need:
                missing.append(f"subscribers of {t} ({pub.get_subscription_count()}/{need})")
        need = self.expected_matches(T.ACTUATORS, 0)
        if self.command_sub.get_publisher_count() < need:
            missing.append(f"a publisher of {T.ACTUATORS}")
        if self.waiting:
            announced = announced_nodes(self)
            for name in sorted(self.waiting & announced):
                self.get_logger().info(f"{name} is ready")
            self.waiting -= announced
        if self.waiting:
            missing.append(f"nodes {', '.join(sorted(self.waiting))} to announce themselves "
                           f"on {T.READY}")
        return "; ".join(missing)

    def on_timer(self) -> None:
        """Start when the graph is ready; apply the timeout policy when a command is late."""
        now = time.monotonic()
        if not self.started:
            missing = self.graph_missing()
            if missing:
                self.ready_since = None
                self.report_wait(missing)
                limit = float(self.p("start_timeout"))
                if limit > 0 and now - self.created_at > limit:
                    self.get_logger().error(f"not started within {limit:g} s: still waiting "
                                            f"for {missing}; giving up")
                    self.exit_code = 1
                    self.finished = True
                return
            self.wait_over()
            if self.ready_since is None:
                self.ready_since = now
            if now - self.ready_since >= float(self.p("start_delay")):
                self.started = True
                self.take_rt_priority()
                self.get_logger().info(f"starting: {self.steps} steps of "
                                       f"{self.plant.h * 1e3:g} ms"
                                       + (" on the wall clock (realtime)" if self.rt else ""))
                if self.rt is not None:       # the first state's instant: now
                    self.rt.start(time.monotonic_ns())
                    self.timer.cancel()
                    self.wall_timer(self.plant.h, self.on_tick)
                self.publish_state()
            return
        if self.held and not self.finished:
            self.get_logger().info(
                f"waiting for the recorder: it holds every topic up to t = "
                f"{self.recorded_ns / 1e9:.3f} s, the run is at "
                f"{self.plant.k * self.plant.h:.3f} s", throttle_duration_sec=5.0)
            limit = float(self.p("max_record_wait"))
            if now - self.held_since > limit:
                self.get_logger().warning(
                    f"the recorder has not moved for {limit:g} s (it holds up to t = "
                    f"{self.recorded_ns / 1e9:.3f} s): going on without waiting for it again; "
                    f"the bag may miss steps")
                self.max_lag_ns = 0
                self.publish_next()
        if (self.finished or self.held
                or now - self.published_at < float(self.p("command_timeout"))):
            return
        loop = self.loop
        loop.policy = self.p("timeout_policy")      # may have been changed while running
        self.get_logger().warning(
            f"no valid command for t = {self.plant.k * self.plant.h:.3f} s within "
            f"{self.p('command_timeout')} s: "
            f"{'holding the last' if loop.policy == 'hold' else 'zero'} command "
            f"({loop.timeouts + 1} timeouts so far)", throttle_duration_sec=2.0)
        self.after_step(loop.timeout())

    # -- real time
    def on_tick(self) -> None:
        """Real time: take every step whose instant has come (module docstring)."""
        rt = self.rt
        assert rt is not None
        while not self.finished:
            now = time.monotonic_ns()
            if not rt.due(now):
                break
            self.after_step(rt.step(now))
        if not self.finished:
            self.publish_timings()

    def publish_timings(self, final: bool = False) -> None:
        """``/eely/sim/timing`` of the steps due (every step left with ``final``)."""
        if self.rt is None:
            return
        pub = self.pub[T.SIM_TIMING]
        for s in self.rt.timings(final):
            pub.publish(self.msgs.sim_timing(s.stamp_ns, s.latency_s, s.held, s.answered,
                                             s.tick_delay_s))

    # -- lockstep
    def publish_state(self) -> None:
        """Publish the state topics and /clock of the current step."""
        s = self.plant.sample()
        st = s.stamp_ns
        m = self.msgs
        self.trace("state_pub", st)
        # the state first: it is on the critical path, the joints before the odometry (the
        # supervisor needs the joints alone); the clock only drives the reference generator,
        # whose output depends on time alone
        self.pub[T.JOINTS].publish(m.joints(st, s.x, self.loop.applied[self.n_t:]))
        self.pub[T.ODOMETRY].publish(m.odometry(st, s.x))
        if self.rt is None:
            self.pub[T.CLOCK].publish(m.clock(st))
        p_h, q_h = self.plant.model.head_pose_of_state(s.truth)
        self.pub[T.HEAD].publish(m.head(st, p_h, q_h))
        if self.world:
            self.pub[T.GROUND_TRUTH_ODOMETRY].publish(
                m.odometry(st, s.truth, T.GROUND_TRUTH_ODOMETRY))
            self.pub[T.GROUND_TRUTH_JOINTS].publish(
                m.joints(st, s.truth, self.plant.delivered[self.n_t:], T.GROUND_TRUTH_JOINTS))
        self.publish_status(st)
        self.published_at = time.monotonic()

    def on_foreign_publisher(self, topic: str, node: str) -> None:
        """A publisher on a control topic that is not the run's own (logged by the watch).

        It is counted (``/eely/sim/status``); with ``foreign_publishers: stop`` the run stops
        cleanly (exit 4).
        """
        if self.p("foreign_publishers") == "stop" and not self.finished:
            self.get_logger().error(f"stopping the run: foreign publisher {node} on {topic}")
            self.finished = True
            self.exit_code = FOREIGN_STOP_EXIT
            self.publish_status(self.plant.stamp_ns, final=True)

    def publish_status(self, stamp_ns: int, final: bool = False) -> None:
        """``/eely/sim/status`` if the counts changed since last published, or ``final``.

        ``final`` marks the run's end (stamped one step after the last state).
        """
        counts = self.loop.status_due(self.rejected, final, len(self.foreign_seen))
        if counts is not None:
            self.pub[T.SIM_STATUS].publish(self.msgs.sim_status(stamp_ns, *counts))

    def on_command(self, data: bytes) -> None:
        """A command (serialized): decoded and validated, matched to the awaited stamp, a step."""
        if not self.started or self.finished:
            return
        try:
            cmd = decode_command(self.msgs, data, self.limits)
        except MessageError as exc:
            self.reject(str(exc))
            return
        why = (self.loop if self.rt is None else self.rt).refusal(cmd.stamp_ns)
        if why is not None:
            self.reject(f"{T.ACTUATORS}.{why}")
            return
        self.trace("cmd_recv", cmd.stamp_ns)
        if self.rt is not None:               # applied at the next step's instant
            self.rt.command(cmd.stamp_ns, cmd.u, time.monotonic_ns())
            return
        self.after_step(self.loop.command(cmd.stamp_ns, cmd.u))

    def on_wall_clock(self) -> bool:
        """Whether the simulator is the vehicle's driver (``realtime``).

        Its own clock is the wall clock either way; only a driver steps at the real rate.
        """
        return bool(self.p("realtime"))

    def close(self) -> None:
        """Say where the run stopped; a run stopped by a signal ends at its last state.

        Such a run first publishes its final status at its last state, so that the recorder
        and the nodes serving the run end there (then, as every node's, the publishers wait
        for their last samples to be acknowledged: :meth:`EelyNode.release_samples`).
        """
        self.get_logger().info(f"stopped at t = {self.plant.k * self.plant.h:.3f} s after "
                               f"{self.plant.k} steps")
        if not self.context.ok():
            return
        if self.stop_signal and self.started and not self.finished:
            self.publish_timings(final=True)
            self.publish_status(self.plant.stamp_ns, final=True)   # the run ends here

    def after_step(self, going_on: bool) -> None:
        """Publish the next state, or finish (the run's steps are done or it diverged).

        In a world, what the actuators delivered over the step just taken goes out first.
        """
        if self.world:
            st = (self.plant.k - 1) * self.plant.h_ns
            self.pub[T.APPLIED_ACTUATORS].publish(
                self.msgs.actuators(st, self.plant.delivered, T.APPLIED_ACTUATORS))
        if going_on:
            self.publish_next()
            return
        self.finished = True
        if self.loop.reason:
            self.exit_code = DIVERGED_EXIT
        self.publish_timings(final=True)
        self.publish_status(self.plant.stamp_ns, final=True)
        why = f"; {self.loop.reason}" if self.loop.reason else ""
        held = "steps held" if self.rt is not None else "timeouts"
        self.get_logger().info(f"finished after {self.plant.k} steps ({self.loop.timeouts} "
                               f"{held}, {self.rejected} rejected){why}")
        if self.max_lag_ns > 0:
            self.get_logger().info(f"waited for the recorder {self.holds} times, "
                                   f"{self.held_s:.2f} s of wall time in all")

    def publish_next(self) -> None:
        """Publish the state, unless the run is too far ahead of the recorder (then wait)."""
        ahead = self.plant.k * self.plant.h_ns - self.recorded_ns
        if self.max_lag_ns > 0 and ahead > self.max_lag_ns:
            if not self.held:
                self.held_since = self.hold_began = time.monotonic()
                self.holds += 1
            self.held = True
            return
        if self.held:
            self.held_s += time.monotonic() - self.hold_began
        self.held = False
        self.publish_state()

    def on_progress(self, data: bytes) -> None:
        """The recorder's progress: a held step goes on once it is close enough."""
        try:
            stamp = header_stamp_ns(data)
        except MessageError as exc:
            self.reject(f"{T.RECORDER_PROGRESS}: {exc}")
            return
        if stamp > self.recorded_ns:          # progress: the wait for the recorder restarts
            self.recorded_ns = stamp
            self.held_since = time.monotonic()
        if self.held and not self.finished:
            self.publish_next()


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point ``eely-sim-node``."""
    check_kernel_cache()
    return run_nodes(lambda: [SimNode()], args)


if __name__ == "__main__":
    raise SystemExit(main())
