"""Benchmark: the first ``eely sim`` after an install (cold numba cache), and a warm one.

For each source tree given (default: this checkout), the suite's packages are copied to a
fresh folder (no numba cache) and ``eely sim I.I --controller gsta --duration 1 --no-plots``
runs there twice: cold (every kernel compiled) and warm (loaded from the cache), each in a
new process with this interpreter. With two trees the runs alternate (A cold, B cold, A
warm, B warm, for ``--rounds`` rounds) and the ratios of the same round are printed, so that
the machine's drift cancels.

Also prints where the cold run's compile goes: the top-level kernels compiled and their
seconds (numba's compile events).

Run: ``python bench/cold_start.py [TREE ...] [--rounds N] [--scenario I.I] [--law gsta]``
(a TREE is a folder holding the ``eely_*`` packages, e.g. a ``git worktree`` of another
commit).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PROFILE = r"""
import json, sys, time
from numba.core import event as ev

class Timer(ev.Listener):
    def __init__(self):
        self.depth = 0
        self.rows = []
        self.stack = []

    def on_start(self, event):
        self.stack.append(time.perf_counter())

    def on_end(self, event):
        t0 = self.stack.pop()
        if not self.stack:
            d = event.data["dispatcher"].py_func
            self.rows.append((f"{d.__module__}.{d.__qualname__}", time.perf_counter() - t0))

timer = Timer()
ev.register("numba:compile", timer)
from eely_bringup.cli import main
status = main(sys.argv[2:])
json.dump({"status": status, "kernels": timer.rows}, open(sys.argv[1], "w"))
"""


def _tree_copy(tree: Path, into: Path) -> Path:
    """The ``eely_*`` packages of ``tree`` copied into ``into`` (no caches)."""
    for pkg in sorted(tree.glob("eely_*")):
        if (pkg / "__init__.py").is_file():
            shutil.copytree(pkg, into / pkg.name,
                            ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    return into


def _run(tree: Path, out: Path, args: list[str]) -> tuple[float, dict]:
    env = dict(os.environ, PYTHONPATH=str(tree), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    report = out.with_suffix(".json")
    t0 = time.perf_counter()
    got = subprocess.run([sys.executable, "-c", PROFILE, str(report), "sim", *args,
                          "--out", str(out), "--no-plots"], env=env, capture_output=True,
                         text=True, check=False, cwd=tree)
    wall = time.perf_counter() - t0
    if got.returncode != 0 or not report.exists():
        raise SystemExit(f"{tree}: eely sim failed:\n{got.stderr[-3000:]}")
    return wall, json.loads(report.read_text())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trees", nargs="*", type=Path, default=[ROOT],
                        help="folders holding the eely_* packages (default: this checkout)")
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--scenario", default="I.I")
    parser.add_argument("--law", default="gsta")
    args = parser.parse_args()
    sim = [args.scenario, "--controller", args.law, "--duration", "1"]
    work = Path(tempfile.mkdtemp(prefix="eely-cold-"))
    try:
        print(f"eely sim {' '.join(sim)} --no-plots, {len(args.trees)} tree(s), "
              f"{args.rounds} round(s), alternating")
        for r in range(args.rounds):
            copies = []
            for i, tree in enumerate(args.trees):
                copies.append(_tree_copy(tree.resolve(), work / f"r{r}-t{i}"))
            cold, warm, kernels = [], [], []
            for i, copy in enumerate(copies):
                wall, rep = _run(copy, work / f"r{r}-t{i}-cold", sim)
                cold.append(wall)
                kernels.append(rep["kernels"])
            for i, copy in enumerate(copies):
                warm.append(_run(copy, work / f"r{r}-t{i}-warm", sim)[0])
            for i, tree in enumerate(args.trees):
                ratio = "" if i == 0 else (f"   cold ratio to the first tree "
                                           f"{cold[i] / cold[0]:.3f}, warm "
                                           f"{warm[i] / warm[0]:.3f}")
                print(f"round {r + 1} {tree}: cold {cold[i]:.1f} s, warm {warm[i]:.1f} s"
                      f"{ratio}")
        for i, tree in enumerate(args.trees):
            top = sorted(kernels[i], key=lambda row: -row[1])[:8]
            print(f"{tree}, the last cold run's compile: {sum(t for _, t in kernels[i]):.1f} s "
                  "in top-level kernels; the largest:")
            for name, t in top:
                print(f"    {t:6.1f} s  {name}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
