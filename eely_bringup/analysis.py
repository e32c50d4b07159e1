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
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from eely_bringup.errors import RunError
from eely_bringup.run_data import (
    SINGLE_PASS_STEPS,
    WINDOW_STEPS,
    RunData,
    iter_windows,
    load_run,
    messages_of_run,
    one_pass_windows,
    recorded_steps_planned,
    run_description,
    set_based_names,
)
from eely_model.lie import quats_to_rpy
from eely_msgs_py import topics as T
from eely_msgs_py.bag import MemoryBag

TRANSITION = (10.0, 60.0)
"""Transition window [s), SPEC 8."""
SETTLED_S = 10.0
"""Length of the settled window at the end of the run [s]."""
HEAD_COMPONENTS = ("x", "y", "z", "roll", "pitch", "yaw")
PLOT_ROWS = 40_000
"""Rows of a run longer than :data:`~eely_bringup.run_data.SINGLE_PASS_STEPS` kept for its
figures (every k-th step; a shorter run's figures see every step)."""

__all__ = ["MetricsAccumulator", "RunData", "analyse_run", "compute_metrics", "load_run",
           "messages_of_run", "measure_run"]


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
        rpy = quats_to_rpy(pose[:, [6, 3, 4, 5]])
        d = _wrap_deg(np.degrees(rpy - ref[:, 3:6]))
        for i, c in enumerate(("roll", "pitch", "yaw")):
            out[c] = d[:, i]
    if "joints" in tasks and run.has(T.REFERENCE_JOINTS):
        q = s[run.true_joints]["position"]
        ref = s[T.REFERENCE_JOINTS]["positions"]
        for i in range(q.shape[1]):
            out[f"q{i + 1}"] = np.degrees(q[:, i] - ref[:, i])
    if "sigma" in tasks and not set_based[tasks.index("sigma")] and run.has(T.REFERENCE_SIGMA):
        out["sigma"] = sigma_series(run) - s[T.REFERENCE_SIGMA]["positions"][:, 0]
    return out


ESTIMATION_PARTS = (("position_m", 3), ("attitude_deg", 3), ("linear_velocity_m_s", 3),
                    ("angular_velocity_deg_s", 3), ("joint_angle_deg", 0), ("joint_rate_deg_s", 0))
"""The parts of the estimation error (metrics' ``estimation``), each with its size (0: one
per joint), in the order of :func:`estimation_errors`' columns."""


def estimation_errors(run: RunData) -> np.ndarray:
    """The state estimate's error (N, 12 + 2 n_q) against the ground truth, report units.

    Columns in :data:`ESTIMATION_PARTS`' order: the base position [m] (NED); its attitude
    as the small rotation ``dtheta`` taking the estimate to the truth, ``p = p_hat (x)
    exp(dtheta / 2)``, in the estimate's base frame [deg]; the base-frame linear [m/s] and
    angular [deg/s] velocities; the joint angles [deg] and rates [deg/s]. Each is
    truth minus estimate.
    """
    s = run.series
    est, true = s[T.ESTIMATE_ODOMETRY], s[T.GROUND_TRUTH_ODOMETRY]
    ej, tj = s[T.ESTIMATE_JOINTS], s[T.GROUND_TRUTH_JOINTS]
    n = est["pose"].shape[0]
    w_h, v_h = est["pose"][:, 6], -est["pose"][:, 3:6]      # conj(p_hat), poses x y z w
    w, v = true["pose"][:, 6], true["pose"][:, 3:6]
    d_w = w_h * w - np.einsum("ij,ij->i", v_h, v)
    d_v = w_h[:, None] * v + w[:, None] * v_h + np.cross(v_h, v)
    d_v = np.where((d_w < 0.0)[:, None], -d_v, d_v)            # the shorter way round
    norm = np.sqrt(np.einsum("ij,ij->i", d_v, d_v))
    scale = np.divide(2.0 * np.arctan2(norm, np.abs(d_w)), norm, out=np.full(n, 2.0),
                      where=norm > 0.0)
    return np.concatenate([
        true["pose"][:, 0:3] - est["pose"][:, 0:3], np.degrees(scale[:, None] * d_v),
        true["twist"][:, 0:3] - est["twist"][:, 0:3],
        np.degrees(true["twist"][:, 3:6] - est["twist"][:, 3:6]),
        np.degrees(tj["position"] - ej["position"]), np.degrees(tj["velocity"] - ej["velocity"])],
        axis=1)


def sigma_series(run: RunData, model: Any = None) -> np.ndarray:
    """True actuation index (N,) of the nominal vehicle at the recorded joint angles.

    Without a world it is the controller's (last entry of its status: the state is the
    truth); in a world it is computed from the ground-truth joint angles, since the
    controller's is that of the measured ones (:func:`measured_sigma_series`). ``model``:
    the nominal model (default: loaded here).
    """
    if not run.has(T.GROUND_TRUTH_JOINTS):
        return measured_sigma_series(run)
    cached = run.series[T.GROUND_TRUTH_JOINTS].get("sigma")
    if cached is None:
        if model is None:
            from eely_model import load_model

            model = load_model()
        cached = model.indices(run.series[T.GROUND_TRUTH_JOINTS]["position"])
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


SWITCH_WINDOW_STEPS = 2
"""Steps either side of a change of the supervisor's mode counted as 'at the switch'."""


def _command_metrics(du: np.ndarray, t: np.ndarray, mode: np.ndarray | None) -> dict[str, Any]:
    """How the command moves: ``||u_k - u_(k-1)||_inf`` [N or N m] per recorded step.

    ``du`` (N - 1,): step k-1 -> k at index k-1 (NaN where a command was rejected);
    ``mode`` (N,): the supervisor's mode, None without a supervisor. ``max_step_change``
    over the run; ``max_step_change_at_switches`` within :data:`SWITCH_WINDOW_STEPS` of a
    change of the mode (the set-based task entering or leaving, hard or smooth);
    ``max_step_change_elsewhere`` over the other steps. Rejected steps are left out.
    """
    out: dict[str, Any] = {"max_step_change": None, "max_step_change_t": None,
                           "max_step_change_at_switches": None,
                           "max_step_change_elsewhere": None}
    if du.size == 0:
        return out
    ok = np.isfinite(du)
    if not ok.any():
        return out
    k = int(np.nanargmax(np.where(ok, du, -np.inf)))
    out["max_step_change"] = float(du[k])
    out["max_step_change_t"] = float(t[k + 1])
    if mode is not None:
        near = np.zeros(du.size, dtype=bool)
        for j in np.flatnonzero(np.diff(mode) != 0.0):         # mode changes at step j + 1
            near[max(0, j - SWITCH_WINDOW_STEPS):j + 1 + SWITCH_WINDOW_STEPS] = True
        at, away = near & ok, ~near & ok
        out["max_step_change_at_switches"] = float(du[at].max()) if at.any() else None
        out["max_step_change_elsewhere"] = float(du[away].max()) if away.any() else None
    return out


def _joined(parts: Sequence[np.ndarray]) -> np.ndarray:
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


def _larger(old: float | None, new: float) -> float:
    """max(old, new), NaN winning as in ``np.max``."""
    return new if old is None else float(np.max(np.array([old, new])))


def _smaller(old: float | None, new: float) -> float:
    return new if old is None else float(np.min(np.array([old, new])))


def _carried(acc: np.ndarray | None, rows: np.ndarray) -> np.ndarray:
    """``acc`` plus the rows of ``rows`` (n, k), added one after the other.

    What ``np.sum(axis=0)`` of C-ordered rows does: carried over parts, it gives the sum of
    their concatenation exactly.
    """
    return np.sum(rows, axis=0) if acc is None else np.sum(np.vstack([acc[None], rows]), axis=0)


class _Sum:
    """A sum over a run's rows, the parts added in row order.

    ``block`` None: the sum of the whole run's rows at once (``np.sum(axis=0)`` over their
    concatenation: what one computation over whole arrays gives); else the rows of each
    block of ``block`` rows of the run summed at once and the blocks' sums added in order
    (what a bag's windows of ``block`` steps give); ``then``: the ``block`` it may be told
    to sum by later (:meth:`by_blocks`). A sum of (n,) parts is pairwise over the rows it
    sums at once, so those parts are kept until then; a sum of (n, k) parts (``axis=0`` of
    C-ordered rows) adds the rows one after the other, so it is carried from one part to
    the next (:func:`_carried`) and nothing is kept.
    """

    def __init__(self, block: int | None, then: int | None = None) -> None:
        self.block, self.then = block, then
        self.total: Any = 0.0
        self._parts: list[tuple[int, np.ndarray]] = []     # (first row, part)
        self._whole: np.ndarray | None = None               # (k,) every row's, carried
        self._current: np.ndarray | None = None             # (k,) the current block's
        self._current_at = 0

    def add(self, part: np.ndarray, offset: int) -> None:
        """Add ``part``, rows of the window whose first row is the run's row ``offset``."""
        if not part.size:
            return
        if part.ndim == 1:
            self._parts.append((offset, part))
            self._settle(offset)
            return
        rows = np.ascontiguousarray(part)
        if self.block is None:
            self._whole = _carried(self._whole, rows)
        group = self.block if self.block is not None else self.then
        if group is not None:
            at = offset // group
            if self._current is not None and at != self._current_at:
                self.total = self.total + self._current
                self._current = None
            self._current_at = at
            self._current = _carried(self._current, rows)

    def by_blocks(self, block: int) -> None:
        """Sum by blocks of ``block`` rows from now on (the rows added so far too).

        Raises
        ------
        RunError
            if ``block`` is not the ``then`` it was made with and rows were carried.
        """
        if self._whole is not None and block != self.then:
            raise RunError(f"block: the sums were carried by {self.then} rows, got {block}")
        self.block, self._whole = block, None
        if self._parts:
            self._settle(self._parts[-1][0])

    def _settle(self, offset: int) -> None:
        """Sum the (n,) parts' blocks before the one holding row ``offset`` into the total."""
        if self.block is None:
            return
        current = offset // self.block
        while self._parts and self._parts[0][0] // self.block < current:
            first = self._parts[0][0] // self.block
            group = [p for o, p in self._parts if o // self.block == first]
            self._parts = self._parts[len(group):]
            self.total = self.total + np.sum(_joined(group), axis=0)

    def value(self) -> Any:
        """The sum of every row added (0.0 if none)."""
        if self.block is None:
            if self._whole is not None:
                return 0.0 + self._whole
            if self._parts:
                return self.total + np.sum(_joined([p for _, p in self._parts]), axis=0)
            return self.total
        total = self.total
        if self._current is not None:
            total = total + self._current
        groups: dict[int, list[np.ndarray]] = {}
        for o, p in self._parts:
            groups.setdefault(o // self.block, []).append(p)
        for group in groups.values():
            total = total + np.sum(_joined(group), axis=0)
        return total


class MetricsAccumulator:
    """The ``metrics.json`` content of SPEC 10 from a run's windows, added in time order.

    What needs every step (the supervisor's mode, the command's step changes and where
    they fall, the time line) is kept, 20 bytes a step; the rest is reduced window by
    window: maxima, minima (the actuation index's first minimum and its time) and counts
    exactly, the settled window from the last :data:`SETTLED_S` of the windows (the run's end
    is known at :meth:`result`), sums as :class:`_Sum` with ``block`` (None: the values
    summed are kept, so that the result is the computation over whole arrays exactly,
    whatever the windows; a number: the sums of each ``block`` rows, as a bag's windows of
    that many steps give them). :func:`compute_metrics` (one window) gives exactly what a
    computation over whole arrays gives.

    Parameters
    ----------
    info : the run description.
    block : rows summed at once (see above).
    then : the ``block`` :meth:`by_blocks` may switch to.
    """

    def __init__(self, info: dict[str, Any], block: int | None = None,
                 then: int | None = None) -> None:
        self.info = info
        self.h = float(info.get("step_s", 0.002))
        self.block, self.then = block, then
        self.rows = 0
        self._last_t: float | None = None
        self._t: list[np.ndarray] = []
        self._sigma_min: tuple[float, float] | None = None     # (min, its first t)
        self._measured_min: float | None = None
        self._has_measured = False
        self._mode: list[np.ndarray] = []
        self._set_based: dict[str, list[np.ndarray]] = {}      # name -> (n, 2) mode, value
        self._du: list[np.ndarray] = []
        self._last_u: np.ndarray | None = None
        self._ame: dict[str, dict[str, float | None]] = {"transition": {}, "settled": {}}
        self._tail: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []   # (t, errors)
        self._sq: dict[str, _Sum] = {}
        self._count: dict[str, int] = {}
        self._est: tuple[_Sum, int] | None = None              # squares of its error, rows
        self._act: dict[str, Any] | None = None
        self._alloc: dict[str, Any] | None = None
        self._model: Any = None                         # the nominal model, loaded once
        self._events: dict[str, dict[str, np.ndarray]] | None = None   # the run's, in every
        self._foreign: dict[str, int] = {}                               # window

    def add(self, run: RunData) -> None:
        """Take the next window of the run (every window has the same topics)."""
        self._events, self._foreign = run.events, run.foreign
        t = run.t
        offset = self.rows
        self.rows += t.size
        self._t.append(t)
        err = errors(run)
        transition = (t >= TRANSITION[0]) & (t < TRANSITION[1])
        ame = self._ame["transition"]
        for k, v in err.items():
            ame.setdefault(k, None)
            self._ame["settled"].setdefault(k, None)
            if transition.any():
                ame[k] = _larger(ame[k], float(np.max(np.abs(v[transition]))))
        if t.size:
            self._last_t = float(t[-1])
            self._tail.append((t, err))
            while self._tail[0][0][-1] < self._settled_from():   # never in the settled window
                del self._tail[0]
        for k, v in err.items():
            self._sq.setdefault(k, _Sum(self.block, self.then)).add(v ** 2, offset)
            self._count[k] = self._count.get(k, 0) + v.size
        if self._model is None and run.has(T.GROUND_TRUTH_JOINTS):
            from eely_model import load_model

            self._model = load_model()
        sigma = sigma_series(run, self._model)
        if sigma.size:                          # the first smallest: a later window's wins
            first = int(np.argmin(sigma))       # only if smaller
            low = float(np.min(sigma))
            if self._sigma_min is None or low < self._sigma_min[0]:
                self._sigma_min = (low, float(t[first]))
        if run.has(T.GROUND_TRUTH_JOINTS):
            self._has_measured = True
            measured = measured_sigma_series(run)
            if measured.size:
                self._measured_min = _smaller(self._measured_min, float(np.min(measured)))
        if run.has(T.SUPERVISOR_STATUS):        # 1 or 2 (the decoder checks): float32 exact
            status = run.series[T.SUPERVISOR_STATUS]["position"]
            entry = T.SET_BASED_NAMES.index
            for slot, name in enumerate(set_based_names(self.info)):
                at = slot * T.STATUS_SIZE
                if name == "sigma":
                    mode = at + T.SUPERVISOR_NAMES.index("mode")
                    self._mode.append(status[:, mode].astype(np.float32))
                else:                           # mode and measured value of another task
                    self._set_based.setdefault(name, []).append(
                        status[:, [at + entry("mode"), at + entry("value")]].astype(
                            np.float64))
        u = run.series[T.ACTUATORS]["effort"]
        if u.shape[0]:
            ext = u if self._last_u is None else np.vstack([self._last_u[None], u])
            self._du.append(np.max(np.abs(np.diff(ext, axis=0)), axis=1))
            self._last_u = u[-1].copy()
        if run.has(T.APPLIED_ACTUATORS):
            self._add_actuation(run, u, offset)
        if run.has(T.ALLOCATION_STATUS):
            self._add_allocation(run, offset)
        if run.has(T.ESTIMATE_ODOMETRY) and run.has(T.GROUND_TRUTH_ODOMETRY):
            total, n = self._est or (_Sum(self.block, self.then), 0)
            est_err = estimation_errors(run)
            total.add(est_err ** 2, offset)
            self._est = (total, n + est_err.shape[0])

    def by_blocks(self, block: int) -> None:
        """Sum by blocks of ``block`` rows from now on (:class:`_Sum`).

        For a run found longer than a bag's reader reads in one pass.
        """
        self.block = block
        for total in self._sums():
            total.by_blocks(block)

    def _sums(self) -> list[_Sum]:
        sums = list(self._sq.values())
        if self._act is not None:
            sums.append(self._act["abs"])
        if self._alloc is not None:
            sums.append(self._alloc["sum"])
        if self._est is not None:
            sums.append(self._est[0])
        return sums

    def _end(self) -> float:
        """The run's end [s] if it ended at the last row added: its time plus a step."""
        return self._last_t + self.h if self._last_t is not None else 0.0

    def _settled_from(self) -> float:
        """The first time [s] of the settled window if the run ended at the last row added."""
        return self._end() - SETTLED_S - 1e-9

    def _add_actuation(self, run: RunData, command: np.ndarray, offset: int) -> None:
        """Commanded against delivered (:meth:`result`'s ``actuation``)."""
        delivered = run.series[T.APPLIED_ACTUATORS]["effort"]
        n_t = len(run.info["thruster_names"])
        gap = np.isnan(command).any(axis=1) | np.isnan(delivered).any(axis=1)
        command, delivered = command[~gap], delivered[~gap]
        a = self._act = self._act or {"shortfall": None, "abs": _Sum(self.block, self.then),
                                      "n": 0, "beyond": 0}
        if not command.size:
            return
        a["shortfall"] = _larger(a["shortfall"], float(np.max(np.abs(command - delivered))))
        a["abs"].add(np.abs(delivered[:, :n_t]), offset)
        a["n"] += command.shape[0]
        act = (run.info.get("world") or {}).get("actuators")
        if act is not None:
            lo, hi = act["thrust_n"]
            tmax = act["torque_max_nm"]
            beyond = ((command[:, :n_t] < lo) | (command[:, :n_t] > hi)).any(axis=1)
            beyond |= (np.abs(command[:, n_t:]) > tmax).any(axis=1)
            a["beyond"] += int(np.count_nonzero(beyond))

    def _add_allocation(self, run: RunData, offset: int) -> None:
        a = run.series[T.ALLOCATION_STATUS]["position"]
        a = a[np.isfinite(a).all(axis=1)]
        s = self._alloc = self._alloc or {"max": None, "sum": _Sum(self.block, self.then),
                                          "n": 0, "saturated": 0, "min_scale": None,
                                          "steps": {}}
        if a.shape[0] == 0:
            return
        entry = T.ALLOCATION_NAMES.index
        residual = a[:, entry("residual")]
        s["max"] = _larger(s["max"], float(residual.max()))
        s["sum"].add(residual.copy(), offset)
        s["n"] += a.shape[0]
        s["saturated"] += int(np.count_nonzero(a[:, entry("saturated")] > 0))
        s["min_scale"] = _smaller(s["min_scale"], float(a[:, entry("scale")].min()))
        status = a[:, entry("status")].astype(int)
        for code in np.unique(status):
            s["steps"][int(code)] = s["steps"].get(int(code), 0) + int(np.sum(status == code))

    def _actuation(self) -> dict[str, Any] | None:
        """What the actuators did in a world: commanded against delivered.

        ``saturated_fraction``: share of steps where some command was beyond the actuator
        limits; ``max_shortfall``: the largest |command - delivered| [N or N m]; per
        thruster the mean |delivered| [N].
        """
        a = self._act
        if a is None:
            return None
        n = a["n"]
        out: dict[str, Any] = {"max_shortfall": a["shortfall"],
                               "mean_abs_thrust_n": (a["abs"].value() / n).round(6).tolist()
                               if n else None}
        if (self.info.get("world") or {}).get("actuators") is not None and n:
            out["saturated_fraction"] = a["beyond"] / n
        return out

    def _allocation(self) -> dict[str, Any] | None:
        """The allocation's own record (``/eely/controller/allocation``).

        Residual ``||B u - tau||`` (max and mean), the share of steps with an actuator at
        or beyond a limit, and the steps of each status (``inside``, ``exceeds``, ...); None
        for runs recorded before it existed.
        """
        s = self._alloc
        if s is None or s["n"] == 0:
            return None
        from eely_osf_controller.allocation import STATUS_NAMES

        n = s["n"]
        return {"residual_max": s["max"], "residual_mean": float(s["sum"].value() / n),
                "saturated_fraction": s["saturated"] / n, "min_scale": s["min_scale"],
                "steps": {name: s["steps"][code] for code, name in STATUS_NAMES.items()
                          if s["steps"].get(code)}}

    def result(self, events: dict[str, dict[str, np.ndarray]] | None = None,
               foreign: dict[str, int] | None = None) -> dict[str, Any]:
        """The metrics of the windows added so far (the run, once every window is in).

        ``events``, ``foreign``: the run's event topics and foreign counts (default: those
        the last window carried).
        """
        if self._events is None:
            raise RunError("metrics: no window of the run was added")
        if events is not None:
            self._events = events
        if foreign is not None:
            self._foreign = foreign
        info = self.info
        end, first = self._end(), self._settled_from()
        settled = self._ame["settled"]
        for t, err in self._tail:
            mask = t >= first
            if mask.any():
                for k, v in err.items():
                    settled[k] = _larger(settled[k], float(np.max(np.abs(v[mask]))))
        self._tail = []
        t = self._t[0] = _joined(self._t)                  # joined once, the parts freed
        del self._t[1:]
        low = self._sigma_min
        sig: dict[str, Any] = {"min": low[0] if low else None, "min_t": low[1] if low else None,
                               "mode2_fraction": None, "mode_switches": None,
                               "sigma_min": info.get("sigma_min")}
        if self._has_measured:
            sig["min_measured"] = self._measured_min
        mode = None
        if self._mode:
            mode = self._mode[0] = _joined(self._mode)
            del self._mode[1:]
        if mode is not None:
            sig["mode2_fraction"] = float(np.mean(mode == 2.0))
            sig["mode_switches"] = int(np.count_nonzero(np.diff(mode) != 0.0))
            sig["activation"] = (info.get("activation") or {}).get("law", "switch")
        du = np.zeros(0)
        if self._du:
            du = self._du[0] = _joined(self._du)
            del self._du[1:]
        status = info.get("status", "unknown")
        rmse = {k: float(np.sqrt(self._sq[k].value() / self._count[k])) for k in self._sq}
        out = {
            "scenario": info.get("scenario"),
            "controller": info.get("controller"),
            "duration_s": round(end, 9),
            "steps": int(info.get("steps", self.rows)),
            "recorded_steps": int(self.rows),
            "wall_s": info.get("wall_s"),
            "status": status,
            "reason": info.get("reason", ""),
            "ame": self._ame,
            "rmse": rmse,
            "sigma": sig,
            "command_timeouts": self._last_status("command_timeouts"),
            "rejected_commands": self._last_status("rejected_commands"),
            "foreign_messages": dict(self._foreign),
            "foreign_publishers": self._last_status("foreign_publishers"),
            "command": _command_metrics(du, t, mode),
            "allocation": self._allocation(),
            "allocation_options": info.get("allocation"),
        }
        if self._set_based:
            out["set_based"] = self._set_based_metrics()
        timing = self._events.get(T.SIM_TIMING)
        if timing is not None:
            out["realtime"] = timing_metrics(timing["position"], float(info.get("step_s", 0.002)))
        if self._est is not None:
            out["estimation"] = self._estimation()
        if "world" in info:
            out["world"] = info["world"]
            out["survived"] = survived(str(status), self._ame["settled"])
            out["actuation"] = self._actuation()
        return out

    def _estimation(self) -> dict[str, Any]:
        """The state estimate's error (:func:`estimation_errors`): RMSE of each part."""
        assert self._est is not None
        total, n = self._est
        rmse = np.sqrt(np.asarray(total.value(), dtype=float) / max(n, 1))
        n_q = (rmse.size - 12) // 2
        parts: dict[str, list[float]] = {}
        at = 0
        for name, size in ESTIMATION_PARTS:
            size = size or n_q
            parts[name] = [float(v) for v in rmse[at:at + size]]
            at += size
        return {"filter": (self.info.get("estimation") or {}).get("filter"), "rmse": parts}

    def _set_based_metrics(self) -> dict[str, dict[str, Any]]:
        """Each set-based task but the actuation index: its mode and measured coordinate.

        ``mode2_fraction``, ``mode_switches`` as for sigma; ``min``, ``max`` of the
        measured value (the task's units: rad for an angle) and its bounds.
        """
        bounds = {e["name"]: e for e in self.info.get("set_based") or ()}
        out = {}
        for name, parts in self._set_based.items():
            rows = np.concatenate(parts) if parts else np.zeros((0, 2))
            mode, value = rows[:, 0], rows[:, 1]
            e = bounds.get(name, {})
            out[name] = {"kind": e.get("kind"), "lower": e.get("lower"),
                         "upper": e.get("upper"),
                         "min": float(value.min()) if value.size else None,
                         "max": float(value.max()) if value.size else None,
                         "mode2_fraction": float(np.mean(mode == 2.0)) if mode.size else None,
                         "mode_switches": int(np.count_nonzero(np.diff(mode) != 0.0))}
        return out

    def _last_status(self, name: str) -> int | None:
        """The last ``/eely/sim/status`` counter ``name`` (None if the run's bag has none)."""
        i = T.SIM_STATUS_NAMES.index(name)      # older bags: a prefix of these entries
        status = (self._events or {}).get(T.SIM_STATUS)
        if status is None or self.rows == 0 or i >= status["position"].shape[1]:
            return None
        return int(status["position"][-1, i])


LATENCY_QUANTILES = (0.5, 0.9, 0.99, 0.999)
"""Quantiles of the answer latency in ``metrics.json`` (``realtime.latency_ms``)."""
LATENCY_BINS_MS = (0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0, 10.0, 20.0, 50.0, 100.0)
"""Upper edges [ms] of the latency histogram (``realtime.histogram``; the last bin is
open)."""


def timing_metrics(rows: np.ndarray, h: float) -> dict[str, Any]:
    """The real-time driver's record of its steps as ``metrics.json``'s ``realtime``.

    ``rows``: ``/eely/sim/timing`` (:data:`~eely_msgs_py.topics.SIM_TIMING_NAMES`), ``h``
    the step [s].

    ``within_step_fraction``: share of the steps whose answer arrived within the step ``h``
    (the must-hold of a real-time run); ``held``: steps that applied an older command;
    ``unanswered``: steps no answer came for; latency quantiles, mean and max [ms] over
    the answered steps, the histogram of their latencies (count per bin, upper edges
    ``bins_ms``), and the driver's own lateness taking its steps (p99, max [ms]).
    """
    rows = rows[np.isfinite(rows).all(axis=1)]
    n = int(rows.shape[0])
    entry = T.SIM_TIMING_NAMES.index
    latency, held = rows[:, entry("latency")], rows[:, entry("held")]
    answered = rows[:, entry("answered")] > 0.5
    lat_ms = latency[answered].astype(np.float64) * 1e3
    delay_ms = rows[:, entry("tick_delay")].astype(np.float64) * 1e3
    within = int(np.count_nonzero(answered & (latency < h)))
    counts = np.histogram(lat_ms, bins=[-np.inf, *LATENCY_BINS_MS, np.inf])[0]
    q: dict[str, float | None] = {f"p{100 * p:g}": (float(np.quantile(lat_ms, p))
                                                   if lat_ms.size else None)
                                  for p in LATENCY_QUANTILES}
    return {"steps": n, "step_ms": h * 1e3,
            "within_step": within, "within_step_fraction": within / n if n else None,
            "held": int(np.count_nonzero(held > 0.5)),
            "unanswered": int(n - np.count_nonzero(answered)),
            "latency_ms": {**q, "mean": float(lat_ms.mean()) if lat_ms.size else None,
                           "max": float(lat_ms.max()) if lat_ms.size else None},
            "histogram": {"bins_ms": list(LATENCY_BINS_MS), "counts": counts.tolist()},
            "tick_delay_ms": {"p99": float(np.quantile(delay_ms, 0.99)) if n else None,
                              "max": float(delay_ms.max()) if n else None}}


def realtime_line(timing: dict[str, Any]) -> str:
    """One line of a real-time run's timing: within the step, p99 latency, held steps."""
    lat = timing["latency_ms"]
    frac = timing["within_step_fraction"]
    return (f"real time: {_pct(frac)} of {timing['steps']} steps answered within the step "
            f"({timing['step_ms']:g} ms); latency p50 {_g(lat['p50'], '.3f')} ms, p99 "
            f"{_g(lat['p99'], '.3f')} ms, max {_g(lat['max'], '.3f')} ms; {timing['held']} "
            f"steps held, {timing['unanswered']} unanswered")


def realtime_table(metrics: Sequence[dict[str, Any]]) -> str:
    """Markdown table of the real-time runs' answer latencies and the histogram."""
    rows = ["| controller | steps | within the step | held | unanswered | p50 [ms] | "
            "p90 [ms] | p99 [ms] | p99.9 [ms] | max [ms] | driver late p99 [ms] |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    hist = []
    for m in metrics:
        r = m["realtime"]
        lat = r["latency_ms"]
        rows.append(f"| {m['controller']} | {r['steps']} | {_pct(r['within_step_fraction'])} "
                    f"| {r['held']} | {r['unanswered']} | "
                    + " | ".join(_g(lat[k], ".3f") for k in ("p50", "p90", "p99", "p99.9",
                                                            "max"))
                    + f" | {_g(r['tick_delay_ms']['p99'], '.3f')} |")
        edges = r["histogram"]["bins_ms"]
        labels = [f"<= {e:g}" for e in edges] + [f"> {edges[-1]:g}"]
        hist.append(f"{m['controller']}: " + ", ".join(
            f"{lab} ms: {c}" for lab, c in zip(labels, r["histogram"]["counts"], strict=True)
            if c))
    return "\n".join(rows) + "\n\nLatency histogram (answered steps): " + "; ".join(hist) + "."


def compute_metrics(run: RunData) -> dict[str, Any]:
    """The ``metrics.json`` content of SPEC 10 from a whole run's decoded data."""
    acc = MetricsAccumulator(run.info)
    acc.add(run)
    return acc.result()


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
    """Markdown table: switching against smooth, DLS against constrained.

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


def estimation_table(metrics: Sequence[dict[str, Any]]) -> str:
    """Markdown table of the state estimate's error of the runs that had one.

    Per run: the filter and the largest RMSE component of each part of
    :data:`ESTIMATION_PARTS` (position [m], attitude [deg], linear [m/s] and angular
    [deg/s] velocity, joint angle [deg] and rate [deg/s]).
    """
    heads = ["position [m]", "attitude [deg]", "linear velocity [m/s]",
             "angular velocity [deg/s]", "joint angle [deg]", "joint rate [deg/s]"]
    rows = ["| controller | filter | " + " | ".join(heads) + " |",
            "|---|---|" + "---:|" * len(heads)]
    for m in metrics:
        est = m["estimation"]
        rmse = est["rmse"]
        rows.append(f"| {m['controller']} | {est.get('filter')} | " + " | ".join(
            f"{max(rmse[name]):.3g}" for name, _ in ESTIMATION_PARTS) + " |")
    return "\n".join(rows)


def report_markdown(metrics: Sequence[dict[str, Any]], title: str) -> str:
    """A report with the error table and the sigma statistics of one or more runs."""
    lines = [f"# {title}", ""]
    for m in metrics:
        wall = m.get("wall_s")
        wall_txt = f", wall {wall:.1f} s" if isinstance(wall, int | float) else ""
        steps = (f"{m['steps']} steps" if m['status'] == "completed"
                 or "recorded_steps" not in m else
                 f"{m['recorded_steps']} of {m['steps']} steps recorded")
        lines.append(f"- scenario {m['scenario']}, controller {m['controller']}: "
                     f"{m['duration_s']:.1f} s simulated, {steps}{wall_txt}, "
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
    timed = [m for m in metrics if m.get("realtime")]
    if timed:
        lines += ["The simulator as the vehicle's driver (real time): the latency of each "
                  "step's answer, from the state's stamp to the arrival of the command "
                  "stamped with it; held = steps that applied an older command because "
                  "the answer was late.", "", realtime_table(timed), ""]
    estimated = [m for m in metrics if m.get("estimation")]
    if estimated:
        lines += ["The state estimate the controller took (SPEC 15) against the ground truth: "
                  "RMSE of each part, the largest component (the base's three axes; the "
                  "joints).", "", estimation_table(estimated), ""]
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

    In a world the actuator plot also shows what was delivered (dashed); a real-time run
    also has the answer latencies (``latency.png``).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    stride = max(1, run.t.size // 4000)
    title = f"scenario {run.info.get('scenario')} / {run.info.get('controller')}"
    paths = []
    figures = [("errors", _errors_figure), ("sigma", _sigma_figure),
               ("actuators", _actuators_figure), ("path3d", _path_figure)]
    if T.SIM_TIMING in run.events:
        figures.append(("latency", _latency_figure))
    for name, draw in figures:
        fig = draw(plt, run, stride, title)
        fig.tight_layout()
        paths.append(out_dir / f"{name}.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return paths


def _latency_figure(plt: Any, run: RunData, stride: int, title: str) -> Any:
    """The answer latency of every step over time, and its distribution (log counts)."""
    timing = run.events[T.SIM_TIMING]
    rows = timing["position"]
    entry = T.SIM_TIMING_NAMES.index
    ok = np.isfinite(rows).all(axis=1) & (rows[:, entry("answered")] > 0.5)
    lat = rows[ok, entry("latency")] * 1e3
    h_ms = float(run.info.get("step_s", 0.002)) * 1e3
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.4))
    a.plot(timing["stamp"][ok] / 1e9, lat, ".", ms=1.5, alpha=0.6)
    a.axhline(h_ms, color="r", lw=0.8, label=f"step ({h_ms:g} ms)")
    a.set_xlabel("t [s]")
    a.set_ylabel("latency [ms]")
    a.legend(fontsize=7)
    a.grid(alpha=0.3)
    b.hist(lat, bins=100, log=True)
    b.axvline(h_ms, color="r", lw=0.8)
    b.set_xlabel("latency [ms]")
    b.set_ylabel("steps")
    b.grid(alpha=0.3)
    fig.suptitle(f"{title}: state stamp to command arrival")
    return fig


def _errors_figure(plt: Any, run: RunData, stride: int, title: str) -> Any:
    """The task errors, one panel per unit (every ``stride``-th step)."""
    t = run.t[::stride]
    err = {k: v[::stride] for k, v in errors(run).items()}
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
    return fig


def _sigma_figure(plt: Any, run: RunData, stride: int, title: str) -> Any:
    """Sigma, its bound and reference, and the supervisor's mode of the sigma task."""
    t = run.t[::stride]
    fig, ax = plt.subplots(figsize=(9, 3.2))
    ax.plot(t, sigma_series(run)[::stride], label="sigma", lw=1.0)
    if run.info.get("sigma_min") is not None:
        ax.axhline(float(run.info["sigma_min"]), color="r", ls="--", lw=0.8, label="sigma_min")
    names = set_based_names(run.info)
    status = (run.series[T.SUPERVISOR_STATUS]["position"]
              if run.has(T.SUPERVISOR_STATUS) and "sigma" in names else None)
    at = names.index("sigma") * T.STATUS_SIZE if status is not None else 0
    if run.has(T.REFERENCE_SIGMA):
        ax.plot(t, run.series[T.REFERENCE_SIGMA]["positions"][::stride, 0], lw=0.8, ls=":",
                label="sigma_d")
    elif status is not None:                     # set-based: the supervisor's reference
        i_ref = at + T.SUPERVISOR_NAMES.index("sigma_d")
        ax.plot(t, status[::stride, i_ref], lw=0.8, ls=":", label="sigma_d")
    if status is not None:
        ax2 = ax.twinx()
        ax2.plot(run.t, status[:, at], color="0.6", lw=0.4, label="mode")
        ax2.set_ylim(0.5, 2.5)
        ax2.set_yticks([1, 2])
        ax2.set_ylabel("mode")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("sigma [-]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    return fig


def _actuators_figure(plt: Any, run: RunData, stride: int, title: str) -> Any:
    """Thruster forces and joint torques commanded (and in a world delivered, dashed)."""
    t = run.t[::stride]
    u = run.series[T.ACTUATORS]["effort"][::stride]
    n_t = len(run.info["thruster_names"])
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.2), sharex=True)
    delivered = (run.series[T.APPLIED_ACTUATORS]["effort"][::stride]
                 if run.has(T.APPLIED_ACTUATORS) else None)
    names = [*run.info["thruster_names"], *run.info["joint_names"]]
    for i in range(u.shape[1]):
        ax = axes[0] if i < n_t else axes[1]
        line, = ax.plot(t, u[:, i], lw=0.7, label=names[i])
        if delivered is not None:               # in a world: what was delivered, dashed
            ax.plot(t, delivered[:, i], lw=0.7, ls="--", color=line.get_color())
    if delivered is not None:
        axes[0].set_title("commanded (solid) and delivered (dashed)", fontsize=8, loc="right")
    axes[0].set_ylabel("thruster force [N]")
    axes[1].set_ylabel("joint torque [N m]")
    axes[1].set_xlabel("t [s]")
    axes[0].set_title(title)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(ncol=4, fontsize=6, loc="upper right")
    return fig


def _path_figure(plt: Any, run: RunData, stride: int, title: str) -> Any:
    """The head's 3-D path and its reference (NED, z down)."""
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
    return fig


def analyse_run(run_dir: str | Path, plots: bool = True, bag: MemoryBag | None = None
                ) -> dict[str, Any]:
    """Recompute ``metrics.json``, ``report.md`` and ``plots/`` of a run from its bag.

    ``bag``: the run's messages in memory instead of ``RUN/bag``.
    """
    run_dir = Path(run_dir)
    metrics, run = measure_run(run_dir if bag is None else bag, PLOT_ROWS if plots else 0)
    write_analysis(run_dir, metrics, run, plots)
    return metrics


def write_analysis(run_dir: Path, metrics: dict[str, Any], run: RunData, plots: bool = True
                   ) -> None:
    """Write a run's ``metrics.json``, ``report.md`` and (``plots``) its figures.

    The figures are drawn from ``run``'s rows, into ``run_dir/plots``.
    """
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


FIGURES = (("positions", "head position and its reference"),
           ("orientation", "head roll, pitch, yaw and their references"),
           ("joints", "joint angles and their references"),
           ("sigma", "actuation index, sigma_min and the supervisor's mode"),
           ("errors", "task errors"), ("actuators", "actuator commands"),
           ("path3d", "the head's 3-D path"), ("snake", "the snake in 3-D (animation)"))
"""The figures ``report.md`` shows, in order, with their captions."""


def measure_run(source: str | Path | MemoryBag, plot_rows: int = PLOT_ROWS,
                single_pass: int = SINGLE_PASS_STEPS, window: int = WINDOW_STEPS
                ) -> tuple[dict[str, Any], RunData]:
    """A run's metrics and the rows its figures are drawn from.

    A run of at most ``single_pass`` recorded steps (as its description plans them) is read
    whole (:func:`load_run`; the figures see every step); a longer one in windows of
    ``window`` steps, its metrics accumulated (:class:`MetricsAccumulator`, the sums window
    by window) and every k-th row kept for the figures (k from the run's rows, or those the
    description plans when read once; at most ``plot_rows`` of them; none with 0), so that
    memory does not grow with
    the run's length: in one reading where the bag allows
    (:func:`~eely_bringup.run_data.one_pass_windows`), else in two
    (:func:`~eely_bringup.run_data.iter_windows`).
    """
    _, info = run_description(source)
    planned = recorded_steps_planned(info)
    if planned is not None and planned <= single_pass:
        run = load_run(source)
        return compute_metrics(run), run
    acc = MetricsAccumulator(info, window)
    kept: list[RunData] = []
    stride = [0]

    def take(w: RunData) -> None:
        assert w.window is not None
        if not kept and plot_rows > 0:
            stride[0] = max(1, -(-(w.window.total or planned or 0) // plot_rows))
        acc.add(w)
        if stride[0]:
            kept.append(w.rows(slice(-w.window.offset % stride[0], None, stride[0])))

    got = one_pass_windows(source, window, take) if planned is not None else None
    if got is not None:
        result = acc.result(*got)
    else:                                     # a bag of late messages: read twice
        acc, kept = MetricsAccumulator(info, window), []
        for w in iter_windows(source, window):
            take(w)
        result = acc.result()
    run = concatenate_rows(kept) if kept else RunData(info, np.zeros(0), {})
    if got is not None:
        run.events, run.foreign = got
    return result, run


def concatenate_rows(parts: Sequence[RunData]) -> RunData:
    """Rows of a run's windows as one RunData (its figures' rows)."""
    first = parts[0]
    return RunData(first.info, np.concatenate([p.t for p in parts]),
                   {topic: {k: np.concatenate([p.series[topic][k] for p in parts])
                            for k in slots} for topic, slots in first.series.items()},
                   first.events, first.foreign)


def _json_default(v: object) -> object:
    if isinstance(v, np.floating | np.integer):
        return v.item()
    raise TypeError(f"not JSON serializable: {type(v).__name__}")


def compare_runs(run_dirs: Iterable[str | Path], plots: bool = True) -> str:
    """Side-by-side report of several runs, grouped by scenario (markdown).

    ``plots``: draw each run's figures again (False: its metrics and tables only).
    """
    by_scenario: dict[str, list[dict[str, Any]]] = {}
    for d in run_dirs:
        m = analyse_run(d, plots=plots)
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
