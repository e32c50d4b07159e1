"""The model packed as a tuple of arrays: what every numba kernel takes.

:class:`KernelModel` is a ``NamedTuple`` so that numba passes it by reference and the
kernels read ``km.lengths``, ``km.mass`` ... by name. It is built once from validated
:class:`~eely_model.parameters.ModelParameters` and never modified.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from eely_model.hydrodynamics import build_link_arrays
from eely_model.jit import kernel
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


PackedModel = tuple[np.ndarray, np.ndarray]
"""A :class:`KernelModel` as two arrays ``(floats, ints)`` (:func:`pack_kernel_model`)."""


def pack_kernel_model(km: KernelModel) -> PackedModel:
    """``km`` as two contiguous arrays, for the kernels called from Python on every step.

    numba types a tuple of 16 arrays on every call; two arrays cost far less to type.
    ``floats``: every float field raveled in field order; ``ints``: ``[n, n_t, n_quad]``
    then ``thruster_link``. :func:`unpack_kernel_model` gives the fields back as
    views, of the same numba types (the kernels that take them are the same compiled code).
    """
    floats = np.concatenate([np.ravel(a) for name, a in km._asdict().items()
                             if name != "thruster_link"]).astype(np.float64)
    ints = np.concatenate([[km.lengths.shape[0], km.thruster_link.shape[0],
                            km.quad_x.shape[1]], km.thruster_link]).astype(np.int64)
    return np.ascontiguousarray(floats), np.ascontiguousarray(ints)


@kernel
def unpack_kernel_model(floats: np.ndarray, ints: np.ndarray) -> KernelModel:
    """The :class:`KernelModel` of :func:`pack_kernel_model`'s arrays (views, no copy)."""
    n, n_t, n_quad = ints[0], ints[1], ints[2]
    n_q = n - 1
    o = 0
    axes = floats[o:o + 3 * n_q].reshape((n_q, 3))
    o += 3 * n_q
    lengths = floats[o:o + n]
    o += n
    mass = floats[o:o + 36 * n].reshape((n, 6, 6))
    o += 36 * n
    mass_added = floats[o:o + 36 * n].reshape((n, 6, 6))
    o += 36 * n
    damping_linear = floats[o:o + 36 * n].reshape((n, 6, 6))
    o += 36 * n
    drag_surge = floats[o:o + n]
    o += n
    drag_roll = floats[o:o + n]
    o += n
    drag_cross = floats[o:o + n]
    o += n
    quad_x = floats[o:o + n * n_quad].reshape((n, n_quad))
    o += n * n_quad
    quad_w = floats[o:o + n * n_quad].reshape((n, n_quad))
    o += n * n_quad
    weight = floats[o:o + n]
    o += n
    buoyancy = floats[o:o + n]
    o += n
    r_g = floats[o:o + 3 * n].reshape((n, 3))
    o += 3 * n
    r_b = floats[o:o + 3 * n].reshape((n, 3))
    o += 3 * n
    thruster_wrench = floats[o:o + 6 * n_t].reshape((n_t, 6))
    return KernelModel(axes, lengths, mass, mass_added, damping_linear, drag_surge, drag_roll,
                       drag_cross, quad_x, quad_w, weight, buoyancy, r_g, r_b,
                       ints[3:3 + n_t], thruster_wrench)
