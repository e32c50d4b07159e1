"""A campaign's results: the tidy table (Parquet, CSV), its report and its plots.

One row per run (:func:`~eely_bringup.campaign.row_of`): campaign, run id, scenario,
variant, controller, grid point, draw, world seed, every campaign-drawn value
(``param.*``), status and reason, ``pass``, every metric of ``metrics.json`` (dotted,
lists expanded), the derived metrics, every world draw (``world.drawn.*``, with a mean per
quantity), the run's timings (:data:`WALL_COLUMNS`) and its ``eely sim`` command. The same
campaign file and seed give the same table apart from :data:`WALL_COLUMNS`.

The report gives the pass rate per group with its 95 % Wilson interval, the distributions
of the key metrics (median and 5-95 % range; box plots), the worst runs with the command
that reproduces each, and the sensitivity of each key metric to each drawn parameter
(Spearman's rank correlation, per controller).
"""

from __future__ import annotations

import math
import platform
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from eely_bringup.campaign import Campaign

ID_COLUMNS = ("campaign", "run", "index", "scenario", "variant", "controller", "grid_point",
              "draw", "seed")
WALL_COLUMNS = ("sim_wall_s", "task_wall_s", "build_s", "analysis_s", "real_time_factor")
"""Columns that depend on the machine and its load (all else is reproducible)."""
KEY_METRICS = ("ame.settled.position", "ame.settled.attitude", "sigma.min", "rmse.position")
Z95 = 1.959963984540054
MIN_SENSITIVITY_RUNS = 8
"""Completed runs a group needs for its sensitivity table."""


def results_frame(rows: Sequence[Mapping[str, Any]]) -> pd.DataFrame:
    """The tidy table of ``rows`` (campaign order), identity columns first."""
    frame = pd.DataFrame.from_records(list(rows))
    if frame.empty:
        return frame
    first = [c for c in ID_COLUMNS if c in frame.columns]
    params = [c for c in frame.columns if c.startswith("param.")]
    head = [*first, *params, "status", "reason", "pass"]
    tail = [c for c in (*WALL_COLUMNS, "command") if c in frame.columns]
    middle = [c for c in frame.columns if c not in head and c not in tail]
    frame = frame[[c for c in head if c in frame.columns] + middle + tail]
    for col in frame.columns:               # one type per column (Parquet needs it)
        if frame[col].dtype == object:
            kinds = {type(v) for v in frame[col] if v is not None and v == v}
            if len(kinds) > 1 and not kinds <= {int, float}:
                frame[col] = frame[col].map(lambda v: None if v is None else str(v))
            elif kinds <= {int, float} and kinds:
                frame[col] = pd.to_numeric(frame[col])
    return frame.sort_values("index", kind="stable").reset_index(drop=True)


def write_results(frame: pd.DataFrame, out: Path) -> tuple[Path, Path]:
    """``results.parquet`` and ``results.csv`` in ``out``."""
    pq, csv = out / "results.parquet", out / "results.csv"
    frame.to_parquet(pq, index=False)
    frame.to_csv(csv, index=False)
    return pq, csv


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a proportion k / n (95 % by default)."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def _groups(frame: pd.DataFrame, camp: Campaign) -> list[str]:
    keys = []
    if frame["scenario"].nunique() > 1:
        keys.append("scenario")
    if frame["variant"].nunique() > 1:
        keys.append("variant")
    if frame["grid_point"].nunique() > 1:
        keys.append("grid_point")
    return [*keys, "controller"]


def _label(frame: pd.DataFrame, keys: Sequence[str], camp: Campaign) -> pd.Series:
    grid_keys = [k for k, _ in camp.grid]

    def one(row: pd.Series) -> str:
        parts = []
        for k in keys:
            if k == "grid_point":
                parts.append(", ".join(f"{g}={row.get('param.' + g)}" for g in grid_keys))
            elif k == "scenario":
                parts.append(Path(str(row[k])).stem)
            else:
                parts.append(str(row[k]))
        return " / ".join(parts)
    return frame.apply(one, axis=1)


def _num(v: Any, digits: int = 4) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{digits}g}" if abs(v) < 1e4 else f"{v:.3e}"


def key_metrics(camp: Campaign) -> list[str]:
    """The criteria's metrics, then :data:`KEY_METRICS`."""
    out = [c.metric for c in camp.criteria]
    return out + [m for m in KEY_METRICS if m not in out]


def badness(row: Mapping[str, Any], camp: Campaign) -> float:
    """How far a row is from passing (> 0 fails, larger is worse; inf: did not complete)."""
    if row.get("status") != "completed":
        return math.inf
    worst = -math.inf
    for c in camp.criteria:
        v, b = row.get(c.metric), c.threshold(row)
        if v is None or b is None or not isinstance(v, int | float) or not math.isfinite(v):
            return math.inf
        scale = max(abs(b), 1e-9)
        worst = max(worst, ((v - b) if c.op == "max" else (b - v)) / scale)
    return worst if worst > -math.inf else 0.0


def sensitivity_parameters(frame: pd.DataFrame) -> list[str]:
    """Drawn values that vary: campaign parameters, world means, the realised current."""
    cols = [c for c in frame.columns if c.startswith("param.")
            or (c.startswith("world.drawn.") and c.endswith(".mean"))
            or c.startswith("world.current.")]
    return [c for c in cols if pd.api.types.is_numeric_dtype(frame[c])
            and frame[c].nunique(dropna=True) > 1]


def spearman(x: np.ndarray, y: np.ndarray) -> tuple[float | None, int]:
    """Spearman's rank correlation of the finite pairs and their count (None: < 3 pairs)."""
    ok = np.isfinite(x) & np.isfinite(y)
    n = int(np.count_nonzero(ok))
    if n < 3:
        return None, n
    rx = pd.Series(x[ok]).rank().to_numpy()
    ry = pd.Series(y[ok]).rank().to_numpy()
    if np.std(rx) == 0 or np.std(ry) == 0:
        return None, n
    return float(np.corrcoef(rx, ry)[0, 1]), n


def _plots(frame: pd.DataFrame, labels: pd.Series, metrics: Sequence[str],
           rates: Sequence[tuple[str, int, int]], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    names = list(dict.fromkeys(labels))
    made = []
    shown = [m for m in metrics if m in frame.columns
             and pd.api.types.is_numeric_dtype(frame[m])]
    if shown:
        fig, axes = plt.subplots(1, len(shown), figsize=(4.2 * len(shown), 4.2), squeeze=False)
        completed = frame["status"] == "completed"
        for ax, m in zip(axes[0], shown, strict=True):
            data = [frame.loc[(labels == g) & completed, m].dropna().to_numpy(dtype=float)
                    for g in names]
            ax.boxplot(data, tick_labels=names, showmeans=True)
            values = np.concatenate(data) if data else np.zeros(0)
            if values.size and values.min() > 0 and values.max() > 100 * values.min():
                ax.set_yscale("log")            # controllers an order of magnitude apart
            ax.set_title(f"{m} (completed runs)")
            ax.tick_params(axis="x", rotation=30)
            ax.grid(alpha=0.3)
        fig.tight_layout()
        path = out / "key_metrics.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        made.append(path)
    fig, ax = plt.subplots(figsize=(max(4.0, 1.2 * len(rates)), 3.6))
    x = np.arange(len(rates))
    p = np.array([k / n if n else 0.0 for _, k, n in rates])
    lo_hi = np.array([wilson(k, n) for _, k, n in rates]).reshape(-1, 2)
    ax.bar(x, p, color="tab:blue", alpha=0.7)
    yerr = np.maximum(0.0, [p - lo_hi[:, 0], lo_hi[:, 1] - p])   # round-off at 0 and 1
    ax.errorbar(x, p, yerr=yerr, fmt="none", color="k", capsize=4)
    ax.set_xticks(x, [g for g, _, _ in rates], rotation=30)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("pass rate (95 % Wilson interval)")
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    path = out / "pass_rate.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    made.append(path)
    return made


def report_markdown(frame: pd.DataFrame, camp: Campaign, out: Path,
                    timing: Mapping[str, Any] | None = None, plots: bool = True,
                    worst: int = 3) -> str:
    """The campaign's ``report.md`` (and its ``plots/`` when ``plots``)."""
    lines = [f"# Campaign {camp.id}" + (f": {camp.title}" if camp.title else ""), ""]
    n = len(frame)
    lines.append(f"{n} of {camp.n_runs} runs; scenarios "
                 f"{', '.join(Path(s).stem for s in camp.scenarios)}; controllers "
                 f"{', '.join(camp.controllers)}; {camp.draws} draws from seed {camp.seed}; "
                 f"record: {camp.record}.")
    if camp.criteria:
        lines.append("Pass: the run completed and " + "; ".join(
            f"`{c.describe()}`" for c in camp.criteria) + ".")
    if timing:
        lines.append(f"Ran on {timing.get('machine', platform.platform())}: "
                     f"{timing.get('workers', '?')} Dask workers, wall time "
                     f"{timing.get('wall_s', 0.0):.0f} s "
                     f"({timing.get('runs_per_hour', 0.0):.0f} runs per hour).")
    lines.append("")
    if frame.empty:
        return "\n".join([*lines, "No run has finished yet.", ""])
    keys = _groups(frame, camp)
    labels = _label(frame, keys, camp)
    metrics = [m for m in key_metrics(camp) if m in frame.columns]
    rates = _pass_rates(frame, keys, labels, lines)
    _distributions(frame, labels, metrics, lines)
    if plots:
        made = _plots(frame, labels, metrics, rates, out / "plots")
        lines += [f"![{p.stem}](plots/{p.name})" for p in made] + [""]
    _worst_runs(frame, camp, labels, metrics, worst, lines)
    _sensitivity(frame, labels, metrics, lines)
    bad = frame[frame["status"] != "completed"]
    if len(bad):
        lines += ["## Runs that did not complete", "", "| run | status | reason |",
                  "|---|---|---|"]
        lines += [f"| {r['run']} | {r['status']} | {str(r['reason'])[:120]} |"
                  for r in bad.to_dict("records")]
        lines.append("")
    return "\n".join(lines)


def _pass_rates(frame: pd.DataFrame, keys: list[str], labels: pd.Series, lines: list[str]
                ) -> list[tuple[str, int, int]]:
    """The pass-rate table into ``lines``; ``(group, passed, runs)`` of each group."""
    lines += ["## Pass rate", "",
              f"| {' / '.join(keys)} | runs | completed | passed | pass rate | 95 % CI |",
              "|---|---:|---:|---:|---:|---|"]
    rates = []
    for g in dict.fromkeys(labels):
        sub = frame[labels == g]
        k, size = int(sub["pass"].sum()), len(sub)
        lo, hi = wilson(k, size)
        completed = int((sub["status"] == "completed").sum())
        rates.append((g, k, size))
        lines.append(f"| {g} | {size} | {completed} | {k} | {100 * k / size:.1f} % | "
                     f"[{100 * lo:.1f}, {100 * hi:.1f}] % |")
    lines.append("")
    return rates


def _distributions(frame: pd.DataFrame, labels: pd.Series, metrics: list[str],
                   lines: list[str]) -> None:
    """The key metrics' medians and 5 %-95 % ranges per group, into ``lines``."""
    lines += ["## Key metrics", "", "Median [5 %, 95 %] over the completed runs.", "",
              "| metric | " + " | ".join(dict.fromkeys(labels)) + " |",
              "|---|" + "---|" * len(dict.fromkeys(labels))]
    for m in metrics:
        if not pd.api.types.is_numeric_dtype(frame[m]):
            continue
        cells = []
        for g in dict.fromkeys(labels):
            v = frame.loc[(labels == g) & (frame["status"] == "completed"), m].dropna()
            v = v.to_numpy(dtype=float)
            cells.append("-" if v.size == 0 else
                         f"{_num(np.median(v))} [{_num(np.quantile(v, 0.05))}, "
                         f"{_num(np.quantile(v, 0.95))}]")
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    lines.append("")


def _worst_runs(frame: pd.DataFrame, camp: Campaign, labels: pd.Series, metrics: list[str],
                worst: int, lines: list[str]) -> None:
    """Per group the ``worst`` runs farthest from passing, with their commands."""
    lines += ["## Worst runs", "",
              "Per group, the runs farthest from passing (a run that did not complete first); "
              "each line's command reproduces the run bit for bit.", ""]
    scored = frame.assign(_bad=[badness(r, camp) for r in frame.to_dict("records")])
    shown = metrics[:3]
    lines += ["| run | status | pass | " + " | ".join(shown) + " | command |",
              "|---|---|---|" + "---:|" * len(shown) + "---|"]
    for g in dict.fromkeys(labels):
        sub = scored[labels == g].sort_values(["_bad", "index"], ascending=[False, True],
                                              kind="stable").head(worst)
        for r in sub.to_dict("records"):
            status = r["status"] + (f" ({r['reason'][:60]})" if r["status"] != "completed"
                                    and r.get("reason") else "")
            vals = " | ".join(_num(r.get(m)) for m in shown)
            lines.append(f"| {r['run']} | {status} | {'yes' if r['pass'] else 'no'} | {vals} "
                         f"| `{r['command']}` |")
    lines.append("")


def _sensitivity(frame: pd.DataFrame, labels: pd.Series, metrics: list[str],
                 lines: list[str]) -> None:
    """Spearman's rho of each drawn parameter against each key metric, per group."""
    params = sensitivity_parameters(frame)
    lines += ["## Sensitivity", ""]
    if not params:
        lines += ["No drawn parameter varies across the runs.", ""]
        return
    lines += ["Spearman's rank correlation between each drawn parameter and each key "
              "metric over the completed runs of a group (|rho| > 2 / sqrt(n) is marked "
              "*: about the 5 % level); rows by the largest |rho|.", ""]
    num = [m for m in metrics if pd.api.types.is_numeric_dtype(frame[m])]
    for g in dict.fromkeys(labels):
        sub = frame[(labels == g) & (frame["status"] == "completed")]
        if len(sub) < MIN_SENSITIVITY_RUNS:
            lines += [f"### {g}: {len(sub)} completed runs, too few for a rank "
                      f"correlation (at least {MIN_SENSITIVITY_RUNS})", ""]
            continue
        table = []
        for p in params:
            cells, top = [], 0.0
            for m in num:
                rho, count = spearman(sub[p].to_numpy(dtype=float),
                                      sub[m].to_numpy(dtype=float))
                if rho is None:
                    cells.append("-")
                    continue
                mark = "*" if abs(rho) > 2 / math.sqrt(count) else ""
                cells.append(f"{rho:+.2f}{mark}")
                top = max(top, abs(rho))
            table.append((top, p, cells))
        table.sort(key=lambda t: (-t[0], t[1]))
        lines += [f"### {g} ({len(sub)} completed runs)", "",
                  "| parameter | " + " | ".join(num) + " |",
                  "|---|" + "---:|" * len(num)]
        lines += [f"| {p} | " + " | ".join(c) + " |" for _, p, c in table]
        lines.append("")


def summary_table(frame: pd.DataFrame, camp: Campaign) -> str:
    """A short markdown table per group: runs, pass rate with its CI, key medians."""
    keys = _groups(frame, camp)
    labels = _label(frame, keys, camp)
    metrics = [m for m in key_metrics(camp)[:3] if m in frame.columns]
    lines = [f"| {' / '.join(keys)} | runs | pass rate [95 % CI] | "
             + " | ".join(f"median {m}" for m in metrics) + " |",
             "|---|---:|---|" + "---:|" * len(metrics)]
    for g in dict.fromkeys(labels):
        sub = frame[labels == g]
        k, size = int(sub["pass"].sum()), len(sub)
        lo, hi = wilson(k, size)
        done = sub[sub["status"] == "completed"]
        meds = [_num(float(np.median(done[c].dropna()))) if done[c].notna().any() else "-"
                for c in metrics]
        lines.append(f"| {g} | {size} | {100 * k / size:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}] | "
                     + " | ".join(meds) + " |")
    return "\n".join(lines)
