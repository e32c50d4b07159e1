"""Bogacki-Shampine: third-order convergence, fused and generic forms agree."""

from __future__ import annotations

import numpy as np

from eely_model.integrators import bogacki_shampine_step
from tests.conftest import random_state, simulate


def test_scalar_ode_converges_at_third_order():
    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        return np.array([-y[0] + np.sin(3 * t)])

    exact = None
    errors = []
    for h in (0.04, 0.02, 0.01):
        y = np.array([1.0])
        for k in range(int(round(2.0 / h))):
            y = bogacki_shampine_step(rhs, k * h, y, h)
        # y' = -y + sin 3t, y(0) = 1: closed form
        t = 2.0
        exact = (1 + 0.3) * np.exp(-t) + (np.sin(3 * t) - 3 * np.cos(3 * t)) / 10
        errors.append(abs(y[0] - exact))
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(6.5 < r < 9.5 for r in ratios), ratios


def test_vehicle_converges_at_third_order(model):
    rng = np.random.default_rng(71)
    x0 = random_state(model, rng, speed=0.4)
    u = rng.normal(size=model.n_inputs) * 5.0
    duration = 1.0
    ref = simulate(model, x0, u, 0.00025, int(duration / 0.00025))[-1]
    errors = []
    for h in (0.004, 0.002, 0.001):
        xh = simulate(model, x0, u, h, int(round(duration / h)))[-1]
        errors.append(np.abs(xh - ref).max())
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(6.0 < r < 10.0 for r in ratios), (errors, ratios)


def test_fused_step_equals_generic_step(model):
    rng = np.random.default_rng(72)
    x = random_state(model, rng)
    u = rng.normal(size=model.n_inputs)
    generic = bogacki_shampine_step(lambda t, y: model.rhs(t, y, u), 0.0, x, 0.002)
    generic[3:7] /= np.linalg.norm(generic[3:7])
    np.testing.assert_allclose(model.step(0.0, x, u, 0.002), generic, atol=1e-14)


def test_quaternion_stays_normalised(model):
    rng = np.random.default_rng(73)
    traj = simulate(model, random_state(model, rng, speed=1.0), np.zeros(model.n_inputs),
                    0.002, 500)
    np.testing.assert_allclose(np.linalg.norm(traj[:, 3:7], axis=1), 1.0, atol=1e-14)


def test_step_within_is_step_with_its_checks_in_the_same_call(model):
    """EelyModel.step_within (checked_plant_step) against step and all_within, bit for bit,
    in a constant and in a time-varying current; its refusals are step's."""
    import pytest

    from eely_model import EelyModel, StateError
    from eely_model.linalg import all_within

    rng = np.random.default_rng(74)
    wavy = EelyModel(model.params, current=lambda t: (np.array([0.1, np.sin(t), 0.0]),
                                                      np.array([0.0, np.cos(t), 0.0])))
    bounds = np.full(model.n_state, 2.0)
    for m in (model, wavy):
        x = random_state(m, rng, speed=0.4)
        for k in range(20):
            u = rng.normal(size=m.n_inputs) * 5.0
            x_next, within = m.step_within(0.1 * k, x, u, 0.002, bounds)
            assert np.array_equal(x_next, m.step(0.1 * k, x, u, 0.002))
            assert within == all_within(x_next, bounds)
            x = x_next
    x = random_state(model, rng)
    u = np.zeros(model.n_inputs)
    assert model.step_within(0.0, x, u, 0.002, np.full(model.n_state, np.inf))[1]
    tight = np.full(model.n_state, np.inf)
    tight[0] = 0.5 * abs(x[0]) + 1e-12 if x[0] != 0.0 else -1.0
    assert not model.step_within(0.0, x, u, 0.002, tight)[1]         # beyond a bound
    blown = x.copy()
    blown[8] = 1e300                                         # steps to a non-finite state
    x_next, within = model.step_within(0.0, blown, np.full(model.n_inputs, 1e300), 0.002,
                                       np.full(model.n_state, np.inf))
    assert not np.all(np.isfinite(x_next)) and not within
    bad = x.copy()
    bad[3] = np.nan
    with pytest.raises(StateError, match="x: every entry must be finite"):
        model.step_within(0.0, bad, u, 0.002, bounds)
    with pytest.raises(StateError, match="u: every entry must be finite"):
        model.step_within(0.0, x, np.full(model.n_inputs, np.inf), 0.002, bounds)
    with pytest.raises(StateError, match=r"u: expected shape"):
        model.step_within(0.0, x, np.zeros(3), 0.002, bounds)
    with pytest.raises(StateError, match="h: step must be"):
        model.step_within(0.0, x, u, 0.0, bounds)
