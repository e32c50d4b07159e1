"""Run every benchmark once and write the documentation's benchmarks page from what they print.

    python bench/docs_table.py              # run each benchmark, then write docs/benchmarks.md
    python bench/docs_table.py --only closed_loop model_step   # run these again, keep the rest
    python bench/docs_table.py --write      # write the page from the outputs already kept

Each benchmark runs in its own process with the arguments of :data:`BENCHMARKS` (shorter
than their defaults where a default takes an hour, so that the whole set fits in about
half an hour), its output kept in ``build/bench/<name>.txt`` with the machine it ran on.
The page is a table, one row a benchmark: what it measures, the command, the figures it
printed (the lines its summary pattern picks) and its target, then each benchmark's whole
output. Figures are this machine's: machines of the same kind differ by 2-3x in absolute
speed, so the ratios are what carries over.
"""

from __future__ import annotations

import argparse
import ast
import datetime as dt
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "build" / "bench"
PAGE = ROOT / "docs" / "benchmarks.md"


@dataclass(frozen=True)
class Benchmark:
    """One benchmark: its file, the arguments of the documented run, its target, the
    pattern of the lines that hold its figures."""

    name: str
    args: tuple[str, ...]
    target: str
    figures: str
    before: tuple[str, ...] = ()


REPORT_RUN = "build/bench/report-run"

BENCHMARKS = (
    Benchmark("model_step", ("--repeat", "500"),
              "evaluation <= 80 us; plant step <= 100 us",
              r".*(target|ratio).*"),
    Benchmark("closed_loop", ("--pairs", "3"),
              "real-time factor >= 40 without a bag, >= 25 recording; estimation costs "
              "<= 25 %", r"(no bag|bag, every step) +real-time|blocks / per-step|the plugin law"
              r"|every effect on|state estimation"),
    Benchmark("allocation", ("--duration", "30", "--pairs", "1"),
              "constrained: median <= 30 us, p99 <= 100 us, costs <= 15 %",
              r"(dls|constrained|smooth) .*[0-9]"),
    Benchmark("analysis", ("--duration", "20", "--repeat", "2"),
              "analysis cost per recorded step", r".*ms per step"),
    Benchmark("graph_rtf", ("--duration", "20"),
              "graph real-time factor >= 2 (SCHED_FIFO), >= 1.3 (normal)",
              r".*real-time factor"),
    Benchmark("flood_rtf", ("--duration", "10", "--rounds", "1"),
              "flooded / clean real-time factor >= 0.5", r".*(real-time factor|flooded / clean)"),
    Benchmark("realtime", ("--duration", "30"),
              ">= 99 % of steps answered within the step", r"(real time:|target:)"),
    Benchmark("portable", ("--duration", "20", "--rounds", "1"),
              "portable mode's cost; no message differs in portable mode",
              r"(portable/native|natively|in portable mode)"),
    Benchmark("memory", ("--duration", "600", "--every", "120"),
              "memory flat while simulating; peak <= 0.5 GiB (1-hour run)",
              r"(eely sim|eely report) +peak|targets"),
    Benchmark("report", (REPORT_RUN, "--pairs", "1"), "peak RSS < 0.5 GiB",
              r".*median",
              before=("eely", "sim", "III", "--controller", "gsta", "--duration", "300",
                      "--no-plots", "--out", REPORT_RUN)),
    Benchmark("campaign", ("--runs", "12", "--duration", "60", "--pairs", "1",
                           "--rss-duration", "60"),
              "runs per hour; a worker's peak memory", r".*(target|workers / 1 worker).*"),
    Benchmark("cold_start", ("--rounds", "1"),
              "the first eely sim after an install, and a warm one",
              r"(?i).*(cold|warm|ratio).*\d.*"),
)


def machine() -> dict[str, str]:
    """What the figures were measured on."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = ""
    try:
        kb = int(Path("/proc/meminfo").read_text().split()[1])
        mem = f"{kb / 2**20:.0f} GiB"
    except (OSError, ValueError, IndexError):
        pass
    return {"cpu": cpu, "cores": str(os.cpu_count()), "memory": mem,
            "python": platform.python_version(), "system": platform.platform(),
            "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d")}


def _env() -> dict[str, str]:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(
        os.pathsep)
    return env


def run(bench: Benchmark) -> None:
    """Run one benchmark and keep its output and the machine beside it."""
    OUT.mkdir(parents=True, exist_ok=True)
    bindir = Path(sys.executable).parent
    if bench.before:
        cmd = [str(bindir / bench.before[0]), *bench.before[1:]]
        shutil.rmtree(ROOT / REPORT_RUN, ignore_errors=True)
        subprocess.run(cmd, cwd=ROOT, env=_env(), check=True, capture_output=True)
    sys.stderr.write(f"docs_table: running bench/{bench.name}.py {' '.join(bench.args)}\n")
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, f"bench/{bench.name}.py", *bench.args], cwd=ROOT,
                          env=_env(), capture_output=True, text=True)
    wall = time.perf_counter() - t0
    (OUT / f"{bench.name}.txt").write_text(done.stdout + (
        f"\n[stderr, exit {done.returncode}]\n{done.stderr[-4000:]}" if done.returncode
        else ""))
    (OUT / f"{bench.name}.json").write_text(json.dumps(
        {"machine": machine(), "exit": done.returncode, "wall_s": round(wall, 1)}))
    sys.stderr.write(f"docs_table: bench/{bench.name}.py exit {done.returncode}\n")


def _doc_line(name: str) -> str:
    tree = ast.parse((ROOT / "bench" / f"{name}.py").read_text())
    doc = " ".join((ast.get_docstring(tree) or "").strip().split("\n\n")[0].split())
    return doc.removeprefix("Benchmark: ").rstrip(".").replace("``", "`")


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def page() -> str:
    """The benchmarks page from the kept outputs."""
    rows, details, machines = [], [], set()
    for bench in BENCHMARKS:
        txt, meta = OUT / f"{bench.name}.txt", OUT / f"{bench.name}.json"
        if not txt.exists():
            raise SystemExit(f"docs_table: no output of bench/{bench.name}.py: run "
                             f"python bench/docs_table.py --only {bench.name}")
        out = txt.read_text()
        info = json.loads(meta.read_text())
        machines.add(json.dumps(info["machine"], sort_keys=True))
        lines = [ln.strip() for ln in out.splitlines()
                 if re.match(bench.figures, ln.strip()) and ln.strip()]
        figures = "<br>".join(_cell(ln) for ln in lines[:8]) or "(see the output below)"
        if info["exit"]:
            figures = (f"**exit {info['exit']}: a target not met, or a failure (below)**<br>"
                       f"{figures}")
        command = f"`python bench/{bench.name}.py {' '.join(bench.args)}`"
        rows.append(f"| {bench.name} | {_cell(_doc_line(bench.name))} | {command} | "
                    f"{figures} | {_cell(bench.target)} |\n")
        details.append(f"\n### {bench.name}\n\n```text\n{out.rstrip()}\n```\n")
    ms = [json.loads(m) for m in sorted(machines)]
    where = "; ".join(f"{m['cpu']}, {m['cores']} cores, {m['memory']}, Python {m['python']}, "
                      f"{m['system']}, {m['date']}" for m in ms)
    return ("<!-- Written by bench/docs_table.py from one run of each benchmark: do not edit. "
            "-->\n\n# Benchmarks\n\n"
            "Each benchmark under `bench/` prints its figures; `python bench/docs_table.py` "
            "runs each once and writes this page. Machines of the same kind differ by 2-3x "
            "in absolute speed: compare ratios, and compare two commits by alternating them "
            "in the same minutes (several benchmarks take another tree for that).\n\n"
            f"Measured on: {where}.\n\n"
            "| benchmark | measures | command | figures | target |\n|---|---|---|---|---|\n"
            + "".join(rows) + "\n## Outputs\n" + "".join(details))


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks (all, or ``--only``) and write the page."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", default=None, help="run only these benchmarks")
    ap.add_argument("--write", action="store_true", help="only write the page")
    args = ap.parse_args(argv)
    names = {b.name for b in BENCHMARKS}
    if args.only and not set(args.only) <= names:
        ap.error(f"--only: unknown benchmark(s) {sorted(set(args.only) - names)}; the "
                 f"benchmarks are {', '.join(sorted(names))}")
    if not args.write:
        for bench in BENCHMARKS:
            if args.only is None or bench.name in args.only:
                run(bench)
    PAGE.write_text(page())
    sys.stderr.write(f"docs_table: wrote {PAGE.relative_to(ROOT)}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
