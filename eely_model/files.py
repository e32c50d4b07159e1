"""Reading the suite's YAML files (scenarios, gains) with errors that name the field."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from eely_model.errors import ParameterError


def read_yaml_mapping(path: str | Path, field: str, what: str = "a mapping",
                      error: type[ParameterError] = ParameterError,
                      empty_ok: bool = False) -> dict[str, Any]:
    """The mapping a YAML file holds, or ``error(field, ...)`` saying what is wrong.

    ``what`` completes "must hold ..." (e.g. "a mapping of laws"); with ``empty_ok`` an
    empty file reads as an empty mapping.
    """
    try:
        with Path(path).open() as fh:
            data = yaml.safe_load(fh)
    except OSError as exc:
        raise error(field, f"cannot read {path}: {exc}") from exc
    except yaml.YAMLError as exc:
        raise error(field, f"{path} is not valid YAML: {exc}") from exc
    if data is None and empty_ok:
        return {}
    if not isinstance(data, dict):
        raise error(field, f"{path} must hold {what}")
    return data
