"""Controller gains: YAML -> validated, frozen data (SPEC 4).

The shipped file ``eely_osf_controller/data/gains.yaml`` holds the study's gains. A user
file is merged over it entry by entry, so it needs only what it changes. Unknown laws,
tasks or gain names and out-of-range values raise :class:`GainsError` naming the field.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from eely_model.files import read_yaml_mapping
from eely_osf_controller.errors import GainsError
from eely_osf_controller.tasks import TASK_KINDS

GAIN_NAMES: dict[str, dict[str, str]] = {
    # law -> gain -> allowed range ("[0, inf)" or "(0, inf)")
    "pid": {"kp": "[0, inf)", "kd": "[0, inf)", "ki": "[0, inf)", "k_dis": "[0, inf)"},
    "sta": {"alpha_m": "(0, inf)", "eps1": "[0, inf)", "omega1": "[0, inf)",
            "lambda1": "[0, inf)", "gamma1": "[0, inf)"},
    "gsta": {"k1": "[0, inf)", "k2": "[0, inf)", "beta": "[0, inf)"},
}
"""Gain names per law and the range each must lie in."""


def default_gains_path() -> Path:
    """Path of the shipped gains file."""
    return Path(str(resources.files("eely_osf_controller") / "data" / "gains.yaml"))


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
        """Per-component gain arrays (size,) of one task under one law."""
        out: dict[str, np.ndarray] = {}
        for name, v in self.values[law][kind].items():
            arr = np.full(size, v) if isinstance(v, float) else np.asarray(v, dtype=float)
            if arr.shape != (size,):
                raise GainsError(f"{law}.{kind}.{name}",
                                 f"expected a scalar or {size} values, got {len(arr)}")
            out[name] = arr
        return out


def gains_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Gains:
    """Validate a full gains mapping (every law, task and gain present)."""
    if not isinstance(data, Mapping):
        raise GainsError("gains", f"must be a mapping of laws, got {type(data).__name__}")
    values: dict[str, dict[str, dict[str, float | tuple[float, ...]]]] = {}
    for law in data:
        if law not in GAIN_NAMES:
            raise GainsError(f"{law}", f"unknown law; allowed: {', '.join(GAIN_NAMES)}")
    for law, names in GAIN_NAMES.items():
        tasks = data.get(law)
        if not isinstance(tasks, Mapping):
            raise GainsError(law, "missing or not a mapping of tasks")
        values[law] = {}
        for kind in tasks:
            if kind not in TASK_KINDS:
                raise GainsError(f"{law}.{kind}",
                                 f"unknown task; allowed: {', '.join(TASK_KINDS)}")
        for kind in TASK_KINDS:
            entry = tasks.get(kind)
            if not isinstance(entry, Mapping):
                raise GainsError(f"{law}.{kind}", "missing or not a mapping of gains")
            values[law][kind] = {}
            for name in entry:
                if name not in names:
                    raise GainsError(f"{law}.{kind}.{name}",
                                     f"unknown gain; allowed: {', '.join(names)}")
            for name, bound in names.items():
                field = f"{law}.{kind}.{name}"
                if name not in entry:
                    raise GainsError(field, "missing")
                values[law][kind][name] = _gain_value(entry[name], field, bound)
    return Gains(values, source)


def _gain_value(v: Any, field: str, bound: str) -> float | tuple[float, ...]:
    items = v if isinstance(v, list | tuple) else [v]
    out = []
    for item in items:
        if isinstance(item, bool) or not isinstance(item, int | float):
            raise GainsError(field, f"must be a number or a list of numbers, got {v!r}")
        x = float(item)
        ok = np.isfinite(x) and (x > 0.0 if bound.startswith("(") else x >= 0.0)
        if not ok:
            raise GainsError(field, f"must be in {bound}, got {x}")
        out.append(x)
    if not out:
        raise GainsError(field, "empty list")
    return out[0] if not isinstance(v, list | tuple) else tuple(out)


def load_gains(path: str | Path | None = None,
               overrides: Mapping[str, Any] | None = None) -> Gains:
    """The shipped gains, with a user file and then ``overrides`` merged over them."""
    with default_gains_path().open() as fh:
        data: dict[str, Any] = yaml.safe_load(fh)
    source = "<defaults>"
    if path is not None:
        user = read_yaml_mapping(path, "gains", "a mapping of laws", GainsError, empty_ok=True)
        data = merge(data, user)
        source = str(path)
    if overrides:
        data = merge(data, overrides)
    return gains_from_dict(data, source)
