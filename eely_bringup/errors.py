"""Exceptions of the bring-up package (runs, reports); scenario errors come from eely_model."""

from __future__ import annotations

from eely_model.errors import EelyModelError, ScenarioError

__all__ = ["RunError", "ScenarioError"]


class RunError(EelyModelError, RuntimeError):
    """A run could not complete (diverged, interrupted); its directory keeps what it wrote."""
