"""Fixed-layout CDR (little endian) templates for the run's messages.

Every topic of a run has a constant layout: its frame ids, name lists and array lengths
never change during the run, so a message is constant byte runs (encapsulation header,
strings, counts, padding) interleaved with value slots (a stamp, float64 arrays). A
:class:`CdrTemplate` lays that out once; :meth:`encode` then joins bytes and
:meth:`decode` reads the slots at their fixed offsets. The bytes are
what a ROS 2 CDR serializer produces for the same values, byte for byte against
``rosbags`` (which zeroes padding) and up to the padding bytes against rclpy's fastcdr
(tests check both); the nodes publish these bytes, so both run paths record the same.
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from eely_msgs_py.errors import MessageError

ENCAPSULATION = b"\x00\x01\x00\x00"
"""CDR little-endian encapsulation header."""
TIME = struct.Struct("<iI")
"""A ``builtin_interfaces/Time``: int32 sec, uint32 nanosec."""
_NS = 1_000_000_000


def stamp_to_time(stamp_ns: int) -> tuple[int, int]:
    """``(sec, nanosec)`` of a stamp [ns] (``builtin_interfaces/Time``)."""
    sec, nsec = divmod(int(stamp_ns), _NS)
    return sec, nsec


@dataclass(frozen=True)
class _Slot:
    name: str
    kind: str          # "time" or "f64"
    size: int          # number of float64 values (f64), 8 bytes for time
    offset: int        # byte offset in the whole message (header included)


class CdrTemplate:
    """Builder and codec of one fixed message layout.

    Build with the ``add_*`` methods in field order, then :meth:`encode` values in slot
    order and :meth:`decode` bytes into a dict of slot values.

    Parameters
    ----------
    name : used in error messages (the topic).
    """

    def __init__(self, name: str) -> None:
        self.name = name
        self._parts: list[bytes] = []
        self._cur = bytearray(ENCAPSULATION)
        self._mask = bytearray(b"\x01" * len(ENCAPSULATION))   # 0 = padding (any value)
        self._masks: list[tuple[int, bytes, bytes]] = []       # (offset, bytes, mask)
        self._start = 0
        self._slots: list[_Slot] = []
        self._pos = 0                      # offset after the encapsulation header

    # -- layout
    def _changed(self) -> None:
        """Forget what the codec caches of the layout (it is being built further)."""
        for cache in ("_run_cache", "_constant_cache", "_image_cache", "_decode_cache",
                      "_bytes_cache"):
            self.__dict__.pop(cache, None)

    def _align(self, n: int) -> None:
        self._changed()
        pad = (-self._pos) % n
        self._cur += b"\x00" * pad
        self._mask += b"\x00" * pad
        self._pos += pad

    def _raw(self, data: bytes) -> None:
        self._changed()
        self._cur += data
        self._mask += b"\x01" * len(data)
        self._pos += len(data)

    def add_u32(self, value: int) -> CdrTemplate:
        """A constant uint32."""
        self._align(4)
        self._raw(struct.pack("<I", value))
        return self

    def add_string(self, text: str) -> CdrTemplate:
        """A constant string."""
        data = text.encode() + b"\x00"
        self.add_u32(len(data))
        self._raw(data)
        return self

    def add_strings(self, texts: Sequence[str]) -> CdrTemplate:
        """A constant ``string[]``."""
        self.add_u32(len(texts))
        for t in texts:
            self.add_string(t)
        return self

    def _slot(self, name: str, kind: str, size: int) -> None:
        self._changed()
        self._parts.append(bytes(self._cur))
        self._masks.append((self._start, bytes(self._cur), bytes(self._mask)))
        self._cur = bytearray()
        self._mask = bytearray()
        self._slots.append(_Slot(name, kind, size, self._pos + len(ENCAPSULATION)))
        self._pos += 8 if kind == "time" else 8 * size
        self._start = self._pos + len(ENCAPSULATION)

    def add_time(self, name: str) -> CdrTemplate:
        """A ``builtin_interfaces/Time`` slot (encoded from a stamp in ns)."""
        self._align(4)
        self._slot(name, "time", 1)
        return self

    def add_f64(self, name: str, size: int, sequence: bool = True) -> CdrTemplate:
        """A float64 slot: a ``float64[]`` of ``size`` values, or a fixed ``float64[size]``."""
        if sequence:
            self.add_u32(size)
        if size > 0:
            self._align(8)
            self._slot(name, "f64", size)
        return self

    @property
    def size(self) -> int:
        """Length of an encoded message [bytes]."""
        return self._pos + len(ENCAPSULATION)

    @property
    def slots(self) -> tuple[str, ...]:
        """Slot names in encoding order."""
        return tuple(s.name for s in self._slots)

    def _tail(self) -> bytes:
        return bytes(self._cur)

    # -- codec
    def encode(self, *values: object) -> bytes:
        """Bytes of a message; one value per slot, in slot order (stamps in ns).

        The values are written into one image of the message (its constant bytes in place,
        built once) through a float64 view per slot, and the image is copied out.
        """
        if len(values) != len(self._slots):
            raise MessageError(f"{self.name}: expected {len(self._slots)} values "
                               f"({', '.join(self.slots)}), got {len(values)}")
        image, views = self._image()
        for slot, view, value in zip(self._slots, views, values, strict=True):
            if view is None:
                TIME.pack_into(image, slot.offset, *stamp_to_time(value))  # type: ignore[arg-type]
                continue
            write_slot(view, value, self.name, slot.name)
        return bytes(image)

    def _image(self) -> tuple[bytearray, list[np.ndarray | None]]:
        """The message's bytes with every slot zero, and a float64 view per float slot."""
        got = getattr(self, "_image_cache", None)
        if got is None:
            image = bytearray(self.size)
            got = self._image_cache = (image, self._lay_into(image, 0))
        return got

    def _lay_into(self, buffer: bytearray, start: int) -> list[np.ndarray | None]:
        """Copy the message with every slot zero into ``buffer[start:]``; its float views."""
        pieces: list[bytes] = []
        for part, slot in zip(self._parts, self._slots, strict=True):
            pieces.append(part)
            pieces.append(bytes(8 if slot.kind == "time" else 8 * slot.size))
        buffer[start:start + self.size] = b"".join(pieces) + self._tail()
        return [None if slot.kind == "time" else
                np.ndarray((slot.size,), dtype="<f8", buffer=buffer, offset=start + slot.offset)
                for slot in self._slots]

    def place(self, buffer: bytearray | None = None, start: int = 0) -> PlacedMessage:
        """One message of this layout laid into ``buffer`` at ``start`` (default: its own).

        Its values are then written in place (:class:`PlacedMessage`): what
        :meth:`encode` does, without building the bytes again. The in-process runner lays
        every message of a step into one buffer this way and writes it at once.
        """
        if buffer is None:
            buffer = bytearray(self.size)
        elif not 0 <= start <= len(buffer) - self.size:
            raise MessageError(f"{self.name}: {self.size} bytes do not fit at {start} of a "
                               f"buffer of {len(buffer)}")
        return PlacedMessage(self, buffer, start)

    def _runs(self) -> list[tuple[int, int, bytes]]:
        """(start, end, bytes) of every run of constant, non-padding bytes (cached)."""
        runs = getattr(self, "_run_cache", None)
        if runs is None:
            runs = []
            for offset, const, mask in [*self._masks, (self._start, self._tail(),
                                                       bytes(self._mask))]:
                i = 0
                while i < len(const):
                    if not mask[i]:
                        i += 1
                        continue
                    j = i
                    while j < len(const) and mask[j]:
                        j += 1
                    runs.append((offset + i, offset + j, const[i:j]))
                    i = j
            self._run_cache = runs
        return runs

    def matches(self, data: bytes | memoryview) -> bool:
        """Whether ``data`` has this layout.

        Every constant byte (names, frames, counts) must be equal; padding is ignored
        (serializers differ there) and at most 8 trailing bytes are allowed.
        """
        pick, constant, size = self._constants()
        if not size <= len(data) <= size + 8:
            return False
        buf = data if isinstance(data, bytes) else bytes(data)
        return pick(buf) == constant

    def _constants(self) -> tuple[Callable[[bytes], tuple[bytes, ...]], tuple[bytes, ...], int]:
        """The layout's check: one C call slicing every constant run out of a message.

        Returns the call, the runs' bytes and the message's length (cached).
        """
        got = getattr(self, "_constant_cache", None)
        if got is None:
            runs = self._runs()
            slices = [slice(a, b) for a, b, _ in runs]
            pick = operator.itemgetter(*slices, slice(0, 0), slice(0, 0))   # always a tuple
            got = self._constant_cache = (pick, (*(c for _, _, c in runs), b"", b""),
                                          self.size)
        return got

    def decode(self, data: bytes | memoryview, check: bool = False) -> dict[str, object]:
        """Slot values of a message: stamps as int ns, float64 slots as (n,) arrays.

        The length is always checked (up to 8 trailing bytes allowed, as fastcdr adds); with
        ``check`` every constant byte is compared too (:meth:`matches`).
        """
        size = self._constants()[2]
        if not size <= len(data) <= size + 8 or (check and not self.matches(data)):
            raise MessageError(f"{self.name}: the message does not have this run's layout "
                               f"({size} bytes expected, got {len(data)}: different "
                               f"names, frames or array lengths)")
        out: dict[str, object] = {}
        for name, is_time, count, offset in self._decoding():
            if is_time:
                sec, nsec = TIME.unpack_from(data, offset)
                if sec < 0 or nsec >= _NS:
                    field = "header.stamp" if name == "stamp" else name
                    raise MessageError(f"{self.name}.{field}: must have sec >= 0 and "
                                       f"nanosec in [0, 1e9), got sec={sec}, nanosec={nsec}")
                out[name] = sec * _NS + nsec
            else:
                out[name] = np.frombuffer(data, dtype="<f8", count=count, offset=offset)
        return out

    def decode_rows(self, rows: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """:meth:`matches` and :meth:`decode` of many messages of one length at once.

        Parameters
        ----------
        rows : (n, L) uint8, one message per row, ``size <= L <= size + 8``.

        Returns
        -------
        ok : (n,) bool, the rows :meth:`decode` with ``check=True`` accepts (every constant
            byte equal, every time with ``sec >= 0`` and ``nanosec < 1e9``).
        values : slot -> (n,) int64 stamps [ns] or (n, count) float64 arrays (copies), the
            same numbers :meth:`decode` gives for the rows that are ``ok``.
        """
        n, length = rows.shape
        size = self._constants()[2]
        if not size <= length <= size + 8:
            raise MessageError(f"{self.name}: rows of {length} bytes, {size} to {size + 8} "
                               f"expected")
        index, expected = self._constant_bytes()
        ok = (rows[:, index] == expected).all(axis=1)
        out: dict[str, np.ndarray] = {}
        for name, is_time, count, offset in self._decoding():
            if is_time:
                sec, nsec = _times(rows, offset)
                ok &= (sec >= 0) & (nsec < _NS)
                out[name] = sec * _NS + nsec
            else:
                out[name] = np.ascontiguousarray(
                    rows[:, offset:offset + 8 * count]).view("<f8").astype(np.float64)
        return ok, out

    def _constant_bytes(self) -> tuple[np.ndarray, np.ndarray]:
        """Offsets and values of every constant byte (:meth:`_runs`; cached)."""
        got = getattr(self, "_bytes_cache", None)
        if got is None:
            runs = self._runs()
            index = np.concatenate([np.arange(a, b) for a, b, _ in runs]
                                   or [np.empty(0, np.int64)]).astype(np.intp)
            expected = np.frombuffer(b"".join(c for _, _, c in runs), dtype=np.uint8)
            got = self._bytes_cache = (index, expected)
        return got

    def _decoding(self) -> tuple[tuple[str, bool, int, int], ...]:
        """Per slot: name, whether a time, float count, byte offset (cached)."""
        got = getattr(self, "_decode_cache", None)
        if got is None:
            got = self._decode_cache = tuple((s.name, s.kind == "time", s.size, s.offset)
                                             for s in self._slots)
        return got


def write_slot(view: np.ndarray, value: object, topic: str, name: str) -> None:
    """Write a float slot's values (any shape of its size) into its view, or say which."""
    arr = value if type(value) is np.ndarray else np.asarray(value, dtype="<f8")
    if arr.size != view.size:
        raise MessageError(f"{topic}.{name}: expected {view.size} values, got {arr.size}")
    view[:] = arr if arr.ndim == 1 else arr.reshape(-1)     # cast to float64 here


class PlacedMessage:
    """A message of one :class:`CdrTemplate`'s layout, laid into a buffer, written in place.

    Its constant bytes are copied in once (:meth:`CdrTemplate.place`); :meth:`put` then
    writes a float slot's values straight into the bytes and :meth:`stamp` every time slot,
    so that the buffer holds the message :meth:`CdrTemplate.encode` would build from the
    same values, byte for byte. A slot never written keeps zeros.

    Attributes
    ----------
    template : the layout.
    buffer, start : where the message lies (``template.size`` bytes from ``start``).
    views : float slot name -> float64 view of its values in ``buffer``.
    times : offset in ``buffer`` of each time slot.
    """

    __slots__ = ("template", "buffer", "start", "views", "times")

    def __init__(self, template: CdrTemplate, buffer: bytearray, start: int) -> None:
        self.template = template
        self.buffer = buffer
        self.start = start
        slots = template._slots
        self.views: dict[str, np.ndarray] = {
            s.name: v for s, v in zip(slots, template._lay_into(buffer, start), strict=True)
            if v is not None}
        self.times = tuple(start + s.offset for s in slots if s.kind == "time")

    def put(self, name: str, value: object) -> None:
        """Write float slot ``name`` (its size of values; any shape of that size)."""
        write_slot(self.views[name], value, self.template.name, name)

    def stamp(self, stamp_ns: int) -> None:
        """Write every time slot (the header stamp) from a stamp [ns]."""
        sec, nsec = stamp_to_time(stamp_ns)
        for offset in self.times:
            TIME.pack_into(self.buffer, offset, sec, nsec)

    def tobytes(self) -> bytes:
        """The message's bytes (a copy)."""
        return bytes(memoryview(self.buffer)[self.start:self.start + self.template.size])


def header_stamp_ns(data: bytes | memoryview) -> int:
    """Stamp [ns] of a serialized message whose first field is a Header or a Time."""
    if len(data) < 12:
        raise MessageError(f"message of {len(data)} bytes has no stamp")
    sec, nsec = TIME.unpack_from(data, 4)
    return int(sec) * _NS + int(nsec)


def header_stamps(rows: np.ndarray) -> np.ndarray:
    """:func:`header_stamp_ns` of every row of (n, L) uint8 messages (int64 [ns])."""
    if rows.shape[1] < 12:
        raise MessageError(f"messages of {rows.shape[1]} bytes have no stamp")
    sec, nsec = _times(rows, 4)
    return sec * _NS + nsec


def _times(rows: np.ndarray, offset: int) -> tuple[np.ndarray, np.ndarray]:
    """``sec`` (int32) and ``nanosec`` (uint32) of a Time at ``offset`` of each row, as int64."""
    raw = np.ascontiguousarray(rows[:, offset:offset + 8])
    return (raw.view("<i4")[:, 0].astype(np.int64), raw.view("<u4")[:, 1].astype(np.int64))
