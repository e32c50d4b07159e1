"""Metrics, tables and plots of a run, computed from its bag alone (SPEC 8, 10).

Errors are measured against the filtered references the controller tracked:
end-effector position [m] and roll/pitch/yaw differences [deg] (ZYX angles of the head
pose minus the reference angles, wrapped to (-180, 180]); joints [deg]; sigma [-] where
sigma is an equality task. AME = max |error| over a window, per component: transition
``[10 s, 60 s)``, settled = the last 10 s of the run; RMSE over the whole run.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from eely_bringup.errors import RunError
from eely_model.lie import quat_to_rpy
from eely_msgs_py import RunMessages
from eely_msgs_py import topics as T
from eely_msgs_py.bag import MemoryBag, read_messages, read_run_info
from eely_msgs_py.cdr import header_stamp_ns
from eely_msgs_py.codec import (
    decode_command,
    decode_joints,
    decode_odometry,
    decode_reference,
    decode_supervisor,
)
from eely_msgs_py.errors import MessageError
from eely_msgs_py.validation import InputLimits

TRANSITION = (10.0, 60.0)
"""Transition window [s), SPEC 8."""
SETTLED_S = 10.0
"""Length of the settled window at the end of the run [s]."""
HEAD_COMPONENTS = ("x", "y", "z", "roll", "pitch", "yaw")
EVENT_TOPICS = {T.SIM_STATUS}
"""Topics published when their content changes, not at every step (not aligned with t)."""
GAPPED_TOPICS = frozenset({T.ACTUATORS, T.APPLIED_ACTUATORS})
"""Per-step topics that may miss a step without taking it out of the run's time line: a
command the simulator rejected (beyond its limits, counted in ``rejected_commands``) is
not the run's, and the step it answered stays; its row is NaN."""


@dataclass
class RunData:
    """Decoded time series of a run (one row per recorded step).

    Attributes
    ----------
    info : the run description stored in the bag.
    t : (N,) time [s].
    series : topic -> slot -> (N, n) arrays, aligned with ``t``.
    events : topics sent on change (``EVENT_TOPICS``) -> slot -> (M, n) arrays, in stamp
        order, with their own stamps [ns] under ``"stamp"``.
    """

    info: dict[str, Any]
    t: np.ndarray
    series: dict[str, dict[str, np.ndarray]]
    events: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    foreign: dict[str, int] = field(default_factory=dict)
    """Per topic, messages in the bag that do not belong to the run (skipped)."""

    def has(self, topic: str) -> bool:
        """Whether the run recorded ``topic``."""
        return topic in self.series or topic in self.events


def load_run(run_dir: str | Path | MemoryBag) -> RunData:
    """Decode the bag of a run directory (or a bag directory, or a run's memory bag)."""
    bag: Path | MemoryBag
    if isinstance(run_dir, MemoryBag):
        bag, info = run_dir, dict(run_dir.info)
    else:
        run_dir = Path(run_dir)
        bag = run_dir / "bag" if (run_dir / "bag").is_dir() else run_dir
        info = read_run_info(bag)
    if "joint_names" not in info:
        raise RunError(f"{bag}: no eely run description in this bag")
    raw: dict[str, tuple[list[int], dict[str, list[np.ndarray]]]] = {}
    foreign: dict[str, int] = {}
    skip = frozenset({T.CLOCK, T.ODOMETRY, T.GROUND_TRUTH_ODOMETRY})
    for topic, stamp, vals in messages_of_run(bag, info, foreign, decode_skip=skip):
        if vals is None:                          # checked and counted, not decoded
            continue
        stamps, slots = raw.setdefault(topic, ([], {}))
        stamps.append(stamp)
        for k, v in vals.items():
            slots.setdefault(k, []).append(v)
    if T.HEAD not in raw:
        raise RunError(f"{bag}: no {T.HEAD} messages recorded")
    events: dict[str, dict[str, np.ndarray]] = {}
    for topic in EVENT_TOPICS & set(raw):
        stamps, slots = raw.pop(topic)
        order = np.argsort(np.array(stamps, dtype=np.int64), kind="stable")
        events[topic] = {"stamp": np.array(stamps, dtype=np.int64)[order],
                         **{k: np.array(v)[order] for k, v in slots.items()}}
    common = np.array(raw[T.HEAD][0], dtype=np.int64)
    for topic, (stamps, _) in raw.items():
        if topic not in GAPPED_TOPICS:
            common = np.intersect1d(common, np.array(stamps, dtype=np.int64))
    series: dict[str, dict[str, np.ndarray]] = {}
    for topic, (stamps, slots) in raw.items():
        st = np.array(stamps, dtype=np.int64)     # in arrival order: sort, then align
        order = np.argsort(st, kind="stable")
        pos = np.minimum(np.searchsorted(st[order], common), max(st.size - 1, 0))
        idx = order[pos]
        if topic in GAPPED_TOPICS:                # a step without one: NaN
            hit = st[idx] == common
            series[topic] = {k: np.where(hit.reshape(-1, *([1] * (np.ndim(v[0])))),
                                         np.array(v)[idx], np.nan)
                             for k, v in slots.items()}
        else:
            series[topic] = {k: np.array(v)[idx] for k, v in slots.items()}
    base = common
    return RunData(info, base / 1e9, series, events, dict(sorted(foreign.items())))


def messages_of_run(bag: Path | MemoryBag, info: dict[str, Any],
                    foreign: dict[str, int] | None = None,
                 topics: set[str] | None = None, decode_skip: frozenset[str] = frozenset()
                 ) -> Iterator[tuple[str, int, dict[str, np.ndarray] | None]]:
    """``(topic, stamp, slot values)`` of the bag's messages that belong to the run.

    A message of the run has the run's layout (every constant byte), finite values, a stamp
    on the step grid and a stamp after the topic's previous one of the run; any other is
    skipped and counted per topic in ``foreign``. Topics in ``decode_skip`` are checked
    but not returned decoded (``None``). Reads the bag once, streaming.
    """
    msgs = RunMessages(info["joint_names"], info["thruster_names"], info["components"])
    h_ns = round(float(info.get("step_s", 0.002)) * 1e9)
    seen: dict[str, set[int]] = {}
    legacy = {T.SIM_STATUS: _legacy_status_template(T.SIM_STATUS, T.LEGACY_SIM_STATUS_NAMES),
              T.SUPERVISOR_STATUS: _legacy_status_template(T.SUPERVISOR_STATUS,
                                                           T.LEGACY_SUPERVISOR_NAMES)}
    counts = foreign if foreign is not None else {}
    wanted = topics or set(T.TOPIC_TYPES)
    source = (bag.messages(wanted) if isinstance(bag, MemoryBag)
              else read_messages(bag, wanted))
    for topic, _, data in source:
        template = msgs.templates[topic]
        old = legacy.get(topic)
        if old is not None and not template.matches(data) and old.matches(data):
            template = old                         # a bag from before the last entry
        got = _of_run(msgs, topic, template, data, h_ns, seen.setdefault(topic, set()))
        if got is None:
            counts[topic] = counts.get(topic, 0) + 1
            continue
        stamp, vals = got
        seen[topic].add(stamp)
        if template is old:                        # the same columns and the new one:
            pos = np.asarray(vals["position"])     # no foreign publishers counted, the
            new = float(pos[0] == 2.0) if topic == T.SUPERVISOR_STATUS else 0.0  # switch
            vals["position"] = np.append(pos, new)
        yield topic, stamp, None if topic in decode_skip else vals


def _legacy_status_template(topic: str, names: Sequence[str]) -> Any:
    """A status layout of bags recorded before its last entry existed."""
    from eely_msgs_py.cdr import CdrTemplate

    t = CdrTemplate(topic).add_time("stamp").add_string("").add_strings(names)
    return t.add_f64("position", len(names)).add_f64("velocity", 0).add_f64("effort", 0)


ANALYSIS_LIMITS = InputLimits(max_position=math.inf, max_speed=math.inf,
                              max_joint_angle=math.inf)
"""A diverging run's states are its own whatever their size: for states only finiteness,
names, frames and unit quaternions decide what belongs to the run. A command beyond the
simulator's limits (1000 N, 1000 N m) could never have been applied: it is not the run's."""


def _of_run(msgs: RunMessages, topic: str, template: Any, data: bytes, h_ns: int,
            seen: set[int]) -> tuple[int, dict[str, np.ndarray]] | None:
    """Stamp and slot values (no time slot) of a message of the run; None if foreign.

    The run's layout, a stamp on the step grid not seen yet on the topic (the first valid
    message of a stamp counts: publishers' messages may interleave in any order), and
    values the contract's decoder of that kind accepts (finite values elsewhere).
    """
    if not template.matches(data):
        return None
    stamp = header_stamp_ns(data)
    if stamp % h_ns or stamp in seen:
        return None
    vals = {k: v for k, v in template.decode(data).items() if k not in ("stamp", "clock")}
    check = _VALIDATORS.get(topic)
    try:
        if check is not None:
            check(msgs, topic, data)
        elif not all(np.isfinite(v).all() for v in vals.values()):
            return None
    except MessageError:
        return None
    return stamp, vals


_VALIDATORS: dict[str, Any] = {
    T.ODOMETRY: lambda m, t, d: decode_odometry(m, d, ANALYSIS_LIMITS),
    T.JOINTS: lambda m, t, d: decode_joints(m, d, ANALYSIS_LIMITS),
    T.GROUND_TRUTH_ODOMETRY: lambda m, t, d: decode_odometry(m, d, ANALYSIS_LIMITS),
    T.GROUND_TRUTH_JOINTS: lambda m, t, d: decode_joints(m, d, ANALYSIS_LIMITS),
    T.ACTUATORS: lambda m, t, d: decode_command(m, d, ANALYSIS_LIMITS),
    T.SUPERVISOR_STATUS: lambda m, t, d: decode_supervisor(m, d),
    **{topic: (lambda m, t, d: decode_reference(m, t, d)) for topic in T.REFERENCE_TOPICS.values()},
}
"""The contract's decoder of each input kind (the same the nodes use)."""


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    return (a + 180.0) % 360.0 - 180.0


def errors(run: RunData) -> dict[str, np.ndarray]:
    """Component name -> (N,) error series in report units (m, deg, -)."""
    tasks = [t.split(" ")[0] for t in run.info.get("tasks", [])]
    set_based = [" (set-based)" in t for t in run.info.get("tasks", [])]
    out: dict[str, np.ndarray] = {}
    s = run.series
    if "head" in tasks and run.has(T.REFERENCE_HEAD):
        pose = s[T.HEAD]["pose"]
        ref = s[T.REFERENCE_HEAD]["positions"]
        for i, c in enumerate("xyz"):
            out[c] = pose[:, i] - ref[:, i]
        wxyz = pose[:, [6, 3, 4, 5]]
        rpy = np.array([quat_to_rpy(p) for p in wxyz]).reshape(-1, 3)
        d = _wrap_deg(np.degrees(rpy - ref[:, 3:6]))
        for i, c in enumerate(("roll", "pitch", "yaw")):
            out[c] = d[:, i]
    if "joints" in tasks and run.has(T.REFERENCE_JOINTS):
        q = s[true_joints(run)]["position"]
        ref = s[T.REFERENCE_JOINTS]["positions"]
        for i in range(q.shape[1]):
            out[f"q{i + 1}"] = np.degrees(q[:, i] - ref[:, i])
    if "sigma" in tasks and not set_based[tasks.index("sigma")] and run.has(T.REFERENCE_SIGMA):
        out["sigma"] = sigma_series(run) - s[T.REFERENCE_SIGMA]["positions"][:, 0]
    return out


def true_joints(run: RunData) -> str:
    """The topic of the true joint state: the ground truth in a world, else the state."""
    return T.GROUND_TRUTH_JOINTS if run.has(T.GROUND_TRUTH_JOINTS) else T.JOINTS


def sigma_series(run: RunData) -> np.ndarray:
    """True actuation index (N,) of the nominal vehicle at the recorded joint angles.

    Without a world it is the controller's (last entry of its status: the state is the
    truth); in a world it is computed from the ground-truth joint angles, since the
    controller's is that of the measured ones (:func:`measured_sigma_series`).
    """
    if not run.has(T.GROUND_TRUTH_JOINTS):
        return measured_sigma_series(run)
    cached = run.series[T.GROUND_TRUTH_JOINTS].get("sigma")
    if cached is None:
        from eely_model import load_model

        model = load_model()
        q = run.series[T.GROUND_TRUTH_JOINTS]["position"]
        cached = np.array([model.index_and_gradient(row)[0] for row in q])
        run.series[T.GROUND_TRUTH_JOINTS]["sigma"] = cached
    return cached


def measured_sigma_series(run: RunData) -> np.ndarray:
    """The controller's actuation index (N,) (last entry of its status)."""
    return run.series[T.CONTROLLER_STATUS]["position"][:, -1]


SURVIVAL = {"position_m": 0.1, "attitude_deg": 5.0}
"""A run survives when it completes and, over the settled window, the head's position errors
stay within ``position_m`` and its attitude errors within ``attitude_deg`` (runs without a
head task: when it completes)."""


def survived(status: str, settled: dict[str, float | None]) -> bool:
    """Whether a run survives (:data:`SURVIVAL`) from its status and settled-window AME."""
    if status != "completed":
        return False
    pos = [settled.get(c) for c in ("x", "y", "z")]
    att = [settled.get(c) for c in ("roll", "pitch", "yaw")]
    return (all(v is None or v <= SURVIVAL["position_m"] for v in pos)
            and all(v is None or v <= SURVIVAL["attitude_deg"] for v in att))


def actuation_metrics(run: RunData) -> dict[str, Any] | None:
    """What the actuators did in a world: commanded against delivered.

    ``saturated_fraction``: share of steps where some command was beyond the actuator
    limits; ``max_shortfall``: the largest |command - delivered| [N or N m]; per thruster
    the mean |delivered| [N].
    """
    if not run.has(T.APPLIED_ACTUATORS):
        return None
    delivered = run.series[T.APPLIED_ACTUATORS]["effort"]
    command = run.series[T.ACTUATORS]["effort"]
    act = (run.info.get("world") or {}).get("actuators")
    n_t = len(run.info["thruster_names"])
    gap = np.isnan(command).any(axis=1) | np.isnan(delivered).any(axis=1)
    command, delivered = command[~gap], delivered[~gap]
    out: dict[str, Any] = {"max_shortfall": float(np.max(np.abs(command - delivered)))
                           if command.size else None,
                           "mean_abs_thrust_n": np.mean(np.abs(delivered[:, :n_t]), axis=0
                                                        ).round(6).tolist()
                           if delivered.size else None}
    if act is not None and command.size:
        lo, hi = act["thrust_n"]
        tmax = act["torque_max_nm"]
        beyond = ((command[:, :n_t] < lo) | (command[:, :n_t] > hi)).any(axis=1)
        beyond |= (np.abs(command[:, n_t:]) > tmax).any(axis=1)
        out["saturated_fraction"] = float(np.mean(beyond))
    return out


SWITCH_WINDOW_STEPS = 2
"""Steps either side of a change of the supervisor's mode counted as 'at the switch'."""


def command_metrics(run: RunData) -> dict[str, Any]:
    """How the command moves: ``||u_k - u_(k-1)||_inf`` [N or N m] per recorded step.

    ``max_step_change`` over the run; ``max_step_change_at_switches`` within
    :data:`SWITCH_WINDOW_STEPS` of a change of the supervisor's mode (the set-based task
    entering or leaving, hard or smooth); ``max_step_change_elsewhere`` over the other
    steps (None without a supervisor). Steps whose command was rejected (NaN) are left out.
    """
    u = run.series[T.ACTUATORS]["effort"]
    out: dict[str, Any] = {"max_step_change": None, "max_step_change_t": None,
                           "max_step_change_at_switches": None,
                           "max_step_change_elsewhere": None}
    if u.shape[0] < 2:
        return out
    du = np.max(np.abs(np.diff(u, axis=0)), axis=1)        # step k-1 -> k at index k-1
    ok = np.isfinite(du)
    if not ok.any():
        return out
    k = int(np.nanargmax(np.where(ok, du, -np.inf)))
    out["max_step_change"] = float(du[k])
    out["max_step_change_t"] = float(run.t[k + 1])
    if run.has(T.SUPERVISOR_STATUS):
        mode = run.series[T.SUPERVISOR_STATUS]["position"][:, 0]
        near = np.zeros(du.size, dtype=bool)
        for j in np.flatnonzero(np.diff(mode) != 0.0):         # mode changes at step j + 1
            near[max(0, j - SWITCH_WINDOW_STEPS):j + 1 + SWITCH_WINDOW_STEPS] = True
        at, away = near & ok, ~near & ok
        out["max_step_change_at_switches"] = float(du[at].max()) if at.any() else None
        out["max_step_change_elsewhere"] = float(du[away].max()) if away.any() else None
    return out


def allocation_metrics(run: RunData) -> dict[str, Any] | None:
    """The allocation's own record (``/eely/controller/allocation``; None before it existed).

    Residual ``||B u - tau||`` (max and mean), the share of steps with an actuator at or
    beyond a limit, and the steps of each status (``inside``, ``exceeds``, ...).
    """
    if not run.has(T.ALLOCATION_STATUS):
        return None
    a = run.series[T.ALLOCATION_STATUS]["position"]
    a = a[np.isfinite(a).all(axis=1)]
    if a.shape[0] == 0:
        return None
    from eely_osf_controller.allocation import STATUS_NAMES

    status = a[:, 2].astype(int)
    return {"residual_max": float(a[:, 0].max()), "residual_mean": float(a[:, 0].mean()),
            "saturated_fraction": float(np.mean(a[:, 1] > 0)),
            "min_scale": float(a[:, 3].min()),
            "steps": {name: int(np.sum(status == code)) for code, name in STATUS_NAMES.items()
                      if np.any(status == code)}}


def _window_max(err: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, float | None]:
    if not mask.any():
        return dict.fromkeys(err)
    return {k: float(np.max(np.abs(v[mask]))) for k, v in err.items()}


def compute_metrics(run: RunData) -> dict[str, Any]:
    """The ``metrics.json`` content of SPEC 10 from decoded run data."""
    info = run.info
    h = float(info.get("step_s", 0.002))
    t = run.t
    err = errors(run)
    end = float(t[-1]) + h if t.size else 0.0
    transition = (t >= TRANSITION[0]) & (t < TRANSITION[1])
    settled = t >= end - SETTLED_S - 1e-9
    sigma = sigma_series(run)
    sig: dict[str, Any] = {"min": float(np.min(sigma)) if sigma.size else None,
                           "min_t": float(t[int(np.argmin(sigma))]) if sigma.size else None,
                           "mode2_fraction": None, "mode_switches": None,
                           "sigma_min": info.get("sigma_min")}
    if run.has(T.GROUND_TRUTH_JOINTS):
        measured = measured_sigma_series(run)
        sig["min_measured"] = float(np.min(measured)) if measured.size else None
    if run.has(T.SUPERVISOR_STATUS):
        mode = run.series[T.SUPERVISOR_STATUS]["position"][:, 0]
        sig["mode2_fraction"] = float(np.mean(mode == 2.0))
        sig["mode_switches"] = int(np.count_nonzero(np.diff(mode) != 0.0))
        sig["activation"] = (info.get("activation") or {}).get("law", "switch")
    ame = {"transition": _window_max(err, transition), "settled": _window_max(err, settled)}
    status = info.get("status", "unknown")
    out = {
        "scenario": info.get("scenario"),
        "controller": info.get("controller"),
        "duration_s": round(end, 9),
        "steps": int(info.get("steps", t.size)),
        "recorded_steps": int(t.size),
        "wall_s": info.get("wall_s"),
        "status": status,
        "reason": info.get("reason", ""),
        "ame": ame,
        "rmse": {k: float(np.sqrt(np.mean(v ** 2))) for k, v in err.items()},
        "sigma": sig,
        "command_timeouts": _last_status(run, 0),
        "rejected_commands": _last_status(run, 1),
        "foreign_messages": dict(run.foreign),
        "foreign_publishers": _last_status(run, 2),
        "command": command_metrics(run),
        "allocation": allocation_metrics(run),
        "allocation_options": info.get("allocation"),
    }
    if "world" in info:
        out["world"] = info["world"]
        out["survived"] = survived(str(status), ame["settled"])
        out["actuation"] = actuation_metrics(run)
    return out


def _last_status(run: RunData, i: int) -> int | None:
    status = run.events.get(T.SIM_STATUS)
    if status is None or run.t.size == 0 or i >= status["position"].shape[1]:
        return None
    return int(status["position"][-1, i])


def _fmt(v: float | None, comp: str) -> str:
    if v is None:
        return "-"
    if comp == "sigma" or 0.0 < v < 1e-3:
        return f"{v:.2e}"
    return f"{v:.4f}" if comp in ("x", "y", "z") else f"{v:.3f}"


UNITS = {"x": "m", "y": "m", "z": "m", "roll": "deg", "pitch": "deg", "yaw": "deg",
         "sigma": "-"}


def comparison_table(metrics: Sequence[dict[str, Any]]) -> str:
    """Markdown table in the study's layout: components down, controller x window across."""
    comps: list[str] = []
    for m in metrics:
        for c in m["rmse"]:
            if c not in comps:
                comps.append(c)
    cols = [(m, w) for m in metrics for w in ("transition", "settled", "rmse")]
    head = "| component | " + " | ".join(
        f"{m['controller']} {'AME ' + w if w != 'rmse' else 'RMSE'}" for m, w in cols) + " |"
    rule = "|---|" + "---:|" * len(cols)
    rows = [head, rule]
    for c in comps:
        cells = []
        for m, w in cols:
            v = m["rmse"].get(c) if w == "rmse" else m["ame"][w].get(c)
            cells.append(_fmt(v, c))
        unit = UNITS.get(c, "deg")
        rows.append(f"| {c} [{unit}] | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def sigma_table(metrics: Sequence[dict[str, Any]]) -> str:
    """Markdown table of the actuation-index statistics of each run."""
    rows = ["| controller | sigma min | at t [s] | mode 2 fraction | mode switches |",
            "|---|---:|---:|---:|---:|"]
    for m in metrics:
        s = m["sigma"]
        frac = "-" if s["mode2_fraction"] is None else f"{s['mode2_fraction']:.3f}"
        sw = "-" if s["mode_switches"] is None else str(s["mode_switches"])
        rows.append(f"| {m['controller']} | {s['min']:.4f} | {s['min_t']:.2f} | {frac} | {sw} |")
    return "\n".join(rows)


def robustness_table(metrics: Sequence[dict[str, Any]]) -> str:
    """Markdown table of runs in an imperfect world: survival, sigma, head errors, actuation."""
    rows = ["| controller | seed | survived | status | sigma min (true) | sigma min (measured) "
            "| settled AME pos [m] | settled AME att [deg] | saturated steps |",
            "|---|---:|---|---|---:|---:|---:|---:|---:|"]
    for m in metrics:
        st = m["ame"]["settled"]
        pos = [v for c, v in st.items() if c in ("x", "y", "z") and v is not None]
        att = [v for c, v in st.items() if c in ("roll", "pitch", "yaw") and v is not None]
        act = m.get("actuation") or {}
        sat = act.get("saturated_fraction")
        meas = m["sigma"].get("min_measured")
        rows.append(
            f"| {m['controller']} | {m['world'].get('seed')} | "
            f"{'yes' if m.get('survived') else 'no'} | {m['status']} | {m['sigma']['min']:.4f} | "
            f"{'-' if meas is None else f'{meas:.4f}'} | "
            f"{'-' if not pos else f'{max(pos):.4f}'} | {'-' if not att else f'{max(att):.3f}'} | "
            f"{'-' if sat is None else f'{100 * sat:.2f} %'} |")
    return "\n".join(rows)


def _g(v: float | None, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def _pct(v: float | None, digits: int = 2) -> str:
    return "-" if v is None else f"{100 * v:.{digits}f} %"


def command_table(metrics: Sequence[dict[str, Any]]) -> str:
    """Markdown table: switching against smooth, DLS against constrained (issue 11).

    Per run: the activation law and allocation method, the largest per-step change of the
    command ``||u_k - u_(k-1)||_inf`` at the set-based task's switches and elsewhere, the
    switches and the time the task is active, sigma min, the head's position AME (settled)
    and RMSE, the allocation residual and the steps with an actuator at a limit.
    """
    rows = ["| controller | activation | allocation | max du at switches | max du elsewhere | "
            "switches | time active | sigma min | head AME settled [m] | head RMSE [m] | "
            "residual max | at limit |",
            "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for m in metrics:
        cmd = m.get("command") or {}
        al = m.get("allocation") or {}
        opts = m.get("allocation_options") or {}
        s = m["sigma"]
        pos_a = [v for c, v in m["ame"]["settled"].items() if c in "xyz" and v is not None]
        pos_r = [v for c, v in m["rmse"].items() if c in "xyz"]
        alloc = f"{opts.get('method', 'dls')} ({opts.get('damping', 'fixed')})"
        frac = s.get("mode2_fraction")
        rows.append(
            f"| {m['controller']} | {s.get('activation') or '-'} | {alloc} | "
            f"{_g(cmd.get('max_step_change_at_switches'), '.3f')} | "
            f"{_g(cmd.get('max_step_change_elsewhere', cmd.get('max_step_change')), '.3f')} | "
            f"{_g(s.get('mode_switches'), 'd')} | "
            f"{_pct(frac, 1)} | {s['min']:.4f} | "
            f"{'-' if not pos_a else f'{max(pos_a):.4f}'} | "
            f"{'-' if not pos_r else f'{max(pos_r):.4f}'} | "
            f"{_g(al.get('residual_max'), '.3g')} | "
            f"{_pct(al.get('saturated_fraction'))} |")
    return "\n".join(rows)


def report_markdown(metrics: Sequence[dict[str, Any]], title: str) -> str:
    """A report with the error table and the sigma statistics of one or more runs."""
    lines = [f"# {title}", ""]
    for m in metrics:
        wall = m.get("wall_s")
        wall_txt = f", wall {wall:.1f} s" if isinstance(wall, int | float) else ""
        lines.append(f"- scenario {m['scenario']}, controller {m['controller']}: "
                     f"{m['duration_s']:.1f} s simulated, {m['steps']} steps{wall_txt}, "
                     f"status {m['status']}{': ' + m['reason'] if m['reason'] else ''}")
    foreign = [f"{m['controller']}: " + ", ".join(f"{t} {n}" for t, n in
                                                m.get("foreign_messages", {}).items())
               for m in metrics if m.get("foreign_messages")]
    if foreign:
        lines += ["", "Messages in the bag that do not belong to the run (other layout, off "
                  "the step grid, repeated or with rejected values; kept in the bag, left out "
                  "of the metrics): " + "; ".join(foreign) + "."]
    lines += ["", f"AME over the transition window [{TRANSITION[0]:g} s, {TRANSITION[1]:g} s) "
              f"and the last {SETTLED_S:g} s (settled); RMSE over the whole run.", "",
              comparison_table(metrics), "", "Actuation index:", "", sigma_table(metrics), "",
              "Command and allocation: du = ||u_k - u_(k-1)||_inf [N or N m] per step, at the "
              f"set-based task's switches (within {SWITCH_WINDOW_STEPS} steps of a change of "
              "mode) and elsewhere; time active = share of steps in mode 2; residual = "
              "||B u - tau||; at limit = share of steps with an actuator at or beyond its "
              "limit.", "", command_table(metrics), ""]
    in_world = [m for m in metrics if "world" in m]
    if in_world:
        effects = sorted({e for m in in_world for e in m["world"].get("effects", [])})
        lines += ["In an imperfect world (" + ", ".join(effects) + "; SPEC 11): errors, sigma "
                  "and survival from ground truth. A run survives when it completes with the "
                  f"head within {SURVIVAL['position_m']:g} m and {SURVIVAL['attitude_deg']:g} deg "
                  f"over the last {SETTLED_S:g} s.", "", robustness_table(in_world), ""]
    return "\n".join(lines)


def plot_run(run: RunData, out_dir: Path) -> list[Path]:
    """Plots of SPEC 8: task errors, sigma and mode, actuator commands, 3-D head path.

    In a world the actuator plot also shows what was delivered (dashed).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    stride = max(1, run.t.size // 4000)
    t = run.t[::stride]
    err = {k: v[::stride] for k, v in errors(run).items()}
    title = f"scenario {run.info.get('scenario')} / {run.info.get('controller')}"
    paths = []
    groups: list[tuple[str, list[str]]] = [
        ("position error [m]", [c for c in ("x", "y", "z") if c in err]),
        ("orientation error [deg]", [c for c in ("roll", "pitch", "yaw") if c in err]),
        ("joint error [deg]", [c for c in err if c.startswith("q")]),
        ("sigma error [-]", [c for c in ("sigma",) if c in err])]
    groups = [g for g in groups if g[1]] or [("no task errors", [])]
    fig, axes = plt.subplots(len(groups), 1, figsize=(9, 2.6 * len(groups)), sharex=True,
                             squeeze=False)
    for ax, (label, comps) in zip(axes[:, 0], groups, strict=True):
        for c in comps:
            ax.plot(t, err[c], label=c, lw=0.9)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(ncol=4, fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("t [s]")
    axes[0, 0].set_title(title)
    fig.tight_layout()
    paths.append(out_dir / "errors.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 3.2))
    ax.plot(t, sigma_series(run)[::stride], label="sigma", lw=1.0)
    if run.info.get("sigma_min") is not None:
        ax.axhline(float(run.info["sigma_min"]), color="r", ls="--", lw=0.8, label="sigma_min")
    if run.has(T.REFERENCE_SIGMA):
        ax.plot(t, run.series[T.REFERENCE_SIGMA]["positions"][::stride, 0], lw=0.8, ls=":",
                label="sigma_d")
    elif run.has(T.SUPERVISOR_STATUS):              # set-based: the supervisor's reference
        i_ref = T.SUPERVISOR_NAMES.index("sigma_d")
        ax.plot(t, run.series[T.SUPERVISOR_STATUS]["position"][::stride, i_ref], lw=0.8,
                ls=":", label="sigma_d")
    if run.has(T.SUPERVISOR_STATUS):
        mode = run.series[T.SUPERVISOR_STATUS]["position"][:, 0]
        ax2 = ax.twinx()
        ax2.plot(run.t, mode, color="0.6", lw=0.4, label="mode")
        ax2.set_ylim(0.5, 2.5)
        ax2.set_yticks([1, 2])
        ax2.set_ylabel("mode")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("sigma [-]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    paths.append(out_dir / "sigma.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    u = run.series[T.ACTUATORS]["effort"][::stride]
    n_t = len(run.info["thruster_names"])
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.2), sharex=True)
    delivered = (run.series[T.APPLIED_ACTUATORS]["effort"][::stride]
                 if run.has(T.APPLIED_ACTUATORS) else None)
    for i in range(n_t):
        line, = axes[0].plot(t, u[:, i], lw=0.7, label=run.info["thruster_names"][i])
        if delivered is not None:               # in a world: what was delivered, dashed
            axes[0].plot(t, delivered[:, i], lw=0.7, ls="--", color=line.get_color())
    for i in range(u.shape[1] - n_t):
        line, = axes[1].plot(t, u[:, n_t + i], lw=0.7, label=run.info["joint_names"][i])
        if delivered is not None:
            axes[1].plot(t, delivered[:, n_t + i], lw=0.7, ls="--", color=line.get_color())
    if delivered is not None:
        axes[0].set_title("commanded (solid) and delivered (dashed)", fontsize=8, loc="right")
    axes[0].set_ylabel("thruster force [N]")
    axes[1].set_ylabel("joint torque [N m]")
    axes[1].set_xlabel("t [s]")
    axes[0].set_title(title)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(ncol=4, fontsize=6, loc="upper right")
    fig.tight_layout()
    paths.append(out_dir / "actuators.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    pose = run.series[T.HEAD]["pose"][::stride]
    fig = plt.figure(figsize=(6.5, 5.5))
    ax3 = fig.add_subplot(projection="3d")
    ax3.plot(pose[:, 0], pose[:, 1], pose[:, 2], lw=1.0, label="head")
    if run.has(T.REFERENCE_HEAD):
        ref = run.series[T.REFERENCE_HEAD]["positions"][::stride]
        ax3.plot(ref[:, 0], ref[:, 1], ref[:, 2], lw=0.8, ls="--", label="reference")
    ax3.set_xlabel("x north [m]")
    ax3.set_ylabel("y east [m]")
    ax3.set_zlabel("z down [m]")
    ax3.invert_zaxis()
    ax3.set_title(title)
    ax3.legend(fontsize=7)
    fig.tight_layout()
    paths.append(out_dir / "path3d.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


def analyse_run(run_dir: str | Path, plots: bool = True, bag: MemoryBag | None = None
                ) -> dict[str, Any]:
    """Recompute ``metrics.json``, ``report.md`` and ``plots/`` of a run from its bag.

    ``bag``: the run's messages in memory (a run that kept no bag) instead of ``RUN/bag``.
    """
    run_dir = Path(run_dir)
    run = load_run(run_dir if bag is None else bag)
    metrics = compute_metrics(run)
    with (run_dir / "metrics.json").open("w") as fh:
        json.dump(metrics, fh, indent=2, allow_nan=False, default=_json_default)
        fh.write("\n")
    title = f"Scenario {metrics['scenario']} ({run.info.get('title', '')}), {metrics['controller']}"
    text = report_markdown([metrics], title)
    if plots and run.t.size > 1:
        from eely_bringup.figures import animate, study_figures

        made = plot_run(run, run_dir / "plots") + study_figures(run, run_dir / "plots")
        gif, _ = animate(run, run_dir / "plots")
        names = {p.stem: p.name for p in [*made, gif]}
        text += "\n## Figures\n\n" + "\n".join(
            f"![{caption}](plots/{names[stem]})" for stem, caption in FIGURES
            if stem in names) + "\n"
    (run_dir / "report.md").write_text(text)
    return metrics


FIGURES = (("positions", "head position and its reference"),
           ("orientation", "head roll, pitch, yaw and their references"),
           ("joints", "joint angles and their references"),
           ("sigma", "actuation index, sigma_min and the supervisor's mode"),
           ("errors", "task errors"), ("actuators", "actuator commands"),
           ("path3d", "the head's 3-D path"), ("snake", "the snake in 3-D (animation)"))
"""The figures ``report.md`` shows, in order, with their captions."""


def _json_default(v: object) -> object:
    if isinstance(v, np.floating | np.integer):
        return v.item()
    raise TypeError(f"not JSON serializable: {type(v).__name__}")


def compare_runs(run_dirs: Iterable[str | Path]) -> str:
    """Side-by-side report of several runs, grouped by scenario (markdown)."""
    by_scenario: dict[str, list[dict[str, Any]]] = {}
    for d in run_dirs:
        m = analyse_run(d)
        by_scenario.setdefault(str(m["scenario"]), []).append(m)
    parts = []
    for sid, ms in by_scenario.items():
        parts.append(report_markdown(ms, f"Scenario {sid}"))
    return "\n".join(parts)


def is_finite_metrics(m: dict[str, Any]) -> bool:
    """Whether every number in a metrics dict is finite (None allowed)."""
    def walk(v: object) -> bool:
        if isinstance(v, dict):
            return all(walk(x) for x in v.values())
        if isinstance(v, float):
            return math.isfinite(v)
        return True
    return walk(m)
