"""Actuation: the study's sigma figures, closed-form derivatives, allocation."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import I_SHAPE, IDENTITY, U_SHAPE, random_state


def _rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


def test_u_shape_sigma_and_rank_match_the_study(model):
    b = model.actuation_matrix(U_SHAPE)
    assert b.shape == (14, 15)
    assert np.linalg.matrix_rank(b) == 14
    assert model.actuation_index(U_SHAPE) == pytest.approx(0.2854, abs=5e-4)
    # the base block alone gives the study's warned-against 0.2842 (model-notes.md)
    b_base = b[:6, :7]
    assert np.linalg.det(b_base @ b_base.T) == pytest.approx(0.2842, abs=5e-4)


def test_i_shape_has_no_roll_authority(model):
    b = model.actuation_matrix(I_SHAPE)
    assert np.linalg.matrix_rank(b) == 13
    assert np.linalg.matrix_rank(b[:6, :7]) == 5
    assert np.abs(b[3, :7]).max() < 1e-15  # no thruster makes a roll moment
    assert model.actuation_index(I_SHAPE) == pytest.approx(0.0, abs=1e-12)


def test_joint_columns_are_identity(model):
    b = model.actuation_matrix(U_SHAPE)
    np.testing.assert_array_equal(b[:, 7:], np.vstack([np.zeros((6, 8)), np.eye(8)]))


def test_thruster_columns_carry_joint_torques(model):
    """A thruster's column is the generalized force of its wrench: power balance."""
    rng = np.random.default_rng(41)
    x = random_state(model, rng)
    q, zeta = x[7:15], x[15:]
    b = model.actuation_matrix(q)
    nu = model.link_twists(q, zeta)
    for k, t in enumerate(model.params.thrusters):
        w = np.concatenate([t.direction, np.cross(t.position, t.direction)])
        assert b[:, k] @ zeta == pytest.approx(w @ nu[t.link], rel=1e-12)
    # thrusters on link 3 act on joints 1-2 and not on joints 3-8
    assert np.abs(b[8:, 0]).max() == 0.0 and np.abs(b[6:8, 0]).max() > 0.0


def test_fused_evaluation_sigma_matches_determinant(model):
    rng = np.random.default_rng(42)
    for _ in range(5):
        x = random_state(model, rng)
        ev = model.evaluate(x)
        assert ev.sigma == pytest.approx(model.actuation_index(x[7:15]), rel=1e-9)
        np.testing.assert_allclose(ev.B, model.actuation_matrix(x[7:15]))


def test_sigma_is_invariant_to_the_base_pose(model):
    rng = np.random.default_rng(43)
    q = rng.uniform(-1, 1, 8)
    sigmas = []
    for _ in range(5):
        quat = rng.normal(size=4)
        x = model.make_state(rng.normal(size=3) * 10, quat / np.linalg.norm(quat), q,
                             rng.normal(size=6), rng.normal(size=8))
        sigmas.append(model.evaluate(x).sigma)
    assert np.ptp(sigmas) <= 1e-12 * abs(sigmas[0])
    # and B itself depends on q only
    np.testing.assert_allclose(model.evaluate(x).B, model.actuation_matrix(q), atol=0)


@pytest.mark.parametrize("seed", range(4))
def test_db_and_d2b_match_finite_differences(model, seed):
    rng = np.random.default_rng(50 + seed)
    q = rng.uniform(-1.2, 1.2, 8)
    db, d2b = model.actuation_derivatives(q)
    eps = 1e-6
    for j in range(8):
        e = np.eye(8)[j] * eps
        fd = (model.actuation_matrix(q + e) - model.actuation_matrix(q - e)) / (2 * eps)
        assert _rel_err(db[j], fd) < 1e-6
        dbp, _ = model.actuation_derivatives(q + e)
        dbm, _ = model.actuation_derivatives(q - e)
        fd2 = (dbp - dbm) / (2 * eps)
        assert _rel_err(d2b[:, j], fd2) < 1e-6
    np.testing.assert_allclose(d2b, d2b.transpose(1, 0, 2, 3), atol=1e-14)


@pytest.mark.parametrize("seed", range(4))
def test_sigma_jacobian_and_rate_match_finite_differences(model, seed):
    rng = np.random.default_rng(60 + seed)
    x = random_state(model, rng)
    q, qd = x[7:15], x[21:29]
    eps = 1e-6
    grad_fd = np.array([(model.actuation_index(q + eps * e) - model.actuation_index(q - eps * e))
                        / (2 * eps) for e in np.eye(8)])
    j_sigma = model.actuation_index_jacobian(q)
    assert np.all(j_sigma[:6] == 0.0)
    assert _rel_err(j_sigma[6:], grad_fd) < 1e-6
    # the study's form [5.14]: d sigma/dq_i = 2 sigma tr(dB/dq_i B^+)
    b = model.actuation_matrix(q)
    db, _ = model.actuation_derivatives(q)
    sigma = model.actuation_index(q)
    trace_form = np.array([2 * sigma * np.trace(db[i] @ np.linalg.pinv(b)) for i in range(8)])
    assert _rel_err(j_sigma[6:], trace_form) < 1e-9
    # J_sigma_dot = d/dt J_sigma along q_dot
    rate_fd = (model.actuation_index_jacobian(q + eps * qd)
               - model.actuation_index_jacobian(q - eps * qd)) / (2 * eps)
    rate = model.actuation_index_jacobian_rate(q, qd)
    assert _rel_err(rate, rate_fd) < 1e-6
    hess = model.actuation_index_hessian(q)
    np.testing.assert_allclose(hess @ qd, rate[6:], rtol=1e-9, atol=1e-12)
    hess_fd = np.array([(model.actuation_index_jacobian(q + eps * e)
                         - model.actuation_index_jacobian(q - eps * e))[6:] / (2 * eps)
                        for e in np.eye(8)])
    assert _rel_err(hess, hess_fd) < 1e-6
    ev = model.evaluate(x)
    np.testing.assert_allclose(ev.J_sigma, j_sigma, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(ev.J_sigma_dot, rate, rtol=1e-9, atol=1e-12)


def test_sigma_gradient_is_finite_at_the_singular_i_shape(model):
    """The adjugate form stays finite where B B^T is singular (sigma = 0)."""
    grad = model.actuation_index_jacobian(I_SHAPE)
    hess = model.actuation_index_hessian(I_SHAPE)
    assert np.all(np.isfinite(grad)) and np.all(np.isfinite(hess))
    eps = 1e-4
    hess_fd = np.array([(model.actuation_index_jacobian(I_SHAPE + eps * e)
                         - model.actuation_index_jacobian(I_SHAPE - eps * e))[6:] / (2 * eps)
                        for e in np.eye(8)])
    np.testing.assert_allclose(hess, hess_fd, atol=1e-6)


def test_allocation_reproduces_tau_at_full_rank(model):
    rng = np.random.default_rng(44)
    b = model.actuation_matrix(U_SHAPE)
    lam = model.params.allocation_damping
    s_min = np.linalg.svd(b, compute_uv=False).min()
    bound = lam**2 / (s_min**2 + lam**2)  # DLS residual gain along the weakest direction
    assert bound < 0.01
    for _ in range(10):
        tau = rng.normal(size=14) * 10
        u = model.allocate(U_SHAPE, tau)
        assert np.linalg.norm(b @ u - tau) <= bound * np.linalg.norm(tau) * (1 + 1e-9)
        u_exact = model.allocate(U_SHAPE, tau, damping=0.0)
        np.testing.assert_allclose(b @ u_exact, tau, atol=1e-9)
        np.testing.assert_allclose(u_exact, np.linalg.pinv(b) @ tau, atol=1e-8)


def test_allocation_stays_bounded_at_sigma_zero(model):
    rng = np.random.default_rng(45)
    b = model.actuation_matrix(I_SHAPE)
    lam = model.params.allocation_damping
    for _ in range(10):
        tau = rng.normal(size=14)
        u = model.allocate(I_SHAPE, tau)
        assert np.all(np.isfinite(u))
        # DLS bound: |u| <= |tau| / (2 lambda)
        assert np.linalg.norm(u) <= np.linalg.norm(tau) / (2 * lam)
    # a pure roll moment cannot be produced in the I-shape: the output stays small
    roll = np.zeros(14)
    roll[3] = 1.0
    u = model.allocate(I_SHAPE, roll)
    assert np.linalg.norm(b @ u) < 1e-9 + np.linalg.norm(roll)


def test_identity_head_quaternion_is_default_frame(model):
    _, quat = model.head_pose(np.zeros(3), IDENTITY, U_SHAPE)
    assert quat[0] > 0.0


def test_inverse_and_adjugate_forms_of_sigma_derivatives_agree(model):
    """The two algorithms for sigma, grad and H V: Cholesky-inverse vs eigen-adjugate."""
    from eely_model.actuation import (
        actuation_derivatives,
        actuation_index_terms_cholesky,
        actuation_index_terms_eigen,
        actuation_matrix_from_jacobians,
    )
    from eely_model.linalg import cholesky

    rng = np.random.default_rng(46)
    for _ in range(10):
        q = rng.uniform(-1.2, 1.2, 8)
        jac = model.link_jacobians(q)
        b = actuation_matrix_from_jacobians(model.kernel, jac)
        db, d2b = actuation_derivatives(model.kernel, jac)
        v = np.ascontiguousarray(np.hstack([np.eye(8), rng.normal(size=(8, 2))]))
        low, ratio = cholesky(b @ b.T)
        assert ratio > 0.0
        s1, g1, h1 = actuation_index_terms_cholesky(b, db, d2b, v, low)
        s2, g2, h2 = actuation_index_terms_eigen(b, db, d2b, v)
        assert s1 == pytest.approx(s2, rel=1e-10)
        np.testing.assert_allclose(g1, g2, rtol=0, atol=1e-10 * np.abs(g2).max())
        np.testing.assert_allclose(h1, h2, rtol=0, atol=1e-10 * np.abs(h2).max())


def test_index_and_gradient_equals_the_fused_evaluation_bit_for_bit(model):
    """What the supervisor node computes from the joint state alone is exactly what the
    in-process runner hands it from the controller's evaluation (both rates branches)."""
    rng = np.random.default_rng(11)
    for i in range(60):
        x = random_state(model, rng)
        ev = model.evaluate(x, rates=bool(i % 2))
        sigma, grad = model.index_and_gradient(x[7:7 + model.n_joints])
        assert sigma == ev.sigma
        np.testing.assert_array_equal(grad, ev.J_sigma[6:])
        np.testing.assert_array_equal(ev.J_sigma[:6], np.zeros(6))   # [5.14]: q alone


def test_the_gradient_without_directions_is_the_one_with_them_bit_for_bit(model):
    """Without joint-space directions the inverse form sums only tr K_i (and no second
    derivatives are formed): its sigma and gradient are those of the full form, bit for bit,
    at well-conditioned and near-singular shapes alike."""
    from eely_model.actuation import (
        actuation_derivatives,
        actuation_index_terms,
        actuation_matrix_from_jacobians,
    )

    rng = np.random.default_rng(47)
    shapes = [rng.uniform(-1.2, 1.2, 8) for _ in range(20)] + [I_SHAPE, U_SHAPE]
    for q in shapes:
        jac = model.link_jacobians(q)
        b = actuation_matrix_from_jacobians(model.kernel, jac)
        db, d2b = actuation_derivatives(model.kernel, jac, True)
        db_1, d2b_1 = actuation_derivatives(model.kernel, jac, False)
        np.testing.assert_array_equal(db_1, db)
        assert d2b_1.shape == (8, 8, 0, d2b.shape[3])
        v = np.ascontiguousarray(rng.normal(size=(8, 1)))
        s_full, g_full, h_full = actuation_index_terms(b, db, d2b, v)
        s_0, g_0, h_0 = actuation_index_terms(b, db_1, d2b_1, np.zeros((8, 0)))
        assert s_0 == s_full
        np.testing.assert_array_equal(g_0, g_full)
        assert h_0.shape == (8, 0) and h_full.shape == (8, 1)
