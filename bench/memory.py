"""Benchmark: resident memory of every process over a long run (default 1 simulated hour).

Runs, as a user does, ``eely sim III --controller gsta`` (in-process, every topic recorded
at every step, then its analysis: metrics, report, figures) and ``eely report`` on the run
written; with ``--graph`` also ``eely launch`` (the node graph, one process per node, its
recorder, then the launcher's analysis). Samples the resident memory (VmRSS) of the command
and of every process it started every ``--sample`` wall seconds and prints, every
``--every`` wall seconds, each process's RSS with the phase (``simulating`` until the bag is
finished, then ``analysing``), and at the end each process's peak (VmHWM) and growth while
simulating.

Targets: memory flat while simulating; peak of ``eely sim`` and of
``eely report`` at most 0.5 GiB for a 1-hour run. A short ``eely sim`` runs first so that
numba's cache is filled: compiling the kernels in a process costs it a few hundred MiB
that it keeps (a fresh install's first run).

Run: ``python bench/memory.py [--duration S] [--scenario ID] [--graph | --graph-only]
[--rt-priority N] [--every S] [--out DIR]`` (the in-process hour takes 10-20 min of wall
time here; the graph's hour more than an hour with normal scheduling, about half an hour
with SCHED_FIFO).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

MIB = 1024.0 * 1024.0


@dataclass
class Trace:
    """RSS samples of one process [MiB] by phase, and its peak."""

    name: str
    samples: list[tuple[float, str, float]] = field(default_factory=list)
    peak_mib: float = 0.0


def _status(pid: int) -> dict[str, str]:
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return {}
    return dict(line.split(":", 1) for line in text.splitlines() if ":" in line)


def _kib(value: str) -> float:
    return float(value.split()[0]) / 1024.0


def _descendants(root: int) -> list[int]:
    """``root`` and every process below it."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        children.setdefault(ppid, []).append(int(entry.name))
    out, todo = [], [root]
    while todo:
        pid = todo.pop()
        out.append(pid)
        todo.extend(children.get(pid, []))
    return out


def _name(pid: int) -> str:
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return str(pid)
    words = [a.decode(errors="replace") for a in argv if a]
    for i, w in enumerate(words):
        if w.endswith("eely") and i + 1 < len(words):
            return f"eely {words[i + 1]}"
        if w == "-m" and i + 1 < len(words):
            module = words[i + 1].rsplit(".", 1)[-1]
            return f"{module} {words[i + 2]}" if module == "nodes_entry" and i + 2 < len(
                words) else module
    return Path(words[0]).name if words else str(pid)


def watch(argv: list[str], bag: Path, every: float, sample: float, env: dict[str, str]
          ) -> dict[int, Trace]:
    """Run ``argv``, sampling the RSS of it and its children until it exits."""
    log = bag.parent.parent / f"{bag.parent.name}-{Path(argv[1]).name}.log"
    t0 = time.monotonic()
    traces: dict[int, Trace] = {}
    with log.open("w") as fh:
        proc = subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT, env=env)
        last_print = -every
        while proc.poll() is None:
            now = time.monotonic() - t0
            phase = "analysing" if (bag / "metadata.yaml").exists() else "simulating"
            for pid in _descendants(proc.pid):
                st = _status(pid)
                if "VmRSS" not in st:
                    continue
                tr = traces.get(pid)
                if tr is None:
                    tr = traces[pid] = Trace(_name(pid))
                tr.samples.append((now, phase, _kib(st["VmRSS"])))
                tr.peak_mib = max(tr.peak_mib, _kib(st.get("VmHWM", st["VmRSS"])))
            if now - last_print >= every:
                last_print = now
                size = sum(p.stat().st_size for p in bag.glob("*.mcap")) / MIB \
                    if bag.is_dir() else 0.0
                rows = ", ".join(f"{tr.name} {tr.samples[-1][2]:.0f}"
                                 for tr in traces.values() if tr.samples
                                 and tr.samples[-1][0] == now)
                print(f"  t = {now:6.0f} s  {phase:10s}  bag {size:7.1f} MiB  RSS [MiB]: {rows}",
                      flush=True)
            time.sleep(sample)
    if proc.returncode != 0:
        sys.exit(f"{' '.join(argv)} failed ({proc.returncode}); see {log}")
    return traces


def summary(traces: dict[int, Trace]) -> None:
    """Each process's peak and its growth while simulating (first to last quarter)."""
    for tr in traces.values():
        sim = [s for s in tr.samples if s[1] == "simulating"]
        growth = ""
        if len(sim) >= 8:
            q = len(sim) // 4
            a = sum(s[2] for s in sim[q:2 * q]) / q
            b = sum(s[2] for s in sim[-q:]) / q
            span_h = (sim[-1][0] - sim[q][0]) / 3600.0
            growth = (f", while simulating {a:.0f} -> {b:.0f} MiB (second quarter's mean to "
                      f"the last's, over {span_h * 60:.0f} wall min)")
        print(f"  {tr.name:28s} peak {tr.peak_mib:7.1f} MiB{growth}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3600.0, help="simulated seconds")
    parser.add_argument("--graph", action="store_true", help="also the node graph")
    parser.add_argument("--graph-only", action="store_true",
                        help="the node graph alone (not eely sim and eely report)")
    parser.add_argument("--rt-priority", type=int, default=0,
                        help="the graph's loop nodes' SCHED_FIFO priority (0: normal "
                             "scheduling, the default; as eely launch --rt-priority)")
    parser.add_argument("--scenario", default="III",
                        help="scenario id (IV: the imperfect world, whose water and sensors "
                             "draw blocks of random numbers as they go)")
    parser.add_argument("--every", type=float, default=60.0, help="print every S wall s")
    parser.add_argument("--sample", type=float, default=1.0, help="sample every S wall s")
    parser.add_argument("--out", type=Path, default=None, help="keep the runs here")
    args = parser.parse_args()
    eely = shutil.which("eely") or str(Path(sys.executable).with_name("eely"))
    root = args.out or Path(tempfile.mkdtemp(prefix="eely-memory-"))
    root.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    common = [args.scenario, "--controller", "gsta", "--duration", str(args.duration)]
    try:
        # numba's cache filled first: compiling a kernel costs hundreds of MiB that are
        # never returned
        warm = root / "warm-up"
        subprocess.run([eely, "sim", args.scenario, "--controller", "gsta", "--duration", "1",
                        "--out", str(warm)], check=True, env=env, stdout=subprocess.DEVNULL)
        shutil.rmtree(warm)
        if not args.graph_only:
            print(f"eely sim, {args.duration:.0f} s of {args.scenario} with GSTA, every topic "
                  f"recorded:")
            run = root / "sim"
            summary(watch([eely, "sim", *common, "--out", str(run)], run / "bag", args.every,
                          args.sample, env))
            print("eely report on that run (metrics, report, figures from the bag alone):")
            report = watch([eely, "report", str(run)], run / "bag", args.every, args.sample,
                           env)
            summary(report)
        if args.graph or args.graph_only:
            how = (f"SCHED_FIFO {args.rt_priority} where permitted" if args.rt_priority
                   else "normal scheduling")
            print(f"eely launch (node graph, {how}), {args.duration:.0f} s:")
            run = root / "graph"
            summary(watch([eely, "launch", *common, "--out", str(run), "--rt-priority",
                           str(args.rt_priority)], run / "bag", args.every, args.sample,
                          {**env, "ROS_DOMAIN_ID": str(90 + os.getpid() % 10)}))
        print("targets: flat while simulating; peaks of eely sim and eely report <= 512 MiB")
    finally:
        if args.out is None:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
