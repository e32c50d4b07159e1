"""``ros2 launch eely_bringup eely.launch.py scenario:=III controller:=gsta out:=runs/x``.

A thin description for a full ROS 2 install: it starts the same executables with the same
parameter file as ``eely launch`` (both call :func:`eely_bringup.launcher.prepare`, which
validates the options and writes ``OUT/scenario.yaml`` and ``OUT/params.yaml``), on
loopback discovery, with the same Fast DDS profile
(:func:`eely_bringup.launcher.dds_profile`). Each node's output goes to
``OUT/logs/<node>.log``. The nodes that serve the run end with the simulator; once the
simulator and the recorder have both exited, ``eely report OUT`` writes ``metrics.json``,
``report.md`` and the plots, and the launch shuts down. Ctrl-C stops every node cleanly
(the recorder finalises its bag; its status is ``interrupted``), and the report is
written without its figures.

Arguments (``ros2 launch eely_bringup eely.launch.py --show-args``): see
:func:`arguments`. An argument that is not one of them, or a value that does not convert,
stops the launch with one line naming it.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Any

from launch import LaunchContext, LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    ExecuteProcess,
    OpaqueFunction,
    RegisterEventHandler,
    SetEnvironmentVariable,
)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def arguments() -> dict[str, tuple[str, str]]:
    """Name -> (default, description) of the launch arguments.

    The descriptions of ``scenario`` and ``controller`` name the shipped scenarios and the
    installed laws.
    """
    from eely_model.scenario import shipped_scenario_ids
    from eely_osf_controller.plugins import law_names

    return {
        "scenario": ("III", f"shipped scenario id ({', '.join(shipped_scenario_ids())}) or "
                            "a scenario YAML path"),
        "controller": ("gsta", f"control law, an installed one ({', '.join(law_names())})"),
        "out": ("runs/launch", "run directory (its bag/ must not exist)"),
        "duration": ("0.0", "simulated seconds, a number >= 0 (0: the scenario's duration)"),
        "rt_priority": ("10", "SCHED_FIFO priority of the loop nodes, an integer in [0, 99] "
                              "(0: normal scheduling)"),
        "namespace": ("", "ROS namespace of the run's nodes and topics ('': none), so that "
                          "runs or vehicles share one domain"),
        "realtime": ("false", "true: the simulator as the vehicle's driver, stepping on the "
                              "wall clock at the scenario's rate (the other nodes on wall "
                              "time); false: lockstep simulation"),
        "portable": ("false", "true: every node process in portable mode, the same bits on "
                              "any x86-64 machine (eely_bringup.portable); false: native"),
    }


def _number(name: str, text: str, kind: type) -> Any:
    try:
        return kind(text)
    except ValueError:
        what = "a number" if kind is float else "an integer"
        raise ValueError(f"launch argument {name}: must be {what}, got {text!r}") from None


def _flag(name: str, text: str) -> bool:
    low = text.strip().lower()
    if low not in ("true", "false"):
        raise ValueError(f"launch argument {name}: must be true or false, got {text!r}")
    return low == "true"


def _to_log(path: Path, name: str) -> str:
    """A command prefix: the node's stdout and stderr into ``path`` (as ``eely launch``).

    The shell ``exec``s the node, so that signals reach the node itself.
    """
    script = f'exec "$@" >{shlex.quote(str(path))} 2>&1'
    return f"sh -c {shlex.quote(script)} {name}"


def _interrupted(out: Path) -> bool:
    """Whether the run's bag says it was interrupted (Ctrl-C): then no figures, at once."""
    from eely_msgs_py.bag import read_run_info
    from eely_msgs_py.errors import ContractError

    try:
        return bool(read_run_info(out / "bag").get("status") == "interrupted")
    except (ContractError, OSError):
        return False


def _nodes(context: LaunchContext) -> list[Any]:
    """The run's nodes, from the plan ``eely launch`` follows too, and the run's end."""
    from eely_bringup.launcher import LaunchOptions, check_namespace, prepare

    known = arguments()
    unknown = sorted(set(context.launch_configurations) - set(known))
    if unknown:
        raise ValueError(f"unknown launch argument(s) {', '.join(unknown)}; the arguments are "
                         f"{', '.join(known)}")

    def arg(name: str) -> str:
        return str(LaunchConfiguration(name).perform(context))

    duration = _number("duration", arg("duration"), float)
    out = Path(arg("out"))
    opts = LaunchOptions(scenario=arg("scenario"), controller=arg("controller"), out=out,
                         overrides={"duration": duration} if duration > 0 else {},
                         rt_priority=_number("rt_priority", arg("rt_priority"), int),
                         namespace=arg("namespace"),
                         realtime=_flag("realtime", arg("realtime")))
    plan = prepare(opts)
    logs = (out / "logs").resolve()
    nodes = {name: Node(package=package, executable=executable, exec_name=executable,
                        output="log",
                        namespace=check_namespace(opts.namespace) or None,
                        parameters=[str(plan.params_file)],
                        prefix=_to_log(logs / f"{name}.log", name))
             for name, package, executable in plan.nodes}
    exited: set[str] = set()

    def on_exit(name: str) -> Any:
        def seen(event: Any, ctx: LaunchContext) -> list[Any]:
            exited.add(name)
            if exited != {"sim", "recorder"}:
                return []
            quick = ["--no-plots"] if _interrupted(out) else []
            report = ExecuteProcess(
                cmd=[sys.executable, "-m", "eely_bringup.cli", "report", str(out), *quick],
                output="screen", name="report")
            return [report, RegisterEventHandler(OnProcessExit(
                target_action=report,
                on_exit=[EmitEvent(event=Shutdown(reason="the run is over and reported"))]))]
        return seen

    from eely_bringup.portable import PORTABLE_ENV

    pins = ([SetEnvironmentVariable(k, v) for k, v in PORTABLE_ENV.items()]
            if _flag("portable", arg("portable")) else [])
    return [*pins, *nodes.values(),
            *(RegisterEventHandler(OnProcessExit(target_action=nodes[name],
                                                 on_exit=on_exit(name)))
              for name in ("sim", "recorder"))]


def generate_launch_description() -> LaunchDescription:
    """Arguments, loopback discovery and the Fast DDS profile, then the nodes."""
    from eely_bringup.launcher import dds_profile

    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text)
          for name, (default, text) in arguments().items()),
        SetEnvironmentVariable("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"),
        SetEnvironmentVariable("FASTDDS_DEFAULT_PROFILES_FILE", dds_profile()),
        OpaqueFunction(function=_nodes),
    ])
