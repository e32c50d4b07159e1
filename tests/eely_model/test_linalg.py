"""The small compiled checks and products of eely_model.linalg against numpy's."""

import numpy as np
import pytest

from eely_model.jit import check_kernel_cache
from eely_model.linalg import all_finite, all_within, dot, matvec


@pytest.fixture(scope="module", autouse=True)
def _fresh_kernels():
    check_kernel_cache()


@pytest.mark.parametrize("n", [1, 8, 14, 33, 100])
def test_dot_gives_numpys_bits(n):
    """The closed loop's rates (J_sigma zeta, the supervisor's sigma_dot) moved from numpy
    into kernels: the same BLAS ddot, so the same bits, at the loop's sizes and beyond."""
    rng = np.random.default_rng(n)
    for _ in range(2000):
        a = rng.standard_normal(n) * rng.uniform(1e-3, 1e3)
        b = rng.standard_normal(n)
        want = float(a @ b)
        got = dot(a, b)
        assert got == want or (np.isnan(got) and np.isnan(want))
        assert float(np.dot(a, b)) == want
    assert dot(np.zeros(n), -np.ones(n)) == float(np.zeros(n) @ -np.ones(n))


@pytest.mark.parametrize("m", [1, 2, 6, 9, 15, 23])
def test_matvec_gives_numpys_bits(m):
    """The PID's model terms J (M^-1 (C zeta + D zeta + g)) and M_x (a - h + ...) [8.1]
    moved from numpy into the compiled step: numpy's gemv (its ddot for one row), so the
    same bits, at the controller's sizes (one task up to every task, n_z = 14) and beyond."""
    rng = np.random.default_rng(m)
    for n in (1, 8, 14, 15, 40):
        for _ in range(300):
            a = rng.standard_normal((m, n)) * rng.uniform(1e-3, 1e3)
            v = rng.standard_normal(n)
            got = matvec(a, v)
            assert got.shape == (m,)
            assert np.array_equal(got, a @ v)


def test_dot_refuses_arrays_of_different_lengths():
    with pytest.raises(ValueError):
        dot(np.ones(3), np.ones(4))


@pytest.mark.parametrize("seed", range(5))
def test_all_within_is_numpys_comparison(seed):
    rng = np.random.default_rng(seed)
    bound = rng.uniform(0.5, 2.0, 40)
    for _ in range(500):
        a = rng.standard_normal(40) * rng.choice([0.1, 1.0, 3.0])
        if rng.random() < 0.2:
            a[rng.integers(40)] = rng.choice([np.nan, np.inf, -np.inf])
        assert all_within(a, bound) == bool((np.abs(a) <= bound).all())


def test_all_within_edges():
    bound = np.array([1.0, np.inf, 2.0])
    assert all_within(np.array([-1.0, 1e308, 2.0]), bound)          # bounds are inclusive
    assert not all_within(np.array([np.nan, 0.0, 0.0]), bound)      # NaN is never within
    assert all_within(np.array([0.0, np.inf, 0.0]), bound)          # |inf| <= inf, as numpy
    assert not all_within(np.array([0.0, 0.0, -2.5]), bound)
    assert not all_within(np.zeros(2), bound)                       # lengths differ
    assert all_within(np.zeros(0), np.zeros(0))


def test_all_finite():
    assert all_finite(np.array([0.0, -1e308, 5.0]))
    for bad in (np.nan, np.inf, -np.inf):
        assert not all_finite(np.array([0.0, bad]))


def _substitution_by_columns(low, rhs):
    """Forward then back substitution, one column at a time, in plain Python floats."""
    n, m = rhs.shape
    x = [[float(rhs[i, c]) for c in range(m)] for i in range(n)]
    for c in range(m):
        for i in range(n):
            s = x[i][c]
            for k in range(i):
                s -= float(low[i, k]) * x[k][c]
            x[i][c] = s / float(low[i, i])
        for i in range(n - 1, -1, -1):
            s = x[i][c]
            for k in range(i + 1, n):
                s -= float(low[k, i]) * x[k][c]
            x[i][c] = s / float(low[i, i])
    return np.array(x)


@pytest.mark.parametrize("n, m", [(1, 1), (6, 1), (14, 7), (14, 14), (9, 3)])
def test_the_row_wise_cholesky_solve_is_the_column_wise_one_bit_for_bit(n, m):
    """``cholesky_solve_factored`` substitutes row by row over every column at once: each
    entry sees the column-by-column operations in their order (the same bits), and solves
    ``A X = B`` (numpy's solve, to round-off)."""
    from eely_model.linalg import cholesky, cholesky_solve_factored

    rng = np.random.default_rng(10 * n + m)
    for _ in range(20):
        a = rng.standard_normal((n, n))
        spd = a @ a.T + n * np.eye(n) * rng.uniform(1e-3, 10)
        low, ratio = cholesky(spd)
        assert ratio > 0.0
        rhs = rng.standard_normal((n, m)) * rng.uniform(1e-3, 1e3)
        got = cholesky_solve_factored(low, rhs)
        np.testing.assert_array_equal(got, _substitution_by_columns(low, rhs))
        np.testing.assert_allclose(got, np.linalg.solve(spd, rhs), rtol=1e-8,
                                   atol=1e-10 * np.abs(got).max())
