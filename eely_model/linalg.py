"""Small dense linear algebra kernels (Cholesky) for the n_z x n_z systems of the model."""

from __future__ import annotations

import numpy as np

from eely_model.jit import kernel


@kernel
def cholesky(a: np.ndarray) -> tuple[np.ndarray, float]:
    """Lower Cholesky factor L (n, n) of an SPD ``a`` and its pivot ratio.

    The ratio is the smallest over the largest squared pivot ``L_jj^2`` (a cheap
    conditioning measure); it is 0 when ``a`` is not positive definite.
    """
    low = np.empty_like(a)
    ratio = cholesky_into(a, low)
    return low, ratio


@kernel
def cholesky_into(a: np.ndarray, low: np.ndarray) -> float:
    """:func:`cholesky` into ``low`` (n, n), zeroed first; returns the pivot ratio."""
    n = a.shape[0]
    for i in range(n):
        for j in range(n):
            low[i, j] = 0.0
    lo = np.inf
    hi = 0.0
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= low[j, k] * low[j, k]
        if s <= 0.0:
            return 0.0
        lo = min(lo, s)
        hi = max(hi, s)
        low[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s -= low[i, k] * low[j, k]
            low[i, j] = s / low[j, j]
    return lo / hi


@kernel
def cholesky_solve_factored(low: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve ``L L^T X = rhs`` for X (n, m) given the factor L."""
    x = rhs.copy()
    cholesky_solve_factored_into(low, x)
    return x


@kernel
def cholesky_solve_factored_into(low: np.ndarray, x: np.ndarray) -> None:
    """:func:`cholesky_solve_factored` in place: ``x`` (n, m) holds ``rhs``, then X.

    Row by row over every column at once (contiguous inner loops); each entry sees the
    operations of a column-by-column substitution in the same order, so the same bits.
    The two substitutions' loops are written out: through a helper per row they ran 3x
    slower (row views, no inlining).
    """
    n, m = x.shape
    for i in range(n):                                   # L Y = rhs
        row = x[i]
        for k in range(i):
            l_ik = low[i, k]
            prev = x[k]
            for c in range(m):
                row[c] -= l_ik * prev[c]
        d = low[i, i]
        for c in range(m):
            row[c] /= d
    for i in range(n - 1, -1, -1):                       # L^T X = Y
        row = x[i]
        for k in range(i + 1, n):
            l_ki = low[k, i]
            nxt = x[k]
            for c in range(m):
                row[c] -= l_ki * nxt[c]
        d = low[i, i]
        for c in range(m):
            row[c] /= d


@kernel
def cholesky_solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``a x = b`` (n,) for an SPD ``a``; all-NaN if ``a`` is not positive definite."""
    low, ratio = cholesky(a)
    n = b.shape[0]
    if ratio == 0.0:
        return np.full(n, np.nan)
    x = b.copy()
    for i in range(n):
        s = x[i]
        for k in range(i):
            s -= low[i, k] * x[k]
        x[i] = s / low[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= low[k, i] * x[k]
        x[i] = s / low[i, i]
    return x


@kernel
def all_finite(a: np.ndarray) -> bool:
    """Whether every entry of the 1-D ``a`` is finite (``np.isfinite(a).all()``, one loop)."""
    for v in a:
        if not np.isfinite(v):
            return False
    return True


@kernel
def all_within(a: np.ndarray, bound: np.ndarray) -> bool:
    """Whether ``|a_i| <= bound_i`` for every entry of the 1-D ``a`` (False for NaN).

    ``(np.abs(a) <= bound).all()`` in one compiled loop: the check of every step's command
    and state, in place of numpy's three calls. False when the lengths differ.
    """
    if a.shape[0] != bound.shape[0]:
        return False
    for i in range(a.shape[0]):
        if not abs(a[i]) <= bound[i]:
            return False
    return True


@kernel
def dot(a: np.ndarray, b: np.ndarray) -> float:
    """``a . b`` of two 1-D arrays: numba's ``np.dot``, the BLAS ``ddot`` numpy's calls.

    The same bits as ``float(a @ b)`` (tests compare them); one compiled call in place of
    numpy's, whose code is cold after the kernels'.
    """
    return np.dot(a, b)


@kernel
def matvec(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``a @ v`` of a C-contiguous (m, n) ``a`` and an (n,) ``v``: the BLAS numpy's calls.

    numba's ``np.dot`` calls ``dgemv`` as numpy's ``@`` does for m > 1; for one row numpy
    calls ``ddot``, which is taken here too, so the bits are ``a @ v``'s for every shape
    (tests compare them).
    """
    if a.shape[0] == 1:
        out = np.empty(1)
        out[0] = np.dot(a[0], v)
        return out
    return np.dot(a, v)
