"""Benchmark: cost of a run's analysis per recorded step, from its bag and from memory.

What ``eely report`` (metrics and report from the bag; ``--plots`` adds the figures) and
a campaign's ``record: metrics`` run (the same from the run's messages kept in memory) cost
per recorded step, on a run of scenario IV (a world: every topic, ground truth included)
simulated once at the start. Figures: the fastest of ``--repeat`` analyses [ms per step].

To compare two commits, run this file from each tree in turn, alternating, in the same
minutes (``PYTHONPATH=TREE python bench/analysis.py``: it uses only the public API).

Run: ``python bench/analysis.py [--duration S] [--repeat N] [--plots]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from eely_bringup.analysis import analyse_run
from eely_bringup.runner import build_run, run_info, run_topics, simulate
from eely_model.jit import check_kernel_cache
from eely_model.scenario import load_scenario
from eely_msgs_py.bag import BagWriter, MemoryBag
from eely_osf_controller import load_gains


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds")
    parser.add_argument("--repeat", type=int, default=3, help="analyses of each kind")
    parser.add_argument("--plots", action="store_true", help="with the figures")
    args = parser.parse_args()
    check_kernel_cache()
    objs = build_run(load_scenario("IV", {"duration": args.duration}), "gsta", load_gains())
    mem = MemoryBag(run_topics(objs.scenario))
    mem.add_run_info(run_info(objs, objs.scenario.steps, 1))
    result = simulate(objs, mem)
    mem.add_run_info({**result.info, "status": result.status, "reason": result.reason,
                      "wall_s": 1.0})
    steps = objs.scenario.steps
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "IV"
        with BagWriter(run / "bag", run_topics(objs.scenario)) as writer:
            writer.add_run_info(mem.info)
            for topic, stamp, data in mem.messages():
                writer.write(topic, stamp, data)
        print(f"analysis of {args.duration:g} s of IV with GSTA ({steps} steps, "
              f"{len(mem)} messages), {'with' if args.plots else 'without'} figures:")
        for name, bag in (("from its bag (eely report)", None),
                          ("from memory (record: metrics)", mem)):
            times = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                analyse_run(run, plots=args.plots, bag=bag)
                times.append(time.perf_counter() - t0)
            best = min(times)
            print(f"  {name:32s} {best / steps * 1e3:6.3f} ms per step  (runs: "
                  f"{', '.join(f'{t:.2f}' for t in times)} s)")


if __name__ == "__main__":
    main()
