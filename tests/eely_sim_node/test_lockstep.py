"""The simulator side of the lockstep loop, without rclpy: gating, timeouts, status, end."""

from __future__ import annotations

import numpy as np
import pytest

from eely_model.scenario import load_scenario
from eely_sim_node import LockstepPlant, Plant, diverged


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("I.I", duration=0.01)


def test_only_the_awaited_stamp_steps_the_plant(scenario):
    loop = LockstepPlant(Plant.from_scenario(scenario), scenario.steps)
    h = scenario.step_ns
    u = np.full(loop.plant.model.n_inputs, 0.5)
    assert loop.awaited_ns == 0
    assert "does not answer the awaited state stamp 0 ns" in loop.refusal(h)
    with pytest.raises(ValueError, match="awaited state stamp 0 ns"):
        loop.command(h, u)
    assert loop.plant.k == 0                              # a refused command steps nothing
    assert loop.command(0, u) and loop.awaited_ns == h
    np.testing.assert_array_equal(loop.applied, u)
    for k in range(1, scenario.steps - 1):
        assert loop.command(k * h, u)
    assert not loop.command((scenario.steps - 1) * h, u)  # the last step ends the run
    assert loop.finished and loop.reason == ""
    assert loop.refusal(scenario.steps * h) == "the run is over"


def test_timeout_policies(scenario):
    u = np.arange(15, dtype=float)
    hold = LockstepPlant(Plant.from_scenario(scenario), 5, "hold")
    zero = LockstepPlant(Plant.from_scenario(scenario), 5, "zero")
    for loop in (hold, zero):
        loop.command(0, u)
        loop.timeout()
        assert loop.timeouts == 1 and loop.plant.k == 2
    np.testing.assert_array_equal(hold.applied, u)
    np.testing.assert_array_equal(zero.applied, np.zeros(15))
    with pytest.raises(ValueError, match="timeout_policy: must be one of hold, zero"):
        LockstepPlant(Plant.from_scenario(scenario), 5, "wait")


def test_status_goes_out_first_on_change_and_at_the_end(scenario):
    loop = LockstepPlant(Plant.from_scenario(scenario), 5)
    assert loop.status_due(0) == (0, 0, 0)
    assert loop.status_due(0) is None
    assert loop.status_due(1) == (0, 1, 0)                # a rejected command
    loop.timeout()
    assert loop.status_due(1) == (1, 1, 0)
    assert loop.status_due(1) is None
    assert loop.status_due(1, foreign_publishers=1) == (1, 1, 1)   # a foreign publisher
    assert loop.status_due(1, final=True, foreign_publishers=1) == (1, 1, 1)


def test_divergence_ends_the_run_with_the_reason(scenario):
    plant = Plant.from_scenario(scenario)
    lay = plant.model.layout
    x = plant.x0.copy()
    assert diverged(x, lay) is None
    bad = x.copy()
    bad[lay.q_dot.start] = 60.0
    assert diverged(bad, lay) == "joint rate beyond 50 rad/s"
    bad = plant.x0.copy()
    bad[lay.nu_b.start] = np.nan
    assert diverged(bad, lay) == "non-finite state"
    loop = LockstepPlant(plant, 100)
    assert not loop.command(0, np.full(15, 1e9))         # an absurd command: it diverges
    assert loop.finished and "at t = 0.002 s" in loop.reason


@pytest.mark.parametrize("sid", ["I.I", "IV"])
def test_the_step_checks_its_state_against_the_sane_limits(sid):
    """LockstepPlant hands the plant its sane limits: the plant's step (perfect world and
    world_step) says whether the new state is within them, and the loop's verdict is
    diverged()'s on every step, here up to a divergence."""
    from eely_sim_node.lockstep import sane_limits

    plant = Plant.from_scenario(load_scenario(sid, duration=2.0))
    lay = plant.model.layout
    assert plant.within and np.all(np.isinf(plant.bounds))      # unbounded on its own
    loop = LockstepPlant(plant, 1000)
    assert plant.bounds is sane_limits(lay)
    u = np.zeros(plant.model.n_inputs)
    u[plant.model.n_thrusters:] = 200.0   # every joint pushed (IV: at its torque limit)
    steps = 0
    while loop.command(plant.stamp_ns, u):
        steps += 1
        assert plant.within and diverged(plant.x, lay) is None
    assert loop.finished and loop.reason
    assert not plant.within and diverged(plant.x, lay) is not None
    assert loop.reason.startswith(diverged(plant.x, lay))
    assert "joint rate beyond 50 rad/s" in loop.reason and steps < 999     # before the end
