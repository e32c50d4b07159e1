"""Benchmark: the lockstep node graph's real-time factor and per-hop latency (scenario III, GSTA).

Prints, measured in one run on this machine:

* the real-time factor (simulated s per wall s, from the first state to the last command)
  of the graph as separate processes as the launcher runs them (the loop nodes SCHED_FIFO
  where permitted; target >= 2), as separate processes with
  normal scheduling (target >= 1.3), and composed in one process, next to the in-process
  runner's; for each graph run the scheduling obtained and whether its bag holds every
  step of every topic, and how often and how long the simulator waited for the recorder
  (it never runs more than ``max_record_lag`` ahead of what the recorder holds);
* per hop, the median and 99th percentile latency [us] from publication to reception:
  simulator -> controller (state), simulator -> supervisor (state), supervisor ->
  controller (mode), reference -> controller (reference), controller -> simulator
  (command), and the whole step (state published -> its command received).

Every node writes a trace of its events when ``EELY_TRACE_DIR`` is set; the clocks are the
machine's monotonic clock, shared by every process. Run: ``python bench/graph_rtf.py
[--duration S] [--rt-priority N]`` (default 20 s of simulated time, priority 10).
"""

from __future__ import annotations

import argparse
import os
import re
import tempfile
from collections import defaultdict
from pathlib import Path

import numpy as np
import yaml

from eely_bringup.launcher import LaunchOptions, launch
from eely_bringup.runner import build_run, real_time_factor, simulate
from eely_model.jit import check_kernel_cache
from eely_model.scenario import load_scenario
from eely_msgs_py.bag import read_run_info
from eely_osf_controller import load_gains

HOPS = [
    ("sim -> controller (state)", "eely_sim", "state_pub", "eely_controller", "state_recv"),
    ("sim -> supervisor (state)", "eely_sim", "state_pub", "eely_supervisor", "state_recv"),
    ("supervisor -> controller", "eely_supervisor", "sup_pub", "eely_controller", "sup_recv"),
    ("reference -> controller", "eely_reference", "ref_pub", "eely_controller",
     "ref_recv_head"),
    ("controller -> sim (command)", "eely_controller", "cmd_pub", "eely_sim", "cmd_recv"),
    ("whole step", "eely_sim", "state_pub", "eely_sim", "cmd_recv"),
]


def _traces(folder: Path) -> dict[str, dict[str, dict[int, int]]]:
    out: dict[str, dict[str, dict[int, int]]] = defaultdict(lambda: defaultdict(dict))
    for f in folder.glob("*.trace"):
        for line in f.read_text().splitlines():
            event, stamp, t = line.split()
            out[f.stem][event][int(stamp)] = int(t)
    return out


def _report(label: str, folder: Path, h: float) -> None:
    tr = _traces(folder)
    pub = tr["eely_sim"]["state_pub"]
    recv = tr["eely_sim"]["cmd_recv"]
    wall = (max(recv.values()) - min(pub.values())) / 1e9
    rtf = len(recv) * h / wall
    print(f"{label:28s} real-time factor {rtf:5.2f} ({len(recv) / wall:6.0f} steps/s)")
    for name, n_a, e_a, n_b, e_b in HOPS:
        a, b = tr[n_a][e_a], tr[n_b][e_b]
        lat = np.array([b[s] - a[s] for s in a if s in b]) / 1e3
        if lat.size:
            print(f"    {name:30s} median {np.median(lat):8.0f} us   p99 "
                  f"{np.percentile(lat, 99):8.0f} us")


def _bag_complete(run: Path) -> str:
    """Messages in the bag against what every step of every topic makes."""
    meta = yaml.safe_load((run / "bag" / "metadata.yaml").read_text())
    meta = meta["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in meta["topics_with_message_count"]}
    steps = max(counts.values())
    short = {t: steps - n for t, n in counts.items() if t != "/eely/sim/status" and n < steps}
    return "yes" if not short else f"no, missing {short}"


def main() -> None:
    check_kernel_cache()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds")
    parser.add_argument("--domain-id", type=int, default=87)
    parser.add_argument("--rt-priority", type=int, default=10,
                        help="SCHED_FIFO priority of the loop nodes (as eely launch)")
    args = parser.parse_args()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    base = Path(tempfile.mkdtemp(prefix="eely-graph-bench-"))
    h = 0.002
    print(f"scenario III, GSTA, {args.duration:g} s simulated")
    runs = (("separate processes", "processes", False, args.rt_priority),
            ("separate processes, normal", "processes-normal", False, 0),
            ("composed (one process)", "composed", True, args.rt_priority))
    for label, name, composed, rt in runs:
        folder = base / name
        (folder / "trace").mkdir(parents=True)
        os.environ["EELY_TRACE_DIR"] = str(folder / "trace")
        launch(LaunchOptions("III", "gsta", folder / "run", {"duration": args.duration},
                             domain_id=args.domain_id, composed=composed, rt_priority=rt))
        info = read_run_info(folder / "run" / "bag")
        _report(label, folder / "trace", h)
        print(f"    scheduling: {info.get('scheduling', '?')}; bag complete: "
              f"{_bag_complete(folder / 'run')}")
        log = (folder / "run" / "logs" / ("composed.log" if composed else "sim.log")).read_text()
        waits = re.search(r"waited for the recorder (.*) of wall time in all", log)
        print(f"    the simulator waited for the recorder {waits.group(1) if waits else '?'}")
    os.environ.pop("EELY_TRACE_DIR", None)
    objs = build_run(load_scenario("III", {"duration": args.duration}), "gsta", load_gains())
    result = simulate(objs, None)
    print(f"{'in-process (no bag)':28s} real-time factor {real_time_factor(result, h):5.2f}")
    print(f"(runs and traces in {base})")


if __name__ == "__main__":
    main()
