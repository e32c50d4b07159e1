"""The numerical core never imports rclpy or any ROS message package."""

from __future__ import annotations

import subprocess
import sys

ROS = {"rclpy", "std_msgs", "sensor_msgs", "geometry_msgs", "nav_msgs", "rosgraph_msgs",
       "visualization_msgs", "trajectory_msgs", "builtin_interfaces", "rcl_interfaces"}


def _assert_imports_none_of(imports: str, banned: set[str]) -> None:
    """Run ``imports`` in a fresh interpreter; no module of ``banned`` may get loaded."""
    code = (f"import sys\n{imports}\n"
            f"bad = sorted(n for n in sys.modules if n.split('.')[0] in {sorted(banned)!r})\n"
            "assert not bad, bad\nprint('clean')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "clean"


def test_import_eely_model_pulls_in_no_ros():
    _assert_imports_none_of(
        "import eely_model, eely_model.model, eely_model.crosscheck, eely_model.scenario\n"
        "import eely_model.layout\n"
        "m = eely_model.load_model(); m.actuation_index([0.0] * 8)",
        ROS | {"rosbags", "mcap", "pinocchio"})


def test_pure_packages_pull_in_no_ros():
    """Reference, controller, plant, their loops, the codecs, runner and analysis: no ROS."""
    _assert_imports_none_of(
        "import eely_reference, eely_osf_controller, eely_sim_node, eely_msgs_py\n"
        "import eely_reference.loop, eely_osf_controller.loop, eely_sim_node.lockstep\n"
        "import eely_msgs_py.bag, eely_msgs_py.codec, eely_bringup.runner\n"
        "import eely_bringup.analysis", ROS)
