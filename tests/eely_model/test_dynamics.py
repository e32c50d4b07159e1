"""Dynamics: mass matrix, energy and momentum balances, cross-check with pinocchio."""

from __future__ import annotations

import numpy as np
import pytest

from eely_model import EelyModel, load_model, load_parameters
from tests.conftest import U_SHAPE, random_state, simulate


def test_mass_matrix_is_symmetric_positive_definite(model):
    rng = np.random.default_rng(21)
    for _ in range(50):
        m = model.mass_matrix(rng.uniform(-np.pi, np.pi, model.n_joints))
        np.testing.assert_allclose(m, m.T, atol=1e-12)
        assert np.linalg.eigvalsh(m).min() > 1e-6


THREE_LINKS = """
environment: {rho: 1000.0, gravity: 9.81}
hydrodynamics: {C_a: 1.0, C_dx: 0.0, C_dphi: 0.0, C_dc: 0.0, C_dl: 0.0,
                alpha: 0.2, beta: 0.1, gamma: 0.1}
links:
  - {name: a, length: 0.5, radius: 0.1, mass: 15.70796}
  - {name: b, length: 0.3, radius: 0.1, mass: 9.42478}
  - {name: c, length: 0.4, radius: 0.1, mass: 12.56637}
joints:
  - {name: j1, axis: [0.0, 0.6, 0.8]}
  - {name: j2, axis: x}
thrusters:
  - {name: t1, link: 1, position: [0.2, 0.0, 0.05], direction: [1.0, 0.0, 0.0]}
  - {name: t2, link: 3, position: [0.1, 0.0, 0.0], direction: [0.0, 1.0, 1.0]}
"""


def _crba_against_jacobian_sum(model, rng, rounds):
    from eely_model.dynamics import mass_matrix_crba, mass_matrix_from_jacobians
    from eely_model.kinematics import chain_placements

    km = model.kernel
    for _ in range(rounds):
        q = rng.uniform(-np.pi, np.pi, model.n_joints)
        jac = model.link_jacobians(q)
        _, _, r_joint = chain_placements(q, km.axes, km.lengths)
        crba = mass_matrix_crba(km, r_joint, jac)
        summed = mass_matrix_from_jacobians(km, jac)
        assert np.array_equal(crba, crba.T)                    # exactly symmetric
        np.testing.assert_allclose(crba, summed, rtol=0, atol=1e-13 * np.abs(summed).max())
        np.testing.assert_array_equal(model.mass_matrix(q), crba)


def test_composite_rigid_body_mass_matrix_equals_the_jacobian_sum(model, tmp_path):
    """CRBA (the one the dynamics use) against ``sum J_i^T M_i J_i``, to round-off.

    Also on a 3-link chain with an oblique joint axis and an off-axis centre of gravity,
    where every block of the composite-inertia transform is non-zero.
    """
    from eely_model import load_model

    _crba_against_jacobian_sum(model, np.random.default_rng(23), 50)
    path = tmp_path / "three.yaml"             # link b's centre of gravity off the axis
    path.write_text(THREE_LINKS.replace(
        "mass: 9.42478}", "mass: 9.42478, center_of_gravity: [0.1, 0.02, -0.03]}"))
    three = load_model(path)
    coupling = three.kernel.mass[1][3:, :3]                     # m S(r_g) + M_A's block
    assert np.all(np.abs(coupling[~np.eye(3, dtype=bool)]) > 1e-3)
    _crba_against_jacobian_sum(three, np.random.default_rng(24), 50)


def test_kinetic_energy_equals_link_sum(model):
    rng = np.random.default_rng(22)
    for _ in range(20):
        x = random_state(model, rng)
        q, zeta = x[7:15], x[15:]
        nu = model.link_twists(q, zeta)
        link_sum = sum(0.5 * nu[i] @ model.kernel.mass[i] @ nu[i] for i in range(model.n_links))
        assert model.kinetic_energy(x) == pytest.approx(link_sum, rel=1e-12)


def test_mass_matrix_equals_unit_acceleration_inverse_dynamics():
    """Column k of M is the inverse dynamics (pinocchio RNEA) of zeta_dot = e_k from rest."""
    import pinocchio as pin

    from eely_model.crosscheck import pinocchio_chain, pinocchio_configuration

    params = load_parameters().with_environment(rho=0.0, gravity=0.0)
    model = EelyModel(params)
    pm, pd = pinocchio_chain(params)
    rng = np.random.default_rng(23)
    x = random_state(model, rng, speed=0.0)
    q, v = pinocchio_configuration(x, model.n_joints)
    m = model.mass_matrix(x[7:15])
    for k in range(model.n_zeta):
        column = pin.rnea(pm, pd, q, v, np.eye(model.n_zeta)[k])
        np.testing.assert_allclose(m[:, k], column, atol=1e-10)
    # and forward dynamics inverts M: tau = M e_k gives zeta_dot = e_k
    b = model.actuation_matrix(x[7:15])
    u = np.linalg.lstsq(b, m[:, 3], rcond=None)[0]
    np.testing.assert_allclose(model.forward_dynamics(x, u), np.eye(model.n_zeta)[3], atol=1e-9)


def test_rigid_chain_matches_pinocchio_in_vacuum():
    import pinocchio as pin

    from eely_model.crosscheck import pinocchio_chain, pinocchio_configuration

    params = load_parameters().with_environment(rho=0.0)
    model = EelyModel(params)
    pm, pd = pinocchio_chain(params)
    rng = np.random.default_rng(24)
    for _ in range(10):
        x = random_state(model, rng, speed=1.0)
        q, v = pinocchio_configuration(x, model.n_joints)
        m_pin = pin.crba(pm, pd, q)
        m_pin = np.triu(m_pin) + np.triu(m_pin, 1).T
        m, c, d, g = model.dynamics(x)
        np.testing.assert_allclose(m, m_pin, atol=1e-10)
        np.testing.assert_allclose(c + g, pin.nonLinearEffects(pm, pd, q, v), atol=1e-9)
        np.testing.assert_allclose(g, pin.computeGeneralizedGravity(pm, pd, q), atol=1e-10)
        assert np.all(d == 0.0)


def test_kinetic_energy_is_conserved_without_damping(conservative_model):
    model = conservative_model
    rng = np.random.default_rng(25)
    x0 = random_state(model, rng, speed=0.3)
    traj = simulate(model, x0, np.zeros(model.n_inputs), 0.002, 5000)  # 10 s
    energy = np.array([model.kinetic_energy(x) for x in traj[::50]])
    assert np.abs(energy - energy[0]).max() <= 1e-6 * energy[0]
    # and the motion really is a motion: joints and base move
    assert np.abs(traj[-1, 7:15] - traj[0, 7:15]).max() > 0.05


def test_restoring_wrench_vanishes_for_the_neutral_vehicle(model):
    rng = np.random.default_rng(26)
    for _ in range(10):
        _, _, _, g = model.dynamics(random_state(model, rng))
        # masses are rho pi r^2 l to 1e-9 kg: W - B below 1e-7 N per link
        assert np.abs(g).max() < 1e-6


def test_damping_never_increases_energy(model):
    rng = np.random.default_rng(27)
    x0 = random_state(model, rng, speed=0.5)
    traj = simulate(model, x0, np.zeros(model.n_inputs), 0.002, 2500)
    energy = np.array([model.kinetic_energy(x) for x in traj])
    assert np.all(np.diff(energy) <= 1e-12 * energy[0])
    assert energy[-1] < 0.9 * energy[0]
    # the dissipated power is non-negative at every sampled state
    for x in traj[::100]:
        _, _, d, _ = model.dynamics(x)
        assert x[15:] @ d >= 0.0


def test_potential_energy_closes_the_balance_when_buoyancy_differs():
    params = load_parameters().with_hydrodynamics(C_dx=0.0, C_dphi=0.0, C_dc=0.0, C_dl=0.0)
    params = params.with_environment(buoyancy_ratio=0.97)
    # a lowered centre of gravity on the middle link adds a righting moment
    from dataclasses import replace

    links = list(params.links)
    links[4] = replace(links[4], center_of_gravity=(0.4, 0.0, 0.02))
    model = EelyModel(replace(params, links=tuple(links)))
    rng = np.random.default_rng(28)
    x0 = random_state(model, rng, speed=0.3)
    _, _, _, g = model.dynamics(x0)
    assert np.abs(g).max() > 1.0
    traj = simulate(model, x0, np.zeros(model.n_inputs), 0.002, 2500)
    kinetic = np.array([model.kinetic_energy(x) for x in traj[::25]])
    total = kinetic + np.array([model.potential_energy(x) for x in traj[::25]])
    # the vehicle sinks: kinetic energy changes a lot, the total does not
    assert np.ptp(kinetic) > 100 * np.ptp(total)
    assert np.ptp(total) <= 1e-6 * max(kinetic.max(), 1.0)


def test_restoring_wrench_is_the_gradient_of_the_potential():
    from dataclasses import replace

    params = load_parameters().with_environment(buoyancy_ratio=0.9)
    links = list(params.links)
    links[2] = replace(links[2], center_of_buoyancy=(0.3, 0.01, -0.03))
    model = EelyModel(replace(params, links=tuple(links)))
    rng = np.random.default_rng(29)
    for _ in range(5):
        x = random_state(model, rng)
        _, _, _, g = model.dynamics(x)
        zeta = x[15:]
        eps = 1e-6
        xdot = model.rhs(0.0, x, np.zeros(model.n_inputs))
        u_p = model.potential_energy(x + eps * xdot)
        u_m = model.potential_energy(x - eps * xdot)
        assert (u_p - u_m) / (2 * eps) == pytest.approx(zeta @ g, rel=1e-6, abs=1e-8)


def test_vacuum_chain_conserves_momentum():
    params = load_parameters().with_environment(rho=0.0, gravity=0.0)
    model = EelyModel(params)
    rng = np.random.default_rng(30)
    x0 = random_state(model, rng, speed=0.5)
    # internal joint torques only: momentum must still be conserved
    u = np.zeros(model.n_inputs)
    u[model.n_thrusters:] = rng.normal(size=model.n_joints)
    h0 = model.momentum(x0)
    drift = []
    for step in (0.002, 0.001):
        traj = simulate(model, x0, u, step, int(round(2.0 / step)))
        drift.append(np.abs(np.array([model.momentum(x) for x in traj[::100]]) - h0).max())
    scale = np.abs(h0).max()
    # conserved up to the integrator's O(h^3) error, which vanishes as h -> 0
    assert drift[0] <= 1e-5 * scale
    assert drift[0] / drift[1] > 6.0


def test_vehicle_drifts_with_a_uniform_current():
    from eely_model import ConstantCurrent

    base = load_parameters()
    model = EelyModel(base, current=ConstantCurrent((0.3, -0.2, 0.1)))
    t_b, p_b = model.base_pose_from_head(U_SHAPE, np.zeros(3), np.array([1.0, 0, 0, 0]))
    from eely_model.lie import quat_to_rot

    v_b = quat_to_rot(p_b).T @ np.array([0.3, -0.2, 0.1])
    x = model.make_state(t_b, p_b, U_SHAPE, np.concatenate([v_b, np.zeros(3)]))
    _, _, d, _ = model.dynamics(x)
    assert np.abs(d).max() < 1e-12
    # zero up to the residual W - B of masses rounded to 1e-9 kg
    np.testing.assert_allclose(model.forward_dynamics(x, np.zeros(model.n_inputs)), 0.0,
                               atol=1e-8)
    # at rest in the same current the vehicle is pushed downstream
    x_rest = model.make_state(t_b, p_b, U_SHAPE)
    xdot = model.rhs(0.0, x_rest, np.zeros(model.n_inputs))
    accel_inertial = quat_to_rot(p_b) @ xdot[15:18]
    assert accel_inertial @ np.array([0.3, -0.2, 0.1]) > 0.0


def test_time_varying_current_is_sampled_at_stage_times():
    from eely_model.integrators import bogacki_shampine_step

    def current(t: float) -> tuple[np.ndarray, np.ndarray]:
        return np.array([0.2 * np.sin(t), 0.1, 0.0]), np.array([0.2 * np.cos(t), 0.0, 0.0])

    model = EelyModel(load_parameters(), current=current)
    rng = np.random.default_rng(31)
    x = random_state(model, rng)
    u = rng.normal(size=model.n_inputs)
    fused = model.step(1.3, x, u, 0.01)
    generic = bogacki_shampine_step(lambda t, y: model.rhs(t, y, u), 1.3, x, 0.01)
    generic[3:7] /= np.linalg.norm(generic[3:7])
    np.testing.assert_allclose(fused, generic, atol=1e-13)


def test_parametric_model_with_three_links(tmp_path):
    path = tmp_path / "three.yaml"
    path.write_text(THREE_LINKS)
    from eely_model import load_model

    model = load_model(path)
    assert (model.n_links, model.n_joints, model.n_thrusters, model.n_state) == (3, 2, 2, 17)
    assert model.actuation_matrix(np.zeros(2)).shape == (8, 4)
    rng = np.random.default_rng(32)
    x0 = random_state(model, rng)
    traj = simulate(model, x0, np.zeros(model.n_inputs), 0.002, 1000)
    # masses rounded to 1e-5 kg: not quite neutral, so the balance includes U
    energy = np.array([model.kinetic_energy(x) + model.potential_energy(x) for x in traj[::100]])
    assert np.abs(energy - energy[0]).max() <= 1e-6 * model.kinetic_energy(x0)


def _dense_sum(row: np.ndarray, x: np.ndarray) -> float:
    """``sum_c row_c x_c`` from +0 in order, one rounding per operation (not ``sum()``,
    which compensates from Python 3.12)."""
    s = 0.0
    for c in range(row.shape[0]):
        s = s + float(row[c]) * float(x[c])
    return s


def test_sparse_six_by_six_products_are_the_dense_sums_bit_for_bit():
    """mat6_vec_pair and the linear damping skip a matrix's zero entries: against the dense
    sums in plain Python (IEEE doubles, the same order), byte for byte, for the links'
    inertias, added masses and damping, with zeros, -0.0 and tiny values in the vectors."""
    from eely_model.dynamics import mat6_vec_pair
    from eely_model.hydrodynamics import add_link_damping

    km = load_model().kernel
    rng = np.random.default_rng(5)
    zeros = np.zeros_like(km.drag_surge)
    for trial in range(200):
        x = rng.normal(size=6) * 10.0 ** rng.integers(-300, 3, size=6)
        y = rng.normal(size=6)
        x[rng.integers(0, 6)] = 0.0
        y[rng.integers(0, 6)] = -0.0
        for mats in (km.mass, km.mass_added, km.damping_linear):
            i = trial % mats.shape[0]
            m = mats[i]
            mx, my = np.empty(6), np.empty(6)
            mat6_vec_pair(m, x, y, mx, my)
            want_x = [_dense_sum(m[r], x) for r in range(6)]
            want_y = [_dense_sum(m[r], y) for r in range(6)]
            assert mx.tobytes() == np.array(want_x).tobytes()
            assert my.tobytes() == np.array(want_y).tobytes()
        out = np.zeros(6)          # the damping's linear part alone: drag terms all zero
        add_link_damping(trial % 9, x, km.damping_linear, zeros, zeros, np.zeros(9),
                         km.quad_x, km.quad_w, out)
        d = km.damping_linear[trial % 9]
        want = [0.0 + _dense_sum(d[a], x) for a in range(6)]
        assert out.tobytes() == np.array(want).tobytes()
    assert np.count_nonzero(km.mass[0]) < 36 and np.count_nonzero(km.mass_added[0]) < 36
