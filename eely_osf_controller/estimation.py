"""State estimation between the sensors and the controller (SPEC 15).

An error-state Kalman filter on the whole state ``x = [t_b; p_b; q; nu_b; q_dot]``:

- **prediction** with the controller's nominal model and the command it sent: the model's
  accelerations ``zeta_dot = M^-1 (B u - C zeta - D zeta - g)`` [2.9] at the estimate
  (:func:`~eely_model.dynamics.state_derivative`), the velocities stepped by them and the
  pose by the velocities over the step h (the attitude by the exact rotation of the
  angular velocity); the error covariance through the linearisation below;
- **correction** by each sensor channel (SPEC 11) when it gives a new sample, at its own
  rate, with the channel's white-noise variance as ``R``;
- **latency**: a sample taken at step ``k - d`` and given at step k corrects the estimate of
  step ``k - d``, and the filter runs forward again to k from its buffered priors, samples
  and rates: each step in between is predicted again from its corrected estimate (the pose,
  the velocities and the covariance), its velocities stepped by the accelerations the model
  gave when that step first came, and step k by the model at the corrected estimate of
  ``k - 1``. The model is evaluated once per step, however late the samples; the
  accelerations' dependence on the correction is left out over the ``d`` steps, as ``F``
  leaves it out (below). A late sample ends near where it would have had it come on time:
  within a tenth of a micrometre in position and micrometres per second in velocity, in
  the tests' case.

The error state is ``delta_b = [dt (3); dtheta (3); dv (3); dw (3); db (3)]`` for the base
(the position error in NED [m]; the attitude error as a small rotation in the base frame,
``p = p_hat (x) exp(dtheta / 2)`` [rad]; the base-frame velocities; the error of ``b``, the
linear-velocity sensor's bias in the base frame [m/s]) and ``[dq_j; dq_dot_j]`` for each
joint. Over a step, ``F = I + h A`` with

    dt_dot = R(p) dv - R(p) [v]x dtheta,   dtheta_dot = -[w]x dtheta + dw,   dq_dot = dq_dot,

and ``b <- a b``, ``a = exp(-h / T_b)``; a random walk of the velocities, ``Q = h diag(0,
0, s_v^2, s_w^2)`` and ``h diag(0, s_qd^2)``: the spectral densities of the accelerations
the model does not predict (:class:`~eely_model.scenario.EstimationOptions`); and the
bias's Gauss-Markov noise ``s_b^2 (1 - a^2)``. The accelerations' dependence on the error
is left to ``Q``, so that ``F`` couples neither the base to the joints nor one joint to
another; the sensor channels do not either, and the covariance stays block diagonal: a
15 x 15 block for the base and a 2 x 2 block per joint [Bar-Shalom, Li and Kirubarajan
2001, 5.2 (the filter), 6.2 (white-noise acceleration models)].

**The linear-velocity sensor's bias** (a DVL's) is a state: that channel measures ``v +
b``, ``b`` a Gauss-Markov process of the channel's declared stationary std ``s_b`` and time
constant ``T_b`` (``world.sensors.linear_velocity.bias_std``, ``bias_time_constant_s``),
started at 0 with variance ``s_b^2``. The position fixes make it observable: integrated, a
biased velocity drifts away from them [Farrell, *Aided Navigation*, 2008, 7.2 (sensor
error states)]. Left out, a bias of a few mm/s holds the position estimate centimetres off
the fixes. A channel without a declared bias gives ``s_b = 0``, and the state stays 0. The
other channels' biases are left to their noise: the position's has no other reference to
be seen against, and the attitude's and the rates' move the head by millimetres.

A channel the scenario's ``world.sensors`` does not list carries the true value: it is
taken as measured at every step with a negligible variance (:data:`EXACT_STD`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from eely_model.arrays import unpack_kernel_model
from eely_model.dynamics import state_derivative
from eely_model.jit import kernel
from eely_model.lie import (
    mat3_mul_into,
    quat_multiply,
    quat_multiply_into,
    quat_to_rot_into,
    skew_into,
)
from eely_model.linalg import cholesky_into, cholesky_solve_factored_into
from eely_model.model import EelyModel
from eely_model.scenario import EstimationOptions
from eely_model.world import SensorChannel
from eely_osf_controller.errors import ControllerError

EXACT_STD = 1e-9
"""Standard deviation [SI] given to a channel the sensors report without error."""

CHANNELS = ("position", "attitude", "linear_velocity", "angular_velocity", "joint_angle",
            "joint_rate")
"""The sensor channels (:data:`~eely_model.world.SENSOR_CHANNELS`), in the order the filter
applies a step's samples: the four of the base (rows 0, 3, 6 and 9 of its error state), then
the joints'."""


class EstimatorPlan(NamedTuple):
    """What the filter's kernels take that is fixed.

    Attributes
    ----------
    floats, ints : the nominal model, packed (:attr:`EelyModel.packed`).
    v_c, v_c_dot : (3,) the controller model's constant current and its rate (inertial).
    h : the control step [s].
    q_base : (15,) the base's process noise per step (``Q`` diagonal).
    q_joint : the joint rate's process noise per step [rad^2 s^-2].
    var : (6, n_q) each channel's noise variance (channel rows of :data:`CHANNELS`; the
        base channels use their first three entries).
    period, latency : (6,) int64, each channel's sample period and latency [steps].
    bias_a, bias_var : the linear-velocity bias's decay per step ``a`` and its stationary
        variance ``s_b^2`` [m^2 s^-2] (module docstring).
    """

    floats: np.ndarray
    ints: np.ndarray
    v_c: np.ndarray
    v_c_dot: np.ndarray
    h: float
    q_base: np.ndarray
    q_joint: float
    var: np.ndarray
    period: np.ndarray
    latency: np.ndarray
    bias_a: float
    bias_var: float


class EstimatorBuffers(NamedTuple):
    """The filter's state, updated in place by :func:`estimate_step` (``D`` buffered steps).

    Attributes
    ----------
    x : (n_x,) the estimate of the last step; bias (3,) the linear-velocity sensor's bias
        estimate then; p_base (15, 15), p_joint (n_q, 2, 2) their covariance's blocks.
    prior, prior_bias, prior_base, prior_joint : step s's prior in slot ``s mod D``, kept
        for the steps a late sample can be of (a multiple of a late channel's period):
        (D, n_x), (D, 3), (D, 15, 15), (D, n_q, 2, 2).
    sample : (D, n_x) the values of the samples taken at the slot's step; taken : (D, 6)
        whether channel c gave one (1) or not (0).
    command : (D, n_u) the command sent at the slot's step; sent : (D,) whether it came.
    rate : (D, n_x) the model's rate from the slot's step with its command, at that step's
        estimate as the next step found it (:func:`model_rate`).
    nis : (6,) the normalised innovation squared of each channel's last correction.
    k : (1,) int64, the last estimated step (-1 before the first).
    """

    x: np.ndarray
    bias: np.ndarray
    p_base: np.ndarray
    p_joint: np.ndarray
    prior: np.ndarray
    prior_bias: np.ndarray
    prior_base: np.ndarray
    prior_joint: np.ndarray
    sample: np.ndarray
    taken: np.ndarray
    command: np.ndarray
    sent: np.ndarray
    rate: np.ndarray
    nis: np.ndarray
    k: np.ndarray


@kernel
def sample_step(k: int, period: int, latency: int) -> int:
    """The step of the sample a channel first gives at step ``k``, or -1 if none.

    As the sensors (SPEC 11): the sample of step ``j = P floor((k - L) / P)`` is given from
    step ``j + L``; before that, the sample of step 0 is given from step 0.
    """
    if k == 0:
        return 0
    j = k - latency
    if j > 0 and j % period == 0:
        return j
    return -1


@kernel
def rotation_error(p_hat: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``dtheta`` (3,) [rad] with ``p = p_hat (x) exp(dtheta / 2)`` (the shorter way round)."""
    conj = np.empty(4)
    conj[0] = p_hat[0]
    for i in range(1, 4):
        conj[i] = -p_hat[i]
    d = quat_multiply(conj, p)
    sign = -1.0 if d[0] < 0.0 else 1.0
    s = math.sqrt(d[1] ** 2 + d[2] ** 2 + d[3] ** 2)
    out = np.zeros(3)
    if s > 0.0:
        scale = sign * 2.0 * math.atan2(s, sign * d[0]) / s
        for i in range(3):
            out[i] = scale * d[1 + i]
    return out


@kernel
def rotate_by(p: np.ndarray, dtheta: np.ndarray) -> np.ndarray:
    """``p (x) exp(dtheta / 2)`` (4,), normalised."""
    out = np.empty(4)
    rotate_into(p, 0, dtheta[0], dtheta[1], dtheta[2], out)
    return out


@kernel
def rotate_into(p: np.ndarray, at: int, d0: float, d1: float, d2: float,
                out: np.ndarray) -> None:
    """:func:`rotate_by` of the quaternion ``p[at:at + 4]`` and ``dtheta = (d0, d1, d2)``.

    Into ``out`` (4,), which may not be ``p``.
    """
    angle = math.sqrt(d0 ** 2 + d1 ** 2 + d2 ** 2)
    if angle == 0.0:
        for i in range(4):
            out[i] = p[at + i]
        return
    scale = math.sin(0.5 * angle) / angle
    quat_multiply_into(p, at, math.cos(0.5 * angle), scale * d0, scale * d1, scale * d2, out)
    norm = math.sqrt(out[0] ** 2 + out[1] ** 2 + out[2] ** 2 + out[3] ** 2)
    for i in range(4):
        out[i] = out[i] / norm


@kernel
def _copy_into(dst: np.ndarray, src: np.ndarray) -> None:
    """Every entry of ``src`` into ``dst``, both C-ordered of one size (any shapes).

    Through their flat iterators: no reshaped view (a call into numba's helper) per copy.
    """
    flat = dst.flat
    i = 0
    for v in src.flat:
        flat[i] = v
        i += 1


class EstimatorWork(NamedTuple):
    """The filter's workspace: what a prediction or a correction writes between its parts.

    Nothing in it is read before the same part has written it (:func:`new_work`).

    Attributes
    ----------
    fp : (15, 15) a prediction's ``F P``.
    rot, rv, sw, skew : (3, 3) its ``F``'s blocks ``R(p)``, ``R(p) [v]x``, ``[w]x``, and
        ``[v]x``.
    quat : (4,) a rotated attitude.
    hp, gain : (3, 15) a correction's ``H P`` and ``S^-1 H P = K^T``.
    s, low : (3, 3) its ``S`` and the Cholesky factor of ``S``.
    r, z : (3,) its innovation and ``L^-1 r``.
    delta : (15,) its correction ``K r``.
    """

    fp: np.ndarray
    rot: np.ndarray
    rv: np.ndarray
    sw: np.ndarray
    skew: np.ndarray
    quat: np.ndarray
    hp: np.ndarray
    gain: np.ndarray
    s: np.ndarray
    low: np.ndarray
    r: np.ndarray
    z: np.ndarray
    delta: np.ndarray


@kernel
def new_work() -> EstimatorWork:
    """A zeroed :class:`EstimatorWork`."""
    return EstimatorWork(np.zeros((15, 15)), np.zeros((3, 3)), np.zeros((3, 3)),
                         np.zeros((3, 3)), np.zeros((3, 3)), np.zeros(4), np.zeros((3, 15)),
                         np.zeros((3, 15)), np.zeros((3, 3)), np.zeros((3, 3)), np.zeros(3),
                         np.zeros(3), np.zeros(15))


@kernel
def _entry(m: np.ndarray, i: int, j: int, transposed: bool) -> float:
    """``m[i, j]``, or ``m[j, i]`` if ``transposed``."""
    return m[j, i] if transposed else m[i, j]


@kernel
def transition_into(rot: np.ndarray, rv: np.ndarray, sw: np.ndarray, h: float,
                    bias_a: float, m: np.ndarray, transposed: bool, out: np.ndarray) -> None:
    """``F m`` (15, n) for the base's ``F = I + h A`` (module docstring), into ``out``.

    ``m`` (15, n), or ``m^T`` if ``transposed`` (``m`` then (n, 15)); ``out`` is not ``m``.
    ``F`` from its blocks at the estimate: ``rot`` = R(p), ``rv`` = R(p) [v]x and ``sw`` =
    [w]x (3, 3), the bias's decay ``bias_a``. Its rows 0-5 hold 7 and 5 entries and the
    others one, so the product is that of those entries alone.
    """
    n = out.shape[1]
    t = transposed
    for j in range(n):
        for a in range(3):
            dt = 0.0
            dth = 0.0
            for b in range(3):
                dt += rot[a, b] * _entry(m, 6 + b, j, t) - rv[a, b] * _entry(m, 3 + b, j, t)
                dth -= sw[a, b] * _entry(m, 3 + b, j, t)
            out[a, j] = _entry(m, a, j, t) + h * dt
            out[3 + a, j] = _entry(m, 3 + a, j, t) + h * (dth + _entry(m, 9 + a, j, t))
            out[6 + a, j] = _entry(m, 6 + a, j, t)
            out[9 + a, j] = _entry(m, 9 + a, j, t)
            out[12 + a, j] = bias_a * _entry(m, 12 + a, j, t)


@kernel
def model_rate(plan: EstimatorPlan, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``x_dot`` (n_x,) of the nominal model at an estimate ``x`` and a command ``u`` [2.9]."""
    km = unpack_kernel_model(plan.floats, plan.ints)
    return state_derivative(km, x, u, plan.v_c, plan.v_c_dot)


@kernel
def predict(plan: EstimatorPlan, x: np.ndarray, bias: np.ndarray, p_base: np.ndarray,
            p_joint: np.ndarray, x_dot: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The next step's prior ``(x, bias, P_base, P_joint)`` from an estimate (new arrays).

    ``x_dot`` (n_x,): the model's rate (:func:`model_rate`), whose accelerations step the
    velocities; the pose and the joints are stepped by the estimate's own velocities
    (:func:`predict_into`).
    """
    out = (np.empty_like(x), np.empty_like(bias), np.empty_like(p_base),
           np.empty_like(p_joint))
    predict_into(plan, x, bias, p_base, p_joint, x_dot, out[0], out[1], out[2], out[3],
                 new_work())
    return out


@kernel
def predict_into(plan: EstimatorPlan, x: np.ndarray, bias: np.ndarray, p_base: np.ndarray,
                 p_joint: np.ndarray, x_dot: np.ndarray, out_x: np.ndarray,
                 out_bias: np.ndarray, out_base: np.ndarray, out_joint: np.ndarray,
                 work: EstimatorWork) -> None:
    """:func:`predict` into ``out_x, out_bias, out_base, out_joint``.

    Each may be its input itself (the step predicted in place): every entry is read
    before its own is written.
    """
    n_q = (x.shape[0] - 13) // 2
    h = plan.h
    v, w = 7 + n_q, 10 + n_q                  # the base's velocities in x
    rot = work.rot
    quat_to_rot_into(x, 3, rot)
    skew_into(x[v], x[v + 1], x[v + 2], work.skew)
    mat3_mul_into(rot, work.skew, work.rv)                                  # R(p) [v]x
    skew_into(x[w], x[w + 1], x[w + 2], work.sw)                            # [w]x
    rotate_into(x, 3, h * x[w], h * x[w + 1], h * x[w + 2], work.quat)
    for a in range(3):                        # t_b += h R(p) v
        out_x[a] = x[a] + h * (rot[a, 0] * x[v] + rot[a, 1] * x[v + 1]
                               + rot[a, 2] * x[v + 2])
    for i in range(4):
        out_x[3 + i] = work.quat[i]
    for j in range(n_q):                      # q += h q_dot
        out_x[7 + j] = x[7 + j] + h * x[13 + n_q + j]
    for i in range(7 + n_q, x.shape[0]):      # zeta += h zeta_dot [2.9]
        out_x[i] = x[i] + h * x_dot[i]
    for i in range(3):
        out_bias[i] = plan.bias_a * bias[i]
    transition_into(rot, work.rv, work.sw, h, plan.bias_a, p_base, False, work.fp)   # F P
    transition_into(rot, work.rv, work.sw, h, plan.bias_a, work.fp, True,
                    out_base)                                               # (F P F^T)^T
    for i in range(15):
        for j in range(i + 1, 15):
            sym = 0.5 * (out_base[i, j] + out_base[j, i])
            out_base[i, j] = sym
            out_base[j, i] = sym
        out_base[i, i] = 0.5 * (out_base[i, i] + out_base[i, i]) + plan.q_base[i]
    for j in range(n_q):                      # [[1, h], [0, 1]] P [[1, 0], [h, 1]] + Q
        a, b, d = p_joint[j, 0, 0], p_joint[j, 0, 1], p_joint[j, 1, 1]
        out_joint[j, 0, 0] = a + 2.0 * h * b + h * h * d
        out_joint[j, 0, 1] = b + h * d
        out_joint[j, 1, 0] = b + h * d
        out_joint[j, 1, 1] = d + plan.q_joint


@kernel
def correct_rows(p: np.ndarray, a: int, r: np.ndarray, var: np.ndarray, b: int
                 ) -> tuple[np.ndarray, np.ndarray, float]:
    """A Kalman correction by a measurement of the rows ``a ... a + m`` of a block.

    ``S = H P H^T + R``, ``K = P H^T S^-1``, the correction ``K r`` and the posterior
    ``P - K H P`` (symmetrised), with ``H`` selecting the rows; with ``b >= 0`` the
    measurement is the sum of rows ``a + i`` and ``b + i`` (a value and its sensor's bias).

    Returns
    -------
    (correction (n,), posterior covariance (n, n), ``r^T S^-1 r``).
    """
    m = r.shape[0]
    n = p.shape[0]
    post = p.copy()
    delta = np.empty(n)
    nis = correct_rows_into(post, a, r, var, b, np.empty((m, n)), np.empty((m, n)),
                            np.empty((m, m)), np.empty((m, m)), np.empty(m), delta)
    return delta, post, nis


@kernel
def correct_rows_into(p: np.ndarray, a: int, r: np.ndarray, var: np.ndarray, b: int,
                      hp: np.ndarray, gain: np.ndarray, s: np.ndarray, low: np.ndarray,
                      z: np.ndarray, delta: np.ndarray) -> float:
    """:func:`correct_rows` in place: ``p`` becomes the posterior, ``delta`` (n,) ``K r``.

    The workspace (m rows): ``hp``, ``gain`` (m, n), ``s``, ``low`` (m, m), ``z`` (m,).
    Returns ``r^T S^-1 r``.
    """
    m = r.shape[0]
    n = p.shape[0]
    for i in range(m):
        for j in range(n):
            hp[i, j] = p[a + i, j] if b < 0 else p[a + i, j] + p[b + i, j]
    for i in range(m):
        for j in range(m):
            s[i, j] = hp[i, a + j] if b < 0 else hp[i, a + j] + hp[i, b + j]
        s[i, i] += var[i]
    cholesky_into(s, low)                                 # S is SPD: R > 0
    for i in range(m):
        for j in range(n):
            gain[i, j] = hp[i, j]
    cholesky_solve_factored_into(low, gain)               # S^-1 H P = K^T
    for i in range(n):
        delta[i] = 0.0
    for k in range(m):
        for i in range(n):
            delta[i] += gain[k, i] * r[k]                 # K r
    nis = 0.0                                             # L z = r: r^T S^-1 r = z^T z
    for i in range(m):
        acc = r[i]
        for k in range(i):
            acc -= low[i, k] * z[k]
        z[i] = acc / low[i, i]
        nis += z[i] * z[i]
    for i in range(n):                                    # P - K H P, symmetrised
        for j in range(i, n):                             # (row i and column i are
            kij = 0.0                                     # written after both are read)
            for k in range(m):
                kij += gain[k, i] * hp[k, j]
            post = 0.5 * (p[i, j] + p[j, i]) - kij
            p[i, j] = post
            p[j, i] = post
    return nis


@kernel
def correct(plan: EstimatorPlan, x: np.ndarray, bias: np.ndarray, p_base: np.ndarray,
            p_joint: np.ndarray, y: np.ndarray, taken: np.ndarray, nis: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The posterior ``(x, bias, P_base, P_joint)`` from a prior and the samples ``taken``.

    New arrays (:func:`correct_into`); ``nis`` (6,) gets each corrected channel's
    normalised innovation squared.
    """
    out = (x.copy(), bias.copy(), p_base.copy(), p_joint.copy())
    correct_into(plan, out[0], out[1], out[2], out[3], y, taken, nis, new_work())
    return out


@kernel
def correct_into(plan: EstimatorPlan, x: np.ndarray, bias: np.ndarray, p_base: np.ndarray,
                 p_joint: np.ndarray, y: np.ndarray, taken: np.ndarray, nis: np.ndarray,
                 work: EstimatorWork) -> None:
    """:func:`correct` in place: the prior ``x, bias, p_base, p_joint`` becomes the posterior.

    Channels in :data:`CHANNELS` order.
    """
    n_q = (x.shape[0] - 13) // 2
    r, delta = work.r, work.delta
    for c in range(6):
        if taken[c] == 0:
            continue
        if c < 4:                                     # position, attitude, v, w: the base
            first = 0 if c == 0 else 7 + n_q if c == 2 else 10 + n_q  # the entries of x
            if c == 1:
                e = rotation_error(x[3:7], y[3:7])
                for i in range(3):
                    r[i] = e[i]
            else:
                for i in range(3):
                    r[i] = y[first + i] - x[first + i]
            if c == 2:                                # the linear velocity reads v + b
                for i in range(3):
                    r[i] = r[i] - bias[i]
            nis[c] = correct_rows_into(p_base, 3 * c, r, plan.var[c], 12 if c == 2 else -1,
                                       work.hp, work.gain, work.s, work.low, work.z, delta)
            for i in range(3):
                x[i] += delta[i]
                x[7 + n_q + i] += delta[6 + i]
                x[10 + n_q + i] += delta[9 + i]
                bias[i] += delta[12 + i]
            rotate_into(x, 3, delta[3], delta[4], delta[5], work.quat)
            for i in range(4):
                x[3 + i] = work.quat[i]
        else:                                         # joint angles (4) or rates (5)
            row = 0 if c == 4 else 1
            entry = 7 if c == 4 else 13 + n_q
            total = 0.0
            for j in range(n_q):
                r_j = y[entry + j] - x[entry + j]
                s = p_joint[j, row, row] + plan.var[c, j]
                k0, k1 = p_joint[j, 0, row] / s, p_joint[j, 1, row] / s
                x[7 + j] += k0 * r_j
                x[13 + n_q + j] += k1 * r_j
                a, b, d = p_joint[j, 0, 0], p_joint[j, 0, 1], p_joint[j, 1, 1]
                hp0, hp1 = p_joint[j, row, 0], p_joint[j, row, 1]
                p_joint[j, 0, 0] = a - k0 * hp0
                p_joint[j, 0, 1] = b - k0 * hp1
                p_joint[j, 1, 0] = b - k0 * hp1
                p_joint[j, 1, 1] = d - k1 * hp1
                total += r_j * r_j / s
            nis[c] = total


@kernel
def _keep_prior(buf: EstimatorBuffers, i: int) -> None:
    """The estimate being formed (the buffers' last, predicted) into prior slot ``i``."""
    _copy_into(buf.prior[i], buf.x)
    _copy_into(buf.prior_bias[i], buf.bias)
    _copy_into(buf.prior_base[i], buf.p_base)
    _copy_into(buf.prior_joint[i], buf.p_joint)


@kernel
def _runs_forward_from(plan: EstimatorPlan, k: int) -> bool:
    """Whether a late sample can be of step ``k``: a run forward would start from its prior."""
    for c in range(plan.period.shape[0]):
        if plan.latency[c] > 0 and k % plan.period[c] == 0:
            return True
    return False


@kernel
def estimate_step(plan: EstimatorPlan, buf: EstimatorBuffers, work: EstimatorWork, k: int,
                  y: np.ndarray) -> int:
    """The estimate of step ``k`` from the sensors' reading ``y`` into ``buf``; a status.

    0: done (``buf.x`` and its covariance are step k's); 1: ``k`` is not the step after
    the last; 2: the last step has no command. Nothing changes unless 0. ``work``: the
    workspace (:func:`new_work`).

    A late sample of step ``j`` corrects step j's prior; the filter then runs forward to
    step ``k - 1`` with the rates buffered when each step came, and predicts step k with
    the model's rate at that new estimate of step ``k - 1``: the model is evaluated once
    per step (module docstring). The estimate is formed in place, in ``buf.x`` and its
    covariance's blocks.
    """
    depth = buf.prior.shape[0]
    if k != buf.k[0] + 1:
        return 1
    s = k % depth
    last = (k - 1) % depth
    if k > 0 and buf.sent[last] == 0:
        return 2
    n_q = buf.p_joint.shape[0]
    for c in range(6):
        buf.taken[s, c] = 0
    buf.sent[s] = 0
    x, bias, pb, pj = buf.x, buf.bias, buf.p_base, buf.p_joint
    if k == 0:
        pb[:] = 0.0
        for c in range(4):
            for i in range(3):
                pb[3 * c + i, 3 * c + i] = plan.var[c, i]
        for i in range(3):
            pb[12 + i, 12 + i] = plan.bias_var
        pj[:] = 0.0
        for j in range(n_q):
            pj[j, 0, 0] = plan.var[4, j]
            pj[j, 1, 1] = plan.var[5, j]
        _copy_into(x, y)
        bias[:] = 0.0
        _keep_prior(buf, s)
        buf.k[0] = 0
        return 0
    first = (0, 3, 7 + n_q, 10 + n_q, 7, 13 + n_q)   # each channel's entries of x
    size = (3, 4, 3, 3, n_q, n_q)
    earliest = k
    for c in range(6):
        j = sample_step(k, plan.period[c], plan.latency[c])
        if j < 0:
            continue
        for e in range(first[c], first[c] + size[c]):
            buf.sample[j % depth, e] = y[e]
        buf.taken[j % depth, c] = 1
        earliest = min(earliest, j)
    if earliest < k:                          # step k - 1 again, from the earliest sample's
        i = earliest % depth
        _copy_into(x, buf.prior[i])
        _copy_into(bias, buf.prior_bias[i])
        _copy_into(pb, buf.prior_base[i])
        _copy_into(pj, buf.prior_joint[i])
        correct_into(plan, x, bias, pb, pj, buf.sample[i], buf.taken[i], buf.nis, work)
        for step in range(earliest + 1, k):
            i = step % depth
            predict_into(plan, x, bias, pb, pj, buf.rate[(step - 1) % depth], x, bias, pb,
                         pj, work)
            if _runs_forward_from(plan, step):
                _keep_prior(buf, i)
            correct_into(plan, x, bias, pb, pj, buf.sample[i], buf.taken[i], buf.nis, work)
    rate = buf.rate[last]
    _copy_into(rate, model_rate(plan, x, buf.command[last]))
    predict_into(plan, x, bias, pb, pj, rate, x, bias, pb, pj, work)
    if _runs_forward_from(plan, k):
        _keep_prior(buf, s)
    correct_into(plan, x, bias, pb, pj, buf.sample[s], buf.taken[s], buf.nis, work)
    buf.k[0] = k
    return 0


class EstimateSnapshot(NamedTuple):
    """What a step of :func:`estimate_step` leaves that the same step taken again needs.

    The last estimate, its covariance's blocks, the last channels' NIS and the last step
    (the shapes of :class:`EstimatorBuffers`' ``x, bias, p_base, p_joint, nis, k``). The
    rest that a step writes, the same step taken again writes again with the same values:
    its own slot (prior, samples, flags), the late samples' values in their slots, the
    priors it runs forward to from the earliest late sample, whose own prior it never writes
    (a latency is below the buffers' depth), and the last step's rate.
    """

    x: np.ndarray
    bias: np.ndarray
    p_base: np.ndarray
    p_joint: np.ndarray
    nis: np.ndarray
    k: np.ndarray


def estimate_snapshot(buf: EstimatorBuffers) -> EstimateSnapshot:
    """A zeroed :class:`EstimateSnapshot` for the buffers ``buf``."""
    return EstimateSnapshot(np.zeros_like(buf.x), np.zeros_like(buf.bias),
                            np.zeros_like(buf.p_base), np.zeros_like(buf.p_joint),
                            np.zeros_like(buf.nis), np.zeros_like(buf.k))


@kernel
def _copy_estimate(dst: EstimateSnapshot | EstimatorBuffers,
                   src: EstimatorBuffers | EstimateSnapshot) -> None:
    """The :class:`EstimateSnapshot` fields of ``src`` into those of ``dst``."""
    _copy_into(dst.x, src.x)
    _copy_into(dst.bias, src.bias)
    _copy_into(dst.p_base, src.p_base)
    _copy_into(dst.p_joint, src.p_joint)
    _copy_into(dst.nis, src.nis)
    dst.k[0] = src.k[0]


@kernel
def keep_estimate(buf: EstimatorBuffers, snap: EstimateSnapshot) -> None:
    """The buffers' :class:`EstimateSnapshot` into ``snap``, before a step to be undone.

    :func:`restore_estimate` undoes the step.
    """
    _copy_estimate(snap, buf)


@kernel
def restore_estimate(buf: EstimatorBuffers, snap: EstimateSnapshot) -> None:
    """The buffers back to :func:`keep_estimate`'s ``snap``: the step after it is undone."""
    _copy_estimate(buf, snap)


@kernel
def record_command(buf: EstimatorBuffers, u: np.ndarray, low: np.ndarray, high: np.ndarray
                   ) -> None:
    """The command ``u`` (n_u,) sent at the last estimated step, clipped to ``[low, high]``.

    The next :func:`estimate_step` predicts with it (:meth:`StateEstimator.command`).
    """
    s = buf.k[0] % buf.command.shape[0]
    for i in range(u.shape[0]):
        buf.command[s, i] = min(max(u[i], low[i]), high[i])
    buf.sent[s] = 1


class StateEstimator:
    """The state estimate the controller and the supervisor use (module docstring).

    Call :meth:`estimate` at every step k, in order from 0, with the sensors' reading of
    that step, then :meth:`command` with what the controller sent; the next
    :meth:`estimate` predicts with it.

    Parameters
    ----------
    model : the controller's nominal model (constant current).
    sensors : the scenario's ``world.sensors`` (None: every channel exact).
    h : control step [s].
    settings : the process noise (:class:`~eely_model.scenario.EstimationOptions`; its
        ``filter`` is not read here).
    """

    def __init__(self, model: EelyModel, sensors: Mapping[str, SensorChannel] | None, h: float,
                 settings: EstimationOptions | None = None) -> None:
        if not (math.isfinite(h) and h > 0.0):
            raise ControllerError(f"h: the control step must be a number > 0 s, got {h!r}")
        if not model.constant_current:
            raise ControllerError("estimation: the controller's model must have a constant "
                                  "current (its nominal water)")
        self.model = model
        self.n_q = n_q = model.n_joints
        self.h = float(h)
        self.u_min, self.u_max = model.params.input_bounds()
        """(n_u,) the nominal actuator limits the predictions clip the commands to."""
        self.settings = s = settings if settings is not None else EstimationOptions()
        sensors = sensors or {}
        var = np.empty((6, n_q))
        period = np.ones(6, dtype=np.int64)
        latency = np.zeros(6, dtype=np.int64)
        for c, name in enumerate(CHANNELS):
            ch = sensors.get(name)
            std = EXACT_STD if ch is None or ch.noise_std <= 0.0 else float(ch.noise_std)
            var[c] = std * std
            if ch is not None:
                period[c], latency[c] = ch.period_steps, ch.latency_steps
        dvl = sensors.get("linear_velocity")
        bias_var = 0.0 if dvl is None else float(dvl.bias_std) ** 2
        bias_a = 1.0 if dvl is None else math.exp(-self.h / float(dvl.bias_time_constant))
        q_base = np.zeros(15)
        q_base[6:9] = self.h * s.linear_acceleration ** 2
        q_base[9:12] = self.h * s.angular_acceleration ** 2
        q_base[12:15] = bias_var * (1.0 - bias_a * bias_a)
        v_c, v_c_dot = model.stage_currents(0.0, self.h)
        floats, ints = model.packed
        self.plan = EstimatorPlan(floats, ints, v_c[0].copy(), v_c_dot[0].copy(), self.h,
                                  q_base, self.h * s.joint_acceleration ** 2, var, period,
                                  latency, bias_a, bias_var)
        self.depth = int(latency.max()) + 1
        self.work = new_work()
        """The filter's workspace (:class:`EstimatorWork`)."""
        self.reset()

    def reset(self) -> None:
        """Back to before step 0."""
        d, n_x, n_q = self.depth, self.model.n_state, self.n_q
        self.buffers = EstimatorBuffers(
            np.zeros(n_x), np.zeros(3), np.zeros((15, 15)), np.zeros((n_q, 2, 2)),
            np.zeros((d, n_x)), np.zeros((d, 3)), np.zeros((d, 15, 15)),
            np.zeros((d, n_q, 2, 2)), np.zeros((d, n_x)),
            np.zeros((d, 6), dtype=np.int64), np.zeros((d, self.model.n_inputs)),
            np.zeros(d, dtype=np.int64), np.zeros((d, n_x)), np.full(6, np.nan),
            np.array([-1], dtype=np.int64))

    @property
    def k(self) -> int:
        """The last estimated step (-1 before the first)."""
        return int(self.buffers.k[0])

    @property
    def x(self) -> np.ndarray:
        """The last estimate ``x_hat[k|k]`` (n_x,), a copy."""
        return self.buffers.x.copy()

    @property
    def bias(self) -> np.ndarray:
        """The last estimate of the linear-velocity sensor's bias ``b`` (3,) [m/s].

        In the base frame; a copy (0 for a channel without a declared bias).
        """
        return self.buffers.bias.copy()

    @property
    def bias_cov(self) -> np.ndarray:
        """The covariance (3, 3) of :attr:`bias`'s error [m^2 s^-2]."""
        return self.buffers.p_base[12:, 12:].copy()

    @property
    def n_d(self) -> int:
        """Size of the state's error (:meth:`error`): 12 for the base, 2 per joint."""
        return 12 + 2 * self.n_q

    @property
    def cov(self) -> np.ndarray:
        """The last estimate's error covariance (n_d, n_d) in :meth:`error`'s order.

        The state's part of the filter's covariance: the bias's rows are :attr:`bias_cov`.
        """
        n = self.n_q
        out = np.zeros((self.n_d, self.n_d))
        b = self.buffers
        out[:6, :6] = b.p_base[:6, :6]
        out[:6, 6 + n:12 + n] = b.p_base[:6, 6:12]
        out[6 + n:12 + n, :6] = b.p_base[6:12, :6]
        out[6 + n:12 + n, 6 + n:12 + n] = b.p_base[6:12, 6:12]
        for j in range(n):
            for r, rr in ((0, 6 + j), (1, 12 + n + j)):
                for c, cc in ((0, 6 + j), (1, 12 + n + j)):
                    out[rr, cc] = b.p_joint[j, r, c]
        return out

    @property
    def nis(self) -> dict[str, float]:
        """Each channel's normalised innovation squared at its last correction."""
        return {name: float(v) for name, v in zip(CHANNELS, self.buffers.nis, strict=True)}

    def estimate(self, k: int, y: np.ndarray) -> np.ndarray:
        """The estimate ``x_hat[k|k]`` (n_x,) from the sensors' reading ``y`` of step ``k``.

        Raises
        ------
        ControllerError
            if steps come out of order, step ``k - 1`` had no :meth:`command`, or ``y`` is
            not a finite state vector.
        """
        y = np.asarray(y, dtype=float)
        if y.shape != (self.model.n_state,) or not np.all(np.isfinite(y)):
            raise ControllerError(f"estimation: the reading must be {self.model.n_state} "
                                  f"finite numbers, got shape {y.shape}")
        status = estimate_step(self.plan, self.buffers, self.work, int(k), y)
        if status == 1:
            raise ControllerError(f"estimation: step {k} after step {self.k} (in order from 0)")
        if status == 2:
            raise ControllerError(f"estimation: step {k - 1} has no command (call command())")
        return self.buffers.x.copy()

    def command(self, u: np.ndarray) -> None:
        """What the controller sent at the last estimated step (n_u,): the next prediction's.

        The prediction takes it clipped to the nominal actuator limits
        (:meth:`~eely_model.parameters.ModelParameters.input_bounds`): no actuator delivers
        more, and a command beyond them (the study's allocation does not bound its answer)
        would otherwise predict accelerations the vehicle never has.
        """
        if self.k < 0:
            raise ControllerError("estimation: command() before the first estimate()")
        u = np.asarray(u, dtype=float)
        if u.shape != (self.model.n_inputs,):
            raise ControllerError(f"estimation: the command must have {self.model.n_inputs} "
                                  f"entries, got shape {u.shape}")
        record_command(self.buffers, u, self.u_min, self.u_max)

    def error(self, truth: np.ndarray) -> np.ndarray:
        """The error state (n_d,) taking the estimate to ``truth``.

        ``[dt; dtheta; dq; dnu; dq_dot]``: after the pose, the layout of ``x[7:]``.
        """
        x = self.buffers.x
        out = np.empty(self.n_d)
        out[0:3] = truth[0:3] - x[0:3]
        out[3:6] = rotation_error(x[3:7], truth[3:7])
        out[6:] = truth[7:] - x[7:]
        return out
