"""An independent rigid-body model of the same chain in pinocchio (tests and benchmarks).

pinocchio is an optional dependency (``pip install pin``); this module imports it only
when :func:`pinocchio_chain` is called. The chain has a free-flyer base (velocity
``[v; omega]`` in the base frame, as ours), one revolute joint per Eely joint with the
same axis and placement ``[l_i, 0, 0]``, and each link's rigid-body inertia. Added mass,
drag and buoyancy have no pinocchio counterpart: compare in vacuum (``rho = 0``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from eely_model.hydrodynamics import rigid_body_inertia
from eely_model.layout import layout
from eely_model.lie import skew
from eely_model.parameters import ModelParameters


def pinocchio_chain(params: ModelParameters) -> tuple[Any, Any]:
    """Return ``(model, data)`` of the rigid chain, gravity along +z (NED, down)."""
    import pinocchio as pin

    model = pin.Model()
    parent = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "base")
    model.appendBodyToJoint(parent, _inertia(pin, params, 0), pin.SE3.Identity())
    for j, joint in enumerate(params.joints):
        placement = pin.SE3(np.eye(3), np.array([params.links[j].length, 0.0, 0.0]))
        jid = model.addJoint(parent, pin.JointModelRevoluteUnaligned(np.asarray(joint.axis)),
                             placement, joint.name)
        model.appendBodyToJoint(jid, _inertia(pin, params, j + 1), pin.SE3.Identity())
        parent = jid
    model.gravity = pin.Motion(np.array([0.0, 0.0, params.environment.gravity]), np.zeros(3))
    return model, model.createData()


def pinocchio_configuration(x: np.ndarray, n_q: int) -> tuple[np.ndarray, np.ndarray]:
    """Map our state ``x`` to pinocchio's ``(q, v)`` (quaternion reordered to xyzw)."""
    lay = layout(n_q)
    quat = x[lay.p_b] / np.linalg.norm(x[lay.p_b])
    q = np.concatenate([x[lay.t_b], quat[1:4], quat[0:1], x[lay.q]])
    v = np.asarray(x[lay.zeta], dtype=float).copy()
    return q, v


def _inertia(pin: Any, params: ModelParameters, i: int) -> Any:
    link = params.links[i]
    m_rb = rigid_body_inertia(link)
    r_g = np.asarray(link.center_of_gravity, dtype=float)
    s_g = skew(r_g)
    i_c = m_rb[3:, 3:] + link.mass * s_g @ s_g
    return pin.Inertia(link.mass, r_g, i_c)
