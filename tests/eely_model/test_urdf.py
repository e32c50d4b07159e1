"""The URDF against eely_model's kinematics (an independent check of both)."""

import io

import numpy as np
import pytest
import yourdfpy

from eely_model import load_model
from eely_model.parameters import load_parameters
from eely_model.urdf import (
    BASE_LINK,
    HEAD_LINK,
    link_frame_names,
    thruster_frame_names,
    urdf_xml,
)


@pytest.fixture(scope="module")
def robot():
    text = urdf_xml()
    return yourdfpy.URDF.load(io.StringIO(text), build_collision_scene_graph=False,
                              load_meshes=False, load_collision_meshes=False)


def test_the_urdf_parses_with_every_link_joint_and_frame(robot):
    params = load_parameters()
    names = set(robot.link_map)
    assert set(link_frame_names(params)) | {HEAD_LINK} | set(thruster_frame_names(params)) \
        == names
    revolute = [j for j in robot.robot.joints if j.type == "revolute"]
    assert [j.name for j in revolute] == [j.name for j in params.joints]
    assert robot.base_link == BASE_LINK
    total = sum(robot.link_map[f].inertial.mass for f in link_frame_names(params))
    assert total == pytest.approx(sum(link.mass for link in params.links), rel=1e-12)


def test_urdf_forward_kinematics_equal_the_model_to_1e_9(robot):
    """Seeded random joint angles: every link frame, the head and the thruster frames."""
    model = load_model()
    params = model.params
    frames = link_frame_names(params)
    rng = np.random.default_rng(21)
    for _ in range(25):
        q = rng.uniform(-1.2, 1.2, model.n_joints)
        robot.update_cfg(dict(zip([j.name for j in params.joints], q, strict=True)))
        r_rel, p_rel = model.link_placements(q)
        for i, frame in enumerate(frames):
            t = robot.get_transform(frame, BASE_LINK)
            assert np.max(np.abs(t[:3, :3] - r_rel[i])) <= 1e-9, frame
            assert np.max(np.abs(t[:3, 3] - p_rel[i])) <= 1e-9, frame
        p_h, quat_h = model.head_pose(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), q)
        t = robot.get_transform(HEAD_LINK, BASE_LINK)
        assert np.max(np.abs(t[:3, 3] - p_h)) <= 1e-9
        from eely_model.lie import quat_to_rot
        assert np.max(np.abs(t[:3, :3] - quat_to_rot(quat_h))) <= 1e-9
        for th, tf in zip(params.thrusters, thruster_frame_names(params), strict=True):
            t = robot.get_transform(tf, BASE_LINK)
            i = th.link
            want_p = p_rel[i] + r_rel[i] @ np.asarray(th.position)
            want_d = r_rel[i] @ np.asarray(th.direction)
            assert np.max(np.abs(t[:3, 3] - want_p)) <= 1e-9, tf
            assert np.max(np.abs(t[:3, 0] - want_d)) <= 1e-9, tf       # x along the thrust


def test_the_urdf_inertia_is_the_dynamics_one(robot):
    """Mass, centre of gravity and inertia per link as the model's rigid-body matrix."""
    from eely_model.hydrodynamics import rigid_body_inertia
    params = load_parameters()
    for link, frame in zip(params.links, link_frame_names(params), strict=True):
        inert = robot.link_map[frame].inertial
        m = inert.mass
        c = inert.origin[:3, 3]
        i_c = inert.inertia
        s = np.array([[0, -c[2], c[1]], [c[2], 0, -c[0]], [-c[1], c[0], 0]])
        i_o = i_c - m * s @ s                                  # parallel axis to the origin
        assert np.allclose(i_o, rigid_body_inertia(link)[3:, 3:], rtol=1e-12, atol=1e-12)
