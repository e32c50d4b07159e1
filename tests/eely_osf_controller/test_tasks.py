import numpy as np

from eely_model.integrators import bogacki_shampine_step
from eely_osf_controller.tasks import (
    JointsTask,
    SigmaTask,
    head_task_terms,
    joint_jacobian,
)
from eely_reference import FilterOutput, orientation_reference
from tests.conftest import random_state


def _reference(t):
    """A moving end-effector reference: position and ZYX angles with their derivatives."""
    pos = np.array([np.sin(t), 0.5 * t, np.cos(0.3 * t)])
    vel = np.array([np.cos(t), 0.5, -0.3 * np.sin(0.3 * t)])
    acc = np.array([-np.sin(t), 0.0, -0.09 * np.cos(0.3 * t)])
    rpy = np.array([0.4 * np.sin(t), 0.3 * np.cos(0.5 * t), 0.2 + 0.6 * t])
    rpy_d = np.array([0.4 * np.cos(t), -0.15 * np.sin(0.5 * t), 0.6])
    rpy_dd = np.array([-0.4 * np.sin(t), -0.075 * np.cos(0.5 * t), 0.0])
    p_d, w_d, w_dot_d = orientation_reference(rpy, rpy_d, rpy_dd)
    return pos, vel, acc, p_d, w_d, w_dot_d


def _terms(model, x, t):
    ev = model.evaluate(x)
    zeta = x[15:]
    return head_task_terms(ev.head_position, ev.head_rotation, ev.J_h, ev.J_h_dot, zeta,
                           *_reference(t))


def test_head_task_rates_against_finite_differences(model):
    """e_dot = d e/dt and e_dd = J zeta_dot + h along a true trajectory and a moving reference."""
    rng = np.random.default_rng(7)
    u = rng.normal(size=15) * 5.0
    for trial in range(3):
        x = random_state(model, rng, speed=0.4)
        t = 0.7 + trial
        d = 1e-4

        def rhs(tt, xx):
            return model.rhs(tt, xx, u)

        x_p = bogacki_shampine_step(rhs, t, x, d)
        x_m = bogacki_shampine_step(rhs, t, x, -d)
        e, e_dot, jac, h = _terms(model, x, t)
        e_p, e_dot_p, _, _ = _terms(model, x_p, t + d)
        e_m, e_dot_m, _, _ = _terms(model, x_m, t - d)
        np.testing.assert_allclose(e_dot, (e_p - e_m) / (2 * d), atol=1e-6)
        zeta_dot = model.rhs(t, x, u)[15:]
        np.testing.assert_allclose(jac @ zeta_dot + h, (e_dot_p - e_dot_m) / (2 * d),
                                   atol=2e-5)


def test_head_task_error_is_zero_on_the_reference(model):
    x = random_state(model, np.random.default_rng(8), speed=0.0)
    ev = model.evaluate(x)
    from eely_model.lie import rot_to_quat
    p = rot_to_quat(ev.head_rotation)
    e, e_dot, _, _ = head_task_terms(ev.head_position, ev.head_rotation, ev.J_h, ev.J_h_dot,
                                     x[15:], ev.head_position, np.zeros(3), np.zeros(3), p,
                                     np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(e, 0.0, atol=1e-12)
    np.testing.assert_allclose(e_dot, 0.0, atol=1e-12)


def test_joint_and_sigma_tasks(model):
    rng = np.random.default_rng(9)
    x = random_state(model, rng)
    ev = model.evaluate(x)
    qr, qrd, qrdd = rng.normal(size=(3, 8))
    tt = JointsTask(8).terms(x, ev, FilterOutput(qr, qrd, qrdd))
    np.testing.assert_array_equal(tt.e, x[7:15] - qr)
    np.testing.assert_array_equal(tt.e_dot, x[21:] - qrd)
    np.testing.assert_array_equal(tt.J, joint_jacobian(8))
    np.testing.assert_array_equal(tt.h, -qrdd)
    st = SigmaTask(8).terms(x, ev, FilterOutput(np.array([0.1]), np.array([0.01]),
                                                np.array([0.002])))
    assert st.J.shape == (1, 14)
    assert st.e[0] == ev.sigma - 0.1
    assert st.e_dot[0] == float(ev.J_sigma @ x[15:]) - 0.01
    assert st.h[0] == float(ev.J_sigma_dot @ x[15:]) - 0.002
