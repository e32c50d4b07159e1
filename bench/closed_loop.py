"""Benchmark: real-time factor of the in-process closed loop (scenario III, GSTA).

Prints, measured in one run on this machine:

* the real-time factor (simulated s per wall s) without writing a bag (target >= 10) and
  with every topic recorded at every step (target >= 5);
* the time share of plant, controller (model evaluation included), supervisor, reference
  and recording, in microseconds per step;
* the resident memory during the recorded run at a quarter, half and the end of it (the
  bag is streamed: memory must not grow with run length).

Run: ``python bench/closed_loop.py [--duration S]`` (default: the full 250 s).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

from eely_bringup.runner import PARTS, build_run, real_time_factor, simulate
from eely_model.jit import check_kernel_cache
from eely_model.scenario import load_scenario
from eely_msgs_py.bag import BagWriter
from eely_osf_controller import load_gains


def _rss_mib() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def main() -> None:
    check_kernel_cache()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=None, help="simulated seconds")
    args = parser.parse_args()
    over = {} if args.duration is None else {"duration": args.duration}
    scenario = load_scenario("III", over)
    gains = load_gains()
    warm = build_run(load_scenario("III", {"duration": 2.0}), "gsta", gains)
    simulate(warm, None)                                   # load every kernel once
    tmp = Path(tempfile.mkdtemp(prefix="eely-bench-"))
    try:
        rows = []
        rss: list[tuple[float, float]] = []
        for label, record in (("no bag", False), ("bag, every step", True)):
            objs = build_run(scenario, "gsta", gains)
            bag = BagWriter(tmp / label.replace(" ", "_").replace(",", "")) if record else None

            marks = [0.1, 0.25, 0.5, 0.75, 1.0]

            def progress(done: int, total: int, record: bool = record,
                         marks: list[float] = marks) -> None:
                if record and marks and done >= marks[0] * total:
                    marks.pop(0)
                    rss.append((done * scenario.step, _rss_mib()))

            result = simulate(objs, bag, progress=progress)
            if bag is not None:
                bag.close()
            rows.append((label, result))
        h = scenario.step
        print(f"scenario III, GSTA, {scenario.duration:g} s simulated ({scenario.steps} steps)")
        for label, r in rows:
            rtf = real_time_factor(r, h)
            target = 5.0 if "bag" in label and label != "no bag" else 10.0
            print(f"  {label:18s} real-time factor {rtf:6.2f}   (target >= {target:g}), "
                  f"{r.wall_s / r.steps * 1e6:6.1f} us/step")
        print("  time per step [us]: " + "  ".join(
            f"{part} {rows[0][1].shares[part] / rows[0][1].steps * 1e6:.1f}"
            f"/{rows[1][1].shares[part] / rows[1][1].steps * 1e6:.1f}" for part in PARTS)
              + "   (no bag / bag)")
        print("  resident memory while recording: " + ", ".join(
            f"t = {t:.0f} s: {m:.1f} MiB" for t, m in rss))
        size = sum(f.stat().st_size for f in tmp.rglob("*.mcap")) / 2 ** 20
        print(f"  bag size {size:.1f} MiB")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
