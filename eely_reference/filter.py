"""Third-order reference filter [9.1]-[9.2] (SPEC 5), one per coordinate.

A first-order low-pass into a mass-spring-damper with quadratic damping::

    nu_dot     = omega (r - nu)
    eta_dd_d   = omega^2 (nu - eta_d) - 2 lambda omega eta_d_dot - delta |eta_d_dot| eta_d_dot

so that ``eta_dd_d + 2 lambda omega eta_d_dot + delta |eta_d_dot| eta_d_dot + omega^2 eta_d
= omega^2 nu``. The filter outputs ``eta_d``, ``eta_d_dot`` and ``eta_dd_d``, each (n,).
It is integrated with the same fixed-step Bogacki-Shampine scheme as the plant, the set-point
``r`` held constant over a step.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from eely_model.jit import kernel
from eely_reference.errors import ReferenceError


@kernel
def filter_rhs(s: np.ndarray, r: np.ndarray, omega: np.ndarray, lam: float,
               delta: float) -> np.ndarray:
    """Time derivative of the filter state ``s = [nu; eta_d; eta_d_dot]`` (3, n) [9.1]."""
    out = np.empty_like(s)
    for i in range(s.shape[1]):
        w = omega[i]
        nu, eta, eta_dot = s[0, i], s[1, i], s[2, i]
        out[0, i] = w * (r[i] - nu)
        out[1, i] = eta_dot
        out[2, i] = (w * w * (nu - eta) - 2.0 * lam * w * eta_dot
                     - delta * abs(eta_dot) * eta_dot)
    return out


@kernel
def filter_step(s: np.ndarray, r: np.ndarray, omega: np.ndarray, lam: float, delta: float,
                h: float) -> np.ndarray:
    """One Bogacki-Shampine step of the filter from t to t + h (r constant) -> (3, n)."""
    k1 = filter_rhs(s, r, omega, lam, delta)
    k2 = filter_rhs(s + 0.5 * h * k1, r, omega, lam, delta)
    k3 = filter_rhs(s + 0.75 * h * k2, r, omega, lam, delta)
    return s + h * (2.0 / 9.0 * k1 + 1.0 / 3.0 * k2 + 4.0 / 9.0 * k3)


@kernel
def filter_output_and_step(s: np.ndarray, r: np.ndarray, omega: np.ndarray, lam: float,
                           delta: float, h: float
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(eta_d, eta_d_dot, eta_dd_d)`` at ``s`` and the state one step on (one call).

    The same arithmetic as :meth:`ThirdOrderFilter.output` then
    :meth:`ThirdOrderFilter.advance`: the outputs of ``s`` (:func:`filter_rhs` with any set-point,
    only the acceleration row is used), then :func:`filter_step` toward ``r``.
    """
    d = filter_rhs(s, s[0], omega, lam, delta)
    return s[1].copy(), s[2].copy(), d[2].copy(), filter_step(s, r, omega, lam, delta, h)


@kernel
def filter_run(s: np.ndarray, r_seq: np.ndarray, omega: np.ndarray, lam: float, delta: float,
               h: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`filter_output_and_step` for ``N`` steps in one call: ``(outputs, states)``.

    ``r_seq`` (N, n) holds each step's set-point. ``outputs`` (N, 3, n) are
    ``(eta_d, eta_d_dot, eta_dd_d)`` at each step's start; ``states`` (N + 1, 3, n) the
    filter state before each step, then after the last. The same operations on the same
    values as N calls of :func:`filter_output_and_step`, so equal to them bit for bit.
    """
    n_steps = r_seq.shape[0]
    outputs = np.empty((n_steps, 3, s.shape[1]))
    states = np.empty((n_steps + 1, 3, s.shape[1]))
    states[0] = s
    for k in range(n_steps):
        cur = states[k]
        d = filter_rhs(cur, cur[0], omega, lam, delta)
        outputs[k, 0] = cur[1]
        outputs[k, 1] = cur[2]
        outputs[k, 2] = d[2]
        states[k + 1] = filter_step(cur, r_seq[k], omega, lam, delta, h)
    return outputs, states


class FilterOutput(NamedTuple):
    """Filtered reference of one task at one instant.

    Attributes
    ----------
    value, rate, accel : (n,) ``eta_d``, ``eta_d_dot``, ``eta_dd_d`` in the coordinate's
        units (m, rad, or unitless), per second and per second squared.
    """

    value: np.ndarray
    rate: np.ndarray
    accel: np.ndarray


class ThirdOrderFilter:
    """A bank of n independent third-order filters with per-coordinate ``omega``.

    Parameters
    ----------
    omega : (n,) natural frequencies [rad/s], each > 0.
    lam : relative damping ``lambda`` [-] (SPEC: 1).
    delta : quadratic damping ``delta`` [s/unit] (SPEC: 1).
    initial : (n,) the coordinate's initial value; the filter starts there, at rest.
    """

    def __init__(self, omega: np.ndarray, initial: np.ndarray, lam: float = 1.0,
                 delta: float = 1.0) -> None:
        self.omega = np.ascontiguousarray(omega, dtype=float).reshape(-1)
        if not np.all(np.isfinite(self.omega)) or np.any(self.omega <= 0.0):
            raise ReferenceError("omega", f"every entry must be in (0, inf) rad/s, "
                                 f"got {self.omega}")
        if not (np.isfinite(lam) and lam > 0.0):
            raise ReferenceError("lambda", f"must be in (0, inf), got {lam}")
        if not (np.isfinite(delta) and delta >= 0.0):
            raise ReferenceError("delta", f"must be in [0, inf), got {delta}")
        self.lam = float(lam)
        self.delta = float(delta)
        self.state = np.zeros((3, self.omega.size))
        self.reset(initial)

    @property
    def size(self) -> int:
        """Number of filtered coordinates n."""
        return int(self.omega.size)

    def reset(self, initial: np.ndarray) -> None:
        """Start at ``initial`` (n,), at rest: ``nu = eta_d = initial``, ``eta_d_dot = 0``."""
        v = np.asarray(initial, dtype=float).reshape(-1)
        if v.shape != (self.size,) or not np.all(np.isfinite(v)):
            raise ReferenceError("initial", f"expected {self.size} finite values, got {v}")
        self.state = np.zeros((3, self.size))
        self.state[0] = v
        self.state[1] = v

    def output(self) -> FilterOutput:
        """``eta_d``, ``eta_d_dot``, ``eta_dd_d`` at the current filter state."""
        d = filter_rhs(self.state, self.state[0], self.omega, self.lam, self.delta)
        return FilterOutput(self.state[1].copy(), self.state[2].copy(), d[2].copy())

    def output_and_advance(self, setpoint: np.ndarray, h: float) -> FilterOutput:
        """:meth:`output`, then :meth:`advance` by ``h`` toward ``setpoint``, in one call."""
        r = np.ascontiguousarray(setpoint, dtype=float).reshape(-1)
        value, rate, accel, self.state = filter_output_and_step(
            self.state, r, self.omega, self.lam, self.delta, float(h))
        return FilterOutput(value, rate, accel)

    def run(self, setpoints: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`output_and_advance` for each row of ``setpoints`` (N, n), in one call.

        Returns ``(outputs, states)`` of :func:`filter_run`: ``outputs[k]`` (3, n) the
        ``eta_d``, ``eta_d_dot``, ``eta_dd_d`` of step k (bit for bit those of the k-th
        call), ``states[k]`` the state before it; the filter is left at ``states[N]``.
        """
        r = np.ascontiguousarray(setpoints, dtype=float).reshape(-1, self.size)
        outputs, states = filter_run(self.state, r, self.omega, self.lam, self.delta,
                                     float(h))
        self.state = states[-1].copy()
        return outputs, states

    def advance(self, setpoint: np.ndarray, h: float) -> None:
        """Integrate over one step of ``h`` [s] toward ``setpoint`` (n,), held constant."""
        r = np.ascontiguousarray(setpoint, dtype=float).reshape(-1)
        self.state = filter_step(self.state, r, self.omega, self.lam, self.delta, float(h))
