"""State estimation between the sensors and the controller (SPEC 15).

An error-state Kalman filter on the whole state ``x = [t_b; p_b; q; nu_b; q_dot]``:

- **prediction** with the controller's nominal model and the command it sent,
  ``x_hat[k+1|k] = f(x_hat[k|k], u[k])`` (the model's own integrator step,
  :meth:`~eely_model.model.EelyModel.step`), and the error covariance through the
  kinematic linearisation ``P[k+1|k] = F P[k|k] F^T + Q`` below;
- **correction** by each sensor channel (SPEC 11) when it gives a new sample, at its own
  rate, with the channel's white-noise variance as ``R``;
- **latency**: a sample taken at step ``k - d`` and given at step k corrects the estimate of
  step ``k - d``; the filter then runs forward again to k from its buffered priors, commands
  and samples (re-prediction, not a linearised shortcut), so a late sample ends where it
  would have had it come on time.

The error state (``n_d = 12 + 2 n_q``) is ``delta = [dt (3); dtheta (3); dq (n_q); dnu (6);
dq_dot (n_q)]``: the position error in NED [m], the attitude error as a small rotation in the
base frame, ``p = p_hat (x) exp(dtheta / 2)`` [rad], then the joints and velocities as they
are. Apart from the attitude, ``delta[6:]`` has the layout of ``x[7:]``.

Error dynamics over a step h (first order; the model's accelerations are taken as exact,
what they miss is the process noise): ``F = I + h A`` with

    dt_dot = R(p) dv - R(p) [v]x dtheta,   dtheta_dot = -[w]x dtheta + dw,   dq_dot = dq_dot,

and a random walk of the velocities, ``Q = h diag(0, ..., s_v^2, s_w^2, s_qd^2)``: the
spectral densities of the accelerations the model does not predict
(:class:`EstimatorSettings`). The update is Joseph's form, which keeps ``P`` symmetric and
positive semi-definite [Bar-Shalom, Li and Kirubarajan 2001, 5.2.3].

A channel the scenario's ``world.sensors`` does not list carries the true value: it is
taken as measured at every step with a negligible variance (:data:`EXACT_STD`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from eely_model.layout import StateLayout
from eely_model.lie import quat_multiply, quat_to_rot
from eely_model.model import EelyModel
from eely_model.world import SENSOR_CHANNELS, SensorChannel
from eely_osf_controller.errors import ControllerError

EXACT_STD = 1e-9
"""Standard deviation [SI] given to a channel the sensors report without error."""

CHANNELS = tuple(name for name, _, _ in SENSOR_CHANNELS.values())
"""The sensor channels, in the order the filter applies a step's samples."""


@dataclass(frozen=True)
class EstimatorSettings:
    """The filter's process noise: what the nominal model does not predict.

    Attributes
    ----------
    linear_acceleration : spectral density ``s_v`` of the base's unpredicted linear
        acceleration [m s^-2 / sqrt(Hz)].
    angular_acceleration : ``s_w`` of its angular acceleration [rad s^-2 / sqrt(Hz)].
    joint_acceleration : ``s_qd`` of the joints' [rad s^-2 / sqrt(Hz)].
    """

    linear_acceleration: float = 0.05
    angular_acceleration: float = 0.05
    joint_acceleration: float = 0.2

    def __post_init__(self) -> None:
        for name in ("linear_acceleration", "angular_acceleration", "joint_acceleration"):
            value = getattr(self, name)
            if not (isinstance(value, float | int) and math.isfinite(value) and value >= 0.0):
                raise ControllerError(f"estimation.{name}: must be a number in [0, inf), "
                                      f"got {value!r}")


@dataclass(frozen=True)
class ChannelPlan:
    """Where a channel sits and when it gives a new sample.

    Attributes
    ----------
    name : the channel (:data:`CHANNELS`).
    rows : its entries of the error state ``delta``.
    std : (len(rows),) its white noise's standard deviation [SI].
    period, latency : sample every ``period`` steps, given ``latency`` steps late.
    """

    name: str
    rows: np.ndarray
    std: np.ndarray
    period: int
    latency: int

    def taken(self, k: int) -> int | None:
        """The step of the sample first given at step ``k``, or None if it gives none.

        As the sensors (SPEC 11): the sample of step ``j = P floor((k - L) / P)`` is given
        from step ``j + L``; before that, the sample of step 0 is given from step 0.
        """
        if k == 0:
            return 0
        j = k - self.latency
        if j > 0 and j % self.period == 0:
            return j
        return None


def channel_plans(lay: StateLayout, sensors: Mapping[str, SensorChannel] | None
                  ) -> tuple[ChannelPlan, ...]:
    """The plan of every channel (:data:`CHANNELS` order) for a scenario's sensors."""
    n = lay.n_q
    rows = {"position": np.arange(0, 3), "attitude": np.arange(3, 6),
            "joint_angle": np.arange(6, 6 + n), "linear_velocity": np.arange(6 + n, 9 + n),
            "angular_velocity": np.arange(9 + n, 12 + n),
            "joint_rate": np.arange(12 + n, 12 + 2 * n)}
    sensors = sensors or {}
    plans = []
    for name in CHANNELS:
        ch = sensors.get(name)
        idx = rows[name]
        if ch is None or ch.noise_std <= 0.0:
            std = np.full(len(idx), EXACT_STD)
        else:
            std = np.full(len(idx), float(ch.noise_std))
        plans.append(ChannelPlan(name, idx, std, 1 if ch is None else ch.period_steps,
                                 0 if ch is None else ch.latency_steps))
    return tuple(plans)


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rotation_error(p_hat: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``dtheta`` (3,) [rad] with ``p = p_hat (x) exp(dtheta / 2)`` (the shorter way round)."""
    conj = np.array([p_hat[0], -p_hat[1], -p_hat[2], -p_hat[3]])
    d = quat_multiply(conj, p)
    if d[0] < 0.0:
        d = -d
    s = math.sqrt(d[1] ** 2 + d[2] ** 2 + d[3] ** 2)
    if s == 0.0:
        return np.zeros(3)
    return (2.0 * math.atan2(s, d[0]) / s) * d[1:]


def apply_error(lay: StateLayout, x: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """``x`` corrected by the error state ``delta`` (module docstring): a new array."""
    out = x.copy()
    out[lay.t_b] += delta[0:3]
    dth = delta[3:6]
    angle = math.sqrt(float(dth @ dth))
    if angle > 0.0:
        dq = np.concatenate([[math.cos(0.5 * angle)], math.sin(0.5 * angle) / angle * dth])
        p = quat_multiply(x[lay.p_b], dq)
        out[lay.p_b] = p / math.sqrt(float(p @ p))
    out[lay.p_b.stop:] += delta[6:]
    return out


def joseph_update(p: np.ndarray, rows: np.ndarray, r: np.ndarray, var: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, float]:
    """One Kalman correction by a measurement of the entries ``rows`` of the error state.

    ``H`` selects ``rows``; ``S = H P H^T + R``, ``K = P H^T S^-1``, the correction
    ``K r`` and ``P+ = (I - K H) P (I - K H)^T + K R K^T`` (Joseph's form).

    Parameters
    ----------
    p : (n_d, n_d) prior covariance. rows : (m,) measured entries. r : (m,) innovation.
    var : (m,) the measurement noise's variances (``R`` diagonal).

    Returns
    -------
    (correction (n_d,), posterior covariance (n_d, n_d), the normalised innovation
    squared ``r^T S^-1 r``).
    """
    s = p[np.ix_(rows, rows)] + np.diag(var)
    ph = p[:, rows]
    gain = np.linalg.solve(s, ph.T).T                         # K = P H^T S^-1 (S symmetric)
    ikh = np.eye(p.shape[0])
    ikh[:, rows] -= gain
    post = ikh @ p @ ikh.T + (gain * var) @ gain.T
    return gain @ r, 0.5 * (post + post.T), float(r @ np.linalg.solve(s, r))


@dataclass
class _Step:
    """What the filter keeps of one past step to run forward from it again."""

    prior: np.ndarray
    cov: np.ndarray
    samples: dict[str, np.ndarray]
    command: np.ndarray | None = None


class StateEstimator:
    """The state estimate the controller and the supervisor use (module docstring).

    Call :meth:`estimate` at every step k, in order from 0, with the sensors' reading of
    that step, then :meth:`command` with what the controller sent; the next
    :meth:`estimate` predicts with it.

    Parameters
    ----------
    model : the controller's nominal model (its integrator and its current).
    sensors : the scenario's ``world.sensors`` (None: every channel exact).
    h : control step [s].
    settings : the process noise (:class:`EstimatorSettings`).
    """

    def __init__(self, model: EelyModel, sensors: Mapping[str, SensorChannel] | None, h: float,
                 settings: EstimatorSettings | None = None) -> None:
        if not (math.isfinite(h) and h > 0.0):
            raise ControllerError(f"h: the control step must be a number > 0 s, got {h!r}")
        self.model = model
        self.lay = StateLayout(model.n_joints)
        self.h = float(h)
        self.settings = settings if settings is not None else EstimatorSettings()
        self.plans = channel_plans(self.lay, sensors)
        self.n_d = 12 + 2 * self.lay.n_q
        self.depth = max(plan.latency for plan in self.plans) + 1
        s = self.settings
        n = self.lay.n_q
        q = np.zeros(self.n_d)
        q[6 + n:9 + n] = s.linear_acceleration ** 2
        q[9 + n:12 + n] = s.angular_acceleration ** 2
        q[12 + n:] = s.joint_acceleration ** 2
        self.q = self.h * q
        self.reset()

    def reset(self) -> None:
        """Back to before step 0."""
        self.k = -1
        self.x = np.zeros(self.lay.n_x)
        self.cov = np.zeros((self.n_d, self.n_d))
        self.nis: dict[str, float] = {}
        self._past: list[_Step] = []            # steps k - depth + 1 ... k, oldest first

    def transition(self, x: np.ndarray) -> np.ndarray:
        """``F = I + h A`` (n_d, n_d) of the error dynamics at ``x`` (module docstring)."""
        lay, n, h = self.lay, self.lay.n_q, self.h
        rot = quat_to_rot(x[lay.p_b])
        v, w = x[lay.v_b], x[lay.omega_b]
        f = np.eye(self.n_d)
        f[0:3, 6 + n:9 + n] = h * rot
        f[0:3, 3:6] = -h * rot @ _skew(v)
        f[3:6, 3:6] -= h * _skew(w)
        f[3:6, 9 + n:12 + n] = h * np.eye(3)
        f[6:6 + n, 12 + n:] = h * np.eye(n)
        return f

    def _innovation(self, name: str, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        lay = self.lay
        if name == "position":
            return y[lay.t_b] - x[lay.t_b]
        if name == "attitude":
            return rotation_error(x[lay.p_b], y[lay.p_b])
        part = {"joint_angle": lay.q, "linear_velocity": lay.v_b,
                "angular_velocity": lay.omega_b, "joint_rate": lay.q_dot}[name]
        return y[part] - x[part]

    def _correct(self, x: np.ndarray, cov: np.ndarray, samples: Mapping[str, np.ndarray]
                 ) -> tuple[np.ndarray, np.ndarray]:
        for plan in self.plans:
            y = samples.get(plan.name)
            if y is None:
                continue
            r = self._innovation(plan.name, x, y)
            delta, cov, nis = joseph_update(cov, plan.rows, r, plan.std ** 2)
            x = apply_error(self.lay, x, delta)
            self.nis[plan.name] = nis
        return x, cov

    def _predict(self, k: int, x: np.ndarray, cov: np.ndarray, u: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Prior of step ``k + 1`` from the posterior of step k and its command."""
        f = self.transition(x)
        x_next = self.model.step(k * self.h, x, u, self.h)
        return x_next, f @ cov @ f.T + np.diag(self.q)

    def estimate(self, k: int, y: np.ndarray) -> np.ndarray:
        """The estimate ``x_hat[k|k]`` (n_x,) from the sensors' reading ``y`` of step ``k``.

        Raises
        ------
        ControllerError
            if steps come out of order, or step ``k - 1`` had no :meth:`command`.
        """
        if k != self.k + 1:
            raise ControllerError(f"estimation: step {k} after step {self.k} (in order from 0)")
        y = np.asarray(y, dtype=float)
        if y.shape != (self.lay.n_x,):
            raise ControllerError(f"estimation: the reading must have {self.lay.n_x} entries, "
                                  f"got shape {y.shape}")
        self.nis = {}
        if k == 0:
            prior = y.copy()
            cov = np.zeros((self.n_d, self.n_d))
            for plan in self.plans:
                cov[plan.rows, plan.rows] = plan.std ** 2
            self._past = [_Step(prior, cov, {})]
            self.x, self.cov, self.k = prior, cov, 0
            return prior.copy()
        last = self._past[-1]
        if last.command is None:
            raise ControllerError(f"estimation: step {k - 1} has no command (call command())")
        prior, cov = self._predict(k - 1, self.x, self.cov, last.command)
        self._past.append(_Step(prior, cov, {}))
        if len(self._past) > self.depth:
            del self._past[0]
        earliest = k
        for plan in self.plans:
            j = plan.taken(k)
            if j is None:
                continue
            self._past[j - k - 1].samples[plan.name] = y.copy()
            earliest = min(earliest, j)
        x, cov = self._run_from(k, earliest)
        self.x, self.cov, self.k = x, cov, k
        return x.copy()

    def _run_from(self, k: int, j: int) -> tuple[np.ndarray, np.ndarray]:
        """The posterior of step ``k``, running the filter again from step ``j``'s prior."""
        first = len(self._past) - 1 - (k - j)
        step = self._past[first]
        x, cov = self._correct(step.prior, step.cov, step.samples)
        for i in range(first + 1, len(self._past)):
            before = self._past[i - 1]
            assert before.command is not None
            prior, pcov = self._predict(k - (len(self._past) - i), x, cov, before.command)
            self._past[i].prior, self._past[i].cov = prior, pcov
            x, cov = self._correct(prior, pcov, self._past[i].samples)
        return x, cov

    def command(self, u: np.ndarray) -> None:
        """What the controller sent at the last estimated step (n_u,): the next prediction's."""
        if self.k < 0:
            raise ControllerError("estimation: command() before the first estimate()")
        u = np.asarray(u, dtype=float)
        if u.shape != (self.model.n_inputs,):
            raise ControllerError(f"estimation: the command must have {self.model.n_inputs} "
                                  f"entries, got shape {u.shape}")
        self._past[-1].command = u.copy()

    def error(self, truth: np.ndarray) -> np.ndarray:
        """The error state ``delta`` (n_d,) taking the current estimate to ``truth``."""
        lay = self.lay
        out = np.empty(self.n_d)
        out[0:3] = truth[lay.t_b] - self.x[lay.t_b]
        out[3:6] = rotation_error(self.x[lay.p_b], truth[lay.p_b])
        out[6:] = truth[lay.p_b.stop:] - self.x[lay.p_b.stop:]
        return out
