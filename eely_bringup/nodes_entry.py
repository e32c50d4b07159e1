"""One entry point for every node process the launcher starts (``python -m ...``).

``python -m eely_bringup.nodes_entry NAME --ros-args ...`` with NAME one of ``sim``,
``reference``, ``supervisor``, ``estimator``, ``controller``, ``recorder``, ``viz`` (live
markers, not started by the launcher) or ``composed`` (the run's nodes as separate rclpy
nodes in one process: ``--no-supervisor`` without the supervisor, ``--estimator`` with the
estimator).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Sequence
from typing import Any

NAMES = ("sim", "reference", "supervisor", "estimator", "controller", "recorder", "viz",
         "composed")


#: NAME -> (module, class) of each single-node process: a process imports its own node's
#: modules only, so it starts sooner.
NODES = {"sim": ("eely_sim_node.node", "SimNode"),
         "reference": ("eely_reference.node", "ReferenceNode"),
         "supervisor": ("eely_osf_controller.nodes", "SupervisorNode"),
         "estimator": ("eely_osf_controller.nodes", "EstimatorNode"),
         "controller": ("eely_osf_controller.nodes", "ControllerNode"),
         "recorder": ("eely_bringup.recorder", "RecorderNode"),
         "viz": ("eely_bringup.viz_node", "VizNode")}


def _node_class(name: str) -> Any:
    module, cls = NODES[name]
    return getattr(importlib.import_module(module), cls)


def _factory(name: str, with_supervisor: bool = True,
             with_estimator: bool = False) -> Callable[[], list[Any]]:
    if name != "composed":
        node = _node_class(name)
        return lambda: [node()]
    order = ["recorder", "reference", *(["estimator"] if with_estimator else []), "controller",
             *(["supervisor"] if with_supervisor else []), "sim"]
    classes = [_node_class(n) for n in order]
    return lambda: [cls() for cls in classes]


def main(argv: Sequence[str] | None = None) -> int:
    """Run the node (or nodes) NAME; the remaining arguments go to rclpy."""
    from eely_model.jit import check_kernel_cache
    from eely_msgs_py.ros import run_nodes

    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in NAMES:
        sys.stderr.write(f"usage: python -m eely_bringup.nodes_entry {{{','.join(NAMES)}}} "
                         "[--no-supervisor] [--estimator] --ros-args ...\n")
        return 2
    name = argv.pop(0)
    with_sup, with_est = True, False
    while argv and argv[0] in ("--no-supervisor", "--estimator"):
        flag = argv.pop(0)
        with_sup = with_sup and flag != "--no-supervisor"
        with_est = with_est or flag == "--estimator"
    check_kernel_cache()
    return run_nodes(_factory(name, with_sup, with_est), ["eely", *argv],
                     drain_s=0.5 if name == "composed" else 0.0)


if __name__ == "__main__":
    raise SystemExit(main())
