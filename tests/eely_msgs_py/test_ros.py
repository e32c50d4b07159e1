"""The node processes' spin loop: it ends when the nodes are done or rclpy shuts down."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import pytest

from eely_msgs_py.ros import finished_check, make_executor, spin_until

DOMAIN = 58


@pytest.fixture(params=["events", "single"])
def ros(request, monkeypatch):
    """rclpy initialised on this test's domain (shut down afterwards, if still up), with
    each executor :func:`make_executor` makes (``EELY_EXECUTOR``)."""
    import rclpy

    monkeypatch.setenv("EELY_EXECUTOR", request.param)

    rclpy.init(domain_id=DOMAIN)
    try:
        yield rclpy
    finally:
        rclpy.try_shutdown()


def test_spin_until_stops_at_the_callback_that_finishes(ros):
    node = ros.create_node("eely_spin_probe")
    calls = []

    def tick() -> None:
        calls.append(time.monotonic())

    node.create_timer(0.001, tick)
    executor = make_executor()
    executor.add_node(node)
    spin_until(executor, lambda: len(calls) >= 5)
    assert len(calls) == 5          # asked after every callback: none runs after the fifth
    executor.remove_node(node)
    node.destroy_node()


def test_spin_until_returns_once_rclpy_shuts_down(ros):
    node = ros.create_node("eely_spin_idle")
    executor = make_executor()
    executor.add_node(node)
    stopper = threading.Timer(0.3, ros.shutdown)
    t0 = time.monotonic()
    stopper.start()
    spin_until(executor, lambda: False)            # nothing to do: only the shutdown ends it
    waited = time.monotonic() - t0
    stopper.join()
    assert not ros.ok()
    assert 0.25 <= waited < 3.0, waited


def test_spin_until_raises_a_callbacks_error_while_rclpy_is_up(ros):
    node = ros.create_node("eely_spin_error")

    def fail() -> None:
        raise ValueError("the callback's own error")

    node.create_timer(0.001, fail)
    executor = make_executor()
    executor.add_node(node)
    with pytest.raises(ValueError, match="the callback's own error"):
        spin_until(executor, lambda: False)
    assert ros.ok()
    executor.remove_node(node)
    node.destroy_node()


def _done_once_finished(check, node) -> None:
    """``check()`` is false until ``node`` finishes, then true."""
    assert not check()
    node.finished = True
    assert check()


def test_finished_check_waits_for_every_node_that_ends_the_run():
    sim = SimpleNamespace(ends_run=True, finished=False)
    recorder = SimpleNamespace(ends_run=True, finished=False)
    other = SimpleNamespace(ends_run=False, finished=True)     # finished, but not an ender
    _done_once_finished(finished_check([sim, other]), sim)
    _done_once_finished(finished_check([sim, recorder, other]), recorder)
    # a process without a node that ends the run is done when any of its nodes is
    a = SimpleNamespace(ends_run=False, finished=False)
    b = SimpleNamespace(ends_run=False, finished=False)
    _done_once_finished(finished_check([a, b]), b)


class _ParamNode:
    """An EelyNode with a few typed parameters, built in this process."""

    @staticmethod
    def make(ros, **given):
        from rclpy.parameter import Parameter

        from eely_msgs_py.ros import SCENARIO_PARAMS, EelyNode, Param, one_of, positive

        class Probe(EelyNode):
            PARAMS = {**SCENARIO_PARAMS,
                      "timeout": Param(2.0, "wall seconds", positive, dynamic=True),
                      "policy": Param("hold", "what to do", one_of("hold", "zero"))}

        return Probe("eely_param_probe",
                     parameter_overrides=[Parameter(k, value=v) for k, v in given.items()])


def test_an_integer_given_for_a_number_is_that_number(ros):
    node = _ParamNode.make(ros, duration=2, timeout=3)
    assert node.p("duration") == 2.0 and isinstance(node.p("duration"), float)
    assert node.p("timeout") == 3.0
    node.destroy_node()


@pytest.mark.parametrize("given,message", [
    ({"duration": "abc"}, "parameter duration: must be a number (e.g. 2.0), got 'abc'"),
    ({"duration": -1.0}, "parameter duration: must be in [0, inf), got -1.0"),
    ({"policy": 3}, "parameter policy: must be a string, got 3"),
    ({"policy": "drop"}, "parameter policy: must be one of hold, zero, got 'drop'"),
])
def test_a_bad_value_is_one_line_naming_the_parameter(ros, given, message):
    from eely_msgs_py.errors import NodeParameterError

    with pytest.raises(NodeParameterError) as err:
        _ParamNode.make(ros, **given)
    assert str(err.value) == message


def test_descriptors_carry_ranges_and_what_is_read_only(ros):
    from rclpy.parameter import Parameter

    node = _ParamNode.make(ros)
    d = {n: node.describe_parameter(n) for n in ("duration", "timeout", "policy", "scenario",
                                                 "rt_priority")}
    assert d["duration"].read_only and d["scenario"].read_only and d["policy"].read_only
    assert not d["timeout"].read_only
    assert d["duration"].additional_constraints == "a number in [0, inf)"
    assert d["duration"].floating_point_range[0].from_value == 0.0
    assert d["timeout"].additional_constraints == "a number in (0, inf)"
    assert d["policy"].additional_constraints == "one of hold, zero"
    assert (d["rt_priority"].integer_range[0].from_value,
            d["rt_priority"].integer_range[0].to_value) == (0, 99)
    assert all(x.description for x in d.values())
    # a run's definition cannot change under it; what the node reads live can
    assert not node.set_parameters([Parameter("duration", value=5.0)])[0].successful
    assert node.set_parameters([Parameter("timeout", value=4.0)])[0].successful
    bad = node.set_parameters([Parameter("timeout", value=-4.0)])[0]
    assert not bad.successful and "timeout" in bad.reason
    node.destroy_node()


def test_every_numeric_parameter_of_every_node_has_its_range_described():
    """What ``ros2 param describe`` shows for each node's numbers: a constraint text."""
    from eely_bringup.recorder import RecorderNode
    from eely_bringup.viz_node import VizNode
    from eely_msgs_py.ros import BASE_PARAMS
    from eely_osf_controller.nodes import ControllerNode, SupervisorNode
    from eely_reference.node import ReferenceNode
    from eely_sim_node.node import SimNode

    for cls in (SimNode, ControllerNode, SupervisorNode, ReferenceNode, RecorderNode, VizNode):
        for name, spec in {**BASE_PARAMS, **cls.PARAMS}.items():
            d = spec.descriptor()
            assert d.description, (cls.__name__, name)
            if isinstance(spec.default, int | float) and not isinstance(spec.default, bool):
                assert d.additional_constraints, (cls.__name__, name)


def test_a_signal_is_a_stop_request_not_an_exception(capfd):
    """SIGINT (twice) and SIGTERM set the request; nothing is raised in the process. Once
    its callbacks have ended, a close still running ``CLOSE_REPORT_S`` later writes where
    every thread is (here: this test's sleep)."""
    import faulthandler
    import os
    import signal

    from eely_msgs_py.ros import StopRequest

    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    stop = StopRequest()
    try:
        stop.install()
        os.kill(os.getpid(), signal.SIGINT)
        os.kill(os.getpid(), signal.SIGINT)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)
        assert stop.signal == signal.SIGINT           # the first one, the others changed nothing
        stop.finish()                                 # stopped in time: no forced exit
        time.sleep(StopRequest.GRACE_S + 0.2)
        err = capfd.readouterr().err
        assert StopRequest.CLOSE_REPORT_S < StopRequest.GRACE_S + 0.2
        assert "Timeout (0:00:02.500000)!" in err and "most recent call first" in err, err
        assert "test_a_signal_is_a_stop_request_not_an_exception" in err, err
    finally:
        stop.finish()
        faulthandler.cancel_dump_traceback_later()
        for s, h in before.items():
            signal.signal(s, h)


STUCK_NODE = """
import ctypes, sys, time
from eely_msgs_py.ros import EelyNode, run_nodes

STAGE = sys.argv[1]


class Stuck(EelyNode):
    def __init__(self):
        super().__init__("eely_stuck")
        self.ticks = 0
        self.wall_timer(0.05, self.tick)

    def tick(self):
        self.ticks += 1
        if self.ticks == 1:
            print("up", flush=True)
        if self.ticks == 3 and STAGE == "callback":
            time.sleep(30)
        if self.ticks == 3 and STAGE == "callback-in-c":   # a deadlock that keeps the GIL
            mutex = ctypes.create_string_buffer(64)
            lock = ctypes.PyDLL(None).pthread_mutex_lock
            lock(mutex)
            lock(mutex)

    def close(self):
        super().close()
        if STAGE == "close":
            time.sleep(3.5)

    def destroy_node(self):
        if STAGE == "teardown":
            time.sleep(3.5)
        super().destroy_node()


sys.exit(run_nodes(lambda: [Stuck()]))
"""
"""A node process (``python -c STUCK_NODE <stage>``) slow at one stage of its stop: a
callback that sleeps 30 s, or is held in C for ever (keeping the interpreter), a close or a
teardown of 3.5 s, or none (``none``). It prints ``up`` once it spins."""


def start_stuck_node(stage: str, domain: int, log=None):
    """The :data:`STUCK_NODE` process, once it spins (output to ``log`` if given)."""
    import subprocess
    import sys

    from tests.eely_bringup.graph_helpers import ros_env, wait_until

    cmd = [sys.executable, "-c", STUCK_NODE, stage]
    if log is None:
        proc = subprocess.Popen(cmd, env=ros_env(domain), stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        assert proc.stdout is not None and proc.stdout.readline() == "up\n"  # "" if it exits
    else:
        with log.open("w") as out:                    # the process keeps its own copy
            proc = subprocess.Popen(cmd, env=ros_env(domain), stdout=out,
                                    stderr=subprocess.STDOUT)
        assert wait_until(lambda: "up" in log.read_text(), 120,
                          what=f"the {stage} node to spin"), log.read_text()
    time.sleep(0.3)                                   # at its third tick: stuck, if it is
    return proc


@pytest.mark.parametrize(("stage", "code", "said"), [
    ("none", 0, None),
    ("callback", 0, "eely: still busy 3 s after SIGINT; exiting now"),
    ("close", 0, "Timeout (0:00:02.500000)!"),
    ("teardown", 0, "Timeout (0:00:03)!"),
])
def test_a_stage_of_a_stop_that_overruns_names_where(stage, code, said):
    """SIGINT to a node process slow at one stage: a callback is cut at ``GRACE_S``; a
    close and a teardown are waited for, their stacks, which name the slow call, written at
    ``CLOSE_REPORT_S`` and ``TEARDOWN_S``."""
    import signal

    from eely_msgs_py.ros import StopRequest

    proc = start_stuck_node(stage, 56)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=30)
    took = time.monotonic() - t0
    assert proc.returncode == code, out
    bound = {"none": 2.0, "callback": StopRequest.GRACE_S + 1.0, "close": 3.5 + 2.0,
             "teardown": 3.5 + 2.0}[stage]
    assert took < bound, (took, out)
    if said is None:
        assert "Timeout" not in out, out
    else:
        assert said in out, out
    if stage in ("close", "teardown"):
        where = {"close": "in close", "teardown": "in destroy_node"}[stage]
        assert "most recent call first" in out and where in out, out
    assert "Traceback" not in out, out


_BURST_NODE = """
import array, sys
from std_msgs.msg import UInt8MultiArray
from eely_msgs_py.ros import EelyNode, run_nodes

class Burst(EelyNode):
    def __init__(self):
        super().__init__("eely_burst")
        self.out = self.create_publisher(UInt8MultiArray, "/eely/test/burst", {depth})
        self.wall_timer(0.05, self.send)

    def send(self):
        if self.finished or self.out.get_subscription_count() < 1:
            return
        for i in range({count}):
            self.out.publish(UInt8MultiArray(data=array.array("B", [i % 256]) * {size}))
        self.finished = True


sys.exit(run_nodes(lambda: [Burst()]))
"""


def test_a_node_that_ends_leaves_once_a_loaded_reader_has_every_sample(tmp_path):
    """A node publishes a burst (far more than a shared-memory segment holds) and ends at
    once: its process waits until the reliable reader, in another process, acknowledged
    every sample, so the reader gets all of them, in order."""
    import subprocess
    import sys

    from std_msgs.msg import UInt8MultiArray

    from eely_msgs_py.ros import qos_profile
    from eely_msgs_py.topics import QosSpec
    from tests.eely_bringup.graph_helpers import ros_env, wait_until
    from tests.eely_bringup.test_nodes import _Probe

    count, size, domain = 400, 64 * 1024, 59
    probe = _Probe(domain)
    got: list[int] = []
    probe.node.create_subscription(UInt8MultiArray, "/eely/test/burst",
                                   lambda m: got.append(m.data[0]),
                                   qos_profile(QosSpec("reliable", "volatile", count)))
    script = _BURST_NODE.format(depth=count, count=count, size=size)
    try:
        proc = subprocess.run([sys.executable, "-c", script], env=ros_env(domain),
                              capture_output=True, text=True, timeout=120, check=False)
        assert proc.returncode == 0, proc.stderr
        wait_until(lambda: len(got) >= count, 10.0)
    finally:
        probe.close()
    assert got == [i % 256 for i in range(count)], (len(got), proc.stderr)


_RT_NODE = """
import json, os, sys
import rclpy
from std_msgs.msg import String
from eely_msgs_py.ros import EelyNode

rclpy.init(args=["--ros-args", "-p", "rt_priority:=3", *sys.argv[1:]])
node = EelyNode("eely_rt_probe")
node.create_publisher(String, "/eely/test/rt", 10).publish(String(data="x"))
took = node.take_rt_priority()
policy = {}
for tid in os.listdir("/proc/self/task"):
    with open(f"/proc/self/task/{tid}/comm") as fh:
        policy[tid] = (fh.read().strip(), os.sched_getscheduler(int(tid)))
print(json.dumps({"took": took, "threads": list(policy.values())}))
node.destroy_node()
rclpy.shutdown()
"""


@pytest.mark.parametrize("sim_time", [True, False], ids=["simulated-time", "wall-clock"])
def test_a_real_time_node_leaves_the_dds_asynchronous_senders_at_normal_priority_on_sim_time(
        sim_time):
    """``rt_priority``: on simulated time every thread of the process runs SCHED_FIFO but
    Fast DDS's asynchronous senders, which would otherwise spin at that priority over a
    reader (a normal process) whose queue is full; on the wall clock (a driver's rate) the
    senders too, since they carry the answers due within the step."""
    import json
    import os
    import subprocess
    import sys

    from tests.eely_bringup.graph_helpers import ros_env

    out = subprocess.run([sys.executable, "-c", _RT_NODE, "-p",
                          f"use_sim_time:={str(sim_time).lower()}"], env=ros_env(57),
                         capture_output=True, text=True, timeout=60, check=False)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    threads = got["threads"]
    senders = [p for name, p in threads if name.startswith("dds.asyn")]
    others = [p for name, p in threads if not name.startswith("dds.asyn")]
    assert senders and others, threads
    if got["took"]:
        assert all(p == os.SCHED_FIFO for p in others), threads
        want = os.SCHED_OTHER if sim_time else os.SCHED_FIFO
        assert all(p == want for p in senders), threads
    else:                        # not permitted here: the node says so, nothing changes
        assert "not permitted" in out.stderr
        assert all(p == os.SCHED_OTHER for _, p in threads), threads


def test_a_long_warm_up_says_what_it_loads_and_how_long_it_took(ros, monkeypatch, capfd):
    from eely_msgs_py import ros as ros_module

    monkeypatch.setattr(ros_module, "LOAD_SAY_S", 0.2)
    monkeypatch.setattr(ros_module, "LOAD_EVERY_S", 0.3)
    node = _ParamNode.make(ros)
    ran = []
    node.loading_kernels(lambda: (time.sleep(1.0), ran.append(1)))
    node.loading_kernels(lambda: ran.append(2))          # a quick one says nothing
    node.destroy_node()
    err = capfd.readouterr().err
    assert ran == [1, 2]
    said = [line for line in err.splitlines() if "loading the numerical kernels" in line]
    assert 2 <= len(said) <= 4, err                      # at 0.2 s, then every 0.3 s
    assert "compiles them" in said[0]
    assert err.count("numerical kernels ready after") == 1, err


def test_a_wait_for_a_match_names_a_peer_the_graph_lists_but_dds_does_not_match(ros,
                                                                               monkeypatch,
                                                                               capfd):
    """A subscriber the ROS graph lists but DDS cannot match (it asks for transient_local
    durability of a volatile publisher): the node's wait says so, and it never announces
    itself; once a compatible subscriber comes, it connects."""
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from std_msgs.msg import String

    from eely_msgs_py import ros as ros_module

    monkeypatch.setattr(ros_module, "WAIT_FIRST_S", 0.2)
    monkeypatch.setattr(ros_module, "WAIT_REPORT_S", 0.3)
    node = _ParamNode.make(ros)
    pub = node.create_publisher(String, "/eely/test/unmatched", 10)
    other = ros.create_node("eely_unmatched_peer")
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    other.create_subscription(String, "/eely/test/unmatched", lambda m: None, latched)
    announced = []
    monkeypatch.setattr(node, "announce_ready", lambda: announced.append(1))
    node.announce_when_connected([], [pub])
    executor = make_executor()
    executor.add_node(node)
    executor.add_node(other)
    seen = ""
    end = time.monotonic() + 10.0
    while time.monotonic() < end and "in the ROS graph" not in seen:
        executor.spin_once(timeout_sec=0.05)
        seen += capfd.readouterr().err
    assert ("a subscriber of /eely/test/unmatched (0/1 matched, 1 in the ROS graph: an "
            "incompatible QoS, or not yet matched by the middleware)") in seen, seen
    assert not announced
    other.create_subscription(String, "/eely/test/unmatched", lambda m: None, 10)
    end = time.monotonic() + 10.0
    while time.monotonic() < end and not announced:
        executor.spin_once(timeout_sec=0.05)
    assert announced == [1]
    assert "in the ROS graph" not in capfd.readouterr().err
    executor.shutdown()
    other.destroy_node()
    node.destroy_node()
