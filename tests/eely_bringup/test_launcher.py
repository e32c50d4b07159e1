"""The launcher's environment, scheduling and stop: the Fast DDS profile, the recorder's
priority, the escalation to a node that does not stop."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest
import yaml

from eely_bringup.launcher import (
    DDS_PROFILE,
    DDS_PROFILE_VARIABLES,
    LaunchOptions,
    _Interrupts,
    _rt_permitted,
    _stop_all,
    dds_profile,
    prepare,
    ros_environment,
)

NS = {"d": "http://www.eprosima.com"}

# a real rclpy process: a node with a reliable publisher and subscription (what the
# profile's data writer settings apply to)
_NODE = """
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("eely_profile_check")
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
node.create_publisher(String, "/eely_profile_check", qos)
node.create_subscription(String, "/eely_profile_check", lambda m: None, qos)
print("created", flush=True)
node.destroy_node()
rclpy.shutdown()
"""


def _without_profile(monkeypatch):
    for v in DDS_PROFILE_VARIABLES:
        monkeypatch.delenv(v, raising=False)


def test_the_runs_processes_read_the_shipped_profile_unless_the_user_names_one(monkeypatch):
    _without_profile(monkeypatch)
    env = ros_environment(42)
    assert env["FASTDDS_DEFAULT_PROFILES_FILE"] == str(DDS_PROFILE) == dds_profile()
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and env["ROS_DOMAIN_ID"] == "42"
    for var in DDS_PROFILE_VARIABLES:                      # either name the user may set
        _without_profile(monkeypatch)
        monkeypatch.setenv(var, "/home/user/my_profile.xml")
        env = ros_environment(42)
        assert env[var] == "/home/user/my_profile.xml" == dds_profile()
        other = next(v for v in DDS_PROFILE_VARIABLES if v != var)
        assert other not in env


def test_the_shipped_profile_sets_a_20_ms_heartbeat_as_the_default_writers():
    assert DDS_PROFILE.is_file()
    root = ET.parse(DDS_PROFILE).getroot()
    writers = root.findall("d:profiles/d:data_writer", NS)
    assert len(writers) == 1 and writers[0].get("is_default_profile") == "true"
    period = writers[0].find("d:times/d:heartbeat_period", NS)
    assert period is not None
    seconds = int(period.findtext("d:sec", namespaces=NS)) + int(
        period.findtext("d:nanosec", namespaces=NS)) * 1e-9
    assert seconds == pytest.approx(0.020)


def _node_with_profile(path, monkeypatch) -> subprocess.CompletedProcess[str]:
    _without_profile(monkeypatch)
    monkeypatch.setenv("FASTDDS_DEFAULT_PROFILES_FILE", str(path))
    env = ros_environment(89)                              # keeps the user's (this) file
    assert env["FASTDDS_DEFAULT_PROFILES_FILE"] == str(path)
    return subprocess.run([sys.executable, "-c", _NODE], env=env, capture_output=True,
                          text=True, timeout=120, check=False)


def test_fast_dds_reads_the_shipped_profile_without_an_error(tmp_path, monkeypatch):
    """The variable is honoured by this rmw: a broken copy of the profile is reported by
    Fast DDS's XML parser, the shipped one is taken silently."""
    good = _node_with_profile(DDS_PROFILE, monkeypatch)
    assert good.returncode == 0 and "created" in good.stdout, good.stderr
    assert "XMLPARSER" not in good.stderr and "Error" not in good.stderr, good.stderr
    broken = tmp_path / "broken.xml"
    broken.write_text(DDS_PROFILE.read_text().replace("<sec>0</sec>", "<sec>zero</sec>"))
    bad = _node_with_profile(broken, monkeypatch)
    assert "XMLPARSER" in bad.stderr and "heartbeat_period" in bad.stderr, bad.stderr


@pytest.mark.parametrize("asked", [0, 10])
def test_the_recorder_stays_at_normal_priority_under_a_real_time_loop(tmp_path, asked):
    """Below the loop at SCHED_FIFO it took the CPU a monitor beside the run needs."""
    plan = prepare(LaunchOptions("I.I", "pid", tmp_path / "run", {"duration": 1.0},
                                 rt_priority=asked))
    params = yaml.safe_load(plan.params_file.read_text())
    loop = params["/**"]["ros__parameters"]["rt_priority"]
    assert loop == (asked if _rt_permitted(asked) else 0)
    assert params["/**/eely_recorder"]["ros__parameters"]["rt_priority"] == 0
    said = json.loads(params["/**/eely_recorder"]["ros__parameters"]["run_info"])["scheduling"]
    assert said == ("SCHED_FIFO priority 10 (loop nodes)" if loop else
                    "normal" + (" (SCHED_FIFO 10 not permitted)" if asked else ""))


def test_a_node_that_does_not_stop_is_escalated_and_named(tmp_path, capfd):
    """A node process held in a call into C (its signal handlers never run): SIGINT, then
    after the grace SIGUSR1 (its stacks, naming the stuck callback, go to its log),
    SIGTERM, then SIGKILL. The launcher says which node it escalated on and where its log
    is; a node that stops at its SIGINT is never named."""
    import time

    from tests.eely_msgs_py.test_ros import start_stuck_node

    logs = tmp_path / "logs"
    logs.mkdir()
    procs = {name: start_stuck_node(stage, 55, logs / f"{name}.log")
             for name, stage in (("controller", "callback-in-c"), ("reference", "none"))}
    t0 = time.monotonic()
    _stop_all(procs, logs, grace_s=1.0)
    took = time.monotonic() - t0
    err = capfd.readouterr().err
    assert procs["controller"].returncode == -9 and procs["reference"].returncode == 0
    assert took < 0.5 + 1.0 + 0.2 + 1.0 + 1.0   # recorder wait, grace, SIGUSR1, SIGTERM, margin
    assert (f"eely: node controller is still running 1 s after its SIGINT: sending SIGTERM "
            f"(its stacks, where it is stuck, are at the end of {logs / 'controller.log'})"
            ) in err, err
    assert "eely: node controller is still running 1 s after SIGTERM: killing it" in err
    assert "reference" not in err
    stacks = (logs / "controller.log").read_text()
    assert "most recent call first" in stacks and "in tick" in stacks, stacks


def test_a_signal_to_the_launcher_is_noted_never_raised():
    """The first signal is the run's reason; nothing is raised (an exception from the
    handler can land inside ``subprocess``'s bookkeeping and leave a node's wait lock
    taken, so that the launcher's last wait never returns); later ones change nothing."""
    import signal

    interrupts = _Interrupts()
    assert interrupts.name == ""
    interrupts.on_signal(signal.SIGTERM, None)
    interrupts.on_signal(signal.SIGINT, None)
    assert interrupts.name == "SIGTERM"
    first_ctrl_c = _Interrupts()
    first_ctrl_c.on_signal(signal.SIGINT, None)
    assert first_ctrl_c.name == "SIGINT (Ctrl-C)"
