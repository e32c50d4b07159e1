"""What a ROS 2 user does: the executables one by one with the shipped parameter files,
typed parameters, bad values, and the launch file (what can be checked without launch)."""

from __future__ import annotations

import ast
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from eely_msgs_py import topics as T
from tests.eely_bringup.graph_helpers import eely, ros_env, stop, wait_for_log, wait_until


def _prefix_paths():
    import os

    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    return get_package_prefix, get_package_share_directory


def _executable(package: str, name: str) -> Path:
    get_prefix, _ = _prefix_paths()
    return Path(get_prefix(package)) / "lib" / package / name


def _config(name: str) -> Path:
    _, get_share = _prefix_paths()
    return Path(get_share("eely_bringup")) / "config" / f"{name}.yaml"


REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("eely_model", "eely_msgs_py", "eely_reference", "eely_osf_controller",
            "eely_sim_node", "eely_bringup")


def _env(domain):
    """The run's environment, with this tree's packages first on the path.

    The executables (``lib/<package>/``), the ament index and the parameter files are the
    installed ones; the modules they import are this tree's, which are the installed ones
    byte for byte (:func:`test_the_installed_packages_are_this_tree`) and whose kernels the
    other tests have compiled already (the installed copy's would compile again: 2 min).
    """
    import os

    env = ros_env(domain)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    return env


def _start(package, exe, config, domain, log, *extra):
    """``ros2 run <package> <exe> --ros-args --params-file <config> -p ...`` (what it runs)."""
    cmd = [str(_executable(package, exe)), "--ros-args", "--params-file",
           str(_config(config))]
    for item in extra:
        cmd += ["-p", item]
    return subprocess.Popen(cmd, env=_env(domain), stdout=log.open("wb"),
                            stderr=subprocess.STDOUT, start_new_session=True)


def _message_counts(bag):
    """Topic -> messages, as the bag's ``metadata.yaml`` counts them."""
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    return {t["topic_metadata"]["name"]: t["message_count"]
            for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]}


def test_five_executables_one_by_one_run_the_simulator_as_a_realtime_driver(tmp_path):
    """The README's one-by-one recipe for the driver's view: the shipped parameter files,
    ``realtime:=true`` on the simulator and the recorder, wall time and no lockstep on the
    others, the loop's nodes at SCHED_FIFO (``rt_priority:=10``: with normal scheduling most
    steps hold on a loaded machine, and GSTA can diverge on commands that late). The run
    ends everywhere, its bag has the driver's timing of every step and no ``/clock``."""
    domain = 79
    out = tmp_path / "run"
    dur = "duration:=2.0"
    wall = ("use_sim_time:=false", "rt_priority:=10")
    nodes = {"recorder": ("eely_bringup", "recorder", ("realtime:=true", f"out:={out / 'bag'}")),
             "sim": ("eely_sim_node", "sim_node", ("realtime:=true", "rt_priority:=10")),
             "controller": ("eely_osf_controller", "controller_node",
                            (*wall, "lockstep:=false")),
             "supervisor": ("eely_osf_controller", "supervisor_node", wall),
             "reference": ("eely_reference", "reference_node", wall)}
    logs = {n: tmp_path / f"{n}.log" for n in nodes}
    procs = {}
    try:
        for name, (package, exe, extra) in nodes.items():
            procs[name] = _start(package, exe, name, domain, logs[name], dur, *extra)
        for name in ("sim", "recorder", "controller", "supervisor", "reference"):
            assert procs[name].wait(timeout=300) == 0, logs[name].read_text()
    finally:
        for proc in procs.values():
            stop(proc)
    assert "steps of 2 ms on the wall clock (realtime)" in logs["sim"].read_text()
    counts = _message_counts(out / "bag")
    assert T.CLOCK not in counts and counts[T.SIM_TIMING] == 1000
    assert counts[T.JOINTS] == 1000
    assert eely(["report", str(out)], domain).returncode == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "completed" and m["realtime"]["steps"] == 1000


def test_the_installed_packages_are_this_tree():
    """Every file of the six packages (modules, scenarios, parameter, gains, campaign and
    launch files) is installed, byte for byte: what the executables import from this tree is
    what a user's install runs."""
    import sysconfig

    site = Path(sysconfig.get_paths()["purelib"])
    files = [f for pkg in PACKAGES for f in (REPO / pkg).rglob("*")
             if f.is_file() and "__pycache__" not in f.parts]
    assert len(files) > 80
    for f in files:
        installed = site / f.relative_to(REPO)
        assert installed.is_file(), f"{installed} is not installed"
        assert installed.read_bytes() == f.read_bytes(), f"{installed} differs from {f}"


def test_five_executables_one_by_one_run_scenario_iii_to_a_complete_bag(tmp_path):
    """As a user would, with the shipped parameter files (scenario III) and one typed
    parameter, ``duration``: the recorder records what III publishes (no reference topic
    III has no task for), says what it waits for, and ends once the bag holds every step."""
    domain = 76
    out = tmp_path / "run"
    dur = "duration:=2.0"
    logs = {n: tmp_path / f"{n}.log" for n in ("recorder", "reference", "controller",
                                                 "supervisor", "sim")}
    procs = {"recorder": _start("eely_bringup", "recorder", "recorder", domain,
                                logs["recorder"], dur, f"out:={out / 'bag'}")}
    try:
        # alone, it waits for the run's publishers and says so (at least every few seconds)
        assert wait_for_log(logs["recorder"], "waiting", 60), logs["recorder"].read_text()
        said = logs["recorder"].read_text()
        assert "for a publisher of /clock" in said and T.REFERENCE_SIGMA not in said
        procs["sim"] = _start("eely_sim_node", "sim_node", "sim", domain, logs["sim"], dur)
        procs["controller"] = _start("eely_osf_controller", "controller_node", "controller",
                                     domain, logs["controller"], dur)
        procs["supervisor"] = _start("eely_osf_controller", "supervisor_node", "supervisor",
                                     domain, logs["supervisor"], dur)
        procs["reference"] = _start("eely_reference", "reference_node", "reference", domain,
                                    logs["reference"], dur)
        assert procs["sim"].wait(timeout=300) == 0, logs["sim"].read_text()
        assert procs["recorder"].wait(timeout=120) == 0, logs["recorder"].read_text()
        # the nodes that served the run end with it, by themselves (end_with_run)
        for name in ("controller", "supervisor", "reference"):
            assert procs[name].wait(timeout=10) == 0, logs[name].read_text()
            assert "the simulator has ended the run: exiting" in logs[name].read_text()
    finally:
        for proc in procs.values():
            stop(proc)
    assert "finished after 1000 steps (0 timeouts, 0 rejected)" in logs["sim"].read_text()
    counts = _message_counts(out / "bag")
    assert set(counts) == {T.CLOCK, T.ODOMETRY, T.JOINTS, T.HEAD, T.ACTUATORS,
                           T.REFERENCE_HEAD, T.SUPERVISOR_STATUS, T.CONTROLLER_STATUS,
                           T.ALLOCATION_STATUS, T.SIM_STATUS}
    assert {n for t, n in counts.items() if t != T.SIM_STATUS} == {1000}, counts
    report = eely(["report", str(out)], domain)      # the bag describes its own run
    assert report.returncode == 0, report.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["scenario"] == "III" and m["controller"] == "gsta" and m["steps"] == 1000
    assert m["status"] == "completed"                # the recorder saw every step


def _start_run(tmp_path, domain, *extra):
    """The five executables of a III run, started as a user would (the recorder first)."""
    out = tmp_path / "run"
    logs = {n: tmp_path / f"{n}.log" for n in ("recorder", "reference", "controller",
                                                 "supervisor", "sim")}
    procs = {"recorder": _start("eely_bringup", "recorder", "recorder", domain,
                                logs["recorder"], *extra, f"out:={out / 'bag'}")}
    for name, package, exe in (("sim", "eely_sim_node", "sim_node"),
                               ("controller", "eely_osf_controller", "controller_node"),
                               ("supervisor", "eely_osf_controller", "supervisor_node"),
                               ("reference", "eely_reference", "reference_node")):
        procs[name] = _start(package, exe, name, domain, logs[name], *extra)
    return out, procs, logs


@pytest.mark.parametrize("target,signals,status", [
    ("sim", ("SIGINT", "SIGINT"), "ended_early"),
    ("recorder", ("SIGTERM",), "interrupted"),
], ids=["sigint-twice-to-the-simulator", "sigterm-to-the-recorder"])
def test_a_signal_to_one_node_ends_it_cleanly_and_the_bag_is_finalised(tmp_path, target,
                                                                       signals, status):
    """Nodes started one by one (``ros2 run``): SIGINT twice to the simulator ends the run
    everywhere within 5 s (it publishes its final status; the others end with it, the
    recorder at that last state); SIGTERM to the recorder finalises its bag as
    ``interrupted`` with the steps it holds. No process aborts or prints a traceback."""
    import os
    import signal as sig

    out, procs, logs = _start_run(tmp_path, 79, "duration:=60.0")
    try:
        assert wait_for_log(logs["sim"], "starting", 300), logs["sim"].read_text()
        path = out / "bag" / "bag.mcap"
        wait_until(lambda: path.exists() and path.stat().st_size > 300_000, 120, 0.1)
        t0 = time.monotonic()
        for name in signals:
            os.killpg(procs[target].pid, getattr(sig, name))
            time.sleep(0.2)
        assert procs[target].wait(timeout=10) == 0, logs[target].read_text()
        if target == "sim":
            for name, proc in procs.items():
                assert proc.wait(timeout=max(0.1, t0 + 5.0 - time.monotonic())) == 0, (
                    name, logs[name].read_text())
        assert time.monotonic() - t0 <= 5.0
    finally:
        for proc in procs.values():
            stop(proc)
    for name, log in logs.items():
        text = log.read_text(errors="replace")
        assert "Traceback" not in text and "Fatal Python error" not in text, (name, text)
        assert "terminate called" not in text, (name, text)
    assert f"stopping: {signals[0]}" in logs[target].read_text()
    assert (out / "bag" / "metadata.yaml").exists()
    report = eely(["report", str(out), "--no-plots"], 79)
    assert report.returncode == 0, report.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == status and 0 < m["recorded_steps"] < m["steps"] == 30_000, m
    assert f"{m['recorded_steps']} of 30000 steps recorded" in report.stdout


@pytest.mark.parametrize("args,message", [
    (["scenario:=V"], "scenario: unknown scenario 'V'"),
    (["duration:=-1.0"], "parameter duration: must be in [0, inf), got -1.0"),
    (["overrides:='{\"tasks.0.kind\": \"elbow\"}'"],
     "tasks[0].kind: must be an installed task kind (head, "),
    (["overrides:={\"duration\": 10.0}"], "a JSON value such as overrides must be quoted"),
    (["steps:=0"], "parameter steps: must be -1 or an integer >= 1, got 0"),
])
def test_a_bad_value_exits_2_naming_the_field(args, message):
    cmd = [str(_executable("eely_sim_node", "sim_node")), "--ros-args"]
    for a in args:
        cmd += ["-p", a]
    out = subprocess.run(cmd, env=_env(77), capture_output=True, text=True, timeout=120,
                         check=False)
    assert out.returncode == 2, out.stderr
    assert message in out.stderr


def _launch_file_functions(*names):
    """Functions of the installed launch file that need no ``launch`` (which is not on the
    package registries here), compiled from its text: the real code, without its imports."""
    _, get_share = _prefix_paths()
    path = Path(get_share("eely_bringup")) / "launch" / "eely.launch.py"
    tree = ast.parse(path.read_text())
    body = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name in names]
    namespace = {"Path": Path, "Any": object, "shlex": shlex}
    exec(compile(ast.Module(body=body, type_ignores=[]), str(path), "exec"), namespace)
    return tree, [namespace[n] for n in names]


def test_the_launch_file_is_installed_and_starts_what_eely_launch_starts(tmp_path):
    """The file is checked as text and through the plan it follows,
    :func:`eely_bringup.launcher.prepare`, which ``eely launch`` follows too (the graph test
    compares the two parameter files); its arguments, their descriptions (the shipped
    scenarios, the installed laws), its conversion errors and its log redirection are
    its own functions, run here."""
    from eely_bringup.launcher import LaunchOptions, prepare
    from eely_model.scenario import shipped_scenario_ids

    tree, (arguments, number, flag, to_log) = _launch_file_functions(
        "arguments", "_number", "_flag", "_to_log")
    functions = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in functions
    names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    assert {"prepare", "Node", "DeclareLaunchArgument", "LaunchConfiguration",
            "dds_profile", "check_namespace", "OnProcessExit", "Shutdown"} <= names
    declared = arguments()
    assert set(declared) == {"scenario", "controller", "out", "duration", "rt_priority",
                             "namespace", "realtime", "portable"}
    assert f"({', '.join(shipped_scenario_ids())})" in declared["scenario"][1]
    assert "IV" in declared["scenario"][1] and "gsta" in declared["controller"][1]
    assert number("duration", "2", float) == 2.0
    with pytest.raises(ValueError, match=r"^launch argument duration: must be a number, "
                                         r"got 'abc'$"):
        number("duration", "abc", float)
    assert flag("realtime", "True") is True and flag("realtime", "false") is False
    with pytest.raises(ValueError, match=r"^launch argument realtime: must be true or false, "
                                         r"got 'yes'$"):
        flag("realtime", "yes")
    log = tmp_path / "a b" / "sim.log"
    log.parent.mkdir()
    cmd = shlex.split(to_log(log, "sim")) + [sys.executable, "-c", "print('to the log')"]
    assert subprocess.run(cmd, check=False).returncode == 0
    assert log.read_text() == "to the log\n"
    plan = prepare(LaunchOptions("III", "gsta", tmp_path / "x", {"duration": 5.0}))
    assert [n for n, _, _ in plan.nodes] == ["recorder", "reference", "controller",
                                             "supervisor", "sim"]
    for _, package, exe in plan.nodes:                 # what launch_ros.actions.Node runs
        assert _executable(package, exe).is_file(), (package, exe)
    params = yaml.safe_load(plan.params_file.read_text())
    assert params["/**"]["ros__parameters"]["scenario"] == str(plan.scenario_file.resolve())
    assert yaml.safe_load(plan.scenario_file.read_text())["duration"] == 5.0
    assert params["/**/eely_recorder"]["ros__parameters"]["complete_at"] == 2499 * 2_000_000
    rt = prepare(LaunchOptions("III", "gsta", tmp_path / "rt", {"duration": 5.0},
                               realtime=True))
    params = yaml.safe_load(rt.params_file.read_text())
    assert params["/**"]["ros__parameters"]["use_sim_time"] is False   # the vehicle's view
    assert params["/**/eely_sim"]["ros__parameters"]["realtime"] is True
    assert params["/**/eely_sim"]["ros__parameters"]["max_record_lag"] == 0.0
    assert params["/**/eely_controller"]["ros__parameters"]["lockstep"] is False
    recorded = params["/**/eely_recorder"]["ros__parameters"]["topics"]
    assert "/clock" not in recorded and "/eely/sim/timing" in recorded
    matches = json.loads(params["/**/eely_sim"]["ros__parameters"]["expect_matches"])
    assert matches["/eely/state/joints"] == 4 and "/clock" not in matches


def test_nodes_wait_with_a_word(tmp_path):
    """A controller with no simulator says what it waits for, at least every few seconds."""
    log = tmp_path / "controller.log"
    proc = _start("eely_osf_controller", "controller_node", "controller", 78, log,
                  "duration:=1.0")
    try:
        assert wait_for_log(log, "waiting", 60), log.read_text()
        assert "for a publisher of /eely/state/odometry" in log.read_text()
        t0 = time.monotonic()
        while log.read_text().count("waiting") < 2 and time.monotonic() - t0 < 15:
            time.sleep(0.2)
        assert log.read_text().count("waiting") >= 2          # said again within 15 s
    finally:
        stop(proc)


def _sim(tmp_path, domain, *params, timeout=120):
    log = tmp_path / "sim.log"
    proc = _start("eely_sim_node", "sim_node", "sim", domain, log, *params)
    try:
        code = proc.wait(timeout=timeout)
    finally:
        stop(proc)
    return code, log.read_text()


def test_the_start_wait_has_a_bound(tmp_path):
    code, log = _sim(tmp_path, 80, "wait_for_nodes:=eely_nobody", "start_timeout:=3.0")
    assert code == 1
    assert "not started within 3 s: still waiting for " in log
    assert "nodes eely_nobody to announce themselves" in log


def test_the_shipped_simulator_file_waits_for_no_supervisor_without_a_set_based_task(tmp_path):
    code, log = _sim(tmp_path, 82, "scenario:=I.I", "start_timeout:=3.0")
    assert code == 1                                 # nobody else is there: bounded wait
    assert "scenario I.I has no set-based task: not waiting for eely_supervisor" in log
    assert "eely_supervisor to announce" not in log.split("not waiting for")[-1]


def test_the_wait_for_the_recorder_has_a_bound(tmp_path):
    """No recorder at all, but backpressure on: each step would wait for its progress; after
    max_record_wait the simulator warns once and goes on to the end."""
    code, log = _sim(tmp_path, 81, "wait_for_nodes:=''", "wait_for_subscribers:=0",
                     "command_timeout:=0.02", "steps:=20", "max_record_lag:=0.01",
                     "max_record_wait:=1.0")
    assert code == 0, log
    assert "waiting for the recorder" in log
    assert log.count("going on without waiting for it again") == 1
    assert "finished after 20 steps" in log


def test_a_foreign_command_publisher_can_stop_the_run(tmp_path):
    """With foreign_publishers: stop, a second node publishing /eely/cmd/actuators stops the
    run cleanly (exit 4), named in the log."""
    from sensor_msgs.msg import JointState

    from eely_msgs_py.ros import qos_profile
    from tests.eely_bringup.test_nodes import _Probe

    probe = _Probe(83)
    probe.node.create_publisher(JointState, T.ACTUATORS, qos_profile(T.CONTROL_QOS))
    try:
        code, log = _sim(tmp_path, 83, "wait_for_nodes:=''", "wait_for_subscribers:=0",
                         "command_timeout:=0.05", "foreign_publishers:=stop",
                         "start_delay:=2.0")
    finally:
        probe.close()
    assert code == 4, log
    assert "foreign publisher on /eely/cmd/actuators: node /eely_test_probe" in log
    assert "stopping the run: foreign publisher /eely_test_probe" in log
