"""The launcher: every node of a run as its own process (or composed in one), plus the recorder.

``eely launch SCENARIO --controller X --out DIR`` writes the same run directory as
``eely sim`` (SPEC 10) from the node graph: the simulator in lockstep with the controller,
the reference generator, the supervisor (set-based scenarios) and the recorder. Every
process gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and the run's ``ROS_DOMAIN_ID``
(fresh unless given). The parameters of every node go into ``DIR/params.yaml`` and each
node's output into ``DIR/logs/<node>.log``. The loop's nodes run SCHED_FIFO where
permitted (``LaunchOptions.rt_priority``, their ``rt_priority`` parameter), the recorder at
a lower niceness; the run's info says which scheduling they got. Every process reads the
Fast DDS profile :data:`DDS_PROFILE` unless the environment names one.

The run ends when the simulator has done its steps, or when it diverged (status
``diverged``, the simulator's reason; the recorder ends at the last sane state). Ctrl-C
(SIGINT) or SIGTERM stops every node cleanly, the recorder last, so that the bag is
finalised. A node that dies ends the run: the launcher stops the rest, names the node and
exits non-zero; whatever was recorded stays (``eely bag recover`` if the recorder itself was
killed). A run whose recorder did not hold every step of every topic within
``drain_timeout`` of the simulator's end is ``incomplete``.
"""

from __future__ import annotations

import functools
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import yaml

from eely_bringup.errors import RunError
from eely_bringup.runner import describe_run, run_messages, run_topics
from eely_model.scenario import (
    Scenario,
    scenario_data,
    scenario_from_dict,
    split_overrides,
    write_scenario,
)
from eely_msgs_py import topics as T
from eely_msgs_py.bag import read_run_info, update_run_info
from eely_osf_controller import load_gains
from eely_osf_controller.plugins import check_law_name
from eely_sim_node.lockstep import DIVERGED_EXIT, FOREIGN_STOP_EXIT


def fresh_domain_id() -> int:
    """A ROS domain id for a run (1..100, from the launcher's pid)."""
    return 1 + os.getpid() % 100


DDS_PROFILE = Path(__file__).resolve().parent / "config" / "fastdds.xml"
"""The Fast DDS profile of a run's processes: reliable writers send a heartbeat every 20 ms
instead of 3 s, so that a sample the recorder missed is repaired at once (the file says
why)."""
DDS_PROFILE_VARIABLES = ("FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE")
"""Where Fast DDS looks for a profile file: one set by the user is left alone."""


def _named_profile(env: Mapping[str, str]) -> str | None:
    """The profile file the environment names (either variable), or None."""
    return next((env[v] for v in DDS_PROFILE_VARIABLES if env.get(v)), None)


def dds_profile() -> str:
    """The Fast DDS profile file a run's processes read: the user's, or :data:`DDS_PROFILE`."""
    return _named_profile(os.environ) or str(DDS_PROFILE)


def ros_environment(domain_id: int) -> dict[str, str]:
    """The environment of every process of a run.

    Loopback discovery, the run's domain, the Fast DDS profile (:func:`dds_profile`).
    """
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    if _named_profile(env) is None:
        env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(DDS_PROFILE)
    return env


@dataclass
class LaunchOptions:
    """What ``eely launch`` was asked for."""

    scenario: str
    controller: str
    out: Path
    overrides: dict[str, Any] = field(default_factory=dict)
    gains_file: str = ""
    domain_id: int | None = None
    composed: bool = False
    command_timeout: float = 2.0
    timeout_policy: str = "hold"
    foreign_publishers: str = "warn"
    """What the simulator does about a publisher on a control topic that is not the run's:
    ``warn`` (log and count it) or ``stop`` (the run stops, status ``stopped``)."""
    recorder_nice: int = 10
    """Niceness added to the recorder process: it is off the lockstep loop's critical path
    and catches up while the loop waits (queues hold 2 s); 0 to leave it alone. It stays at
    normal priority under a SCHED_FIFO loop: one priority below the loop, it took the CPU a
    monitor beside the run needs (``viz_node`` lost up to 65 % of the states), for no gain
    in the graph's speed (``bench/graph_rtf.py``)."""
    drain_timeout: float = 60.0
    """Wall seconds to let the recorder finish the last steps once the simulator is done."""
    rt_priority: int = 10
    """SCHED_FIFO priority of the loop's nodes (simulator, controller, supervisor, reference;
    their ``rt_priority`` parameter, taken once each is ready); 0 for normal scheduling.
    As ros2_control does for its control thread: woken by a message, a loop node runs at
    once instead of waiting for the scheduler's turn, which on a loaded 2-core machine is
    most of a step's time. Needs root, CAP_SYS_NICE or an RLIMIT_RTPRIO of at least this
    (``limits.conf``); without, the nodes run with normal priority and the run's info says
    so."""
    max_record_lag: float = 1.0
    """Simulated seconds the run may get ahead of what the recorder holds before the
    simulator waits for it (the queues hold 2 s, so nothing is lost)."""
    plots: bool = True
    """Draw the figures and the animation after the run (``plots/``); False writes the
    metrics and the tables only."""
    realtime: bool = False
    """Run the simulator as the vehicle's driver (``eely_sim_node.realtime``): it steps on
    the wall clock at the scenario's rate with the newest command and publishes no
    ``/clock``; the other nodes run as on the vehicle (wall time, the controller answering
    each state at once). Each step's latency is recorded (``/eely/sim/timing``)."""
    namespace: str = ""
    """ROS namespace of the run's nodes and topics (``/a``: ``/a/eely/...``, ``/a/clock``);
    '' for none. Runs in different namespaces share a domain without seeing each other."""


NAMESPACE = re.compile(r"(/[A-Za-z_][A-Za-z0-9_]*)+")
"""A ROS namespace: ``/`` then tokens of letters, digits and ``_`` (not starting with a digit)."""


def check_namespace(ns: str) -> str:
    """``ns`` as an absolute namespace ('' stays ''); raises RunError naming the field."""
    if not ns or ns == "/":
        return ""
    full = ns if ns.startswith("/") else "/" + ns
    if not NAMESPACE.fullmatch(full):
        raise RunError(f"--namespace: must be a ROS namespace (/name or /name/name, each name "
                       f"of letters, digits and _ not starting with a digit), got {ns!r}")
    return full


def expected_matches(topics: list[str], set_based: bool, realtime: bool = False,
                     estimated: bool = False) -> dict[str, dict[str, int]]:
    """Node -> topic -> endpoints its publisher (or subscription) of the topic must match.

    Every run topic is recorded (one subscriber: the recorder) and consumed by the loop
    nodes that need it; each subscription of a loop node needs its one publisher. On wall
    time (``realtime``) the reference generator takes its ticks from the joint states. With
    a state estimate (``estimated``) the estimator reads the state topics and the command,
    and the controller and supervisor read the estimate's topics.
    """
    state_readers = 2 + int(set_based and not estimated)
    readers = {T.JOINTS: state_readers + int(realtime), T.ODOMETRY: 2, T.CLOCK: 2,
               T.ACTUATORS: 2 + int(estimated), T.SUPERVISOR_STATUS: 2,
               T.ESTIMATE_ODOMETRY: 2, T.ESTIMATE_JOINTS: 2 + int(set_based),
               **dict.fromkeys(T.REFERENCE_TOPICS.values(), 2)}
    subs = {t: readers.get(t, 1) for t in topics}
    owners = {"eely_sim": (T.CLOCK, T.ODOMETRY, T.JOINTS, T.HEAD, T.SIM_STATUS, T.SIM_TIMING),
              "eely_controller": (T.ACTUATORS, T.CONTROLLER_STATUS, T.ALLOCATION_STATUS),
              "eely_supervisor": (T.SUPERVISOR_STATUS,),
              "eely_estimator": T.ESTIMATE_TOPICS,
              "eely_reference": tuple(T.REFERENCE_TOPICS.values())}
    out = {node: {t: subs[t] for t in mine if t in subs} for node, mine in owners.items()}
    out["eely_sim"][T.ACTUATORS] = 1                 # the command subscription
    return out


def write_params(opts: LaunchOptions, info: dict[str, Any], topics: list[str],
                 n_subscribers: int, wait_for: list[str], scenario_file: Path,
                 gains_overrides: dict[str, Any], complete_at: int = -1,
                 matches: dict[str, dict[str, int]] | None = None,
                 rt_priority: int = 0) -> Path:
    """Write ``DIR/params.yaml`` for every node of the run.

    Every node reads the run's one resolved scenario file (``scenario_file``); what is left
    in ``overrides`` are the gains overrides (``gains.*`` keys) for the controller.
    """
    common = {"scenario": str(scenario_file.resolve()), "duration": 0.0,
              "overrides": json.dumps(gains_overrides), "controller": opts.controller,
              "gains_file": opts.gains_file, "use_sim_time": not opts.realtime,
              "rt_priority": rt_priority}
    params: dict[str, dict[str, dict[str, Any]]] = {
        "/**": {"ros__parameters": common},
        "/**/eely_sim": {"ros__parameters": {"use_sim_time": False,
            "command_timeout": opts.command_timeout, "timeout_policy": opts.timeout_policy,
            "foreign_publishers": opts.foreign_publishers,
            "wait_for_subscribers": n_subscribers,
            "max_record_lag": 0.0 if opts.realtime else opts.max_record_lag,
            "wait_for_nodes": ",".join(wait_for), "realtime": opts.realtime}},
        "/**/eely_controller": {"ros__parameters": {"lockstep": not opts.realtime}},
        "/**/eely_estimator": {"ros__parameters": {"timeout_policy": opts.timeout_policy}},
        "/**/eely_recorder": {"ros__parameters": {
            "use_sim_time": False, "rt_priority": 0, "out": str((opts.out / "bag").resolve()),
            "topics": topics, "run_info": json.dumps(info), "complete_at": complete_at}},
    }
    for node, counts in (matches or {}).items():
        params.setdefault(f"/**/{node}", {"ros__parameters": {}})["ros__parameters"][
            "expect_matches"] = json.dumps(counts)
    path = opts.out / "params.yaml"
    with path.open("w") as fh:
        yaml.safe_dump(params, fh, sort_keys=False)
    return path


@dataclass(frozen=True)
class RunPlan:
    """What a launched run starts: its parameter file and its nodes.

    Attributes
    ----------
    scenario : the run's validated scenario (as written to ``scenario_file``).
    scenario_file : ``DIR/scenario.yaml``, the resolved scenario every node reads.
    params_file : ``DIR/params.yaml``, every node's parameters.
    nodes : ``(name, package, executable)`` of each node, in start order.
    info : the run description stored in the bag.
    """

    scenario: Scenario
    scenario_file: Path
    params_file: Path
    nodes: tuple[tuple[str, str, str], ...]
    info: dict[str, Any]

    @property
    def set_based(self) -> bool:
        """Whether the run has a supervisor (a set-based task)."""
        return bool(self.scenario.set_based_tasks)


NODE_EXECUTABLES = {"recorder": ("eely_bringup", "recorder"),
                    "reference": ("eely_reference", "reference_node"),
                    "controller": ("eely_osf_controller", "controller_node"),
                    "supervisor": ("eely_osf_controller", "supervisor_node"),
                    "estimator": ("eely_osf_controller", "estimator_node"),
                    "sim": ("eely_sim_node", "sim_node")}
"""Node name -> (ROS package, executable) as installed under ``lib/<package>/``."""


def prepare(opts: LaunchOptions) -> RunPlan:
    """Validate the options, write the run's scenario and parameter files; the plan.

    The configuration enters here once: the scenario is read with the overrides applied,
    validated, and written to ``DIR/scenario.yaml``; every node reads that file. Both
    ``eely launch`` and ``ros2 launch eely_bringup eely.launch.py`` call this.
    """
    if not 0.0 < opts.max_record_lag < math.inf:
        raise RunError(f"--max-record-lag: must be in (0, inf) s, got {opts.max_record_lag}")
    if not 0 <= opts.rt_priority <= 99:
        raise RunError(f"--rt-priority: must be in [0, 99] (0: normal scheduling), got "
                       f"{opts.rt_priority}")
    why = check_law_name(opts.controller)
    if why is not None:
        raise RunError(f"--controller: {why}")
    check_namespace(opts.namespace)
    sc_over, gains_over = split_overrides(opts.overrides)
    data, source = scenario_data(opts.scenario, sc_over)
    scenario = scenario_from_dict(data, str(source))
    load_gains(opts.gains_file or None, gains_over)           # validated before anything runs
    out = opts.out
    if (out / "bag").exists():
        raise RunError(f"{out / 'bag'} already exists (runs never overwrite)")
    (out / "logs").mkdir(parents=True, exist_ok=True)
    scenario_file = write_scenario(data, out / "scenario.yaml")
    set_based = bool(scenario.set_based_tasks)
    estimated = scenario.estimation.on
    if estimated and opts.realtime:
        raise RunError("estimation.filter: the estimator runs on the simulator's lockstep "
                       "steps; with --realtime set estimation.filter: none")
    info = describe_run(scenario, opts.controller, run_messages(scenario), scenario.steps, 1)
    info["graph"] = "composed" if opts.composed else "processes"
    if opts.realtime:
        info["clock"] = "realtime driver"
    rt_priority = opts.rt_priority if _rt_permitted(opts.rt_priority) else 0
    info["scheduling"] = (f"SCHED_FIFO priority {rt_priority} (loop nodes)" if rt_priority
                          else "normal" + (f" (SCHED_FIFO {opts.rt_priority} not permitted)"
                                           if opts.rt_priority else ""))
    topics = list(run_topics(scenario, opts.realtime))
    # every node announces itself once its endpoints are matched (expected_matches)
    wait_for = ["eely_recorder", "eely_reference", "eely_controller",
                *(["eely_supervisor"] if set_based else []),
                *(["eely_estimator"] if estimated else [])]
    gains_only = {k: v for k, v in opts.overrides.items() if k.startswith("gains.")}
    params = write_params(opts, info, topics, 2, wait_for, scenario_file, gains_only,
                          complete_at=scenario.last_stamp_ns,
                          matches=expected_matches(topics, set_based, opts.realtime,
                                                   estimated),
                          rt_priority=rt_priority)
    names = ["recorder", "reference", *(["estimator"] if estimated else []), "controller",
             *(["supervisor"] if set_based else []), "sim"]
    return RunPlan(scenario, scenario_file, params,
                   tuple((n, *NODE_EXECUTABLES[n]) for n in names), info)


def launch(opts: LaunchOptions) -> dict[str, Any]:
    """Run a scenario through the node graph; return the metrics (raises RunError)."""
    from eely_bringup.analysis import analyse_run

    plan = prepare(opts)
    scenario, info, out = plan.scenario, plan.info, opts.out
    procs: dict[str, subprocess.Popen[bytes]] = {}
    logs: dict[str, IO[bytes]] = {}
    status, reason = "completed", ""
    t0 = time.monotonic()
    # Ctrl-C and SIGTERM stop the run, even where the launcher inherited SIGINT ignored (a
    # background job of a non-interactive shell); a second signal while the nodes stop
    # changes nothing (they get their own SIGINT from _stop_all)
    interrupts = _Interrupts()
    previous = {sig: signal.signal(sig, interrupts.on_signal)
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        _start_nodes(plan, opts, procs, logs, interrupts)
        status, reason = _watch(procs, opts, interrupts)
    finally:
        _stop_all(procs, out / "logs")
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for fh in logs.values():
            fh.close()
    wall = time.monotonic() - t0
    bag = out / "bag"
    if (bag / "metadata.yaml").exists():
        recorded = read_run_info(bag)
        if status == "completed" and recorded.get("status") == "incomplete":
            status, reason = "incomplete", recorded.get("reason", "")   # it said why
        update_run_info(bag, {**info, "status": status, "reason": reason,
                              "wall_s": round(wall, 3)})
        metrics = analyse_run(out, plots=opts.plots)
    else:
        metrics = {"status": status, "reason": reason}
        (out / "metrics.json").write_text(json.dumps(
            {"scenario": scenario.id, "controller": opts.controller, "status": status,
             "reason": reason or "the recorder left no finished bag; try `eely bag recover`",
             "wall_s": round(wall, 3)}, indent=2) + "\n")
    if status != "completed":
        raise RunError(f"run {status}: {reason}")
    return metrics


def _start_nodes(plan: RunPlan, opts: LaunchOptions, procs: dict[str, subprocess.Popen[bytes]],
                 logs: dict[str, IO[bytes]], interrupts: _Interrupts) -> None:
    """Start the run's node processes (or the one composed), each logging to ``logs/``.

    None is started once the launcher was interrupted.
    """
    domain = opts.domain_id if opts.domain_id is not None else fresh_domain_id()
    env = ros_environment(domain)
    names = ["composed"] if opts.composed else [n for n, _, _ in plan.nodes]
    for name in names:
        if interrupts.name:
            return
        cmd = [sys.executable, "-m", "eely_bringup.nodes_entry", name]
        if name == "composed" and not plan.set_based:
            cmd.append("--no-supervisor")
        if name == "composed" and plan.scenario.estimation.on:
            cmd.append("--estimator")
        cmd += ["--ros-args", "--params-file", str(plan.params_file)]
        if check_namespace(opts.namespace):
            cmd += ["-r", f"__ns:={check_namespace(opts.namespace)}"]
        logs[name] = (opts.out / "logs" / f"{name}.log").open("wb")
        nice = opts.recorder_nice if name == "recorder" else 0
        procs[name] = subprocess.Popen(
            cmd, env=env, stdout=logs[name], stderr=subprocess.STDOUT, start_new_session=True,
            preexec_fn=functools.partial(_child_setup, nice))


def _watch(procs: dict[str, subprocess.Popen[bytes]], opts: LaunchOptions,
           interrupts: _Interrupts) -> tuple[str, str]:
    """Wait for the simulator's end (and the recorder's); ``(status, reason)`` of the run.

    A node that dies first ends the run, named with its exit status. A node that exits 0
    has seen the run end (the recorder once complete; the others once the simulator, still
    closing, has left the graph). A signal to the launcher ends the wait within 50 ms
    (``interrupted``; a diverged run stays ``diverged``).
    """
    out = opts.out
    main = "composed" if opts.composed else "sim"
    watch = StartWatch(out / "logs" / f"{main}.log")
    while True:
        if interrupts.name:
            return interrupts.outcome()
        done = procs[main].poll()
        if done is not None:
            if done == FOREIGN_STOP_EXIT:
                return "stopped", (f"the simulator stopped the run: a foreign publisher on a "
                                   f"control topic (see {out / 'logs' / 'sim.log'})")
            if done == DIVERGED_EXIT:
                if "recorder" in procs:          # it ends at the simulator's last status
                    _wait_for_recorder(procs["recorder"], opts.drain_timeout, interrupts)
                return "diverged", _sim_reason(out / "logs" / f"{main}.log")
            if done != 0:
                return "failed", _died(main, done, out)
            if "recorder" in procs and not _wait_for_recorder(procs["recorder"],
                                                              opts.drain_timeout, interrupts):
                if interrupts.name:
                    return interrupts.outcome()
                return "incomplete", (f"the recorder did not receive every step within "
                                      f"{opts.drain_timeout:g} s of the simulator's end (see "
                                      f"{out / 'logs' / 'recorder.log'})")
            return "completed", ""
        watch.report()
        dead = [(n, p.returncode) for n, p in procs.items()   # exit 0: the run's end seen
                if n != main and p.poll() is not None and p.returncode != 0]
        if dead:
            name, rc = dead[0]
            return "failed", _died(name, int(rc), out)
        time.sleep(0.05)


class StartWatch:
    """Says on stderr what a launched run waits for while it has not started.

    Every :data:`REPORT_S` seconds until the simulator's log says ``starting``: its last
    ``waiting ...`` line (which node or endpoint), or that the nodes are still loading.
    """

    REPORT_S = 5.0

    def __init__(self, log: Path) -> None:
        self.log = log
        self.t0 = time.monotonic()
        self.said = self.t0
        self.started = False

    def report(self) -> None:
        """Check the log; say what the start waits for if it is time to."""
        now = time.monotonic()
        if self.started or now - self.said < self.REPORT_S:
            return
        self.said = now
        text = self.log.read_text(errors="replace") if self.log.exists() else ""
        if "starting:" in text:
            self.started = True
            return
        waits = [line.split("] ", 2)[-1] for line in text.splitlines() if "waiting" in line]
        what = waits[-1] if waits else "the nodes to load their kernels and connect"
        sys.stderr.write(f"eely: not started after {now - self.t0:.0f} s: {what}\n")


def _wait_for_recorder(proc: subprocess.Popen[bytes], timeout: float,
                       interrupts: _Interrupts) -> bool:
    """Wait for the recorder to hold every step (it ends by itself), saying so.

    Returns whether it ended within ``timeout`` wall seconds (and before an interrupt).
    """
    end = time.monotonic() + timeout
    said = time.monotonic()
    while proc.poll() is None and time.monotonic() < end and not interrupts.name:
        if time.monotonic() - said >= StartWatch.REPORT_S:
            said = time.monotonic()
            sys.stderr.write(f"eely: the simulator is done; waiting up to "
                             f"{end - said:.0f} s more for the recorder to write the last "
                             f"steps\n")
        time.sleep(0.05)
    return proc.poll() is not None


def _sim_reason(log: Path) -> str:
    """Why the simulator ended the run early: its ``finished after ...; reason`` line."""
    text = log.read_text(errors="replace") if log.exists() else ""
    done = [line for line in text.splitlines() if "finished after" in line and "; " in line]
    return done[-1].split("; ", 1)[1].strip() if done else f"the simulator diverged (see {log})"


def _rt_permitted(priority: int) -> bool:
    """Whether this process may give its children SCHED_FIFO ``priority``.

    Tried on this process itself, then undone.
    """
    if priority <= 0 or not hasattr(os, "SCHED_FIFO"):
        return False
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        os.sched_setscheduler(0, before[0], before[1])
    except (OSError, ValueError):
        return False
    return True




class _Interrupts:
    """The launcher's SIGINT and SIGTERM: the first is noted (:attr:`name`), never raised.

    The watch sees it within 50 ms and stops the run. An exception raised from the handler
    would land wherever the launcher is, inside ``subprocess``'s own bookkeeping too (a
    node's wait lock taken and never released: the launcher's last wait for that node
    then never returns). Later signals change nothing.
    """

    def __init__(self) -> None:
        self.name = ""

    def outcome(self) -> tuple[str, str]:
        """The run's ``(status, reason)`` once interrupted."""
        return "interrupted", f"interrupted by {self.name}"

    def on_signal(self, signum: int, frame: object) -> None:
        if not self.name:
            self.name = signal.Signals(signum).name + (" (Ctrl-C)" if signum == signal.SIGINT
                                                       else "")


def _child_setup(nice: int) -> None:
    """In a node's process before it runs: it dies with the launcher, at its niceness."""
    import ctypes

    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if nice:
        os.nice(nice)


def _died(name: str, rc: int, out: Path) -> str:
    how = f"killed by signal {-rc}" if rc < 0 else f"exited with status {rc}"
    node = {"composed": "the composed graph"}.get(name, f"node {name}")
    return f"{node} {how} (see {out / 'logs' / (name + '.log')})"


def _stop_all(procs: dict[str, subprocess.Popen[bytes]], logs: Path,
              grace_s: float = 4.0) -> None:
    """Stop every live node: SIGINT to all but the recorder, then to it; escalate if needed.

    The recorder is signalled once the others have exited, or half a second after them
    (so that it holds their last messages and then finalises its bag, within the same few
    seconds); a node still alive ``grace_s`` after its SIGINT gets SIGUSR1 (it writes its
    threads' stacks to its log) and SIGTERM, then SIGKILL, and the launcher says so,
    naming the node and its log in ``logs``.
    """
    loop = {n: p for n, p in procs.items() if n != "recorder" and p.poll() is None}
    for proc in loop.values():
        proc.send_signal(signal.SIGINT)
    end = time.monotonic() + 0.5
    while time.monotonic() < end and any(p.poll() is None for p in loop.values()):
        time.sleep(0.02)
    recorder = procs.get("recorder")
    if recorder is not None and recorder.poll() is None:
        recorder.send_signal(signal.SIGINT)
        loop["recorder"] = recorder
    _reap(loop, logs, grace_s)


def _reap(procs: dict[str, subprocess.Popen[bytes]], logs: Path, grace_s: float) -> None:
    """Wait up to ``grace_s`` for ``procs``; the rest get SIGUSR1, SIGTERM, then SIGKILL.

    Each escalation is said on stderr, naming the node and its log in ``logs``.
    """
    end = time.monotonic() + grace_s
    for name, proc in procs.items():
        try:
            proc.wait(timeout=max(0.0, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            sys.stderr.write(f"eely: node {name} is still running {grace_s:g} s after its "
                             f"SIGINT: sending SIGTERM (its stacks, where it is stuck, are "
                             f"at the end of {logs / (name + '.log')})\n")
            proc.send_signal(signal.SIGUSR1)           # the node writes its stacks
            time.sleep(0.2)
            proc.terminate()
    for name, proc in procs.items():
        try:
            proc.wait(timeout=1.0)
        except subprocess.TimeoutExpired:
            sys.stderr.write(f"eely: node {name} is still running 1 s after SIGTERM: "
                             f"killing it\n")
            proc.kill()
            proc.wait()
