"""The controller side of the lockstep loop, without rclpy: pairing, supervisor, mask."""

from __future__ import annotations

import numpy as np
import pytest

from eely_model import load_model
from eely_model.scenario import initial_state, load_scenario
from eely_osf_controller import MODE_ACTIVE, MODE_FREE, SetBasedSupervisor, TaskSpec
from eely_osf_controller.loop import InputSync, SupervisorLoop, active_mask
from eely_reference.filter import FilterOutput

REF = FilterOutput(np.zeros(6), np.zeros(6), np.zeros(6))
SIG = FilterOutput(np.zeros(1), np.zeros(1), np.zeros(1))


def test_lockstep_hands_out_a_stamp_once_every_input_is_there():
    sync = InputSync(["head"], ["sigma"])
    x = np.arange(29.0)
    sync.add_state(4, x, "ev4")                          # type: ignore[arg-type]
    assert sync.take(4) is None                          # no reference, no decision yet
    sync.add_reference("head", 4, REF)
    assert sync.take(4) is None
    sync.add_reference("head", 6, REF)                   # one step ahead (lead)
    sync.add_supervisor(4, [MODE_ACTIVE], [SIG])
    got = sync.take(4)
    assert got is not None and got.stamp_ns == 4 and got.mode == (MODE_ACTIVE,)
    assert got.x is x and got.evaluation == "ev4" and got.references["sigma"] is SIG
    assert sync.take(4) is None                          # handed out once
    assert 6 in sync.refs["head"] and 4 not in sync.refs["head"]
    sync.add_state(6, x, "ev6")                          # type: ignore[arg-type]
    assert sync.take(6) is None                          # lockstep: no stale decision reused


def test_off_lockstep_each_state_gets_the_latest_inputs():
    sync = InputSync(["joints"], lockstep=False)
    ref_a = FilterOutput(np.ones(8), np.zeros(8), np.zeros(8))
    sync.add_reference("joints", 100, ref_a)
    sync.add_state(250, np.zeros(29), "ev")              # type: ignore[arg-type]
    got = sync.take(250)
    assert got is not None and got.references["joints"] is ref_a and got.mode is None
    sync.add_state(300, np.zeros(29), "ev")              # type: ignore[arg-type]
    got = sync.take(999)                                 # a reference's stamp: newest state
    assert got is not None and got.stamp_ns == 300 and got.references["joints"] is ref_a


def test_active_mask():
    specs = [TaskSpec("sigma", True), TaskSpec("head")]
    assert active_mask(specs, None) is None
    assert active_mask(specs, MODE_FREE) == [False, True]
    assert active_mask(specs, [MODE_ACTIVE]) == [True, True]
    specs = [TaskSpec("sigma", True), TaskSpec("joints"), TaskSpec("sigma", True),
             TaskSpec("head")]                     # each set-based task its own mode
    assert active_mask(specs, [MODE_FREE, MODE_ACTIVE]) == [False, True, True, True]


def test_supervisor_loop_agrees_with_the_shared_evaluation_bit_for_bit():
    """The runner passes sigma and its gradient from the evaluation; the node computes them."""
    model = load_model()
    sc = load_scenario("III")
    x0 = initial_state(model, sc)
    sigma0 = model.index_and_gradient(x0[model.layout.q])[0]
    own = SupervisorLoop(SetBasedSupervisor.from_scenario(sc, sigma0), model)
    shared = SupervisorLoop.from_scenario(sc, model, sigma0)
    assert own.names == shared.names == ("sigma",)
    rng = np.random.default_rng(3)
    lay = model.layout
    for _ in range(40):
        x = x0.copy()
        x[lay.q] += rng.normal(scale=0.4, size=8)
        x[lay.q_dot] = rng.normal(scale=0.3, size=8)
        ev = model.evaluate(x, rates=False)
        (a,) = own.step(x)
        (b,) = shared.step(x, ev)
        assert (a.mode, a.setpoint, a.sigma, a.sigma_dot) == (b.mode, b.setpoint, b.sigma,
                                                              b.sigma_dot)
        assert a.reference.value.tobytes() == b.reference.value.tobytes()
    modes = set()
    own.reset()
    for sigma_q in (0.5, 0.0):                            # far from and at the singularity
        x = x0.copy()
        x[lay.q] = np.full(8, sigma_q) * np.array([1, 0, 1, 0, 1, 0, 1, 0])
        x[lay.q_dot] = -0.1
        modes.add(own.step(x)[0].mode)
    assert MODE_FREE in modes


def test_supervisor_needs_a_set_based_task():
    from eely_osf_controller import GainsError

    with pytest.raises(GainsError, match="tasks: scenario II has no set-based task"):
        SetBasedSupervisor.from_scenario(load_scenario("II"), 0.3)
