"""Benchmark: the simulator as the vehicle's driver at the real rate (scenario III, GSTA).

``eely launch III --controller gsta --realtime --duration 60``: the simulator steps on the
wall clock at 500 Hz with the newest command it has, the other nodes on wall time (the
controller answering each state at once). Prints, measured in one run on this machine:

* the share of steps answered within the step (2 ms; target >= 99 % with the loop nodes at
  SCHED_FIFO), the latency quantiles p50 / p90 / p99 / p99.9 / max [ms] from a state's
  stamp to the arrival of its command, the steps held (the answer late) and unanswered, the
  driver's own lateness (p99) and the scheduling obtained;
* how close the run stays to the lockstep run of the same scenario (in-process, the same
  as the lockstep graph bit for bit): head position and attitude AME (transition, settled)
  and RMSE, sigma's minimum, its time and the supervisor's switches, side by side.

Run: ``python bench/realtime.py [--duration S] [--rt-priority N]`` (default 60 s, 10).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from eely_bringup.analysis import realtime_line
from eely_bringup.launcher import LaunchOptions, launch
from eely_bringup.runner import run_to_directory, sim_objects
from eely_model.jit import check_kernel_cache
from eely_msgs_py.bag import read_run_info


def _row(name: str, a: float | None, b: float | None, unit: str) -> str:
    if a is None or b is None:
        return f"  {name:<28} {a!s:>12} {b!s:>12}"
    return f"  {name:<28} {a:>12.6g} {b:>12.6g}  diff {a - b:+.3g} {unit}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--rt-priority", type=int, default=10)
    args = ap.parse_args()
    check_kernel_cache()
    over = {"duration": args.duration}
    with tempfile.TemporaryDirectory() as tmp:
        rt_dir, ls_dir = Path(tmp) / "realtime", Path(tmp) / "lockstep"
        rt = launch(LaunchOptions("III", "gsta", rt_dir, over, realtime=True, plots=False,
                                  rt_priority=args.rt_priority))
        info = read_run_info(rt_dir / "bag")
        run_to_directory(sim_objects("III", "gsta", over), ls_dir, plots=False)
        ls = json.loads((ls_dir / "metrics.json").read_text())
    timing = rt["realtime"]
    print(f"scenario III / gsta, {args.duration:g} s, realtime driver at "
          f"{1e3 / timing['step_ms']:g} Hz; scheduling: {info.get('scheduling')}")
    print(realtime_line(timing))
    lat = timing["latency_ms"]
    print("latency [ms]: " + ", ".join(f"{k} {v:.3f}" for k, v in lat.items() if v is not None)
          + f"; driver late p99 {timing['tick_delay_ms']['p99']:.3f} ms")
    frac = timing["within_step_fraction"]
    print(f"target: >= 99 % of steps answered within the step: "
          f"{'met' if frac is not None and frac >= 0.99 else 'NOT met'}")
    print("realtime against lockstep:                 realtime     lockstep")
    for window in ("transition", "settled"):
        for comp in ("x", "y", "z", "roll", "pitch", "yaw"):
            unit = "m" if comp in "xyz" else "deg"
            print(_row(f"AME {window} {comp}", rt["ame"][window][comp],
                       ls["ame"][window][comp], unit))
    for comp in ("x", "y", "z", "roll", "pitch", "yaw"):
        print(_row(f"RMSE {comp}", rt["rmse"][comp], ls["rmse"][comp],
                   "m" if comp in "xyz" else "deg"))
    for key in ("min", "min_t", "mode2_fraction", "mode_switches"):
        print(_row(f"sigma {key}", rt["sigma"][key], ls["sigma"][key], ""))


if __name__ == "__main__":
    main()
