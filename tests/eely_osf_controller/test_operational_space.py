import numpy as np
import pytest

from eely_osf_controller.operational_space import (
    compose_torques,
    operational_space,
    spd_inverse,
    task_projector,
)
from tests.conftest import random_state


def _mass(model, rng):
    return model.mass_matrix(rng.uniform(-1, 1, model.n_joints))


def test_dynamic_consistency_two_tasks(model):
    """J_a M^-1 N_a tau_b = 0 for random tau_b [3.17] (1e-9)."""
    rng = np.random.default_rng(3)
    for _ in range(10):
        mass = _mass(model, rng)
        j_a = rng.normal(size=(6, 14))
        j_b = rng.normal(size=(8, 14))
        jac = np.vstack([j_a, j_b])
        minv, lam, own, aug = operational_space(mass, jac, np.array([0, 6, 14]))
        np.testing.assert_allclose(minv @ mass, np.eye(14), atol=1e-9)
        np.testing.assert_allclose(lam[:6, :6], np.linalg.inv(j_a @ minv @ j_a.T), rtol=1e-8)
        tau_b = rng.normal(size=14) * 100
        scale = np.linalg.norm(j_a @ minv) * np.linalg.norm(tau_b)
        assert np.max(np.abs(j_a @ minv @ (own[0] @ tau_b))) < 1e-9 * scale
        # N is a projector: N N = N
        np.testing.assert_allclose(own[0] @ own[0], own[0], atol=1e-9)


def test_three_tasks_middle_not_disturbed_by_lowest(model):
    """With a > b > c, the lowest task changes neither task's acceleration [3.21]."""
    rng = np.random.default_rng(4)
    mass = _mass(model, rng)
    jac = rng.normal(size=(1 + 6 + 4, 14))
    splits = np.array([0, 1, 7, 11])
    minv, lam, own, aug = operational_space(mass, jac, splits)
    f = rng.normal(size=11) * 10
    zeta = rng.normal(size=14)
    k_dis = np.zeros(3)
    tau = compose_torques(jac, splits, f, own, aug, k_dis, zeta)
    f_without_c = f.copy()
    f_without_c[7:] = 0.0
    tau_ab = compose_torques(jac, splits, f_without_c, own, aug, k_dis, zeta)
    for rows in (slice(0, 1), slice(1, 7)):
        acc = jac[rows] @ minv @ tau
        acc_ab = jac[rows] @ minv @ tau_ab
        np.testing.assert_allclose(acc, acc_ab, atol=1e-9 * np.linalg.norm(tau))
    # and the lowest task still acts
    assert np.linalg.norm(tau - tau_ab) > 1e-3


def test_pseudo_inverse_when_augmented_jacobian_is_rank_deficient(model):
    rng = np.random.default_rng(5)
    mass = _mass(model, rng)
    j = rng.normal(size=(3, 14))
    jac = np.vstack([j, j[:2]])                # task b repeats two rows of task a
    minv, lam, own, aug = operational_space(mass, jac, np.array([0, 3, 5]))
    assert np.all(np.isfinite(aug))
    tau = rng.normal(size=14)
    np.testing.assert_allclose(j @ minv @ (aug[1] @ tau), 0.0, atol=1e-8)
    a = np.outer([1.0, 2.0], [1.0, 2.0])      # rank 1
    np.testing.assert_allclose(spd_inverse(a), np.linalg.pinv(a), atol=1e-9)


def test_projector_of_full_rank_stack_is_zero(model):
    """Joints (8) + end-effector (6) span all 14 directions: nothing is left below them."""
    rng = np.random.default_rng(6)
    x = random_state(model, rng)
    ev = model.evaluate(x)
    j_q = np.hstack([np.zeros((8, 6)), np.eye(8)])
    _, proj = task_projector(np.linalg.inv(ev.M), np.vstack([j_q, ev.J_h]))
    np.testing.assert_allclose(proj, 0.0, atol=1e-8)


def test_khatib_damping_term():
    mass = np.eye(3)
    jac = np.array([[1.0, 0.0, 0.0]])
    splits = np.array([0, 1])
    minv, lam, own, aug = operational_space(mass, jac, splits)
    zeta = np.array([1.0, 2.0, 3.0])
    tau = compose_torques(jac, splits, np.array([0.5]), own, aug, np.array([4.0]), zeta)
    np.testing.assert_allclose(tau, [0.5, -8.0, -12.0])
    assert lam[0, 0] == pytest.approx(1.0)


@pytest.mark.parametrize("splits, k_dis", [
    ([0, 6], [0.0]), ([0, 6], [2.0]), ([0, 1, 7], [0.0, 0.0]), ([0, 1, 7], [0.0, 3.0]),
    ([0, 8, 14], [1.5, 0.0]), ([0, 1, 7, 11], [0.0, 0.0, 0.0]), ([0, 1, 7, 11], [1.0, 2.0, 3.0]),
])
def test_needed_torque_parts_are_the_composed_parts_bit_for_bit(model, splits, k_dis):
    """The parts from only the projectors they use equal those composed from every task's
    own and augmented projectors, bit for bit (one undamped task: no M^-1 at all)."""
    from eely_osf_controller.operational_space import compose_torque_parts, needed_torque_parts

    rng = np.random.default_rng(len(splits) * 10 + int(sum(k_dis)))
    sp = np.array(splits, dtype=np.int64)
    kd = np.array(k_dis)
    for _ in range(5):
        mass = _mass(model, rng)
        jac = np.ascontiguousarray(rng.normal(size=(sp[-1], 14)))
        f = rng.normal(size=sp[-1]) * 10
        zeta = rng.normal(size=14)
        _, _, own, aug = operational_space(mass, jac, sp)
        expected = compose_torque_parts(jac, sp, f, own, aug, kd, zeta)
        np.testing.assert_array_equal(needed_torque_parts(mass, jac, sp, f, kd, zeta), expected)
    # a mass matrix that is not positive definite is not factored for one undamped task
    if len(splits) == 2 and k_dis[0] == 0.0:
        bad = -np.eye(14)
        parts = needed_torque_parts(bad, jac, sp, f, kd, zeta)
        np.testing.assert_array_equal(parts[0], jac.T @ f)


@pytest.mark.parametrize("splits", [[0, 6], [0, 1, 7], [0, 8, 14], [0, 1, 7, 11]])
def test_task_inertias_are_the_operational_space_ones_bit_for_bit(model, splits):
    """``M^-1`` and the block-diagonal ``M_x`` without the projectors: those of
    :func:`operational_space`, bit for bit (including a rank-deficient block's
    pseudo-inverse)."""
    from eely_osf_controller.operational_space import task_inertias

    rng = np.random.default_rng(sum(splits))
    sp = np.array(splits, dtype=np.int64)
    for trial in range(6):
        mass = _mass(model, rng)
        jac = rng.normal(size=(sp[-1], 14))
        if trial == 5:                               # a task whose rows are dependent
            jac[sp[-2]] = jac[sp[-1] - 1] if sp[-1] - sp[-2] > 1 else jac[sp[-2]]
        jac = np.ascontiguousarray(jac)
        minv, lam, _, _ = operational_space(mass, jac, sp)
        minv_2, lam_2 = task_inertias(mass, jac, sp)
        np.testing.assert_array_equal(minv_2, minv)
        np.testing.assert_array_equal(lam_2, lam)
