import numpy as np
import pytest

from eely_model.actuation import damped_least_squares
from eely_osf_controller import ControllerError, OSFController, TaskSpec, load_gains
from eely_reference import rot_to_rpy
from eely_reference.filter import FilterOutput
from tests.conftest import I_SHAPE, IDENTITY, U_SHAPE, random_state


def test_allocation_reproduces_tau_with_full_rank(model):
    b = model.actuation_matrix(U_SHAPE)
    assert np.linalg.matrix_rank(b) == 14
    tau = np.random.default_rng(10).normal(size=14)
    u = damped_least_squares(b, tau, 0.0071)
    np.testing.assert_allclose(b @ u, tau, rtol=2e-3, atol=2e-3 * np.linalg.norm(tau))
    np.testing.assert_allclose(b @ damped_least_squares(b, tau, 0.0), tau, atol=1e-9)


def test_allocation_stays_bounded_at_sigma_zero(model):
    """At sigma = 0 (I-shape, rank 13) DLS gives |u| <= |tau| / (2 lambda)."""
    b = model.actuation_matrix(I_SHAPE)
    assert model.actuation_index(I_SHAPE) < 1e-12
    rng = np.random.default_rng(11)
    for _ in range(20):
        tau = rng.normal(size=14) * 100
        u = damped_least_squares(b, tau, 0.0071)
        assert np.all(np.isfinite(u))
        assert np.linalg.norm(u) <= np.linalg.norm(tau) / (2 * 0.0071) * (1 + 1e-9)


def _refs(ev, x):
    rpy = rot_to_rpy(ev.head_rotation)
    return {"head": FilterOutput(np.concatenate([ev.head_position, rpy]), np.zeros(6),
                                 np.zeros(6)),
            "joints": FilterOutput(x[7:15].copy(), np.zeros(8), np.zeros(8)),
            "sigma": FilterOutput(np.array([ev.sigma]), np.zeros(1), np.zeros(1))}


@pytest.mark.parametrize("law", ["pid", "sta", "gsta"])
def test_controller_step_shapes_and_priorities(model, law):
    ctrl = OSFController(model, [TaskSpec("sigma", True), TaskSpec("head")], law,
                         load_gains(), 0.002)
    x = random_state(model, np.random.default_rng(12))
    ev = ctrl.evaluate(x)
    out = ctrl.step(0, x, _refs(ev, x), [True, True], ev)
    assert out.u.shape == (15,) and out.tau.shape == (14,)
    assert out.e.shape == (7,) and ctrl.components[0] == "sigma"
    # With sigma active the end-effector torque is projected: J_sigma M^-1 N_sigma tau_e = 0,
    # so the sigma acceleration is that of the sigma task alone.
    out_sigma_only = ctrl.step(2_000_000, x, _refs(ev, x), [True, False], ev)
    minv = np.linalg.inv(ev.M)
    if law == "pid":   # PID adds the Khatib term, which N_sigma also removes from sigma
        assert ev.J_sigma @ minv @ out.tau == pytest.approx(
            ev.J_sigma @ minv @ out_sigma_only.tau, abs=1e-6 * np.linalg.norm(out.tau))
    off = ctrl.step(4_000_000, x, _refs(ev, x), [False, False], ev)
    np.testing.assert_array_equal(off.tau, np.zeros(14))


def test_controller_validates_inputs(model):
    gains = load_gains()
    with pytest.raises(ControllerError, match="controller"):
        OSFController(model, [TaskSpec("head")], "lqr", gains, 0.002)
    with pytest.raises(ControllerError, match="every component must be unique"):
        OSFController(model, [TaskSpec("head"), TaskSpec("head")], "pid", gains, 0.002)
    ctrl = OSFController(model, [TaskSpec("joints")], "gsta", gains, 0.002)
    x = model.make_state(np.zeros(3), IDENTITY, U_SHAPE)
    ev = ctrl.evaluate(x)
    with pytest.raises(ControllerError, match="no reference for the joints task"):
        ctrl.step(0, x, {}, None, ev)
    ctrl.step(10, x, _refs(ev, x))
    with pytest.raises(ControllerError, match="stamp: must increase"):
        ctrl.step(10, x, _refs(ev, x))
    ctrl.reset()
    ctrl.step(10, x, _refs(ev, x))


def test_zero_error_at_rest_gives_gravity_compensation_only(model):
    """PID at rest on its reference: f = g_x (zero here: neutral buoyancy) -> u ~ 0."""
    ctrl = OSFController(model, [TaskSpec("joints"), TaskSpec("head")], "pid", load_gains(),
                         0.002)
    x = model.make_state(np.zeros(3), IDENTITY, U_SHAPE)
    ev = ctrl.evaluate(x)
    out = ctrl.step(0, x, _refs(ev, x), None, ev)
    assert np.max(np.abs(out.u)) < 1e-5


@pytest.mark.parametrize("law", ["pid", "sta", "gsta"])
def test_smooth_activation_blends_between_the_two_hierarchies(model, law):
    """A = 0 gives the hierarchy without the set-based task, A = 1 the switch's mode 2
    (sigma first, one task below: tau_s + N_s tau_e), and tau is Lipschitz in A."""
    x = random_state(model, np.random.default_rng(13))
    ev = model.evaluate(x, 0.0)
    refs = _refs(ev, x)
    refs["sigma"] = FilterOutput(np.array([ev.sigma + 0.01]), np.full(1, 0.02), np.zeros(1))
    refs["head"] = FilterOutput(refs["head"].value + 0.05, np.full(6, 0.1), np.zeros(6))

    def fresh():            # one step taken (the adaptive STA gains start from zero)
        c = OSFController(model, [TaskSpec("sigma", True), TaskSpec("head")], law,
                          load_gains(), 0.002)
        c.step(-2_000_000, x, refs, None, ev)
        return c

    on = fresh().step(0, x, refs, [True, True], ev)
    off = fresh().step(0, x, refs, [False, True], ev)
    a0 = fresh().step(0, x, refs, [True, True], ev, activation=0.0)
    a1 = fresh().step(0, x, refs, [True, True], ev, activation=1.0)
    np.testing.assert_array_equal(a0.tau, off.tau)
    np.testing.assert_allclose(a1.tau, on.tau, rtol=0, atol=1e-9 * np.linalg.norm(on.tau))
    assert np.linalg.norm(on.tau - off.tau) > 1e-3              # the switch jumps
    grid = np.linspace(0.0, 1.0, 101)
    taus = np.array([fresh().step(0, x, refs, None, ev, activation=a).tau for a in grid])
    steps = np.linalg.norm(np.diff(taus, axis=0), axis=1)
    assert steps.max() <= 1.01 * np.linalg.norm(on.tau - off.tau) * (grid[1] - grid[0])
    with pytest.raises(ControllerError, match="activation"):
        fresh().step(0, x, refs, None, ev, activation=1.5)
    back = OSFController(model, [TaskSpec("head"), TaskSpec("sigma", True)], law,
                         load_gains(), 0.002)
    with pytest.raises(ControllerError, match="first in the priority list"):
        back.step(0, x, refs, None, ev, activation=0.5)
