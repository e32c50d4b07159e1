"""The imperfect world of a scenario (SPEC 11): the ``world`` section, validated.

The world is felt by the plant and its sensors only; the controller keeps its nominal model
and gains. This module is the schema (pure data, file units converted to SI and radians);
the plant side draws and applies it (``eely_sim_node.world``). Sections, each optional:

``seed``
    Integer in [0, 2**63): picks every random draw (parameters, current, sensor noise).
``uncertainty``
    Per-link factors on mass, rotational inertia, added-mass coefficient ``C_a``, added-mass
    ratio ``alpha`` and each drag coefficient; the buoyancy ratio B/W; offsets of the centres
    of gravity and buoyancy [m]; per-thruster gain and axis misalignment [deg]. Each is a
    fixed number or a distribution (:class:`Distribution`).
``current``
    Gauss-Markov speed [m/s], direction and elevation [deg] (:class:`GaussMarkov`), and an
    optional linear depth profile.
``actuators``
    Saturation, first-order lag, rate limit (values from the parameter file's
    ``actuator_limits`` unless overridden here) and scheduled faults (:class:`Fault`).
``sensors``
    Per channel (:data:`SENSOR_CHANNELS`): white noise, Gauss-Markov bias, update rate and
    latency (:class:`SensorChannel`).

Every fault raises :class:`~eely_model.errors.ScenarioError` naming the field
(``world.current.speed.std``) and the allowed range.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from eely_model.errors import ScenarioError
from eely_model.fields import keyed_mapping as _keyed
from eely_model.fields import number as _number

DISTRIBUTIONS = ("fixed", "uniform", "normal", "truncated_normal")
"""Kinds of :class:`Distribution`."""


@dataclass(frozen=True)
class Distribution:
    """A scalar quantity: fixed, or drawn i.i.d. for each element it applies to.

    Attributes
    ----------
    kind : one of :data:`DISTRIBUTIONS`.
    a, b : ``fixed``: value, unused; ``uniform``: low, high; ``normal`` and
        ``truncated_normal``: mean, standard deviation.
    low, high : the truncation bounds of ``truncated_normal`` (the support of ``uniform``).
    """

    kind: str
    a: float
    b: float = 0.0
    low: float = -math.inf
    high: float = math.inf

    @property
    def support(self) -> tuple[float, float]:
        """Smallest interval holding every draw."""
        if self.kind == "fixed":
            return (self.a, self.a)
        if self.kind == "normal":
            return (-math.inf, math.inf) if self.b > 0 else (self.a, self.a)
        return (self.low, self.high)


@dataclass(frozen=True)
class Uncertainty:
    """Parameter uncertainty of the plant's model (factors are multiplicative, [-]).

    ``None`` leaves a quantity at its nominal value. Offsets are added in each link's frame
    [m]; the misalignment tilts each thruster's axis by two angles [rad] about the two axes
    perpendicular to it; the buoyancy ratio replaces the parameter file's.
    """

    mass: Distribution | None = None
    inertia: Distribution | None = None
    added_mass: Distribution | None = None
    added_mass_ratio: Distribution | None = None
    drag: Distribution | None = None
    buoyancy_ratio: Distribution | None = None
    center_of_gravity: Distribution | None = None
    center_of_buoyancy: Distribution | None = None
    thruster_gain: Distribution | None = None
    thruster_misalignment: Distribution | None = None


UNCERTAINTY_FIELDS: dict[str, tuple[str, float, float, float]] = {
    # file key: (attribute, scale to SI, allowed low, allowed high) in file units
    "mass": ("mass", 1.0, 0.1, 10.0),
    "inertia": ("inertia", 1.0, 0.1, 10.0),
    "added_mass": ("added_mass", 1.0, 0.0, 10.0),
    "added_mass_ratio": ("added_mass_ratio", 1.0, 0.0, 10.0),
    "drag": ("drag", 1.0, 0.0, 10.0),
    "buoyancy_ratio": ("buoyancy_ratio", 1.0, 0.5, 1.5),
    "center_of_gravity_m": ("center_of_gravity", 1.0, -0.1, 0.1),
    "center_of_buoyancy_m": ("center_of_buoyancy", 1.0, -0.1, 0.1),
    "thruster_gain": ("thruster_gain", 1.0, 0.0, 2.0),
    "thruster_misalignment_deg": ("thruster_misalignment", math.pi / 180.0, -10.0, 10.0),
}
"""The ``world.uncertainty`` keys: attribute, file unit -> SI factor, allowed range."""


@dataclass(frozen=True)
class GaussMarkov:
    """First-order Gauss-Markov process [SPEC 11] in SI units.

    ``x[k+1] = m + e^(-h/T) (x[k] - m) + s sqrt(1 - e^(-2h/T)) n[k]``, clipped to
    ``[low, high]``; ``x[0]`` is drawn from the stationary law (clipped). ``std = 0`` is the
    constant ``mean``.
    """

    mean: float
    std: float = 0.0
    time_constant: float = 60.0
    low: float = -math.inf
    high: float = math.inf


@dataclass(frozen=True)
class CurrentModel:
    """The water's velocity: ``v_c^n = V_c [cos a cos b, cos a sin b, sin a]`` (NED).

    Attributes
    ----------
    speed : V_c [m/s]; direction : b, from north towards east [rad]; elevation : a,
        positive down [rad].
    depth_gradient : g [1/m] of ``V_c(z) = V_c max(0, 1 + g (z - z_ref))``, evaluated at
        the base's depth at the start of each step (0: uniform water).
    reference_depth : z_ref [m].
    """

    speed: GaussMarkov
    direction: GaussMarkov = GaussMarkov(0.0)
    elevation: GaussMarkov = GaussMarkov(0.0)
    depth_gradient: float = 0.0
    reference_depth: float = 0.0


@dataclass(frozen=True)
class Fault:
    """A scheduled actuator fault from time ``t`` [s] on.

    ``kind`` ``thruster``: thruster ``index`` (0-based) delivers ``efficiency`` in [0, 1]
    of its force (0: dead). ``kind`` ``joint``: joint ``index`` is stuck at its angle.
    """

    kind: str
    index: int
    t: float
    efficiency: float = 0.0


@dataclass(frozen=True)
class ActuatorModel:
    """Which actuator effects are on, value overrides (None: the parameter file's), faults.

    Attributes
    ----------
    saturation, lag, rate_limit : the effects.
    thrust_min, thrust_max : thruster force limits [N]; torque_max : joint torque limit [N m].
    time_constant : thruster lag T_T [s]; rate : thruster rate limit [N/s].
    faults : in time order.
    """

    saturation: bool = True
    lag: bool = True
    rate_limit: bool = False
    thrust_min: float | None = None
    thrust_max: float | None = None
    torque_max: float | None = None
    time_constant: float | None = None
    rate: float | None = None
    faults: tuple[Fault, ...] = ()


SENSOR_CHANNELS: dict[str, tuple[str, float, str]] = {
    # file key: (channel, file unit -> SI, state part)
    "position": ("position", 1.0, "t_b"),
    "attitude_deg": ("attitude", math.pi / 180.0, "p_b"),
    "linear_velocity": ("linear_velocity", 1.0, "v_b"),
    "angular_velocity_deg_s": ("angular_velocity", math.pi / 180.0, "w_b"),
    "joint_angle_deg": ("joint_angle", math.pi / 180.0, "q"),
    "joint_rate_deg_s": ("joint_rate", math.pi / 180.0, "q_dot"),
}
"""The ``world.sensors`` channels: name, file unit -> SI factor, the state part measured
(base position in NED [m]; base attitude as a small body-frame rotation [rad]; base linear
and angular velocity in the base frame; joint angles and rates)."""


@dataclass(frozen=True)
class SensorChannel:
    """One measured channel: ``y = x + b + n`` in SI units.

    Attributes
    ----------
    noise_std : std of the white noise n [SI].
    bias_std, bias_time_constant : stationary std [SI] and time constant [s] of the
        Gauss-Markov bias b.
    period_steps : update period in control steps (sample and hold; 1 = every step).
    latency_steps : delay of the measurement in control steps.
    """

    noise_std: float = 0.0
    bias_std: float = 0.0
    bias_time_constant: float = 100.0
    period_steps: int = 1
    latency_steps: int = 0


@dataclass(frozen=True)
class World:
    """A validated ``world`` section (SI units inside)."""

    seed: int = 0
    uncertainty: Uncertainty | None = None
    current: CurrentModel | None = None
    actuators: ActuatorModel | None = None
    sensors: dict[str, SensorChannel] | None = None

    def __hash__(self) -> int:
        return hash((self.seed, self.uncertainty, self.current, self.actuators,
                     tuple(sorted((self.sensors or {}).items()))))


# --------------------------------------------------------------------------- parsing

_WORLD_KEYS = {"seed", "uncertainty", "current", "actuators", "sensors"}
_CURRENT_KEYS = {"speed", "direction_deg", "elevation_deg", "depth_gradient_per_m",
                 "reference_depth_m"}
_GM_KEYS = {"mean", "std", "time_constant_s", "min", "max"}
_ACTUATOR_KEYS = {"saturation", "lag", "rate_limit", "thrust_min_n", "thrust_max_n",
                  "torque_max_nm", "time_constant_s", "rate_limit_n_s", "faults"}
_FAULT_KEYS = {"thruster", "joint", "t", "efficiency", "stuck"}
_SENSOR_KEYS = {"noise_std", "bias_std", "bias_time_constant_s", "rate_hz", "latency_steps"}


def _flag(v: Any, field: str) -> bool:
    if not isinstance(v, bool):
        raise ScenarioError(field, f"must be true or false, got {v!r}")
    return v


def distribution(v: Any, field: str, low: float, high: float, scale: float = 1.0
                 ) -> Distribution:
    """Parse a quantity: a number (fixed) or ``{dist: ..., ...}`` (file units x ``scale``).

    Every draw must lie in ``[low, high]`` (file units): a normal law, unbounded, is only
    accepted where the range is; otherwise use ``truncated_normal``.
    """
    if not isinstance(v, Mapping):
        return Distribution("fixed", _number(v, field, low, high) * scale)
    kind = v.get("dist")
    if kind not in DISTRIBUTIONS[1:]:
        raise ScenarioError(f"{field}.dist", f"must be one of {', '.join(DISTRIBUTIONS[1:])} "
                            f"(or give a number), got {kind!r}")
    keys = {"uniform": {"low", "high"}, "normal": {"mean", "std"},
            "truncated_normal": {"mean", "std", "low", "high"}}[kind]
    _keyed(v, field, keys | {"dist"})
    for k in sorted(keys):
        if k not in v:
            raise ScenarioError(f"{field}.{k}", f"missing (a {kind} law takes "
                                f"{', '.join(sorted(keys))})")
    if kind == "uniform":
        lo = _number(v["low"], f"{field}.low", low, high)
        hi = _number(v["high"], f"{field}.high", lo, high)
        return Distribution(kind, lo * scale, hi * scale, lo * scale, hi * scale)
    std = _number(v["std"], f"{field}.std", 0.0, max(high - low, 0.0))
    if kind == "normal":
        if std > 0 and (math.isfinite(low) or math.isfinite(high)):
            raise ScenarioError(f"{field}.dist", f"a normal law is unbounded and draws must "
                                f"lie in [{low:g}, {high:g}]: use truncated_normal")
        mean = _number(v["mean"], f"{field}.mean", low, high)
        return Distribution(kind, mean * scale, std * scale)
    lo = _number(v["low"], f"{field}.low", low, high)
    hi = _number(v["high"], f"{field}.high", lo, high, low_open=True)
    mean = _number(v["mean"], f"{field}.mean", lo, hi)
    if std <= 0:
        raise ScenarioError(f"{field}.std", f"must be in (0, {high - low:g}] for a truncated "
                            f"normal law, got {std:g}")
    return Distribution(kind, mean * scale, std * scale, lo * scale, hi * scale)


def _gauss_markov(v: Any, field: str, low: float, high: float, scale: float) -> GaussMarkov:
    if not isinstance(v, Mapping):
        return GaussMarkov(_number(v, field, low, high) * scale, 0.0, 60.0, low * scale,
                           high * scale)
    _keyed(v, field, _GM_KEYS)
    if "mean" not in v:
        raise ScenarioError(f"{field}.mean", "missing")
    lo = _number(v.get("min", low), f"{field}.min", low, high)
    hi = _number(v.get("max", high), f"{field}.max", lo, high)
    mean = _number(v["mean"], f"{field}.mean", lo, hi)
    std = _number(v.get("std", 0.0), f"{field}.std", 0.0, high - low)
    tc = _number(v.get("time_constant_s", 60.0), f"{field}.time_constant_s", 0.0, 1e6,
              low_open=True)
    return GaussMarkov(mean * scale, std * scale, tc, lo * scale, hi * scale)


def _current(v: Any, field: str) -> CurrentModel:
    m = _keyed(v, field, _CURRENT_KEYS)
    if "speed" not in m:
        raise ScenarioError(f"{field}.speed", "missing (a number [m/s] or a Gauss-Markov "
                            "mapping {mean, std, time_constant_s, min, max})")
    rad = math.pi / 180.0
    return CurrentModel(
        speed=_gauss_markov(m["speed"], f"{field}.speed", 0.0, 5.0, 1.0),
        direction=_gauss_markov(m.get("direction_deg", 0.0), f"{field}.direction_deg",
                                -360.0, 360.0, rad),
        elevation=_gauss_markov(m.get("elevation_deg", 0.0), f"{field}.elevation_deg",
                                -90.0, 90.0, rad),
        depth_gradient=_number(m.get("depth_gradient_per_m", 0.0),
                            f"{field}.depth_gradient_per_m", -10.0, 10.0),
        reference_depth=_number(m.get("reference_depth_m", 0.0), f"{field}.reference_depth_m",
                             -1e4, 1e4))


def _index(v: Any, field: str, names: tuple[str, ...], what: str) -> int:
    if isinstance(v, str) and v in names:
        return names.index(v)
    if isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= len(names):
        return v - 1
    raise ScenarioError(field, f"must be a {what} name ({', '.join(names)}) or number in "
                        f"[1, {len(names)}], got {v!r}")


def _fault(v: Any, field: str, thrusters: tuple[str, ...],
           joints: tuple[str, ...]) -> Fault:
    m = _keyed(v, field, _FAULT_KEYS)
    if ("thruster" in m) == ("joint" in m):
        raise ScenarioError(field, "give exactly one of thruster and joint")
    t = _number(m.get("t"), f"{field}.t", 0.0, 1e6)
    if "thruster" in m:
        if "stuck" in m:
            raise ScenarioError(f"{field}.stuck", "only a joint gets stuck; a thruster takes "
                                "an efficiency")
        eff = _number(m.get("efficiency", 0.0), f"{field}.efficiency", 0.0, 1.0)
        return Fault("thruster", _index(m["thruster"], f"{field}.thruster", thrusters,
                                        "thruster"), t, eff)
    if "efficiency" in m:
        raise ScenarioError(f"{field}.efficiency", "a joint fault is stuck: true")
    if m.get("stuck", True) is not True:
        raise ScenarioError(f"{field}.stuck", f"must be true (the only joint fault), got "
                            f"{m.get('stuck')!r}")
    return Fault("joint", _index(m["joint"], f"{field}.joint", joints, "joint"), t)


def _actuators(v: Any, field: str, thrusters: tuple[str, ...],
               joints: tuple[str, ...]) -> ActuatorModel:
    m = _keyed(v, field, _ACTUATOR_KEYS)

    def opt(key: str, low: float, high: float, low_open: bool = False) -> float | None:
        return None if key not in m else _number(m[key], f"{field}.{key}", low, high, low_open)

    thrust_min = opt("thrust_min_n", -1e4, 0.0)
    thrust_max = opt("thrust_max_n", 0.0, 1e4, low_open=True)
    faults_raw = m.get("faults", [])
    if not isinstance(faults_raw, list):
        raise ScenarioError(f"{field}.faults", f"must be a list of faults, got {faults_raw!r}")
    faults = tuple(sorted((_fault(f, f"{field}.faults[{i}]", thrusters, joints)
                           for i, f in enumerate(faults_raw)), key=lambda f: f.t))
    return ActuatorModel(
        saturation=_flag(m.get("saturation", True), f"{field}.saturation"),
        lag=_flag(m.get("lag", True), f"{field}.lag"),
        rate_limit=_flag(m.get("rate_limit", False), f"{field}.rate_limit"),
        thrust_min=thrust_min, thrust_max=thrust_max,
        torque_max=opt("torque_max_nm", 0.0, 1e4, low_open=True),
        time_constant=opt("time_constant_s", 0.0, 10.0),
        rate=opt("rate_limit_n_s", 0.0, 1e6, low_open=True), faults=faults)


def _sensors(v: Any, field: str, step: float) -> dict[str, SensorChannel]:
    m = _keyed(v, field, set(SENSOR_CHANNELS))
    out = {}
    rate_max = 1.0 / step
    for key, raw in m.items():
        name, scale, _ = SENSOR_CHANNELS[key]
        f = f"{field}.{key}"
        c = _keyed(raw, f, _SENSOR_KEYS)
        rate = _number(c.get("rate_hz", rate_max), f"{f}.rate_hz", 0.0, rate_max * (1 + 1e-9),
                    low_open=True)
        period = max(1, round(rate_max / rate))
        if abs(period * rate - rate_max) > 1e-6 * rate_max:
            raise ScenarioError(f"{f}.rate_hz", f"must divide the control rate {rate_max:g} Hz "
                                f"into whole steps (e.g. {rate_max / period:g}), got {rate:g}")
        lat = c.get("latency_steps", 0)
        if isinstance(lat, bool) or not isinstance(lat, int) or not 0 <= lat <= 10_000:
            raise ScenarioError(f"{f}.latency_steps", f"must be an integer in [0, 10000], "
                                f"got {lat!r}")
        out[name] = SensorChannel(
            noise_std=_number(c.get("noise_std", 0.0), f"{f}.noise_std", 0.0, 1e3) * scale,
            bias_std=_number(c.get("bias_std", 0.0), f"{f}.bias_std", 0.0, 1e3) * scale,
            bias_time_constant=_number(c.get("bias_time_constant_s", 100.0),
                                    f"{f}.bias_time_constant_s", 0.0, 1e6, low_open=True),
            period_steps=period, latency_steps=lat)
    return out


def world_from_dict(data: Any, step: float, thrusters: tuple[str, ...],
                    joints: tuple[str, ...], field: str = "world") -> World:
    """Validate a ``world`` mapping (file units) into a :class:`World`.

    ``thrusters`` and ``joints`` are the names faults may refer to; ``step`` [s] bounds the
    sensor rates.
    """
    m = _keyed(data, field, _WORLD_KEYS)
    seed = m.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise ScenarioError(f"{field}.seed", f"must be an integer in [0, 2^63), got {seed!r}")
    unc = None
    if "uncertainty" in m:
        u = _keyed(m["uncertainty"], f"{field}.uncertainty", set(UNCERTAINTY_FIELDS))
        unc = Uncertainty(**{attr: distribution(u[key], f"{field}.uncertainty.{key}", lo, hi,
                                                scale)
                             for key, (attr, scale, lo, hi) in UNCERTAINTY_FIELDS.items()
                             if key in u})
    return World(
        seed=seed, uncertainty=unc,
        current=_current(m["current"], f"{field}.current") if "current" in m else None,
        actuators=(_actuators(m["actuators"], f"{field}.actuators", thrusters,
                              joints) if "actuators" in m else None),
        sensors=_sensors(m["sensors"], f"{field}.sensors", step) if "sensors" in m else None)
