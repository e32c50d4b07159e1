"""The compiled control step (eely_osf_controller.step) is the general path bit for bit."""

import numpy as np
import pytest

from eely_bringup.runner import build_run, simulate
from eely_model.errors import StateError
from eely_model.jit import check_kernel_cache
from eely_model.scenario import load_scenario
from eely_osf_controller import load_gains
from eely_osf_controller.errors import ControllerError

SWITCHING = {"tasks.0.set_based.sigma_min": 0.27}
"""III with a bound it meets at t = 12.5 s: the set-based task enters and leaves."""
SWITCHING_PID = {"tasks.0.set_based.sigma_min": 0.3}
"""The same for the PID, which keeps sigma higher: both patterns within 14 s."""


def _outputs(scenario, law, path, duration, **over):
    """Every control step's output of a run on the per-step path, on ``path``."""
    check_kernel_cache()
    objs = build_run(load_scenario(scenario, {"duration": duration, **over}), law, load_gains())
    assert objs.controller.path == "compiled"          # the default where it applies
    objs.controller.path = path
    outs = []
    step = objs.controller.step

    def recorded(*args, **kwargs):
        out = step(*args, **kwargs)
        outs.append(out)
        return out

    objs.controller.step = recorded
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
    ("I.I", "gsta", 3.0, {}),                # an equality sigma task over the head
])
def test_the_compiled_step_is_the_general_one_bit_for_bit(scenario, law, duration, over):
    compiled, objs = _outputs(scenario, law, "compiled", duration, **over)
    general, _ = _outputs(scenario, law, "general", duration, **over)
    _same(compiled, general)
    if over in (SWITCHING, SWITCHING_PID):    # both patterns of the switched task were met
        assert {o.active for o in compiled} == {(True, True), (False, True)}
    state = objs.controller.law.state        # the law's integrators advanced
    assert all(np.any(v != 0.0) for v in state.values())


@pytest.mark.parametrize("law", ["gsta", "sta", "pid"])
def test_the_staged_step_of_a_law_in_python_is_the_compiled_one(law):
    """The path of a plugin law (the compiled step's stages around the law's Python
    ``force``), driven by a built-in law's own ``force``: the compiled step bit for bit."""
    switching = SWITCHING_PID if law == "pid" else SWITCHING
    compiled, _ = _outputs("III", law, "compiled", 14.0, **switching)
    staged, _ = _outputs("III", law, "staged", 14.0, **switching)
    _same(compiled, staged)


@pytest.mark.parametrize(("law", "over"), [
    ("gsta", {"allocation.damping": "adaptive"}),
    ("pid", {"allocation.damping": "adaptive"}),
    ("gsta", {"allocation.method": "constrained"}),
])
def test_the_general_path_serves_what_the_compiled_step_does_not(law, over):
    objs = build_run(load_scenario("III", {"duration": 0.1, **over}), law, load_gains())
    assert objs.controller.path == "general" and objs.controller.plan is None


def _objects(law="gsta"):
    check_kernel_cache()
    objs = build_run(load_scenario("II", {"duration": 0.1}), law, load_gains())
    refs = dict(objs.ticker.tick(0))[0]
    return objs, refs


def test_the_compiled_step_refuses_a_bad_state_or_missing_reference_and_loses_nothing():
    """A non-finite entry, a wrong shape and a missing reference each raise naming what is
    wrong; the law's states and the last stamp are left as they were."""
    objs, refs = _objects()
    ctrl = objs.controller
    x = objs.plant.x.copy()
    ev = ctrl.evaluate(x)
    ctrl.step(0, x, refs, None, ev)
    before = (ctrl.law.states.copy(), ctrl._last_ns)
    bad = x.copy()
    bad[7] = np.nan
    with pytest.raises(StateError, match="x: every entry must be finite"):
        ctrl.step(2_000_000, bad, refs, None, ev)
    with pytest.raises(StateError, match=r"x: expected shape \(29,\)"):
        ctrl.step(2_000_000, x[:-1], refs, None, ev)
    with pytest.raises(ControllerError, match="no reference for the joints task"):
        ctrl.step(2_000_000, x, {"head": refs["head"]}, None, ev)
    assert ctrl.law.states.tobytes() == before[0].tobytes() and ctrl._last_ns == before[1]
    out = ctrl.step(2_000_000, x, refs, None, ev)              # and it goes on
    assert np.all(np.isfinite(out.u))


def test_the_compiled_step_reads_the_law_state_a_reset_made():
    """What the controller keeps between calls (its plan) holds no state: after reset()
    the steps repeat the first run's outputs bit for bit."""
    objs, refs = _objects("sta")
    ctrl = objs.controller
    x = objs.plant.x.copy()
    head = refs["head"]
    refs["head"] = head._replace(value=head.value + 0.1)       # an error: the law acts

    def run():
        return [ctrl.step(k * 2_000_000, x, refs) for k in range(5)]

    first = run()
    assert any(np.any(v != 0.0) for v in ctrl.law.state.values())
    ctrl.reset()
    assert not np.any(ctrl.law.states)
    again = run()
    for a, b in zip(first, again, strict=True):
        assert a.u.tobytes() == b.u.tobytes() and a.e.tobytes() == b.e.tobytes()
