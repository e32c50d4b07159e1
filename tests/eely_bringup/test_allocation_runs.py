"""Closed-loop checks of the allocation options and the smooth activation, in-process.

Each run drives the same pure objects as the node graph (``build_run`` + ``simulate``);
the controller's outputs are observed step by step (its own step, or the in-process
supervised step that calls the evaluation, supervisor and step in one, wrapped). The runs are
done once, two at a time (one per core, in spawned processes, as the full runs).
"""

import numpy as np
import pytest

from tests.eely_bringup.workers import run_pool

PITCH = [1, 3, 5, 7]                     # q2, q4, q6, q8
SMOOTH = {"tasks.0.set_based.activation": "smooth"}
BAND = {"duration": 20.0, "tasks.0.set_based.sigma_min": 0.2}
RUNS = {
    "II-adaptive": ("II", "pid", {"duration": 80.0, "allocation.damping": "adaptive"}),
    "II-constrained": ("II", "pid", {"duration": 80.0, "allocation.method": "constrained"}),
    **{f"III-{law}-smooth": ("III", law, SMOOTH) for law in ("pid", "sta", "gsta")},
    "band-smooth": ("III", "gsta", {**BAND, **SMOOTH}),
    "band-smooth-half-step": ("III", "gsta", {**BAND, **SMOOTH, "step": 0.001}),
    "band-switch": ("III", "gsta", BAND),
}
"""Every run of this module: key -> (scenario, law, overrides)."""


def _run(scenario_id, law, overrides):
    """Run in-process: (status, step, per step q, u, activation, sigma)."""
    from eely_bringup.runner import build_run, simulate
    from eely_model.jit import check_kernel_cache
    from eely_model.scenario import load_scenario
    from eely_osf_controller import load_gains

    check_kernel_cache()
    sc = load_scenario(scenario_id, overrides)
    objs = build_run(sc, law, load_gains())
    ctrl = objs.controller
    rec = []
    step = ctrl.step

    def observed(*args, **kw):
        out = step(*args, **kw)
        rec.append((args[1][ctrl._layout.q].copy(), out.u.copy(), kw.get("activation"),
                    out.sigma))
        return out

    ctrl.step = observed
    result = simulate(objs, None, block_steps=1)     # the per-step path: every step seen
    assert len(rec) == result.steps                  # every step was observed
    q = np.array([r[0] for r in rec])
    u = np.array([r[1] for r in rec])
    act = np.array([np.nan if r[2] is None else r[2] for r in rec])
    sigma = np.array([r[3] for r in rec])
    return result.status, sc.step, q, u, act, sigma


@pytest.fixture(scope="module")
def runs():
    with run_pool() as pool:
        futures = {k: pool.submit(_run, *args) for k, args in RUNS.items()}
        return {k: f.result() for k, f in futures.items()}


@pytest.mark.parametrize("key", ["II-adaptive", "II-constrained"])
def test_the_damping_no_longer_leaks_into_the_joint_task_of_ii(runs, key):
    """II with PID, 80 s. The study's fixed damping drifts the pitch joints by 5e-3 to
    9e-3 deg RMSE (most of it in [60, 80) s: 1e-2 to 1.8e-2); adaptive damping and the
    constrained allocation keep the joint task exact up to the zero-order hold of the
    2 ms step (halving the step halves what is left)."""
    status, h, q, u, _, _ = runs[key]
    assert status == "completed"
    rmse = np.degrees(np.sqrt(np.mean(q[:, PITCH] ** 2, axis=0)))
    late = np.degrees(np.sqrt(np.mean(q[int(60 / h):, PITCH] ** 2, axis=0)))
    assert np.all(late <= 5e-5), late                   # fixed damping: 1.0e-2 .. 1.8e-2
    assert np.all(rmse[:3] <= 1e-4) and rmse[3] <= 1.2e-4, rmse   # fixed: 5e-3 .. 9e-3
    # the I-shape singularity (sigma = 0) at the start: the command stays finite and small
    assert np.all(np.isfinite(u)) and np.max(np.abs(u[: int(10 / h)])) < 100.0


def test_smooth_activation_keeps_sigma_above_its_bound_in_iii_for_every_controller(runs):
    """Scenario III (250 s) with the smooth activation: sigma >= sigma_min - 0.005 for PID,
    STA and GSTA, and the commanded actuators never jump (the study's switch steps them by
    29 to 87 N or N m in one step)."""
    for law in ("pid", "sta", "gsta"):
        status, _, _, u, act, sigma = runs[f"III-{law}-smooth"]
        assert status == "completed", law
        assert sigma.min() >= 0.1 - 0.005, (law, sigma.min())
        assert np.nanmax(act) > 0.0, law                     # the task did take part
        du = np.max(np.abs(np.diff(u, axis=0)), axis=1)
        assert du.max() < 10.0, (law, du.max())


def test_smooth_activation_is_continuous_in_time(runs):
    """Across the band the per-step change of the command is a constant times h: halving
    the step halves it; the switch's jump does not shrink with the step."""
    def band_jump(key):
        _, h, _, u, act, _ = runs[key]
        du = np.max(np.abs(np.diff(u, axis=0)), axis=1)
        inside = (act[1:] > 0.0) & (act[1:] < 1.0)
        return h, du, inside, act

    h, du, inside, act = band_jump("band-smooth")
    h2, du2, inside2, _ = band_jump("band-smooth-half-step")
    assert inside.sum() > 1000 and inside2.sum() > 2000     # the band was crossed
    assert h2 == h / 2
    c1, c2 = du[inside].max() / h, du2[inside2].max() / h2
    assert c2 <= 1.2 * c1 and du2[inside2].max() <= 0.6 * du[inside].max(), (c1, c2)
    _, du_sw, _, _ = band_jump("band-switch")
    assert np.isnan(act).sum() == 0
    assert du_sw.max() > 20 * du[inside].max()               # the switch: a step change
