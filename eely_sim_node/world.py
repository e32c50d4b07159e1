"""The imperfect world, plant side (SPEC 11): draws, water, actuators and sensors.

Pure and deterministic: every random number comes from the scenario's ``world.seed``, a
stream number and the step index only (:func:`stream_normals`), so that the node graph and
the in-process run see the same water, the same noise and the same faults, bit for bit,
whatever the order in which they ask.

- :func:`draw_parameters`: the plant's perturbed :class:`~eely_model.ModelParameters` and
  the values drawn (written to the bag's run info and ``metrics.json``).
- :class:`WorldCurrent`: Gauss-Markov speed and direction, linear in t between step
  instants, optionally scaled with depth.
- :class:`Actuators`: saturation, exact first-order lag, rate limit, gains, faults.
- :class:`Sensors`: ``y = x + b + n`` per channel, sample and hold, latency.
- :func:`world_step`: the checks of the state and the command, the actuators, the water,
  the plant's step (with the stuck joints held) and the sensors' reading of the new state
  in one compiled call, on a :class:`PlantRecord` (each object's record:
  :meth:`WorldCurrent.record`, :meth:`Actuators.record`, :meth:`Sensors.record`), as the
  plant takes them step by step and the in-process runner's blocks of steps in their loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, NamedTuple

import numpy as np

from eely_model.integrators import STAGE_TIMES, held_plant_step_packed, plant_step_packed
from eely_model.jit import inline_kernel, kernel
from eely_model.layout import StateLayout
from eely_model.linalg import all_finite, all_within
from eely_model.parameters import ActuatorLimits, HydroCoefficients, ModelParameters
from eely_model.world import (
    SENSOR_CHANNELS,
    ActuatorModel,
    CurrentModel,
    Distribution,
    GaussMarkov,
    SensorChannel,
    Uncertainty,
)

STAGE_FRACTIONS = np.array(STAGE_TIMES)
"""Stage instants of the plant's integrator as fractions of the step."""
BLOCK = 4096
"""Steps per block of random numbers: block b of stream s is drawn from (seed, s, b) alone."""
SENSOR_CHUNK = 1024
"""Steps of the sensors' errors made at a time: a block's normals are drawn a quarter at a
time, as the steps come (the same numbers: the generator fills its output in order), so a
run draws at most a chunk it does not use, and no step waits for a whole block's."""
STREAM_PARAMETERS = 0
STREAM_CURRENT = 1                 # + 0, 1, 2: speed, direction, elevation
STREAM_SENSORS = 8
DRAG_FIELDS = ("C_dx", "C_dc", "C_dphi", "C_dl", "beta", "gamma")
"""The drag coefficients a ``drag`` factor applies to (each drawn on its own)."""


def rng(seed: int, stream: int, block: int = 0) -> np.random.Generator:
    """The generator of one block of one stream (a pure function of its arguments)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(stream, block)))


def stream_normals(seed: int, stream: int, block: int, width: int) -> np.ndarray:
    """Standard normals (BLOCK, width) of steps ``block * BLOCK ...`` of a stream."""
    return rng(seed, stream, block).standard_normal((BLOCK, width))


@kernel
def standard_normals(gen: np.random.Generator, out: np.ndarray) -> None:
    """Fill the C-contiguous float64 ``out`` with ``gen``'s standard normals, in order.

    The same numbers as ``gen.standard_normal(out=out)``, and ``gen`` left in the same
    state: numba's generator is its port of numpy's ziggurat, on the same bit generator (a
    test compares them number for number).
    """
    flat = out.reshape(-1)
    for k in range(flat.shape[0]):
        flat[k] = gen.standard_normal()


def draw(dist: Distribution, gen: np.random.Generator, size: int) -> np.ndarray:
    """``size`` draws of ``dist`` (inverse-CDF for the truncated normal: exact, one uniform)."""
    if dist.kind == "fixed":
        return np.full(size, dist.a)
    if dist.kind == "uniform":
        return gen.uniform(dist.a, dist.b, size)
    if dist.kind == "normal":
        return dist.a + dist.b * gen.standard_normal(size)
    from scipy.special import ndtr, ndtri  # imported when drawn: a node starts sooner
    lo = ndtr((dist.low - dist.a) / dist.b)
    hi = ndtr((dist.high - dist.a) / dist.b)
    x = dist.a + dist.b * ndtri(gen.uniform(lo, hi, size))
    return np.clip(x, dist.low, dist.high)


# --------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class WorldDraw:
    """The plant's parameters of a world and what was drawn for them.

    Attributes
    ----------
    params : the plant's model parameters.
    thruster_gain : (n_t,) delivered-force factor of each thruster [-].
    values : the drawn values, JSON-ready (per link, per thruster, and the buoyancy ratio).
    """

    params: ModelParameters
    thruster_gain: np.ndarray
    values: dict[str, Any]


def _tilt(direction: tuple[float, float, float], a: float, b: float
          ) -> tuple[float, float, float]:
    """``direction`` tilted by ``a`` and ``b`` [rad] about two axes perpendicular to it."""
    d = np.asarray(direction, dtype=float)
    helper = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(d, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    out = d * math.cos(a) * math.cos(b) + e1 * math.sin(a) * math.cos(b) + e2 * math.sin(b)
    out /= np.linalg.norm(out)
    return (float(out[0]), float(out[1]), float(out[2]))


def draw_parameters(params: ModelParameters, unc: Uncertainty | None, seed: int) -> WorldDraw:
    """The plant's parameters under ``unc``, drawn from ``seed`` (stream 0), and the draws.

    Draw order is fixed (field by field as listed in :class:`~eely_model.world.Uncertainty`,
    link by link), so a seed always gives the same vehicle. Factors multiply the nominal
    value; the buoyancy ratio replaces it; offsets are added to r_g and r_b [m]; two tilt
    angles per thruster turn its axis.
    """
    n, n_t = params.n_links, params.n_thrusters
    gain = np.ones(n_t)
    if unc is None:
        return WorldDraw(params, gain, {})
    gen = rng(seed, STREAM_PARAMETERS)
    values: dict[str, Any] = {}
    links = list(params.links)

    def take(name: str, size: int) -> np.ndarray | None:
        dist = getattr(unc, name)
        if dist is None:
            return None
        got = draw(dist, gen, size)
        values[name] = got.tolist()
        return got

    mass = take("mass", n)
    inertia = take("inertia", n)
    added = take("added_mass", n)
    ratio = take("added_mass_ratio", n)
    drag = take("drag", n * len(DRAG_FIELDS))
    buoy = take("buoyancy_ratio", 1)
    cog = take("center_of_gravity", 3 * n)
    cob = take("center_of_buoyancy", 3 * n)
    g = take("thruster_gain", n_t)
    tilt = take("thruster_misalignment", 2 * n_t)
    if drag is not None:
        values["drag"] = {f: drag[k::len(DRAG_FIELDS)].tolist()
                          for k, f in enumerate(DRAG_FIELDS)}
    for key, arr in (("center_of_gravity", cog), ("center_of_buoyancy", cob)):
        if arr is not None:
            values[key] = arr.reshape(n, 3).tolist()
    if tilt is not None:                    # reported in degrees, as the file gives them
        del values["thruster_misalignment"]
        values["thruster_misalignment_deg"] = np.degrees(tilt).reshape(n_t, 2).tolist()
    for i, link in enumerate(links):
        h = link.hydrodynamics
        coeff: dict[str, float] = {}
        if added is not None:
            coeff["C_a"] = h.C_a * float(added[i])
        if ratio is not None:
            coeff["alpha"] = h.alpha * float(ratio[i])
        if drag is not None:
            for k, f in enumerate(DRAG_FIELDS):
                coeff[f] = getattr(h, f) * float(drag[i * len(DRAG_FIELDS) + k])
        hydro: HydroCoefficients = replace(h, **coeff)
        r_g, r_b = link.center_of_gravity, link.center_of_buoyancy
        if cog is not None:
            r_g = tuple(float(a + b) for a, b in zip(r_g, cog[3 * i:3 * i + 3], strict=True))  # type: ignore[assignment]
        if cob is not None:
            r_b = tuple(float(a + b) for a, b in zip(r_b, cob[3 * i:3 * i + 3], strict=True))  # type: ignore[assignment]
        links[i] = replace(link, hydrodynamics=hydro, center_of_gravity=r_g,
                           center_of_buoyancy=r_b,
                           mass=link.mass * (float(mass[i]) if mass is not None else 1.0),
                           inertia_factor=float(inertia[i]) if inertia is not None else 1.0)
    thrusters = list(params.thrusters)
    if tilt is not None:
        for k, t in enumerate(thrusters):
            thrusters[k] = replace(t, direction=_tilt(t.direction, float(tilt[2 * k]),
                                                      float(tilt[2 * k + 1])))
    out = replace(params, links=tuple(links), thrusters=tuple(thrusters))
    if buoy is not None:
        out = out.with_environment(buoyancy_ratio=float(buoy[0]))
        values["buoyancy_ratio"] = float(buoy[0])
    if g is not None:
        gain = g.copy()
    return WorldDraw(out, gain, values)


# --------------------------------------------------------------------------- Gauss-Markov


class GaussMarkovSeries:
    """One Gauss-Markov process sampled at the step instants (SPEC 11), by step index.

    ``x[0] = clip(m + s n[0])``, ``x[k+1] = clip(m + e^(-h/T) (x[k] - m) + s sqrt(1 -
    e^(-2h/T)) n[k+1])`` with ``n`` the normals of ``(seed, stream)``; blocks are computed
    in order when first asked for.

    Memory stays flat over a run of any length: the series keeps the last value of every
    block computed (8 bytes a block, where each block goes on from its predecessor's) and
    the :data:`KEPT_BLOCKS` blocks asked for last. An older block asked for again is
    computed again from its predecessor's last value: the same values, bit for bit.
    """

    KEPT_BLOCKS = 2
    """Blocks kept whole (the water's stages need a block and the next one's first value)."""

    def __init__(self, gm: GaussMarkov, h: float, seed: int, stream: int) -> None:
        self.gm = gm
        self.seed = seed
        self.stream = stream
        self.a = math.exp(-h / gm.time_constant)
        self.c = gm.std * math.sqrt(1.0 - self.a * self.a)
        self._ends: list[float] = []                  # the last value of blocks 0, 1, ...
        self._kept: dict[int, np.ndarray] = {}        # the blocks asked for last, in order

    def _compute(self, b: int) -> np.ndarray:
        """Block ``b`` from its normals and block ``b - 1``'s last value (known)."""
        gm = self.gm
        n = np.ascontiguousarray(stream_normals(self.seed, self.stream, b, 1)[:, 0])
        first = b == 0
        last = 0.0 if first else self._ends[b - 1]
        values = gauss_markov_block(n, first, last, gm.mean, gm.std, self.a, self.c, gm.low,
                                    gm.high)
        if b == len(self._ends):
            self._ends.append(float(values[-1]))
        return values

    def block(self, b: int) -> np.ndarray:
        """Values (BLOCK,) of steps ``b * BLOCK ...`` (read-only)."""
        kept = self._kept.get(b)
        if kept is not None:
            return kept
        while len(self._ends) < b:                    # the blocks before, for their ends
            self._compute(len(self._ends))
        values = self._compute(b)
        values.flags.writeable = False
        self._kept[b] = values
        while len(self._kept) > self.KEPT_BLOCKS:     # the one asked for first goes
            del self._kept[next(iter(self._kept))]
        return values

    def at(self, k: int) -> float:
        """The value at step ``k``."""
        return float(self.block(k // BLOCK)[k % BLOCK])

    def series(self, steps: int) -> np.ndarray:
        """Values (steps,) of steps 0 ... steps - 1."""
        blocks = [self.block(b) for b in range((steps + BLOCK - 1) // BLOCK)]
        return np.concatenate(blocks)[:steps] if blocks else np.zeros(0)


@kernel
def gauss_markov_block(n: np.ndarray, first: bool, last: float, m: float, std: float, a: float,
                       c: float, lo: float, hi: float) -> np.ndarray:
    """One block of :class:`GaussMarkovSeries` from its normals ``n`` (BLOCK,).

    ``first``: the series' first block, ``x[0] = clip(m + std n[0])``; else it goes on from
    the previous block's ``last`` value, in one compiled loop.
    """
    out = np.empty(n.shape[0])
    start = 0
    x = last
    if first:
        x = min(max(m + std * n[0], lo), hi)
        out[0] = x
        start = 1
    for k in range(start, n.shape[0]):
        x = min(max(m + a * (x - m) + c * n[k], lo), hi)
        out[k] = x
    return out


class WorldCurrent:
    """The water's velocity of a world (SPEC 11), inertial NED frame [m/s].

    ``v_c^n[k] = V_c[k] [cos a cos b, cos a sin b, sin a]`` at step instants, linear in t in
    between (``v_c_dot`` its slope); with a depth gradient the speed is scaled by
    ``max(0, 1 + g (z - z_ref))`` at the base depth z at the start of the step.
    """

    def __init__(self, model: CurrentModel, h: float, seed: int) -> None:
        self.model = model
        self.h = h
        self.speed = GaussMarkovSeries(model.speed, h, seed, STREAM_CURRENT)
        self.direction = GaussMarkovSeries(model.direction, h, seed, STREAM_CURRENT + 1)
        self.elevation = GaussMarkovSeries(model.elevation, h, seed, STREAM_CURRENT + 2)
        self._block = -1
        self._v = np.zeros((BLOCK + 1, 3))
        self._stage_v = np.zeros((BLOCK, 3, 3))
        self._stage_dv = np.zeros((BLOCK, 3, 3))

    def _velocities(self, b: int) -> np.ndarray:
        v = self.speed.block(b)
        a = self.elevation.block(b)
        d = self.direction.block(b)
        ca = np.cos(a)
        return np.stack([v * ca * np.cos(d), v * ca * np.sin(d), v * np.sin(a)], axis=1)

    def _load(self, b: int) -> None:
        """Stage currents and rates of every step of block ``b`` (computed once per block)."""
        v = np.concatenate([self._velocities(b), self._velocities(b + 1)[:1]])
        dv = v[1:] - v[:-1]
        fr = STAGE_FRACTIONS
        self._v = v
        self._stage_v = np.ascontiguousarray(v[:-1, None, :] + fr[None, :, None] * dv[:, None, :])
        self._stage_dv = np.ascontiguousarray(np.repeat((dv / self.h)[:, None, :], fr.size,
                                                        axis=1))
        self._block = b

    def velocity(self, k: int) -> np.ndarray:
        """``v_c^n`` (3,) at step ``k``, without the depth scaling [m/s]."""
        if k // BLOCK != self._block:
            self._load(k // BLOCK)
        return self._v[k % BLOCK]

    def stage_block(self, k: int, depth: float) -> tuple[np.ndarray, np.ndarray, int, float]:
        """``(v, dv, i, f)``: :meth:`stages` is ``(v[i] f, dv[i] f)``, each (3, 3).

        ``v``, ``dv`` (BLOCK, 3, 3): the block's stage currents and rates unscaled; ``f``
        the depth scaling at ``depth`` (1 without a profile: ``v[i] * 1.0`` is ``v[i]``).
        """
        if k // BLOCK != self._block:
            self._load(k // BLOCK)
        m = self.model
        f = depth_factor(m.depth_gradient, m.reference_depth, depth)
        return self._stage_v, self._stage_dv, k % BLOCK, f

    def record(self, k: int) -> WaterRecord:
        """The water from step ``k`` to the end of its block (:data:`BLOCK` steps)."""
        if k // BLOCK != self._block:
            self._load(k // BLOCK)
        m = self.model
        return WaterRecord(self._stage_v, self._stage_dv, k % BLOCK, True, m.depth_gradient,
                           m.reference_depth)

    def stages(self, k: int, depth: float) -> tuple[np.ndarray, np.ndarray]:
        """Current (3, 3) and its rate (3, 3) at the stage times ``t_k + (0, 1/2, 3/4) h``.

        Linear between ``v_c[k]`` and ``v_c[k+1]``, scaled at the base depth ``depth`` [m]
        (NED z) when the water has a profile.
        """
        v, dv, i, f = self.stage_block(k, depth)
        if self.model.depth_gradient != 0.0:
            return scaled_stages(v, dv, i, f)
        return v[i], dv[i]


@kernel
def depth_factor(gradient: float, reference_depth: float, z: float) -> float:
    """The current's depth scaling ``max(0, 1 + g (z - z_ref))`` at the depth ``z`` [m].

    1 without a gradient (``g = 0``). ``f if f > 0 else 0`` is Python's ``max(0.0, f)``
    for every float, -0.0 and NaN included.
    """
    if gradient == 0.0:
        return 1.0
    f = 1.0 + gradient * (z - reference_depth)
    return f if f > 0.0 else 0.0


@kernel
def scaled_stages(stage_v: np.ndarray, stage_dv: np.ndarray, i: int, f: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """``(stage_v[i] f, stage_dv[i] f)``, each (3, 3): one call instead of two numpy's."""
    return stage_v[i] * f, stage_dv[i] * f


class WaterRecord(NamedTuple):
    """The water over a plant record's steps (:func:`world_step`).

    Attributes
    ----------
    stage_v, stage_dv : (rows, 3, 3) the current and its rate at each step's stage times,
        unscaled [m/s, m/s^2] (inertial frame).
    row : the row of the record's first step.
    flowing : one row per step (a world current); else the one row of still water.
    gradient, reference_depth : the depth profile ``max(0, 1 + g (z - z_ref))`` (g = 0:
        none) [1/m, m].
    """

    stage_v: np.ndarray
    stage_dv: np.ndarray
    row: int
    flowing: bool
    gradient: float
    reference_depth: float


def still_water(v_c: np.ndarray) -> WaterRecord:
    """The :class:`WaterRecord` of a constant current ``v_c`` (3,) [m/s]."""
    v = np.tile(np.asarray(v_c, dtype=float), (1, 3, 1))
    return WaterRecord(v, np.zeros((1, 3, 3)), 0, False, 0.0, 0.0)


# --------------------------------------------------------------------------- actuators


class Actuators:
    """What the actuators deliver for a command (SPEC 11), step by step.

    Thrusters: ``f_sat = clip(f_cmd, f_min, f_max)``; lag, exact over the step with the
    set-point held, ``f[k+1] = f_sat + e^(-h/T_T) (f[k] - f_sat)``; rate limit
    ``|f[k+1] - f[k]| <= r h``; delivered ``gain * eta(t) * f[k+1]`` held over step k
    (``T_T = 0``: ``f[k+1] = f_sat``, the ideal thruster). Joints: ``clip(tau, +-tau_max)``;
    a stuck joint's torque is the plant's to set (:class:`~eely_sim_node.plant.Plant`).

    Parameters
    ----------
    model : the effects and faults; ``None``: ideal actuators (gains only).
    limits : the parameter file's values (``model``'s overrides win).
    gain : (n_t,) delivered-force factor of each thruster.
    h_ns : step [ns].
    """

    def __init__(self, model: ActuatorModel | None, limits: ActuatorLimits, gain: np.ndarray,
                 n_joints: int, h_ns: int) -> None:
        m = model or ActuatorModel(saturation=False, lag=False)
        self.model = m
        n_t = gain.size
        self.n_t = n_t
        self.n_q = n_joints
        h = h_ns / 1e9
        pick = (lambda own, default: default if own is None else own)  # noqa: E731
        self.f_min = pick(m.thrust_min, limits.thrust_min)
        self.f_max = pick(m.thrust_max, limits.thrust_max)
        self.tau_max = pick(m.torque_max, limits.torque_max)
        tc = pick(m.time_constant, limits.time_constant)
        self.time_constant = tc
        self.decay = math.exp(-h / tc) if m.lag and tc > 0 else 0.0
        self.rate = pick(m.rate, limits.rate)
        self.max_change = self.rate * h
        self.gain = gain.astype(float)
        self.u_min = np.concatenate([np.full(n_t, self.f_min), np.full(n_joints, -self.tau_max)])
        self.u_max = np.concatenate([np.full(n_t, self.f_max), np.full(n_joints, self.tau_max)])
        self.thruster_faults = [(_fault_step(f.t, h_ns), f.index, f.efficiency)
                                for f in m.faults if f.kind == "thruster"]
        self.joint_faults = [(_fault_step(f.t, h_ns), f.index)
                             for f in m.faults if f.kind == "joint"]
        self.identity = (not m.saturation and not m.lag and not m.rate_limit
                         and not m.faults and bool(np.all(self.gain == 1.0)))
        self.fault_steps = sorted({step for step, *_ in self.thruster_faults}
                                  | {step for step, _ in self.joint_faults})
        self.reset()

    def reset(self) -> None:
        """Thrusters at rest, every fault undone."""
        self.f = np.zeros(self.n_t)
        self.eta = np.ones(self.n_t)
        self.scale = self.gain.copy()
        self._next_fault = 0
        self.next_fault_step = self.fault_steps[0] if self.fault_steps else -1

    def efficiency(self, k: int) -> np.ndarray:
        """``eta`` (n_t,) in force over step ``k`` (advances the fault schedule)."""
        faults = self.thruster_faults
        changed = False
        while self._next_fault < len(faults) and faults[self._next_fault][0] <= k:
            _, i, eff = faults[self._next_fault]
            self.eta[i] = eff
            self._next_fault += 1
            changed = True
        if changed:
            self.scale = self.gain * self.eta
        return self.eta

    def due(self, k: int) -> bool:
        """Whether a fault is due by step ``k`` that :meth:`advance_faults` has not applied.

        A thruster's efficiency or a joint's brake.
        """
        return 0 <= self.next_fault_step <= k

    def advance_faults(self, k: int) -> list[int]:
        """Apply every fault due by step ``k``; the joints stuck over step ``k``."""
        self.efficiency(k)
        later = [step for step in self.fault_steps if step > k]
        self.next_fault_step = later[0] if later else -1
        return self.stuck(k)

    def stuck(self, k: int) -> list[int]:
        """Indices of the joints stuck over step ``k``."""
        return [i for step, i in self.joint_faults if step <= k]

    def apply(self, k: int, u: np.ndarray) -> np.ndarray:
        """Delivered ``[forces (n_t); torques (n_q)]`` over step ``k`` for the command ``u``."""
        if self.identity:
            return u
        return deliver(u, *self.deliver_args(k))

    def deliver_args(self, k: int) -> tuple[np.ndarray, np.ndarray, bool, np.ndarray, float,
                                              bool, float, np.ndarray]:
        """:func:`deliver`'s arguments after ``u`` for step ``k``, the fault schedule advanced.

        ``u_min, u_max, saturate, f, decay, rate_limit, max_change, scale``.
        """
        if self._next_fault < len(self.thruster_faults):
            self.efficiency(k)
        m = self.model
        return (self.u_min, self.u_max, m.saturation, self.f, self.decay, m.rate_limit,
                self.max_change, self.scale)

    def record(self, stuck: np.ndarray, q_held: np.ndarray) -> ActuatorRecord:
        """The actuators as :func:`world_step` takes them, the faults applied so far.

        ``stuck`` (int64) and ``q_held`` [rad]: the joints held by their brakes and the
        angles they stopped at (the plant's). The thrusters' state :attr:`f` is advanced
        in place by the steps.
        """
        m = self.model
        return ActuatorRecord(self.identity, m.saturation, self.u_min, self.u_max,
                              self.scale, self.f, self.decay, m.rate_limit, self.max_change,
                              stuck, q_held)


class ActuatorRecord(NamedTuple):
    """The actuators over a plant record's steps (:func:`world_step`).

    Attributes
    ----------
    ideal : the command is delivered as it is (no saturation, lag, rate limit or gain).
    saturate : thrusters to [u_min, u_max], joints to +-tau_max.
    u_min, u_max : (n_u,) the limits. scale : (n_t,) each thruster's gain times efficiency.
    thrust : (n_t,) the thrusters' forces f [N] (the lag's state), advanced in place by
        every step that stays within the plant's bounds.
    decay : ``e^(-h/T_T)`` (0: no lag). rate_limit : whether ``|f_dot| <= r``;
        max_change : ``r h`` [N].
    stuck : (n_s,) int64 the joints held by their brakes; q_held : (n_s,) their angles.
    """

    ideal: bool
    saturate: bool
    u_min: np.ndarray
    u_max: np.ndarray
    scale: np.ndarray
    thrust: np.ndarray
    decay: float
    rate_limit: bool
    max_change: float
    stuck: np.ndarray
    q_held: np.ndarray


def ideal_actuators(n_t: int) -> ActuatorRecord:
    """The :class:`ActuatorRecord` of the perfect world (the command as it is)."""
    none = np.zeros(0)
    return ActuatorRecord(True, False, none, none, np.ones(n_t), np.zeros(n_t), 0.0, False,
                          0.0, np.zeros(0, dtype=np.int64), none)


@kernel
def deliver(u: np.ndarray, u_min: np.ndarray, u_max: np.ndarray, saturate: bool,
            f: np.ndarray, decay: float, rate_limit: bool, max_change: float,
            scale: np.ndarray) -> np.ndarray:
    """:meth:`Actuators.apply`'s arithmetic: the delivered input; ``f`` (n_t,) updated.

    ``f_sat = clip(u, u_min, u_max)``; ``f_new = f_sat + decay (f - f_sat)`` [SPEC 11];
    ``|f_new - f| <= max_change``; delivered ``scale * f_new``, torques ``clip(tau)``.
    """
    n_t = f.shape[0]
    out = u.copy()
    if saturate:
        for i in range(u.shape[0]):
            out[i] = min(max(u[i], u_min[i]), u_max[i])
    for i in range(n_t):
        f_sat = out[i]
        f_new = f_sat + decay * (f[i] - f_sat) if decay > 0.0 else f_sat
        if rate_limit:
            f_new = f[i] + min(max(f_new - f[i], -max_change), max_change)
        f[i] = f_new
        out[i] = scale[i] * f_new
    return out


def _fault_step(t: float, h_ns: int) -> int:
    """The first step whose instant is at or after ``t`` [s]."""
    t_ns = round(t * 1e9)
    return -(-t_ns // h_ns)


# --------------------------------------------------------------------------- sensors


class Sensors:
    """What the navigation system gives (SPEC 11): ``y = x + b + n`` per channel.

    Each channel (:data:`~eely_model.world.SENSOR_CHANNELS`) adds a Gauss-Markov bias b
    (stationary from the start) and white noise n, drawn at every step from the stream of
    ``(seed, 8)``; attitude errors are a small body-frame rotation, ``p (x) exp(dtheta / 2)``.
    Then sample and hold (a channel updates every ``period_steps``) and latency: the value
    given at step k is the held value of step ``k - latency`` (the first one before that).
    Channels not listed carry the true value.

    The error vector has the state's layout (n_x entries, zero on the quaternion) followed
    by the attitude error dtheta (3): one vector operation per step adds every channel.
    """

    def __init__(self, channels: dict[str, SensorChannel], lay: StateLayout, h: float,
                 seed: int) -> None:
        self.lay = lay
        self.seed = seed
        n_x = lay.n_x
        self.n_e = n_e = n_x + 3
        where = {"t_b": [lay.t_b.start + i for i in range(3)],
                 "p_b": [n_x, n_x + 1, n_x + 2],
                 "v_b": [lay.nu_b.start + i for i in range(3)],
                 "w_b": [lay.nu_b.start + 3 + i for i in range(3)],
                 "q": list(range(lay.q.start, lay.q.stop)),
                 "q_dot": list(range(lay.q_dot.start, lay.q_dot.stop))}
        self.noise = np.zeros(n_e)
        self.bias_std = np.zeros(n_e)
        self.bias_a = np.ones(n_e)
        self.bias_c = np.zeros(n_e)
        period = np.ones(n_x, dtype=np.int64)
        latency = np.zeros(n_x, dtype=np.int64)
        for name, _, part in SENSOR_CHANNELS.values():
            ch = channels.get(name)
            if ch is None:
                continue
            idx = where[part]
            a = math.exp(-h / ch.bias_time_constant)
            self.noise[idx] = ch.noise_std
            self.bias_std[idx] = ch.bias_std
            self.bias_a[idx] = a
            self.bias_c[idx] = ch.bias_std * math.sqrt(1.0 - a * a)
            held = list(range(lay.p_b.start, lay.p_b.stop)) if part == "p_b" else idx
            period[held] = ch.period_steps
            latency[held] = ch.latency_steps
        self.biased = bool(np.any(self.bias_std > 0))
        self.period = period
        self.latency = latency
        self.depth = int((latency + period).max())   # oldest sample still given: k - L - P + 1
        self.shifted = bool(np.any(period > 1) or np.any(latency > 0))
        self.reset()

    def reset(self) -> None:
        """Back to step 0: the bias restarts from its first draw, the history is empty."""
        self._chunk = -1
        self._gen: np.random.Generator | None = None     # the generator of the chunk's block
        n_x = self.lay.n_x
        # a chunk's buffers, filled in place by every chunk (:meth:`_load`)
        self._normals = np.zeros((SENSOR_CHUNK, 2 * self.n_e))
        self._e = np.zeros((SENSOR_CHUNK, self.n_e))
        self._errors = np.zeros((SENSOR_CHUNK, n_x))
        self._rows = np.zeros((SENSOR_CHUNK, n_x), dtype=np.int64)
        self._rotations = np.zeros((SENSOR_CHUNK, 4))
        self._bias_end = np.zeros(self.n_e)
        self.k = -1
        self.history = np.zeros((self.depth, self.lay.n_x))
        self.last = np.zeros(self.lay.n_x)
        self._rotate = False

    def _load(self, c: int) -> None:
        """Errors of every step of chunk ``c`` (:data:`SENSOR_CHUNK` steps, in order).

        Chunk c holds steps ``c * SENSOR_CHUNK ...`` of block ``b = c * SENSOR_CHUNK //
        BLOCK``: its rows of :func:`stream_normals` ``(seed, 8, b)``, drawn from the
        block's generator after the chunks before them. The bias runs ``b[k] = a b[k-1] +
        c n1[k]`` from ``b[0] = s n1[0]`` (stationary), with the white noise in one
        compiled pass (:func:`sensor_errors`); the attitude errors become the rotations
        ``exp(dtheta / 2)``, and each entry's given value the row of the step it was taken
        at (:func:`taken_rows`). Nothing of a chunk's size is allocated but the
        rotations: a chunk costs its normals and little more.
        """
        if c != self._chunk + 1:
            raise ValueError(f"sensors: chunk {c} after chunk {self._chunk} (in order)")
        b, part = divmod(c * SENSOR_CHUNK, BLOCK)
        if part == 0 or self._gen is None:
            self._gen = rng(self.seed, STREAM_SENSORS, b)
        n = self._normals
        standard_normals(self._gen, n)
        e = self._e
        sensor_errors(n, self.noise, self.bias_c, self.bias_std, self.bias_a, self._bias_end,
                      c == 0, self.biased, e, self._errors)
        dth = e[:, self.lay.n_x:]
        angle = np.sqrt(np.einsum("ij,ij->i", dth, dth))
        half = 0.5 * angle
        scale = np.divide(np.sin(half), angle, out=np.full_like(angle, 0.5), where=angle > 0)
        self._rotations = np.concatenate([np.cos(half)[:, None], dth * scale[:, None]], axis=1)
        self._rotate = bool(np.any(angle > 0))
        if self.shifted:                    # the step each entry's given value was taken at
            taken_rows(c * SENSOR_CHUNK, self.period, self.latency, self.depth, self._rows)
        # else unused by the kernel (every entry is now): the zeros of reset()
        self._chunk = c

    def measure(self, k: int, x: np.ndarray) -> np.ndarray:
        """The measured state (n_x,) given at step ``k`` for the true state ``x``.

        Steps come in order from 0 (a repeated ``k`` gives the same answer again).
        """
        if k == self.k:
            return self.last.copy()
        r = self.record(k)
        y = sense(x, r.errors, r.rotations, r.row, r.p0, r.rotate, r.shifted, r.history,
                  r.slot, r.rows)
        self.given(k, y)
        return y

    def record(self, k: int) -> SensorRecord:
        """The sensors from the reading of step ``k``, the next one (in order).

        The record serves to the end of the step's chunk (:data:`SENSOR_CHUNK` steps). The
        step counts as measured once :meth:`given` has its reading.
        """
        if k != self.k + 1:
            raise ValueError(f"sensors: step {k} after step {self.k} (steps go in order "
                             f"from 0; reset() to start again)")
        if k // SENSOR_CHUNK != self._chunk:
            self._load(k // SENSOR_CHUNK)
        return SensorRecord(True, self._errors, self._rotations, k % SENSOR_CHUNK,
                            k % self.depth, self.history, self._rows, self.lay.p_b.start,
                            self._rotate, self.shifted)

    def given(self, k: int, y: np.ndarray) -> None:
        """Step ``k``'s reading ``y`` (n_x,), computed from :meth:`step_args`'s arguments."""
        self.k = k
        self.last = y


class SensorRecord(NamedTuple):
    """The sensors over a plant record's steps (:func:`world_step`, :func:`sense`).

    Attributes
    ----------
    on : whether the world has sensors (else the reading is the true state).
    errors, rotations : (SENSOR_CHUNK, n_x) and (SENSOR_CHUNK, 4) the chunk's errors and
        attitude rotations. row : the row of the record's first reading.
    slot : the history slot of that reading. history : (depth, n_x) the readings kept for
        sample and hold and latency, written in place. rows : (SENSOR_CHUNK, n_x) int64
        each entry's history row per step (:func:`taken_rows`).
    p0 : where the base quaternion starts in x. rotate : whether any attitude error is
        nonzero. shifted : whether any channel holds or lags.
    """

    on: bool
    errors: np.ndarray
    rotations: np.ndarray
    row: int
    slot: int
    history: np.ndarray
    rows: np.ndarray
    p0: int
    rotate: bool
    shifted: bool


def no_sensors() -> SensorRecord:
    """The :class:`SensorRecord` of a world without sensors."""
    return SensorRecord(False, np.zeros((1, 1)), np.zeros((1, 4)), 0, 0, np.zeros((1, 1)),
                        np.zeros((1, 1), dtype=np.int64), 0, False, False)


@kernel
def sensor_errors(n: np.ndarray, noise: np.ndarray, bias_c: np.ndarray, bias_std: np.ndarray,
                  bias_a: np.ndarray, bias_end: np.ndarray, first: bool, biased: bool,
                  e: np.ndarray, errors: np.ndarray) -> None:
    """A block's errors ``e = noise n2 + bias`` (steps, n_e) and their state part, in place.

    ``n`` (steps, 2 n_e): the block's normals, ``[n1 | n2]``. The bias of channel j runs
    ``bias[k] = a_j bias[k-1] + d[k]``, ``d[k] = c_j n1[k, j]`` (``d[0] = s_j n1[0, j]``
    from 0 in the ``first`` block, else from ``a_j bias_end_j``); ``bias_end`` (n_e,)
    becomes the block's last bias. The recurrence's arithmetic, sign of zero included, is
    that of :func:`scipy.signal.lfilter` with ``b = [1]``, ``a = [1, -a_j]`` and
    ``zi = z0_j`` (its transposed direct form: ``y = z + 1 d``, ``z = 0 d - (-a) y``), and
    entry by entry the noise is added as numpy's ``noise * n2 + bias`` adds it: a test
    compares them byte for byte. ``errors`` (steps, n_x) receives ``e[:, :n_x]``.
    """
    steps = n.shape[0]
    n_e = noise.shape[0]
    n_x = errors.shape[1]
    z = np.empty(n_e)
    neg = np.empty(n_e)
    for j in range(n_e):
        neg[j] = -bias_a[j]
        z[j] = 0.0 if first else bias_a[j] * bias_end[j]
    for k in range(steps):
        for j in range(n_e):
            w = noise[j] * n[k, n_e + j]
            if biased:
                d = (bias_std[j] if first and k == 0 else bias_c[j]) * n[k, j]
                y = z[j] + 1.0 * d
                z[j] = d * 0.0 - y * neg[j]
                w = w + y
                if k == steps - 1:
                    bias_end[j] = y
            e[k, j] = w
        for j in range(n_x):
            errors[k, j] = e[k, j]


@kernel
def taken_rows(k0: int, period: np.ndarray, latency: np.ndarray, depth: int,
               rows: np.ndarray) -> None:
    """``rows[r, j]``: the history row holding entry j's value given at step ``k0 + r``.

    Sample and hold every ``period_j`` steps, ``latency_j`` steps late (the first sample
    before that): taken at ``P_j floor(max(k - L_j, 0) / P_j)``, kept in row
    ``taken mod depth`` (``depth >= P_j``). One division per entry and call (a chunk of
    the sensors), then the sample steps on by ``P_j`` (its row by ``P_j`` mod depth) as
    ``k - L_j`` reaches the next one. Integers: exact.
    """
    for j in range(rows.shape[1]):
        p = period[j]
        ks = k0 - latency[j]                   # k - L_j at r = 0
        taken = p * (max(ks, 0) // p)
        following = taken + p                  # where k - L_j takes the next sample
        row = taken % depth
        for r in range(rows.shape[0]):
            if ks + r >= following:
                following += p
                row += p
                if row >= depth:
                    row -= depth
            rows[r, j] = row


@kernel
def sense(x: np.ndarray, errors: np.ndarray, rotations: np.ndarray, i: int, p0: int,
          rotate: bool, shifted: bool, history: np.ndarray, slot: int, rows: np.ndarray
          ) -> np.ndarray:
    """:meth:`Sensors.measure`'s arithmetic: ``y = x + e`` and the attitude ``p (x) dq``.

    ``e = errors[i]``, ``dq = rotations[i]`` (the step's row of the block). Then, when
    ``shifted``, y is stored in ``history[slot]`` and each entry j is read back from
    ``history[rows[i, j]]`` (sample and hold, latency).
    """
    y = x + errors[i]                     # the quaternion entries of e are zero
    if rotate:                            # p (x) exp(dtheta / 2): unit times unit
        dq = rotations[i]
        w1, x1, y1, z1 = x[p0], x[p0 + 1], x[p0 + 2], x[p0 + 3]
        w2, x2, y2, z2 = dq[0], dq[1], dq[2], dq[3]
        y[p0] = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
        y[p0 + 1] = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
        y[p0 + 2] = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
        y[p0 + 3] = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    if not shifted:
        return y
    history[slot] = y
    out = np.empty_like(y)
    for j in range(y.shape[0]):
        out[j] = history[rows[i, j], j]
    return out


class PlantRecord(NamedTuple):
    """What the plant's step takes from step k0 on: the model, the world, the bounds.

    Made by :meth:`Plant.record <eely_sim_node.plant.Plant.record>`.

    Attributes
    ----------
    floats, ints : the plant's model packed (:func:`~eely_model.arrays.pack_kernel_model`).
    h : the step [s]. q0, qd0 : where q and q_dot start in x.
    bounds : (n_x,) a step is within them if ``|x_next_i| <= bounds_i`` for every entry.
    water, actuators, sensors : :class:`WaterRecord`, :class:`ActuatorRecord`,
        :class:`SensorRecord`.
    """

    floats: np.ndarray
    ints: np.ndarray
    h: float
    q0: int
    qd0: int
    bounds: np.ndarray
    water: WaterRecord
    actuators: ActuatorRecord
    sensors: SensorRecord


def plain(record: tuple[Any, ...]) -> tuple[Any, ...]:
    """A record as plain nested tuples: what the kernels' entry points take.

    numba types a plain tuple in C, a named one in Python (slower on every call); the
    kernels name it again on entry (:func:`named_plant`).
    """
    return tuple(plain(v) if isinstance(v, tuple) else v for v in record)


@inline_kernel
def named_plant(rec: tuple[Any, ...]) -> PlantRecord:
    """:func:`plain`'s tuple of a :class:`PlantRecord`, named again."""
    r = PlantRecord(*rec)
    return PlantRecord(r.floats, r.ints, r.h, r.q0, r.qd0, r.bounds, WaterRecord(*r.water),
                       ActuatorRecord(*r.actuators), SensorRecord(*r.sensors))


@kernel
def plant_step(rec: PlantRecord, i: int, x: np.ndarray, u: np.ndarray
               ) -> tuple[int, np.ndarray, bool]:
    """``(status, [x_next; applied; y_next], within)``: step ``k0 + i`` of the plant record.

    The checks of ``x`` and ``u`` (status 1: ``x`` not finite, 2: ``u`` not finite; then
    nothing is computed or advanced), the actuators (:func:`deliver`, or the command as it
    is), the water of the step's row scaled at the base depth (:func:`depth_factor`,
    :func:`scaled_stages`), the plant's step (:func:`plant_step_packed`, or with joints
    stuck :func:`held_plant_step_packed` and each held joint put back at its angle with zero
    rate), whether the new state is within ``rec.bounds``, and the sensors' reading of it
    (:func:`sense`; the true state without sensors). ``applied``: what the actuators
    delivered, the brakes' torques on the stuck joints. The thrusters' state and the
    sensors' history are advanced only by a step within the bounds (one that is not ends
    the run). The three come in one new array (n_x + n_u + n_x).
    """
    if not all_finite(x):
        return 1, x, False
    if not all_finite(u):
        return 2, x, False
    act = rec.actuators
    thrust = act.thrust.copy()
    if act.ideal:
        delivered = u.copy()
    else:
        delivered = deliver(u, act.u_min, act.u_max, act.saturate, thrust, act.decay,
                            act.rate_limit, act.max_change, act.scale)
    w = rec.water
    row = w.row + i if w.flowing else w.row
    v_c, v_c_dot = scaled_stages(w.stage_v, w.stage_dv, row,
                                 depth_factor(w.gradient, w.reference_depth, x[2]))
    if act.stuck.shape[0] == 0:
        x_next = plant_step_packed(rec.floats, rec.ints, x, delivered, rec.h, v_c, v_c_dot)
        applied = delivered
    else:                                  # the brake: the joint stays where it stopped
        x_next, applied = held_plant_step_packed(rec.floats, rec.ints, x, delivered, rec.h,
                                                 v_c, v_c_dot, act.stuck)
        for n in range(act.stuck.shape[0]):
            x_next[rec.q0 + act.stuck[n]] = act.q_held[n]
            x_next[rec.qd0 + act.stuck[n]] = 0.0
    within = all_within(x_next, rec.bounds)
    n_x = x_next.shape[0]
    n_u = applied.shape[0]
    out = np.empty(2 * n_x + n_u)
    out[:n_x] = x_next
    out[n_x:n_x + n_u] = applied
    sen = rec.sensors
    if not within or not sen.on:
        out[n_x + n_u:] = x_next
    else:
        out[n_x + n_u:] = sense(x_next, sen.errors, sen.rotations, sen.row + i, sen.p0,
                                sen.rotate, sen.shifted, sen.history,
                                (sen.slot + i) % sen.history.shape[0], sen.rows)
    if within:
        act.thrust[:] = thrust
    return 0, out, within


@kernel
def world_step(rec: tuple[Any, ...], i: int, x: np.ndarray, u: np.ndarray
               ) -> tuple[int, np.ndarray, bool]:
    """:func:`plant_step` for a :class:`PlantRecord` given as :func:`plain`'s tuple."""
    return plant_step(named_plant(rec), i, x, u)
