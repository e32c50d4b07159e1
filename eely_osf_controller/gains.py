"""Controller gains: each law's defaults, a gains file and overrides -> validated data.

Every installed law declares its gains (:attr:`ControlLaw.gain_ranges
<eely_osf_controller.laws.ControlLaw.gain_ranges>`) and their defaults per task kind
(:attr:`ControlLaw.default_gains <eely_osf_controller.laws.ControlLaw.default_gains>`: the
study's gains for ``pid``, ``sta`` and ``gsta``, SPEC 4); a task kind may declare defaults
for laws that know nothing of it (:attr:`TaskKind.default_gains
<eely_osf_controller.tasks.TaskKind.default_gains>`). A user file (``eely sim --gains
FILE``) is merged over them entry by entry, so it needs only what it changes::

    gsta:
      head: {k1: 9.0}          # a scalar: every component; a list: one per component
    mylaw:                     # any installed law
      joints: {k: [1, 1, 1, 1, 2, 2, 2, 2]}

Unknown laws, task kinds or gain names and out-of-range values raise :class:`GainsError`
naming the field (``law.task.gain``) and the allowed range.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from eely_model.files import read_yaml_mapping
from eely_osf_controller.errors import GainsError


def merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """Deep merge of nested mappings: ``over``'s leaves replace ``base``'s."""
    out = copy.deepcopy(dict(base))
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


@dataclass(frozen=True)
class Gains:
    """Validated gains: ``values[law][task][gain]`` is a float or a tuple of floats."""

    values: Mapping[str, Mapping[str, Mapping[str, float | tuple[float, ...]]]]
    source: str = "<defaults>"

    def for_task(self, law: str, kind: str, size: int) -> dict[str, np.ndarray]:
        """Per-component gain arrays (size,) of one task under one law.

        Raises :class:`GainsError` naming ``law.kind`` if the law has no gains for that
        task kind (neither the law nor the task declares defaults, and no file gave them).
        """
        tasks = self.values.get(law)
        if tasks is None:
            raise GainsError(law, f"no gains for this law; gains are known for "
                             f"{', '.join(self.values)}")
        entry = tasks.get(kind)
        if entry is None:
            raise GainsError(f"{law}.{kind}", f"no gains for the {kind} task under {law}: "
                             f"give them in a gains file ({law}: {{{kind}: {{...}}}})")
        out: dict[str, np.ndarray] = {}
        for name, v in entry.items():
            arr = np.full(size, v) if isinstance(v, float) else np.asarray(v, dtype=float)
            if arr.shape != (size,):
                raise GainsError(f"{law}.{kind}.{name}",
                                 f"expected a scalar or {size} values, got {len(arr)}")
            out[name] = arr
        return out


def default_gains_data() -> dict[str, dict[str, dict[str, Any]]]:
    """Every installed law's default gains, with the task kinds' defaults for it.

    A law's own defaults for a task kind win over the kind's for that law.
    """
    from eely_osf_controller import plugins

    data: dict[str, dict[str, dict[str, Any]]] = {}
    for name in plugins.law_names():
        law = plugins.law_class(name)
        data[name] = copy.deepcopy({k: dict(v) for k, v in law.default_gains.items()})
    for kind in plugins.task_names():
        task = plugins.task_class(kind)
        for law, entry in task.default_gains.items():
            if law in data and kind not in data[law]:
                data[law][kind] = dict(entry)
    return data


def gains_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Gains:
    """Validate a gains mapping ``{law: {task kind: {gain: value}}}``.

    Every law must be installed, every task kind installed, every gain one of the law's
    (:attr:`~eely_osf_controller.laws.ControlLaw.gain_ranges`) in its range, and every task
    entry complete.
    """
    from eely_osf_controller import plugins

    if not isinstance(data, Mapping):
        raise GainsError("gains", f"must be a mapping of laws, got {type(data).__name__}")
    laws = plugins.law_names()
    kinds = plugins.task_names()
    values: dict[str, dict[str, dict[str, float | tuple[float, ...]]]] = {}
    for law, tasks in data.items():
        if law not in laws:
            raise GainsError(f"{law}", f"unknown law; installed: {', '.join(laws)}")
        if not isinstance(tasks, Mapping):
            raise GainsError(law, "must be a mapping of task kinds")
        ranges = plugins.law_class(law).gain_ranges
        values[law] = {}
        for kind, entry in tasks.items():
            if kind not in kinds:
                raise GainsError(f"{law}.{kind}",
                                 f"unknown task kind; installed: {', '.join(kinds)}")
            if not isinstance(entry, Mapping):
                raise GainsError(f"{law}.{kind}", "must be a mapping of gains")
            for name in entry:
                if name not in ranges:
                    raise GainsError(f"{law}.{kind}.{name}",
                                     f"unknown gain; {law} takes: {', '.join(ranges)}")
            values[law][kind] = {}
            for name, bound in ranges.items():
                field = f"{law}.{kind}.{name}"
                if name not in entry:
                    raise GainsError(field, "missing")
                values[law][kind][name] = gain_value(entry[name], field, bound)
    return Gains(values, source)


def gain_value(v: Any, field: str, bound: str) -> float | tuple[float, ...]:
    """A gain's value checked against its range (``"[0, inf)"``, ``"(0, inf)"``, ``"[0, 1]"``).

    A scalar gives a float; a list, a tuple of floats (one per component).
    """
    items = v if isinstance(v, list | tuple) else [v]
    out = []
    for item in items:
        if isinstance(item, bool) or not isinstance(item, int | float):
            raise GainsError(field, f"must be a number or a list of numbers, got {v!r}")
        x = float(item)
        ok = np.isfinite(x) and (x > 0.0 if bound.startswith("(") else x >= 0.0)
        if bound == "[0, 1]":
            ok = ok and x <= 1.0
        if not ok:
            raise GainsError(field, f"must be in {bound}, got {x}")
        out.append(x)
    if not out:
        raise GainsError(field, "empty list")
    return out[0] if not isinstance(v, list | tuple) else tuple(out)


def load_gains(path: str | Path | None = None,
               overrides: Mapping[str, Any] | None = None) -> Gains:
    """The installed laws' default gains, a user file and then ``overrides`` merged over."""
    data: dict[str, Any] = default_gains_data()
    source = "<defaults>"
    if path is not None:
        user = read_yaml_mapping(path, "gains", "a mapping of laws", GainsError, empty_ok=True)
        data = merge(data, user)
        source = str(path)
    if overrides:
        data = merge(data, overrides)
    return gains_from_dict(data, source)
