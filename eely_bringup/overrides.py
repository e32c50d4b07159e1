"""``--set KEY=VALUE`` overrides: parsed (values are YAML) and written back exactly.

:func:`parse_overrides` is what ``eely sim``, ``eely launch`` and ``eely campaign`` read;
:func:`format_override` writes a value so that :func:`parse_overrides` gives it back bit for
bit (a float in its shortest round-trip form, YAML 1.1 spelling), which is what lets a
campaign print the exact ``eely sim`` command of each of its runs.
"""

from __future__ import annotations

import math
import shlex
from collections.abc import Mapping, Sequence
from typing import Any

import yaml

from eely_bringup.errors import ScenarioError


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``KEY=VALUE`` pairs -> flat dotted overrides (values are YAML).

    Keys starting with ``gains.`` are gains (see :func:`eely_model.scenario.split_overrides`).
    """
    over: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ScenarioError("--set", f"expected KEY=VALUE, got {item!r}")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ScenarioError(f"--set {key}", f"value is not valid YAML: {exc}") from exc
        over[key] = value
    return over


def _float_text(v: float) -> str:
    if math.isnan(v):
        return ".nan"
    if math.isinf(v):
        return ".inf" if v > 0 else "-.inf"
    text = repr(v)
    mantissa, e, exponent = text.partition("e")
    if "." not in mantissa:                 # YAML 1.1 floats need a dot: 1e-05 -> 1.0e-05
        mantissa += ".0"
    if e and exponent[0] not in "+-":
        exponent = "+" + exponent
    return mantissa + (f"e{exponent}" if e else "")


def format_value(v: Any) -> str:
    """YAML text of ``v`` that :func:`parse_overrides` reads back equal (floats exactly)."""
    if isinstance(v, bool) or v is None:
        text = yaml.safe_dump(v, default_flow_style=True).strip().removesuffix("...").strip()
    elif isinstance(v, float):
        text = _float_text(v)
    elif isinstance(v, int):
        text = str(v)
    elif isinstance(v, str):
        text = yaml.safe_dump(v, default_flow_style=True, width=1 << 30).strip()
        text = text.removesuffix("...").strip()
    elif isinstance(v, Sequence):
        text = "[" + ", ".join(format_value(x) for x in v) + "]"
    elif isinstance(v, Mapping):
        text = "{" + ", ".join(f"{k}: {format_value(x)}" for k, x in v.items()) + "}"
    else:
        raise ScenarioError("--set", f"cannot write a value of type {type(v).__name__}")
    back = yaml.safe_load(text)
    if back != v or (isinstance(v, float) and type(back) is not float):
        raise ScenarioError("--set", f"{v!r} does not read back from {text!r}")
    return text


def format_override(key: str, value: Any) -> str:
    """``KEY=VALUE`` that :func:`parse_overrides` reads back as ``{key: value}``."""
    return f"{key}={format_value(value)}"


def sim_command(scenario: str, controller: str, sets: Sequence[str], out: str,
                portable: bool = False) -> str:
    """The shell command of an ``eely sim`` run with these ``--set`` items.

    ``portable``: in portable mode (``eely --portable sim``).
    """
    words = ["eely", *(["--portable"] if portable else []), "sim", scenario, "--controller",
             controller]
    for item in sets:
        words += ["--set", item]
    words += ["--out", out]
    return " ".join(shlex.quote(w) for w in words)
