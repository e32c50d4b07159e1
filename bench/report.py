"""``eely report`` of a long run's bag: wall time and peak memory, against another tree.

    python bench/report.py RUN_DIR [--compare TREE] [--pairs 2] [--plots] [--warm-up RUN]

Analyses ``RUN_DIR``'s bag (for the target: a one-hour run, e.g. ``eely sim III --controller
gsta --duration 3600 --no-plots --out RUN_DIR``) with ``eely report`` in a fresh process,
with this tree's suite and, with ``--compare``, another checkout's (an older commit),
alternating ``--pairs`` times in the same minutes; each report writes into its own copy of
the run directory (the bag linked, not copied). Prints each report's wall time and peak RSS
(VmHWM), then the medians and the ratio. ``--plots``: with the figures and the animation
(default: metrics and report only, ``--no-plots``). ``--warm-up RUN``: each tree reports a
short run first, untimed (its kernels compiled or loaded before the timed reports).

Targets: at least 3x faster than the older tree, peak RSS under 0.5 GiB.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent
MIB = 1024.0 * 1024.0


def report(tree: Path, run: Path, work: Path, plots: bool) -> tuple[float, float]:
    """Wall time [s] and peak RSS [MiB] of ``eely report`` on ``run`` with ``tree``'s suite."""
    work.mkdir(parents=True)
    (work / "bag").symlink_to(run / "bag")
    env = {**os.environ, "PYTHONPATH": str(tree), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    code = ("import resource, sys\nfrom eely_bringup.cli import main\nrc = main()\n"
            "print('peak', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\nsys.exit(rc)")
    args = ["report", str(work)] + ([] if plots else ["--no-plots"])
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code, *args], cwd=work, env=env,
                         capture_output=True, text=True, check=True).stdout
    wall = time.perf_counter() - t0
    peak = next(int(line.split()[1]) for line in out.splitlines() if line.startswith("peak"))
    return wall, peak / 1024.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a run directory with a bag")
    ap.add_argument("--compare", type=Path, default=None, help="another checkout of the suite")
    ap.add_argument("--pairs", type=int, default=2)
    ap.add_argument("--plots", action="store_true")
    ap.add_argument("--warm-up", type=Path, default=None, help="a short run, reported first")
    args = ap.parse_args()
    trees = [("this", HERE)] + ([("compare", args.compare.resolve())] if args.compare else [])
    got: dict[str, list[tuple[float, float]]] = {name: [] for name, _ in trees}
    with tempfile.TemporaryDirectory() as tmp:
        if args.warm_up is not None:
            for name, tree in trees:
                report(tree, args.warm_up.resolve(), Path(tmp) / f"warm-{name}", args.plots)
        for p in range(args.pairs):
            for name, tree in trees:
                wall, peak = report(tree, args.run.resolve(), Path(tmp) / f"{name}{p}",
                                    args.plots)
                got[name].append((wall, peak))
                print(f"pair {p + 1}, {name} tree: {wall:.1f} s, peak RSS {peak:.0f} MiB",
                      flush=True)
    med = {name: statistics.median(w for w, _ in v) for name, v in got.items()}
    peak = {name: max(m for _, m in v) for name, v in got.items()}
    plots = "with figures" if args.plots else "no figures"
    print(f"\neely report {args.run} ({plots}), {args.pairs} alternations")
    for name, _ in trees:
        print(f"{name:>8} tree: median {med[name]:.1f} s, peak RSS {peak[name]:.0f} MiB")
    ok = peak["this"] < 512
    if args.compare:
        ratio = med["compare"] / med["this"]
        print(f"this tree is {ratio:.2f}x faster (target >= 3); peak RSS target < 512 MiB")
        ok = ok and ratio >= 3.0
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
