"""The simulated vehicle: fixed-step plant with optional disturbances (SPEC 1).

:class:`Plant` owns simulated time as an integer step count (stamp ``k h`` in ns), so that
every run path stamps the same instants exactly, and integrates the model with one
Bogacki-Shampine step per control step, the command held over the step (zero-order hold).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from eely_model import ConstantCurrent, EelyModel, StateError, load_model
from eely_model.scenario import NS_PER_S, Scenario, initial_state, seconds, step_ns


class PlantSample(NamedTuple):
    """The plant at one step: stamp [ns], time [s] and state x (n_x,)."""

    step: int
    stamp_ns: int
    t: float
    x: np.ndarray


class Plant:
    """Fixed-step simulator of the vehicle.

    Parameters
    ----------
    model : the plant's model (carries the ocean current, if any).
    x0 : (n_x,) initial state.
    h : step [s]; must be a whole number of nanoseconds.
    """

    def __init__(self, model: EelyModel, x0: np.ndarray, h: float) -> None:
        try:
            h_ns = step_ns(h)
        except ValueError as exc:
            raise StateError(str(exc)) from exc
        self.model = model
        self.h = h_ns / NS_PER_S
        self.h_ns = h_ns
        self.x0 = np.array(x0, dtype=float)
        if self.x0.shape != (model.n_state,) or not np.all(np.isfinite(self.x0)):
            raise StateError(f"x0: expected {model.n_state} finite values")
        self.k = 0
        self.x = self.x0.copy()

    @classmethod
    def from_scenario(cls, scenario: Scenario, model: EelyModel | None = None) -> Plant:
        """The plant of a scenario: its initial state and step, in its current.

        ``model`` (default: the shipped parameters in the scenario's constant current) is
        the plant's own model, a separate instance from the controller's.
        """
        if model is None:
            model = load_model(current=ConstantCurrent(scenario.current))
        return cls(model, initial_state(model, scenario), scenario.step)

    @property
    def stamp_ns(self) -> int:
        """Stamp of the current step [ns]."""
        return self.k * self.h_ns

    def reset(self) -> None:
        """Back to the initial state at step 0."""
        self.k = 0
        self.x = self.x0.copy()

    def sample(self) -> PlantSample:
        """The current step, stamp and state (a copy)."""
        stamp = self.k * self.h_ns
        return PlantSample(self.k, stamp, seconds(stamp), self.x.copy())

    def advance(self, u: np.ndarray) -> None:
        """Integrate from step k to k + 1 with the command ``u`` (n_u,) held."""
        t = seconds(self.k * self.h_ns)
        self.x = self.model.step(t, self.x, u, self.h)
        self.k += 1
