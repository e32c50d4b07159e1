"""``viz.mcap`` from a run's bag: readable, a complete tf tree, the head where the bag says."""

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from eely_bringup.cli import main
from eely_bringup.viz import (
    HEAD_REFERENCE_FRAME,
    MARKERS,
    PATH,
    ROBOT_DESCRIPTION,
    TF,
    TF_STATIC,
    VIEW_FRAME,
    Frame,
    compose,
    write_viz,
)
from eely_model import load_model
from eely_model.lie import quat_to_rot
from eely_model.urdf import HEAD_LINK, link_frame_names, thruster_frame_names
from eely_msgs_py import topics as T
from tests.eely_bringup.graph_helpers import topic_values


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """1 s of IV (a world: ground truth and delivered thrust in the bag), in-process."""
    out = tmp_path_factory.mktemp("viz") / "run"
    assert main(["sim", "IV", "--controller", "gsta", "--out", str(out), "--duration",
                 "1"]) == 0
    return out


def _frames(msg):
    return [Frame(t.header.frame_id, t.child_frame_id,
                  np.array([t.transform.translation.x, t.transform.translation.y,
                            t.transform.translation.z]),
                  np.array([t.transform.rotation.w, t.transform.rotation.x,
                            t.transform.rotation.y, t.transform.rotation.z]))
            for t in msg.transforms]


def test_viz_reads_back_with_a_complete_tree_and_the_head_of_the_bag(run):
    res = write_viz(run, path_every=25)
    assert res.steps == 500
    model = load_model()
    heads = topic_values(run, T.HEAD)
    assert sorted(heads) == sorted(topic_values(run, T.ACTUATORS))
    static, moving, markers, paths, description = [], {}, {}, [], []
    with AnyReader([res.path]) as reader:
        for conn, stamp, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == TF_STATIC:
                static += _frames(msg)
            elif conn.topic == TF:
                assert stamp not in moving
                moving[stamp] = _frames(msg)
                assert all(t.header.stamp.sec * 10**9 + t.header.stamp.nanosec == stamp
                           for t in msg.transforms)
            elif conn.topic == MARKERS:
                markers[stamp] = msg.markers
            elif conn.topic == PATH:
                paths.append(msg.markers)
            elif conn.topic == ROBOT_DESCRIPTION:
                description.append(msg.data)
    assert len(description) == 1 and description[0].startswith("<?xml")
    assert sorted(moving) == sorted(heads) == sorted(markers)     # one per state, same stamps
    frames_all = (link_frame_names(model.params) + [HEAD_LINK, HEAD_REFERENCE_FRAME]
                  + thruster_frame_names(model.params))
    for stamp, frames in moving.items():
        tree = static + frames
        for f in frames_all:                                       # every frame reachable
            compose(tree, f, VIEW_FRAME)
        p, r = compose(tree, HEAD_LINK, T.WORLD_FRAME)             # the head from /tf
        pose = heads[stamp]["pose"]
        want_r = quat_to_rot(np.array([pose[6], pose[3], pose[4], pose[5]]))
        assert np.max(np.abs(p - pose[0:3])) <= 1e-9
        assert np.max(np.abs(r - want_r)) <= 1e-9
    # the viewer's frame: z up (depth downward), by a fixed transform, not by flipping data
    up = compose(static, T.WORLD_FRAME, VIEW_FRAME)[1]
    assert np.allclose(up @ np.array([0.0, 0.0, 1.0]), [0.0, 0.0, -1.0])
    n_t = model.n_thrusters
    cmd = topic_values(run, T.ACTUATORS)
    applied = topic_values(run, T.APPLIED_ACTUATORS)
    thrusters = thruster_frame_names(model.params)
    for stamp, items in markers.items():
        by_ns = {}
        for m in items:
            by_ns.setdefault(m.ns, []).append(m)
            assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == stamp
            assert m.header.frame_id == T.WORLD_FRAME
        assert len(by_ns["thrust_command"]) == len(by_ns["thrust_delivered"]) == n_t
        assert len(by_ns["sigma"]) == 1 and "sigma" in by_ns["sigma"][0].text
        assert len(by_ns["head_reference_axes"]) == 3 and len(by_ns["snake"]) == 1
        tree = static + moving[stamp]
        for ns, u in (("thrust_command", cmd[stamp]["effort"]),
                      ("thrust_delivered", applied[stamp]["effort"])):
            for mk in by_ns[ns]:                  # the arrow starts at the thruster's frame
                p_th, r_th = compose(tree, thrusters[mk.id], T.WORLD_FRAME)   # and points
                a = np.array([mk.points[0].x, mk.points[0].y, mk.points[0].z])  # along x
                b = np.array([mk.points[1].x, mk.points[1].y, mk.points[1].z])
                np.testing.assert_allclose(a, p_th, atol=1e-9)
                np.testing.assert_allclose(b - a, r_th[:, 0] * u[mk.id] * 0.02, atol=1e-9)
        snake = by_ns["snake"][0].points
        p_h, _ = compose(tree, HEAD_LINK, T.WORLD_FRAME)
        np.testing.assert_allclose([snake[-2].x, snake[-2].y, snake[-2].z], p_h, atol=1e-9)
    assert len(paths) == 20 and len(paths[-1][0].points) == 20      # every 25th step
    assert res.path == run / "viz.mcap" and res.path.is_file()
    with open(res.path, "rb") as fh:                    # and with mcap itself
        summary = make_reader(fh).get_summary()
    counts = {summary.channels[c].topic: n
              for c, n in summary.statistics.channel_message_counts.items()}
    assert counts == {ROBOT_DESCRIPTION: 1, TF_STATIC: 1, TF: 500, MARKERS: 500, PATH: 20}


def test_viz_refuses_what_is_not_a_run(tmp_path):
    from eely_msgs_py.errors import BagError
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError):
        write_viz(tmp_path / "empty")


def test_every_run_report_shows_the_study_figures_and_the_animation(run):
    from PIL import Image

    from eely_bringup.figures import ANIMATION_FRAMES
    report = (run / "report.md").read_text()
    for name in ("positions.png", "orientation.png", "joints.png", "sigma.png",
                 "path3d.png", "snake.gif"):
        assert (run / "plots" / name).is_file(), name
        assert f"(plots/{name})" in report, name
    with Image.open(run / "plots" / "snake.gif") as gif:
        assert gif.n_frames == ANIMATION_FRAMES


def test_the_snake_of_the_animation_is_the_model_chain():
    """The animation's chain from the head pose and q: its tail is the base, its joint
    points the link origins, its last point the head's tip."""
    from eely_bringup.figures import snake_points
    model = load_model()
    q = np.random.default_rng(5).uniform(-0.6, 0.6, 8)
    t_b, p_b = np.array([1.0, -2.0, 3.0]), np.array([0.9, 0.1, -0.3, 0.2])
    p_b /= np.linalg.norm(p_b)
    head_p, head_q = model.head_pose(t_b, p_b, q)
    pts = snake_points(model, head_p, head_q, q)
    assert pts.shape == (10, 3)
    np.testing.assert_allclose(pts[0], t_b, atol=1e-9)
    np.testing.assert_allclose(pts[-2], head_p, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(pts[-1] - pts[-2]), 0.37, atol=1e-12)


def test_the_foxglove_layout_names_topics_and_entries_that_exist():
    """The shipped layout: JSON, a 3-D panel following the head, plots whose paths are
    topics of the run or of viz.mcap, indices within their messages (scenario III)."""
    import json
    import re
    from importlib import resources

    from eely_bringup.viz import VIZ_TOPICS
    layout = json.loads((resources.files("eely_bringup") / "config" /
                         "foxglove_layout.json").read_text())
    cfg = layout["configById"]
    assert cfg["3D!eely"]["followTf"] == HEAD_LINK
    sizes = {T.CONTROLLER_STATUS: 8, T.SUPERVISOR_STATUS: len(T.SUPERVISOR_NAMES),
             T.ACTUATORS: 15}
    for pid, panel in cfg.items():
        assert set(panel.get("topics", {})) <= set(VIZ_TOPICS), pid
        for path in panel.get("paths", []):
            m = re.fullmatch(r"(/[\w/]+)\.(\w+)\[(\d+)\]", path["value"])
            assert m and m.group(1) in T.TOPIC_TYPES, path
            assert int(m.group(3)) < sizes[m.group(1)], path


def test_eely_urdf_and_eely_viz_commands(run, tmp_path, capsys):
    assert main(["urdf"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("<?xml") and 'name="joint8"' in out and "eely/thruster7" in out
    dest = tmp_path / "v.mcap"
    assert main(["viz", str(run), "--out", str(dest), "--path-every", "100"]) == 0
    said = capsys.readouterr().out
    assert dest.is_file() and "500 steps" in said and "foxglove_layout.json" in said
    assert main(["viz", str(run), "--out", str(dest)]) == 2           # never overwritten
    assert "already exists" in capsys.readouterr().err
    assert main(["viz", str(run), "--path-every", "0"]) == 2
    assert "path_every: must be an integer >= 1" in capsys.readouterr().err
