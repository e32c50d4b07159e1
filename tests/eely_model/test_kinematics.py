"""Kinematics: the study's calibration, inverse placement, Jacobians and their rates."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import I_SHAPE, IDENTITY, U_SHAPE, random_state


def test_i_shape_head_is_three_metres_ahead(model):
    pos, quat = model.head_pose(np.zeros(3), IDENTITY, I_SHAPE)
    np.testing.assert_allclose(pos, [3.000, 0.0, 0.0], atol=1e-4)
    np.testing.assert_allclose(quat, IDENTITY, atol=1e-12)


def test_u_shape_base_pose_matches_the_study(model):
    t_b, p_b = model.base_pose_from_head(U_SHAPE, np.zeros(3), IDENTITY)
    np.testing.assert_allclose(t_b, [-0.8376, 2.3514, 0.0], atol=1e-4)
    yaw = 2.0 * np.arctan2(p_b[3], p_b[0])
    assert np.allclose(p_b[1:3], 0.0, atol=1e-12)
    assert yaw == pytest.approx(-2.0 * np.pi / 3.0, abs=1e-9)


def test_base_pose_from_head_inverts_head_pose(model):
    rng = np.random.default_rng(11)
    for _ in range(20):
        x = random_state(model, rng)
        t_b, p_b, q = x[0:3], x[3:7], x[7:15]
        t_h, p_h = model.head_pose(t_b, p_b, q)
        t_b2, p_b2 = model.base_pose_from_head(q, t_h, p_h)
        np.testing.assert_allclose(t_b2, t_b, atol=1e-12)
        # the quaternion is defined up to sign
        assert min(np.abs(p_b2 - p_b).max(), np.abs(p_b2 + p_b).max()) < 1e-12


def test_link_twists_equal_jacobian_times_zeta(model):
    rng = np.random.default_rng(12)
    x = random_state(model, rng)
    q, zeta = x[7:15], x[15:]
    jac = model.link_jacobians(q)
    nu = model.link_twists(q, zeta)
    np.testing.assert_allclose(nu, jac @ zeta, atol=1e-13)


def test_link_jacobians_match_finite_differences_of_link_poses(model):
    """The body twist of every link equals R_i^T d/dt (t_i, R_i) along a motion."""
    rng = np.random.default_rng(13)
    x = random_state(model, rng)
    t_b, p_b, q, nu_b, qd = model.split_state(x)
    eps = 1e-6
    pos0, rot0 = model.link_poses(t_b, p_b, q)

    def poses(s: float) -> tuple[np.ndarray, np.ndarray]:
        # move the base along its own twist, the joints along qd, for time s
        rot_b = _quat_to_rot(p_b)
        omega = nu_b[3:]
        rot_s = rot_b @ _expm_so3(omega * s)
        return model.link_poses(t_b + rot_b @ nu_b[:3] * s, _rot_to_quat(rot_s), q + qd * s)

    pos_p, rot_p = poses(eps)
    pos_m, rot_m = poses(-eps)
    nu = model.link_twists(q, np.concatenate([nu_b, qd]))
    for i in range(model.n_links):
        v_i = rot0[i].T @ (pos_p[i] - pos_m[i]) / (2 * eps)
        w_hat = rot0[i].T @ (rot_p[i] - rot_m[i]) / (2 * eps)
        w_i = np.array([w_hat[2, 1], w_hat[0, 2], w_hat[1, 0]])
        np.testing.assert_allclose(nu[i], np.concatenate([v_i, w_i]), atol=1e-6)


def test_jacobian_rates_match_finite_differences(model):
    rng = np.random.default_rng(14)
    for _ in range(5):
        x = random_state(model, rng)
        q, qd = x[7:15], x[21:29]
        eps = 1e-6
        fd = (model.link_jacobians(q + eps * qd) - model.link_jacobians(q - eps * qd)) / (2 * eps)
        jd = model.link_jacobian_rates(q, qd)
        scale = np.abs(fd).max()
        assert np.abs(jd - fd).max() <= 1e-6 * scale
        np.testing.assert_allclose(model.head_jacobian_rate(q, qd), jd[-1])
        np.testing.assert_allclose(model.head_jacobian(q), model.link_jacobians(q)[-1])


def test_head_pose_agrees_with_fused_evaluation(model):
    rng = np.random.default_rng(15)
    x = random_state(model, rng)
    ev = model.evaluate(x)
    pos, quat = model.head_pose(x[0:3], x[3:7], x[7:15])
    np.testing.assert_allclose(ev.head_position, pos, atol=1e-13)
    np.testing.assert_allclose(ev.head_rotation, _quat_to_rot(quat), atol=1e-12)


def _quat_to_rot(p: np.ndarray) -> np.ndarray:
    from eely_model.lie import quat_to_rot

    return quat_to_rot(np.ascontiguousarray(p, dtype=float))


def _rot_to_quat(r: np.ndarray) -> np.ndarray:
    from eely_model.lie import rot_to_quat

    return rot_to_quat(np.ascontiguousarray(r))


def _expm_so3(w: np.ndarray) -> np.ndarray:
    from scipy.linalg import expm

    s = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    return expm(s)
