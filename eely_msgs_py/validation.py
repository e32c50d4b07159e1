"""The checks behind the decoders (:mod:`eely_msgs_py.codec`): limits, names, arrays, stamps.

Each raises :class:`~eely_msgs_py.errors.MessageError` naming the topic, the field and
what is allowed. Names may come in any order (they are matched to the contract's order);
unknown, missing or repeated names, wrong array lengths, NaN/Inf and absurd magnitudes are
rejected; :class:`StampGuard` rejects stamps that do not increase.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from eely_msgs_py.errors import MessageError

NS = 1_000_000_000


@dataclass(frozen=True)
class InputLimits:
    """Magnitudes beyond which an input is absurd (rejected).

    Attributes
    ----------
    max_thrust : thruster force [N].
    max_torque : joint torque [N m].
    max_position : |position| of the base [m].
    max_speed : |linear or angular velocity| of the base and |joint rate| [m/s, rad/s].
    max_joint_angle : |joint angle| [rad].
    """

    max_thrust: float = 1000.0
    max_torque: float = 1000.0
    max_position: float = 1e4
    max_speed: float = 100.0
    max_joint_angle: float = 4.0 * math.pi


def stamp_ns(header: Any, topic: str) -> int:
    """``header.stamp`` as integer nanoseconds (sec >= 0, 0 <= nanosec < 1e9)."""
    sec = int(header.stamp.sec)
    nsec = int(header.stamp.nanosec)
    if sec < 0 or not 0 <= nsec < NS:
        raise MessageError(f"{topic}.header.stamp: must have sec >= 0 and nanosec in "
                           f"[0, 1e9), got sec={sec}, nanosec={nsec}")
    return sec * NS + nsec


class StampGuard:
    """Rejects stamps that do not increase strictly (per topic or message stream)."""

    def __init__(self, topic: str) -> None:
        self.topic = topic
        self.last: int | None = None

    def check(self, stamp: int) -> None:
        """Raise if ``stamp`` [ns] does not follow the last accepted one; else accept it."""
        if self.last is not None and stamp <= self.last:
            raise MessageError(f"{self.topic}.header.stamp: must increase, got {stamp} ns "
                               f"after {self.last} ns")
        self.last = stamp


def name_order(names: Sequence[str], expected: Sequence[str], topic: str,
               field: str = "name") -> np.ndarray:
    """Index array mapping the contract's order onto the message's order."""
    names = [str(n) for n in names]
    seen = set()
    for n in names:
        if n in seen:
            raise MessageError(f"{topic}.{field}: {n!r} appears twice")
        seen.add(n)
        if n not in expected:
            raise MessageError(f"{topic}.{field}: unknown name {n!r}; expected "
                               f"{', '.join(expected)}")
    missing = [n for n in expected if n not in seen]
    if missing:
        raise MessageError(f"{topic}.{field}: missing {', '.join(missing)}")
    index = {n: i for i, n in enumerate(names)}
    return np.array([index[n] for n in expected], dtype=np.int64)


UNBOUNDED = 1e300
"""Stand-in bound of a finite but otherwise unbounded value: ``|v| <= UNBOUNDED`` is false
for NaN and Inf, so one comparison checks finiteness and magnitude together."""


def within(a: np.ndarray, limit: float | np.ndarray) -> bool:
    """Whether every entry of ``a`` is finite and within ``limit`` (one vector comparison)."""
    return bool((np.abs(a) <= np.minimum(limit, UNBOUNDED)).all())


def checked_array(values: Any, n: int, topic: str, field: str,
                  names: Sequence[str] | None = None,
                  limit: float | Sequence[float] | np.ndarray = math.inf) -> np.ndarray:
    """``values`` as an (n,) float array: n entries, finite, ``|v| <= limit`` (per entry).

    Raises naming ``topic.field[i] (name)`` and what is allowed.
    """
    a = np.asarray(values, dtype=float).reshape(-1)
    if a.size == n and within(a, limit if isinstance(limit, float | int)
                              else np.asarray(limit)):
        return a                              # the common case; the checks below explain
    if a.size != n:
        raise MessageError(f"{topic}.{field}: expected {n} values, got {a.size}")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        i = int(bad[0])
        label = f" ({names[i]})" if names else ""
        raise MessageError(f"{topic}.{field}[{i}]{label}: must be finite, got {a[i]}")
    lim = np.broadcast_to(np.asarray(limit, dtype=float), a.shape)
    over = np.flatnonzero(np.abs(a) > lim)
    if over.size:
        i = int(over[0])
        label = f" ({names[i]})" if names else ""
        raise MessageError(f"{topic}.{field}[{i}]{label}: |{a[i]:g}| exceeds the allowed "
                           f"{lim[i]:g}")
    return a
