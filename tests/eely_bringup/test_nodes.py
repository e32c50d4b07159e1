"""ROS 2 runtime, interface round trips, ament layout, replay, a real-driver stand-in, faults."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import yaml

from eely_msgs_py import RunMessages
from eely_msgs_py import topics as T
from tests.eely_bringup.graph_helpers import commands, eely, ros_env, spawn, stop, wait_until

JOINTS = tuple(f"joint{i}" for i in range(1, 9))
THRUSTERS = tuple(f"thruster{i}" for i in range(1, 8))


def test_this_environment_imports_rclpy_and_creates_a_node():
    code = ("import rclpy\nrclpy.init()\nn = rclpy.create_node('eely_probe')\n"
            "print(n.get_name(), rclpy.get_rmw_implementation_identifier())\n"
            "n.destroy_node(); rclpy.shutdown()\n")
    out = subprocess.run([sys.executable, "-c", code], env=ros_env(70), capture_output=True,
                         text=True, timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["eely_probe", "rmw_fastrtps_cpp"]


def test_our_bytes_equal_rclpy_serialization_both_ways():
    from rclpy.serialization import deserialize_message, serialize_message

    from eely_msgs_py.ros import message_class
    from tests.eely_msgs_py.test_cdr import COMPONENTS, _all

    msgs = RunMessages(JOINTS, THRUSTERS, COMPONENTS)
    _, encoded = _all(msgs, np.random.default_rng(5), 3_004_000_000)
    for topic, data in encoded.items():
        cls = message_class(T.TOPIC_TYPES[topic])
        msg = deserialize_message(data, cls)
        again = serialize_message(msg)
        # same layout and values; padding may differ (fastcdr leaves it unset, and may add
        # up to 8 trailing bytes)
        assert msgs.templates[topic].matches(again), topic
        assert deserialize_message(again, cls) == msg, topic
        ours = msgs.decode(topic, again, check=True)
        for name, value in msgs.decode(topic, data).items():
            np.testing.assert_array_equal(ours[name], value)
    js = deserialize_message(encoded[T.JOINTS], message_class(T.TOPIC_TYPES[T.JOINTS]))
    assert list(js.name) == list(JOINTS) and js.header.stamp.sec == 3


def test_ament_layout_lets_ros2_run_find_every_executable():
    from ament_index_python.packages import (
        get_package_prefix,
        get_package_share_directory,
        get_packages_with_prefixes,
    )

    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    if sys.prefix not in os.environ["AMENT_PREFIX_PATH"].split(os.pathsep):
        os.environ["AMENT_PREFIX_PATH"] += os.pathsep + sys.prefix
    expected = {"eely_sim_node": ["sim_node"], "eely_reference": ["reference_node"],
                "eely_osf_controller": ["controller_node", "supervisor_node", "estimator_node"],
                "eely_bringup": ["recorder", "eely"], "eely_msgs_py": []}
    assert set(expected) <= set(get_packages_with_prefixes())
    for pkg, exes in expected.items():
        prefix = Path(get_package_prefix(pkg))
        share = Path(get_package_share_directory(pkg))
        assert (share / "package.xml").read_text().count(f"<name>{pkg}</name>") == 1
        for exe in exes:
            path = prefix / "lib" / pkg / exe
            assert path.is_file() and os.access(path, os.X_OK), path
    # what `ros2 run eely_bringup eely scenarios` executes
    exe = Path(get_package_prefix("eely_bringup")) / "lib" / "eely_bringup" / "eely"
    out = subprocess.run([str(exe), "scenarios"], capture_output=True, text=True, timeout=120,
                         check=False)
    assert out.returncode == 0 and "III" in out.stdout, out.stderr
    assert (Path(get_package_share_directory("eely_bringup")) / "config" / "sim.yaml").exists()


def test_a_lib_executable_runs_with_its_environment_off_path(tmp_path):
    """``lib/<package>/<exe>`` runs with the interpreter it was installed with: started with
    a PATH that holds no Python of the environment (what ``ros2 run`` from another shell
    does), it imports the suite and refuses a bad value in one line."""
    from ament_index_python.packages import get_package_prefix

    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    exe = Path(get_package_prefix("eely_sim_node")) / "lib" / "eely_sim_node" / "sim_node"
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "ROS_DOMAIN_ID": "78",
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    out = subprocess.run([str(exe), "--ros-args", "-p", "duration:=-1.0"], env=env,
                         cwd=tmp_path, capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 2, out.stderr
    assert out.stderr.strip().splitlines()[-1] == (
        "error: parameter duration: must be in [0, inf), got -1.0")
    assert "ModuleNotFoundError" not in out.stderr


class _Probe:
    """An rclpy node in the test process, spun in a thread."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("eely_test_probe", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.running = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while self.running and self.ctx.ok():
            self.executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        self.running = False
        self.thread.join(timeout=5)
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.ctx)


def _params(path: Path, common: dict, **nodes: dict) -> Path:
    doc = {"/**": {"ros__parameters": common}}
    doc.update({name: {"ros__parameters": p} for name, p in nodes.items()})
    path.write_text(yaml.safe_dump(doc))
    return path


def _node(role: str, params: Path, domain: int, log: Path):
    return spawn(["-m", "eely_bringup.nodes_entry", role, "--ros-args", "--params-file",
                  str(params)], domain, log)


def _exited(proc, log: Path) -> str | None:
    """None while the node process ``proc`` runs, else its exit status and log."""
    if proc.poll() is None:
        return None
    return f"the node exited with status {proc.returncode}:\n{log.read_text(errors='replace')}"


def test_controller_fed_by_a_replayed_bag_reproduces_the_recorded_commands(tmp_path):
    from sensor_msgs.msg import JointState

    run = tmp_path / "run"
    assert eely(["sim", "III", "--controller", "gsta", "--duration", "3", "--set",
                 "tasks.0.set_based.sigma_min=0.284", "--no-plots", "--out", str(run)],
                71).returncode == 0
    recorded = commands(run)
    params = _params(tmp_path / "p.yaml", {"scenario": "III", "controller": "gsta",
                                           "overrides": json.dumps(
                                               {"tasks.0.set_based.sigma_min": 0.284}),
                                           "use_sim_time": True,
                                           "expect_matches": json.dumps(
                                               {T.CONTROLLER_STATUS: 0,
                                                T.ALLOCATION_STATUS: 0})})
    ctrl = _node("controller", params, 71, tmp_path / "controller.log")
    probe = _Probe(71)
    got: dict[int, np.ndarray] = {}
    sub = probe.node.create_subscription(
        JointState, T.ACTUATORS,
        lambda m: got.__setitem__(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                                  np.array(m.effort)), 100)
    try:
        # the probe hears the first command only once it has matched the controller's
        assert wait_until(lambda: sub.get_publisher_count() >= 1, 150,
                          what="the controller's command publisher to match the probe",
                          alive=lambda: _exited(ctrl, tmp_path / "controller.log")
                          ), "the controller never matched the probe"
        replay = eely(["replay", str(run), "--rate", "0.6", "--wait-for-subscribers", "1",
                       "--wait-for-nodes", "eely_controller", "--topics",
                       T.ODOMETRY, T.JOINTS, T.REFERENCE_HEAD,
                       T.SUPERVISOR_STATUS], 71, timeout=300)
        assert replay.returncode == 0, replay.stderr
        wait_until(lambda: len(got) >= len(recorded), 20, 0.2)
    finally:
        probe.close()
        stop(ctrl)
    assert len(recorded) == 1500
    assert sorted(got) == sorted(recorded)
    worst = max(float(np.max(np.abs(got[t] - recorded[t]))) for t in recorded)
    assert worst == 0.0


def test_real_driver_contract_on_wall_time(tmp_path):
    """A stand-in driver: state at 50 Hz on the wall clock, no /clock. The controller,
    supervisor and reference nodes run unchanged on wall time; a stale state gives zero."""
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER)
    params = _params(tmp_path / "p.yaml", {"scenario": "III", "controller": "gsta",
                                           "use_sim_time": False},
                     eely_controller={"lockstep": False, "state_timeout": 0.2})
    nodes = [_node(r, params, 72, tmp_path / f"{r}.log")
             for r in ("reference", "supervisor", "controller")]
    try:                                     # the driver waits for the nodes to match it
        out = subprocess.run([sys.executable, str(driver)], env=ros_env(72),
                             capture_output=True, text=True, timeout=180, check=False)
    finally:
        for n in nodes:
            stop(n)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["answered"] >= 50               # commands answering driver states
    assert res["stamps_match"]                 # header.stamp = the state it answers
    assert res["zero_after_stale"] >= 3        # zero commands while the state is stale
    assert "state stale" in (tmp_path / "controller.log").read_text()


DRIVER = r'''
import json, time, numpy as np, rclpy
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from eely_model import load_model
from eely_model.scenario import initial_state, load_scenario
from eely_msgs_py import RunMessages
from eely_msgs_py import topics as T
from eely_msgs_py.ros import qos_profile
model = load_model()
x = initial_state(model, load_scenario("III"))
msgs = RunMessages(model.joint_names, model.thruster_names)
rclpy.init()
node = rclpy.create_node("standin_driver")
qos = qos_profile(T.CONTROL_QOS)
po = node.create_publisher(Odometry, T.ODOMETRY, qos)
pj = node.create_publisher(JointState, T.JOINTS, qos)
sent, got = set(), []
sub = node.create_subscription(JointState, T.ACTUATORS, lambda m: got.append(
    (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, np.array(m.effort), time.monotonic())), qos)
# a driver starts once the controller, the supervisor and the reference (whose ticks its
# joint states are, on wall time) have matched its state topics and the controller's command
# publisher has matched it (what the nodes announce on /eely/ready)
deadline = time.monotonic() + 150
said = time.monotonic()
while not (po.get_subscription_count() >= 1 and pj.get_subscription_count() >= 3
           and sub.get_publisher_count() >= 1):
    assert time.monotonic() < deadline, "the nodes never matched the driver"
    if time.monotonic() - said > 5:
        print("driver: waiting for the controller, supervisor and reference to match",
              flush=True)
        said = time.monotonic()
    rclpy.spin_once(node, timeout_sec=0.05)
t_end = time.monotonic() + 4.0
next_t = time.monotonic()
while time.monotonic() < t_end:
    if time.monotonic() >= next_t:
        st = node.get_clock().now().nanoseconds
        po.publish(msgs.odometry(st, x)); pj.publish(msgs.joints(st, x, np.zeros(8)))
        sent.add(st); next_t += 0.02
    rclpy.spin_once(node, timeout_sec=0.002)
stale_from = time.monotonic()
while time.monotonic() < stale_from + 1.5:
    rclpy.spin_once(node, timeout_sec=0.01)
answered = [g for g in got if g[0] in sent]
zero = [g for g in got if g[2] > stale_from + 0.3 and not np.any(g[1])]
print(json.dumps({"answered": len(answered), "stamps_match": len(answered) > 0,
                  "nonzero": int(sum(bool(np.any(g[1])) for g in answered)),
                  "zero_after_stale": len(zero)}))
'''


BAD = [
    ("nan", lambda u, s: (s, THRUSTERS + JOINTS, np.where(np.arange(15) == 0, np.nan, u))),
    ("inf", lambda u, s: (s, THRUSTERS + JOINTS, np.where(np.arange(15) == 8, np.inf, u))),
    ("-inf", lambda u, s: (s, THRUSTERS + JOINTS, np.where(np.arange(15) == 14, -np.inf, u))),
    ("huge thrust", lambda u, s: (s, THRUSTERS + JOINTS, u + np.eye(15)[2] * 1e6)),
    ("huge torque", lambda u, s: (s, THRUSTERS + JOINTS, u - np.eye(15)[10] * 1e6)),
    ("short", lambda u, s: (s, THRUSTERS + JOINTS, u[:14])),
    ("long", lambda u, s: (s, THRUSTERS + JOINTS, np.append(u, 0.0))),
    ("empty", lambda u, s: (s, THRUSTERS + JOINTS, np.zeros(0))),
    ("unknown name", lambda u, s: (s, ("thruster0",) + THRUSTERS[1:] + JOINTS, u)),
    ("missing name", lambda u, s: (s, THRUSTERS + JOINTS[:-1], u[:14])),
    ("repeated name", lambda u, s: (s, THRUSTERS[:1] * 2 + THRUSTERS[2:] + JOINTS, u)),
    ("no names", lambda u, s: (s, (), np.zeros(0))),
    ("old stamp", lambda u, s: (s - 2_000_000, THRUSTERS + JOINTS, u)),
    ("future stamp", lambda u, s: (s + 2_000_000, THRUSTERS + JOINTS, u)),
    ("far stamp", lambda u, s: (s + 10**12, THRUSTERS + JOINTS, u)),
    ("zero stamp", lambda u, s: (0, THRUSTERS + JOINTS, u)),
    ("nan joint 3", lambda u, s: (s, THRUSTERS + JOINTS, np.where(np.arange(15) == 9, np.nan, u))),
    ("huge all", lambda u, s: (s, THRUSTERS + JOINTS, np.full(15, 1e9))),
    ("names only", lambda u, s: (s, THRUSTERS + JOINTS, np.zeros(0))),
    ("thrusters only", lambda u, s: (s, THRUSTERS, u[:7])),
    ("joints only", lambda u, s: (s, JOINTS, u[7:])),
    ("case changed", lambda u, s: (s, tuple(n.upper() for n in THRUSTERS) + JOINTS, u)),
]


def test_simulator_rejects_bad_commands_keeps_running_and_holds_the_last_valid(tmp_path):
    from sensor_msgs.msg import JointState

    from eely_msgs_py.ros import qos_profile

    params = _params(tmp_path / "p.yaml", {"scenario": "III"},
                     eely_sim={"use_sim_time": False, "wait_for_subscribers": 1,
                               "command_timeout": 1.5, "timeout_policy": "hold",
                               "steps": 4, "start_delay": 0.5,
                               # the command subscription (best effort) matched first
                               "expect_matches": json.dumps({T.ACTUATORS: 1})})
    sim = _node("sim", params, 73, tmp_path / "sim.log")
    probe = _Probe(73)
    qos = qos_profile(T.CONTROL_QOS)
    states: list[tuple[int, np.ndarray]] = []
    status: list[np.ndarray] = []
    probe.node.create_subscription(JointState, T.JOINTS, lambda m: states.append(
        (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, np.array(m.effort))), qos)
    probe.node.create_subscription(JointState, T.SIM_STATUS,
                                   lambda m: status.append(np.array(m.position)), qos)
    from nav_msgs.msg import Odometry
    probe.node.create_subscription(Odometry, T.ODOMETRY, lambda m: None, qos)
    pub = probe.node.create_publisher(JointState, T.ACTUATORS, qos)

    def send(stamp, names, effort):
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp), 10**9)
        msg.name = list(names)
        msg.effort = [float(v) for v in effort]
        pub.publish(msg)

    def wait_states(n, timeout=120):
        wait_until(lambda: len(states) >= n, timeout, 0.02)
        assert len(states) >= n, f"only {len(states)} states"

    u0 = np.linspace(-1.0, 1.0, 15)
    try:
        wait_states(1)
        send(states[0][0], THRUSTERS + JOINTS, u0)          # valid: step 0 -> 1
        wait_states(2)
        for _, make in BAD:                                  # all rejected at step 1
            send(*make(u0 * 2.0, states[1][0]))
        # the status counts each one
        wait_until(lambda: bool(status) and status[-1][1] >= len(BAD), 30, 0.02)
        wait_states(3, timeout=30)                           # the timeout applies 'hold'
        np.testing.assert_array_equal(states[2][1], u0[7:])  # the last valid torques
        send(states[2][0], THRUSTERS + JOINTS, u0 * 0.5)
        wait_states(4, timeout=30)
        send(states[3][0], THRUSTERS + JOINTS, u0 * 0.5)
        assert sim.wait(timeout=60) == 0                     # finished after 4 steps
    finally:
        probe.close()
        stop(sim)
    assert len(BAD) >= 20
    final = status[-1]
    assert final[0] >= 1 and final[1] >= len(BAD)            # timeouts, rejected
    log = (tmp_path / "sim.log").read_text()
    assert "rejected:" in log and "holding the last command" in log
    assert "finished after 4 steps" in log


def test_timeout_policy_zero_applies_nothing_and_is_counted(tmp_path):
    """Without a controller every step times out: the applied torques are zero, and the
    count is recorded on /eely/sim/status (what metrics.json reports as command_timeouts)."""
    policy = "zero"

    params = _params(tmp_path / "p.yaml", {"scenario": "I.II"},
                     eely_sim={"use_sim_time": False, "command_timeout": 0.05,
                               "timeout_policy": policy, "steps": 10,
                               "wait_for_nodes": "eely_recorder"},
                     eely_recorder={"use_sim_time": False, "out": str(tmp_path / "run" / "bag"),
                                    "topics": [T.CLOCK, T.JOINTS, T.SIM_STATUS],
                                    "run_info": "{}", "complete_at": 9 * 2_000_000})
    rec = _node("recorder", params, 74, tmp_path / "recorder.log")
    sim = _node("sim", params, 74, tmp_path / "sim.log")    # starts once the recorder is
    try:
        assert sim.wait(timeout=120) == 0
        assert rec.wait(timeout=60) == 0                     # complete: it ends by itself
    finally:
        stop(rec)
        stop(sim)
    from eely_msgs_py.bag import read_messages
    msgs = RunMessages(JOINTS, THRUSTERS)
    last = None
    for topic, _, data in read_messages(tmp_path / "run" / "bag", {T.SIM_STATUS, T.JOINTS}):
        d = msgs.decode(topic, data)
        if topic == T.SIM_STATUS:
            last = d["position"]
        else:
            assert not np.any(d["effort"])                   # zero applied, every step
    assert last is not None and int(last[0]) == 10           # steps 0..9 timed out


def test_the_estimator_refuses_what_the_simulator_refuses_and_predicts_with_the_held_command(
        tmp_path):
    """An estimator node given the simulator's ``max_thrust`` treats a command beyond it as
    the simulator does: refused (counted, logged), and the step predicted with the last
    valid command held. Its estimates are the pure estimator's fed the held commands, bit
    for bit; fed the refused command, the step after it differs."""
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    from eely_model import ConstantCurrent, load_model
    from eely_model.scenario import initial_state, load_scenario
    from eely_msgs_py.codec import StateAssembler
    from eely_msgs_py.ros import qos_profile
    from eely_osf_controller.estimation import StateEstimator

    over = {"estimation.filter": "kalman"}
    params = _params(tmp_path / "p.yaml", {"scenario": "IV", "overrides": json.dumps(over)},
                     eely_estimator={"use_sim_time": False, "max_thrust": 40.0,
                                     "timeout_policy": "hold"})
    est_node = _node("estimator", params, 79, tmp_path / "estimator.log")
    scenario = load_scenario("IV", over)
    model = load_model(current=ConstantCurrent())
    msgs = RunMessages(model.joint_names, model.thruster_names)
    x0 = initial_state(model, scenario)
    rng = np.random.default_rng(79)
    readings = [x0 + np.r_[1e-3 * rng.normal(size=3), np.zeros(4),
                           1e-3 * rng.normal(size=x0.size - 7)] for _ in range(4)]
    for y in readings:
        y[3:7] = x0[3:7]
    u_valid = np.linspace(-30.0, 30.0, model.n_inputs)
    sent = [u_valid, u_valid * 2.0, u_valid * 0.5]       # the second: thrust up to 60 N
    probe = _Probe(79)
    qos = qos_profile(T.CONTROL_QOS)
    got: dict[int, np.ndarray] = {}
    asm = StateAssembler(msgs, topics=T.ESTIMATE_TOPICS)

    def take(data: bytes, is_odom: bool) -> None:
        state = asm.add(data, is_odom)
        if state is not None:
            got[state.stamp_ns] = state.x

    subs = [probe.node.create_subscription(Odometry, T.ESTIMATE_ODOMETRY,
                                           lambda d: take(d, True), qos, raw=True),
            probe.node.create_subscription(JointState, T.ESTIMATE_JOINTS,
                                           lambda d: take(d, False), qos, raw=True)]
    pubs = {topic: probe.node.create_publisher(kind, topic, qos) for topic, kind in
            ((T.ODOMETRY, Odometry), (T.JOINTS, JointState), (T.ACTUATORS, JointState))}
    h = scenario.step_ns

    def wait(what, ok, timeout=150):
        assert wait_until(ok, timeout, 0.02, what=what,
                          alive=lambda: _exited(est_node, tmp_path / "estimator.log")
                          ), f"never came: {what}"

    def publish(topic, data, kind):
        pubs[topic].publish(deserialize_message(data, kind))

    try:
        # a sample sent before both sides have matched is lost: the estimator says when
        # its side has (EelyNode.announce_when_connected), the probe's counts say the other
        log = tmp_path / "estimator.log"
        wait("the estimator's subscriptions and publishers",
             lambda: all(p.get_subscription_count() > 0 for p in pubs.values())
             and all(sub.get_publisher_count() > 0 for sub in subs)
             and log.exists() and "connected: every input" in log.read_text(errors="replace"))
        for k, y in enumerate(readings):
            if k > 0:
                publish(T.ACTUATORS, msgs.actuators((k - 1) * h, sent[k - 1]), JointState)
            publish(T.ODOMETRY, msgs.odometry(k * h, y), Odometry)
            publish(T.JOINTS, msgs.joints(k * h, y, np.zeros(model.n_joints)), JointState)
            wait(f"the estimate of step {k}", lambda k=k: k * h in got)
    finally:
        probe.close()
        stop(est_node)
    log = (tmp_path / "estimator.log").read_text()
    assert "rejected:" in log and "thruster" in log

    def pure(commands):
        est = StateEstimator(model, scenario.world.sensors, scenario.step, scenario.estimation)
        out = []
        for k, y in enumerate(readings):
            if k > 0:
                est.command(commands[k - 1])
            x = est.estimate(k, y)
            out.append(asm_round_trip(x, k))
        return out

    def asm_round_trip(x, k):
        a = StateAssembler(msgs, topics=T.ESTIMATE_TOPICS)
        a.add(msgs.odometry(k * h, x, T.ESTIMATE_ODOMETRY), True)
        return a.add(msgs.joints(k * h, x, np.zeros(model.n_joints), T.ESTIMATE_JOINTS),
                     False).x

    held = pure([u_valid, u_valid, u_valid * 0.5])
    for k in range(len(readings)):
        assert got[k * h].tobytes() == held[k].tobytes(), f"step {k}"
    refused_taken = pure(sent)
    assert got[2 * h].tobytes() != refused_taken[2].tobytes()


def test_parameters_are_validated_at_start_and_on_change(tmp_path):
    out = subprocess.run([sys.executable, "-m", "eely_bringup.nodes_entry", "sim", "--ros-args",
                          "-p", "command_timeout:=-1.0"], env=ros_env(75), capture_output=True,
                         text=True, timeout=120, check=False)
    assert out.returncode == 2
    assert "parameter command_timeout: must be in (0, inf), got -1.0" in out.stderr
    import rclpy
    from rclpy.parameter import Parameter

    from eely_sim_node.node import SimNode

    rclpy.init(domain_id=75)
    try:
        node = SimNode()
        bad = node.set_parameters([Parameter("timeout_policy", value="explode")])[0]
        assert not bad.successful
        assert bad.reason == "timeout_policy: must be one of hold, zero, got 'explode'"
        assert node.p("timeout_policy") == "hold"
        ok = node.set_parameters([Parameter("command_timeout", value=0.5)])[0]
        assert ok.successful and node.p("command_timeout") == 0.5
        bad = node.set_parameters([Parameter("rt_priority", value=5)])[0]     # set at start
        assert not bad.successful and "read-only" in bad.reason
        bad = node.set_parameters([Parameter("duration", value=5.0)])[0]      # the run's own
        assert not bad.successful and "read-only" in bad.reason
        bad = node.set_parameters([Parameter("expect_matches", value='{"/clock": -1}')])[0]
        assert not bad.successful and "expect_matches: must be a JSON object" in bad.reason
        node.destroy_node()
    finally:
        rclpy.shutdown()


class _RecordedTopics:
    """A recorder of /clock and the joint states up to ``complete_at`` [ns], opened, and a
    probe publishing on both (``writers`` publishers of the joints) and hearing its
    progress."""

    def __init__(self, tmp_path: Path, domain: int, complete_at: int, writers: int = 1):
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState

        from eely_msgs_py.ros import qos_profile

        params = _params(tmp_path / "p.yaml", {"scenario": "I.II"},
                         eely_recorder={"use_sim_time": False, "out": str(tmp_path / "bag"),
                                        "topics": [T.CLOCK, T.JOINTS], "run_info": "{}",
                                        "complete_at": complete_at, "ready_delay": 0.0})
        self.rec = _node("recorder", params, domain, tmp_path / "recorder.log")
        self.probe = _Probe(domain)
        self.msgs = RunMessages(JOINTS, THRUSTERS)
        qos = qos_profile(T.CONTROL_QOS)
        self.clock = self.probe.node.create_publisher(Clock, T.CLOCK, qos)
        self.joints = [self.probe.node.create_publisher(JointState, T.JOINTS, qos)
                       for _ in range(writers)]
        self.progress: list[int] = []
        self.probe.node.create_subscription(
            Clock, T.RECORDER_PROGRESS,
            lambda m: self.progress.append(m.clock.sec * 10**9 + m.clock.nanosec), qos)
        self.x = np.zeros(29)
        self.x[3] = 1.0
        end = time.monotonic() + 120                 # the bag opens once both are matched
        while "recording 2 topics" not in (tmp_path / "recorder.log").read_text():
            if time.monotonic() > end or self.rec.poll() is not None:
                self.close()
                raise AssertionError("the recorder never opened")
            time.sleep(0.05)

    def state(self, stamp: int, x: np.ndarray | None = None) -> bytes:
        return self.msgs.joints(stamp, self.x if x is None else x, np.zeros(8))

    def close(self) -> None:
        self.probe.close()
        stop(self.rec)


def test_recorder_progress_never_goes_back_and_foreign_messages_are_kept(tmp_path):
    """Foreign messages on the recorded topics (a /clock of 0, stamps off the grid, repeated
    stamps) are kept in the bag and counted, but never move the progress back nor end the
    recording early; the recorder still ends once the run's own messages are complete."""
    from eely_msgs_py.bag import read_messages, read_run_info

    h = 2_000_000
    rt = _RecordedTopics(tmp_path, 79, 40 * h)
    clock, (joints,), progress = rt.clock, rt.joints, rt.progress
    try:
        sent_foreign = 0
        for k in range(41):
            clock.publish(rt.msgs.clock(k * h))
            joints.publish(rt.state(k * h))
            if k % 5 == 0 and k < 40:                  # before the end, when it stops
                clock.publish(rt.msgs.clock(0))                    # back to zero
                joints.publish(rt.state(k * h + 7))                # off the grid
                joints.publish(rt.state(k * h))                    # repeated
                clock.publish(rt.msgs.clock(10**15))               # beyond the run
                sent_foreign += 4
            end = time.monotonic() + 10                  # the progress follows the run
            while k < 40 and (not progress or progress[-1] < k * h):
                assert time.monotonic() < end, f"no progress to step {k}: {progress[-3:]}"
                time.sleep(0.005)
        assert rt.rec.wait(timeout=60) == 0              # complete: it ended by itself
    finally:
        rt.close()
    assert progress[-1] >= 39 * h                         # it ends at the last step
    assert all(b >= a for a, b in zip(progress, progress[1:], strict=False)), "went back"
    counts: dict[str, int] = {}
    for topic, _, _ in read_messages(tmp_path / "bag"):
        counts[topic] = counts.get(topic, 0) + 1
    assert sum(counts.values()) == 2 * 41 + sent_foreign        # every message kept
    info = read_run_info(tmp_path / "bag")
    assert sum(info["recorder_foreign_messages"].values()) == sent_foreign
    assert info["status"] == "completed"


def test_another_publisher_at_the_last_stamp_does_not_end_the_recording(tmp_path):
    """A second publisher on a recorded topic sends a malformed message (a NaN position) at
    the run's last stamp while the run's own last message is still to come (what a flood
    did to a graph run: the recorder ended on such a message and the run's last 70 ms were
    lost). The recorder keeps recording, its progress stays with the run's messages, and it
    ends once the run's own last message is in: every message kept, the other counted as
    foreign."""
    from eely_msgs_py.bag import read_messages, read_run_info

    h, last = 2_000_000, 40
    rt = _RecordedTopics(tmp_path, 86, last * h, writers=2)
    (joints, other), progress = rt.joints, rt.progress
    try:
        for k in range(last):
            rt.clock.publish(rt.msgs.clock(k * h))
            joints.publish(rt.state(k * h))
        rt.clock.publish(rt.msgs.clock(last * h))
        bad = rt.x.copy()
        bad[rt.msgs.layout.q.start] = np.nan
        other.publish(rt.state(last * h, bad))           # ahead of the run's own
        end = time.monotonic() + 10
        while not progress or progress[-1] < (last - 1) * h:
            assert rt.rec.poll() is None, "the recorder ended on another publisher's message"
            assert time.monotonic() < end, f"no progress to the step before the last: {progress}"
            time.sleep(0.01)
        time.sleep(1.0)                                  # it would have ended by now
        assert rt.rec.poll() is None, "the recorder ended on another publisher's message"
        assert max(progress) == (last - 1) * h           # the run's messages hold the pace
        joints.publish(rt.state(last * h))
        assert rt.rec.wait(timeout=60) == 0              # complete: it ended by itself
    finally:
        rt.close()
    n = sum(1 for _ in read_messages(tmp_path / "bag"))
    assert n == 2 * (last + 1) + 1                       # every message kept
    info = read_run_info(tmp_path / "bag")
    assert info["recorder_foreign_messages"] == {T.JOINTS: 1}
    assert info["status"] == "completed"


def test_a_diverging_run_ends_the_simulator_with_status_5_and_the_recording_at_its_end(
        tmp_path):
    """A controller stand-in answers every state with the largest accepted joint torques:
    the joints spin up beyond the sane rate within a few steps. The simulator ends the run
    there (exit 5, the reason in its log, the final status one step after the last state)
    and the recorder, which awaited 100 steps, ends by itself at the last state it holds,
    saying so in the bag (``ended_early``), with every step of the run in it."""
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState

    from eely_msgs_py.bag import read_messages, read_run_info
    from eely_msgs_py.cdr import header_stamp_ns
    from eely_msgs_py.ros import qos_profile

    h = 2_000_000
    params = _params(tmp_path / "p.yaml", {"scenario": "I.II"},
                     eely_sim={"use_sim_time": False, "command_timeout": 5.0, "steps": 100,
                               "wait_for_nodes": "eely_recorder", "wait_for_subscribers": 2},
                     eely_recorder={"use_sim_time": False, "out": str(tmp_path / "bag"),
                                    "topics": [T.CLOCK, T.ODOMETRY, T.JOINTS, T.SIM_STATUS],
                                    "run_info": "{}", "complete_at": 99 * h})
    rec = _node("recorder", params, 87, tmp_path / "recorder.log")
    probe = _Probe(87)
    msgs = RunMessages(JOINTS, THRUSTERS)
    cmd = probe.node.create_publisher(JointState, T.ACTUATORS, qos_profile(T.CONTROL_QOS))
    u = np.concatenate([np.zeros(7), np.full(8, 1000.0)])
    probe.node.create_subscription(
        JointState, T.JOINTS, lambda data: cmd.publish(msgs.actuators(header_stamp_ns(data), u)),
        qos_profile(T.LOOP_SUB_QOS), raw=True)
    probe.node.create_subscription(Odometry, T.ODOMETRY, lambda data: None,
                                   qos_profile(T.LOOP_SUB_QOS), raw=True)  # the sim waits for 2
    sim = _node("sim", params, 87, tmp_path / "sim.log")
    try:
        assert sim.wait(timeout=120) == 5
        t_sim = time.monotonic()
        assert rec.wait(timeout=30) == 0                 # it ended by itself
        assert time.monotonic() - t_sim < 15
    finally:
        probe.close()
        stop(rec)
        stop(sim)
    from eely_bringup.launcher import _sim_reason
    reason = _sim_reason(tmp_path / "sim.log")           # what a launched run reports
    assert reason.startswith("joint rate beyond 50") and " at t = " in reason
    stamps: dict[str, list[int]] = {}
    for topic, _, data in read_messages(tmp_path / "bag"):
        stamps.setdefault(topic, []).append(header_stamp_ns(data))
    last = max(stamps[T.JOINTS])
    assert stamps[T.JOINTS] == list(range(0, last + 1, h)) and 0 < last < 20 * h
    assert stamps[T.CLOCK] == stamps[T.JOINTS] == stamps[T.ODOMETRY]
    assert max(stamps[T.SIM_STATUS]) == last + h          # the final status
    info = read_run_info(tmp_path / "bag")
    assert info["status"] == "ended_early"
    assert f"ended the run at t = {last / 1e9:.3f} s" in info["reason"]
