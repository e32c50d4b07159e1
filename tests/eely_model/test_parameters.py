"""Parameter files: the shipped file loads; every listed fault names its field."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from eely_model import ParameterError, default_parameter_path, load_model, load_parameters
from eely_model.parameters import ModelParameters


def _default() -> dict:
    return yaml.safe_load(Path(default_parameter_path()).read_text())


def _write(tmp_path: Path, data: dict) -> Path:
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_default_file_loads_into_frozen_dataclasses():
    params = load_parameters()
    assert isinstance(params, ModelParameters)
    assert (params.n_links, params.n_joints, params.n_thrusters) == (9, 8, 7)
    assert params.environment.rho == 1000.0 and params.environment.gravity == 9.81
    assert params.allocation_damping == 0.0071
    assert [j.axis for j in params.joints[:2]] == [(0.0, 0.0, 1.0), (0.0, 1.0, 0.0)]
    assert [t.link for t in params.thrusters] == [2, 2, 4, 4, 4, 6, 6]
    for link in params.links:
        # neutral: mass = rho pi r^2 l
        assert link.mass == pytest.approx(1000.0 * link.volume, abs=1e-8)
    with pytest.raises(AttributeError):
        params.links[0].length = 1.0  # type: ignore[misc]


def _mutate(data: dict, path: str, value: object) -> None:
    keys = path.split(".")
    node = data
    for key in keys[:-1]:
        node = node[int(key)] if isinstance(node, list) else node[key]
    last = keys[-1]
    if value is _DELETE:
        del node[last]
    else:
        node[int(last) if isinstance(node, list) else last] = value


_DELETE = object()

FAULTS = [
    # (what to change, new value, field named in the message, phrase in the message)
    ("environment.rho", _DELETE, "environment.rho", "missing"),
    ("links.2.mass", _DELETE, "links[2].mass", "missing"),
    ("thrusters.0.direction", _DELETE, "thrusters[0].direction", "missing"),
    ("environment.viscosity", 1e-3, "environment.viscosity", "unknown key"),
    ("links.1.colour", "red", "links[1].colour", "unknown key"),
    ("links.2.length", -0.1, "links[2].length", "(0, inf) m"),
    ("links.4.mass", -3.0, "links[4].mass", "(0, inf) kg"),
    ("links.0.radius", 0.0, "links[0].radius", "(0, inf) m"),
    ("links.3.length", math.nan, "links[3].length", "finite"),
    ("hydrodynamics.C_dc", math.nan, "hydrodynamics.C_dc", "finite"),
    ("environment.gravity", math.inf, "environment.gravity", "finite"),
    ("thrusters.3.link", 10, "thrusters[3].link", "[1, 9]"),
    ("thrusters.3.link", 0, "thrusters[3].link", "[1, 9]"),
    ("thrusters.1.direction", [0.0, 0.0, 0.0], "thrusters[1].direction", "non-zero"),
    ("joints.2.axis", [0.0, 0.0, 0.0], "joints[2].axis", "non-zero"),
    ("joints.2.axis", "w", "joints[2].axis", "x, y, z"),
    ("thrusters.1.position", [0.1, 0.2], "thrusters[1].position", "3 numbers"),
    ("hydrodynamics.quadrature_nodes", 0, "hydrodynamics.quadrature_nodes", "[1, 64]"),
    ("environment.buoyancy_ratio", -1.0, "environment.buoyancy_ratio", "[0, inf)"),
    ("actuation.allocation_damping", "small", "actuation.allocation_damping", "number"),
]


@pytest.mark.parametrize(("path", "value", "field", "phrase"), FAULTS,
                         ids=[f"{p}={v!r}" for p, v, _, _ in FAULTS])
def test_bad_file_names_the_field(tmp_path, path, value, field, phrase):
    data = _default()
    _mutate(data, path, value)
    with pytest.raises(ParameterError) as info:
        load_parameters(_write(tmp_path, data))
    assert info.value.field == field
    assert str(info.value).startswith(field)
    assert phrase in str(info.value)


def test_joint_count_must_match_links(tmp_path):
    data = _default()
    data["joints"].pop()
    with pytest.raises(ParameterError, match=r"joints: must list n_links - 1 = 8 joints, got 7"):
        load_parameters(_write(tmp_path, data))


def test_duplicate_names_are_rejected(tmp_path):
    data = _default()
    data["thrusters"][2]["name"] = "thruster1"
    with pytest.raises(ParameterError, match=r"thrusters\[2\]\.name: duplicate"):
        load_parameters(_write(tmp_path, data))


def test_unreadable_and_invalid_yaml(tmp_path):
    with pytest.raises(ParameterError, match="cannot read"):
        load_parameters(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("links: [unclosed")
    with pytest.raises(ParameterError, match="not valid YAML"):
        load_parameters(bad)


def test_per_link_hydrodynamics_override(tmp_path):
    data = _default()
    data["links"][4]["hydrodynamics"] = {"C_dc": 0.9}
    params = load_parameters(_write(tmp_path, data))
    assert params.links[4].hydrodynamics.C_dc == 0.9
    assert params.links[3].hydrodynamics.C_dc == 0.5
    data["links"][4]["hydrodynamics"] = {"C_dq": 0.9}
    with pytest.raises(ParameterError, match=r"links\[4\]\.hydrodynamics\.C_dq: unknown key"):
        load_parameters(_write(tmp_path, data))


def test_with_environment_validates():
    with pytest.raises(ParameterError, match="environment.rho"):
        load_parameters().with_environment(rho=-1.0)
    with pytest.raises(ParameterError, match=r"links\[0\]\.hydrodynamics\.C_dx"):
        load_parameters().with_hydrodynamics(C_dx=math.nan)


def test_load_model_from_a_copied_file(tmp_path):
    model = load_model(_write(tmp_path, _default()))
    assert model.n_state == 29 and model.params.source.endswith("params.yaml")
