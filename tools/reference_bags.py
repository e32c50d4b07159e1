"""Regenerate the reference bags of ``bags/``.

Each is a run directory (``bag/`` and ``metrics.json``) of an in-process run (``eely
sim``; the node graph writes the same bag bit for bit) of a few simulated seconds, chosen
so that something happens inside it:

* ``III-gsta-switch``: scenario III with GSTA in the perfect world, the actuation index's
  bound raised to 0.29 (above the U shape's 0.2854), so that the set-based task switches
  modes from the first steps;
* ``IV-gsta-fault``: scenario IV with its world (uncertain model, current, actuator
  saturation and lag, noisy sensors, the ground-truth topics), its surge thruster failing
  at t = 1.5 s (the scenario's own fault comes at 120 s).

Run: ``python tools/reference_bags.py [NAME ...] [--into DIR]`` (default: every bag, into
``bags/``). A bag that exists is replaced. When the bag layout changes, keep the old
reference bags and add new ones under new names: every layout the suite ever wrote keeps
a test (``tests/test_reference_bags.py``).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

REFERENCE_BAGS: dict[str, list[str]] = {
    "III-gsta-switch": ["III", "--controller", "gsta", "--duration", "4",
                        "--set", "tasks.0.set_based.sigma_min=0.29"],
    "IV-gsta-fault": ["IV", "--controller", "gsta", "--duration", "3",
                      "--set", "world.actuators.faults.0.t=1.5"],
}
"""Name -> the ``eely sim`` arguments that write it."""


def regenerate(name: str, into: Path) -> Path:
    """Run reference bag ``name`` and put its ``bag/`` and ``metrics.json`` in ``into/name``."""
    from eely_bringup.cli import main

    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / name
        with contextlib.redirect_stdout(io.StringIO()):         # the report: in metrics
            status = main(["sim", *REFERENCE_BAGS[name], "--no-plots", "--out", str(run)])
        if status != 0:
            raise SystemExit(f"{name}: eely sim exited {status}")
        dest = into / name
        shutil.rmtree(dest, ignore_errors=True)
        dest.mkdir(parents=True)
        shutil.copytree(run / "bag", dest / "bag")
        shutil.copy2(run / "metrics.json", dest / "metrics.json")
    return dest


def main() -> None:
    """Regenerate the bags named on the command line (default: all)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", choices=list(REFERENCE_BAGS), default=[],
                        help="bags to regenerate (default: all)")
    parser.add_argument("--into", type=Path, default=ROOT / "bags")
    args = parser.parse_args()
    for name in args.names or list(REFERENCE_BAGS):
        dest = regenerate(name, args.into)
        size = sum(p.stat().st_size for p in dest.rglob("*") if p.is_file())
        sys.stdout.write(f"{name}: {size / 1e6:.2f} MB in {dest}\n")


if __name__ == "__main__":
    main()
