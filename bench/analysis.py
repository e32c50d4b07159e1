"""Benchmark: cost of a run's analysis per recorded step, from its bag and from memory.

What ``eely report`` (metrics and report from the bag; ``--plots`` adds the figures) costs
per recorded step, on a run of scenario IV (a world: every topic, ground truth included)
simulated once at the start; and what a ``record: metrics`` run's accumulation as it runs
costs beyond the closed loop alone (a run recording nothing), against recording the
messages into memory. Figures: the fastest of ``--repeat`` [ms per step].

To compare two commits, run this file from each tree in turn, alternating, in the same
minutes (``PYTHONPATH=TREE python bench/analysis.py``: it uses only the public API).

Run: ``python bench/analysis.py [--duration S] [--repeat N] [--plots]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from eely_bringup.analysis import PLOT_ROWS, analyse_run, write_analysis
from eely_bringup.run_records import RunRecords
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
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            analyse_run(run, plots=args.plots)
            times.append(time.perf_counter() - t0)
        print(f"  {'from its bag (eely report)':36s} {min(times) / steps * 1e3:6.3f} ms per "
              f"step  (runs: {', '.join(f'{t:.2f}' for t in times)} s)")
        cost: dict[str, list[float]] = {"none": [], "records": [], "messages": []}
        for _ in range(args.repeat):                 # alternating, each a fresh run
            for kind in cost:
                objs = build_run(load_scenario("IV", {"duration": args.duration}), "gsta",
                                 load_gains())
                info = run_info(objs, steps, 1)
                kernel = objs.plant.model.kernel
                sink = {"none": None, "messages": MemoryBag(run_topics(objs.scenario)),
                        "records": RunRecords(objs.messages, run_topics(objs.scenario), info,
                                              kernel.axes, kernel.lengths,
                                              PLOT_ROWS if args.plots else 0)}[kind]
                out = Path(tmp) / kind
                out.mkdir(exist_ok=True)
                t0 = time.perf_counter()
                result = simulate(objs, sink)
                if isinstance(sink, RunRecords):
                    write_analysis(out, *sink.result({**result.info, "status": result.status,
                                                      "reason": result.reason}), args.plots)
                cost[kind].append(time.perf_counter() - t0)
        loop = min(cost["none"])
        for kind, name in (("records", "as the run goes (record: metrics)"),
                           ("messages", "recording its messages (no analysis)")):
            extra = min(cost[kind]) - loop
            print(f"  {name:36s} {extra / steps * 1e3:6.3f} ms per step beyond the loop "
                  f"alone ({extra / loop:.1%} of its {loop:.2f} s)")


if __name__ == "__main__":
    main()
