"""Checks of scenario fields: numbers in a range, choices, mappings, known keys.

Each raises :class:`~eely_model.errors.ScenarioError` naming the field (``tasks[1].t``,
``world.current.speed.std``) and what is allowed. Shared by the scenario schema
(:mod:`eely_model.scenario`) and its ``world`` section (:mod:`eely_model.world`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from eely_model.errors import ScenarioError


def number(v: Any, field: str, low: float = -math.inf, high: float = math.inf,
           low_open: bool = False) -> float:
    """``v`` as a finite float in ``[low, high]`` (``(low, high]`` with ``low_open``)."""
    bound = f"{'(' if low_open else '['}{low:g}, {high:g}]"
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ScenarioError(field, f"must be a number in {bound}, got {v!r}")
    x = float(v)
    if not (math.isfinite(x) and (x > low if low_open else x >= low) and x <= high):
        raise ScenarioError(field, f"must be in {bound}, got {x:g}")
    return x


def choice(v: Any, field: str, choices: Sequence[str]) -> str:
    """``v``, which must be one of ``choices``."""
    if not isinstance(v, str) or v not in choices:
        raise ScenarioError(field, f"must be one of {', '.join(choices)}, got {v!r}")
    return v


def mapping(v: Any, field: str) -> Mapping[str, Any]:
    """``v``, which must be a mapping."""
    if not isinstance(v, Mapping):
        raise ScenarioError(field, f"must be a mapping, got {v!r}")
    return v


def unknown(data: Mapping[str, Any], allowed: set[str], field: str) -> None:
    """Raise for the first key of ``data`` not in ``allowed`` (``field`` '' at the top)."""
    extra = sorted(set(data) - allowed)
    if extra:
        where = f"{field}.{extra[0]}" if field else extra[0]
        raise ScenarioError(where, f"unknown key; allowed: {', '.join(sorted(allowed))}")


def keyed_mapping(v: Any, field: str, allowed: set[str]) -> Mapping[str, Any]:
    """``v``, which must be a mapping with keys from ``allowed`` only."""
    m = mapping(v, field)
    unknown(m, allowed, field)
    return m
