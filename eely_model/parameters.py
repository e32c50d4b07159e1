"""Model parameters: YAML file -> validated, frozen dataclasses.

The parameter file is read once, validated at this edge, and turned into immutable
dataclasses. Every fault (missing key, unknown key, value out of range, NaN, a thruster
on a link that does not exist, a zero-length direction or axis) raises
:class:`~eely_model.errors.ParameterError` naming the field and the allowed range.

The model is parametric: any number of links (>= 1), any joint-axis sequence and any
thruster layout given in the file are accepted, not only Eely's 9 links.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from eely_model.errors import ParameterError

Vector3 = tuple[float, float, float]

_AXES: dict[str, Vector3] = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


@dataclass(frozen=True)
class HydroCoefficients:
    """Slender-cylinder hydrodynamic coefficients of one link (SPEC 1, model-notes.md).

    Attributes
    ----------
    C_a : float
        Added-mass coefficient of the cross-section [-].
    C_dx, C_dphi, C_dc : float
        Nonlinear surge, roll and cross-flow drag coefficients [-].
    C_dl : float
        Linear cross-sectional drag coefficient [-].
    alpha, beta, gamma : float
        Added-mass ratio surge/heave, linear surge and linear roll drag ratios [-].
    """

    C_a: float
    C_dx: float
    C_dphi: float
    C_dc: float
    C_dl: float
    alpha: float
    beta: float
    gamma: float


@dataclass(frozen=True)
class Environment:
    """Fluid and gravity.

    Attributes
    ----------
    rho : float
        Fluid density [kg/m^3]; 0 is vacuum (no added mass, drag or buoyancy).
    gravity : float
        Gravitational acceleration [m/s^2] along inertial +z (NED, z down).
    buoyancy_ratio : float
        Scale of the buoyancy force rho V g of every link [-]; 1 is neutral for Eely.
    current : tuple of 3 float
        Constant ocean current in the inertial NED frame [m/s].
    """

    rho: float
    gravity: float
    buoyancy_ratio: float = 1.0
    current: Vector3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Link:
    """One rigid cylindrical link; its frame is at the proximal joint, x along the axis.

    Attributes
    ----------
    name : str
    length, radius : float
        Cylinder length and radius [m].
    mass : float
        Dry mass [kg].
    center_of_gravity, center_of_buoyancy : tuple of 3 float
        r_g and r_b in the link frame [m]; default the link centre [l/2, 0, 0].
    hydrodynamics : HydroCoefficients
        The link's coefficients (the file's common block unless overridden).
    """

    name: str
    length: float
    radius: float
    mass: float
    center_of_gravity: Vector3
    center_of_buoyancy: Vector3
    hydrodynamics: HydroCoefficients
    inertia_factor: float = 1.0
    """Scale of the rotational inertia about the centre of mass [-] (1: a solid cylinder)."""

    @property
    def volume(self) -> float:
        """Displaced volume pi r^2 l [m^3]."""
        return math.pi * self.radius**2 * self.length


@dataclass(frozen=True)
class Joint:
    """Revolute joint at the front end of link i, turning link i+1 about ``axis``.

    ``axis`` is a unit 3-vector in link i's frame (equal in link i+1's frame).
    """

    name: str
    axis: Vector3


@dataclass(frozen=True)
class Thruster:
    """One thruster fixed to a link.

    Attributes
    ----------
    name : str
    link : int
        0-based index of the carrying link (the file uses 1-based numbers).
    position : tuple of 3 float
        Point of application in the link frame [m].
    direction : tuple of 3 float
        Unit thrust direction in the link frame [-].
    """

    name: str
    link: int
    position: Vector3
    direction: Vector3


@dataclass(frozen=True)
class ActuatorLimits:
    """What the actuators can deliver (felt by the plant when a scenario's world says so).

    Attributes
    ----------
    thrust_min, thrust_max : thruster force range [N] (reverse, forward).
    torque_max : joint torque limit |tau| <= torque_max [N m].
    time_constant : thruster first-order lag T_T [s].
    rate : thruster force rate limit [N/s].
    """

    thrust_min: float = -30.0
    thrust_max: float = 40.0
    torque_max: float = 50.0
    time_constant: float = 0.1
    rate: float = 400.0


@dataclass(frozen=True)
class ModelParameters:
    """All parameters of the articulated vehicle model."""

    environment: Environment
    links: tuple[Link, ...]
    joints: tuple[Joint, ...]
    thrusters: tuple[Thruster, ...]
    quadrature_nodes: int = 8
    allocation_damping: float = 0.0071
    actuator_limits: ActuatorLimits = ActuatorLimits()
    source: str = field(default="<memory>", compare=False)

    @property
    def n_links(self) -> int:
        """Number of links n."""
        return len(self.links)

    @property
    def n_joints(self) -> int:
        """Number of joints n_q = n - 1."""
        return len(self.joints)

    @property
    def n_thrusters(self) -> int:
        """Number of thrusters n_t."""
        return len(self.thrusters)

    def input_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(u_min, u_max)``, each (n_t + n_q,): the actuators' ranges.

        The thrusters' force range [N], then the joints' torque range [N m]
        (:attr:`actuator_limits`).
        """
        lim = self.actuator_limits
        n_t, n_q = self.n_thrusters, self.n_joints
        return (np.concatenate([np.full(n_t, lim.thrust_min), np.full(n_q, -lim.torque_max)]),
                np.concatenate([np.full(n_t, lim.thrust_max), np.full(n_q, lim.torque_max)]))

    def with_environment(self, **changes: Any) -> ModelParameters:
        """Return a copy with fields of :class:`Environment` replaced (validated)."""
        env = replace(self.environment, **changes)
        _check_environment(env)
        return replace(self, environment=env)

    def with_hydrodynamics(self, **changes: float) -> ModelParameters:
        """Return a copy with the same coefficient changes applied to every link."""
        links = []
        for i, link in enumerate(self.links):
            hydro = replace(link.hydrodynamics, **changes)
            _check_hydro(hydro, f"links[{i}].hydrodynamics")
            links.append(replace(link, hydrodynamics=hydro))
        return replace(self, links=tuple(links))


# --------------------------------------------------------------------------- loading


def default_parameter_path() -> Path:
    """Path of the Eely parameter file shipped inside the package."""
    return Path(str(resources.files("eely_model") / "data" / "eely.yaml"))


def load_parameters(path: str | Path | None = None) -> ModelParameters:
    """Read and validate a parameter file.

    Parameters
    ----------
    path : str or Path, optional
        YAML file; the shipped Eely file when omitted.

    Raises
    ------
    ParameterError
        On any invalid, missing or unknown field.
    """
    file = Path(path) if path is not None else default_parameter_path()
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParameterError(str(file), f"cannot read parameter file ({exc})") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParameterError(str(file), f"not valid YAML ({exc})") from exc
    params = parameters_from_dict(data)
    return replace(params, source=str(file))


def parameters_from_dict(data: Any) -> ModelParameters:
    """Validate a parsed parameter mapping and build :class:`ModelParameters`."""
    root = _mapping(data, "<root>")
    _keys(root, "<root>", required={"environment", "hydrodynamics", "links", "joints",
                                     "thrusters"}, optional={"actuation", "actuator_limits"})

    env_map = _mapping(root["environment"], "environment")
    _keys(env_map, "environment", {"rho", "gravity"}, {"buoyancy_ratio", "current"})
    env = Environment(
        rho=_number(env_map["rho"], "environment.rho", low=0.0, unit="kg/m^3"),
        gravity=_number(env_map["gravity"], "environment.gravity", low=0.0, unit="m/s^2"),
        buoyancy_ratio=_number(env_map.get("buoyancy_ratio", 1.0), "environment.buoyancy_ratio",
                               low=0.0, unit="-"),
        current=_vector(env_map.get("current", [0.0, 0.0, 0.0]), "environment.current"),
    )
    _check_environment(env)

    hydro_map = _mapping(root["hydrodynamics"], "hydrodynamics")
    coeff_names = tuple(HydroCoefficients.__dataclass_fields__)
    _keys(hydro_map, "hydrodynamics", set(coeff_names), {"quadrature_nodes"})
    common = {k: hydro_map[k] for k in coeff_names}
    nodes_raw = hydro_map.get("quadrature_nodes", 8)
    if isinstance(nodes_raw, bool) or not isinstance(nodes_raw, int) or not 1 <= nodes_raw <= 64:
        raise ParameterError("hydrodynamics.quadrature_nodes",
                             f"must be an integer in [1, 64], got {nodes_raw!r}")

    links_raw = _sequence(root["links"], "links", min_len=1)
    links = tuple(_link(item, f"links[{i}]", common) for i, item in enumerate(links_raw))

    joints_raw = _sequence(root["joints"], "joints", min_len=0)
    if len(joints_raw) != len(links) - 1:
        raise ParameterError("joints", f"must list n_links - 1 = {len(links) - 1} joints, "
                                       f"got {len(joints_raw)}")
    joints = tuple(_joint(item, f"joints[{i}]") for i, item in enumerate(joints_raw))

    thrusters_raw = _sequence(root["thrusters"], "thrusters", min_len=0)
    thrusters = tuple(_thruster(item, f"thrusters[{i}]", len(links))
                      for i, item in enumerate(thrusters_raw))
    _unique([link.name for link in links], "links")
    _unique([j.name for j in joints], "joints")
    _unique([t.name for t in thrusters], "thrusters")

    damping = 0.0071
    if "actuation" in root:
        act = _mapping(root["actuation"], "actuation")
        _keys(act, "actuation", set(), {"allocation_damping"})
        damping = _number(act.get("allocation_damping", damping), "actuation.allocation_damping",
                          low=0.0, unit="-")
    limits = ActuatorLimits()
    if "actuator_limits" in root:
        lim = _mapping(root["actuator_limits"], "actuator_limits")
        _keys(lim, "actuator_limits", set(), {"thrust_n", "torque_max_nm", "time_constant_s",
                                              "rate_limit_n_s"})
        lo, hi = limits.thrust_min, limits.thrust_max
        if "thrust_n" in lim:
            pair = lim["thrust_n"]
            if not isinstance(pair, list | tuple) or len(pair) != 2:
                raise ParameterError("actuator_limits.thrust_n", f"must be [min, max] [N] with "
                                     f"min <= 0 < max, got {pair!r}")
            lo = _number(pair[0], "actuator_limits.thrust_n[0]", unit="N")
            if lo > 0.0:
                raise ParameterError("actuator_limits.thrust_n[0]",
                                     f"must be in (-inf, 0] N (the reverse limit), got {lo:g}")
            hi = _number(pair[1], "actuator_limits.thrust_n[1]", low=0.0, open_low=True,
                         unit="N")
        limits = ActuatorLimits(
            thrust_min=lo, thrust_max=hi,
            torque_max=_number(lim.get("torque_max_nm", limits.torque_max),
                               "actuator_limits.torque_max_nm", low=0.0, open_low=True,
                               unit="N m"),
            time_constant=_number(lim.get("time_constant_s", limits.time_constant),
                                  "actuator_limits.time_constant_s", low=0.0, unit="s"),
            rate=_number(lim.get("rate_limit_n_s", limits.rate), "actuator_limits.rate_limit_n_s",
                         low=0.0, open_low=True, unit="N/s"))
    return ModelParameters(environment=env, links=links, joints=joints, thrusters=thrusters,
                           quadrature_nodes=nodes_raw, allocation_damping=damping,
                           actuator_limits=limits)


# --------------------------------------------------------------------------- fields


def _link(item: Any, path: str, common: Mapping[str, Any]) -> Link:
    m = _mapping(item, path)
    _keys(m, path, {"name", "length", "radius", "mass"},
          {"center_of_gravity", "center_of_buoyancy", "hydrodynamics"})
    length = _number(m["length"], f"{path}.length", low=0.0, open_low=True, unit="m")
    radius = _number(m["radius"], f"{path}.radius", low=0.0, open_low=True, unit="m")
    mass = _number(m["mass"], f"{path}.mass", low=0.0, open_low=True, unit="kg")
    centre = (0.5 * length, 0.0, 0.0)
    r_g = _vector(m.get("center_of_gravity", centre), f"{path}.center_of_gravity")
    r_b = _vector(m.get("center_of_buoyancy", centre), f"{path}.center_of_buoyancy")
    coeffs = dict(common)
    if "hydrodynamics" in m:
        own = _mapping(m["hydrodynamics"], f"{path}.hydrodynamics")
        _keys(own, f"{path}.hydrodynamics", set(), set(HydroCoefficients.__dataclass_fields__))
        coeffs.update(own)
    hydro_path = f"{path}.hydrodynamics" if "hydrodynamics" in m else "hydrodynamics"
    hydro = HydroCoefficients(**{k: _number(v, f"{hydro_path}.{k}", low=0.0, unit="-")
                                 for k, v in coeffs.items()})
    return Link(name=_name(m["name"], f"{path}.name"), length=length, radius=radius, mass=mass,
                center_of_gravity=r_g, center_of_buoyancy=r_b, hydrodynamics=hydro)


def _joint(item: Any, path: str) -> Joint:
    m = _mapping(item, path)
    _keys(m, path, {"name", "axis"}, set())
    axis_raw = m["axis"]
    if isinstance(axis_raw, str):
        if axis_raw.lower() not in _AXES:
            raise ParameterError(f"{path}.axis", f"must be one of x, y, z or a 3-vector, "
                                                 f"got {axis_raw!r}")
        axis = _AXES[axis_raw.lower()]
    else:
        axis = _unit(_vector(axis_raw, f"{path}.axis"), f"{path}.axis")
    return Joint(name=_name(m["name"], f"{path}.name"), axis=axis)


def _thruster(item: Any, path: str, n_links: int) -> Thruster:
    m = _mapping(item, path)
    _keys(m, path, {"name", "link", "position", "direction"}, set())
    link = m["link"]
    if isinstance(link, bool) or not isinstance(link, int) or not 1 <= link <= n_links:
        raise ParameterError(f"{path}.link", f"must be an integer link number in [1, {n_links}], "
                                             f"got {link!r}")
    return Thruster(name=_name(m["name"], f"{path}.name"), link=link - 1,
                    position=_vector(m["position"], f"{path}.position"),
                    direction=_unit(_vector(m["direction"], f"{path}.direction"),
                                    f"{path}.direction"))


def _check_environment(env: Environment) -> None:
    _number(env.rho, "environment.rho", low=0.0, unit="kg/m^3")
    _number(env.gravity, "environment.gravity", low=0.0, unit="m/s^2")
    _number(env.buoyancy_ratio, "environment.buoyancy_ratio", low=0.0, unit="-")
    _vector(env.current, "environment.current")


def _check_hydro(hydro: HydroCoefficients, path: str) -> None:
    for name in HydroCoefficients.__dataclass_fields__:
        _number(getattr(hydro, name), f"{path}.{name}", low=0.0, unit="-")


# --------------------------------------------------------------------------- primitives


def _mapping(value: Any, path: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ParameterError(path, f"must be a mapping, got {type(value).__name__}")
    return value


def _sequence(value: Any, path: str, min_len: int) -> list[Any]:
    if not isinstance(value, list | tuple):
        raise ParameterError(path, f"must be a list, got {type(value).__name__}")
    if len(value) < min_len:
        raise ParameterError(path, f"must have at least {min_len} entries, got {len(value)}")
    return list(value)


def _keys(m: Mapping[str, Any], path: str, required: set[str], optional: set[str]) -> None:
    missing = sorted(required - set(m))
    if missing:
        raise ParameterError(f"{path}.{missing[0]}" if path != "<root>" else missing[0],
                             "missing required key")
    unknown = sorted(set(m) - required - optional)
    if unknown:
        allowed = ", ".join(sorted(required | optional))
        name = f"{path}.{unknown[0]}" if path != "<root>" else str(unknown[0])
        raise ParameterError(name, f"unknown key (allowed: {allowed})")


def _number(value: Any, path: str, *, low: float = -math.inf, open_low: bool = False,
            unit: str = "") -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(path, f"must be a number, got {value!r}")
    x = float(value)
    bound = f"({low:g}, inf)" if open_low else f"[{low:g}, inf)"
    unit_text = f" {unit}" if unit else ""
    if not math.isfinite(x):
        raise ParameterError(path, f"must be a finite number in {bound}{unit_text}, got {value!r}")
    if x < low or (open_low and x == low):
        raise ParameterError(path, f"must be in {bound}{unit_text}, got {value!r}")
    return x


def _vector(value: Any, path: str) -> Vector3:
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise ParameterError(path, f"must be a list of 3 numbers, got {value!r}")
    x, y, z = (_number(v, f"{path}[{k}]") for k, v in enumerate(value))
    return (x, y, z)


def _unit(v: Vector3, path: str) -> Vector3:
    norm = math.sqrt(sum(c * c for c in v))
    if norm < 1e-12:
        raise ParameterError(path, f"must be a non-zero vector (norm > 1e-12), got {list(v)}")
    return (v[0] / norm, v[1] / norm, v[2] / norm)


def _name(value: Any, path: str) -> str:
    if not isinstance(value, str) or not value:
        raise ParameterError(path, f"must be a non-empty string, got {value!r}")
    return value


def _unique(names: list[str], path: str) -> None:
    seen: set[str] = set()
    for i, name in enumerate(names):
        if name in seen:
            raise ParameterError(f"{path}[{i}].name", f"duplicate name {name!r}")
        seen.add(name)
