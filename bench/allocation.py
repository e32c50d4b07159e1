"""Benchmark: the allocation options on scenario III.

Prints, measured in one run on this machine:

* per-step time of the allocation alone (``Allocator.allocate``, timed around each call
  during a closed-loop run of III with GSTA) for the study's DLS, the adaptive damping and
  the constrained allocation: median, p99 and max in microseconds, and how many steps ran
  the QP (targets for ``constrained``: median <= 30 us, p99 <= 100 us);
* the same on a run asked beyond the actuator limits (the head's set-point far away, one
  thruster failed), where the QP runs on many steps;
* the in-process real-time factor of III GSTA (no bag) with each option and with the
  smooth activation, against the study's in alternating runs of the same minutes; target:
  the constrained allocation costs at most 15 %.

Run: ``python bench/allocation.py [--duration S] [--pairs N]`` (default 60 s runs, 3 pairs).
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import numpy as np

from eely_bringup.runner import build_run, real_time_factor, simulate
from eely_model.jit import check_kernel_cache
from eely_model.scenario import load_scenario
from eely_osf_controller import load_gains
from eely_osf_controller.allocation import STATUS_NAMES

VARIANTS: dict[str, dict[str, Any]] = {
    "dls (fixed, the study)": {},
    "dls (adaptive)": {"allocation.damping": "adaptive"},
    "constrained (adaptive)": {"allocation.method": "constrained"},
    "constrained (fixed)": {"allocation.method": "constrained", "allocation.damping": "fixed"},
    "smooth activation": {"tasks.0.set_based.activation": "smooth"},
}
HARD = {"tasks.1.setpoints": [{"t": 0.5, "value": [4.0, 4.0, 4.0, 60.0, 40.0, 90.0]}],
        "allocation.failed": ["thruster1"]}
"""A request far beyond the limits: the priorities scale the head's torque on many steps."""


def timed_run(overrides: dict[str, Any], duration: float) -> tuple[float, np.ndarray, dict]:
    """RTF of a run and the wall time [us] of each allocation, with the status counts."""
    sc = load_scenario("III", {"duration": duration, **overrides})
    objs = build_run(sc, "gsta", load_gains())
    alloc = objs.controller.allocator
    inner = alloc.allocate
    times: list[float] = []
    counts: dict[str, int] = {}

    def allocate(*args: Any, **kw: Any) -> Any:
        t0 = time.perf_counter()
        res = inner(*args, **kw)
        times.append(time.perf_counter() - t0)
        name = STATUS_NAMES[res.status]
        counts[name] = counts.get(name, 0) + 1
        return res

    alloc.allocate = allocate                              # type: ignore[method-assign]
    result = simulate(objs, None)
    return real_time_factor(result, sc.step), np.array(times) * 1e6, counts


def main() -> None:
    check_kernel_cache()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0, help="simulated seconds")
    parser.add_argument("--pairs", type=int, default=3, help="alternating rounds")
    args = parser.parse_args()
    for over in VARIANTS.values():                          # load every kernel once
        timed_run({**over, **HARD} if "allocation.method" in over else over, 1.0)
    rtf: dict[str, list[float]] = {k: [] for k in VARIANTS}
    alloc_us: dict[str, list[np.ndarray]] = {k: [] for k in VARIANTS}
    counts: dict[str, dict[str, int]] = {}
    for _ in range(args.pairs):                             # alternate the variants
        for name, over in VARIANTS.items():
            r, us, c = timed_run(over, args.duration)
            rtf[name].append(r)
            alloc_us[name].append(us)
            counts[name] = c
    print(f"III GSTA, {args.duration:g} s runs, {args.pairs} alternating rounds")
    print(f"{'variant':28s} {'RTF':>6s} {'vs study':>9s} {'alloc median':>13s} "
          f"{'p99':>7s} {'max':>7s}  steps by status")
    base = statistics.median(rtf["dls (fixed, the study)"])
    for name in VARIANTS:
        us = np.concatenate(alloc_us[name])
        med = statistics.median(rtf[name])
        if us.size == 0:      # the compiled step allocates inside its kernel: not timed apart
            print(f"{name:28s} {med:6.2f} {med / base - 1:+8.1%} {'(compiled step)':>13s}")
            continue
        print(f"{name:28s} {med:6.2f} {med / base - 1:+8.1%} {np.median(us):10.1f} us "
              f"{np.percentile(us, 99):6.1f} {us.max():7.1f}  {counts[name]}")
    print("\nasked beyond the limits (head set-point (4, 4, 4) m, (60, 40, 90) deg at 0.5 s, "
          "thruster1 failed; 10 s):")
    for name in ("constrained (adaptive)", "constrained (fixed)"):
        _, us, c = timed_run({**VARIANTS[name], **HARD}, 10.0)
        print(f"{name:28s} alloc median {np.median(us):6.1f} us, p99 "
              f"{np.percentile(us, 99):6.1f} us, max {us.max():7.1f} us  {c}")


if __name__ == "__main__":
    main()
