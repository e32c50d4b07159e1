"""Per-link rigid-body inertia, added mass, damping and restoring terms.

Formulas of the slender-cylinder articulated model (model-notes.md, after
Schmidt-Didlaukies, Sorensen and Pettersen 2018 and Kelasidi et al.). Each link frame is
at the proximal joint with x along the link, the link occupying x in [0, l]. Twists are
``nu = [u v w p q r]``. All resistive terms are on the left-hand side of
``M nu_dot + C nu + D nu + g = tau``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eely_model.jit import inline_kernel, kernel
from eely_model.lie import skew
from eely_model.parameters import Link, ModelParameters


def rigid_body_inertia(link: Link) -> np.ndarray:
    """``M_RB`` (6, 6) of a solid cylinder about its frame origin [kg, kg m, kg m^2].

    ``M_RB = [[m I3, -m S(r_g)], [m S(r_g), I_o]]`` with, for a solid cylinder about its
    end, ``I_o = m diag(r^2/2, r^2/4 + l^2/3, r^2/4 + l^2/3)`` (model-notes.md). When the
    centre of gravity is moved off the axis centre, ``I_o`` keeps the cylinder's inertia
    about its centre of mass, moved to the origin by the parallel-axis theorem.
    """
    m, r, length = link.mass, link.radius, link.length
    r_g = np.asarray(link.center_of_gravity, dtype=float)
    # inertia about the centre of mass, moved to the frame origin (parallel axis):
    # I_o = I_c - m S(r_g)^2; with r_g = [l/2, 0, 0] this is the about-the-end value.
    i_c = link.inertia_factor * m * np.diag([r**2 / 2, r**2 / 4 + length**2 / 12,
                                             r**2 / 4 + length**2 / 12])
    s_g = skew(r_g)
    i_o = i_c - m * s_g @ s_g
    out = np.zeros((6, 6))
    out[:3, :3] = m * np.eye(3)
    out[:3, 3:] = -m * s_g
    out[3:, :3] = m * s_g
    out[3:, 3:] = i_o
    return out


def added_mass(link: Link, rho: float) -> np.ndarray:
    """Strip-theory added mass ``M_A`` (6, 6) about the link origin (model-notes.md)."""
    length = link.length
    a = rho * np.pi * link.radius**2 * link.hydrodynamics.C_a
    alpha = link.hydrodynamics.alpha
    m_a = np.zeros((6, 6))
    m_a[0, 0] = alpha * length
    m_a[1, 1] = length
    m_a[2, 2] = length
    m_a[1, 5] = m_a[5, 1] = length**2 / 2
    m_a[2, 4] = m_a[4, 2] = -(length**2) / 2
    m_a[4, 4] = length**3 / 3
    m_a[5, 5] = length**3 / 3
    return a * m_a


def linear_damping(link: Link, rho: float) -> np.ndarray:
    """Matrix ``D_L`` (6, 6) with ``d_L = D_L nu`` (model-notes.md), ``k_L = rho r l C_dl``."""
    length, r = link.length, link.radius
    h = link.hydrodynamics
    k_l = rho * r * length * h.C_dl
    d = np.zeros((6, 6))
    d[0, 0] = h.beta
    d[1, 1] = 1.0
    d[2, 2] = 1.0
    d[1, 5] = d[5, 1] = length / 2
    d[2, 4] = d[4, 2] = -length / 2
    d[3, 3] = h.gamma * r**2
    d[4, 4] = length**2 / 3
    d[5, 5] = length**2 / 3
    return k_l * d


@dataclass(frozen=True)
class LinkArrays:
    """Per-link constants packed as arrays for the kernels (n = number of links).

    Attributes
    ----------
    mass : (n, 6, 6) ``M_i = M_RB,i + M_A,i``.
    mass_added : (n, 6, 6) ``M_A,i`` alone (the part that sees the relative velocity).
    damping_linear : (n, 6, 6) ``D_L,i``.
    drag_surge : (n,) ``1/2 rho pi r^2 C_dx`` [kg/m].
    drag_roll : (n,) ``1/2 rho pi l r^4 C_dphi`` [kg m^2].
    drag_cross : (n,) ``rho r C_dc`` [kg/m^2].
    quad_x, quad_w : (n, N) Gauss-Legendre nodes [m] and weights [m] on [0, l].
    weight, buoyancy : (n,) ``W = m g`` and ``B = ratio rho V g`` [N].
    r_g, r_b : (n, 3) centres of gravity and buoyancy in the link frame [m].
    """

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


def build_link_arrays(params: ModelParameters, quadrature_nodes: int | None = None) -> LinkArrays:
    """Pack the per-link constants of ``params`` for the kernels."""
    env = params.environment
    rho = env.rho
    nodes = quadrature_nodes if quadrature_nodes is not None else params.quadrature_nodes
    xg, wg = np.polynomial.legendre.leggauss(nodes)
    n = params.n_links
    mass_added = np.array([added_mass(link, rho) for link in params.links])
    mass = np.array([rigid_body_inertia(link) for link in params.links]) + mass_added
    lengths = np.array([link.length for link in params.links])
    radii = np.array([link.radius for link in params.links])
    coeff = [link.hydrodynamics for link in params.links]
    arrays = LinkArrays(
        mass=mass,
        mass_added=mass_added,
        damping_linear=np.array([linear_damping(link, rho) for link in params.links]),
        drag_surge=np.array([0.5 * rho * np.pi * r**2 * h.C_dx for r, h in zip(radii, coeff,
                                                                              strict=True)]),
        drag_roll=np.array([0.5 * rho * np.pi * ln * r**4 * h.C_dphi
                            for ln, r, h in zip(lengths, radii, coeff, strict=True)]),
        drag_cross=np.array([rho * r * h.C_dc for r, h in zip(radii, coeff, strict=True)]),
        quad_x=0.5 * lengths[:, None] * (xg[None, :] + 1.0),
        quad_w=0.5 * lengths[:, None] * wg[None, :],
        weight=np.array([link.mass * env.gravity for link in params.links]),
        buoyancy=np.array([env.buoyancy_ratio * rho * link.volume * env.gravity
                           for link in params.links]),
        r_g=np.array([link.center_of_gravity for link in params.links]).reshape(n, 3),
        r_b=np.array([link.center_of_buoyancy for link in params.links]).reshape(n, 3),
    )
    for a in vars(arrays).values():
        a.setflags(write=False)
    return arrays


@kernel
def link_damping(i: int, nu_r: np.ndarray, damping_linear: np.ndarray, drag_surge: np.ndarray,
                 drag_roll: np.ndarray, drag_cross: np.ndarray, quad_x: np.ndarray,
                 quad_w: np.ndarray) -> np.ndarray:
    """Damping wrench ``D_i(nu_r) nu_r = d_L + d_N`` (6,) of link ``i`` [N, N m].

    ``nu_r`` is the link's twist relative to the water in its own frame. The cross-flow
    terms integrate ``U_c(x) = sqrt((v + x r)^2 + (w - x q)^2)`` along x in [0, l] with the
    Gauss-Legendre rule of ``quad_x``/``quad_w`` (model-notes.md).
    """
    out = np.zeros(6)
    add_link_damping(i, nu_r, damping_linear, drag_surge, drag_roll, drag_cross, quad_x, quad_w,
                     out)
    return out


@inline_kernel
def add_link_damping(i: int, nu_r: np.ndarray, damping_linear: np.ndarray,
                     drag_surge: np.ndarray, drag_roll: np.ndarray, drag_cross: np.ndarray,
                     quad_x: np.ndarray, quad_w: np.ndarray, out: np.ndarray) -> None:
    """``out += D_i(nu_r) nu_r`` (:func:`link_damping`, in place, without allocating)."""
    d_l = damping_linear[i]
    for a in range(6):
        s = 0.0
        for b in range(6):                   # zero entries skipped: the same bits
            d_ab = d_l[a, b]                 # (:func:`~eely_model.dynamics.mat6_vec_pair`)
            if d_ab != 0.0:
                s += d_ab * nu_r[b]
        out[a] += s
    u, v, w, p, q, r = nu_r[0], nu_r[1], nu_r[2], nu_r[3], nu_r[4], nu_r[5]
    out[0] += drag_surge[i] * abs(u) * u
    out[3] += drag_roll[i] * abs(p) * p
    s2 = 0.0
    s3 = 0.0
    s5 = 0.0
    s6 = 0.0
    for k in range(quad_x.shape[1]):
        x = quad_x[i, k]
        vy = v + x * r
        vz = w - x * q
        uc = np.sqrt(vy * vy + vz * vz) * quad_w[i, k]
        s2 += uc * vy
        s3 += uc * vz
        s5 -= uc * x * vz
        s6 += uc * x * vy
    c = drag_cross[i]
    out[1] += c * s2
    out[2] += c * s3
    out[4] += c * s5
    out[5] += c * s6
