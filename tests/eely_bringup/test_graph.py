"""The node graph in real processes: lockstep determinism, launcher, faults, recovery."""

from __future__ import annotations

import json
import re
import signal
import sys
import time

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader

from eely_msgs_py import topics as T
from tests.eely_bringup.graph_helpers import (
    eely,
    explain,
    node_pid,
    ros_env,
    states,
    stop,
    topic_values,
    wait_for_bag,
    wait_for_log,
)


def _metrics(d):
    m = json.loads((d / "metrics.json").read_text())
    for k in ("wall_s",):
        m.pop(k, None)
    return m


def _graph_and_sim(tmp_path, args, domain, *launch_options):
    """The same run as the node graph (``eely launch``) and in-process (``eely sim``):
    both must succeed; returns their stdout (graph, sim)."""
    graph = eely(["launch", *args, *launch_options, "--command-timeout", "30", "--no-plots",
                  "--out", str(tmp_path / "graph")], domain)
    assert graph.returncode == 0, explain(graph)
    sim = eely(["sim", *args, "--no-plots", "--out", str(tmp_path / "sim")], domain)
    assert sim.returncode == 0, sim.stderr
    return graph.stdout, sim.stdout


def test_lockstep_graph_reproduces_the_in_process_run(tmp_path):
    """20 s of III (sigma_min raised to 0.27, so the supervisor switches modes) as separate
    processes: the same trajectory as the in-process run, and the same metrics."""
    args = ["III", "--controller", "gsta", "--duration", "20", "--set",
            "tasks.0.set_based.sigma_min=0.27"]
    _graph_and_sim(tmp_path, args, 61)
    a, b = states(tmp_path / "graph"), states(tmp_path / "sim")
    assert sorted(a) == sorted(b) and len(a) == 10_000
    diff = max(float(np.max(np.abs(a[t] - b[t]))) for t in a)
    assert diff <= 1e-9
    import yaml
    meta = yaml.safe_load((tmp_path / "graph" / "bag" / "metadata.yaml").read_text())
    topics = meta["rosbag2_bagfile_information"]["topics_with_message_count"]
    assert all(t["topic_metadata"]["offered_qos_profiles"][0]["reliability"] == "reliable"
               for t in topics)                    # as the publishers offer (rosbags' form)
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in topics}[
        "/eely/cmd/actuators"] == 10_000
    mg, ms = _metrics(tmp_path / "graph"), _metrics(tmp_path / "sim")
    assert mg["sigma"]["mode_switches"] > 100
    assert mg["command_timeouts"] == 0 and mg["rejected_commands"] == 0
    assert mg == ms


def test_the_graph_sees_the_same_imperfect_world_bit_for_bit(tmp_path):
    """Scenario IV with every effect on (uncertainty, Gauss-Markov current, saturation,
    lag, a thruster dying at 1 s and a joint stuck at 2 s, sensor noise, bias, hold and
    latency) and the state estimate between the sensors and the controller and supervisor
    (the estimator node in the graph): the node graph and the in-process run give the same
    measured states, ground truth, delivered actuation, estimates, commands and metrics,
    bit for bit."""
    from eely_msgs_py import topics as T
    args = ["IV", "--controller", "gsta", "--duration", "4", "--set",
            "world.actuators.faults=[{thruster: thruster4, t: 1.0}, {joint: joint5, t: 2.0}]",
            "--set", "world.actuators.rate_limit=true",
            "--set", "world.current.depth_gradient_per_m=0.05",
            "--set", "estimation.filter=kalman"]
    _graph_and_sim(tmp_path, args, 67)
    a, b = states(tmp_path / "graph"), states(tmp_path / "sim")
    assert sorted(a) == sorted(b) and len(a) == 2000
    assert all(a[t].tobytes() == b[t].tobytes() for t in a)         # bit for bit
    for topic in (*T.WORLD_TOPICS, *T.ESTIMATE_TOPICS, T.ACTUATORS, T.SUPERVISOR_STATUS):
        ga, sa = topic_values(tmp_path / "graph", topic), topic_values(tmp_path / "sim", topic)
        assert sorted(ga) == sorted(sa) and len(ga) == 2000, topic
        assert all(ga[t][k].tobytes() == sa[t][k].tobytes() for t in ga for k in ga[t]), topic
    truth = topic_values(tmp_path / "sim", T.GROUND_TRUTH_JOINTS)
    delivered = topic_values(tmp_path / "sim", T.APPLIED_ACTUATORS)
    late = [t for t in sorted(truth) if t >= 2_100_000_000]
    assert all(delivered[t]["effort"][3] == 0.0 for t in delivered if t >= 1_000_000_000)
    assert any(delivered[t]["effort"][3] != 0.0 for t in delivered if t < 1_000_000_000)
    assert len({float(truth[t]["position"][4]) for t in late}) == 1     # joint5 stuck
    measured = topic_values(tmp_path / "sim", T.JOINTS)
    assert all(not np.array_equal(measured[t]["position"], truth[t]["position"])
               for t in late)                                         # the sensors' view
    est = topic_values(tmp_path / "sim", T.ESTIMATE_JOINTS)
    assert all(not np.array_equal(est[t]["position"], measured[t]["position"])
               for t in sorted(est)[1:])                      # the filter's, not the sensors'
    mg, ms = _metrics(tmp_path / "graph"), _metrics(tmp_path / "sim")
    assert mg == ms
    assert mg["estimation"]["filter"] == "kalman"
    assert mg["world"]["seed"] == 1 and set(mg["world"]["drawn"]) >= {"drag", "added_mass"}
    assert mg["world"]["effects"] == ["uncertainty", "current", "actuators", "sensors"]


def test_constrained_allocation_and_smooth_activation_are_the_same_in_the_graph(tmp_path):
    """III with both options on (constrained allocation with a failed thruster, asked far
    beyond the limits so the priorities scale the head's torque; smooth activation crossing
    its band), with a law that holds its integrators while the command is limited
    (``sta_aw``): the node graph and the in-process run agree bit for bit, allocation status
    and activation included."""
    from eely_msgs_py import topics as T
    args = ["III", "--controller", "sta_aw", "--duration", "8",
            "--set", "tasks.0.set_based.sigma_min=0.2",
            "--set", "tasks.0.set_based.activation=smooth",
            "--set", "allocation.method=constrained", "--set", "allocation.failed=[thruster1]",
            "--set", "tasks.1.setpoints=[{t: 0.5, value: [4.0, 4.0, 4.0, 60.0, 40.0, 90.0]}]"]
    _graph_and_sim(tmp_path, args, 68)
    a, b = states(tmp_path / "graph"), states(tmp_path / "sim")
    assert sorted(a) == sorted(b) and len(a) == 4000
    assert all(a[t].tobytes() == b[t].tobytes() for t in a)         # bit for bit
    for topic in (T.ALLOCATION_STATUS, T.SUPERVISOR_STATUS, T.ACTUATORS):
        ga, sa = topic_values(tmp_path / "graph", topic), topic_values(tmp_path / "sim", topic)
        assert sorted(ga) == sorted(sa) and len(ga) == 4000, topic
        assert all(ga[t][k].tobytes() == sa[t][k].tobytes() for t in ga for k in ga[t]), topic
    act = np.array([v["position"][7] for v in topic_values(tmp_path / "sim",
                                                           T.SUPERVISOR_STATUS).values()])
    assert np.any((act > 0.0) & (act < 1.0)) and np.any(act == 0.0)
    cmd = topic_values(tmp_path / "sim", T.ACTUATORS)
    assert all(v["effort"][0] == 0.0 for v in cmd.values())          # the failed thruster
    mg, ms = _metrics(tmp_path / "graph"), _metrics(tmp_path / "sim")
    assert mg == ms
    assert mg["allocation"]["steps"].get("scaled", 0) > 100
    assert mg["allocation_options"]["method"] == "constrained"


def test_composed_graph_reproduces_scenario_i_i(tmp_path):
    args = ["I.I", "--controller", "pid", "--duration", "12"]
    graph_out, _ = _graph_and_sim(tmp_path, args, 62, "--composed")
    assert "composed" in graph_out
    a, b = states(tmp_path / "graph"), states(tmp_path / "sim")
    assert len(a) == len(b) == 6000
    assert max(float(np.max(np.abs(a[t] - b[t]))) for t in a) <= 1e-9
    assert _metrics(tmp_path / "graph") == _metrics(tmp_path / "sim")


@pytest.fixture
def launch_bg(tmp_path):
    """``start(domain, duration, *extra) -> (proc, out)``: ``eely launch III --controller sta``
    in the background, in its own process group, once its simulator is starting.

    Whatever a test leaves running is stopped when it ends (SIGINT to the launcher's group,
    as a terminal's Ctrl-C, then SIGKILL after 15 s): a failing test leaves no run on its
    domain.
    """
    import subprocess

    procs: list[subprocess.Popen] = []

    def start(domain, duration="60", *extra):
        out = tmp_path / "run"
        proc = subprocess.Popen(
            [sys.executable, "-m", "eely_bringup.cli", "launch", "III", "--controller", "sta",
             "--duration", duration, "--no-plots", "--out", str(out), *extra],
            env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            start_new_session=True)
        procs.append(proc)
        assert wait_for_log(out / "logs" / "sim.log", "starting", 120), "the run did not start"
        return proc, out

    yield start
    for proc in procs:
        stop(proc, 15, group=True)


def test_a_node_that_dies_stops_the_launch_and_is_named(launch_bg):
    proc, out = launch_bg(63)
    wait_for_bag(out, 300_000)                             # the run is under way
    pid = node_pid(str(out), "controller")
    assert pid is not None
    import os
    os.kill(pid, signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 3
    assert "node controller killed by signal 9" in stderr
    # the others were stopped cleanly: the bag is finalised and readable
    with AnyReader([out / "bag"]) as reader:
        assert sum(1 for _ in reader.messages()) > 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "failed" and "controller" in m["reason"]


def _run_pids(out):
    return {role: pid for role in ("sim", "reference", "controller", "supervisor", "recorder")
            if (pid := node_pid(str(out), role)) is not None}


@pytest.mark.parametrize("signals", [("SIGINT", "SIGINT"), ("SIGTERM",)],
                         ids=["sigint-twice", "sigterm"])
def test_a_signal_to_the_launchers_group_stops_everything_with_the_bag_finalised(launch_bg,
                                                                                signals):
    """A terminal's Ctrl-C (SIGINT to the launcher's process group, twice as a user does)
    or SIGTERM: every process of the run is gone within 5 s, none aborts or prints a
    traceback, the bag is finalised (readable without recover) and the report says
    ``interrupted`` with the steps recorded."""
    import os

    proc, out = launch_bg(64)
    wait_for_bag(out, 300_000)                             # the run is under way
    pids = _run_pids(out)
    assert set(pids) == {"sim", "reference", "controller", "supervisor", "recorder"}
    t0 = time.monotonic()
    for name in signals:
        os.killpg(proc.pid, getattr(signal, name))
        time.sleep(0.2)
    nodes_s = None
    while time.monotonic() - t0 < 30 and (proc.poll() is None or _run_pids(out)):
        if nodes_s is None and not _run_pids(out):
            nodes_s = time.monotonic() - t0
        time.sleep(0.05)
    gone_s = time.monotonic() - t0
    stdout, stderr = proc.communicate(timeout=30)
    logs = {p.name: p.read_text(errors="replace") for p in (out / "logs").glob("*.log")}
    tails = "".join(f"\n--- {name}:\n{text[-3000:]}" for name, text in logs.items())
    assert gone_s <= 5.0, (f"the run's processes took {gone_s:.1f} s to exit (the nodes "
                           f"{nodes_s} s); the launcher said:\n{stderr}{tails}")
    assert proc.returncode == 3 and f"interrupted by {signals[0]}" in stderr
    for name, text in [*logs.items(), ("launcher", stderr)]:
        assert "Traceback" not in text and "Fatal Python error" not in text, (name, text)
        assert "terminate called" not in text, (name, text)
    loop = ("sim", "reference", "controller", "supervisor")
    assert all("stopping: SIGINT" in logs[f"{n}.log"] for n in loop)   # from the launcher
    # the recorder: its SIGINT, or the simulator's final status first (it ends there)
    assert ("stopping: SIGINT" in logs["recorder.log"]
            or "the simulator ended the run" in logs["recorder.log"]), logs["recorder.log"]
    assert (out / "bag" / "metadata.yaml").exists()
    with AnyReader([out / "bag"]) as reader:
        n = sum(1 for _ in reader.messages())
    assert n > 100
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "interrupted" and 0 < m["recorded_steps"] < m["steps"] == 30_000
    report = eely(["report", str(out), "--no-plots"], 64)
    assert report.returncode == 0, report.stderr
    assert (f"{m['recorded_steps']} of 30000 steps recorded" in report.stdout
            and "status interrupted" in report.stdout), report.stdout


def test_killed_recorder_loses_at_most_its_flush_interval_after_recover(launch_bg):
    """SIGKILL of the recorder, then ``eely bag recover``: the bag keeps everything the
    recorder held except at most its last flush interval (0.5 s of log time). The simulator
    runs at most ``max_record_lag`` ahead of what the recorder holds, so between the last
    recovered message and where the simulator stopped there are at most
    ``max_record_lag + flush interval`` (and a step) of simulated time."""
    from eely_msgs_py.bag import FLUSH_INTERVAL_NS
    lag = 0.25
    proc, out = launch_bg(65, "60", "--max-record-lag", str(lag))
    wait_for_bag(out, 2_000_000)                           # more than a simulated second
    pid = node_pid(str(out), "recorder")
    assert pid is not None
    import os
    os.kill(pid, signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 3 and "node recorder killed by signal 9" in stderr
    assert not (out / "bag" / "metadata.yaml").exists()
    rec = eely(["bag", "recover", str(out)], 65)
    assert rec.returncode == 0, rec.stderr
    assert rec.stdout.startswith("recovered ")
    with AnyReader([out / "bag"]) as reader:
        stamps = [t for c, t, _ in reader.messages() if c.topic == "/clock"]
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
    assert stamps, "nothing recovered"
    recovered_until = max(stamps) / 1e9
    # the simulator stopped (after the kill) at t_stop: the loss is at most t_stop - recovered
    sim_log = (out / "logs" / "sim.log").read_text()
    t_stop = float(re.search(r"stopped at t = ([0-9.]+) s", sim_log).group(1))
    assert t_stop > 1.0
    h = float(re.search(r"steps of ([0-9.]+) ms", sim_log).group(1)) / 1e3   # the step [s]
    bound = lag + FLUSH_INTERVAL_NS / 1e9 + 2 * h + 0.001    # the log's t is to 1 ms
    assert t_stop - recovered_until <= bound, (t_stop, recovered_until, bound)
    from mcap.reader import make_reader
    with (out / "bag" / "bag.mcap").open("rb") as fh:
        assert make_reader(fh).get_summary().statistics.message_count > 0


def test_a_lagging_recorder_holds_the_simulator_and_loses_nothing(tmp_path):
    """With the run allowed only 10 ms ahead of what the recorder holds, the simulator keeps
    waiting for it; the bag still has every step of every topic, and no command timed out.
    The run's info says which scheduling the loop nodes got."""
    from eely_bringup.launcher import _rt_permitted
    from eely_msgs_py.bag import read_run_info
    out = tmp_path / "run"
    run = eely(["launch", "I.I", "--controller", "pid", "--duration", "3",
                "--max-record-lag", "0.01", "--no-plots", "--out", str(out)], 63)
    assert run.returncode == 0, explain(run)
    assert "waiting for the recorder" in (out / "logs" / "sim.log").read_text()
    import yaml
    meta = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]}
    per_step = {t: n for t, n in counts.items() if t != "/eely/sim/status"}
    assert set(per_step.values()) == {1500}, counts
    assert counts["/eely/sim/status"] == 2                  # the start and the end
    m = json.loads((out / "metrics.json").read_text())
    assert m["command_timeouts"] == 0 and m["recorded_steps"] == 1500
    permitted = _rt_permitted(10)
    expected = ("SCHED_FIFO priority 10 (loop nodes)" if permitted
                else "normal (SCHED_FIFO 10 not permitted)")
    assert read_run_info(out / "bag")["scheduling"] == expected
    for node in ("sim", "controller", "reference"):          # I.I has no supervisor
        log = (out / "logs" / f"{node}.log").read_text()
        assert ("running SCHED_FIFO priority 10" in log) == permitted, node
    assert "SCHED_FIFO" not in (out / "logs" / "recorder.log").read_text()
    assert re.search(r"waited for the recorder [1-9][0-9]* times, [0-9.]+ s of wall time",
                     (out / "logs" / "sim.log").read_text())


def test_launch_options_are_checked():
    bad = eely(["launch", "I.I", "--controller", "pid", "--rt-priority", "120", "--out",
                "/tmp/never-written"], 64)
    assert bad.returncode != 0 and "--rt-priority: must be in [0, 99]" in bad.stderr
    bad = eely(["launch", "I.I", "--controller", "pid", "--max-record-lag", "0", "--out",
                "/tmp/never-written"], 64)
    assert bad.returncode != 0 and "--max-record-lag: must be in (0, inf)" in bad.stderr
    bad = eely(["launch", "IV", "--controller", "pid", "--set", "world.seed=-1", "--out",
                "/tmp/never-written"], 64)
    assert bad.returncode == 2 and "world.seed: must be an integer in [0, 2^63)" in bad.stderr
    from pathlib import Path
    assert not Path("/tmp/never-written").exists()


def test_two_namespaced_runs_on_one_domain_are_each_the_in_process_run(tmp_path):
    """Two graph runs at once on one ROS_DOMAIN_ID, in namespaces /a and /b, with different
    laws: both complete, each bag holds only its own run's messages (none foreign, every
    topic's count the run's) under the plain topic names with its namespace in the run
    info, and each equals its in-process run bit for bit. Normal scheduling: eight loop
    nodes at SCHED_FIFO on two cores starve the recorders."""
    import subprocess

    domain = 67
    runs = {"a": ("gsta", "III"), "b": ("pid", "III")}
    procs = {}
    for ns, (law, scenario) in runs.items():
        procs[ns] = subprocess.Popen(
            [sys.executable, "-m", "eely_bringup.cli", "launch", scenario, "--controller", law,
             "--duration", "4", "--no-plots", "--namespace", ns, "--domain-id", str(domain),
             "--rt-priority", "0", "--out", str(tmp_path / ns)], env=ros_env(domain),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True)
    for ns, proc in procs.items():
        out, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, (ns, explain(subprocess.CompletedProcess(
            proc.args, proc.returncode, out, err)))
    for ns, (law, scenario) in runs.items():
        sim = eely(["sim", scenario, "--controller", law, "--duration", "4", "--no-plots",
                    "--out", str(tmp_path / f"sim-{ns}")], domain)
        assert sim.returncode == 0, sim.stderr
        a, b = states(tmp_path / ns), states(tmp_path / f"sim-{ns}")
        assert sorted(a) == sorted(b) and len(a) == 2000
        assert all(a[t].tobytes() == b[t].tobytes() for t in a), ns        # bit for bit
        m = json.loads((tmp_path / ns / "metrics.json").read_text())
        assert m["status"] == "completed" and m["controller"] == law
        assert not m["foreign_messages"] and m["foreign_publishers"] == 0
        info = json.loads((tmp_path / ns / "bag" / "eely_run.json").read_text())
        assert info["namespace"] == f"/{ns}"
        meta = yaml.safe_load((tmp_path / ns / "bag" / "metadata.yaml").read_text())
        counts = {t["topic_metadata"]["name"]: t["message_count"]
                  for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]}
        assert counts[T.JOINTS] == counts[T.ACTUATORS] == counts[T.CLOCK] == 2000, counts
        mg, ms = _metrics(tmp_path / ns), _metrics(tmp_path / f"sim-{ns}")
        for key in ("ame", "rmse", "sigma", "steps", "recorded_steps"):
            assert mg[key] == ms[key], (ns, key)
    assert "namespace" not in json.loads((tmp_path / "sim-a" / "bag" / "eely_run.json")
                                         .read_text())


def test_a_bad_namespace_is_refused_naming_the_option(tmp_path):
    got = eely(["launch", "III", "--controller", "pid", "--namespace", "/a/9b", "--out",
                str(tmp_path / "r")], 68)
    assert got.returncode == 3
    assert "--namespace: must be a ROS namespace" in got.stderr and "'/a/9b'" in got.stderr


def test_a_hostile_node_on_the_domain_costs_the_run_nothing(tmp_path):
    """A node on the run's domain floods every input topic with malformed messages at the
    awaited stamps (about 850 a second: NaN, Inf, wrong lengths, 20 000 values, unknown and
    repeated names, absurd magnitudes, long frame ids, zero quaternions, frame `map`, a
    /clock of 0). The run completes, its trajectory equals the clean in-process run bit for
    bit, every output is written, and the foreign messages and publisher are counted."""
    import subprocess

    domain = 66
    injector = subprocess.Popen(
        [sys.executable, "-m", "eely_bringup.fault_injector", "--rate", "850",
         "--duration", "600"], env=ros_env(domain), stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, start_new_session=True)
    args = ["III", "--controller", "gsta", "--duration", "4"]
    try:
        graph = eely(["launch", *args, "--command-timeout", "30", "--domain-id", str(domain),
                      "--no-plots", "--out", str(tmp_path / "graph")], domain)
    finally:
        injector.send_signal(signal.SIGINT)
        injector.communicate(timeout=60)
    assert graph.returncode == 0, explain(graph)
    sim = eely(["sim", *args, "--no-plots", "--out", str(tmp_path / "sim")], domain)
    assert sim.returncode == 0, sim.stderr
    a, b = states(tmp_path / "graph"), states(tmp_path / "sim")
    assert sorted(a) == sorted(b) and len(a) == 2000
    assert all(a[t].tobytes() == b[t].tobytes() for t in a)         # bit for bit
    m = json.loads((tmp_path / "graph" / "metrics.json").read_text())
    assert m["status"] == "completed" and (tmp_path / "graph" / "report.md").exists()
    assert m["command_timeouts"] == 0
    assert m["rejected_commands"] > 100                      # the foreign commands
    assert m["foreign_publishers"] >= 1                      # the injector, noticed
    assert sum(m["foreign_messages"].values()) > 100         # kept in the bag, skipped
    assert "/eely/cmd/actuators" in m["foreign_messages"]
    sim_log = (tmp_path / "graph" / "logs" / "sim.log").read_text()
    assert "foreign publisher on /eely/cmd/actuators: node /eely_fault_injector" in sim_log
    mg, ms = _metrics(tmp_path / "graph"), _metrics(tmp_path / "sim")
    for key in ("ame", "rmse", "sigma", "steps", "recorded_steps"):
        assert mg[key] == ms[key], key


def test_a_late_subscriber_gets_the_robot_description(launch_bg):
    """The simulator latches the URDF on /robot_description (transient local): a viewer
    that joins when the run is already under way still receives it, once.

    The run is long enough to outlive the wait and is stopped as soon as the description
    came: a 20 s run (about 12 s of wall time left when the probe joins) probably ended
    before a probe slowed by the suite's load had matched the publisher (twice in five
    fresh-clone runs of the suite)."""
    import threading
    import time

    from std_msgs.msg import String

    from eely_model.urdf import urdf_xml
    from eely_msgs_py import topics as T
    from eely_msgs_py.ros import qos_profile
    from tests.eely_bringup.test_nodes import _Probe

    proc, out = launch_bg(69, "120", "--domain-id", "69")   # the probe's domain
    try:
        wait_for_bag(out, 300_000)                         # the run is under way
        probe = _Probe(69)
        got: list[str] = []
        done = threading.Event()

        def on_description(msg):
            got.append(msg.data)
            done.set()

        probe.node.create_subscription(String, T.ROBOT_DESCRIPTION, on_description,
                                       qos_profile(T.DESCRIPTION_QOS))
        try:
            assert done.wait(30), "no /robot_description within 30 s of subscribing"
            time.sleep(0.5)
        finally:
            probe.close()
        assert got == [urdf_xml()]
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=120)


def test_the_live_viz_node_publishes_what_eely_viz_writes(tmp_path, launch_bg):
    """``viz_node`` beside a graph run (III, STA, 10 s): every MarkerArray it publishes is,
    byte for byte (up to DDS's padding), the one ``eely viz`` writes from the run's bag for
    that stamp."""
    import threading

    from mcap.reader import make_reader
    from rosbags.typesys import Stores, get_typestore
    from visualization_msgs.msg import MarkerArray

    from eely_bringup.viz import MARKERS, write_viz
    from eely_msgs_py.ros import qos_profile
    from eely_msgs_py.topics import QosSpec
    from tests.eely_bringup.graph_helpers import spawn
    from tests.eely_bringup.test_nodes import _Probe

    store = get_typestore(Stores.ROS2_KILTED)

    def stamp_of(data):
        m = store.deserialize_cdr(data, "visualization_msgs/msg/MarkerArray").markers[0]
        return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec

    probe = _Probe(77)
    got: dict[int, bytes] = {}
    lock = threading.Lock()

    def on_markers(data):
        with lock:
            got[stamp_of(data)] = bytes(data)

    probe.node.create_subscription(MarkerArray, MARKERS, on_markers,
                                   qos_profile(QosSpec("reliable", "volatile", 50)), raw=True)
    viz = spawn(["-m", "eely_bringup.nodes_entry", "viz", "--ros-args", "-p", "scenario:=III",
                 "-p", "every:=10"], 77, tmp_path / "viz.log")
    try:
        assert wait_for_log(tmp_path / "viz.log", "publishing", 120), \
            (tmp_path / "viz.log").read_text()
        proc, out = launch_bg(77, "10", "--domain-id", "77")
        assert proc.wait(timeout=600) == 0, proc.stderr.read() if proc.stderr else ""
    finally:
        stop(viz)
        probe.close()
    res = write_viz(out)
    with open(res.path, "rb") as fh:
        written = {stamp_of(msg.data): msg.data
                   for _, ch, msg in make_reader(fh).iter_messages(topics=[MARKERS])}
    def same(live, file):      # DDS may pad a received message to a multiple of 4 bytes
        return (live[:len(file)] == file and len(live) - len(file) < 4
                and not any(live[len(file):]))

    bad = [s for s in sorted(got) if not same(got[s], written[s])]

    def first_difference(s):
        a, b = (store.deserialize_cdr(d, "visualization_msgs/msg/MarkerArray").markers
                for d in (got[s], written[s]))
        for x, y in zip(a, b, strict=False):
            for f in ("ns", "id", "header", "points", "pose", "text", "scale", "color"):
                if getattr(x, f) != getattr(y, f):
                    return f"t = {s / 1e9} s, {x.ns}[{x.id}].{f}: {getattr(x, f)} != {getattr(y, f)}"
        return (f"t = {s / 1e9} s: {len(a)} markers live, {len(b)} in the file, "
                f"{len(got[s])} and {len(written[s])} bytes")

    def only_missing(s):       # an input that came too late: left out, nothing else differs
        a, b = (store.deserialize_cdr(d, "visualization_msgs/msg/MarkerArray").markers
                for d in (got[s], written[s]))
        text_a, text_b = a[-1].text, b[-1].text
        kept = [m for m in b if m.ns in {x.ns for x in a}]
        return text_b.startswith(text_a) and len(a) == len(kept) and all(
            x.points == y.points for x, y in zip(a[:-1], kept[:-1], strict=True))

    # the viz node is not in the lockstep: what a publisher sends before the node has
    # discovered it (seconds on a slow machine) or after the node stopped waiting for it
    # (it says so at the end: "N without every input") is not there; those frames leave
    # the input out and nothing else
    assert all(only_missing(s) for s in bad), first_difference(bad[0])
    assert len(got) >= 250                              # of 500 (5000 states, every 10th)
    assert len(got) - len(bad) >= 250, \
        f"{len(bad)} of {len(got)} without every input; first: {first_difference(bad[0])}"



def test_a_realtime_run_records_every_steps_latency_and_stays_near_the_lockstep_run(tmp_path):
    """``eely launch --realtime``: the simulator as the vehicle's driver on the wall clock,
    the others on wall time. Every step's timing is in the bag and in ``metrics.json`` as
    the bag says; no ``/clock``; the trajectory stays close to the lockstep run's. (How
    many answers are in time depends on the machine and on SCHED_FIFO being permitted:
    ``bench/realtime.py`` measures it.)"""
    args = ["III", "--controller", "gsta", "--duration", "3"]
    graph = eely(["launch", *args, "--realtime", "--no-plots", "--out", str(tmp_path / "rt")],
                 93)
    assert graph.returncode == 0, explain(graph)
    assert re.search(r"real time: [\d.]+ % of 1500 steps answered within the step \(2 ms\); "
                     r"latency p50 [\d.]+ ms, p99 [\d.]+ ms", graph.stdout), graph.stdout
    sim = eely(["sim", *args, "--no-plots", "--out", str(tmp_path / "sim")], 93)
    assert sim.returncode == 0, sim.stderr
    bag = tmp_path / "rt" / "bag"
    with AnyReader([bag]) as reader:
        topics = {c.topic for c in reader.connections}
        rows = {}
        for conn, _, raw in reader.messages([c for c in reader.connections
                                             if c.topic == T.SIM_TIMING]):
            msg = reader.deserialize(raw, conn.msgtype)
            assert tuple(msg.name) == T.SIM_TIMING_NAMES
            rows[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = msg.position
    assert T.CLOCK not in topics and T.SIM_TIMING in topics
    assert sorted(rows) == [k * 2_000_000 for k in range(1500)]   # every step, in order
    timing = np.array([rows[s] for s in sorted(rows)])
    m = _metrics(tmp_path / "rt")
    rt = m["realtime"]
    answered = timing[:, 2] > 0.5
    assert rt["steps"] == 1500 and rt["held"] == int(np.sum(timing[:, 1] > 0.5))
    assert rt["held"] == m["command_timeouts"]            # the steps that held the last
    assert rt["unanswered"] == int(np.sum(~answered))
    assert rt["within_step"] == int(np.sum(answered & (timing[:, 0] < 0.002)))
    assert sum(rt["histogram"]["counts"]) == int(answered.sum())
    lat = rt["latency_ms"]
    assert lat["p50"] == pytest.approx(np.quantile(timing[answered, 0] * 1e3, 0.5), rel=1e-5)
    assert 0 < lat["p50"] <= lat["p90"] <= lat["p99"] <= lat["p99.9"] <= lat["max"]
    assert rt["within_step_fraction"] == rt["within_step"] / 1500
    assert m["status"] == "completed" and m["foreign_messages"] == {}
    report = (tmp_path / "rt" / "report.md").read_text()
    assert "The simulator as the vehicle's driver (real time)" in report
    from eely_bringup.analysis import load_run, plot_run

    drawn = plot_run(load_run(tmp_path / "rt"), tmp_path / "plots")
    assert drawn[-1].name == "latency.png" and drawn[-1].stat().st_size > 10_000
    ms = _metrics(tmp_path / "sim")
    for comp in ("x", "y", "z"):                       # physically close: millimetres
        assert abs(m["rmse"][comp] - ms["rmse"][comp]) < 5e-3, comp
    assert abs(m["sigma"]["min"] - ms["sigma"]["min"]) < 0.02
