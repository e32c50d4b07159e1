"""The compiled control step (eely_osf_controller.fused) equals the general path bit for bit."""

import numpy as np
import pytest

from eely_bringup.runner import build_run, simulate
from eely_model.errors import StateError
from eely_model.jit import check_kernel_cache
from eely_model.scenario import load_scenario
from eely_osf_controller import load_gains
from eely_osf_controller.errors import ControllerError
from eely_osf_controller.supervisor import SetBasedSupervisor

SWITCHING = {"tasks.0.set_based.sigma_min": 0.27}
"""III with a bound it meets at t = 12.5 s: the set-based task enters and leaves."""
SWITCHING_PID = {"tasks.0.set_based.sigma_min": 0.3}
"""The same for the PID, which keeps sigma higher: both patterns within 14 s."""


def _outputs(scenario, law, fused, duration, **over):
    check_kernel_cache()
    objs = build_run(load_scenario(scenario, {"duration": duration, **over}), law, load_gains())
    assert objs.controller.fused                      # the default where it applies
    objs.controller.fused = fused
    outs = []
    step = objs.controller.step

    def recorded(*args, **kwargs):
        out = step(*args, **kwargs)
        outs.append(out)
        return out

    supervised = objs.controller.supervised_step

    def recorded_supervised(*args, **kwargs):
        out = supervised(*args, **kwargs)
        outs.append(out[0])
        return out

    objs.controller.step = recorded
    objs.controller.supervised_step = recorded_supervised
    result = simulate(objs, None, block_steps=1)      # the per-step path: every call seen
    assert result.status == "completed"
    return outs, objs


def _same(a, b):
    assert len(a) == len(b)
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        for name in ("u", "tau", "e", "e_dot"):
            assert np.array_equal(getattr(x, name), getattr(y, name)), (k, name)
        assert (x.active, x.sigma, x.sigma_dot) == (y.active, y.sigma, y.sigma_dot), k
        assert x.allocation.residual == y.allocation.residual, k
        assert (x.allocation.saturated, x.allocation.status, x.allocation.scale) == \
            (y.allocation.saturated, y.allocation.status, y.allocation.scale), k


@pytest.mark.parametrize(("scenario", "law", "duration", "over"), [
    ("III", "gsta", 14.0, SWITCHING),        # sigma set-based > head, switching
    ("III", "sta", 14.0, SWITCHING),
    ("II", "gsta", 3.0, {}),                 # joints > head
    ("IV", "sta", 3.0, {}),                  # a world: noisy, delayed sensors
    ("III", "pid", 14.0, SWITCHING_PID),     # PID: its model terms, numpy's on the general path
    ("II", "pid", 3.0, {}),
])
def test_the_fused_step_is_the_general_one_bit_for_bit(scenario, law, duration, over):
    fused, objs = _outputs(scenario, law, True, duration, **over)
    general, _ = _outputs(scenario, law, False, duration, **over)
    _same(fused, general)
    if over in (SWITCHING, SWITCHING_PID):    # both patterns of the switched task were met
        assert {o.active for o in fused} == {(True, True), (False, True)}
    state = objs.controller.law.state        # the law's integrators advanced in place
    assert all(np.any(v != 0.0) for v in state.values())


@pytest.mark.parametrize(("law", "over"), [
    ("gsta", {"allocation.damping": "adaptive"}),
    ("pid", {"allocation.damping": "adaptive"}),
    ("gsta", {"allocation.method": "constrained"}),
])
def test_the_general_path_serves_what_the_fused_step_does_not(law, over):
    objs = build_run(load_scenario("III", {"duration": 0.1, **over}), law, load_gains())
    assert not objs.controller.fused


def _supervised_run(law, fuse, duration=14.0, **over):
    """III run in-process with the supervised step (``fuse``) or the three calls."""
    check_kernel_cache()
    switching = SWITCHING_PID if law == "pid" else SWITCHING
    objs = build_run(load_scenario("III", {"duration": duration, **switching, **over}), law,
                     load_gains())
    ctrl, loop = objs.controller, objs.supervisor
    assert ctrl.fuses_with(loop.supervisor) == (not over)
    if not fuse:
        ctrl.fuses_with = lambda supervisor: False            # the runner's other path
    outs, decisions = [], []
    step, sup_step, supervised = ctrl.step, loop.step, ctrl.supervised_step

    def recorded_step(*args, **kwargs):
        outs.append(step(*args, **kwargs))
        return outs[-1]

    def recorded_sup(*args, **kwargs):
        decisions.append(sup_step(*args, **kwargs))
        return decisions[-1]

    def recorded_supervised(*args, **kwargs):
        out, decision = supervised(*args, **kwargs)
        outs.append(out)
        decisions.append(decision)
        return out, decision

    ctrl.step, loop.step, ctrl.supervised_step = recorded_step, recorded_sup, \
        recorded_supervised
    assert simulate(objs, None, block_steps=1).status == "completed"   # every call seen
    return outs, decisions, objs


@pytest.mark.parametrize("law", ["gsta", "sta", "pid"])
def test_the_supervised_step_is_the_three_calls_bit_for_bit(law):
    """The in-process runner's one call (evaluation, supervisor, control step) against the
    evaluation, the supervisor loop and the control step called in turn, as the nodes do:
    every output and decision, and the states left behind, bit for bit, through both modes
    and the filter's restart at the first sigma."""
    fused_out, fused_dec, a = _supervised_run(law, True)
    plain_out, plain_dec, b = _supervised_run(law, False)
    _same(fused_out, plain_out)
    assert len(fused_dec) == len(plain_dec) == len(fused_out)
    for k, (x, y) in enumerate(zip(fused_dec, plain_dec, strict=True)):
        assert (x.mode, x.setpoint, x.sigma, x.sigma_dot, x.activation) == \
            (y.mode, y.setpoint, y.sigma, y.sigma_dot, y.activation), k
        for got, want in zip(x.reference, y.reference, strict=True):
            assert got.shape == want.shape == (1,) and np.array_equal(got, want), k
    assert {d.mode for d in fused_dec} == {1, 2}               # both modes were met
    assert a.plant.x.tobytes() == b.plant.x.tobytes()
    assert a.supervisor.supervisor.filter.state.tobytes() == \
        b.supervisor.supervisor.filter.state.tobytes()
    assert a.supervisor.supervisor.mode == b.supervisor.supervisor.mode
    for name, value in a.controller.law.state.items():
        assert value.tobytes() == b.controller.law.state[name].tobytes()


def test_the_supervised_step_serves_only_a_switched_run_on_the_compiled_path():
    """The adaptive allocation (the general path) and the smooth activation keep the three
    calls; asked anyway, the supervised step says why it cannot."""
    for law, over in (("pid", {"allocation.damping": "adaptive"}),
                      ("gsta", {"tasks.0.set_based.activation": "smooth"})):
        objs = build_run(load_scenario("III", {"duration": 0.1, **over}), law, load_gains())
        sup = objs.supervisor.supervisor
        assert not objs.controller.fuses_with(sup)
        with pytest.raises(ControllerError, match="supervised_step: needs the compiled path"):
            objs.controller.supervised_step(0, objs.plant.x, {}, sup, True)
    objs = build_run(load_scenario("III", {"duration": 0.1}), "gsta", load_gains())
    smooth = SetBasedSupervisor(0.1, 0.3, 0.002, activation="smooth")
    assert objs.controller.fuses_with(objs.supervisor.supervisor)
    assert not objs.controller.fuses_with(smooth)


def _supervised_objects(law="gsta"):
    check_kernel_cache()
    objs = build_run(load_scenario("III", {"duration": 0.1}), law, load_gains())
    refs = dict(objs.ticker.tick(0))[0]
    return objs, refs


def test_the_supervised_step_refuses_a_bad_state_or_missing_reference_and_loses_nothing():
    """A non-finite entry (found in the compiled call, before anything advances), a wrong
    shape and a missing reference each raise naming what is wrong; the law's and the
    filter's states, the mode and the last stamp are left as they were."""
    objs, refs = _supervised_objects()
    ctrl, sup = objs.controller, objs.supervisor.supervisor
    x = objs.plant.x.copy()
    ctrl.supervised_step(0, x, refs, sup, True)
    before = ({k: v.copy() for k, v in ctrl.law.state.items()}, sup.filter.state.copy(),
              sup.mode, ctrl._last_ns)
    bad = x.copy()
    bad[7] = np.nan
    with pytest.raises(StateError, match="x: every entry must be finite"):
        ctrl.supervised_step(2_000_000, bad, refs, sup, False)
    with pytest.raises(StateError, match=r"x: expected shape \(29,\)"):
        ctrl.supervised_step(2_000_000, x[:-1], refs, sup, False)
    with pytest.raises(ControllerError, match="no reference for the head task"):
        ctrl.supervised_step(2_000_000, x, {}, sup, False)
    after = (ctrl.law.state, sup.filter.state, sup.mode, ctrl._last_ns)
    for name, value in before[0].items():
        assert value.tobytes() == after[0][name].tobytes()
    assert before[1].tobytes() == after[1].tobytes() and before[2:] == after[2:]
    out, _ = ctrl.supervised_step(2_000_000, x, refs, sup, False)   # and it goes on
    assert np.all(np.isfinite(out.u))


def test_the_supervised_step_reads_the_law_state_a_reset_made():
    """What the controller keeps between calls (its fixed kernel arguments) holds no state:
    after reset() the steps repeat the first run's outputs bit for bit."""
    objs, refs = _supervised_objects()
    ctrl, sup = objs.controller, objs.supervisor.supervisor
    x = objs.plant.x.copy()

    def run():
        sup.filter.state[:] = 0.0
        return [ctrl.supervised_step(k * 2_000_000, x, refs, sup, k == 0)[0]
                for k in range(5)]

    first = run()
    assert any(np.any(v != 0.0) for v in ctrl.law.state.values())
    ctrl.reset()
    again = run()
    for a, b in zip(first, again, strict=True):
        assert a.u.tobytes() == b.u.tobytes() and a.e.tobytes() == b.e.tobytes()
