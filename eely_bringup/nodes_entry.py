"""One entry point for every node process the launcher starts (``python -m ...``).

``python -m eely_bringup.nodes_entry NAME --ros-args ...`` with NAME one of ``sim``,
``reference``, ``supervisor``, ``controller``, ``recorder``, ``viz`` (live markers, not
started by the launcher) or ``composed`` (the run's nodes as separate rclpy nodes in one
process).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any

NAMES = ("sim", "reference", "supervisor", "controller", "recorder", "viz", "composed")


def _factory(name: str, with_supervisor: bool = True) -> Callable[[], list[Any]]:
    from eely_bringup.recorder import RecorderNode
    from eely_bringup.viz_node import VizNode
    from eely_osf_controller.nodes import ControllerNode, SupervisorNode
    from eely_reference.node import ReferenceNode
    from eely_sim_node.node import SimNode

    table = {"sim": SimNode, "reference": ReferenceNode, "supervisor": SupervisorNode,
             "controller": ControllerNode, "recorder": RecorderNode, "viz": VizNode}
    if name != "composed":
        return lambda: [table[name]()]

    def composed() -> list[Any]:
        nodes = [RecorderNode(), ReferenceNode(), ControllerNode()]
        if with_supervisor:
            nodes.append(SupervisorNode())
        nodes.append(SimNode())
        return nodes
    return composed


def main(argv: Sequence[str] | None = None) -> int:
    """Run the node (or nodes) NAME; the remaining arguments go to rclpy."""
    from eely_model.jit import check_kernel_cache
    from eely_msgs_py.ros import run_nodes

    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in NAMES:
        sys.stderr.write(f"usage: python -m eely_bringup.nodes_entry {{{','.join(NAMES)}}} "
                         "[--no-supervisor] --ros-args ...\n")
        return 2
    name = argv.pop(0)
    with_sup = True
    if argv and argv[0] == "--no-supervisor":
        argv.pop(0)
        with_sup = False
    check_kernel_cache()
    return run_nodes(_factory(name, with_sup), ["eely", *argv],
                     drain_s=0.5 if name == "composed" else 0.0)


if __name__ == "__main__":
    raise SystemExit(main())
