"""The ``eely`` command line.

``eely model [--params FILE]`` prints the vehicle model's calibration figures (SPEC 1):
the I-shape head offset, the U-shape base pose, the actuation index and the rank of B in
both shapes. Later subcommands (``sim``, ``launch``, ``report``, ...) join it here.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np

from eely_model import EelyModelError, load_model

U_SHAPE = np.array([np.pi / 6, 0, np.pi / 6, 0, np.pi / 6, 0, np.pi / 6, 0])


def _model_report(params: str | None) -> str:
    model = load_model(params)
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    n_q = model.n_joints
    lines = [f"model: {model.params.source}",
             f"links {model.n_links}, joints {n_q}, thrusters {model.n_thrusters}, "
             f"state {model.n_state}, inputs {model.n_inputs}"]
    straight = np.zeros(n_q)
    head, _ = model.head_pose(np.zeros(3), identity, straight)
    b_i = model.actuation_matrix(straight)
    lines.append(f"I-shape: head at {np.array2string(head, precision=4)} m from the base, "
                 f"sigma = {model.actuation_index(straight):.4f}, "
                 f"rank B = {np.linalg.matrix_rank(b_i)}")
    if n_q == U_SHAPE.size:
        t_b, p_b = model.base_pose_from_head(U_SHAPE, np.zeros(3), identity)
        yaw = 2.0 * np.arctan2(p_b[3], p_b[0])
        b_u = model.actuation_matrix(U_SHAPE)
        lines.append(f"U-shape (head at origin): base at {np.array2string(t_b, precision=4)} m, "
                     f"yaw {yaw:.4f} rad ({np.degrees(yaw):.1f} deg), "
                     f"sigma = {model.actuation_index(U_SHAPE):.4f}, "
                     f"rank B = {np.linalg.matrix_rank(b_u)}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``eely`` console script; returns the exit status."""
    parser = argparse.ArgumentParser(prog="eely", description="Eely OSF suite")
    sub = parser.add_subparsers(dest="command", required=True)
    p_model = sub.add_parser("model", help="print the vehicle model's calibration figures")
    p_model.add_argument("--params", default=None, help="parameter file (default: shipped)")
    args = parser.parse_args(argv)
    try:
        if args.command == "model":
            sys.stdout.write(_model_report(args.params) + "\n")
    except EelyModelError as exc:
        sys.stderr.write(f"eely: error: {exc}\n")
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
