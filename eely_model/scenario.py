"""Scenarios (SPEC 7): YAML files validated into frozen data, the run's one configuration.

This module is pure and sits in the bottom package, so that every node builds its own core
from the same validated :class:`Scenario` (``Plant.from_scenario``,
``ReferenceGenerator.from_scenario``, ``OSFController.from_scenario``, ...).

A scenario gives the initial shape and head pose (the base pose is derived), the task
priority list with each task's set-point schedule (or its set-based bounds), the duration
and step, an optional constant ocean current and optional reference-filter constants.
Units in the file: metres, degrees, seconds; inside, radians. Unknown keys and
out-of-range values raise :class:`ScenarioError` naming the field.

A task's ``kind`` is the suite's (``head``, ``joints``, ``sigma``) or any installed task
kind's (SPEC 14: the entry-point group ``eely.tasks``, checked here by name; its
``options`` are the kind's to check, where the controller builds it). A plugin task is
either set-based (``set_based: {lower, upper}``, or ``lower_deg``/``upper_deg`` for an
angle) or scheduled on a reference channel (``reference: head|joints|sigma`` and that
channel's ``setpoints``).

The shipped scenarios (``I.I``, ``I.II``, ``II``, ``III``) live in
``eely_model/scenarios/``; any other file can be passed by path. Overrides are flat dotted
keys (``tasks.1.setpoints``, ``duration``); keys starting with ``gains.`` are the
controller's (:func:`split_overrides`).
"""

from __future__ import annotations

import copy
import functools
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from eely_model.errors import ScenarioError
from eely_model.fields import choice as _choice
from eely_model.fields import mapping as _mapping
from eely_model.fields import number as _number
from eely_model.fields import unknown as _unknown
from eely_model.files import list_shipped, read_yaml_mapping, resolve_shipped
from eely_model.world import World, world_from_dict

if TYPE_CHECKING:
    from eely_model.model import EelyModel

NS_PER_S = 1_000_000_000
"""Nanoseconds per second: stamps are integer nanoseconds of simulated time."""

SHAPES = {"U": (30.0, 0.0, 30.0, 0.0, 30.0, 0.0, 30.0, 0.0), "I": (0.0,) * 8}
"""Named initial shapes [deg] (SPEC 1)."""

_TOP_KEYS = {"id", "title", "duration", "step", "initial", "tasks", "current", "reference",
             "record_every", "world", "allocation", "estimation"}
_INITIAL_KEYS = {"shape", "q_deg", "head_position", "head_rpy_deg"}
_TASK_KEYS = {"kind", "setpoints", "set_based", "options", "reference"}
_SETPOINT_KEYS = {"t", "value", "shape"}
_SET_BASED_KEYS = {"sigma_min", "sigma_max", "activation", "band", "release_rate", "margin",
                   "hysteresis"}
_BOUND_KEYS = {"lower", "upper", "lower_deg", "upper_deg"}
BUILT_IN_KINDS = ("head", "joints", "sigma")
"""The suite's own task kinds; any other must be installed (entry-point group ``eely.tasks``)."""
CHANNELS = ("head", "joints", "sigma")
"""Reference channels (SPEC 5): what a scheduled task's set-points are, and are filtered as."""
TASK_GROUP = "eely.tasks"
"""The entry-point group of the task kinds (SPEC 14)."""
_ALLOCATION_KEYS = {"method", "damping", "lambda", "threshold", "failed"}
ALLOCATION_METHODS = ("dls", "constrained")
"""Allocation methods: the study's damped least squares (SPEC 1), or within the actuator
limits with priorities (SPEC 12)."""
DAMPING_LAWS = ("fixed", "adaptive")
"""How the allocation is damped: lambda in every configuration (the study), or only as the
smallest singular value of B falls below a threshold (and kept out of the top task)."""
_ESTIMATION_KEYS = {"filter", "linear_acceleration", "angular_acceleration_deg",
                    "joint_acceleration_deg"}
ESTIMATION_FILTERS = ("none", "kalman")
"""What the controller and the supervisor take as the state (SPEC 15): the sensors as they are
(the study), or the state estimate of a Kalman filter on them."""
ACTIVATIONS = ("switch", "smooth")
"""How the set-based task enters the hierarchy: the study's switch (SPEC 6) or a continuous
activation over a band above sigma_min (SPEC 13)."""


@dataclass(frozen=True)
class ReferenceParameters:
    """Filter constants of SPEC 5 (the scenario's ``reference`` section).

    Attributes
    ----------
    omega_position, omega_orientation, omega_joints, omega_sigma : natural frequencies
        [rad/s] of the head position, head roll-pitch-yaw, joint and actuation-index filters.
    lam : relative damping ``lambda`` [-].
    delta : quadratic damping ``delta``.
    """

    omega_position: float = 0.4
    omega_orientation: float = 0.15
    omega_joints: float = 0.5
    omega_sigma: float = 0.75
    lam: float = 1.0
    delta: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            ok = isinstance(v, int | float) and math.isfinite(v)
            low_ok = ok and (v >= 0.0 if f.name == "delta" else v > 0.0)
            if not low_ok:
                bound = "[0, inf)" if f.name == "delta" else "(0, inf)"
                raise ScenarioError(f"reference.{f.name}", f"must be in {bound}, got {v!r}")

    @classmethod
    def from_dict(cls, data: Mapping[str, object], field: str = "reference"
                  ) -> ReferenceParameters:
        """Build from a mapping, rejecting unknown keys (named in the error)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ScenarioError(f"{field}.{unknown[0]}",
                                f"unknown key; allowed: {', '.join(sorted(known))}")
        try:
            return cls(**{k: float(v) for k, v in data.items()})  # type: ignore[arg-type]
        except (TypeError, ValueError) as exc:
            if isinstance(exc, ScenarioError):
                raise
            raise ScenarioError(field, f"values must be numbers ({exc})") from exc

    def omega(self, channel: str, size: int) -> np.ndarray:
        """Per-coordinate natural frequencies (size,) of a channel (head, joints, sigma)."""
        if channel == "head":
            return np.array([self.omega_position] * 3 + [self.omega_orientation] * 3)
        if channel == "joints":
            return np.full(size, self.omega_joints)
        if channel == "sigma":
            return np.array([self.omega_sigma])
        raise ScenarioError("channel", f"must be one of head, joints, sigma, got {channel!r}")


@dataclass(frozen=True)
class ScenarioTask:
    """One task of the priority list.

    Attributes
    ----------
    kind : ``head``, ``joints``, ``sigma`` or an installed task kind.
    setpoints : ``(t [s], value)`` switches; values in m / rad / unitless.
    set_based : switched by the set-based supervisor.
    lower, upper : bounds of the set-based task's coordinate (sigma: ``sigma_min`` and
        ``sigma_max``), in its own units (rad for an angle); -inf / inf for none.
    activation : ``switch`` (the study) or ``smooth`` (SPEC 13; the sigma task only).
    band : Delta [-], the width of the smooth activation's band above sigma_min.
    release_rate : rho [1/s]; if positive, the smooth activation is also multiplied by a
        bell in sigma_dot (1 for sigma_dot <= 0, 0 for sigma_dot >= rho), so that the task
        lets go while sigma rises; 0: no bell.
    margin : m [-] >= 0: the supervisor keeps the coordinate in the tightened set
        ``[lower + m, upper - m]`` (0, the study: the bounds themselves). Sized from the
        noise of the measured (or estimated) coordinate and the overshoot of the switch's
        reference filter, it keeps the coordinate itself inside ``[lower, upper]``.
    hysteresis : b [-] >= 0, so that noise at the bound does not toggle the mode (0, the
        study: the extended tangent cone, or the activation, alone decides). The switch:
        an active task's set-point is b inside the (tightened) bound and it is released
        only once the coordinate is back b / 2 inside. The smooth activation: an active
        task is released only once the coordinate is b beyond its band (its activation,
        0 from the band's edge on, is unchanged).
    options : the kind's options, as (name, value) pairs in the file's order.
    channel : the reference channel of a scheduled task (its kind for a built-in one);
        '' for a set-based task (its reference is the supervisor's).
    """

    kind: str
    setpoints: tuple[tuple[float, tuple[float, ...]], ...] = ()
    set_based: bool = False
    lower: float = 0.0
    upper: float = math.inf
    activation: str = "switch"
    band: float = 0.05
    release_rate: float = 0.0
    margin: float = 0.0
    hysteresis: float = 0.0
    options: tuple[tuple[str, Any], ...] = ()
    channel: str = ""

    @property
    def sigma_min(self) -> float:
        """The lower bound (the actuation index's sigma_min)."""
        return self.lower

    @property
    def sigma_max(self) -> float:
        """The upper bound (the actuation index's sigma_max)."""
        return self.upper


@dataclass(frozen=True)
class AllocationOptions:
    """The scenario's ``allocation`` section: how the controller maps tau to u.

    Attributes
    ----------
    method : ``dls`` (the study's damped least squares, the default) or ``constrained``
        (within the parameter file's actuator limits, priorities deciding what gives way;
        SPEC 12).
    damping : ``fixed`` (lambda in every configuration: the study's tables) or ``adaptive``
        (lambda only as the smallest singular value of B falls below ``threshold``, and the
        damping's residual kept out of the highest-priority task). Default: ``fixed`` with
        ``dls``, ``adaptive`` with ``constrained``.
    lam : lambda [-]; None: the parameter file's (0.0071).
    threshold : eps [-] of the adaptive damping (singular values of B, in its mixed units).
    failed : names of the thrusters the controller knows to have failed (bounds [0, 0];
        the constrained method only).
    """

    method: str = "dls"
    damping: str = "fixed"
    lam: float | None = None
    threshold: float = 0.05
    failed: tuple[str, ...] = ()


@dataclass(frozen=True)
class EstimationOptions:
    """The scenario's ``estimation`` section: what the controller takes as the state.

    Attributes
    ----------
    filter : ``none`` (the sensors as they are: the study) or ``kalman`` (the estimate of
        :mod:`eely_osf_controller.estimation`, which the supervisor takes too).
    linear_acceleration : spectral density of the base's linear acceleration the nominal
        model does not predict [m s^-2 / sqrt(Hz)] (file: ``linear_acceleration``).
    angular_acceleration : the same for its angular acceleration [rad s^-2 / sqrt(Hz)]
        (file: ``angular_acceleration_deg``, in degrees).
    joint_acceleration : the same for each joint's [rad s^-2 / sqrt(Hz)] (file:
        ``joint_acceleration_deg``).
    """

    filter: str = "none"
    linear_acceleration: float = 0.05
    angular_acceleration: float = math.radians(3.0)
    joint_acceleration: float = math.radians(10.0)

    @property
    def on(self) -> bool:
        """Whether a filter runs between the sensors and the controller."""
        return self.filter != "none"


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (see the module docstring for units)."""

    id: str
    title: str
    duration: float
    step: float
    q0: tuple[float, ...]
    head_position: tuple[float, float, float]
    head_rpy: tuple[float, float, float]
    tasks: tuple[ScenarioTask, ...]
    current: tuple[float, float, float] = (0.0, 0.0, 0.0)
    reference: ReferenceParameters = ReferenceParameters()
    record_every: int = 1
    world: World | None = None
    allocation: AllocationOptions = AllocationOptions()
    estimation: EstimationOptions = EstimationOptions()
    source: str = "<dict>"

    @property
    def steps(self) -> int:
        """Number of control steps ``duration / step``."""
        return int(round(self.duration / self.step))

    @property
    def step_ns(self) -> int:
        """The step [ns] (the scenario's step is a whole number of nanoseconds)."""
        return step_ns(self.step)

    @property
    def last_stamp_ns(self) -> int:
        """Stamp [ns] of the last control step, ``(steps - 1) h``."""
        return (self.steps - 1) * self.step_ns

    def task(self, kind: str) -> ScenarioTask | None:
        """The (first) task of a kind, if the scenario has one."""
        return next((t for t in self.tasks if t.kind == kind), None)

    @property
    def set_based_tasks(self) -> tuple[ScenarioTask, ...]:
        """The set-based tasks, in priority order: with any, the run has a supervisor."""
        return tuple(t for t in self.tasks if t.set_based)

    @property
    def set_based_task(self) -> ScenarioTask | None:
        """The set-based actuation-index (sigma) task, if any."""
        return next((t for t in self.tasks if t.set_based and t.kind == "sigma"), None)

    @property
    def scheduled_kinds(self) -> tuple[str, ...]:
        """The reference channels of the scheduled tasks (those the reference node serves).

        A built-in task's channel is its kind; a plugin task's, its ``reference``.
        """
        return tuple(t.channel for t in self.tasks if not t.set_based)


def step_ns(h: float) -> int:
    """A step [s] as whole nanoseconds; raises if it is not positive or not whole."""
    h_ns = round(h * NS_PER_S)
    if h_ns <= 0 or abs(h_ns - h * NS_PER_S) > 1e-6:
        raise ScenarioError("step", f"must be a positive whole number of ns, got {h} s")
    return int(h_ns)


def seconds(stamp_ns: int) -> float:
    """Stamp [ns] -> time [s] (the one conversion every run path uses)."""
    return stamp_ns / NS_PER_S


def scenario_dir() -> Path:
    """Directory of the shipped scenario files."""
    return Path(str(resources.files("eely_model") / "scenarios"))


def list_scenarios() -> list[tuple[str, str, Path]]:
    """``(id, title, path)`` of every shipped scenario."""
    return list_shipped(scenario_dir(), "scenario", ScenarioError)


def shipped_scenario_ids() -> list[str]:
    """The ids of the shipped scenarios (``I.I``, ..., ``IV``)."""
    return [sid for sid, _, _ in list_scenarios()]


def _read_yaml(path: Path) -> dict[str, Any]:
    return read_yaml_mapping(path, "scenario", error=ScenarioError)


def resolve_scenario_path(name: str | Path) -> Path:
    """A shipped scenario id (``III``) or a path to a YAML file."""
    return resolve_shipped(name, "scenario", list_scenarios(), ScenarioError)


def set_path(data: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``data[a][b][0]...`` from ``a.b.0`` (list indices by number), in place."""
    keys = dotted.split(".")
    node: Any = data
    for i, key in enumerate(keys):
        last = i == len(keys) - 1
        if isinstance(node, list):
            try:
                idx = int(key)
                node[idx]  # noqa: B018 (index check)
            except (ValueError, IndexError):
                raise ScenarioError(dotted, f"{key!r} is not an index of a list of "
                                    f"{len(node)}") from None
            if last:
                node[idx] = value
            else:
                node = node[idx]
        elif isinstance(node, dict):
            if last:
                node[key] = value
            else:
                node = node.setdefault(key, {})
        else:
            raise ScenarioError(dotted, f"{'.'.join(keys[:i])} is not a mapping or a list")


def scenario_data(name: str | Path, overrides: Mapping[str, Any] | None = None
                  ) -> tuple[dict[str, Any], Path]:
    """The scenario mapping (file units) of a shipped id or file, with dotted overrides.

    Returns the mapping and the file it came from; :func:`scenario_from_dict` validates it.
    Keys starting with ``gains.`` must have been split off (:func:`split_overrides`).
    """
    path = resolve_scenario_path(name)
    data = _read_yaml(path)
    for key, value in (overrides or {}).items():
        if key.startswith("gains."):
            raise ScenarioError(key, "a gains override, not a scenario key (split_overrides)")
        set_path(data, key, copy.deepcopy(value))
    return data, path


def load_scenario(name: str | Path, overrides: Mapping[str, Any] | None = None,
                  duration: float | None = None) -> Scenario:
    """Load, override (dotted keys, see :func:`set_path`) and validate a scenario.

    ``duration`` [s], if given and positive, replaces the scenario's (as the override
    ``duration`` does; the typed node parameter of that name).
    """
    over = dict(overrides or {})
    if duration is not None and duration > 0:
        over["duration"] = float(duration)
    data, path = scenario_data(name, over)
    return scenario_from_dict(data, str(path))


def write_scenario(data: Mapping[str, Any], path: str | Path) -> Path:
    """Write a scenario mapping (as :func:`scenario_data` gives it) as YAML.

    Validated first; the launcher writes the run's resolved scenario once, and every node
    reads that file, so a value changes form once on its way from the command line to the
    nodes. Floats are written as their shortest repr, so reading back is exact.
    """
    scenario_from_dict(data, str(path))
    path = Path(path)
    with path.open("w") as fh:
        yaml.safe_dump(dict(data), fh, sort_keys=False)
    return path


def split_overrides(over: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Flat dotted overrides -> (scenario overrides, nested gains overrides).

    Keys starting with ``gains.`` (``gains.gsta.head.k1``) go to the gains, nested as a
    gains file is; every other key is a dotted scenario key.
    """
    scenario: dict[str, Any] = {}
    gains: dict[str, Any] = {}
    for key, value in over.items():
        if key.startswith("gains."):
            node = gains
            parts = key.split(".")[1:]
            for part in parts[:-1]:
                node = node.setdefault(part, {})
            node[parts[-1]] = value
        else:
            scenario[key] = value
    return scenario, gains


def overrides_from_json(text: str, field: str = "overrides") -> dict[str, Any]:
    """The dotted overrides of a JSON object (the nodes' ``overrides`` parameter)."""
    try:
        over = json.loads(text or "{}")
    except json.JSONDecodeError as exc:
        raise ScenarioError(field, f"not valid JSON ({exc}); give a JSON object of dotted "
                            f"keys, e.g. '{{\"duration\": 10.0}}'") from exc
    if not isinstance(over, dict):
        raise ScenarioError(field, f"must be a JSON object of dotted keys, got {text!r}")
    return over


def _vector(v: Any, n: int, field: str, bound: float = 1e6) -> tuple[float, ...]:
    if not isinstance(v, list | tuple) or len(v) != n:
        raise ScenarioError(field, f"must be a list of {n} numbers, got {v!r}")
    return tuple(_number(x, f"{field}[{i}]", -bound, bound) for i, x in enumerate(v))


def _shape(v: Any, field: str) -> tuple[float, ...]:
    if v not in SHAPES:
        raise ScenarioError(field, f"must be one of {', '.join(SHAPES)}, got {v!r}")
    return SHAPES[v]


def scenario_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Scenario:
    """Validate a scenario mapping (file units: m, deg, s)."""
    _unknown(data, _TOP_KEYS, "")
    for key in ("id", "duration", "initial", "tasks"):
        if key not in data:
            raise ScenarioError(key, "missing")
    duration = _number(data["duration"], "duration", 0.0, 1e6, low_open=True)
    step = _number(data.get("step", 0.002), "step", 0.0, 0.1, low_open=True)
    step_ns(step)
    if duration < step:
        raise ScenarioError("duration", f"must be at least one step ({step} s), got {duration}")
    init = _mapping(data["initial"], "initial")
    _unknown(init, _INITIAL_KEYS, "initial")
    if ("shape" in init) == ("q_deg" in init):
        raise ScenarioError("initial", "give exactly one of shape (U or I) and q_deg")
    q_deg = (_shape(init["shape"], "initial.shape") if "shape" in init
             else _vector(init["q_deg"], len(SHAPES["I"]), "initial.q_deg", 180.0))
    head_pos = _vector(init.get("head_position", [0.0, 0.0, 0.0]), 3, "initial.head_position")
    head_rpy = _vector(init.get("head_rpy_deg", [0.0, 0.0, 0.0]), 3, "initial.head_rpy_deg",
                       180.0)
    tasks_raw = data["tasks"]
    if not isinstance(tasks_raw, list) or not tasks_raw:
        raise ScenarioError("tasks", "must be a non-empty list, highest priority first")
    tasks = []
    kinds: set[str] = set()
    channels: set[str] = set()
    for i, raw in enumerate(tasks_raw):
        task = _task(_mapping(raw, f"tasks[{i}]"), f"tasks[{i}]", duration)
        if task.kind in BUILT_IN_KINDS and task.kind in kinds:
            raise ScenarioError(f"tasks[{i}].kind", f"{task.kind!r} appears twice")
        if task.channel and task.channel in channels:
            raise ScenarioError(f"tasks[{i}].reference", f"the {task.channel} channel's "
                                "set-points are given by one task; another one takes it")
        kinds.add(task.kind)
        channels.add(task.channel)
        tasks.append(task)
    reference = ReferenceParameters.from_dict(_mapping(data.get("reference", {}), "reference"))
    current = _vector(data.get("current", [0.0, 0.0, 0.0]), 3, "current", 5.0)
    record_every = data.get("record_every", 1)
    if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
        raise ScenarioError("record_every", f"must be an integer in [1, inf), got "
                            f"{record_every!r}")
    world = None
    if "world" in data:
        thrusters, joints = _actuator_names()
        world = world_from_dict(data["world"], step, thrusters, joints)
        if world.current is not None and any(current):
            raise ScenarioError("world.current", "give the current once: either the constant "
                                "`current` or `world.current`, not both")
    return Scenario(
        id=str(data["id"]), title=str(data.get("title", "")), duration=duration, step=step,
        q0=tuple(math.radians(v) for v in q_deg), head_position=head_pos,  # type: ignore[arg-type]
        head_rpy=tuple(math.radians(v) for v in head_rpy),  # type: ignore[arg-type]
        tasks=tuple(tasks), current=current, reference=reference,  # type: ignore[arg-type]
        record_every=record_every, world=world, allocation=_allocation(
            data.get("allocation", {})), estimation=_estimation(data.get("estimation", {})),
        source=source)


def _estimation(raw: Any) -> EstimationOptions:
    m = _mapping(raw, "estimation")
    _unknown(m, _ESTIMATION_KEYS, "estimation")
    kind = _choice(m.get("filter", "none"), "estimation.filter", ESTIMATION_FILTERS)
    d = EstimationOptions()

    def degrees(key: str, default: float) -> float:
        if key not in m:
            return default
        return math.radians(_number(m[key], f"estimation.{key}", 0.0, 10000.0))

    return EstimationOptions(
        kind, _number(m.get("linear_acceleration", d.linear_acceleration),
                      "estimation.linear_acceleration", 0.0, 100.0),
        degrees("angular_acceleration_deg", d.angular_acceleration),
        degrees("joint_acceleration_deg", d.joint_acceleration))


def _allocation(raw: Any) -> AllocationOptions:
    m = _mapping(raw, "allocation")
    _unknown(m, _ALLOCATION_KEYS, "allocation")
    method = _choice(m.get("method", "dls"), "allocation.method", ALLOCATION_METHODS)
    damping = _choice(m.get("damping", "fixed" if method == "dls" else "adaptive"),
                      "allocation.damping", DAMPING_LAWS)
    lam = None if m.get("lambda") is None else _number(m["lambda"], "allocation.lambda",
                                                       0.0, 10.0)
    threshold = _number(m.get("threshold", 0.05), "allocation.threshold", 0.0, 100.0,
                        low_open=True)
    failed = m.get("failed", [])
    thrusters = _actuator_names()[0] if failed else ()
    if not isinstance(failed, list) or any(f not in thrusters for f in failed):
        raise ScenarioError("allocation.failed", f"must be a list of thruster names "
                            f"({', '.join(thrusters)}), got {failed!r}")
    if failed and method != "constrained":
        raise ScenarioError("allocation.failed", "failed thrusters are taken out by the "
                            "constrained allocation: set allocation.method: constrained")
    if len(set(failed)) != len(failed):
        raise ScenarioError("allocation.failed", f"each thruster once, got {failed!r}")
    return AllocationOptions(method, damping, lam, threshold, tuple(failed))


@functools.cache
def _actuator_names() -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Thruster and joint names of the shipped parameter file (what faults refer to)."""
    from eely_model.parameters import load_parameters

    params = load_parameters()
    return (tuple(t.name for t in params.thrusters), tuple(j.name for j in params.joints))


@functools.cache
def installed_task_kinds() -> tuple[str, ...]:
    """The names of the installed task kinds (entry points of ``eely.tasks``), sorted.

    Read from the distributions' metadata once per process, without importing them
    (:func:`eely_osf_controller.plugins.refresh` reads them again).
    """
    from importlib import metadata

    return tuple(sorted({ep.name for ep in metadata.entry_points(group=TASK_GROUP)}
                        | set(BUILT_IN_KINDS)))


def _task(raw: Mapping[str, Any], field: str, duration: float) -> ScenarioTask:
    _unknown(raw, _TASK_KEYS, field)
    kind = raw.get("kind")
    if not isinstance(kind, str) or kind not in installed_task_kinds():
        raise ScenarioError(f"{field}.kind", f"must be an installed task kind "
                            f"({', '.join(installed_task_kinds())}), got {kind!r}")
    if kind not in BUILT_IN_KINDS:
        return _plugin_task(raw, field, kind)
    for key in ("options", "reference"):
        if key in raw:
            raise ScenarioError(f"{field}.{key}", f"the {kind} task takes no {key}")
    if "set_based" in raw:
        if kind != "sigma":
            raise ScenarioError(f"{field}.set_based", f"the {kind} task cannot be set-based "
                                "(a set-based task is scalar: sigma, or a plugin's)")
        if "setpoints" in raw:
            raise ScenarioError(f"{field}.setpoints",
                                "a set-based task takes bounds, not set-points")
        sb = _mapping(raw["set_based"], f"{field}.set_based")
        _unknown(sb, _SET_BASED_KEYS, f"{field}.set_based")
        if "sigma_min" not in sb:
            raise ScenarioError(f"{field}.set_based.sigma_min", "missing")
        lo = _number(sb["sigma_min"], f"{field}.set_based.sigma_min", 0.0, 1e3)
        hi_raw = sb.get("sigma_max", math.inf)
        hi = math.inf if hi_raw in (math.inf, ".inf", "inf", None) else _number(
            hi_raw, f"{field}.set_based.sigma_max", lo, 1e6, low_open=True)
        activation = _choice(sb.get("activation", "switch"), f"{field}.set_based.activation",
                             ACTIVATIONS)
        band = _number(sb.get("band", 0.05), f"{field}.set_based.band", 0.0, 1e3,
                       low_open=True)
        rate = _number(sb.get("release_rate", 0.0), f"{field}.set_based.release_rate", 0.0,
                       1e3)
        if activation == "switch" and ("band" in sb or "release_rate" in sb):
            raise ScenarioError(f"{field}.set_based.band", "band and release_rate belong to "
                                "the smooth activation: set activation: smooth")
        margin = _number(sb.get("margin", 0.0), f"{field}.set_based.margin", 0.0, 1e3)
        hysteresis = _number(sb.get("hysteresis", 0.0), f"{field}.set_based.hysteresis", 0.0,
                             1e3)
        if activation == "smooth" and lo + margin + band >= hi - margin:
            raise ScenarioError(f"{field}.set_based.band", f"must leave sigma_min + margin + "
                                f"band below sigma_max - margin = {hi - margin:g}, got band "
                                f"{band:g}, margin {margin:g}")
        if activation == "smooth" and lo + margin + band + hysteresis >= hi - margin:
            raise ScenarioError(f"{field}.set_based.hysteresis", f"must leave sigma_min + "
                                f"margin + band + hysteresis below sigma_max - margin = "
                                f"{hi - margin:g}, got {hysteresis:g}")
        if activation == "switch" and lo + margin + hysteresis >= hi - margin:
            raise ScenarioError(f"{field}.set_based.hysteresis", f"must leave sigma_min + "
                                f"margin + hysteresis below sigma_max - margin = "
                                f"{hi - margin:g}, got {hysteresis:g}")
        return ScenarioTask(kind, (), True, lo, hi, activation, band, rate, margin,
                            hysteresis)
    return ScenarioTask(kind, _setpoints(raw, field, kind), channel=kind)


def _plugin_task(raw: Mapping[str, Any], field: str, kind: str) -> ScenarioTask:
    """A plugin kind's task: its options kept for the kind, set-based or on a channel."""
    options = _mapping(raw.get("options", {}), f"{field}.options")
    pairs = tuple((str(k), v) for k, v in options.items())
    if "set_based" in raw:
        for key in ("setpoints", "reference"):
            if key in raw:
                raise ScenarioError(f"{field}.{key}", "a set-based task takes bounds, not a "
                                    "reference")
        sb = _mapping(raw["set_based"], f"{field}.set_based")
        _unknown(sb, _BOUND_KEYS, f"{field}.set_based")
        bounds = []
        for side, none in (("lower", -math.inf), ("upper", math.inf)):
            if side in sb and f"{side}_deg" in sb:
                raise ScenarioError(f"{field}.set_based.{side}",
                                    f"give {side} or {side}_deg, not both")
            if f"{side}_deg" in sb:
                bounds.append(math.radians(_number(sb[f"{side}_deg"],
                                                   f"{field}.set_based.{side}_deg",
                                                   -1e6, 1e6)))
            else:
                bounds.append(_number(sb[side], f"{field}.set_based.{side}", -1e6, 1e6)
                              if side in sb else none)
        lo, hi = bounds
        if not lo < hi or (math.isinf(lo) and math.isinf(hi)):
            raise ScenarioError(f"{field}.set_based", f"needs a bound, and lower below upper: "
                                f"got [{lo:g}, {hi:g}]")
        return ScenarioTask(kind, (), True, lo, hi, options=pairs)
    channel = raw.get("reference")
    if channel not in CHANNELS:
        raise ScenarioError(f"{field}.reference", f"a scheduled {kind} task names the "
                            f"reference channel of its set-points: one of "
                            f"{', '.join(CHANNELS)}, got {channel!r}")
    return ScenarioTask(kind, _setpoints(raw, field, channel), options=pairs, channel=channel)


def _setpoints(raw: Mapping[str, Any], field: str, kind: str
               ) -> tuple[tuple[float, tuple[float, ...]], ...]:
    """A channel's set-point switches ``(t, value)`` (file units: m, deg; inside: rad)."""
    points = raw.get("setpoints", [])
    if not isinstance(points, list):
        raise ScenarioError(f"{field}.setpoints", "must be a list of {t, value} entries")
    size = {"head": 6, "joints": 8, "sigma": 1}[kind]
    out = []
    last = -math.inf
    for k, sp in enumerate(points):
        f = f"{field}.setpoints[{k}]"
        sp = _mapping(sp, f)
        _unknown(sp, _SETPOINT_KEYS, f)
        t = _number(sp.get("t"), f"{f}.t", 0.0, 1e6)   # may lie beyond a shortened run
        if t <= last:
            raise ScenarioError(f"{f}.t", f"switch times must increase, got {t} after {last}")
        last = t
        if ("value" in sp) == ("shape" in sp):
            raise ScenarioError(f, "give exactly one of value and shape")
        if "shape" in sp:
            if kind != "joints":
                raise ScenarioError(f"{f}.shape", "only joint set-points take a shape")
            value = tuple(math.radians(v) for v in _shape(sp["shape"], f"{f}.shape"))
        elif kind == "sigma":
            value = (_number(sp["value"], f"{f}.value", 0.0, 1e3),)
        elif kind == "joints":
            value = tuple(math.radians(v) for v in _vector(sp["value"], size, f"{f}.value",
                                                           180.0))
        else:
            v = _vector(sp["value"], size, f"{f}.value")
            for i in range(3, 6):
                _number(v[i], f"{f}.value[{i}]", -180.0, 180.0)
            value = (*v[0:3], *(math.radians(a) for a in v[3:6]))
        out.append((t, value))
    return tuple(out)


def initial_state(model: EelyModel, scenario: Scenario) -> np.ndarray:
    """x0 from the scenario's q0 and head pose (the base pose is derived, SPEC 1)."""
    from eely_model.lie import rpy_to_quat

    q0 = np.array(scenario.q0)
    p_h = rpy_to_quat(np.array(scenario.head_rpy))
    t_b, p_b = model.base_pose_from_head(q0, np.array(scenario.head_position), p_h)
    return model.make_state(t_b, p_b, q0)
