"""Robustness campaigns: a campaign file, its runs, and the task that runs one (pure).

A campaign file (YAML) names base scenarios, controllers, variants (named sets of overrides,
scenario keys or ``gains.*``), fixed overrides for every run (``set``), parameters the
campaign draws for each draw (``parameters``: a distribution per dotted scenario key, as in
a scenario's ``world`` section) or sweeps (``grid``: a list of values per key), the number of
draws and the seed, what each run keeps (``record``) and the pass criteria::

    id: IV-robustness
    scenarios: [IV]
    controllers: [pid, sta, gsta]
    draws: 50
    seed: 2026
    set: {duration: 30.0}
    parameters: {world.current.speed.mean: {dist: uniform, low: 0.1, high: 0.5}}
    grid: {allocation.method: [dls, constrained]}
    record: metrics              # metrics (bag deleted once analysed) | bag
    criteria:
      ame.settled.position: {max: 0.05}
      sigma.min: {min: sigma.sigma_min, offset: -0.005}

Draw ``d`` has one world seed and one set of drawn parameters, shared by every scenario,
variant, grid point and controller (common random numbers: controllers are compared on the
same worlds). Every run is an ``eely sim`` command: :attr:`CampaignRun.sets` are its
``--set`` items, written so that they read back bit for bit, and the task builds its
objects from them exactly as ``eely sim`` does (:func:`~eely_bringup.runner.sim_objects`).
Execution (Dask) is in :mod:`eely_bringup.campaign_exec`, the table and the report in
:mod:`eely_bringup.campaign_report`.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from importlib import resources
from itertools import product
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from eely_bringup.errors import RunError, ScenarioError
from eely_bringup.overrides import format_override, parse_overrides, sim_command
from eely_bringup.portable import cpu_model, portable_active
from eely_model.files import list_shipped, read_yaml_mapping, resolve_shipped
from eely_model.scenario import resolve_scenario_path, scenario_data, set_path
from eely_model.world import Distribution, distribution
from eely_osf_controller import plugins

STUDY_LAWS = ("pid", "sta", "gsta")
"""The controllers of a campaign that names none: the study's laws."""
RECORD = ("metrics", "bag")
TOP_KEYS = ("id", "title", "scenarios", "controllers", "variants", "draws", "seed", "set",
            "parameters", "grid", "record", "criteria", "portable")
"""The keys of a campaign file."""
MAX_RUNS = 100_000
DERIVED = {
    # derived metric: (source metrics, reduction), errors in m and deg as metrics.json has them
    "ame.settled.position": (("ame.settled.x", "ame.settled.y", "ame.settled.z"), "max"),
    "ame.settled.attitude": (("ame.settled.roll", "ame.settled.pitch", "ame.settled.yaw"),
                             "max"),
    "rmse.position": (("rmse.x", "rmse.y", "rmse.z"), "norm"),
    "rmse.attitude": (("rmse.roll", "rmse.pitch", "rmse.yaw"), "norm"),
}
"""Metrics a campaign adds to each row (largest settled error over the axes, RMSE norms)."""


class CampaignError(ScenarioError):
    """A campaign file or override is invalid (the message names the field and range)."""


@dataclass(frozen=True)
class Criterion:
    """A pass criterion on one metric: ``value >= min + offset`` or ``value <= max + offset``.

    ``bound`` is a number or the name of another metric of the same row (``sigma.sigma_min``).
    """

    metric: str
    op: str                                 # "min" | "max"
    bound: float | str
    offset: float = 0.0

    def threshold(self, row: Mapping[str, Any]) -> float | None:
        """The bound for ``row`` (None: the named metric is missing)."""
        if isinstance(self.bound, str):
            v = row.get(self.bound)
            return None if v is None or not _finite(v) else float(v) + self.offset
        return self.bound + self.offset

    def holds(self, row: Mapping[str, Any]) -> bool:
        """Whether the row meets it (a missing or non-finite value does not)."""
        v, b = row.get(self.metric), self.threshold(row)
        if v is None or b is None or not _finite(v):
            return False
        return float(v) >= b if self.op == "min" else float(v) <= b

    def describe(self) -> str:
        """``sigma.min >= sigma.sigma_min - 0.005``."""
        rel = ">=" if self.op == "min" else "<="
        off = "" if self.offset == 0 else f" {'+' if self.offset > 0 else '-'} {abs(self.offset):g}"
        bound = self.bound if isinstance(self.bound, str) else f"{self.bound:g}"
        return f"{self.metric} {rel} {bound}{off}"


@dataclass(frozen=True)
class Campaign:
    """A validated campaign file (with its ``--set`` overrides applied)."""

    id: str
    title: str
    scenarios: tuple[str, ...]
    controllers: tuple[str, ...]
    variants: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...]
    draws: int
    seed: int
    set: tuple[tuple[str, Any], ...]
    parameters: tuple[tuple[str, Distribution], ...]
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    record: str
    criteria: tuple[Criterion, ...]
    data: dict[str, Any] = field(compare=False, hash=False)
    source: str = "<dict>"
    portable: bool = False
    """Every run in portable mode (:mod:`eely_bringup.portable`): rows any x86-64 machine
    reproduces bit for bit; never mixed with native rows."""

    @property
    def grid_points(self) -> int:
        """Points of the grid (1 without one)."""
        return math.prod(len(v) for _, v in self.grid)

    @property
    def n_runs(self) -> int:
        """Runs of the campaign."""
        return (len(self.scenarios) * len(self.variants) * self.grid_points * self.draws
                * len(self.controllers))


@dataclass(frozen=True)
class CampaignRun:
    """One run of a campaign: an ``eely sim`` command and where it sits in the campaign."""

    index: int
    id: str
    scenario: str
    variant: str
    controller: str
    grid_point: int
    draw: int
    seed: int | None
    sets: tuple[str, ...]
    values: tuple[tuple[str, Any], ...]     # the drawn and grid values, by dotted key
    portable: bool = False                  # run in portable mode (the campaign's setting)

    def command(self, out: str | None = None) -> str:
        """The ``eely sim`` command that reproduces this run."""
        return sim_command(self.scenario, self.controller, self.sets,
                           out or f"runs/{self.id}", self.portable)


# ------------------------------------------------------------------------ loading


def campaign_dir() -> Path:
    """Folder of the shipped campaign files."""
    return Path(str(resources.files("eely_bringup") / "campaigns"))


def list_campaigns() -> list[tuple[str, str, Path]]:
    """``(id, title, path)`` of every shipped campaign."""
    return list_shipped(campaign_dir(), "campaign", CampaignError)


def resolve_campaign_path(name: str | Path) -> Path:
    """A shipped campaign id or a path to a YAML file."""
    return resolve_shipped(name, "campaign", list_campaigns(), CampaignError)


def load_campaign(name: str | Path, overrides: Mapping[str, Any] | None = None) -> Campaign:
    """Read, override and validate a campaign (every fault names its field).

    ``overrides``: dotted keys; a key whose first part is a campaign key (:data:`TOP_KEYS`:
    ``draws``, ``seed``, ``criteria.sigma.min.offset``...) changes the campaign, any other
    (``duration``, ``world.current.speed.mean``, ``gains.gsta.head.k1``) is added to ``set``,
    the overrides of every run.
    """
    path = resolve_campaign_path(name)
    data = read_yaml_mapping(path, "campaign", error=CampaignError)
    for key, value in (overrides or {}).items():
        head = key.split(".", 1)[0]
        if head in TOP_KEYS:
            if head in ("set", "variants", "parameters", "grid", "criteria") and "." in key:
                group, rest = key.split(".", 1)
                node = data.setdefault(group, {})
                if not isinstance(node, dict):
                    raise CampaignError(group, "must be a mapping to override its keys")
                if group == "criteria" and "." in rest:
                    metric, _, attr = rest.rpartition(".")
                    node.setdefault(metric, {})[attr] = value
                elif group == "parameters" and rest.rpartition(".")[0] in node \
                        and isinstance(node[rest.rpartition(".")[0]], dict):
                    key_, _, attr = rest.rpartition(".")   # one law's low, high, mean, std
                    node[key_][attr] = value
                elif group == "variants" and "." in rest:
                    name_, _, sub = rest.partition(".")
                    node.setdefault(name_, {})[sub] = value
                else:
                    node[rest] = value
            else:
                set_path(data, key, value)
        else:
            data.setdefault("set", {})
            if not isinstance(data["set"], dict):
                raise CampaignError("set", "must be a mapping of dotted keys to values")
            data["set"][key] = value
    return campaign_from_dict(data, str(path), base=path.parent)


def _str_list(v: Any, fieldname: str, allowed: Sequence[str] | None = None) -> tuple[str, ...]:
    items = [v] if isinstance(v, str) else v
    if not isinstance(items, list) or not items or not all(isinstance(x, str) for x in items):
        raise CampaignError(fieldname, f"must be a non-empty list of names, got {v!r}")
    if allowed is not None:
        for i, x in enumerate(items):
            if x not in allowed:
                raise CampaignError(f"{fieldname}[{i}]", f"must be one of "
                                    f"{', '.join(allowed)}, got {x!r}")
    if len(set(items)) != len(items):
        raise CampaignError(fieldname, f"names must be unique, got {items}")
    return tuple(items)


def _int(v: Any, fieldname: str, low: int, high: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
        raise CampaignError(fieldname, f"must be an integer in [{low}, {high}], got {v!r}")
    return v


def _overrides(v: Any, fieldname: str) -> tuple[tuple[str, Any], ...]:
    if v is None:
        return ()
    if not isinstance(v, Mapping):
        raise CampaignError(fieldname, f"must be a mapping of dotted keys to values, got {v!r}")
    out = []
    for key, value in v.items():
        if not isinstance(key, str) or not key:
            raise CampaignError(fieldname, f"keys must be dotted names, got {key!r}")
        try:
            format_override(key, value)
        except ScenarioError as exc:
            raise CampaignError(f"{fieldname}.{key}", str(exc)) from exc
        out.append((key, value))
    return tuple(out)


def _criterion(metric: str, v: Any, fieldname: str) -> Criterion:
    if not isinstance(v, Mapping):
        raise CampaignError(fieldname, "must be {max: X} or {min: X} (X a number or a "
                            f"metric's name), with an optional offset, got {v!r}")
    ops = [op for op in ("min", "max") if op in v]
    extra = set(v) - {"min", "max", "offset"}
    if len(ops) != 1 or extra:
        raise CampaignError(fieldname, "takes exactly one of min or max and an optional "
                            f"offset, got keys {sorted(v)}")
    op = ops[0]
    bound = v[op]
    if isinstance(bound, bool) or not isinstance(bound, int | float | str):
        raise CampaignError(f"{fieldname}.{op}", f"must be a number or a metric's name, "
                            f"got {bound!r}")
    if not isinstance(bound, str):
        bound = float(bound)
        if not math.isfinite(bound):
            raise CampaignError(f"{fieldname}.{op}", "must be finite")
    offset = v.get("offset", 0.0)
    if isinstance(offset, bool) or not isinstance(offset, int | float) \
            or not math.isfinite(offset):
        raise CampaignError(f"{fieldname}.offset", f"must be a finite number, got {offset!r}")
    return Criterion(metric, op, bound, float(offset))


def _parameters(raw: Any) -> list[tuple[str, Distribution]]:
    """The campaign's ``parameters``: dotted scenario key -> the distribution drawn."""
    if not isinstance(raw, Mapping):
        raise CampaignError("parameters", "must map dotted scenario keys to distributions")
    params = []
    for key, spec in raw.items():
        if not isinstance(spec, Mapping):
            raise CampaignError(f"parameters.{key}", "must be a distribution {dist: uniform, "
                                "low, high} (normal: mean, std; truncated_normal: mean, std, "
                                f"low, high), got {spec!r}")
        try:
            dist = distribution(spec, f"parameters.{key}", -math.inf, math.inf)
        except ScenarioError as exc:
            raise CampaignError(exc.field, str(exc).removeprefix(f"{exc.field}: ")) from exc
        params.append((str(key), dist))
    return params


def _grid(raw: Any) -> list[tuple[str, tuple[Any, ...]]]:
    """The campaign's ``grid``: dotted key -> the values swept."""
    if not isinstance(raw, Mapping):
        raise CampaignError("grid", "must map dotted keys to lists of values")
    grid = []
    for key, values in raw.items():
        if not isinstance(values, list) or not values:
            raise CampaignError(f"grid.{key}", f"must be a non-empty list of values, "
                                f"got {values!r}")
        for i, v in enumerate(values):
            _overrides({key: v}, f"grid.{key}[{i}]")
        grid.append((str(key), tuple(values)))
    return grid


def campaign_from_dict(data: Mapping[str, Any], source: str = "<dict>",
                       base: Path | None = None) -> Campaign:
    """Validate a campaign mapping (scenario files are relative to ``base``)."""
    unknown = sorted(set(data) - set(TOP_KEYS))
    if unknown:
        raise CampaignError(unknown[0], f"unknown campaign key; allowed: {', '.join(TOP_KEYS)}")
    cid = data.get("id")
    if not isinstance(cid, str) or not cid or any(c in cid for c in "/\\ "):
        raise CampaignError("id", f"must be a name without spaces or slashes, got {cid!r}")
    title = data.get("title", "")
    if not isinstance(title, str):
        raise CampaignError("title", f"must be text, got {title!r}")
    scenarios = []
    for i, s in enumerate(_str_list(data.get("scenarios"), "scenarios")):
        ref = s
        if base is not None and s.endswith((".yaml", ".yml")) and not Path(s).is_absolute():
            ref = str((base / s).resolve())
        try:
            resolve_scenario_path(ref)
        except ScenarioError as exc:
            raise CampaignError(f"scenarios[{i}]", str(exc)) from exc
        scenarios.append(ref)
    controllers = _str_list(data.get("controllers", list(STUDY_LAWS)), "controllers")
    for i, law in enumerate(controllers):
        why = plugins.check_law_name(law)
        if why is not None:
            raise CampaignError(f"controllers[{i}]", why)
    raw_variants = data.get("variants") or {"default": {}}
    if not isinstance(raw_variants, Mapping):
        raise CampaignError("variants", "must map variant names to overrides")
    variants = []
    for name, over in raw_variants.items():
        if not isinstance(name, str) or not name or any(c in name for c in "/\\ "):
            raise CampaignError("variants", f"names must have no spaces or slashes: {name!r}")
        variants.append((name, _overrides(over, f"variants.{name}")))
    draws = _int(data.get("draws", 1), "draws", 1, MAX_RUNS)
    seed = _int(data.get("seed", 0), "seed", 0, 2 ** 63 - 1)
    fixed = _overrides(data.get("set"), "set")
    params = _parameters(data.get("parameters") or {})
    grid = _grid(data.get("grid") or {})
    keys = [k for k, _ in fixed]
    for group, names in (("parameters", [k for k, _ in params]), ("grid", [k for k, _ in grid])):
        for k in names:
            if k in keys:
                raise CampaignError(f"{group}.{k}", "is also given a fixed value in set (or "
                                    "in another of set, parameters and grid)")
            keys.append(k)
    record = data.get("record", "metrics")
    if record not in RECORD:
        raise CampaignError("record", f"must be one of {', '.join(RECORD)}, got {record!r}")
    raw_crit = data.get("criteria") or {}
    if not isinstance(raw_crit, Mapping):
        raise CampaignError("criteria", "must map metric names to {min: X} or {max: X}")
    criteria = tuple(_criterion(str(m), v, f"criteria.{m}") for m, v in raw_crit.items())
    portable = data.get("portable", False)
    if not isinstance(portable, bool):
        raise CampaignError("portable", f"must be true or false, got {portable!r}")
    camp = Campaign(cid, title, tuple(scenarios), controllers, tuple(variants), draws, seed,
                    fixed, tuple(params), tuple(grid), record, criteria,
                    data=json.loads(json.dumps(dict(data), default=str)), source=source,
                    portable=portable)
    if camp.n_runs > MAX_RUNS:
        raise CampaignError("draws", f"the campaign has {camp.n_runs} runs; at most "
                            f"{MAX_RUNS} are allowed")
    return camp


# ------------------------------------------------------------------------ expansion


def draw_seed(seed: int, draw: int) -> int:
    """The world seed of draw ``draw`` in [0, 2**63): independent streams per draw."""
    state = np.random.SeedSequence([seed, draw]).generate_state(2, np.uint32)
    return int((int(state[0]) << 31) ^ int(state[1])) % (2 ** 63)


def draw_values(camp: Campaign, draw: int) -> dict[str, float]:
    """The campaign's drawn parameters of draw ``draw`` (one generator per draw)."""
    from eely_sim_node.world import draw as draw_one

    gen = np.random.default_rng(np.random.SeedSequence([camp.seed, draw, 1]))
    return {key: float(draw_one(dist, gen, 1)[0]) for key, dist in camp.parameters}


def _has_world(scenario: str, keys: Sequence[str]) -> bool:
    """Whether the scenario has a world (in its file, or from a campaign's override)."""
    return (scenario_data(scenario)[0].get("world") is not None
            or any(k == "world" or k.startswith("world.") for k in keys))


def _run_id(parts: Sequence[str]) -> str:
    text = "-".join(parts)
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in text)


def expand(camp: Campaign) -> list[CampaignRun]:
    """Every run of the campaign, in the campaign's order (the table's row order)."""
    runs: list[CampaignRun] = []
    grid_points = list(product(*[v for _, v in camp.grid])) or [()]
    grid_keys = [k for k, _ in camp.grid]
    draws = [draw_values(camp, d) for d in range(camp.draws)]
    for scenario in camp.scenarios:
        label = Path(scenario).stem if scenario.endswith((".yaml", ".yml")) else scenario
        for variant, v_over in camp.variants:
            for gi, point in enumerate(grid_points):
                for d in range(camp.draws):
                    values = dict(zip(grid_keys, point, strict=True)) | draws[d]
                    over: dict[str, Any] = dict(camp.set) | dict(v_over) | values
                    world = _has_world(scenario, list(over))
                    seed = draw_seed(camp.seed, d) if world and "world.seed" not in over \
                        else None
                    if seed is not None:
                        over["world.seed"] = seed
                    sets = tuple(format_override(k, v) for k, v in over.items())
                    for law in camp.controllers:
                        parts = [label, variant, law]
                        if len(grid_points) > 1:
                            parts.append(f"g{gi}")
                        parts.append(f"d{d:04d}")
                        runs.append(CampaignRun(len(runs), _run_id(parts), scenario, variant,
                                                law, gi, d, seed, sets,
                                                tuple(values.items()), camp.portable))
    return runs


def validate_runs(runs: Sequence[CampaignRun]) -> frozenset[str]:
    """Build every distinct scenario and gains of the runs once; raise on the first fault.

    The error names the run and the field (``run IV-default-gsta-d0003:
    world.current.speed.mean: ...``), before anything runs. Returns the allocation methods
    the runs use (``allocation.method``: what a worker loads the kernels of).
    """
    from eely_model.scenario import load_scenario, split_overrides
    from eely_osf_controller import load_gains

    seen: set[tuple[str, tuple[str, ...]]] = set()
    methods: set[str] = set()
    for run in runs:
        key = (run.scenario, run.sets)
        if key in seen:
            continue
        seen.add(key)
        try:
            sc_over, g_over = split_overrides(parse_overrides(run.sets))
            methods.add(load_scenario(run.scenario, sc_over).allocation.method)
            load_gains(None, g_over)
        except ScenarioError as exc:
            raise CampaignError(f"run {run.id}", str(exc)) from exc
    return frozenset(methods)


# ------------------------------------------------------------------------ one run


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested metrics -> dotted columns; lists of numbers become ``key.0``, ``key.1``..."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, key + "."))
        elif isinstance(v, list | tuple):
            if all(isinstance(x, int | float) and not isinstance(x, bool) for x in v):
                out.update({f"{key}.{i}": x for i, x in enumerate(v)})
            elif all(isinstance(x, list | tuple) for x in v):
                for i, x in enumerate(v):
                    out.update(flatten({str(j): y for j, y in enumerate(x)}, f"{key}.{i}."))
            else:
                out[key] = json.dumps(v)
        else:
            out[key] = v
    return out


def derived_metrics(row: Mapping[str, Any]) -> dict[str, float | None]:
    """The :data:`DERIVED` metrics of a row (None where a source is missing)."""
    out: dict[str, float | None] = {}
    for name, (sources, how) in DERIVED.items():
        vals = [row.get(s) for s in sources]
        if not all(_finite(v) for v in vals):
            out[name] = None
            continue
        arr = np.asarray(vals, dtype=float)
        out[name] = float(arr.max()) if how == "max" else float(np.sqrt(np.sum(arr ** 2)))
    return out


def world_summaries(row: Mapping[str, Any]) -> dict[str, float]:
    """Per drawn world quantity, the mean of its elements (``world.drawn.drag.mean``)."""
    groups: dict[str, list[float]] = {}
    for key, v in row.items():
        if not key.startswith("world.drawn.") or not _finite(v):
            continue
        head, _, tail = key.rpartition(".")
        if not tail.isdigit():
            continue
        if head.startswith("world.drawn.thruster_misalignment_deg"):
            head = "world.drawn.thruster_misalignment_deg"
            v = abs(v)                      # |tilt|: its mean is the typical misalignment
        elif head.startswith("world.drawn.drag."):
            groups.setdefault("world.drawn.drag", []).append(float(v))
        groups.setdefault(head, []).append(float(v))
    return {f"{k}.mean": float(np.mean(v)) for k, v in sorted(groups.items())}


def row_of(run: CampaignRun, camp_id: str, metrics: Mapping[str, Any] | None, status: str,
           reason: str, criteria: Sequence[Criterion], extra: Mapping[str, Any]
           ) -> dict[str, Any]:
    """The table row of a run: identity, drawn values, status, pass, every metric."""
    row: dict[str, Any] = {"campaign": camp_id, "run": run.id, "index": run.index,
                           "scenario": run.scenario, "variant": run.variant,
                           "controller": run.controller, "grid_point": run.grid_point,
                           "draw": run.draw, "seed": run.seed}
    row.update({f"param.{k}": v for k, v in run.values})
    flat = flatten(metrics or {})
    for k in ("scenario", "controller", "status", "reason", "wall_s"):
        flat.pop(k, None)
    flat.update(derived_metrics(flat))
    flat.update(world_summaries(flat))
    row["status"] = status
    row["reason"] = reason
    passed = status == "completed" and all(c.holds(flat) for c in criteria)
    row["pass"] = bool(passed)
    row.update(flat)
    row["sim_wall_s"] = (metrics or {}).get("wall_s")
    row.update(extra)
    row["command"] = run.command()
    return row


def run_task(run: CampaignRun, camp_id: str, runs_dir: str, record: str,
             criteria: Sequence[Criterion]) -> dict[str, Any]:
    """Run one campaign run in this process and write its run directory; return its row.

    The run goes to ``RUNS/<id>.tmp-<pid>`` and is renamed to ``RUNS/<id>`` when complete,
    so a worker killed mid-run leaves no half directory under the run's name. A run that
    diverges is a row with its status and reason; any other failure a row with status
    ``error`` (the campaign goes on). ``record == "metrics"`` keeps the messages in memory
    for the analysis and writes no bag (the metrics are the bag's, bit for bit).
    """
    from eely_bringup.runner import real_time_factor, run_to_directory, sim_objects

    t0 = time.perf_counter()
    final = Path(runs_dir) / run.id
    tmp = Path(runs_dir) / f"{run.id}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    (tmp / "command.txt").write_text(run.command() + "\n")
    status, reason = "completed", ""
    metrics: dict[str, Any] | None = None
    sim_s = 0.0
    extra: dict[str, Any] = {"portable": run.portable, "cpu": cpu_model()}
    try:
        if run.portable != portable_active():
            raise CampaignError("portable", f"the campaign runs {_mode(run.portable)} but this "
                                f"worker runs {_mode(not run.portable)}: start its workers "
                                f"{'with' if run.portable else 'without'} the pins of "
                                f"eely_bringup.portable.PORTABLE_ENV")
        objs = sim_objects(run.scenario, run.controller, parse_overrides(run.sets))
        t1 = time.perf_counter()
        try:
            result = run_to_directory(objs, tmp, plots=False, keep_bag=record == "bag")
            sim_s = result.wall_s
            extra["real_time_factor"] = real_time_factor(result, objs.plant.h)
        except RunError as exc:
            reason = str(exc)
        extra["build_s"] = t1 - t0
        world = objs.plant.world
        if world is not None and world.current is not None:
            n = max(1, objs.plant.k)
            extra["world.current.speed_mean"] = float(np.mean(world.current.speed.series(n)))
            extra["world.current.direction_deg_mean"] = float(
                np.degrees(np.mean(world.current.direction.series(n))))
        mfile = tmp / "metrics.json"
        if mfile.exists():
            metrics = json.loads(mfile.read_text())
            sim_s = float(metrics.get("wall_s") or sim_s)   # a diverged run's loop too
            status = str(metrics.get("status", status))
            reason = str(metrics.get("reason", "")) or reason
        elif reason:
            status = "error"
    except Exception as exc:  # noqa: BLE001 - a run's failure is a row, never the campaign's
        status, reason = "error", f"{type(exc).__name__}: {exc}"
    extra["task_wall_s"] = time.perf_counter() - t0
    extra["analysis_s"] = max(0.0, extra["task_wall_s"] - sim_s - extra.get("build_s", 0.0))
    row = row_of(run, camp_id, metrics, status, reason, criteria, extra)
    (tmp / "row.json").write_text(json.dumps(row, default=_json_default) + "\n")
    if final.exists():                      # ran twice (a lost worker's retry): keep one
        shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)
    return row


def _mode(portable: bool) -> str:
    return "in portable mode" if portable else "natively"


def _json_default(v: object) -> object:
    if isinstance(v, np.floating | np.integer):
        return v.item()
    return str(v)


def describe(camp: Campaign) -> dict[str, Any]:
    """The resolved campaign as JSON-ready data (``DIR/campaign.json`` holds it)."""
    d = asdict(camp)
    d.pop("data")
    return json.loads(json.dumps(d, default=_json_default))


def write_campaign(camp: Campaign, path: Path) -> None:
    """The campaign's file as it ran (with its overrides applied), for ``--resume``."""
    path.write_text(yaml.safe_dump(camp.data, sort_keys=False))
