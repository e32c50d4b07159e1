"""Thrust allocation: tau -> u, with or without the actuator limits (SPEC 1, 12).

``tau = B u`` with ``B`` (n_z, n_u), ``u = [thruster forces [N]; joint torques [N m]]``.

- ``dls`` with ``fixed`` damping is the study's ``u = B^T (B B^T + lambda^2 I)^-1 tau``
  [SPEC 1]: bounded where B loses rank, but lambda acts in every configuration, and its
  residual ``B u - tau`` reaches every task, the highest-priority one included.
- ``adaptive`` damping: lambda only as the smallest singular value of B falls below
  ``eps`` (:func:`~eely_model.actuation.adaptive_least_squares`), and the residual of what
  damping remains is then kept out of the highest-priority task: with
  ``C = J_bar_1^T B`` (the task's dynamically consistent force per actuator, [3.15]) the
  minimum-norm ``du`` with ``C du = J_bar_1^T (tau - B u_0)`` is added (damped the same
  way where C loses rank). The task-1 acceleration is then the one tau asks for, as a
  dynamically consistent hierarchy needs: the lower tasks take the damping.
- ``constrained`` (SPEC 12): when the unconstrained answer ``u_0`` of the damping law is
  inside the bounds ``u_min <= u <= u_max`` it is the answer (no QP runs). Otherwise the
  priorities decide, lexicographically over the tasks' torque contributions
  ``tau = tau_1 + tau_2 + ...`` (``tau_i = N_{<i} (J_i^T f_i - ...)``, [3.18]): with
  ``u_i`` the unconstrained answer of ``tau_i`` and ``N`` a basis of B's null space (moves
  that change no torque), level i solves the QP

      max alpha_i - (eps_u / 2) ||u||^2   s.t.   u = sum_{j<i} alpha_j u_j + alpha_i u_i + N v,
                                                  u_min <= u <= u_max,  0 <= alpha_i <= 1

  in ``(alpha_i, v)`` (DAQP, one workspace per size, warm-started), then fixes alpha_i.
  The highest task keeps its whole torque whenever that alone is feasible; a task that
  cannot be met is scaled (its torque keeps its direction); the null space spreads the
  effort over the actuators that have room. ``eps_u`` is small enough that alpha_i is the
  largest feasible (``eps_u u_i . u < 1``). A failed thruster's column is removed (its
  bounds are [0, 0]).

Each allocation reports the residual ``||B u - tau||``, how many actuators are at or beyond
a bound and a status (:data:`STATUS_NAMES`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import daqp
import numpy as np

from eely_model.actuation import (
    adaptive_least_squares,
    damped_least_squares,
)
from eely_model.jit import kernel
from eely_model.linalg import cholesky, cholesky_solve_factored
from eely_model.parameters import ModelParameters
from eely_model.scenario import AllocationOptions
from eely_osf_controller.errors import ControllerError

STATUS_INSIDE = 0
"""The unconstrained answer is inside the actuator limits."""
STATUS_EXCEEDS = 1
"""``dls``: the answer exceeds the limits (the actuators clip it)."""
STATUS_REDISTRIBUTED = 2
"""``constrained``: the whole request is met within the limits (through B's null space)."""
STATUS_SCALED = 3
"""``constrained``: the request is not feasible; lower-priority torques were scaled."""
STATUS_FALLBACK = 4
"""``constrained``: the solver failed; the unconstrained answer clipped to the limits."""
STATUS_NAMES = {STATUS_INSIDE: "inside", STATUS_EXCEEDS: "exceeds",
                STATUS_REDISTRIBUTED: "redistributed", STATUS_SCALED: "scaled",
                STATUS_FALLBACK: "fallback"}
"""Allocation status codes (``/eely/controller/allocation``'s ``status``)."""

BOUND_TOL = 1e-9
"""An actuator within this [N, N m] of a bound counts as saturated."""
NULL_RCOND = 1e-9
"""Singular values of B below this times the largest span its null space."""
ALPHA_TOL = 1e-9
"""A level's alpha within this of 1 is 1 (the solver's round-off)."""
EFFORT_WEIGHT = 1e-3
"""``eps_u ||u_i|| ||u||`` stays below this, so alpha_i is the largest feasible."""


class AllocationResult(NamedTuple):
    """One allocation.

    Attributes
    ----------
    u : (n_u,) thruster forces [N] then joint torques [N m].
    residual : ``||B u - tau||_2`` (mixed units, N and N m).
    saturated : actuators at or beyond a bound.
    status : one of :data:`STATUS_NAMES`.
    scale : the smallest alpha_i (1: every task's torque met; ``constrained`` only).
    """

    u: np.ndarray
    residual: float
    saturated: int
    status: int
    scale: float


@kernel
def consistent_force_map(mass: np.ndarray, jac: np.ndarray) -> np.ndarray:
    """``J_bar^T = M_x J M^-1`` (m, n_z) of a task [3.13], [3.15]: its force of a torque."""
    low, _ = cholesky(mass)
    minv_jt = cholesky_solve_factored(low, np.ascontiguousarray(jac.T))     # M^-1 J^T
    gram = jac @ minv_jt
    low_x, ratio = cholesky(gram)
    if ratio > 1e-12:
        return cholesky_solve_factored(low_x, np.ascontiguousarray(minv_jt.T))
    return np.linalg.pinv(gram) @ np.ascontiguousarray(minv_jt.T)


@kernel
def unconstrained(b: np.ndarray, tau: np.ndarray, damping: float, threshold: float,
                  adaptive: bool, force_map: np.ndarray) -> np.ndarray:
    """The damping law's answer (module docstring), for a (possibly reduced) B.

    ``force_map``: J_bar_1^T (m_1, n_z) of the task kept free of the damping's residual
    (``adaptive`` only; an empty (0, n_z) array for none).
    """
    if not adaptive:
        return damped_least_squares(b, tau, damping)
    u = adaptive_least_squares(b, tau, damping, threshold)
    if force_map.shape[0] > 0:
        c = force_map @ b
        r = force_map @ (tau - b @ u)
        u = u + adaptive_least_squares(c, r, damping, threshold)
    return u


@kernel
def allocation_report(b: np.ndarray, u: np.ndarray, tau: np.ndarray, lower: np.ndarray,
                      upper: np.ndarray) -> tuple[float, int, bool]:
    """``(||B u - tau||, actuators within BOUND_TOL of a bound or beyond, inside bounds)``.

    A failed actuator (bounds [0, 0]) is not counted as saturated.
    """
    r = b @ u - tau
    n_sat = 0
    inside = True
    for i in range(u.shape[0]):
        if lower[i] == upper[i]:
            continue
        if u[i] < lower[i] or u[i] > upper[i]:
            inside = False
        if u[i] <= lower[i] + BOUND_TOL or u[i] >= upper[i] - BOUND_TOL:
            n_sat += 1
    return float(np.sqrt(np.dot(r, r))), n_sat, inside


@kernel
def null_space_of_full_rank(b: np.ndarray) -> np.ndarray:
    """Orthonormal basis (n_u, n_u - n_z) of the null space of a full-row-rank B.

    The range of the projector ``P = I - B^T (B B^T)^-1 B`` by pivoted Gram-Schmidt on its
    columns; (n_u, 0) if ``B B^T`` is not well conditioned (the caller then takes an SVD).
    """
    n_z, n_u = b.shape
    low, ratio = cholesky(b @ b.T)
    k = n_u - n_z
    if not ratio > 1e-10 or k <= 0:
        return np.zeros((n_u, 0))
    proj = np.eye(n_u) - b.T @ cholesky_solve_factored(low, b)
    out = np.zeros((n_u, k))
    for j in range(k):                    # P is symmetric: its rows are its columns
        best, col = -1.0, 0
        for c in range(n_u):
            v = np.dot(proj[c], proj[c])
            if v > best:
                best, col = v, c
        q = proj[col] / np.sqrt(best)
        out[:, j] = q
        proj = proj - np.outer(q, q @ proj)
    return out


def _null_space(b: np.ndarray) -> np.ndarray:
    """Orthonormal basis (n_u, k) of B's null space (singular values < NULL_RCOND s_max)."""
    if b.shape[1] > b.shape[0]:
        fast = null_space_of_full_rank(b)
        if fast.shape[1] > 0:
            return fast
    _, s, vt = np.linalg.svd(b)
    rank = int(np.sum(s > NULL_RCOND * (s[0] if s.size else 0.0)))
    return np.ascontiguousarray(vt[rank:].T)


@kernel
def level_problem(c: np.ndarray, u_i: np.ndarray, null: np.ndarray, lo: np.ndarray,
                  hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                           np.ndarray]:
    """One level's QP data in ``z = (alpha, v)``: ``(A, H, f, b_upper, b_lower)``.

    ``u = c + A z`` with ``A = [u_i, N]``; ``min (eps_u / 2) ||u||^2 - alpha`` with
    ``0 <= alpha <= 1`` and ``lo <= u <= hi`` (the first bound is alpha's, DAQP's form).
    """
    n_u, k = null.shape
    a = np.empty((n_u, 1 + k))
    a[:, 0] = u_i
    a[:, 1:] = null
    scale = np.sqrt(np.dot(u_i, u_i)) * (np.sqrt(np.dot(c, c)) + np.sqrt(np.dot(u_i, u_i))
                                         + np.max(np.maximum(hi, -lo)))
    eps_u = EFFORT_WEIGHT / max(1.0, scale)
    h = eps_u * (a.T @ a) + 1e-12 * np.eye(1 + k)
    f = eps_u * (a.T @ c)
    f[0] -= 1.0
    bu = np.empty(1 + n_u)
    bl = np.empty(1 + n_u)
    bu[0], bl[0] = 1.0, 0.0
    bu[1:] = hi - c
    bl[1:] = lo - c
    return a, h, f, bu, bl


class Allocator:
    """The allocation of a scenario (module docstring).

    Parameters
    ----------
    options : the scenario's ``allocation`` section.
    damping : lambda [-] (when the options give none).
    lower, upper : (n_u,) actuator limits [N, N m] (thrusters, then joints).
    thruster_names : the thrusters' names, in order (to find the failed ones).
    """

    def __init__(self, options: AllocationOptions, damping: float, lower: np.ndarray,
                 upper: np.ndarray, thruster_names: Sequence[str]) -> None:
        self.options = options
        self.method = options.method
        self.adaptive = options.damping == "adaptive"
        self.damping = float(damping if options.lam is None else options.lam)
        self.threshold = float(options.threshold)
        lower = np.array(lower, dtype=float)
        upper = np.array(upper, dtype=float)
        if lower.shape != upper.shape or np.any(lower > 0.0) or np.any(upper < 0.0):
            raise ControllerError("actuator_limits: each actuator's range must contain 0, "
                                  f"got lower {lower}, upper {upper}")
        names = list(thruster_names)
        unknown = [f for f in options.failed if f not in names]
        if unknown:
            raise ControllerError(f"allocation.failed: {unknown} are not thrusters "
                                  f"({', '.join(names)})")
        alive = np.ones(lower.size, dtype=bool)
        for f in options.failed:
            alive[names.index(f)] = False
        lower[~alive] = 0.0
        upper[~alive] = 0.0
        self.lower, self.upper, self.alive = lower, upper, alive
        self._reduced = not bool(np.all(alive))
        self._lo, self._hi = lower[alive].copy(), upper[alive].copy()
        self._models: dict[int, Any] = {}
        self._no_map: dict[int, np.ndarray] = {}

    @classmethod
    def from_parameters(cls, options: AllocationOptions, params: ModelParameters,
                        damping: float | None = None) -> Allocator:
        """The allocator of a scenario's options with the parameter file's limits.

        ``damping``: lambda when the options give none (default: the parameter file's).
        """
        lower, upper = params.input_bounds()
        return cls(options, params.allocation_damping if damping is None else float(damping),
                   lower, upper, [t.name for t in params.thrusters])

    @property
    def needs_parts(self) -> bool:
        """Whether :meth:`allocate` uses the tasks' torque contributions."""
        return self.method == "constrained"

    def no_map(self, n_z: int) -> np.ndarray:
        """The empty (0, n_z) force map: no task kept free of the damping's residual."""
        fm = self._no_map.get(n_z)
        if fm is None:
            fm = self._no_map[n_z] = np.zeros((0, n_z))
        return fm

    def _solve(self, b: np.ndarray, tau: np.ndarray, force_map: np.ndarray) -> np.ndarray:
        return unconstrained(b, tau, self.damping, self.threshold, self.adaptive, force_map)

    def allocate(self, b: np.ndarray, tau: np.ndarray, parts: np.ndarray | None = None,
                 force_map: np.ndarray | None = None) -> AllocationResult:
        """``u`` for the request ``tau`` (n_z,) with the actuation matrix ``b`` (n_z, n_u).

        Parameters
        ----------
        parts : (k, n_z) the tasks' torque contributions in priority order (summing to
            tau); the constrained method scales them (default: tau as one part).
        force_map : J_bar_1^T (m_1, n_z) of the task the adaptive damping keeps exact.
        """
        if force_map is None or not self.adaptive:
            fm = self.no_map(b.shape[0])
        else:
            fm = force_map
        if self.method == "dls":
            u = self._solve(b, tau, fm)
            residual, n_sat, inside = allocation_report(b, u, tau, self.lower, self.upper)
            return AllocationResult(u, residual, n_sat,
                                    STATUS_INSIDE if inside else STATUS_EXCEEDS, 1.0)
        br = np.ascontiguousarray(b[:, self.alive]) if self._reduced else b
        lo, hi = self._lo, self._hi
        ur = self._solve(br, tau, fm)
        residual, n_sat, inside = allocation_report(br, ur, tau, lo, hi)
        if inside:
            return AllocationResult(self._full(ur), residual, n_sat, STATUS_INSIDE, 1.0)
        parts_ = tau[None, :] if parts is None else parts
        try:
            ur, scale = self._levels(br, parts_, lo, hi, fm)
        except ControllerError:
            return self._result(br, tau, np.clip(ur, lo, hi), STATUS_FALLBACK, 0.0)
        return self._result(br, tau, ur, STATUS_REDISTRIBUTED if scale >= 1.0 else
                            STATUS_SCALED, scale)

    def _full(self, ur: np.ndarray) -> np.ndarray:
        """The command of every actuator from the living ones' (failed ones 0)."""
        if not self._reduced:
            return ur
        u = np.zeros(self.alive.size)
        u[self.alive] = ur
        return u

    def _result(self, br: np.ndarray, tau: np.ndarray, ur: np.ndarray, status: int,
                scale: float) -> AllocationResult:
        residual, n_sat, _ = allocation_report(br, ur, tau, self._lo, self._hi)
        return AllocationResult(self._full(ur), residual, n_sat, status, float(scale))

    def _levels(self, br: np.ndarray, parts: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                fm: np.ndarray) -> tuple[np.ndarray, float]:
        """The lexicographic levels (module docstring): ``(u, smallest alpha)``."""
        null = _null_space(br)
        c = np.zeros(br.shape[1])
        u = c
        scale = 1.0
        for tau_i in parts:
            if not np.any(tau_i):
                continue
            u_i = self._solve(br, tau_i, fm)
            alpha, u = self._level(c, u_i, null, lo, hi)
            c = c + alpha * u_i
            scale = min(scale, alpha)
        return u, scale

    def _level(self, c: np.ndarray, u_i: np.ndarray, null: np.ndarray, lo: np.ndarray,
               hi: np.ndarray) -> tuple[float, np.ndarray]:
        """One level's QP in ``z = (alpha, v)``: ``(alpha, u)``."""
        a, h, f, bu, bl = level_problem(c, u_i, null, lo, hi)     # u = c + a z
        n = a.shape[1]
        model = self._models.get(n)
        if model is None or model.update(H=h, f=f, A=a, bupper=bu, blower=bl) != 0:
            model = daqp.Model()                 # one workspace per size, kept warm
            model.setup(h, f, a, bu, bl)
            self._models[n] = model
        z, _, exitflag, _ = model.solve()
        z = np.asarray(z, dtype=float)
        if exitflag < 1 or not np.all(np.isfinite(z)):
            raise ControllerError(f"allocation: DAQP exit flag {exitflag}")
        alpha = 1.0 if z[0] >= 1.0 - ALPHA_TOL else float(max(z[0], 0.0))   # round-off
        u = np.clip(c + alpha * u_i + null @ z[1:], lo, hi)
        return alpha, u
