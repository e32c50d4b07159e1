"""Piecewise-constant set-point schedules (SPEC 7)."""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from typing import Any

import numpy as np

from eely_reference.errors import ReferenceError


class SetpointSchedule:
    """Set-point ``r(t)``: ``initial`` before the first switch, then the latest entry.

    Parameters
    ----------
    initial : (n,) value before the first switch time.
    switches : sequence of ``(t_k [s], value_k (n,))`` with strictly increasing ``t_k >= 0``;
        ``r(t) = value_k`` for ``t_k <= t < t_{k+1}``.
    field : name used in error messages (e.g. ``tasks[1].setpoints``).
    """

    def __init__(self, initial: np.ndarray, switches: Sequence[tuple[float, Any]],
                 field: str = "setpoints") -> None:
        self.initial = np.asarray(initial, dtype=float).reshape(-1).copy()
        n = self.initial.size
        times: list[float] = []
        values: list[np.ndarray] = []
        for k, (t_k, v_k) in enumerate(switches):
            v = np.asarray(v_k, dtype=float).reshape(-1)
            if v.size != n or not np.all(np.isfinite(v)):
                raise ReferenceError(f"{field}[{k}].value",
                                     f"expected {n} finite values, got {list(v)}")
            if not (np.isfinite(t_k) and t_k >= 0.0):
                raise ReferenceError(f"{field}[{k}].t", f"must be in [0, inf) s, got {t_k}")
            if times and t_k <= times[-1]:
                raise ReferenceError(f"{field}[{k}].t",
                                     f"switch times must increase strictly, got {t_k} "
                                     f"after {times[-1]}")
            times.append(float(t_k))
            values.append(v.copy())
        self.times = tuple(times)      # for bisect, cheaper per lookup than np.searchsorted
        self.values = values
        self._table = np.vstack([self.initial, *values])    # row k: r after k switches
        self._times = np.array(times, dtype=float)

    @property
    def size(self) -> int:
        """Dimension n of the set-point."""
        return int(self.initial.size)

    def __call__(self, t: float) -> np.ndarray:
        """``r(t)`` (n,) at time ``t`` [s]."""
        k = bisect.bisect_right(self.times, t)        # = np.searchsorted(times, t, "right")
        return self.initial if k == 0 else self.values[k - 1]

    def at(self, times: np.ndarray) -> np.ndarray:
        """``r(t)`` at each of ``times`` [s], (N, n): row k equal to ``self(times[k])``."""
        k = np.searchsorted(self._times, np.asarray(times, dtype=float), side="right")
        return self._table[k]
