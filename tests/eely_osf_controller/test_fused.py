"""The compiled control step (eely_osf_controller.fused) equals the general path bit for bit."""

import numpy as np
import pytest

from eely_bringup.runner import build_run, simulate
from eely_model.jit import check_kernel_cache
from eely_model.scenario import load_scenario
from eely_osf_controller import load_gains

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

    objs.controller.step = recorded
    result = simulate(objs, None)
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
    ("III", "pid", 14.0, SWITCHING_PID),     # PID: its model terms in numpy between calls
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
