"""``ros2 launch eely_bringup eely.launch.py scenario:=III controller:=gsta out:=runs/x``.

A thin description for a full ROS 2 install: it starts the same executables with the same
parameter file as ``eely launch`` (both call :func:`eely_bringup.launcher.prepare`, which
validates the options and writes ``OUT/scenario.yaml`` and ``OUT/params.yaml``), on
loopback discovery, with the same Fast DDS profile
(:func:`eely_bringup.launcher.dds_profile`). The recorder ends by itself once the bag holds
every step; the launch then shuts down. ``eely report OUT`` writes ``metrics.json``,
``report.md`` and the plots.

Arguments: ``scenario`` (shipped id or YAML path), ``controller`` (pid, sta, gsta), ``out``
(run directory; its ``bag/`` must not exist), ``duration`` (s; 0: the scenario's),
``rt_priority`` (SCHED_FIFO priority of the loop nodes, 0: normal scheduling).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from launch import LaunchContext, LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    OpaqueFunction,
    RegisterEventHandler,
    SetEnvironmentVariable,
)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGUMENTS = {
    "scenario": ("III", "shipped scenario id (I.I, I.II, II, III) or a scenario YAML path"),
    "controller": ("gsta", "task law: pid, sta or gsta"),
    "out": ("runs/launch", "run directory (its bag/ must not exist)"),
    "duration": ("0", "simulated seconds (0: the scenario's duration)"),
    "rt_priority": ("10", "SCHED_FIFO priority of the loop nodes (0: normal scheduling)"),
}


def _nodes(context: LaunchContext) -> list[Any]:
    """The run's nodes, from the plan ``eely launch`` follows too."""
    from eely_bringup.launcher import LaunchOptions, prepare

    def arg(name: str) -> str:
        return str(LaunchConfiguration(name).perform(context))

    duration = float(arg("duration"))
    opts = LaunchOptions(scenario=arg("scenario"), controller=arg("controller"),
                         out=Path(arg("out")),
                         overrides={"duration": duration} if duration > 0 else {},
                         rt_priority=int(arg("rt_priority")))
    plan = prepare(opts)
    nodes = {name: Node(package=package, executable=executable, output="log",
                        parameters=[str(plan.params_file)])
             for name, package, executable in plan.nodes}
    return [*nodes.values(),
            RegisterEventHandler(OnProcessExit(
                target_action=nodes["recorder"],
                on_exit=[EmitEvent(event=Shutdown(reason="the recorder holds every step"))]))]


def generate_launch_description() -> LaunchDescription:
    """Arguments, loopback discovery and the Fast DDS profile, then the nodes."""
    from eely_bringup.launcher import dds_profile

    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text)
          for name, (default, text) in ARGUMENTS.items()),
        SetEnvironmentVariable("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"),
        SetEnvironmentVariable("FASTDDS_DEFAULT_PROFILES_FILE", dds_profile()),
        OpaqueFunction(function=_nodes),
    ])
