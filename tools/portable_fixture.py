"""Regenerate ``tests/fixtures/metrics_12_runs.portable.json``, the portable reference set.

The study's 12 runs in portable mode: the reference set every x86-64-v2 machine reproduces
bit for bit. Each run is ``eely --portable sim SCENARIO --controller LAW`` at the scenario's SPEC 7
duration, two at a time; the file maps ``SCENARIO-LAW`` to its ``metrics.json`` without
``wall_s``. Regenerate it only when a change of the suite changes the runs on purpose, and
say why in the commit.

Run: ``python tools/portable_fixture.py``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "tests" / "fixtures" / "metrics_12_runs.portable.json"
SCENARIOS = ("I.I", "I.II", "II", "III")
LAWS = ("pid", "sta", "gsta")


def _run(tmp: Path, scenario: str, law: str) -> dict[str, object]:
    out = tmp / f"{scenario}-{law}"
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    subprocess.run([sys.executable, "-m", "eely_bringup.cli", "--portable", "sim", scenario,
                    "--controller", law, "--no-plots", "--out", str(out)], env=env,
                   cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    metrics = json.loads((out / "metrics.json").read_text())
    metrics.pop("wall_s")
    return metrics


def main() -> None:
    """Run the 12 and write the fixture."""
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(max_workers=2) as pool:
        jobs = {f"{s}-{law}": pool.submit(_run, Path(tmp), s, law)
                for s in SCENARIOS for law in LAWS}
        got = {name: job.result() for name, job in jobs.items()}
    FIXTURE.write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")
    sys.stdout.write(f"wrote {FIXTURE.relative_to(ROOT)} ({len(got)} runs)\n")


if __name__ == "__main__":
    main()
