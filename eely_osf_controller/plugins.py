"""Control laws and task kinds found through Python entry points (SPEC 14).

A law is an entry point of the group ``eely.laws`` whose name is the law's name and whose
object is a :class:`~eely_osf_controller.laws.ControlLaw` subclass; a task kind, one of
``eely.tasks`` whose object is a :class:`~eely_osf_controller.tasks.TaskKind` subclass.
The suite's own laws (``pid``, ``sta``, ``gsta``) and task kinds (``head``, ``joints``,
``sigma``) are registered the same way in its ``pyproject.toml``, so a plugin and a
built-in are found, listed and used alike::

    [project.entry-points."eely.laws"]
    mylaw = "my_package.laws:MyLaw"

A plugin that fails to import, or whose object is not what its group needs, is reported by
name with its error (:func:`broken_laws`, :func:`broken_tasks`, ``eely laws``) and does not
stop the others. Discovery reads the installed distributions' metadata once per process
(:func:`refresh` reads it again, after a ``pip install`` in a running process).
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib import metadata
from typing import Any

from eely_osf_controller.errors import ControllerError

LAW_GROUP = "eely.laws"
"""Entry-point group of the control laws."""
TASK_GROUP = "eely.tasks"
"""Entry-point group of the task kinds."""


@dataclass(frozen=True)
class Plugin:
    """One entry point of a group, loaded.

    Attributes
    ----------
    name : the law's or the task kind's name (the entry point's).
    group : :data:`LAW_GROUP` or :data:`TASK_GROUP`.
    value : the entry point's ``module:object``.
    distribution, version : the distribution that provides it, and its version.
    obj : the loaded class (None if it did not load).
    error : why it did not load ('' if it did).
    """

    name: str
    group: str
    value: str
    distribution: str
    version: str
    obj: Any = None
    error: str = ""

    @property
    def description(self) -> str:
        """The first line of the class's docstring ('' without one)."""
        if self.obj is None:
            return ""
        doc = inspect.getdoc(self.obj) or ""
        return doc.splitlines()[0].replace("``", "") if doc else ""


def _entry_points(group: str) -> list[tuple[metadata.EntryPoint, str, str]]:
    """The group's entry points with their distribution's name and version, deduplicated.

    One distribution found twice on the path (an editable and a regular install) gives
    its entry points once.
    """
    seen: set[tuple[str, str, str]] = set()
    out = []
    for dist in metadata.distributions():
        dist_name = dist.metadata["Name"] or "?"
        for ep in dist.entry_points:
            if ep.group != group:
                continue
            key = (ep.name, ep.value, dist_name)
            if key in seen:
                continue
            seen.add(key)
            out.append((ep, dist_name, dist.version))
    return sorted(out, key=lambda item: (item[0].name, item[1]))


def _load(group: str, check: Callable[[str, Any], str]) -> dict[str, Plugin]:
    """Every entry point of ``group``, loaded and checked (``check`` returns a reason)."""
    found: dict[str, Plugin] = {}
    for ep, dist, version in _entry_points(group):
        if ep.name in found:                 # two distributions claim one name
            first = found[ep.name]
            found[ep.name] = Plugin(ep.name, group, ep.value, dist, version, None,
                                    f"the name is registered twice: by {first.distribution} "
                                    f"({first.value}) and by {dist} ({ep.value})")
            continue
        try:
            obj = ep.load()
        except Exception as exc:  # noqa: BLE001 - a broken plugin is named, never fatal
            found[ep.name] = Plugin(ep.name, group, ep.value, dist, version, None,
                                    f"{type(exc).__name__}: {exc}")
            continue
        why = check(ep.name, obj)
        found[ep.name] = Plugin(ep.name, group, ep.value, dist, version,
                                None if why else obj, why)
    return found


def _check_law(name: str, obj: Any) -> str:
    from eely_osf_controller.laws import ControlLaw, law_declaration_error

    if not (inspect.isclass(obj) and issubclass(obj, ControlLaw)):
        return f"{obj!r} is not a subclass of eely_osf_controller.laws.ControlLaw"
    return law_declaration_error(name, obj)


def _check_task(name: str, obj: Any) -> str:
    from eely_osf_controller.tasks import TaskKind, task_declaration_error

    if not (inspect.isclass(obj) and issubclass(obj, TaskKind)):
        return f"{obj!r} is not a subclass of eely_osf_controller.tasks.TaskKind"
    return task_declaration_error(name, obj)


@functools.cache
def _plugins(group: str) -> dict[str, Plugin]:
    return _load(group, _check_law if group == LAW_GROUP else _check_task)


def refresh() -> None:
    """Read the installed distributions' entry points again (after a ``pip install``)."""
    from eely_model.scenario import installed_task_kinds

    _plugins.cache_clear()
    installed_task_kinds.cache_clear()


def laws() -> dict[str, Plugin]:
    """Every entry point of ``eely.laws``, loaded or not, by name."""
    return _plugins(LAW_GROUP)


def tasks() -> dict[str, Plugin]:
    """Every entry point of ``eely.tasks``, loaded or not, by name."""
    return _plugins(TASK_GROUP)


def law_names() -> tuple[str, ...]:
    """The names of the laws that loaded, sorted."""
    return tuple(name for name, p in laws().items() if p.obj is not None)


def task_names() -> tuple[str, ...]:
    """The names of the task kinds that loaded, sorted."""
    return tuple(name for name, p in tasks().items() if p.obj is not None)


def _lookup(found: Mapping[str, Plugin], name: str, field: str, what: str) -> Any:
    plugin = found.get(name)
    if plugin is not None and plugin.obj is not None:
        return plugin.obj
    if plugin is not None:
        raise ControllerError(f"{field}: the {what} {name!r} ({plugin.distribution} "
                              f"{plugin.version}, {plugin.value}) failed to load: "
                              f"{plugin.error}")
    names = [n for n, p in found.items() if p.obj is not None]
    if not names:
        raise ControllerError(f"{field}: no {what} is installed (is the eely-osf "
                              "distribution installed? pip install .)")
    raise ControllerError(f"{field}: no {what} {name!r} is installed; installed: "
                          f"{', '.join(names)}")


def law_class(name: str, field: str = "controller") -> Any:
    """The :class:`~eely_osf_controller.laws.ControlLaw` subclass registered as ``name``.

    Raises :class:`ControllerError` naming ``field`` with the installed laws (or the
    plugin's error if it failed to load).
    """
    return _lookup(laws(), name, field, "control law")


def task_class(name: str, field: str = "kind") -> Any:
    """The :class:`~eely_osf_controller.tasks.TaskKind` subclass registered as ``name``.

    Raises :class:`ControllerError` naming ``field`` with the installed task kinds.
    """
    return _lookup(tasks(), name, field, "task kind")


def broken() -> list[Plugin]:
    """The entry points of both groups that failed to load, with their errors."""
    return [p for found in (laws(), tasks()) for p in found.values() if p.obj is None]


def check_law_name(value: Any) -> str | None:
    """Validator of a ``controller`` parameter: None for an installed law, else the reason."""
    names = law_names()
    if isinstance(value, str) and value in names:
        return None
    plugin = laws().get(value) if isinstance(value, str) else None
    if plugin is not None:
        return f"the control law {value!r} failed to load: {plugin.error}"
    return f"must be an installed control law ({', '.join(names)}), got {value!r}"
