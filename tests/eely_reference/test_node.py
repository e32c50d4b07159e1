"""The reference node's tick logic: references one step ahead, none past the scenario."""

from __future__ import annotations

import pytest

from tests.eely_bringup.graph_helpers import ros_env


@pytest.fixture
def reference_node(monkeypatch):
    for key, value in ros_env(65).items():
        monkeypatch.setenv(key, value)
    import rclpy

    from eely_reference.node import ReferenceNode
    rclpy.init(args=["--ros-args", "-p", "scenario:=I.I", "-p", "use_sim_time:=true",
                     "-p", """overrides:='{"duration": 0.01}'"""])
    node = ReferenceNode()
    sent: list[int] = []
    monkeypatch.setattr(node, "publish", lambda stamp, scenario_ns: sent.append(stamp))
    yield node, sent
    node.destroy_node()
    rclpy.try_shutdown()


def test_each_tick_brings_the_next_steps_references(reference_node):
    node, sent = reference_node
    h = node.h_ns
    node.on_clock(0)
    assert sent == [0, h]                            # the first tick: steps 0 and 1
    node.on_clock(h)
    assert sent == [0, h, 2 * h]                     # then one ahead
    node.on_clock(3 * h)                             # a tick that skips one: nothing twice
    assert sent == [0, h, 2 * h, 3 * h, 4 * h]
    node.on_clock(4 * h)                             # 5 steps of 2 ms: none past step 4
    assert sent == [0, h, 2 * h, 3 * h, 4 * h]
    assert node.end_ns == 5 * h
