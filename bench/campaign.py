"""Campaign throughput on Dask: runs per hour with 1 and 2 workers, and per-run overhead.

    python bench/campaign.py [--runs 12] [--duration 10] [--pairs 2]

Runs the shipped ``IV-robustness`` campaign cut to ``--runs`` runs of ``--duration`` s
(GSTA, STA and PID on the same draws) on a LocalCluster of 1, then 2 workers, alternating
``--pairs`` times in this one process, each session in a fresh directory. Prints per
session the runs per hour (first submission to last result; the cluster's start and
warm-up are printed apart) and, per run, where the time goes:

- ``sim``: the simulation loop (``metrics.json``'s ``wall_s``, recording included);
- ``build``: the scenario, the world's draws and the run objects;
- ``analysis``: the metrics from the run's messages (in memory), ``metrics.json``,
  ``report.md``, the row;
- ``overhead``: what the campaign adds per run beyond the run itself: ``runs_wall x
  workers / runs - task time`` (Dask's dispatch, transfer of the row, the directory rename,
  the client's bookkeeping);
- ``beyond sim``: ``runs_wall x workers / runs - sim``, every cost that is not the loop.

Targets (issue 12): 2 workers >= 1.7x the runs per hour of 1 on a 2-core machine; the
per-run overhead <= 1 s.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
from pathlib import Path

from eely_bringup.campaign import load_campaign
from eely_bringup.campaign_exec import execute


def session(workers: int, runs: int, duration: float, root: Path, i: int) -> dict[str, float]:
    draws = -(-runs // 3)
    camp = load_campaign("IV-robustness", {"draws": draws, "duration": duration})
    out = root / f"s{i}-w{workers}"
    res = execute(camp, out, workers=workers)
    rows = res.rows[:]
    n = len(rows)
    task = statistics.fmean(r["task_wall_s"] for r in rows)
    sim = statistics.fmean(r["sim_wall_s"] or 0.0 for r in rows)
    per_run = res.runs_wall_s * workers / n
    return {"workers": workers, "runs": n, "startup_s": res.startup_s,
            "runs_wall_s": res.runs_wall_s, "runs_per_hour": n / res.runs_wall_s * 3600,
            "sim": sim, "build": statistics.fmean(r["build_s"] for r in rows),
            "analysis": statistics.fmean(r["analysis_s"] for r in rows),
            "overhead": per_run - task, "beyond_sim": per_run - sim}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=12)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--pairs", type=int, default=2)
    args = ap.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for p in range(args.pairs):
            for workers in (1, 2):
                r = session(workers, args.runs, args.duration, Path(tmp), 2 * p + workers)
                results.append(r)
                print(f"pair {p + 1}, {workers} worker(s): {r['runs']} runs in "
                      f"{r['runs_wall_s']:.1f} s ({r['runs_per_hour']:.0f} runs/h; start "
                      f"and warm-up {r['startup_s']:.1f} s)", flush=True)
    print(f"\nIV-robustness, {args.runs}-run sessions of {args.duration:g} s runs "
          f"({os.cpu_count()} cores), alternating 1 and 2 workers {args.pairs} times")
    print(f"{'workers':>7} {'runs/h':>8} {'sim':>7} {'build':>7} {'analysis':>9} "
          f"{'overhead':>9} {'beyond sim':>11}   (seconds per run)")
    for w in (1, 2):
        rs = [r for r in results if r["workers"] == w]
        m = {k: statistics.fmean(r[k] for r in rs) for k in rs[0]}
        print(f"{w:>7} {m['runs_per_hour']:>8.0f} {m['sim']:>7.2f} {m['build']:>7.2f} "
              f"{m['analysis']:>9.2f} {m['overhead']:>9.3f} {m['beyond_sim']:>11.2f}")
    one = statistics.fmean(r["runs_per_hour"] for r in results if r["workers"] == 1)
    two = statistics.fmean(r["runs_per_hour"] for r in results if r["workers"] == 2)
    worst = max(r["overhead"] for r in results)
    print(f"\n2 workers / 1 worker: {two / one:.2f}x (target >= 1.7)")
    print(f"per-run overhead of the campaign: mean "
          f"{statistics.fmean(r['overhead'] for r in results):.3f} s, worst session "
          f"{worst:.3f} s (target <= 1 s)")
    return 0 if two / one >= 1.7 and worst <= 1.0 else 1


if __name__ == "__main__":
    sys.exit(main())
