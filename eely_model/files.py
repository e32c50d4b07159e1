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


def list_shipped(folder: Path, field: str, error: type[ParameterError] = ParameterError
                 ) -> list[tuple[str, str, Path]]:
    """``(id, title, path)`` of every YAML file in ``folder`` (scenarios, campaigns)."""
    out = []
    for path in sorted(folder.glob("*.yaml")):
        data = read_yaml_mapping(path, field, error=error)
        out.append((str(data.get("id", path.stem)), str(data.get("title", "")), path))
    return out


def resolve_shipped(name: str | Path, field: str, shipped: list[tuple[str, str, Path]],
                    error: type[ParameterError] = ParameterError) -> Path:
    """A shipped id (from :func:`list_shipped`) or a path to a YAML file."""
    p = Path(name)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if not p.is_file():
            raise error(field, f"{p}: no such file")
        return p
    by_id = {sid: path for sid, _, path in shipped}
    if str(name) not in by_id:
        raise error(field, f"unknown {field} {name!r}; shipped: "
                    f"{', '.join(by_id) or 'none'} (or give a path to a YAML file)")
    return by_id[str(name)]
