"""The simulated Eely: plant stepping and lockstep gating (pure); the simulator node is separate."""

from eely_sim_node.lockstep import SANE_LIMITS, LockstepPlant, diverged
from eely_sim_node.plant import Plant, PlantSample

__all__ = ["SANE_LIMITS", "LockstepPlant", "Plant", "PlantSample", "diverged"]
