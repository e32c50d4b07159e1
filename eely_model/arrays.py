"""The model packed as a tuple of arrays: what every numba kernel takes.

:class:`KernelModel` is a ``NamedTuple`` so that numba passes it by reference and the
kernels read ``km.lengths``, ``km.mass`` ... by name. It is built once from validated
:class:`~eely_model.parameters.ModelParameters` and never modified.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from eely_model.hydrodynamics import build_link_arrays
from eely_model.parameters import ModelParameters


class KernelModel(NamedTuple):
    """Constant arrays of the articulated model (n links, n_q = n - 1 joints, n_t thrusters).

    Attributes
    ----------
    axes : (n_q, 3) unit joint axes.
    lengths : (n,) link lengths [m].
    mass, mass_added, damping_linear : (n, 6, 6) per-link matrices (see ``LinkArrays``).
    drag_surge, drag_roll, drag_cross : (n,) nonlinear drag factors.
    quad_x, quad_w : (n, N) cross-flow quadrature nodes and weights [m].
    weight, buoyancy : (n,) [N].
    r_g, r_b : (n, 3) [m].
    thruster_link : (n_t,) int64, 0-based carrying link.
    thruster_wrench : (n_t, 6) unit wrench ``[d; r x d]`` in the carrying link frame.
    """

    axes: np.ndarray
    lengths: np.ndarray
    mass: np.ndarray
    mass_added: np.ndarray
    damping_linear: np.ndarray
    drag_surge: np.ndarray
    drag_roll: np.ndarray
    drag_cross: np.ndarray
    quad_x: np.ndarray
    quad_w: np.ndarray
    weight: np.ndarray
    buoyancy: np.ndarray
    r_g: np.ndarray
    r_b: np.ndarray
    thruster_link: np.ndarray
    thruster_wrench: np.ndarray


def build_kernel_model(params: ModelParameters, quadrature_nodes: int | None = None) -> KernelModel:
    """Pack ``params`` into a :class:`KernelModel`."""
    la = build_link_arrays(params, quadrature_nodes)
    axes = np.array([j.axis for j in params.joints], dtype=float).reshape(params.n_joints, 3)
    wrench = np.zeros((params.n_thrusters, 6))
    for k, t in enumerate(params.thrusters):
        d = np.asarray(t.direction)
        wrench[k, :3] = d
        wrench[k, 3:] = np.cross(np.asarray(t.position), d)
    km = KernelModel(
        axes=axes,
        lengths=np.array([link.length for link in params.links], dtype=float),
        mass=la.mass, mass_added=la.mass_added, damping_linear=la.damping_linear,
        drag_surge=la.drag_surge, drag_roll=la.drag_roll, drag_cross=la.drag_cross,
        quad_x=la.quad_x, quad_w=la.quad_w, weight=la.weight, buoyancy=la.buoyancy,
        r_g=la.r_g, r_b=la.r_b,
        thruster_link=np.array([t.link for t in params.thrusters], dtype=np.int64),
        thruster_wrench=wrench,
    )
    return KernelModel(*(np.ascontiguousarray(a) for a in km))
