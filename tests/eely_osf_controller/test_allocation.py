"""Allocation (SPEC 1, 12): DLS, adaptive damping, constrained with priorities."""

import math

import numpy as np
import pytest
from scipy.optimize import linprog

from eely_model import ConstantCurrent, load_model
from eely_model.actuation import (
    adaptive_damping,
    adaptive_least_squares,
    damped_least_squares,
    smallest_singular_value,
)
from eely_model.scenario import SHAPES, AllocationOptions
from eely_osf_controller.allocation import (
    STATUS_EXCEEDS,
    STATUS_INSIDE,
    STATUS_REDISTRIBUTED,
    STATUS_SCALED,
    Allocator,
    _null_space,
    consistent_force_map,
)
from eely_osf_controller.errors import ControllerError

LAM = 0.0071


@pytest.fixture(scope="module")
def model():
    return load_model(current=ConstantCurrent())


def _evaluation(model, deg):
    x = model.make_state(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.radians(deg))
    return model.evaluate(x, 0.0, rates=False)


@pytest.fixture(scope="module")
def b_u(model):
    return _evaluation(model, SHAPES["U"]).B


def _allocator(model, method="constrained", damping="fixed", failed=()):
    return Allocator.from_parameters(AllocationOptions(method, damping, failed=failed),
                                     model.params)


def _inside(al, u):
    return np.all(u >= al.lower - 1e-9) and np.all(u <= al.upper + 1e-9)


# ------------------------------------------------------------------ damping kernels

def test_smallest_singular_value_matches_the_svd():
    rng = np.random.default_rng(3)
    for _ in range(20):
        u, _, vt = np.linalg.svd(rng.standard_normal((14, 15)))
        s = np.sort(rng.uniform(0.3, 4.0, 14))[::-1]
        s[-1] = rng.uniform(0.0, 0.1)
        b = (u * s) @ vt[:14]
        est = smallest_singular_value(b)
        assert est >= s[-1] - 1e-12                    # a Rayleigh quotient: never below
        assert est == pytest.approx(s[-1], rel=1e-6, abs=1e-9)


def test_adaptive_damping_is_zero_above_the_threshold_and_rises_smoothly():
    eps = 0.05
    assert adaptive_damping(0.06, LAM, eps) == 0.0
    assert adaptive_damping(eps, LAM, eps) == 0.0
    assert adaptive_damping(0.0, LAM, eps) == LAM
    s = np.linspace(0.0, 2 * eps, 2001)
    lam2 = np.array([adaptive_damping(v, LAM, eps) ** 2 for v in s])
    assert np.all(np.diff(lam2) <= 1e-18)                # falls monotonically to zero
    assert np.max(np.abs(np.diff(lam2))) <= 2 * LAM ** 2 / eps * (s[1] - s[0]) * 1.01


def test_adaptive_least_squares_is_exact_away_from_singularities(model, b_u):
    tau = np.random.default_rng(4).standard_normal(14)
    u = adaptive_least_squares(b_u, tau, LAM, 0.05)      # s_min(B) = 0.12 at U
    assert np.max(np.abs(b_u @ u - tau)) <= 1e-10
    dls = damped_least_squares(b_u, tau, LAM)
    assert np.max(np.abs(b_u @ dls - tau)) > 1e-4       # the fixed damping leaks


def test_adaptive_least_squares_stays_bounded_at_the_i_shape(model):
    b = _evaluation(model, SHAPES["I"]).B
    assert smallest_singular_value(b) < 1e-6
    tau = np.random.default_rng(5).standard_normal(14)
    u = adaptive_least_squares(b, tau, LAM, 0.05)
    assert np.all(np.isfinite(u))
    assert np.linalg.norm(u) <= np.linalg.norm(tau) / (2 * LAM) * (1 + 1e-9)  # s/(s^2+l^2)


def test_adaptive_allocation_keeps_the_top_task_exact_at_the_i_shape(model):
    """The damping's residual leaves the highest-priority task's dynamics alone."""
    ev = _evaluation(model, SHAPES["I"])
    jac = np.zeros((8, 14))
    jac[:, 6:] = np.eye(8)                               # the joint task
    fmap = consistent_force_map(ev.M, jac)
    assert np.allclose(fmap, np.linalg.solve(jac @ np.linalg.solve(ev.M, jac.T),
                                             jac @ np.linalg.inv(ev.M)), atol=1e-10)
    tau = np.random.default_rng(6).standard_normal(14)
    plain = _allocator(model, "dls", "fixed").allocate(ev.B, tau)
    kept = _allocator(model, "dls", "adaptive").allocate(ev.B, tau, force_map=fmap)
    assert np.max(np.abs(fmap @ (ev.B @ plain.u - tau))) > 1e-4
    assert np.max(np.abs(fmap @ (ev.B @ kept.u - tau))) <= 1e-9
    assert np.all(np.isfinite(kept.u))


# ------------------------------------------------------------------ constrained

def test_the_null_space_matches_the_svd(model, b_u):
    """The projector-based null space of a full-rank B against numpy's SVD (and the SVD
    fallback at the I-shape, where B loses rank)."""
    from eely_osf_controller.allocation import null_space_of_full_rank
    n = null_space_of_full_rank(b_u)
    v = np.linalg.svd(b_u)[2][-1]
    assert n.shape == (15, 1) and abs(abs(float(n[:, 0] @ v)) - 1.0) <= 1e-12
    assert np.max(np.abs(b_u @ n)) <= 1e-12
    b_i = _evaluation(model, SHAPES["I"]).B
    assert null_space_of_full_rank(b_i).shape == (15, 0)
    n_i = _null_space(b_i)
    assert n_i.shape == (15, 2) and np.max(np.abs(b_i @ n_i)) <= 1e-9
    assert np.allclose(n_i.T @ n_i, np.eye(2), atol=1e-12)


def test_equals_dls_where_dls_is_feasible(model, b_u):
    al = _allocator(model)
    rng = np.random.default_rng(7)
    for _ in range(20):
        tau = rng.standard_normal(14)
        r = al.allocate(b_u, tau)
        assert r.status == STATUS_INSIDE and r.scale == 1.0
        assert np.array_equal(r.u, damped_least_squares(b_u, tau, LAM))


def _max_scale_lp(b, u1, lo, hi):
    """Independent answer: the largest alpha with alpha u1 + N v inside the bounds (HiGHS)."""
    null = _null_space(b)
    k = null.shape[1]
    c = np.zeros(1 + k)
    c[0] = -1.0
    a = np.column_stack([u1, null])
    res = linprog(c, A_ub=np.vstack([a, -a]), b_ub=np.concatenate([hi, -lo]),
                  bounds=[(0.0, 1.0)] + [(None, None)] * k, method="highs")
    assert res.status == 0
    return float(res.x[0])


def test_scaled_request_keeps_its_direction_and_is_the_largest_feasible(model, b_u):
    """Seeded random requests beyond the limits: bounds hold, B u = alpha B u_dls (the
    direction kept), alpha is the LP optimum, and the effort is minimal on the null line
    (complementary slackness / stationarity of the 1-D effort problem)."""
    al = _allocator(model)
    rng = np.random.default_rng(8)
    null = _null_space(b_u)
    assert null.shape == (15, 1)
    n_scaled = 0
    for _ in range(40):
        tau = rng.standard_normal(14) * rng.uniform(20, 200)
        r = al.allocate(b_u, tau)
        u1 = damped_least_squares(b_u, tau, LAM)
        assert _inside(al, r.u)
        # direction: B u is alpha B u1 with one alpha, which is the LP's optimum
        alpha = float(np.dot(b_u @ r.u, b_u @ u1) / np.dot(b_u @ u1, b_u @ u1))
        assert np.linalg.norm(b_u @ r.u - alpha * (b_u @ u1)) <= 1e-8 * np.linalg.norm(
            b_u @ u1)
        assert alpha == pytest.approx(_max_scale_lp(b_u, u1, al.lower, al.upper), abs=1e-7)
        assert r.scale == pytest.approx(alpha, abs=1e-7)
        if r.status == STATUS_SCALED:
            n_scaled += 1
            assert r.saturated >= 1                       # a bound is what stops it
        # effort: with alpha fixed, u = alpha u1 + n v; v minimises ||u||^2 on its interval
        v = float(null[:, 0] @ (r.u - alpha * u1))
        base = alpha * u1
        n = null[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            lo_v = np.where(n > 0, (al.lower - base) / n, (al.upper - base) / n)
            hi_v = np.where(n > 0, (al.upper - base) / n, (al.lower - base) / n)
        lo_v, hi_v = np.max(lo_v[np.abs(n) > 1e-12]), np.min(hi_v[np.abs(n) > 1e-12])
        grad = float(n @ (base + v * n))                  # d/dv ||u||^2 / 2
        assert lo_v - 1e-7 <= v <= hi_v + 1e-7
        if hi_v - lo_v <= 1e-6:                          # the largest alpha pins v
            continue
        if lo_v + 1e-7 < v < hi_v - 1e-7:
            assert abs(grad) <= 1e-5 * (1 + np.linalg.norm(base))
        elif v >= hi_v - 1e-7:
            assert grad <= 1e-5 * (1 + np.linalg.norm(base))
        else:
            assert grad >= -1e-5 * (1 + np.linalg.norm(base))
    assert n_scaled >= 30


def test_the_null_space_redistributes_before_anything_is_scaled(model, b_u):
    """Requests whose DLS answer leaves the limits but that another command within them
    meets exactly (it differs along B's null space): met whole, status redistributed."""
    al = _allocator(model)
    n = _null_space(b_u)[:, 0]
    rng = np.random.default_rng(11)
    met = 0
    for _ in range(1000):
        u_in = rng.uniform(0.99 * al.lower, 0.99 * al.upper)  # feasible, tau = B u_in
        tau = b_u @ u_in
        r0 = damped_least_squares(b_u, tau, LAM)
        if _inside(al, r0):
            continue
        r = al.allocate(b_u, tau)
        assert r.status == STATUS_REDISTRIBUTED and r.scale == 1.0 and _inside(al, r.u)
        assert np.max(np.abs(b_u @ r.u - b_u @ r0)) <= 1e-9 * np.linalg.norm(tau)
        assert abs(abs(float(n @ (r.u - r0))) - np.linalg.norm(r.u - r0)) <= 1e-9 * (
            1 + np.linalg.norm(r.u))                     # moved along the null space only
        met += 1
    assert met >= 20


def test_the_higher_task_keeps_its_torque_when_that_alone_is_feasible(model, b_u):
    al = _allocator(model)
    rng = np.random.default_rng(9)
    for _ in range(20):
        tau1 = rng.standard_normal(14)                  # feasible alone
        tau2 = rng.standard_normal(14) * 300.0          # far beyond the limits
        assert _inside(al, damped_least_squares(b_u, tau1, LAM))
        r = al.allocate(b_u, tau1 + tau2, np.array([tau1, tau2]))
        assert r.status == STATUS_SCALED and _inside(al, r.u)
        w1, w2 = (b_u @ damped_least_squares(b_u, t, LAM) for t in (tau1, tau2))
        alpha2 = float(np.dot(b_u @ r.u - w1, w2) / np.dot(w2, w2))
        assert 0.0 <= alpha2 < 1.0 and r.scale == pytest.approx(alpha2, abs=1e-7)
        assert np.linalg.norm(b_u @ r.u - w1 - alpha2 * w2) <= 1e-8 * np.linalg.norm(w2)


def test_a_failed_thruster_gets_zero(model, b_u):
    al = _allocator(model, failed=("thruster3",))
    rng = np.random.default_rng(10)
    statuses = set()
    for scale in (1.0, 1.0, 200.0, 200.0):
        tau = rng.standard_normal(14) * scale
        r = al.allocate(b_u, tau)
        statuses.add(r.status)
        assert r.u[2] == 0.0 and _inside(al, r.u)
        b = b_u.copy()
        b[:, 2] = 0.0
        if r.status == STATUS_INSIDE:                    # the other 14 do the work
            assert np.allclose(r.u, damped_least_squares(b, tau, LAM), atol=1e-12)
    assert {STATUS_INSIDE, STATUS_SCALED} <= statuses


def test_dls_reports_what_the_limits_would_cut(model, b_u):
    al = _allocator(model, "dls")
    small = al.allocate(b_u, np.full(14, 0.1))
    big = al.allocate(b_u, np.full(14, 500.0))
    assert small.status == STATUS_INSIDE and small.saturated == 0
    assert big.status == STATUS_EXCEEDS and big.saturated >= 1
    assert big.residual == pytest.approx(np.linalg.norm(b_u @ big.u - np.full(14, 500.0)))


def test_an_infeasible_request_still_gives_a_finite_command_within_the_bounds(model):
    al = _allocator(model, "constrained", "adaptive")
    b = _evaluation(model, SHAPES["I"]).B
    for tau in (np.full(14, 1e4), np.array([0, 0, 0, 1e3, 0, 0] + [0] * 8, float)):
        r = al.allocate(b, tau)
        assert np.all(np.isfinite(r.u)) and _inside(al, r.u) and math.isfinite(r.residual)


def test_bad_options_name_the_field(model):
    with pytest.raises(ControllerError, match="allocation.failed"):
        _allocator(model, failed=("thruster9",))
