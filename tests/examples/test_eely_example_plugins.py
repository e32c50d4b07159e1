"""The example plugin distribution (examples/eely_example_plugins), installed with pip.

It is installed into this test environment as a user installs a plugin, then run
in-process, through the node graph (bit for bit the in-process run) and in a campaign.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from eely_bringup.cli import main
from eely_osf_controller import plugins
from tests.eely_bringup.graph_helpers import eely, explain, states

EXAMPLE = Path(__file__).parents[2] / "examples" / "eely_example_plugins"
LIMITS = [f"tasks.{i}.set_based={{lower_deg: -45.0, upper_deg: 45.0}}" for i in range(8)]
"""The example scenario's joint limits tightened to +-45 deg: reached within 20 s."""


@pytest.fixture(scope="module")
def example():
    """The example installed with pip (removed again if it was not installed before)."""
    try:
        importlib.metadata.distribution("eely-example-plugins")
        before = True
    except importlib.metadata.PackageNotFoundError:
        before = False
    got = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps",
                          "--force-reinstall", str(EXAMPLE)], capture_output=True, text=True,
                         timeout=600, check=False)
    assert got.returncode == 0, got.stderr
    importlib.invalidate_caches()
    plugins.refresh()
    from eely_example_plugins import scenario_path
    yield scenario_path()
    if not before:
        subprocess.run([sys.executable, "-m", "pip", "uninstall", "-q", "-y",
                        "eely-example-plugins"], capture_output=True, timeout=300, check=True)
        importlib.invalidate_caches()
        plugins.refresh()


def _metrics(run_dir):
    m = json.loads((run_dir / "metrics.json").read_text())
    m.pop("wall_s", None)
    return m


def test_the_installed_plugins_are_listed_with_their_distribution(example, capsys):
    assert main(["laws"]) == 0
    out = capsys.readouterr().out
    assert "blsmc" in out and "eely-example-plugins 0.1.0" in out and "Slotine" in out
    assert main(["tasks"]) == 0
    assert "joint_limit" in capsys.readouterr().out
    assert main(["laws", "--gains"]) == 0
    gains = yaml.safe_load(capsys.readouterr().out.split("\n\n", 1)[1])
    assert gains["blsmc"]["head"] == {"k": 60.0, "phi": 0.5, "lam": 0.5, "mu": 0.25}
    assert gains["gsta"]["joint_limit"] == {"k1": 2.0, "k2": 0.0, "beta": 15.0}


def test_the_example_scenario_keeps_every_joint_within_its_limits(example, tmp_path):
    """In-process, with the example's law and with GSTA: 20 s of the example scenario with
    the limits at +-45 deg, which three joints reach: the supervisor switches their tasks
    on and holds them at the limit, and every command is one the simulator accepts."""
    for law in ("blsmc", "gsta"):
        out = tmp_path / law
        args = ["sim", str(example), "--controller", law, "--duration", "20", "--no-plots",
                "--out", str(out)]
        for s in LIMITS:
            args += ["--set", s]
        assert main(args) == 0
        m = _metrics(out)
        assert m["status"] == "completed" and m["rejected_commands"] == 0
        reached = [name for name, v in m["set_based"].items() if v["mode_switches"] > 0]
        assert len(reached) >= 2, m["set_based"]
        for name, v in m["set_based"].items():
            assert v["kind"] == "joint_limit" and v["upper"] == pytest.approx(math.radians(45))
            assert max(abs(v["min"]), abs(v["max"])) < math.radians(45.0 + 1.0), (law, name)
        assert m["sigma"]["min"] >= 0.10 - 0.005


def test_the_node_graph_runs_the_plugins_as_in_process_bit_for_bit(example, tmp_path):
    """The example's law and its joint-limit tasks through the ROS 2 node graph (the
    controller and the supervisor nodes load them as a user's would): the same states and
    metrics as in-process, bit for bit."""
    args = [str(example), "--controller", "blsmc", "--duration", "14", "--no-plots"]
    for s in LIMITS:
        args += ["--set", s]
    graph = eely(["launch", *args, "--command-timeout", "30", "--out", str(tmp_path / "g")], 71)
    assert graph.returncode == 0, explain(graph)
    sim = eely(["sim", *args, "--out", str(tmp_path / "s")], 71)
    assert sim.returncode == 0, sim.stderr
    a, b = states(tmp_path / "g"), states(tmp_path / "s")
    assert sorted(a) == sorted(b) and len(a) == 7000
    assert all(a[t].tobytes() == b[t].tobytes() for t in a)
    mg, ms = _metrics(tmp_path / "g"), _metrics(tmp_path / "s")
    assert mg == ms and any(v["mode_switches"] for v in mg["set_based"].values())


def test_a_campaign_compares_the_plugin_law_with_the_study_laws(example, tmp_path):
    """A small campaign on a real local Dask cluster: the example's law beside GSTA on the
    example scenario, two draws of the actuation index's bound each; every run completes,
    and the rows carry the plugin tasks' metrics."""
    camp = tmp_path / "camp.yaml"
    camp.write_text(yaml.safe_dump({
        "id": "plugins", "scenarios": [str(example)], "controllers": ["gsta", "blsmc"],
        "draws": 2, "seed": 3, "set": {"duration": 2.0},
        "parameters": {"tasks.8.set_based.sigma_min": {"dist": "uniform", "low": 0.10,
                                                       "high": 0.12}}}))
    out = tmp_path / "out"
    assert main(["campaign", str(camp), "--out", str(out), "--workers", "2"]) == 0
    import pandas as pd

    rows = pd.read_parquet(out / "results.parquet")
    assert sorted(rows["controller"]) == ["blsmc", "blsmc", "gsta", "gsta"]
    assert set(rows["status"]) == {"completed"}
    assert np.all(np.isfinite(rows["param.tasks.8.set_based.sigma_min"]))


def test_ros2_run_takes_the_plugin_law_as_the_controller_parameter(example, tmp_path):
    """The installed executables one by one, as ``ros2 run`` starts them, with the shipped
    parameter files and ``-p controller:=blsmc -p scenario:=<the example's>``: the run
    completes with the plugin law and the plugin tasks, and an unknown law is refused in
    one line that lists the installed ones."""
    from tests.eely_bringup.test_ros2_run import _env, _executable, _start

    domain = 79
    out = tmp_path / "run"
    common = ("duration:=2.0", f"scenario:={example}")
    logs = {n: tmp_path / f"{n}.log" for n in ("recorder", "reference", "controller",
                                                 "supervisor", "sim")}
    procs = {"recorder": _start("eely_bringup", "recorder", "recorder", domain,
                                logs["recorder"], *common, f"out:={out / 'bag'}",
                                "controller:=blsmc")}
    from tests.eely_bringup.graph_helpers import stop
    try:
        for name, package, exe, extra in (
                ("sim", "eely_sim_node", "sim_node", ()),
                ("controller", "eely_osf_controller", "controller_node", ("controller:=blsmc",)),
                ("supervisor", "eely_osf_controller", "supervisor_node", ()),
                ("reference", "eely_reference", "reference_node", ())):
            procs[name] = _start(package, exe, name, domain, logs[name], *common, *extra)
        assert procs["sim"].wait(timeout=300) == 0, logs["sim"].read_text()
        assert procs["recorder"].wait(timeout=120) == 0, logs["recorder"].read_text()
    finally:
        for proc in procs.values():
            stop(proc)
    assert main(["report", str(out), "--no-plots"]) == 0
    m = _metrics(out)
    assert m["controller"] == "blsmc" and m["status"] == "completed" and m["steps"] == 1000
    assert set(m["set_based"]) == {f"q{j}_limit" for j in range(1, 9)}
    bad = subprocess.run([str(_executable("eely_osf_controller", "controller_node")),
                          "--ros-args",
                          "-p", "controller:=lqr"], env=_env(domain), capture_output=True,
                         text=True, timeout=120, check=False)
    assert bad.returncode == 2
    assert ("controller: must be an installed control law (blsmc, gsta, gsta_aw, pid, pid_aw, "
            "sta, sta_aw), got 'lqr'") in bad.stderr + bad.stdout
