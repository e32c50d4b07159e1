"""The node processes' spin loop: it ends when the nodes are done or rclpy shuts down."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import pytest

from eely_msgs_py.ros import finished_check, make_executor, spin_until

DOMAIN = 58


@pytest.fixture(params=["events", "single"])
def ros(request, monkeypatch):
    """rclpy initialised on this test's domain (shut down afterwards, if still up), with
    each executor :func:`make_executor` makes (``EELY_EXECUTOR``)."""
    import rclpy

    monkeypatch.setenv("EELY_EXECUTOR", request.param)

    rclpy.init(domain_id=DOMAIN)
    try:
        yield rclpy
    finally:
        rclpy.try_shutdown()


def test_spin_until_stops_at_the_callback_that_finishes(ros):
    node = ros.create_node("eely_spin_probe")
    calls = []

    def tick() -> None:
        calls.append(time.monotonic())

    node.create_timer(0.001, tick)
    executor = make_executor()
    executor.add_node(node)
    spin_until(executor, lambda: len(calls) >= 5)
    assert len(calls) == 5          # asked after every callback: none runs after the fifth
    executor.remove_node(node)
    node.destroy_node()


def test_spin_until_returns_once_rclpy_shuts_down(ros):
    node = ros.create_node("eely_spin_idle")
    executor = make_executor()
    executor.add_node(node)
    stopper = threading.Timer(0.3, ros.shutdown)
    t0 = time.monotonic()
    stopper.start()
    spin_until(executor, lambda: False)            # nothing to do: only the shutdown ends it
    waited = time.monotonic() - t0
    stopper.join()
    assert not ros.ok()
    assert 0.25 <= waited < 3.0, waited


def test_spin_until_raises_a_callbacks_error_while_rclpy_is_up(ros):
    node = ros.create_node("eely_spin_error")

    def fail() -> None:
        raise ValueError("the callback's own error")

    node.create_timer(0.001, fail)
    executor = make_executor()
    executor.add_node(node)
    with pytest.raises(ValueError, match="the callback's own error"):
        spin_until(executor, lambda: False)
    assert ros.ok()
    executor.remove_node(node)
    node.destroy_node()


def _done_once_finished(check, node) -> None:
    """``check()`` is false until ``node`` finishes, then true."""
    assert not check()
    node.finished = True
    assert check()


def test_finished_check_waits_for_every_node_that_ends_the_run():
    sim = SimpleNamespace(ends_run=True, finished=False)
    recorder = SimpleNamespace(ends_run=True, finished=False)
    other = SimpleNamespace(ends_run=False, finished=True)     # finished, but not an ender
    _done_once_finished(finished_check([sim, other]), sim)
    _done_once_finished(finished_check([sim, recorder, other]), recorder)
    # a process without a node that ends the run is done when any of its nodes is
    a = SimpleNamespace(ends_run=False, finished=False)
    b = SimpleNamespace(ends_run=False, finished=False)
    _done_once_finished(finished_check([a, b]), b)
