"""The layers of the suite: the import graph against the layer contract and the package.xml files.

``lint-imports`` (the README's test command) enforces the layer contract of
``pyproject.toml``; this test checks that every ROS package's ``package.xml`` declares
exactly the suite packages and ROS packages its modules import, and a known key for every
other Python dependency, so that rosdep and colcon see the true dependencies.
"""

from __future__ import annotations

import ast
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = ("eely_model", "eely_msgs_py", "eely_reference", "eely_osf_controller", "eely_sim_node",
        "eely_bringup")
ROS_PACKAGES = {"rclpy", "std_msgs", "sensor_msgs", "geometry_msgs", "nav_msgs",
                "rosgraph_msgs", "trajectory_msgs", "builtin_interfaces", "rcl_interfaces",
                "visualization_msgs", "ament_index_python", "launch", "launch_ros"}
PYTHON_KEYS = {"numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml",
               "numba": "python3-numba", "matplotlib": "python3-matplotlib",
               "rosbags": "python3-rosbags", "mcap": "python3-mcap",
               "zstandard": "python3-zstandard", "pandas": "python3-pandas",
               "distributed": "python3-distributed"}
"""Import name -> the rosdep key a package.xml declares for it."""


def imported_packages(package: str) -> set[str]:
    """Top-level names every module of ``package`` imports (lazy imports included)."""
    names: set[str] = set()
    for src in (ROOT / package).rglob("*.py"):
        for node in ast.walk(ast.parse(src.read_text())):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names.add(node.module.split(".")[0])
    return names - {package}


def declared(package: str) -> tuple[set[str], set[str]]:
    """(``<depend>`` names, ``<exec_depend>`` names) of ``ament/<package>/package.xml``."""
    tree = ET.parse(ROOT / "ament" / package / "package.xml")
    assert tree.getroot().findtext("name") == package
    return ({e.text or "" for e in tree.iter("depend")},
            {e.text or "" for e in tree.iter("exec_depend")})


@pytest.mark.parametrize("package", OURS)
def test_package_xml_declares_the_true_dependencies(package):
    imports = imported_packages(package)
    depends, exec_depends = declared(package)
    everything = depends | exec_depends
    assert {d for d in everything if d in OURS} == {i for i in imports if i in OURS}, package
    assert {d for d in everything if d in ROS_PACKAGES} == imports & ROS_PACKAGES, package
    third = {i for i in imports if i in PYTHON_KEYS}
    assert {PYTHON_KEYS[i] for i in third} <= everything, package


def test_no_node_package_imports_bringup_and_pure_modules_no_ros():
    """The contracts of pyproject.toml hold (what ``lint-imports`` checks, run here too)."""
    exe = Path(sys.executable).with_name("lint-imports")
    out = subprocess.run([str(exe)], cwd=ROOT, capture_output=True, text=True, timeout=300,
                         check=False)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "2 kept, 0 broken" in out.stdout
    for package in ("eely_model", "eely_msgs_py", "eely_reference", "eely_osf_controller",
                    "eely_sim_node"):
        assert "eely_bringup" not in imported_packages(package), package


def test_the_layer_contract_catches_a_violation(tmp_path):
    """A copy of the tree with one upward import: lint-imports must fail on it."""
    import shutil

    for item in (*OURS, "pyproject.toml"):
        src = ROOT / item
        (shutil.copytree if src.is_dir() else shutil.copy)(
            src, tmp_path / item, **({"ignore": shutil.ignore_patterns("__pycache__")}
                                     if src.is_dir() else {}))
    bad = tmp_path / "eely_sim_node" / "plant.py"
    bad.write_text(bad.read_text() + "\nfrom eely_bringup import runner  # noqa\n")
    exe = Path(sys.executable).with_name("lint-imports")
    out = subprocess.run([str(exe)], cwd=tmp_path, capture_output=True, text=True,
                         timeout=300, check=False, env={"PYTHONPATH": str(tmp_path),
                                                        "PATH": "/usr/bin:/bin"})
    assert out.returncode != 0
    assert "BROKEN" in out.stdout and "eely_sim_node.plant -> eely_bringup" in out.stdout
