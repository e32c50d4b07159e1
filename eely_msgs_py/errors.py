"""Exceptions of the interface package (independent of the model package's)."""

from __future__ import annotations


class ContractError(Exception):
    """Base class of every error raised by :mod:`eely_msgs_py`."""


class MessageError(ContractError, ValueError):
    """A message is malformed, or does not match the layout this package expects.

    The message names the field (e.g. ``/eely/cmd/actuators.effort``) and what was expected.
    """


class BagError(ContractError, OSError):
    """A bag cannot be written, read or recovered."""


class NodeParameterError(ContractError, ValueError):
    """A node parameter is invalid (the message names it and the allowed range)."""
