"""The one state layout of the Eely (SPEC 1, [2.9]): where each part of ``x`` lives.

``x = [t_b (3), p_b (4), q (n_q), nu_b (6), q_dot (n_q)]`` with ``zeta = [nu_b; q_dot]``:
base position in ``world_ned`` [m], base unit quaternion ``[w, x, y, z]`` (base ->
inertial), joint angles [rad], base body twist ``[v; omega]`` in the base frame [m/s,
rad/s], joint rates [rad/s]. Every offset into ``x`` is derived here, by
:class:`StateLayout` for numpy code and by :func:`state_parts` for the compiled kernels;
no other module writes one by hand.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

POSITION_SIZE = 3
"""Entries of t_b."""
QUATERNION_SIZE = 4
"""Entries of p_b."""
TWIST_SIZE = 6
"""Entries of nu_b."""
POSE_SIZE = POSITION_SIZE + QUATERNION_SIZE
"""Entries of eta_b = [t_b; p_b]; q starts here."""


@dataclass(frozen=True)
class StateLayout:
    """Slices of the parts of ``x`` for ``n_q`` joints (see the module docstring).

    Attributes
    ----------
    n_q : number of joints.
    t_b, p_b, q, nu_b, q_dot, zeta : slices of x.
    v_b, omega_b : slices of x holding the linear and angular parts of nu_b.
    n_x, n_zeta : sizes of x and zeta.
    """

    n_q: int

    @functools.cached_property
    def t_b(self) -> slice:
        """Base position [m]."""
        return slice(0, POSITION_SIZE)

    @functools.cached_property
    def p_b(self) -> slice:
        """Base quaternion [w, x, y, z]."""
        return slice(POSITION_SIZE, POSE_SIZE)

    @functools.cached_property
    def eta_b(self) -> slice:
        """Base pose [t_b; p_b]."""
        return slice(0, POSE_SIZE)

    @functools.cached_property
    def q(self) -> slice:
        """Joint angles [rad]."""
        return slice(POSE_SIZE, POSE_SIZE + self.n_q)

    @functools.cached_property
    def nu_b(self) -> slice:
        """Base body twist [m/s, rad/s]."""
        start = POSE_SIZE + self.n_q
        return slice(start, start + TWIST_SIZE)

    @functools.cached_property
    def v_b(self) -> slice:
        """Linear part of nu_b [m/s]."""
        start = POSE_SIZE + self.n_q
        return slice(start, start + 3)

    @functools.cached_property
    def omega_b(self) -> slice:
        """Angular part of nu_b [rad/s]."""
        start = POSE_SIZE + self.n_q + 3
        return slice(start, start + 3)

    @functools.cached_property
    def q_dot(self) -> slice:
        """Joint rates [rad/s]."""
        start = POSE_SIZE + self.n_q + TWIST_SIZE
        return slice(start, start + self.n_q)

    @functools.cached_property
    def zeta(self) -> slice:
        """Generalized velocity [nu_b; q_dot]."""
        return slice(POSE_SIZE + self.n_q, self.n_x)

    @functools.cached_property
    def n_zeta(self) -> int:
        """Size of zeta."""
        return TWIST_SIZE + self.n_q

    @functools.cached_property
    def n_x(self) -> int:
        """Size of x."""
        return POSE_SIZE + self.n_q + self.n_zeta

    def zeros(self) -> np.ndarray:
        """A zero state (n_x,) (the quaternion is left zero too)."""
        return np.zeros(self.n_x)


@functools.lru_cache(maxsize=16)
def layout(n_q: int) -> StateLayout:
    """The (shared) layout of ``n_q`` joints."""
    return StateLayout(int(n_q))
