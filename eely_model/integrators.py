"""Fixed-step Bogacki-Shampine (3rd-order) integration [SPEC 1: h = 0.002 s].

Butcher tableau (the FSAL 4th stage only serves error estimates, not needed at a fixed
step)::

    0   |
    1/2 | 1/2
    3/4 | 0    3/4
    ----+-----------------
        | 2/9  1/3  4/9

Two forms of the same step: :func:`bogacki_shampine_step` for any
``rhs(t, x) -> x_dot`` (tests, references), and :func:`plant_step`, a fused kernel for
the vehicle that also renormalises the base quaternion after the step.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from eely_model.arrays import KernelModel, unpack_kernel_model
from eely_model.dynamics import held_state_derivative, state_derivative
from eely_model.jit import kernel
from eely_model.layout import POSE_SIZE, POSITION_SIZE
from eely_model.linalg import all_finite, all_within

STAGE_TIMES = (0.0, 0.5, 0.75)
"""Stage times as fractions of h (where a time-varying input is sampled)."""


def bogacki_shampine_step(rhs: Callable[[float, np.ndarray], np.ndarray], t: float,
                          x: np.ndarray, h: float) -> np.ndarray:
    """One explicit Bogacki-Shampine step of ``x_dot = rhs(t, x)`` from t to t + h."""
    k1 = rhs(t, x)
    k2 = rhs(t + 0.5 * h, x + 0.5 * h * k1)
    k3 = rhs(t + 0.75 * h, x + 0.75 * h * k2)
    return x + h * (2.0 / 9.0 * k1 + 1.0 / 3.0 * k2 + 4.0 / 9.0 * k3)


@kernel
def plant_step(km: KernelModel, x: np.ndarray, u: np.ndarray, h: float,
               v_c: np.ndarray, v_c_dot: np.ndarray) -> np.ndarray:
    """One Bogacki-Shampine step of the vehicle with ``u`` held, quaternion renormalised.

    ``v_c``, ``v_c_dot`` (3, 3): the ocean current and its rate at the three stage times
    ``t, t + h/2, t + 3h/4`` (inertial frame, [m/s], [m/s^2]).
    """
    k1 = state_derivative(km, x, u, v_c[0], v_c_dot[0])
    return _later_stages(km, x, u, h, v_c, v_c_dot, k1)


@kernel
def _later_stages(km: KernelModel, x: np.ndarray, u: np.ndarray, h: float, v_c: np.ndarray,
                  v_c_dot: np.ndarray, k1: np.ndarray) -> np.ndarray:
    """Stages 2 and 3 from the first stage's ``k1``, combined, the quaternion renormalised.

    The Butcher tableau of the module docstring; ``u`` held over the step.
    """
    k2 = state_derivative(km, x + 0.5 * h * k1, u, v_c[1], v_c_dot[1])
    k3 = state_derivative(km, x + 0.75 * h * k2, u, v_c[2], v_c_dot[2])
    out = x + h * (2.0 / 9.0 * k1 + 1.0 / 3.0 * k2 + 4.0 / 9.0 * k3)
    quat = out[POSITION_SIZE:POSE_SIZE]
    norm = np.sqrt(quat[0] ** 2 + quat[1] ** 2 + quat[2] ** 2 + quat[3] ** 2)
    quat /= norm
    return out


@kernel
def held_plant_step(km: KernelModel, x: np.ndarray, u: np.ndarray, h: float,
                    v_c: np.ndarray, v_c_dot: np.ndarray, stuck: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`plant_step` with the joints ``stuck`` held by a brake: ``(x_next, u_held)``.

    The brake's torques (:func:`~eely_model.dynamics.held_state_derivative`) are found at
    the step's start and held over the step with the rest of ``u``; the first stage
    reuses that evaluation.
    """
    k1, held = held_state_derivative(km, x, u, stuck, v_c[0], v_c_dot[0])
    return _later_stages(km, x, held, h, v_c, v_c_dot, k1), held


@kernel
def plant_step_packed(floats: np.ndarray, ints: np.ndarray, x: np.ndarray, u: np.ndarray,
                      h: float, v_c: np.ndarray, v_c_dot: np.ndarray) -> np.ndarray:
    """:func:`plant_step` of a packed model (:func:`~eely_model.arrays.pack_kernel_model`)."""
    return plant_step(unpack_kernel_model(floats, ints), x, u, h, v_c, v_c_dot)


@kernel
def checked_plant_step(floats: np.ndarray, ints: np.ndarray, x: np.ndarray, u: np.ndarray,
                       h: float, v_c: np.ndarray, v_c_dot: np.ndarray, bounds: np.ndarray
                       ) -> tuple[int, np.ndarray, bool]:
    """:func:`plant_step_packed` with its checks in the same call: ``(status, x_next, within)``.

    ``status`` 1: ``x`` is not finite, 2: ``u`` is not finite (then nothing is computed and
    ``x_next`` is ``x``); ``within``: whether ``|x_next_i| <= bounds_i`` for every entry
    (:func:`~eely_model.linalg.all_within`; False for a non-finite one).
    """
    if not all_finite(x):
        return 1, x, False
    if not all_finite(u):
        return 2, x, False
    x_next = plant_step_packed(floats, ints, x, u, h, v_c, v_c_dot)
    return 0, x_next, all_within(x_next, bounds)


@kernel
def held_plant_step_packed(floats: np.ndarray, ints: np.ndarray, x: np.ndarray,
                           u: np.ndarray, h: float, v_c: np.ndarray, v_c_dot: np.ndarray,
                           stuck: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`held_plant_step` of a packed model."""
    return held_plant_step(unpack_kernel_model(floats, ints), x, u, h, v_c, v_c_dot, stuck)
