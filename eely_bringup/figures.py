"""The study's figures of a run and an animation of the snake, with matplotlib.

- ``positions.png``, ``orientation.png``, ``joints.png``: the head's position and ZYX
  angles and the joint angles against their (filtered) references over time, as the
  study's figures show them (the true values in a world); sigma against sigma_min is
  ``sigma.png`` (the analysis's ``plot_run``).
- ``snake.gif``: the vehicle in 3-D (its links as a polyline from the tail to the head,
  each link's origin marked), the head's path so far and its reference, over
  :data:`ANIMATION_FRAMES` frames evenly spread over the run. Depth is drawn downward.

The snake is placed from the recorded head pose and joint angles alone
(``EelyModel.base_pose_from_head``), so the figures need only the bag.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from eely_model import EelyModel, load_model
from eely_model.lie import quats_to_rpy
from eely_msgs_py import topics as T

ANIMATION_FRAMES = 30
"""Frames of ``snake.gif`` (spread evenly over the run)."""
FRAME_MS = 150
"""Display time of one frame [ms]."""


def _head(run: Any) -> tuple[np.ndarray, np.ndarray]:
    pose = run.series[T.HEAD]["pose"]
    return pose[:, 0:3], pose[:, [6, 3, 4, 5]]             # positions, quaternions wxyz


def _true_joints(run: Any) -> np.ndarray:
    return np.asarray(run.series[run.true_joints]["position"])


def _against_reference(ax: Any, t: np.ndarray, value: np.ndarray, ref: np.ndarray | None,
                       label: str, unit: str) -> None:
    """One coordinate (solid) and its reference (dashed, ``label_d``) over time."""
    ax.plot(t, value, lw=1.0, label=label)
    if ref is not None:
        ax.plot(t, ref, lw=0.9, ls="--", label=f"{label}_d")
    ax.set_ylabel(f"{label} [{unit}]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")


def study_figures(run: Any, out_dir: Path) -> list[Path]:
    """The head's position and attitude and the joints against their references."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    stride = max(1, run.t.size // 4000)
    t = run.t[::stride]
    title = f"scenario {run.info.get('scenario')} / {run.info.get('controller')}"
    p, quat = _head(run)
    rpy = np.degrees(quats_to_rpy(np.ascontiguousarray(quat[::stride], dtype=float)))
    ref = (run.series[T.REFERENCE_HEAD]["positions"][::stride]
           if run.has(T.REFERENCE_HEAD) else None)
    out = []
    for name, values, refs, labels, unit in (
            ("positions", p[::stride], None if ref is None else ref[:, 0:3], "xyz", "m"),
            ("orientation", rpy, None if ref is None else np.degrees(ref[:, 3:6]),
             ("roll", "pitch", "yaw"), "deg")):
        fig, axes = plt.subplots(3, 1, figsize=(9, 6.5), sharex=True)
        for i, ax in enumerate(axes):
            _against_reference(ax, t, values[:, i], None if refs is None else refs[:, i],
                               labels[i], unit)
        axes[0].set_title(f"{title}: head {name}")
        axes[-1].set_xlabel("t [s]")
        fig.tight_layout()
        out.append(out_dir / f"{name}.png")
        fig.savefig(out[-1], dpi=100)
        plt.close(fig)
    q = np.degrees(_true_joints(run)[::stride])
    qref = (np.degrees(run.series[T.REFERENCE_JOINTS]["positions"][::stride])
            if run.has(T.REFERENCE_JOINTS) else None)
    fig, axes = plt.subplots(4, 2, figsize=(10, 8), sharex=True)
    for i, ax in enumerate(axes.T.reshape(-1)):
        _against_reference(ax, t, q[:, i], None if qref is None else qref[:, i], f"q{i + 1}",
                           "deg")
    axes[0, 0].set_title(f"{title}: joint angles")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    out.append(out_dir / "joints.png")
    fig.savefig(out[-1], dpi=100)
    plt.close(fig)
    return out


def snake_points(model: EelyModel, head_position: np.ndarray, head_quaternion: np.ndarray,
                 q: np.ndarray) -> np.ndarray:
    """(n + 1, 3) points of the chain in world_ned: each link's origin, then the head tip."""
    t_b, p_b = model.base_pose_from_head(q, head_position, head_quaternion)
    positions, rotations = model.link_poses(t_b, p_b, q)
    tip = positions[-1] + rotations[-1][:, 0] * model.params.links[-1].length
    return np.vstack([positions, tip])


def animate(run: Any, out_dir: Path, frames: int = ANIMATION_FRAMES,
            model: EelyModel | None = None) -> tuple[Path, int]:
    """``snake.gif`` (module docstring); returns its path and its number of frames.

    The axes and artists are made once and each frame only moves the data and draws the
    figure once (a 3-D axes rebuilt every frame, and drawn twice by matplotlib's animation
    writer, took 10-15 s a run: 0.5 s a frame; now about 0.1).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    model = load_model() if model is None else model
    out_dir.mkdir(parents=True, exist_ok=True)
    p, quat = _head(run)
    q = _true_joints(run)
    n = run.t.size
    picks = np.unique(np.linspace(0, n - 1, max(1, min(frames, n))).round().astype(int))
    chains = np.array([snake_points(model, p[k], quat[k], q[k]) for k in picks])
    ref = run.series[T.REFERENCE_HEAD]["positions"][:, 0:3] if run.has(T.REFERENCE_HEAD) \
        else None
    every = np.vstack([chains.reshape(-1, 3), p] + ([ref] if ref is not None else []))
    lo, hi = every.min(axis=0), every.max(axis=0)
    mid, half = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2, 0.5) + 0.3
    fig = plt.figure(figsize=(5.0, 4.2), dpi=70)
    ax = fig.add_subplot(projection="3d")
    title = f"scenario {run.info.get('scenario')} / {run.info.get('controller')}"
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] + half, mid[2] - half)                # depth downward
    ax.set_xlabel("x north [m]", fontsize=7)
    ax.set_ylabel("y east [m]", fontsize=7)
    ax.set_zlabel("z down [m]", fontsize=7)
    ax.tick_params(labelsize=6)
    (snake,) = ax.plot([], [], [], "-o", color="#e0a000", lw=3, ms=3)
    (head,) = ax.plot([], [], [], lw=0.8, color="tab:blue", label="head")
    if ref is not None:
        (ref_line,) = ax.plot([], [], [], lw=0.8, ls="--", color="tab:red",
                              label="reference")
        (ref_now,) = ax.plot([], [], [], "o", color="tab:red", ms=3.5)
    ax.legend(fontsize=6, loc="upper left")
    text = ax.set_title("", fontsize=8)
    images = []
    for i, k in enumerate(picks):
        ch = chains[i]
        snake.set_data_3d(ch[:, 0], ch[:, 1], ch[:, 2])
        head.set_data_3d(p[: k + 1, 0], p[: k + 1, 1], p[: k + 1, 2])
        if ref is not None:
            ref_line.set_data_3d(ref[: k + 1, 0], ref[: k + 1, 1], ref[: k + 1, 2])
            ref_now.set_data_3d(ref[k : k + 1, 0], ref[k : k + 1, 1], ref[k : k + 1, 2])
        text.set_text(f"{title}, t = {run.t[k]:.1f} s")
        fig.canvas.draw()
        rgba = np.asarray(fig.canvas.buffer_rgba())          # type: ignore[attr-defined]
        images.append(Image.fromarray(rgba[..., :3].copy()))
    plt.close(fig)
    path = out_dir / "snake.gif"
    images[0].save(path, save_all=True, append_images=images[1:], duration=FRAME_MS,
                   loop=0)
    return path, len(picks)
