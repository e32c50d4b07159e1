"""Laws the plugin tests register through a fake distribution's entry points."""

from __future__ import annotations

import numpy as np

from eely_osf_controller.laws import ControlLaw, LawInputs


class PdLaw(ControlLaw):
    """PD with model compensation in plain numpy: the study's PID without its integral."""

    name = "pd"
    uses_model = True
    gain_ranges = {"kp": "[0, inf)", "kd": "[0, inf)", "k_dis": "[0, inf)"}
    default_gains = {
        "head": {"kp": 400.0, "kd": 20.0, "k_dis": 4.0},
        "joints": {"kp": 25.0, "kd": 2.5, "k_dis": 4.0},
        "sigma": {"kp": 30.0, "kd": 2.0, "k_dis": 4.0},
    }

    def force(self, inp: LawInputs) -> np.ndarray:
        """``f = M_x (-K_p e - K_d e_dot - h + J M^-1 (C zeta + D zeta + g))`` [8.1]."""
        g, r = self.gains, inp.rows
        a = -(g["kp"][r] * inp.e + g["kd"][r] * inp.e_dot)
        return np.asarray(inp.lam @ (a - inp.h + inp.jmn))


class MisnamedLaw(PdLaw):
    """A law registered under another name than its own."""

    name = "something_else"


class IncompleteLaw(PdLaw):
    """A law whose default gains miss one of its gains."""

    name = "incomplete"
    default_gains = {"head": {"kp": 1.0, "kd": 1.0}}


class NegativeLaw(PdLaw):
    """A law whose default gain is out of its range."""

    name = "negative"
    default_gains = {"head": {"kp": -1.0, "kd": 1.0, "k_dis": 0.0}}


class WrongShapeLaw(PdLaw):
    """A law that returns a force of the wrong shape."""

    name = "wrong_shape"

    def force(self, inp: LawInputs) -> np.ndarray:
        """One value too many."""
        return np.zeros(inp.e.size + 1)
