"""The documented scenario keys (eely_model.schema) against the validators.

Every key the validators accept is documented, every documented key is accepted, and every
documented numeric range is the one the validator enforces: a value just outside is refused
with the field and that range named, a value inside is not refused for that field.
"""

from __future__ import annotations

import copy
import math
import re
from typing import Any

import pytest

from eely_model.errors import ScenarioError
from eely_model.scenario import _BOUND_KEYS, SHAPES, scenario_data, scenario_from_dict, set_path
from eely_model.schema import SCENARIO_KEYS, Key
from eely_model.world import SENSOR_CHANNELS

BASE = {"world": {"seed": 1}}
"""III, with a world so that the world's keys have a place."""

CONTEXT: dict[str, dict[str, Any]] = {
    # prefix of a documented path -> what the scenario needs for that key to be read
    "tasks[].set_based.band": {"tasks.0.set_based.activation": "smooth"},
    "tasks[].set_based.release_rate": {"tasks.0.set_based.activation": "smooth"},
    "tasks[].set_based.sigma_max": {"tasks.0.set_based.sigma_min": 0.0},
    "initial.q_deg": {"initial.shape": None},
    "world.current.<quantity>": {"world.current.speed": {"mean": 0.1}},
    "world.current.": {"world.current.speed": 0.1},
    "world.actuators.faults[]": {"world.actuators.faults": [{"thruster": "thruster4",
                                                             "t": 1.0}]},
    "<quantity>": {"world.uncertainty.drag": {"dist": "uniform", "low": 0.9, "high": 1.1}},
}


def _data(overrides: dict[str, Any]) -> dict[str, Any]:
    data, _ = scenario_data("III")
    for key, value in {**BASE, **overrides}.items():
        if value is None:
            *head, last = key.split(".")
            node: Any = data
            for k in head:
                node = node[k]
            del node[last]
        else:
            set_path(data, key, copy.deepcopy(value))
    return data


def _error(overrides: dict[str, Any]) -> ScenarioError | None:
    try:
        scenario_from_dict(_data(overrides))
    except ScenarioError as exc:
        return exc
    return None


def _concrete(key: Key) -> list[tuple[str, str, dict[str, Any]]]:
    """(dotted path to set, field as the error names it, context) for a documented key."""
    path = key.path
    if path.startswith("tasks[].setpoints[]"):
        path = path.replace("tasks[].setpoints[]", "tasks.1.setpoints.0")
    path = path.replace("tasks[]", "tasks.0").replace("faults[]", "faults.0")
    path = path.replace("world.current.<quantity>", "world.current.speed")
    path = path.replace("<quantity>", "world.uncertainty.drag")
    paths = [path.replace("<channel>", ch) for ch in SENSOR_CHANNELS] if "<channel>" in path \
        else [path]
    context: dict[str, Any] = {}
    for prefix, ctx in CONTEXT.items():
        if key.path.startswith(prefix):
            context = {**ctx, **context}
    return [(p, re.sub(r"\.(\d+)", r"[\1]", p), context) for p in paths]


def _bounds(message: str) -> tuple[str, float, float, str]:
    """The range a validator's message states: ``(0, 1e+06]`` -> ('(', 0, 1e6, ']')."""
    m = re.search(r"in ([\[(])([^,\[\]()]+), ([^\[\]()]+)([\])])", message)
    assert m, message

    def num(text: str) -> float:
        return 2.0 ** 63 if text.strip() == "2^63" else float(text)

    return m.group(1), num(m.group(2)), num(m.group(3)), m.group(4)


def _list_value(key: Key, v: float) -> Any:
    size = {"current": 3, "initial.q_deg": 8, "initial.head_position": 3,
            "initial.head_rpy_deg": 3, "tasks[].setpoints[].value": 6}.get(key.path)
    return [v] * size if size else v


def _sections() -> dict[str, set[str]]:
    """Documented keys per section (the parent path), ``<quantity>`` laws apart."""
    out: dict[str, set[str]] = {}
    for key in SCENARIO_KEYS:
        parent, _, name = key.path.rpartition(".")
        out.setdefault(parent, set()).add(name)
    return out


UNKNOWN_PROBES = {
    # documented section -> the dotted path of an unknown key in it
    "": "zzz", "initial": "initial.zzz", "tasks[]": "tasks.0.zzz",
    "tasks[].setpoints[]": "tasks.1.setpoints.0.zzz", "reference": "reference.zzz",
    "allocation": "allocation.zzz", "estimation": "estimation.zzz", "world": "world.zzz",
    "world.uncertainty": "world.uncertainty.zzz", "world.current": "world.current.zzz",
    "world.current.<quantity>": "world.current.speed.zzz",
    "world.actuators": "world.actuators.zzz",
    "world.actuators.faults[]": "world.actuators.faults.0.zzz",
    "world.sensors": "world.sensors.zzz", "world.sensors.<channel>": "world.sensors.position.zzz",
    "<quantity>": "world.uncertainty.drag.zzz",
}


SECTION_CONTEXT: dict[str, dict[str, Any]] = {
    "world.current": {"world.current.speed": 0.1},
    "world.current.<quantity>": {"world.current.speed": {"mean": 0.1}},
    "world.actuators.faults[]": CONTEXT["world.actuators.faults[]"],
    "world.sensors.<channel>": {"world.sensors.position": {}},
    "<quantity>": CONTEXT["<quantity>"],
}


@pytest.mark.parametrize("section", sorted(UNKNOWN_PROBES))
def test_every_accepted_key_is_documented_and_every_documented_one_accepted(
        section: str) -> None:
    context = SECTION_CONTEXT.get(section, {})
    exc = _error({**context, UNKNOWN_PROBES[section]: 1})
    assert exc is not None and "allowed:" in str(exc), exc
    allowed = set(str(exc).split("allowed: ")[1].split(", "))
    if section == "<quantity>":   # a uniform law's keys; the others are checked per law
        allowed |= {"mean", "std"}
    documented = _sections()[section]
    if section == "world.sensors":
        assert documented == {"<channel>"}
        documented = set(SENSOR_CHANNELS)
    assert documented == allowed


def test_the_set_based_keys_of_a_plugin_task_are_documented() -> None:
    documented = _sections()["tasks[].set_based"]
    assert _BOUND_KEYS <= documented


def test_the_sensor_channels_are_documented() -> None:
    text = next(k.text for k in SCENARIO_KEYS if k.path == "world.sensors.<channel>")
    for channel in SENSOR_CHANNELS:
        assert channel in text


def _ranged() -> list[Key]:
    return [k for k in SCENARIO_KEYS if k.bounded and k.kind in ("number", "integer",
                                                                   "list", "quantity",
                                                                   "process")]


@pytest.mark.parametrize("key", _ranged(), ids=lambda k: k.path)
def test_every_documented_range_is_the_one_the_validator_enforces(key: Key) -> None:
    integer = key.kind == "integer"
    outside = []
    if math.isfinite(key.low):
        outside.append(key.low if key.low_open else key.low - max(1.0, abs(key.low)))
    if math.isfinite(key.high):
        outside.append(key.high if key.high_open else key.high + max(1.0, abs(key.high)))
    assert outside, f"{key.path}: a range with no finite bound checks nothing"
    if math.isfinite(key.high):
        inside = (key.low + key.high) / 2 if math.isfinite(key.low) else key.high - 1.0
    else:
        inside = key.low + 1.0
    for path, field, context in _concrete(key):
        for v in outside:
            value = int(v) if integer else v
            exc = _error({**context, path: _list_value(key, value)})
            assert exc is not None and exc.field.startswith(field), (path, value, exc)
            lo_b, lo, hi, hi_b = _bounds(str(exc))
            assert (lo, hi) == (key.low, key.high), (path, str(exc))
            assert (lo_b == "(", hi_b == ")") == (key.low_open, key.high_open), str(exc)
        value = int(inside) if integer else inside
        exc = _error({**context, path: _list_value(key, value)})
        assert exc is None or not exc.field.startswith(field), (path, value, exc)


def test_the_choices_are_the_validators() -> None:
    for key in SCENARIO_KEYS:
        if key.kind != "choice" or key.path in ("tasks[].kind", "tasks[].reference"):
            continue   # both name what is installed or a plugin task's: tests/examples
        if key.path == "tasks[].setpoints[].shape":   # III has no joints task to try it on
            assert key.choices == tuple(SHAPES)
            continue
        for path, field, context in _concrete(key):
            exc = _error({**context, path: "zzz"})
            assert exc is not None and exc.field.startswith(field), (path, exc)
            named = re.search(r"one of (.*?)(?: \(|, got)", str(exc))
            assert named, str(exc)
            assert tuple(named.group(1).split(", ")) == key.choices, (path, str(exc))


DEFAULTS: dict[str, tuple[dict[str, Any], Any]] = {
    # documented key -> (what the scenario needs for the key to be read, where its value lands)
    "step": ({}, lambda s: s.step),
    "record_every": ({}, lambda s: s.record_every),
    "reference.omega_position": ({}, lambda s: s.reference.omega_position),
    "reference.omega_orientation": ({}, lambda s: s.reference.omega_orientation),
    "reference.omega_joints": ({}, lambda s: s.reference.omega_joints),
    "reference.omega_sigma": ({}, lambda s: s.reference.omega_sigma),
    "reference.lam": ({}, lambda s: s.reference.lam),
    "reference.delta": ({}, lambda s: s.reference.delta),
    "tasks[].set_based.band": ({"tasks.0.set_based.activation": "smooth"},
                               lambda s: s.tasks[0].band),
    "tasks[].set_based.release_rate": ({"tasks.0.set_based.activation": "smooth"},
                                       lambda s: s.tasks[0].release_rate),
    "tasks[].set_based.margin": ({}, lambda s: s.tasks[0].margin),
    "tasks[].set_based.hysteresis": ({}, lambda s: s.tasks[0].hysteresis),
    "tasks[].set_based.activation": ({}, lambda s: s.tasks[0].activation),
    "tasks[].set_based.sigma_max": ({}, lambda s: s.tasks[0].upper),
    "allocation.method": ({}, lambda s: s.allocation.method),
    "allocation.threshold": ({}, lambda s: s.allocation.threshold),
    "estimation.filter": ({}, lambda s: s.estimation.filter),
    "estimation.linear_acceleration": ({}, lambda s: s.estimation.linear_acceleration),
    "estimation.angular_acceleration_deg": ({}, lambda s: math.degrees(
        s.estimation.angular_acceleration)),
    "estimation.joint_acceleration_deg": ({}, lambda s: math.degrees(
        s.estimation.joint_acceleration)),
    "world.seed": ({"world": {}}, lambda s: s.world.seed),
    "world.actuators.saturation": ({"world.actuators": {}}, lambda s: s.world.actuators.saturation),
    "world.actuators.lag": ({"world.actuators": {}}, lambda s: s.world.actuators.lag),
    "world.actuators.rate_limit": ({"world.actuators": {}}, lambda s: s.world.actuators.rate_limit),
    "world.actuators.faults[].efficiency": (
        {"world.actuators.faults": [{"thruster": "thruster4", "t": 1.0}]},
        lambda s: s.world.actuators.faults[0].efficiency),
    "world.current.direction_deg": ({"world.current.speed": 0.1},
                                    lambda s: math.degrees(s.world.current.direction.mean)),
    "world.current.elevation_deg": ({"world.current.speed": 0.1},
                                    lambda s: math.degrees(s.world.current.elevation.mean)),
    "world.current.depth_gradient_per_m": ({"world.current.speed": 0.1},
                                           lambda s: s.world.current.depth_gradient),
    "world.current.reference_depth_m": ({"world.current.speed": 0.1},
                                        lambda s: s.world.current.reference_depth),
    "world.current.<quantity>.std": ({"world.current.speed": {"mean": 0.1}},
                                     lambda s: s.world.current.speed.std),
    "world.current.<quantity>.time_constant_s": (
        {"world.current.speed": {"mean": 0.1}}, lambda s: s.world.current.speed.time_constant),
    "world.sensors.<channel>.noise_std": ({"world.sensors.position": {}},
                                          lambda s: s.world.sensors["position"].noise_std),
    "world.sensors.<channel>.bias_std": ({"world.sensors.position": {}},
                                         lambda s: s.world.sensors["position"].bias_std),
    "world.sensors.<channel>.bias_time_constant_s": (
        {"world.sensors.position": {}},
        lambda s: s.world.sensors["position"].bias_time_constant),
    "world.sensors.<channel>.latency_steps": (
        {"world.sensors.position": {}}, lambda s: s.world.sensors["position"].latency_steps),
}
"""Where each documented default can be read back from a validated scenario."""


def _literal(text: str) -> Any:
    """A documented default as a value: a number, a boolean or a word (else None)."""
    words = {"true": True, "false": False, "inf": math.inf}
    if text in words:
        return words[text]
    try:
        return float(text)
    except ValueError:
        return text if re.fullmatch(r"[a-z]+", text) else None


def test_every_plain_documented_default_is_checked() -> None:
    plain = {k.path for k in SCENARIO_KEYS
             if _literal(k.default) is not None and k.default not in ("required",)}
    assert plain <= set(DEFAULTS), sorted(plain - set(DEFAULTS))


@pytest.mark.parametrize("path", sorted(DEFAULTS))
def test_every_documented_default_is_what_a_file_without_the_key_gets(path: str) -> None:
    key = next(k for k in SCENARIO_KEYS if k.path == path)
    context, read = DEFAULTS[path]
    got = read(scenario_from_dict(_data(context)))
    want = _literal(key.default)
    if isinstance(want, float):
        assert float(got) == pytest.approx(want, rel=1e-12), (path, got, key.default)
    else:
        assert got == want, (path, got, key.default)
