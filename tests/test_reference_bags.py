"""The reference bags of ``bags/``: small, tracked, and readable by today's suite.

Each reference bag reads, with the current analysis, to the ``metrics.json`` committed
beside it (apart from the wall time); one is replayed to a subscriber that receives every
message. When the bag layout changes the old reference bags stay, so every layout the suite
ever wrote keeps these tests (``tools/reference_bags.py`` writes new ones).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import yaml

from eely_msgs_py import topics as T
from tests.eely_bringup.graph_helpers import eely, wait_until

BAGS_DIR = Path(__file__).resolve().parents[1] / "bags"
RUNS = sorted(p for p in BAGS_DIR.iterdir() if (p / "bag" / "metadata.yaml").is_file())


def _counts(run: Path) -> dict[str, int]:
    meta = yaml.safe_load((run / "bag" / "metadata.yaml").read_text())
    return {t["topic_metadata"]["name"]: t["message_count"]
            for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]}


def _timeless(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k != "wall_s"}


def test_the_reference_bags_are_there_and_small():
    """A fresh clone holds them as plain files (no LFS pointers), at most about 10 MB."""
    assert {p.name for p in RUNS} >= {"III-gsta-switch", "IV-gsta-fault",
                                      "III-gsta-switch-a41eed4", "III-gsta-switch-391938c"}
    files = [f for f in BAGS_DIR.rglob("*") if f.is_file()]
    assert sum(f.stat().st_size for f in files) <= 10_000_000
    for run in RUNS:
        head = (run / "bag" / "bag.mcap").read_bytes()[:8]
        assert head == b"\x89MCAP0\r\n", run                  # the file, not a pointer
        assert (run / "metrics.json").is_file()
    readme = (BAGS_DIR / "README.md").read_text()
    assert all(f"`{run.name}`" in readme for run in RUNS)


def test_what_the_reference_bags_hold():
    """III through mode switches; IV in its world with its thruster fault in the window."""
    sw = json.loads((BAGS_DIR / "III-gsta-switch" / "metrics.json").read_text())
    assert sw["scenario"] == "III" and sw["controller"] == "gsta" and sw["status"] == "completed"
    assert sw["sigma"]["mode_switches"] > 0
    iv = BAGS_DIR / "IV-gsta-fault"
    info = json.loads((iv / "bag" / "eely_run.json").read_text())
    faults = info["world"]["actuators"]["faults"]
    assert any(0.0 < f["t"] < info["duration_s"] for f in faults)
    assert {T.GROUND_TRUTH_ODOMETRY, T.GROUND_TRUTH_JOINTS} <= set(_counts(iv))


def test_the_old_layouts_are_the_old_layouts():
    """The bags kept for the layouts before today's really are in them."""
    oldest = BAGS_DIR / "III-gsta-switch-a41eed4" / "bag"
    assert not (oldest / "eely_run.json").exists()           # run info in the MCAP file
    middle = BAGS_DIR / "III-gsta-switch-391938c"
    assert (middle / "bag" / "eely_run.json").exists()
    from eely_msgs_py.bag import read_messages

    status = [d for t, _, d in read_messages(middle / "bag", {T.SIM_STATUS})]
    assert status and all(len(_positions(d)) == 2 for d in status)   # before foreign counts


def _positions(data):
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    return store.deserialize_cdr(bytes(data), "sensor_msgs/msg/JointState").position


@pytest.mark.parametrize("run", RUNS, ids=[r.name for r in RUNS])
def test_a_reference_bag_reads_to_its_committed_metrics(run, tmp_path):
    from eely_bringup.analysis import analyse_run

    copy = tmp_path / run.name
    shutil.copytree(run, copy)
    got = json.loads(json.dumps(analyse_run(copy, plots=False)))
    committed = json.loads((run / "metrics.json").read_text())
    assert _timeless(got) == _timeless(committed)
    assert (copy / "report.md").read_text().startswith("# ")


def test_a_reference_bag_replays_every_message_to_a_subscriber(tmp_path):
    """``eely replay bags/III-gsta-switch``: a subscriber of the joints gets every one."""
    from sensor_msgs.msg import JointState

    from tests.eely_bringup.test_nodes import _Probe

    run = BAGS_DIR / "III-gsta-switch"
    want = _counts(run)[T.JOINTS]
    probe = _Probe(73)
    got: set[int] = set()
    probe.node.create_subscription(
        JointState, T.JOINTS,
        lambda m: got.add(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec), 1000)
    try:
        replay = eely(["replay", str(run), "--rate", "1.0", "--wait-for-subscribers", "1",
                       "--topics", T.JOINTS], 73, timeout=300)
        assert replay.returncode == 0, replay.stderr
        wait_until(lambda: len(got) >= want, 20, 0.1)
    finally:
        probe.close()
    assert len(got) == want == 2000
