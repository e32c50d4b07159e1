"""ROS 2 glue shared by every node: QoS, message classes, the node base and ``main``.

Only node modules import this (it imports ``rclpy``); the numerical packages never do.
A node is a thin :class:`EelyNode`: declared parameters validated in a set-parameters
callback (a rejected value gets a reason naming the parameter and the allowed range),
messages in, a pure call, messages out. :func:`run_nodes` is the uniform ``main``: it
initialises rclpy, spins, and exits cleanly on Ctrl-C or external shutdown.
"""

from __future__ import annotations

import faulthandler
import importlib
import json
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import rclpy
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from eely_model.scenario import (
    Scenario,
    load_scenario,
    overrides_from_json,
    shipped_scenario_ids,
    split_overrides,
)
from eely_msgs_py.errors import NodeParameterError
from eely_msgs_py.topics import QosSpec
from eely_msgs_py.validation import InputLimits

RUN_TOPIC_ROOTS = frozenset({"/clock", "/robot_description", "/tf", "/tf_static"})
"""Topics of a run outside ``/eely/``: in a namespace they are the run's own too."""
THROTTLE_S = 2.0
"""Throttle period of repeated warnings about bad input [s]."""
WAIT_FIRST_S = 2.0
"""A node that waits says what for once it has waited this long [s] ..."""
WAIT_REPORT_S = 5.0
"""... and then at least this often [s]."""
UNKNOWN_NODE_NAME = "_NODE_NAME_UNKNOWN_"
"""The node name rmw gives an endpoint discovered before its participant's node list."""


def qos_profile(spec: QosSpec) -> QoSProfile:
    """The rclpy QoS profile of a :class:`QosSpec`."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=spec.depth,
        reliability=(ReliabilityPolicy.RELIABLE if spec.reliability == "reliable"
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.durability == "transient_local"
                    else DurabilityPolicy.VOLATILE))


def qos_to_spec(profile: QoSProfile, depth: int = 10) -> QosSpec:
    """The :class:`QosSpec` of an offered rclpy profile (for ``metadata.yaml``).

    DDS does not tell a remote writer's history depth (rclpy reports 0): ``depth`` is used
    then (the contract's, for a topic of the run).
    """
    rel = "best_effort" if profile.reliability == ReliabilityPolicy.BEST_EFFORT else "reliable"
    dur = ("transient_local" if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
           else "volatile")
    return QosSpec(rel, dur, int(profile.depth) or depth)


def message_class(type_name: str) -> type:
    """The Python class of ``pkg/msg/Type`` (e.g. ``sensor_msgs/msg/JointState``)."""
    pkg, _, name = type_name.replace("/msg/", "/").partition("/")
    module = importlib.import_module(f"{pkg}.msg")
    cls: type = getattr(module, name)
    return cls


def _any(v: Any) -> str | None:
    return None


@dataclass(frozen=True)
class Param:
    """A declared parameter: default, description and a validator returning a reason.

    ``dynamic``: the node reads it while running (``ros2 param set`` takes effect); every
    other parameter is read-only once the node has started. The validator's
    ``constraints`` text and ``bounds`` (see :func:`constrained`) go into the parameter's
    descriptor, which ``ros2 param describe`` shows.
    """

    default: Any
    description: str
    check: Callable[[Any], str | None] = _any
    dynamic: bool = False

    def descriptor(self) -> ParameterDescriptor:
        """The ROS descriptor: description, constraints, range, read-only."""
        text = getattr(self.check, "constraints", "")
        bounds = getattr(self.check, "bounds", None)
        d = ParameterDescriptor(description=self.description, additional_constraints=text,
                                read_only=not self.dynamic)
        is_int = isinstance(self.default, int) and not isinstance(self.default, bool)
        if bounds is not None and is_int:
            d.integer_range = [IntegerRange(from_value=int(bounds[0]),
                                            to_value=int(min(bounds[1], 2 ** 62)), step=1)]
        elif bounds is not None and isinstance(self.default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(bounds[0]),
                                                         to_value=float(bounds[1]), step=0.0)]
        return d


def constrained(text: str, bounds: tuple[float, float] | None = None
                ) -> Callable[[Callable[[Any], str | None]], Callable[[Any], str | None]]:
    """Mark a validator with its constraints for the descriptor: ``text`` and a range."""
    def mark(check: Callable[[Any], str | None]) -> Callable[[Any], str | None]:
        check.constraints = text  # type: ignore[attr-defined]
        check.bounds = bounds  # type: ignore[attr-defined]
        return check
    return mark


@constrained("a number in (0, inf)", (0.0, float("inf")))
def positive(v: Any) -> str | None:
    """Validator: a number in (0, inf)."""
    ok = isinstance(v, int | float) and not isinstance(v, bool) and v > 0 and v < float("inf")
    return None if ok else f"must be in (0, inf), got {v!r}"


@constrained("a number in [0, inf)", (0.0, float("inf")))
def non_negative(v: Any) -> str | None:
    """Validator: a number in [0, inf)."""
    ok = isinstance(v, int | float) and not isinstance(v, bool) and 0 <= v < float("inf")
    return None if ok else f"must be in [0, inf), got {v!r}"


@constrained("a JSON object: topic -> integer count >= 0")
def match_counts(v: Any) -> str | None:
    """Validator: a JSON object mapping topic names to counts >= 0."""
    try:
        got = json.loads(v or "{}")
    except (TypeError, json.JSONDecodeError) as exc:
        return f"must be a JSON object of topic -> count, got {v!r} ({exc})"
    if not isinstance(got, dict) or not all(
            isinstance(k, str) and isinstance(n, int) and not isinstance(n, bool) and n >= 0
            for k, n in got.items()):
        return f"must be a JSON object of topic -> integer count >= 0, got {v!r}"
    return None


@constrained("an integer in [0, 99] (0: normal scheduling)", (0, 99))
def rt_priority_range(v: Any) -> str | None:
    """Validator: a SCHED_FIFO priority, 0 (normal scheduling) to 99."""
    ok = isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 99
    return None if ok else f"must be an integer in [0, 99] (0: normal scheduling), got {v!r}"


BASE_PARAMS = {
    "expect_matches": Param("{}", "JSON object: topic -> how many endpoints this node's "
                            "publisher (subscribers) or subscription (publishers) of it must "
                            "have matched before the node announces itself ready (default 1)",
                            match_counts, dynamic=True),
    "rt_priority": Param(0, "SCHED_FIFO priority the node's threads take once it is ready "
                         "(0: normal scheduling); needs root, CAP_SYS_NICE or an rtprio "
                         "limit", rt_priority_range),
}
"""Parameters every node declares."""


SCENARIO_PARAMS = {
    "scenario": Param("III", f"shipped scenario id ({', '.join(shipped_scenario_ids())}) or "
                      "a scenario YAML path: what the node builds its own part of the run "
                      "from"),
    "duration": Param(0.0, "simulated seconds of the run (0: the scenario's duration)",
                      non_negative),
    "overrides": Param("{}", "last resort for other scenario keys: a JSON object of dotted "
                       "keys, as eely sim --set (keys gains.* go to the gains)"),
}
"""Parameters of every node that builds part of a run from the scenario."""


END_PARAMS = {
    "end_with_run": Param(True, "exit 0 once the run's simulator has ended (its status "
                          "publisher is gone from the graph); false: run until stopped (a "
                          "vehicle's driver never ends)"),
}
"""Parameter of the nodes that serve a run without ending it (reference, controller,
supervisor, live markers)."""

COMMAND_LIMIT_PARAMS = {
    "max_thrust": Param(InputLimits().max_thrust, "largest accepted thruster force [N]; a "
                        "command beyond it is refused (the estimator: set it as the "
                        "simulator's or the driver's)", positive),
    "max_torque": Param(InputLimits().max_torque, "largest accepted joint torque [N m]; a "
                        "command beyond it is refused (the estimator: set it as the "
                        "simulator's or the driver's)", positive),
}
"""What the simulator accepts of a command (beyond it: refused, its timeout policy applies).
The estimator node takes the same values, so that it predicts with what was applied."""


def one_of(*choices: str) -> Callable[[Any], str | None]:
    """Validator: one of the given strings."""
    @constrained(f"one of {', '.join(choices)}")
    def check(v: Any) -> str | None:
        return None if v in choices else f"must be one of {', '.join(choices)}, got {v!r}"
    return check


LOAD_SAY_S = 3.0
"""Wall seconds of a node's warm-up after which it says it is loading (compiling) kernels."""
LOAD_EVERY_S = 15.0
"""Wall seconds between its later messages while the kernels still load."""

NORMAL_THREADS = ("dds.asyn",)
"""Name prefixes of the threads a node's SCHED_FIFO priority leaves at normal scheduling in
a simulated-time run: Fast DDS's asynchronous senders (:meth:`EelyNode.take_rt_priority`)."""


def _thread_name(tid: str) -> str:
    """The name of thread ``tid`` of this process ('' if it has gone)."""
    try:
        with open(f"/proc/self/task/{tid}/comm") as fh:
            return fh.read().strip()
    except OSError:
        return ""


class EelyNode(Node):
    """Base of every Eely node: declared, validated parameters and throttled warnings.

    Subclasses list their parameters in ``PARAMS``; values from a parameter file or the
    command line are validated once at start (a bad one stops the node with the reason) and
    on every later change (rejected with the reason, the old value kept).
    """

    NAME = ""
    """The node's name in the ROS graph (each subclass's own)."""
    PARAMS: dict[str, Param] = {}
    ends_run = False
    """Whether the node ends the run by itself (sets ``finished``): the simulator after its
    steps, the recorder once every topic is complete. :func:`run_nodes` spins until every
    such node of the process is finished."""

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self.all_params = {**BASE_PARAMS, **self.PARAMS}
        for pname, spec in self.all_params.items():
            self._accept_override(pname, spec)
            self.declare_parameter(pname, spec.default, spec.descriptor())
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.finished = False
        self.exit_code = 0
        self.stop_signal = ""
        """The signal that stopped the node (``SIGINT``, ``SIGTERM``), once it did."""
        self.rejected = 0
        self._warned: dict[str, float] = {}
        self._trace: list[tuple[str, int, int]] | None = (
            [] if os.environ.get("EELY_TRACE_DIR") else None)
        if "end_with_run" in self.all_params and self.p("end_with_run"):
            self._end_with_simulator()

    # Topics: every name of the run (RUN_TOPIC_ROOTS) is written absolute
    # (``/eely/state/joints``, ``/clock``) and taken relative to the node's namespace, so
    # that a run in namespace ``/a`` has its own ``/a/eely/...`` and ``/a/clock`` (rclpy's
    # time source subscribes through create_subscription too); in the default namespace the
    # names are the same. ROS's own topics (``/parameter_events``, ``/rosout``) stay global.

    @staticmethod
    def relative(topic: str) -> str:
        """A run topic relative to the node's namespace (the leading ``/`` dropped)."""
        if topic in RUN_TOPIC_ROOTS or topic.startswith("/eely/"):
            return topic[1:]
        return topic

    def canonical(self, resolved: str) -> str:
        """The suite's name of a resolved topic: ``/a/eely/state/joints`` -> ``/eely/...``."""
        ns = self.get_namespace()
        return resolved[len(ns):] if ns != "/" and resolved.startswith(ns + "/") else resolved

    def create_publisher(self, msg_type: Any, topic: str, *args: Any,
                         **kwargs: Any) -> Any:
        """rclpy's, on ``topic`` in this node's namespace (:meth:`relative`)."""
        return super().create_publisher(msg_type, self.relative(topic), *args, **kwargs)

    def create_subscription(self, msg_type: Any, topic: str, *args: Any,
                            **kwargs: Any) -> Any:
        """rclpy's, on ``topic`` in this node's namespace (:meth:`relative`)."""
        return super().create_subscription(msg_type, self.relative(topic), *args, **kwargs)

    def get_publishers_info_by_topic(self, topic_name: str, no_mangle: bool = False
                                     ) -> list[Any]:
        """rclpy's, for ``topic_name`` in this node's namespace (:meth:`relative`)."""
        return super().get_publishers_info_by_topic(self.relative(topic_name), no_mangle)

    def count_publishers(self, topic: str) -> int:
        """rclpy's, for ``topic`` in this node's namespace (:meth:`relative`)."""
        return int(super().count_publishers(self.relative(topic)))

    def _accept_override(self, name: str, spec: Param) -> None:
        """Check the value given for ``name`` (file or command line) before it is declared.

        An integer given for a number (``-p duration:=2``) is taken as that number; any
        other type, or a value the validator refuses, stops the node with one line
        (``NodeParameterError``) instead of rclpy's traceback.
        """
        given = self._parameter_overrides.get(name)
        if given is None:
            return
        value = given.value
        want = type(spec.default)
        if want is float and given.type_ == Parameter.Type.INTEGER:
            value = float(value)
            self._parameter_overrides[name] = Parameter(name, Parameter.Type.DOUBLE, value)
        elif given.type_ != Parameter.Type.from_parameter_value(spec.default):
            kind = {bool: "true or false", int: "an integer (e.g. 3)",
                    float: "a number (e.g. 2.0)", str: "a string"}.get(want, "a list")
            raise NodeParameterError(f"parameter {name}: must be {kind}, got {value!r}")
        reason = spec.check(value)
        if reason:
            raise NodeParameterError(f"parameter {name}: {reason}")

    def _end_with_simulator(self, period_s: float = 0.25) -> None:
        """Finish (exit 0) once the simulator's status publisher, seen before, is gone.

        The simulator exits after its last step (or when it stops the run early); the nodes
        that serve it end with it. A vehicle's driver publishes no simulator status: then
        this never fires.
        """
        from eely_msgs_py.topics import SIM_STATUS

        seen = [False]

        def check() -> None:
            if self.count_publishers(SIM_STATUS) > 0:
                seen[0] = True
            elif seen[0] and not self.finished:
                self.finished = True
                timer.cancel()
                self.get_logger().info("the simulator has ended the run: exiting "
                                       "(end_with_run)")

        timer = self.wall_timer(period_s, check)

    def trace(self, event: str, stamp: int) -> None:
        """Record ``(event, stamp, monotonic ns)`` when ``EELY_TRACE_DIR`` is set (benchmarks)."""
        if self._trace is not None:
            self._trace.append((event, stamp, time.monotonic_ns()))

    def flush_trace(self) -> None:
        """Write the trace to ``$EELY_TRACE_DIR/<node>.trace`` (one event per line)."""
        if not self._trace:
            return
        path = os.path.join(os.environ["EELY_TRACE_DIR"], f"{self.get_name()}.trace")
        with open(path, "w") as fh:
            fh.writelines(f"{e} {s} {t}\n" for e, s, t in self._trace)

    def wall_timer(self, period_s: float, callback: Callable[[], None]) -> Any:
        """A timer on the steady (wall) clock, whatever ``use_sim_time`` says."""
        return self.create_timer(period_s, callback,
                                 clock=RosClock(clock_type=ClockType.STEADY_TIME))

    def take_over_sim_time(self) -> bool:
        """Drop rclpy's own ``/clock`` subscription; :meth:`set_sim_time` drives the clock.

        With ``use_sim_time`` rclpy's time source subscribes ``/clock`` itself, keeping only
        the last tick (one may be overwritten before it is handled, under load), and costs
        one more delivery per step. A node
        that already receives every tick (:meth:`subscribe_clock`) or the stamp of every
        simulated step (the state topics, in lockstep) sets its simulated time from those
        instead. Returns whether the node runs on simulated time (and now drives it).
        """
        if not self.get_parameter("use_sim_time").value:
            return False
        source = getattr(self, "_time_source", None)
        own = getattr(source, "_clock_sub", None)
        if own is None:                       # rclpy internals differ: leave them alone
            return False
        self.destroy_subscription(own)
        source._clock_sub = None  # type: ignore[union-attr]
        self._sim_time_source = source
        return True

    def set_sim_time(self, stamp_ns: int) -> None:
        """Set the simulated time [ns] of this node's clock (after :meth:`take_over_sim_time`)."""
        from builtin_interfaces.msg import Time
        from rosgraph_msgs.msg import Clock

        source = getattr(self, "_sim_time_source", None)
        if source is not None:
            sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
            source.clock_callback(Clock(clock=Time(sec=sec, nanosec=nanosec)))

    def subscribe_clock(self, callback: Callable[[int], None],
                        repeats: bool = False) -> Any:
        """Subscribe ``/clock`` (raw, keep last 1000), driving this node's ROS clock with it.

        ``callback(stamp_ns)`` runs on every tick, after the clock is set; the time source's
        own subscription is dropped (:meth:`take_over_sim_time`), so that there is one
        reliable ``/clock`` delivery per step instead of two. Ticks that are not a valid,
        increasing stamp are rejected (``StampGuard``); with ``repeats`` a tick that does not
        increase still reaches ``callback`` (the clock is left where it is), for a node that
        can answer it again (the reference node, after a foreign tick took its place).
        """
        from rosgraph_msgs.msg import Clock

        from eely_msgs_py.cdr import header_stamp_ns
        from eely_msgs_py.errors import MessageError
        from eely_msgs_py.topics import CLOCK, LOOP_SUB_QOS
        from eely_msgs_py.validation import StampGuard

        self.take_over_sim_time()
        guard = StampGuard(CLOCK)

        def on_clock(data: bytes) -> None:
            try:
                stamp = header_stamp_ns(data)
                guard.check(stamp)
            except MessageError as exc:
                if not (repeats and len(data) >= 12):
                    self.reject(str(exc))
                    return
                callback(stamp)               # a repeat: answered again, time stays
                return
            self.set_sim_time(stamp)
            callback(stamp)

        return self.create_subscription(Clock, CLOCK, on_clock, qos_profile(LOOP_SUB_QOS),
                                        raw=True)

    def expected_matches(self, topic: str, default: int = 1) -> int:
        """Endpoints the node's publisher or subscription of ``topic`` must have matched.

        ``expect_matches`` gives them per topic; ``default`` is used for any other.
        """
        return int(json.loads(self.p("expect_matches") or "{}").get(topic, default))

    def loading_kernels(self, load: Callable[[], object]) -> None:
        """Run ``load`` (the node's warm-up, which loads its numerical kernels), saying so.

        Loading takes about a second; on the first start after an install or a change of
        the kernels they are compiled, which takes minutes. After :data:`LOAD_SAY_S` the node
        logs what it is doing, again every :data:`LOAD_EVERY_S`, and how long it took.
        """
        done = threading.Event()
        t0 = time.monotonic()

        def say() -> None:
            wait = LOAD_SAY_S
            while not done.wait(wait):
                self.get_logger().info(
                    f"loading the numerical kernels: {time.monotonic() - t0:.0f} s (the first "
                    "start after an install or a change of them compiles them: a few "
                    "minutes of a core; later starts take about a second)")
                wait = LOAD_EVERY_S

        thread = threading.Thread(target=say, name="eely-kernel-load", daemon=True)
        thread.start()
        try:
            load()
        finally:
            done.set()
            thread.join()
        took = time.monotonic() - t0
        if took > LOAD_SAY_S:
            self.get_logger().info(f"numerical kernels ready after {took:.0f} s")

    def announce_when_connected(self, subscriptions: Sequence[Any],
                                publishers: Sequence[Any]) -> None:
        """Announce ready once the node's loop endpoints are matched at the DDS level.

        Every subscription and every publisher must have matched its expected number of
        endpoints (:meth:`expected_matches`, default 1): a sample sent before both sides
        have matched is not delivered, and the lockstep loop would wait for it. What is
        still missing is said (:meth:`report_wait`), with the endpoints the ROS graph lists
        when it lists more than have matched (:meth:`unmatched`).
        """
        ends = ([(s, s.get_publisher_count, "a publisher", self.get_publishers_info_by_topic)
                 for s in subscriptions]
                + [(p, p.get_subscription_count, "a subscriber",
                    self.get_subscriptions_info_by_topic) for p in publishers])

        def check() -> None:
            want = self.expected_matches
            counted = [(e, count(), kind, peers) for e, count, kind, peers in ends]
            short = [c for c in counted if c[1] < want(self.canonical(c[0].topic_name))]
            if not short:
                timer.cancel()
                self.announce_ready()
                self.get_logger().info("connected: every input and output is matched")
                return
            self.report_wait(lambda: "; ".join(
                f"{kind} of {e.topic_name} ({n}/{want(self.canonical(e.topic_name))} matched"
                f"{self.unmatched(len(peers(e.topic_name)), n)})" for e, n, kind, peers in short))

        timer = self.wall_timer(0.02, check)

    @staticmethod
    def unmatched(listed: int, matched: int) -> str:
        """What to add to a wait for an endpoint's peers when DDS has matched fewer.

        ``", N in the ROS graph: ..."`` when the graph lists more peers (``listed``: a
        publisher's subscribers, a subscription's publishers) than the ``matched`` ones.
        Such a peer exists but is not connected: its QoS is incompatible (a
        ``transient_local`` subscription and a ``volatile`` publisher, a ``reliable``
        subscription and a ``best_effort`` publisher), or the middleware's discovery has
        not matched the two yet. Empty when the graph lists no more than are matched.
        """
        if listed <= matched:
            return ""
        return (f", {listed} in the ROS graph: an incompatible QoS, or not yet matched by "
                f"the middleware")

    def watch_publishers(self, allowed: Mapping[str, Collection[str]],
                         on_foreign: Callable[[str, str], None] | None = None,
                         period_s: float = 0.5) -> set[tuple[str, str]]:
        """Notice publishers of ``allowed``'s topics whose node is not listed (each once).

        Every ``period_s`` the graph is read; a publisher whose node name is not allowed for
        the topic is logged with its full name and handed to ``on_foreign(topic, node)``. An
        endpoint discovered before its node's name (:data:`UNKNOWN_NODE_NAME`, for a moment
        after it appears) is looked at again at the next check.
        Returns the (live) set of ``(topic, node)`` noticed so far.
        """
        seen: set[tuple[str, str]] = set()

        def check() -> None:
            for topic, names in allowed.items():
                for info in self.get_publishers_info_by_topic(topic):
                    if info.node_name == UNKNOWN_NODE_NAME:
                        continue             # discovered before its node's name: next time
                    node = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
                    if info.node_name in names or (topic, node) in seen:
                        continue
                    seen.add((topic, node))
                    self.get_logger().warning(
                        f"foreign publisher on {topic}: node {node} (expected only "
                        f"{', '.join(sorted(names)) or 'none'})")
                    if on_foreign is not None:
                        on_foreign(topic, node)

        self.wall_timer(period_s, check)
        return seen

    def report_wait(self, what: str | Callable[[], str]) -> None:
        """Say what the node waits for, after :data:`WAIT_FIRST_S`, then every WAIT_REPORT_S.

        Call it on every check; :meth:`wait_over` once the wait is over. ``what`` may be a
        function that makes the text, called only when it is said.
        """
        now = time.monotonic()
        since: float | None = getattr(self, "_wait_since", None)
        if since is None:                  # a wait that ends within WAIT_FIRST_S says nothing
            self._wait_since: float | None = now
            self._wait_said = now - WAIT_REPORT_S + WAIT_FIRST_S
            return
        if now - self._wait_said >= WAIT_REPORT_S:
            self._wait_said = now
            text = what() if callable(what) else what
            self.get_logger().info(f"waiting {now - since:.0f} s for {text}")

    def wait_over(self) -> None:
        """The wait :meth:`report_wait` spoke of is over."""
        self._wait_since = None

    def take_rt_priority(self) -> bool:
        """Give the threads of this process SCHED_FIFO ``rt_priority`` (if set).

        Called once the node is warmed up and connected, so that loading and discovery
        run at normal priority. In a run on simulated time, every thread but Fast DDS's
        asynchronous senders (:data:`NORMAL_THREADS`): one of those retries without pause
        while a reader's queue is full, and at SCHED_FIFO it would take the CPU from that
        very reader (the recorder, a monitor: normal processes), which then never drains
        its queue; the lockstep waits for the recorder instead. On the wall clock
        (:meth:`on_wall_clock`) the senders carry the answers that must come within the
        step, and at normal priority the loop's other threads keep them from the CPU until
        a publisher's queue is full and a publish fails: every thread then. Returns
        whether it did; where it is not permitted the node keeps normal scheduling and
        warns.
        """
        priority = int(self.p("rt_priority"))
        if priority <= 0:
            return False
        normal = () if self.on_wall_clock() else NORMAL_THREADS
        try:
            for tid in os.listdir("/proc/self/task"):
                if normal and _thread_name(tid).startswith(normal):
                    continue
                os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError) as exc:
            self.get_logger().warning(f"rt_priority {priority}: not permitted ({exc}); "
                                      f"normal scheduling (needs root, CAP_SYS_NICE or an "
                                      f"rtprio limit of at least {priority})")
            return False
        self.get_logger().info(f"running SCHED_FIFO priority {priority}")
        return True

    def on_wall_clock(self) -> bool:
        """Whether the node serves a run at the real rate: not on simulated time."""
        return not self.get_parameter("use_sim_time").value

    def announce_ready(self) -> None:
        """Latch ``/eely/ready`` with this node's name (it is warmed up and subscribed)."""
        from std_msgs.msg import String

        from eely_msgs_py.topics import READY, READY_QOS

        if getattr(self, "_ready_pub", None) is None:
            self.take_rt_priority()
            self._ready_pub = self.create_publisher(String, READY, qos_profile(READY_QOS))
        self._ready_pub.publish(String(data=self.get_name()))

    def p(self, name: str) -> Any:
        """Current value of a declared parameter."""
        return self.get_parameter(name).value

    def command_limits(self) -> InputLimits:
        """The :data:`COMMAND_LIMIT_PARAMS`' limits (a node that declares them)."""
        return InputLimits(max_thrust=self.p("max_thrust"), max_torque=self.p("max_torque"))

    def load_scenario(self) -> tuple[Scenario, dict[str, Any]]:
        """The validated scenario of the :data:`SCENARIO_PARAMS`, and the gains overrides.

        Raises ``ScenarioError`` (a ``ValueError``) naming the field: the node then exits 2.
        """
        over = overrides_from_json(self.p("overrides"))
        sc_over, gains_over = split_overrides(over)
        duration = float(self.p("duration"))
        return load_scenario(self.p("scenario"), sc_over, duration or None), gains_over

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for param in params:
            spec = self.all_params.get(param.name)
            if spec is None:
                continue
            reason = spec.check(param.value)
            if reason:
                return SetParametersResult(successful=False, reason=f"{param.name}: {reason}")
        return SetParametersResult(successful=True)

    def reject(self, what: str) -> None:
        """Count a rejected input and warn about it (throttled)."""
        self.rejected += 1
        self.warn_every(THROTTLE_S, "reject", lambda: f"rejected: {what} (kept the last valid "
                        f"input; {self.rejected} rejected so far)")

    def warn_every(self, period_s: float, key: str, text: Callable[[], str]) -> None:
        """Log ``text()`` as a warning at most once per ``period_s`` for ``key``.

        Cheap when it does not log: rclpy's own throttled logging inspects the caller's frame
        on every call, which a flood of bad input would pay every time.
        """
        now = time.monotonic()
        said = self._warned.get(key)
        if said is not None and now - said < period_s:
            return
        self._warned[key] = now
        self.get_logger().warning(text())

    def close(self) -> None:
        """Release resources before the node is destroyed (override)."""

    def release_samples(self, end: float) -> None:
        """Wait until every reliable reader has acknowledged what this node's run topics sent.

        A reliable writer that is destroyed at once can take unacknowledged samples with it
        (a sample a loaded reader missed is repaired from the writer's history, so only
        while the writer exists). Each publisher of a run topic waits in turn, until the
        monotonic instant ``end`` at most; a wait longer than two seconds is said, one that
        runs out is warned. A reader that has left needs no acknowledgement.
        """
        for pub in list(self.publishers):
            topic = self.canonical(pub.topic_name)
            if not (topic in RUN_TOPIC_ROOTS or topic.startswith("/eely/")):
                continue
            if pub.wait_for_all_acked(Duration(seconds=max(0.0, min(2.0, end - time.monotonic())))):
                continue
            left = end - time.monotonic()
            if left > 0:
                self.get_logger().info(f"waiting up to {left:.0f} s more for the subscribers "
                                       f"of {topic} to acknowledge the last samples")
            if left <= 0 or not pub.wait_for_all_acked(Duration(seconds=left)):
                self.get_logger().warning(f"{topic}: not every subscriber acknowledged the "
                                          f"last samples in time")


def announced_nodes(node: Node) -> set[str]:
    """Names of the nodes that have announced themselves on ``/eely/ready``.

    A node announces itself by creating its ``/eely/ready`` publisher (and latching its name
    on it); the graph's list of those publishers is what counts, so a latched message that
    is not delivered cannot stall a start.
    """
    from eely_msgs_py.topics import READY

    return {i.node_name for i in node.get_publishers_info_by_topic(READY)}


def make_executor() -> Any:
    """The executor of a node process: rclpy's EventsExecutor (callbacks never concurrent).

    It costs a fraction of the single-threaded executor's overhead per callback (graph RTF
    0.59 against 0.39 as separate processes here). ``EELY_EXECUTOR=single`` selects the
    single-threaded one.
    """
    import os

    if os.environ.get("EELY_EXECUTOR", "events") == "single":
        return SingleThreadedExecutor()
    from rclpy.experimental import EventsExecutor
    return EventsExecutor()


def finished_check(nodes: Sequence[EelyNode]) -> Callable[[], bool]:
    """Whether the process's nodes are finished: every node that ends the run, else any."""
    enders = [n for n in nodes if n.ends_run]
    if len(enders) == 1:
        only = enders[0]
        return lambda: only.finished
    if enders:
        return lambda: all(n.finished for n in enders)
    return lambda: any(n.finished for n in nodes)


class StopRequest:
    """SIGINT and SIGTERM as a request to stop the process's nodes, never an exception.

    rclpy's own handlers (and Python's default one) raise ``KeyboardInterrupt`` wherever the
    process is, which aborts it when that is inside the executor's C++ (``terminate called
    ... KeyboardInterrupt``, exit -6) and leaves a half-written bag when it is inside the
    recorder's close. Here a signal only sets :attr:`signal`: the spin loop sees it within
    one callback and the nodes close in order (the recorder finalises its bag). A second
    signal changes nothing.

    A stage of the stop that overruns names where it is, and a busy callback is cut:

    - a callback still busy :attr:`GRACE_S` after the first signal (a kernel compiling on a
      node's start) is not waited for: the process says so and exits 0 at once (the
      recorder's callbacks are short: it always closes its bag);
    - the nodes' close (the bag's finalisation, the last samples' acknowledgement) still
      running :attr:`CLOSE_REPORT_S` after the spin ended on a signal writes every
      thread's stack to stderr, and goes on;
    - once the nodes are closed, a teardown (the nodes' destruction, rclpy's shutdown,
      the interpreter's exit) still running :attr:`TEARDOWN_S` later writes every
      thread's stack to stderr, and goes on (the middleware's teardown can take seconds;
      nothing is lost by waiting, and a launcher stops a node that does not end).

    The stacks are Python's ``faulthandler`` (``Timeout (0:00:02.500000)!``, then each
    thread, most recent call first), written by its own thread, in the node's log.
    SIGUSR1 writes them at any time, even while the interpreter is held in a call into
    C++ (where no Python handler, of a signal or a timer, runs): the launcher sends it
    to a node it has to escalate to SIGTERM.
    """

    GRACE_S = 3.0
    CLOSE_REPORT_S = 2.5
    TEARDOWN_S = 3.0

    def __init__(self) -> None:
        self.signal: int | None = None
        self.done = False
        self._timer: threading.Timer | None = None

    def install(self) -> None:
        """Take SIGINT and SIGTERM for this process (call before rclpy.init)."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)
        faulthandler.register(signal.SIGUSR1, file=sys.__stderr__ or sys.stderr)

    def _on_signal(self, signum: int, frame: object) -> None:
        if self.signal is not None:
            return
        self.signal = signum
        if self.done:                    # stopping by itself already: nothing to cut
            return
        self._timer = threading.Timer(self.GRACE_S, self._force)
        self._timer.daemon = True
        self._timer.start()
        try:            # at the node's SCHED_FIFO priority, if it took one: else it starves
            os.sched_setscheduler(self._timer.native_id or 0, os.sched_getscheduler(0),
                                  os.sched_getparam(0))
        except (OSError, AttributeError):
            pass

    def _force(self) -> None:
        if self.done:
            return
        sys.stderr.write(f"eely: still busy {self.GRACE_S:g} s after "
                         f"{signal.Signals(self.signal or signal.SIGINT).name}; exiting now\n")
        sys.stderr.flush()
        os._exit(0)

    @staticmethod
    def _watch(timeout: float) -> None:
        """Write every thread's stack to stderr in ``timeout`` s (unless watched again)."""
        faulthandler.dump_traceback_later(timeout, file=sys.__stderr__ or sys.stderr)

    def finish(self) -> None:
        """The spin has ended: no forced exit any more; after a signal, the close is watched."""
        self.done = True
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
            self._watch(self.CLOSE_REPORT_S)

    def closed(self) -> None:
        """The nodes are closed: the rest of the process's life is watched (:attr:`TEARDOWN_S`)."""
        self.finish()
        self._watch(self.TEARDOWN_S)

    def ignore_from_now(self) -> None:
        """Ignore SIGINT and SIGTERM for the rest of the process (its exit).

        The interpreter's finalisation puts the default handlers back, and a signal then
        (launch's SIGINT to a node that is exiting by itself, a user's second Ctrl-C) would
        kill the process (exit -2) that is ending cleanly.
        """
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)


def spin_until(executor: Any, finished: Callable[[], bool],
               stop: StopRequest | None = None) -> None:
    """Spin one callback at a time until ``finished()``, a stop request or rclpy's shutdown.

    Once the context is shut down (``rclpy.shutdown``) the executor's next ``spin_once``
    raises (rclpy wakes a waiting executor on shutdown), and this returns; a signal
    (``stop``) is seen after the callback it arrived in, or within the 50 ms wait. It does
    not ask ``rclpy.ok()`` before every callback: that would add a tenth to the cost of a
    small message's callback, and the recorder takes nine of them a step. An exception
    while the context is still up is the callback's own, raised.
    """
    try:
        while not finished() and (stop is None or stop.signal is None):
            executor.spin_once(timeout_sec=0.05)
    except Exception:
        if rclpy.ok():
            raise


ACK_WAIT_S = 10.0
"""Longest wall time a process's nodes wait, in all, for their last samples to be
acknowledged once the run is over (:meth:`EelyNode.release_samples`)."""
STOP_ACK_WAIT_S = 1.0
"""The same wait when a signal stopped the process (every process is gone within seconds;
the recorder, stopped after the loop's nodes, keeps what it got)."""


def run_nodes(factory: Callable[[], Sequence[EelyNode]], args: Sequence[str] | None = None,
              drain_s: float = 0.0) -> int:
    """Initialise rclpy, build the nodes, spin until they are finished or stopped; exit code.

    The nodes are finished when every node that ends the run (``ends_run``) is, or, in a
    process without such a node, when any is. SIGINT or SIGTERM (once or more) stops them
    cleanly (:class:`StopRequest`): each node closes (the recorder finalises its bag) and
    the process exits 0.

    ``drain_s``: wall seconds to keep spinning after a node finished (so that nodes in the
    same process receive the last messages).
    """
    stop = StopRequest()
    stop.install()
    try:
        rclpy.init(args=list(args) if args is not None else None,
                   signal_handler_options=SignalHandlerOptions.NO)
    except RuntimeError as exc:          # rcl's argument parser (RCLError)
        sys.stderr.write(f"error: the ROS arguments cannot be parsed: {exc}\n")
        if any("overrides:=" in a for a in args or sys.argv):
            sys.stderr.write("(a JSON value such as overrides must be quoted as a string: "
                             "-p \"overrides:='{\\\"duration\\\": 10.0}'\"; common values "
                             "are typed parameters: -p duration:=10.0)\n")
        return 2
    nodes: Sequence[EelyNode] = ()
    code = 0
    try:
        try:
            nodes = factory()
        except ValueError as exc:        # bad configuration: named field and range
            sys.stderr.write(f"error: {exc}\n")
            return 2
        executor = make_executor()
        for n in nodes:
            executor.add_node(n)
        spin_until(executor, finished_check(nodes), stop)
        end = time.monotonic() + drain_s
        while stop.signal is None and rclpy.ok() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.02)
        stop.finish()                    # each node's close has its own bound
        code = 0 if stop.signal is not None else max((n.exit_code for n in nodes), default=0)
        if stop.signal is not None:
            for n in nodes:
                n.stop_signal = signal.Signals(stop.signal).name
                n.get_logger().info(f"stopping: {n.stop_signal}")
    except ExternalShutdownException:
        code = 0
    finally:
        end = time.monotonic() + (STOP_ACK_WAIT_S if stop.signal is not None else ACK_WAIT_S)
        try:
            for n in nodes:
                n.close()
                if rclpy.ok():
                    n.release_samples(end)
                n.flush_trace()
        finally:
            stop.closed()
            for n in nodes:
                n.destroy_node()
            rclpy.try_shutdown()
            stop.ignore_from_now()
    return code
