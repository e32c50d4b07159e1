"""The visual companion of a run: ``RUN/viz.mcap`` from the run's bag alone.

What a 3-D viewer (Foxglove, RViz) needs, as standard ROS 2 messages in an MCAP rosbag2
file (serialized with ``rosbags``' type store; no ROS runtime):

- ``/robot_description`` (std_msgs/String): the URDF (:mod:`eely_model.urdf`).
- ``/tf_static`` (tf2_msgs/TFMessage): ``world`` -> ``world_ned`` (a rotation by pi about
  x: the viewer's z points up, depth is shown downward without touching the data), link 9
  -> head, each link -> its thrusters.
- ``/tf`` (tf2_msgs/TFMessage), one per recorded step: ``world_ned`` -> ``eely/base_link``
  (the ground truth in a world, else the state), each joint's link -> next link (the
  joint angles), and ``world_ned`` -> ``eely/head_reference`` (the filtered set-point).
- ``/eely/viz/markers`` (visualization_msgs/MarkerArray in world_ned), one per recorded
  step (:class:`MarkerMaker`): the snake, an arrow per thruster along its axis scaled by
  its force (commanded; delivered too in a world), the head set-point's axes, and sigma
  with its bound and the mode as text above the head.
- ``/eely/viz/path`` (MarkerArray) every ``path_every`` steps: the head's path and its
  reference so far (line strips, decimated to that step).

Every message is stamped with the state's stamp and logged at it.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from eely_model import EelyModel, load_model
from eely_model.lie import rot_to_quat, rpy_to_quat
from eely_model.urdf import HEAD_LINK, link_frame_names, thruster_frame_names, urdf_xml
from eely_msgs_py import topics as T
from eely_msgs_py.bag import BagWriter, read_run_info
from eely_msgs_py.errors import BagError

VIEW_FRAME = "world"
"""The viewer's fixed frame: x north, y west, z up (``world_ned`` turned by pi about x)."""
HEAD_REFERENCE_FRAME = "eely/head_reference"
"""The filtered head set-point as a tf frame."""
TF = "/tf"
TF_STATIC = "/tf_static"
ROBOT_DESCRIPTION = T.ROBOT_DESCRIPTION
MARKERS = "/eely/viz/markers"
PATH = "/eely/viz/path"
VIZ_TOPICS = {ROBOT_DESCRIPTION: "std_msgs/msg/String", TF_STATIC: "tf2_msgs/msg/TFMessage",
              TF: "tf2_msgs/msg/TFMessage", MARKERS: "visualization_msgs/msg/MarkerArray",
              PATH: "visualization_msgs/msg/MarkerArray"}
"""The topics of ``viz.mcap`` and their types."""
NED_IN_VIEW = np.array([0.0, 1.0, 0.0, 0.0])
"""Quaternion [w, x, y, z] of ``world_ned`` in ``world``: pi about x."""
ARROW, LINE_STRIP, TEXT_VIEW_FACING = 0, 4, 9
"""visualization_msgs/Marker types used here."""
STREAM_MARGIN_STEPS = 50
"""A step's messages are taken as complete once the bag has reached this many steps later."""
NEWTONS_TO_METRES = 0.02
"""Length of a thruster's arrow per newton [m/N]."""


@dataclass(frozen=True)
class Frame:
    """One transform: ``child`` in ``parent``, position [m] and quaternion [w, x, y, z]."""

    parent: str
    child: str
    position: np.ndarray
    quaternion: np.ndarray


def static_frames(model: EelyModel) -> list[Frame]:
    """The fixed transforms: viewer -> NED, link 9 -> head, links -> thrusters."""
    from eely_model.urdf import thruster_frame_quaternion

    params = model.params
    links = link_frame_names(params)
    out = [Frame(VIEW_FRAME, T.WORLD_FRAME, np.zeros(3), NED_IN_VIEW.copy()),
           Frame(links[-1], HEAD_LINK, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))]
    for th, name in zip(params.thrusters, thruster_frame_names(params), strict=True):
        out.append(Frame(links[th.link], name, np.asarray(th.position, dtype=float),
                         thruster_frame_quaternion(np.asarray(th.direction, dtype=float))))
    return out


def moving_frames(model: EelyModel, t_b: np.ndarray, p_b: np.ndarray, q: np.ndarray,
                  head_reference: np.ndarray | None = None) -> list[Frame]:
    """The transforms of one state: base in NED, each link in its parent, the set-point.

    ``head_reference``: ``[x y z roll pitch yaw]`` [m, rad] of the filtered head reference.
    """
    links = link_frame_names(model.params)
    out = [Frame(T.WORLD_FRAME, links[0], np.asarray(t_b, dtype=float),
                 np.asarray(p_b, dtype=float))]
    r_rel, p_rel = model.link_placements(q)
    for j in range(model.n_joints):           # link j+1 in link j: A_j(q_j)
        r = r_rel[j].T @ r_rel[j + 1]
        p = r_rel[j].T @ (p_rel[j + 1] - p_rel[j])
        out.append(Frame(links[j], links[j + 1], p, rot_to_quat(np.ascontiguousarray(r))))
    if head_reference is not None:
        out.append(Frame(T.WORLD_FRAME, HEAD_REFERENCE_FRAME,
                         np.asarray(head_reference[0:3], dtype=float),
                         rpy_to_quat(np.asarray(head_reference[3:6], dtype=float))))
    return out


def compose(frames: list[Frame], target: str, root: str) -> tuple[np.ndarray, np.ndarray]:
    """Pose (position, rotation (3, 3)) of ``target`` in ``root`` from a frame list."""
    from eely_model.lie import quat_to_rot

    parent = {f.child: f for f in frames}
    p, r = np.zeros(3), np.eye(3)
    node = target
    while node != root:
        f = parent.get(node)
        if f is None:
            raise BagError(f"tf: {target} is not reachable from {root} (no parent of {node})")
        rf = quat_to_rot(np.asarray(f.quaternion, dtype=float))
        p, r = rf @ p + f.position, rf @ r
        node = f.parent
    return p, r


class _Messages:
    """rosbags message objects of the viz topics, serialized to CDR."""

    def __init__(self) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.store = get_typestore(Stores.ROS2_KILTED)
        t = self.store.types
        self.Time, self.Header = t["builtin_interfaces/msg/Time"], t["std_msgs/msg/Header"]
        self.TF, self.TS = t["tf2_msgs/msg/TFMessage"], t["geometry_msgs/msg/TransformStamped"]
        self.Tr, self.V3 = t["geometry_msgs/msg/Transform"], t["geometry_msgs/msg/Vector3"]
        self.Q, self.P = t["geometry_msgs/msg/Quaternion"], t["geometry_msgs/msg/Point"]
        self.Pose, self.Dur = t["geometry_msgs/msg/Pose"], t["builtin_interfaces/msg/Duration"]
        self.Marker, self.MA = t["visualization_msgs/msg/Marker"], \
            t["visualization_msgs/msg/MarkerArray"]
        self.Color, self.String = t["std_msgs/msg/ColorRGBA"], t["std_msgs/msg/String"]
        self.UV = t["visualization_msgs/msg/UVCoordinate"]
        self.Image = t["sensor_msgs/msg/CompressedImage"]
        self.MeshFile = t["visualization_msgs/msg/MeshFile"]

    def header(self, stamp_ns: int, frame: str) -> Any:
        return self.Header(stamp=self.Time(sec=stamp_ns // 1_000_000_000,
                                           nanosec=stamp_ns % 1_000_000_000), frame_id=frame)

    def ser(self, msg: Any, msgtype: str) -> bytes:
        return bytes(self.store.serialize_cdr(msg, msgtype))

    def tf(self, stamp_ns: int, frames: list[Frame]) -> bytes:
        items = [self.TS(header=self.header(stamp_ns, f.parent), child_frame_id=f.child,
                         transform=self.Tr(
                             translation=self.V3(x=float(f.position[0]), y=float(f.position[1]),
                                                 z=float(f.position[2])),
                             rotation=self._q(f.quaternion)))
                 for f in frames]
        return self.ser(self.TF(transforms=items), "tf2_msgs/msg/TFMessage")

    def _q(self, wxyz: np.ndarray) -> Any:
        return self.Q(x=float(wxyz[1]), y=float(wxyz[2]), z=float(wxyz[3]), w=float(wxyz[0]))

    def string(self, text: str) -> bytes:
        return self.ser(self.String(data=text), "std_msgs/msg/String")

    def marker(self, stamp_ns: int, frame: str, ns: str, ident: int, kind: int,
               points: Sequence[Sequence[float]] | None = None,
               scale: tuple[float, float, float] = (0.02, 0.04, 0.06),
               rgba: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0),
               text: str = "", position: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Any:
        pts = [self.P(x=float(a), y=float(b), z=float(c)) for a, b, c in (points or [])]
        return self.Marker(
            header=self.header(stamp_ns, frame), ns=ns, id=ident, type=kind,
            action=0,                                             # ADD
            pose=self.Pose(position=self.P(x=position[0], y=position[1], z=position[2]),
                           orientation=self.Q(x=0.0, y=0.0, z=0.0, w=1.0)),
            scale=self.V3(x=scale[0], y=scale[1], z=scale[2]),
            color=self.Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]),
            lifetime=self.Dur(sec=0, nanosec=0), frame_locked=True, points=pts, colors=[],
            texture_resource="", texture=self.Image(header=self.header(0, ""), format="",
                                                     data=np.zeros(0, dtype=np.uint8)),
            uv_coordinates=[], text=text, mesh_resource="",
            mesh_file=self.MeshFile(filename="", data=np.zeros(0, dtype=np.uint8)),
            mesh_use_embedded_materials=False)

    def markers(self, items: list[Any]) -> bytes:
        return self.ser(self.MA(markers=items), "visualization_msgs/msg/MarkerArray")


@dataclass
class VizResult:
    """What :func:`write_viz` wrote: the file, steps, messages per topic."""

    path: Path
    steps: int
    counts: dict[str, int]


def _series(bag: Path, info: dict[str, Any]) -> Iterator[tuple[int, dict[str, Any]]]:
    """Per stamp (in order), the decoded messages of the topics the viz needs."""
    from eely_bringup.analysis import messages_of_run

    world = "world" in info
    wanted = {T.GROUND_TRUTH_ODOMETRY if world else T.ODOMETRY,
              T.GROUND_TRUTH_JOINTS if world else T.JOINTS, T.HEAD, T.ACTUATORS,
              T.REFERENCE_HEAD, T.SUPERVISOR_STATUS, T.CONTROLLER_STATUS}
    if world:
        wanted.add(T.APPLIED_ACTUATORS)
    odom = T.GROUND_TRUTH_ODOMETRY if world else T.ODOMETRY
    joints = T.GROUND_TRUTH_JOINTS if world else T.JOINTS
    margin = STREAM_MARGIN_STEPS * round(float(info.get("step_s", 0.002)) * 1e9)
    rows: dict[int, dict[str, Any]] = {}

    def ready(upto: float) -> Iterator[tuple[int, dict[str, Any]]]:
        for stamp in sorted(s for s in rows if s <= upto):
            row = rows.pop(stamp)
            if odom in row and joints in row and T.HEAD in row:
                row["_odom"], row["_joints"] = row[odom], row[joints]
                yield stamp, row

    latest = -1
    for topic, stamp, vals in messages_of_run(bag, info, topics=wanted):
        if vals is None:
            continue
        rows.setdefault(stamp, {})[topic] = vals
        if stamp > latest + margin:         # the bag is in log-time order: older rows are
            latest = stamp                  # complete (streamed: memory stays flat)
            yield from ready(stamp - margin)
    yield from ready(float("inf"))


def _finite(row: dict[str, Any], topic: str) -> np.ndarray | None:
    got = row.get(topic)
    if got is None:
        return None
    u = np.asarray(got["effort"], dtype=float)
    return u if np.all(np.isfinite(u)) else None


def write_viz(run_dir: str | Path, out: str | Path | None = None, path_every: int = 50,
              model: EelyModel | None = None) -> VizResult:
    """Write ``viz.mcap`` (module docstring) from a run's bag; returns what it wrote.

    ``out``: the MCAP file to write (default ``RUN/viz.mcap``; never overwritten). It is
    a single MCAP file with its schemas (Foxglove opens it as it is; rosbags and mcap read
    it); it is written as a rosbag2 bag beside it, then moved into place.
    """
    run_dir = Path(run_dir)
    bag = run_dir / "bag" if (run_dir / "bag").is_dir() else run_dir
    info = read_run_info(bag)
    if "joint_names" not in info:
        raise BagError(f"{bag}: no eely run description in this bag")
    if path_every < 1:
        raise BagError(f"path_every: must be an integer >= 1, got {path_every}")
    model = load_model() if model is None else model
    dest = Path(out) if out is not None else run_dir / "viz.mcap"
    if dest.exists():
        raise BagError(f"{dest}: already exists (never overwritten)")
    tmp = dest.with_name(f".{dest.stem}-writing")
    if tmp.exists():
        shutil.rmtree(tmp)
    msgs = _Messages()
    maker = MarkerMaker(model, info.get("sigma_min"))
    counts = dict.fromkeys(VIZ_TOPICS, 0)
    path: list[tuple[float, float, float]] = []
    ref_path: list[tuple[float, float, float]] = []
    steps = 0
    with BagWriter(tmp, VIZ_TOPICS) as w:
        w.add_run_info({**info, "viz_of": str(bag)})
        first = True
        for stamp, row in _series(bag, info):
            if first:
                w.write(ROBOT_DESCRIPTION, stamp, msgs.string(urdf_xml(model.params)))
                w.write(TF_STATIC, stamp, msgs.tf(stamp, static_frames(model)))
                counts[ROBOT_DESCRIPTION] += 1
                counts[TF_STATIC] += 1
                first = False
            pose = np.asarray(row["_odom"]["pose"])
            t_b, p_b = pose[0:3], np.array([pose[6], pose[3], pose[4], pose[5]])
            q = np.asarray(row["_joints"]["position"])
            ref = row.get(T.REFERENCE_HEAD)
            ref_v = None if ref is None else np.asarray(ref["positions"])
            w.write(TF, stamp, msgs.tf(stamp, moving_frames(model, t_b, p_b, q, ref_v)))
            sup = row.get(T.SUPERVISOR_STATUS)
            w.write(MARKERS, stamp, maker.markers(VizState(
                stamp, t_b, p_b, q,
                _finite(row, T.ACTUATORS), _finite(row, T.APPLIED_ACTUATORS), ref_v,
                None if sup is None else int(np.asarray(sup["position"])[0]))))
            counts[TF] += 1
            counts[MARKERS] += 1
            head = np.asarray(row[T.HEAD]["pose"])
            if steps % path_every == 0:
                path.append((float(head[0]), float(head[1]), float(head[2])))
                if ref_v is not None:
                    ref_path.append((float(ref_v[0]), float(ref_v[1]), float(ref_v[2])))
                strips = [msgs.marker(stamp, T.WORLD_FRAME, "head_path", 0, LINE_STRIP, path,
                                      (0.02, 0.0, 0.0), (0.1, 0.6, 1.0, 1.0))]
                if ref_path:
                    strips.append(msgs.marker(stamp, T.WORLD_FRAME, "reference_path", 0, LINE_STRIP,
                                              ref_path, (0.015, 0.0, 0.0),
                                              (1.0, 0.3, 0.3, 1.0)))
                w.write(PATH, stamp, msgs.markers(strips))
                counts[PATH] += 1
            steps += 1
    if steps == 0:
        shutil.rmtree(tmp)
        raise BagError(f"{bag}: no complete state (odometry, joints and head) to show")
    (tmp / f"{tmp.name}.mcap").rename(dest)
    shutil.rmtree(tmp)
    return VizResult(dest, steps, counts)


@dataclass(frozen=True)
class VizState:
    """What one step's markers show (world_ned, SI units).

    Attributes
    ----------
    stamp_ns : the state's stamp.
    t_b, p_b : base position [m] and quaternion [w, x, y, z].
    q : joint angles [rad].
    command : (n_u,) commanded actuators [N, N m], or None.
    delivered : (n_u,) delivered actuators (a world), or None.
    head_reference : ``[x y z roll pitch yaw]`` [m, rad], or None.
    mode : the supervisor's mode, or None.
    """

    stamp_ns: int
    t_b: np.ndarray
    p_b: np.ndarray
    q: np.ndarray
    command: np.ndarray | None = None
    delivered: np.ndarray | None = None
    head_reference: np.ndarray | None = None
    mode: int | None = None


class MarkerMaker:
    """One step's ``/eely/viz/markers`` from a :class:`VizState`, in world_ned coordinates.

    The snake (a line strip through the link origins to the head's tip), an arrow per
    thruster from its point along its axis, ``NEWTONS_TO_METRES`` per newton (commanded;
    delivered too in a world), the head set-point's axes (0.3 m) and sigma (from the joint
    angles, the nominal model) with its bound and the mode as text above the head. World
    coordinates need no tf: the file writer and the live node (:mod:`eely_bringup.viz_node`)
    publish the same bytes for the same state.
    """

    def __init__(self, model: EelyModel, sigma_min: float | None = None) -> None:
        self.model = model
        self.sigma_min = sigma_min
        self.msgs = _Messages()
        p = model.params
        self._th_link = [t.link for t in p.thrusters]
        self._th_pos = [np.asarray(t.position, dtype=float) for t in p.thrusters]
        self._th_dir = [np.asarray(t.direction, dtype=float) for t in p.thrusters]
        self._tip = p.links[-1].length

    def markers(self, st: VizState) -> bytes:
        """The serialized MarkerArray of one step."""
        from eely_model.lie import quat_to_rot

        m, frame, stamp = self.msgs, T.WORLD_FRAME, st.stamp_ns
        pos, rot = self.model.link_poses(st.t_b, st.p_b, st.q)
        chain = [tuple(map(float, x)) for x in pos]
        chain.append(tuple(map(float, pos[-1] + rot[-1][:, 0] * self._tip)))
        items = [m.marker(stamp, frame, "snake", 0, LINE_STRIP, chain, (0.18, 0.0, 0.0),
                          (0.95, 0.75, 0.1, 1.0))]
        for ns, u, scale, rgba in (("thrust_command", st.command, (0.02, 0.04, 0.06),
                                    (1.0, 0.5, 0.0, 0.9)),
                                   ("thrust_delivered", st.delivered, (0.015, 0.03, 0.05),
                                    (0.2, 0.9, 0.2, 0.9))):
            if u is None or not np.all(np.isfinite(u)):
                continue
            for k, (i, r_k, d_k) in enumerate(zip(self._th_link, self._th_pos, self._th_dir,
                                                  strict=True)):
                start = pos[i] + rot[i] @ r_k
                end = start + rot[i] @ d_k * (float(u[k]) * NEWTONS_TO_METRES)
                items.append(m.marker(stamp, frame, ns, k, ARROW,
                                      [tuple(map(float, start)), tuple(map(float, end))],
                                      scale, rgba))
        if st.head_reference is not None:
            ref = np.asarray(st.head_reference, dtype=float)
            r_d = quat_to_rot(rpy_to_quat(ref[3:6]))
            for k, rgba in enumerate(((1.0, 0.0, 0.0, 1.0), (0.0, 1.0, 0.0, 1.0),
                                      (0.0, 0.0, 1.0, 1.0))):
                end = ref[0:3] + r_d[:, k] * 0.3
                items.append(m.marker(stamp, frame, "head_reference_axes", k, ARROW,
                                      [tuple(map(float, ref[0:3])), tuple(map(float, end))],
                                      (0.015, 0.03, 0.04), rgba))
        sigma = float(self.model.index_and_gradient(np.asarray(st.q, dtype=float))[0])
        bound = "" if self.sigma_min is None else f" (min {self.sigma_min:g})"
        mode = "" if st.mode is None else f", mode {st.mode}"
        above = pos[-1] + np.array([0.0, 0.0, -0.35])           # NED: up is -z
        items.append(m.marker(stamp, frame, "sigma", 0, TEXT_VIEW_FACING, None,
                              (0.0, 0.0, 0.12), (1.0, 1.0, 1.0, 1.0),
                              f"sigma {sigma:.4f}{bound}{mode}",
                              (float(above[0]), float(above[1]), float(above[2]))))
        return m.markers(items)
