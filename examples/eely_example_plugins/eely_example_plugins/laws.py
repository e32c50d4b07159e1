"""A boundary-layer sliding-mode law on an integral sliding surface (Slotine and Li 1991).

Per task component, with the error ``e`` and its rate ``e_dot`` (SPEC 2):

    s = e_dot + 2 lam e + mu int_0^t e dt         (Slotine and Li, section 7.1: the sliding
                                                   surface s = (d/dt + lam)^n int e, n = 2,
                                                   is mu = lam^2)
    f = -k sat(s / phi)                            (section 7.2: the boundary layer of
                                                   thickness phi replaces sgn(s))

with ``sat(y) = y`` for ``|y| <= 1``, ``sgn(y)`` beyond. With ``mu = lam^2`` the error on the
surface (s = 0) obeys ``e_dd + 2 lam e_dot + lam^2 e = 0``: critically damped, at the rate
``lam``; the integral removes a constant disturbance (a current, a buoyancy offset).
``mu = 0`` drops the integral (a set-based task, whose integrator would wind up while the
task is off: SPEC 6 keeps the laws running on its reference). Inside the layer the
law is linear (``-k s / phi``), so it does not chatter; outside it pushes with the bounded
force ``k``. Like the study's sliding-mode laws it uses no model: ``f`` is the task force
and the controller maps it through ``J^T`` and the priorities.

J.-J. E. Slotine and W. Li, Applied Nonlinear Control, Prentice Hall, 1991, chapter 7.
"""

from __future__ import annotations

import numpy as np

from eely_osf_controller.laws import ControlLaw, LawInputs


class BoundaryLayerSmc(ControlLaw):
    """Boundary-layer sliding mode on an integral sliding surface (Slotine and Li 1991)."""

    name = "blsmc"
    state_names = ("integral",)              # int e dt per component, zeroed by reset()
    uses_model = False
    gain_ranges = {"k": "[0, inf)", "phi": "(0, inf)", "lam": "[0, inf)", "mu": "[0, inf)"}
    default_gains = {                                   # mu = lam^2 (section 7.1)
        "head": {"k": 60.0, "phi": 0.5, "lam": 0.5, "mu": 0.25},   # k [N], phi [m/s]
        "joints": {"k": 4.0, "phi": 0.5, "lam": 0.5, "mu": 0.25},  # k [N m], phi [rad/s]
        "sigma": {"k": 2.0, "phi": 0.02, "lam": 1.0, "mu": 1.0},   # phi [1/s]; lam [1/s]
    }

    def force(self, inp: LawInputs) -> np.ndarray:
        """Task forces ``-k sat(s / phi)`` of the rows ``inp.rows``; the integral advances."""
        g = self.gains
        r = inp.rows
        integral = self.state["integral"][r]
        s = inp.e_dot + 2.0 * g["lam"][r] * inp.e + g["mu"][r] * integral   # section 7.1
        f = -g["k"][r] * np.clip(s / g["phi"][r], -1.0, 1.0)              # section 7.2
        self.state["integral"][r] = integral + inp.dt * inp.e             # explicit Euler
        return f
