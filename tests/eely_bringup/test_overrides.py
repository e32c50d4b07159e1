"""``--set`` values: parsed as YAML, written back so that they read back exactly."""

from __future__ import annotations

import math
import shlex

import numpy as np
import pytest

from eely_bringup.errors import ScenarioError
from eely_bringup.overrides import format_override, parse_overrides, sim_command


def test_floats_read_back_bit_for_bit():
    rng = np.random.default_rng(11)
    values = [0.1, 1e-05, -2.5e-300, 1e20, 123456789.0, 5e-324, 1.0, -0.0, 0.30000000000000004]
    values += [float(x) for x in rng.normal(size=200) * 10.0 ** rng.integers(-30, 30, 200)]
    for v in values:
        back = parse_overrides([format_override("k", v)])["k"]
        assert type(back) is float and back == v and math.copysign(1, back) == math.copysign(1, v)


def test_other_values_read_back_with_their_type():
    for v in (7, 2 ** 62 + 1, True, False, None, "yes", "1.0", "null", "a b", "x=y",
              [0.1, 2, "dls"], {"a": 1e-7, "b": [1, 2]}, math.inf, -math.inf):
        back = parse_overrides([format_override("k", v)])["k"]
        assert back == v and type(back) is type(v)


def test_parse_names_the_bad_item():
    with pytest.raises(ScenarioError, match="expected KEY=VALUE"):
        parse_overrides(["duration"])
    with pytest.raises(ScenarioError, match="--set duration: value is not valid YAML"):
        parse_overrides(["duration=[1,"])


def test_sim_command_is_a_shell_command_of_the_items():
    cmd = sim_command("IV", "gsta", [format_override("world.name", "a b"),
                                      format_override("duration", 2.0)], "runs/x")
    words = shlex.split(cmd)
    assert words[:5] == ["eely", "sim", "IV", "--controller", "gsta"]
    assert parse_overrides([words[6], words[8]]) == {"world.name": "a b", "duration": 2.0}
