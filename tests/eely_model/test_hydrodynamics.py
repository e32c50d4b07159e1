"""Per-link hydrodynamics: formulas, quadrature convergence, dissipation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

from eely_model import EelyModel, load_parameters
from eely_model.hydrodynamics import added_mass, link_damping, rigid_body_inertia


def _damping(model: EelyModel, i: int, nu_r: np.ndarray) -> np.ndarray:
    km = model.kernel
    return link_damping(i, np.ascontiguousarray(nu_r), km.damping_linear, km.drag_surge,
                        km.drag_roll, km.drag_cross, km.quad_x, km.quad_w)


def _cross_flow_integrand(x: float, v: float, w: float, q: float, r: float, k: int) -> float:
    """U_c(x) times the k-th cross-flow factor of d_N2, d_N3, d_N5, d_N6 (model-notes.md)."""
    u_c = float(np.hypot(v + x * r, w - x * q))
    return u_c * (v + x * r, w - x * q, -x * w + x * x * q, x * v + x * x * r)[k]


def test_link_mass_matrices_are_symmetric_positive_definite(model):
    for link in model.params.links:
        m_rb = rigid_body_inertia(link)
        m_a = added_mass(link, model.params.environment.rho)
        np.testing.assert_allclose(m_rb, m_rb.T)
        np.testing.assert_allclose(m_a, m_a.T)
        assert np.linalg.eigvalsh(m_rb).min() > 0.0
        assert np.linalg.eigvalsh(m_a).min() >= -1e-12  # roll and surge-only rows: PSD
        assert m_a[3, 3] == 0.0


def test_rigid_body_inertia_is_the_solid_cylinder_about_its_end(model):
    link = model.params.links[4]
    m, r, length = link.mass, link.radius, link.length
    m_rb = rigid_body_inertia(link)
    np.testing.assert_allclose(np.diag(m_rb[3:, 3:]),
                               m * np.array([r**2 / 2, r**2 / 4 + length**2 / 3,
                                             r**2 / 4 + length**2 / 3]))
    assert m_rb[1, 5] == pytest.approx(m * length / 2)


def test_cross_flow_integral_matches_adaptive_quadrature(model):
    """Gauss-Legendre with the file's node count against scipy's adaptive quad."""
    rng = np.random.default_rng(81)
    params = model.params
    for _ in range(20):
        i = int(rng.integers(model.n_links))
        link = params.links[i]
        nu = rng.normal(size=6)
        v, w, q, r = nu[1], nu[2], nu[4], nu[5]
        c = params.environment.rho * link.radius * link.hydrodynamics.C_dc

        ref = np.array([quad(_cross_flow_integrand, 0, link.length, args=(v, w, q, r, k),
                             limit=200)[0] for k in range(4)]) * c
        linear = model.kernel.damping_linear[i] @ nu
        got = _damping(model, i, nu) - linear
        np.testing.assert_allclose(got[[1, 2, 4, 5]], ref, rtol=2e-3, atol=1e-6 * c)


def test_quadrature_node_count_is_converged():
    """8 nodes agree with 64 nodes to 0.2 % over random link twists."""
    from eely_model.arrays import build_kernel_model

    params = load_parameters()
    k8 = build_kernel_model(params, 8)
    k64 = build_kernel_model(params, 64)
    rng = np.random.default_rng(82)
    worst = 0.0
    for _ in range(200):
        i = int(rng.integers(params.n_links))
        nu = rng.normal(size=6)
        a = link_damping(i, nu, k8.damping_linear, k8.drag_surge, k8.drag_roll, k8.drag_cross,
                         k8.quad_x, k8.quad_w)
        b = link_damping(i, nu, k64.damping_linear, k64.drag_surge, k64.drag_roll,
                         k64.drag_cross, k64.quad_x, k64.quad_w)
        worst = max(worst, float(np.abs(a - b).max() / np.abs(b).max()))
    assert worst < 2e-3


def test_damping_is_dissipative(model):
    rng = np.random.default_rng(83)
    for _ in range(200):
        i = int(rng.integers(model.n_links))
        nu = rng.normal(size=6) * rng.uniform(0.01, 3.0)
        assert nu @ _damping(model, i, nu) >= 0.0


def test_surge_and_roll_drag_formulas(model):
    link = model.params.links[0]
    rho = model.params.environment.rho
    h = link.hydrodynamics
    u = 0.7
    nu = np.array([u, 0, 0, 0, 0, 0])
    k_l = rho * link.radius * link.length * h.C_dl
    expected = k_l * h.beta * u + 0.5 * rho * np.pi * link.radius**2 * h.C_dx * u * abs(u)
    assert _damping(model, 0, nu)[0] == pytest.approx(expected, rel=1e-12)
    p = -1.3
    nu = np.array([0, 0, 0, p, 0, 0])
    expected = (k_l * h.gamma * link.radius**2 * p
                + 0.5 * rho * np.pi * link.length * link.radius**4 * h.C_dphi * p * abs(p))
    assert _damping(model, 0, nu)[3] == pytest.approx(expected, rel=1e-12)
