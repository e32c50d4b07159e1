"""The simulator as a real-time driver, without rclpy: wall-clock steps, holds, the timing record."""

from __future__ import annotations

import numpy as np
import pytest

from eely_model.scenario import load_scenario
from eely_sim_node import LockstepPlant, Plant
from eely_sim_node.realtime import RealtimeLoop

MS = 1_000_000


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("I.I", duration=0.04)


def _loop(scenario, window=5):
    return RealtimeLoop(LockstepPlant(Plant.from_scenario(scenario), scenario.steps), window)


def _commands(n, n_u, seed=3):
    rng = np.random.default_rng(seed)
    return rng.uniform(-5.0, 5.0, (n, n_u))


def test_answers_on_time_step_the_plant_as_the_lockstep_loop_does(scenario):
    """Every answer before its step's instant: the same plant, bit for bit, nothing held."""
    rt = _loop(scenario)
    ref = LockstepPlant(Plant.from_scenario(scenario), scenario.steps)
    h = scenario.step_ns
    us = _commands(scenario.steps, ref.plant.model.n_inputs)
    origin = 10**12
    rt.start(origin)
    going = True
    for k in range(scenario.steps):
        stamp = k * h
        assert rt.loop.awaited_ns == stamp
        rt.command(stamp, us[k], origin + stamp + 300_000 + k)      # 0.3 ms after the state
        assert not rt.due(origin + stamp + h - 1)
        assert rt.due(origin + stamp + h)
        going = rt.step(origin + stamp + h + 1000)
        assert going == ref.command(stamp, us[k])
        np.testing.assert_array_equal(rt.loop.plant.x, ref.plant.x)
    assert not going and rt.loop.finished and rt.loop.timeouts == 0
    rows = rt.timings(final=True)
    assert [r.stamp_ns for r in rows] == [k * h for k in range(scenario.steps)]
    assert all(r.answered and not r.held for r in rows)
    np.testing.assert_allclose([r.latency_s for r in rows],
                               [(300_000 + k) / 1e9 for k in range(scenario.steps)])
    np.testing.assert_allclose([r.tick_delay_s for r in rows], 1e-6)


def test_a_late_answer_holds_the_newest_command_and_is_recorded_late(scenario):
    rt = _loop(scenario)
    h = scenario.step_ns
    n_u = rt.loop.plant.model.n_inputs
    a, b, c = (np.full(n_u, v) for v in (1.0, 2.0, 3.0))
    rt.start(0)
    rt.command(0, a, MS // 2)
    rt.step(h)                                 # step 0 -> 1 with a
    np.testing.assert_array_equal(rt.loop.applied, a)
    rt.step(2 * h)                             # no answer to state 1 yet: a again (held)
    assert rt.loop.timeouts == 1
    np.testing.assert_array_equal(rt.loop.applied, a)
    rt.command(h, b, 2 * h + MS)               # state 1's answer, late: the newest
    rt.step(3 * h)                             # state 2 unanswered: b, the newest (held)
    np.testing.assert_array_equal(rt.loop.applied, b)
    rt.command(3 * h, c, 3 * h + MS // 4)      # state 3 answered before state 2
    rt.command(2 * h, a, 3 * h + MS // 2)      # an older stamp than the newest: recorded,
    rt.step(4 * h)                             # never applied
    np.testing.assert_array_equal(rt.loop.applied, c)
    assert rt.loop.timeouts == 2
    rows = {r.stamp_ns: r for r in rt.timings(final=True)}
    assert not rows[0].held and rows[0].answered and rows[0].latency_s == pytest.approx(5e-4)
    assert rows[h].held and rows[h].answered and rows[h].latency_s == pytest.approx(3e-3)
    assert rows[2 * h].held and rows[2 * h].latency_s == pytest.approx(2.5e-3)
    assert not rows[3 * h].held and rows[3 * h].latency_s == pytest.approx(2.5e-4)


def test_timings_trail_by_the_window_and_an_answer_after_it_counts_as_none(scenario):
    rt = _loop(scenario, window=3)
    h = scenario.step_ns
    u = np.zeros(rt.loop.plant.model.n_inputs)
    rt.start(0)
    for k in range(6):                         # no answer at all
        rt.step((k + 1) * h)
        assert [r.stamp_ns for r in rt.timings()] == ([] if k < 3 else [(k - 3) * h])
    rt.command(0, u, 6 * h)                    # state 0's answer, after its window: dropped
    out = rt.timings(final=True)
    assert [r.stamp_ns for r in out] == [3 * h, 4 * h, 5 * h]
    assert not any(r.answered for r in out) and all(r.held for r in out)
    assert rt.timings(final=True) == []


def test_commands_for_no_state_sent_are_refused(scenario):
    rt = _loop(scenario)
    h = scenario.step_ns
    u = np.zeros(rt.loop.plant.model.n_inputs)
    rt.start(0)
    rt.step(h)
    for stamp in (2 * h, h + 1, -h):
        assert "answers no state sent (stamps 0 to 2000000 ns" in rt.refusal(stamp)
        with pytest.raises(ValueError, match="answers no state sent"):
            rt.command(stamp, u, 0)
    assert rt.refusal(h) is None and rt.refusal(0) is None
    with pytest.raises(ValueError, match="window: must be at least 1 step"):
        _loop(scenario, window=0)
    with pytest.raises(ValueError, match="has not started"):
        _loop(scenario).instant_ns(0)


def test_a_late_driver_takes_every_step_due_and_records_how_late(scenario):
    rt = _loop(scenario)
    h = scenario.step_ns
    rt.start(0)
    now = 5 * h + MS // 2                      # woken 4.5 steps late
    taken = 0
    while rt.due(now):
        rt.step(now)
        taken += 1
    assert taken == 5 and rt.loop.plant.k == 5
    delays = [r.tick_delay_s for r in rt.timings(final=True)]
    np.testing.assert_allclose(delays, [(now - (k + 1) * h) / 1e9 for k in range(5)])
