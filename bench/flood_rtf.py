"""Benchmark: the node graph's real-time factor under a flood of malformed messages.

Prints, measured in one run on this machine (alternating, so that the machine's drift
touches both alike): the real-time factor of scenario III (GSTA) as separate processes
clean, and with ``eely_bringup.fault_injector`` publishing ``--rate`` malformed messages a
second spread over the input topics (commands, states, references, supervisor status,
``/clock``), their ratio (target >= 0.5), whether every bag is complete, and how many
foreign messages each run's analysis counted.

Run: ``python bench/flood_rtf.py [--duration S] [--rate N] [--rounds K]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from eely_bringup.launcher import LaunchOptions, launch, ros_environment
from eely_model.jit import check_kernel_cache
from eely_msgs_py.bag import read_run_info


def _rtf(folder: Path, duration: float, domain: int, rate: float) -> tuple[float, int, bool]:
    injector = None
    if rate > 0:
        injector = subprocess.Popen(
            [sys.executable, "-m", "eely_bringup.fault_injector", "--rate", str(rate),
             "--duration", "3600"], env=ros_environment(domain), stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        metrics = launch(LaunchOptions("III", "gsta", folder, {"duration": duration},
                                       domain_id=domain))
    finally:
        if injector is not None:
            injector.terminate()
            injector.wait(timeout=30)
    steps = int(metrics["recorded_steps"])
    complete = steps == int(metrics["steps"]) and read_run_info(folder / "bag")["status"] == \
        "completed"
    return (steps * 0.002 / _stepping_wall_s(folder / "logs" / "sim.log"),
            sum(metrics.get("foreign_messages", {}).values()), complete)


def _stepping_wall_s(log: Path) -> float:
    """Wall seconds from the simulator's first step to its last (its log's time stamps), so
    that the nodes' start-up is not counted."""
    times = {}
    for line in log.read_text().splitlines():
        for key in ("starting:", "finished after"):
            if key in line:
                times[key] = float(line.split("] [", 2)[1].rstrip("]"))
    return times["finished after"] - times["starting:"]


def main() -> None:
    check_kernel_cache()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="simulated seconds")
    parser.add_argument("--rate", type=float, default=1000.0, help="malformed messages/s")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--domain-id", type=int, default=88)
    args = parser.parse_args()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    base = Path(tempfile.mkdtemp(prefix="eely-flood-bench-"))
    print(f"scenario III, GSTA, {args.duration:g} s simulated, separate processes; flood "
          f"{args.rate:g} malformed messages/s")
    clean, flooded = [], []
    for k in range(args.rounds):
        for label, rate, out in (("clean", 0.0, clean), ("flooded", args.rate, flooded)):
            rtf, foreign, complete = _rtf(base / f"{label}-{k}", args.duration, args.domain_id,
                                          rate)
            out.append(rtf)
            print(f"  round {k + 1} {label:8s} real-time factor {rtf:5.2f}   foreign messages "
                  f"counted {foreign:6d}   bag complete: {'yes' if complete else 'NO'}")
    ratios = [f / c for c, f in zip(clean, flooded, strict=True)]
    print(f"  flooded / clean: {', '.join(f'{r:.2f}' for r in ratios)}   (target >= 0.5)")
    print(f"(runs in {base})")


if __name__ == "__main__":
    main()
