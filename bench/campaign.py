"""Campaign throughput and memory on Dask: runs per hour, what a run costs beyond its
simulation, and a worker's peak memory.

    python bench/campaign.py [--runs 12] [--duration 60] [--pairs 2] [--compare TREE]
                             [--rss-duration 250]

Throughput: the shipped ``IV-robustness`` campaign cut to ``--runs`` runs of ``--duration``
s (GSTA, STA and PID on the same draws; 60 s, the shipped campaign's runs), each session
in a fresh directory and a fresh process, after an untimed session per tree (its kernels
compiled or loaded). Without ``--compare``: sessions of 1 and 2 workers, alternating
``--pairs`` times. With ``--compare TREE`` (another checkout of the suite, e.g. an older
commit): sessions of 2 workers of this tree and of TREE, alternating ``--pairs`` times in
the same minutes (each session's processes import the suite from its own tree). Per run,
where the time goes:

- ``sim``: the simulation loop (``metrics.json``'s ``wall_s``: the closed loop and its
  recording);
- ``build``: the scenario, the world's draws and the run objects;
- ``analysis``: what the run does after its loop: its metrics (from its messages in
  memory, or accumulated as it ran), ``metrics.json``, ``report.md``, the row;
- ``overhead``: what the campaign adds per run beyond the run itself: ``runs_wall x
  workers / runs - task time`` (Dask's dispatch, transfer of the row, the directory rename,
  the client's bookkeeping);
- ``beyond sim``: ``runs_wall x workers / runs - sim``, every cost that is not the loop, and
  its share of ``sim``.

Memory (``--rss-duration`` S, 0: skipped): a one-worker campaign of one run of IV for S s
with GSTA, ``record: metrics``, for each tree; the resident memory of every process of the
session sampled every 0.2 s; the worker's peak (the largest process besides the client).

Targets: 2 workers >= 1.7x the runs per hour of 1 on a 2-core machine; the per-run
overhead <= 1 s; against an older tree: runs per hour >= 1.3x, beyond sim <= 10 % of sim,
the worker's peak during a 250 s IV run <= 300 MiB.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent
MIB = 1024.0 * 1024.0


def session(workers: int, runs: int, duration: float, out: Path) -> dict[str, float]:
    """One campaign session in this process (the suite on ``sys.path``)."""
    from eely_bringup.campaign import load_campaign
    from eely_bringup.campaign_exec import execute

    draws = -(-runs // 3)
    camp = load_campaign("IV-robustness", {"draws": draws, "duration": duration})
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


def rss_session(duration: float, out: Path) -> dict[str, float]:
    """A one-worker campaign of one IV run of ``duration`` s (GSTA, metrics only)."""
    from eely_bringup.campaign import load_campaign
    from eely_bringup.campaign_exec import execute

    camp = load_campaign("IV-robustness", {"draws": 1, "duration": duration,
                                           "controllers": ["gsta"]})
    res = execute(camp, out, workers=1)
    return {"runs": len(res.rows), "status": res.rows[0]["status"]}


def _tree_rss(pid: int) -> dict[int, int]:
    """RSS [bytes] of ``pid``'s descendants (not itself)."""
    import psutil

    try:
        kids = psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return {}
    got = {}
    for k in kids:
        try:
            got[k.pid] = k.memory_info().rss
        except psutil.NoSuchProcess:
            pass
    return got


def run_session(tree: Path, args: list[str], root: Path, sample: bool = False
                ) -> tuple[dict[str, float], float]:
    """This file's ``--session`` in a fresh process importing the suite from ``tree``.

    Returns its result and, with ``sample``, the peak RSS [MiB] of its descendants.
    """
    env = {**os.environ, "PYTHONPATH": str(tree), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    root.mkdir(parents=True, exist_ok=True)
    proc = subprocess.Popen([sys.executable, str(HERE / "bench" / "campaign.py"), *args,
                             "--out", str(root / "out")], cwd=root, env=env,
                            stdout=subprocess.PIPE, text=True)
    peak = [0]

    def watch() -> None:
        while proc.poll() is None:
            got = _tree_rss(proc.pid)
            if got:
                peak[0] = max(peak[0], max(got.values()))
            time.sleep(0.2)

    watcher = threading.Thread(target=watch, daemon=True)
    if sample:
        watcher.start()
    stdout, _ = proc.communicate()
    if proc.returncode:
        raise SystemExit(f"session in {tree} failed ({proc.returncode})")
    if sample:
        watcher.join()
    return json.loads(stdout.strip().splitlines()[-1]), peak[0] / MIB


def _table(results: list[dict[str, float]], key: str, label: str) -> None:
    print(f"{label:>10} {'runs/h':>8} {'sim':>7} {'build':>7} {'analysis':>9} "
          f"{'overhead':>9} {'beyond sim':>11} {'of sim':>7}   (seconds per run)")
    for value in dict.fromkeys(r[key] for r in results):
        rs = [r for r in results if r[key] == value]
        m = {k: statistics.fmean(float(r[k]) for r in rs) for k in rs[0] if k != "tree"}
        print(f"{str(value):>10} {m['runs_per_hour']:>8.0f} {m['sim']:>7.2f} {m['build']:>7.2f} "
              f"{m['analysis']:>9.2f} {m['overhead']:>9.3f} {m['beyond_sim']:>11.2f} "
              f"{m['beyond_sim'] / m['sim']:>6.0%}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=12)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--pairs", type=int, default=2)
    ap.add_argument("--compare", type=Path, default=None,
                    help="another checkout of the suite, alternated with this one")
    ap.add_argument("--rss-duration", type=float, default=250.0)
    ap.add_argument("--session", choices=("runs", "rss"), help=argparse.SUPPRESS)
    ap.add_argument("--workers", type=int, default=2, help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if args.session == "runs":
        print(json.dumps(session(args.workers, args.runs, args.duration, args.out)))
        return 0
    if args.session == "rss":
        print(json.dumps(rss_session(args.duration, args.out)))
        return 0
    trees = [("this", HERE)] + ([("compare", args.compare.resolve())] if args.compare else [])
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, tree in trees:                 # untimed: each tree's kernels compiled
            run_session(tree, ["--session", "runs", "--workers", "2", "--runs", "3",
                               "--duration", "0.1"], Path(tmp) / f"warm-{name}")
        for p in range(args.pairs):
            plan = ([(name, tree, 2) for name, tree in trees] if args.compare
                    else [("this", HERE, 1), ("this", HERE, 2)])
            for name, tree, workers in plan:
                r, _ = run_session(tree, ["--session", "runs", "--workers", str(workers),
                                          "--runs", str(args.runs), "--duration",
                                          str(args.duration)],
                                   Path(tmp) / f"s{len(results)}")
                r["tree"] = name
                results.append(r)
                print(f"pair {p + 1}, {name} tree, {workers} worker(s): {r['runs']} runs in "
                      f"{r['runs_wall_s']:.1f} s ({r['runs_per_hour']:.0f} runs/h; start "
                      f"and warm-up {r['startup_s']:.1f} s)", flush=True)
        peaks = {}
        if args.rss_duration > 0:
            for name, tree in trees:
                _, peak = run_session(tree, ["--session", "rss", "--duration",
                                             str(args.rss_duration)],
                                      Path(tmp) / f"rss-{name}", sample=True)
                peaks[name] = peak
                print(f"{name} tree: one IV run of {args.rss_duration:g} s (GSTA, record: "
                      f"metrics), worker peak RSS {peak:.0f} MiB", flush=True)
    print(f"\nIV-robustness, {args.runs}-run sessions of {args.duration:g} s runs "
          f"({os.cpu_count()} cores), {args.pairs} alternations")
    ok = True
    if not results:
        pass
    elif args.compare:
        _table(results, "tree", "tree")
        mean = {name: statistics.fmean(r["runs_per_hour"] for r in results
                                       if r["tree"] == name) for name, _ in trees}
        beyond = statistics.fmean(r["beyond_sim"] / r["sim"] for r in results
                                  if r["tree"] == "this")
        ratio = mean["this"] / mean["compare"]
        print(f"\nruns per hour, this tree / {args.compare}: {ratio:.2f}x (target >= 1.3)")
        print(f"beyond sim, this tree: {beyond:.1%} of sim (target <= 10 %)")
        ok = ratio >= 1.3 and beyond <= 0.10
    else:
        _table(results, "workers", "workers")
        one = statistics.fmean(r["runs_per_hour"] for r in results if r["workers"] == 1)
        two = statistics.fmean(r["runs_per_hour"] for r in results if r["workers"] == 2)
        worst = max(r["overhead"] for r in results)
        print(f"\n2 workers / 1 worker: {two / one:.2f}x (target >= 1.7)")
        print(f"per-run overhead of the campaign: mean "
              f"{statistics.fmean(r['overhead'] for r in results):.3f} s, worst session "
              f"{worst:.3f} s (target <= 1 s)")
        ok = two / one >= 1.7 and worst <= 1.0
    for name, peak in peaks.items():
        print(f"worker peak RSS, {name} tree, {args.rss_duration:g} s IV run: {peak:.0f} MiB "
              f"(target <= 300 MiB)")
        ok = ok and (name != "this" or peak <= 300)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
