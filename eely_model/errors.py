"""Exceptions of the vehicle model package."""

from __future__ import annotations


class EelyModelError(Exception):
    """Base class of every error raised by :mod:`eely_model`."""


class ParameterError(EelyModelError, ValueError):
    """A parameter file or value is invalid.

    The message names the offending field (e.g. ``links[2].length``) and the allowed
    range or form, so that the user can fix the file without reading the code.
    """

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        super().__init__(f"{field}: {message}")


class StateError(EelyModelError, ValueError):
    """A state, input or configuration vector has the wrong shape or is not finite."""


class ScenarioError(ParameterError):
    """A scenario file or override is invalid (the message names the field and range)."""
