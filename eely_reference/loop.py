"""The reference side of the lockstep loop: which references each simulator tick brings.

Pure and stamp-driven: the reference node calls :meth:`ReferenceTicker.tick` on every
``/clock`` tick and publishes what it returns; the in-process runner calls the same method
on every step. The references depend on time alone, so they may go out ``lead`` steps
ahead: tick k brings those of steps k + 1 .. k + lead not out yet (the first tick also its
own), and the controller has them before it needs them. None is produced past the
scenario's last step.

With ``batch`` > 1 the generator runs ``batch`` steps ahead in one call per channel
(:meth:`ReferenceGenerator.run`) and the ticker hands them out stamp by stamp: the same
references, bit for bit, for a fraction of the calls (the in-process runner's choice). A
tick that skips stamps finds the generator where it would have been without the batch: the
filters are put back to their states before the first unused reference.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping

import numpy as np

from eely_model.scenario import Scenario, seconds
from eely_reference.errors import ReferenceError
from eely_reference.filter import FilterOutput
from eely_reference.generator import ReferenceGenerator

MAX_LEAD = 1000
"""Largest lead [steps]."""
MAX_BATCH = 4096
"""Largest batch [steps]."""
KEEP_STEPS = 4
"""References produced are held this many steps behind the last tick, to answer repeats."""


def block_references(outputs: Mapping[str, np.ndarray], j: int) -> dict[str, FilterOutput]:
    """Row ``j`` of :meth:`ReferenceTicker.tick_block`'s references, as its tick brings it.

    Channel -> :class:`~eely_reference.filter.FilterOutput` of views of the rows.
    """
    return {name: FilterOutput(out[j, 0], out[j, 1], out[j, 2])
            for name, out in outputs.items()}


class ReferenceTicker:
    """Turns simulator ticks into stamped references (module docstring).

    Parameters
    ----------
    generator : the reference generator (advanced one step per reference produced).
    h_ns : step [ns].
    steps : number of steps of the run (references for stamps ``0 .. (steps - 1) h``).
    lead : steps ahead, in [0, :data:`MAX_LEAD`].
    batch : steps the generator runs per call, in [1, :data:`MAX_BATCH`] (module docstring).
    """

    def __init__(self, generator: ReferenceGenerator, h_ns: int, steps: int,
                 lead: int = 0, batch: int = 1) -> None:
        if not isinstance(lead, int) or isinstance(lead, bool) or not 0 <= lead <= MAX_LEAD:
            raise ReferenceError("lead", f"must be an integer in [0, {MAX_LEAD}], got {lead!r}")
        if (not isinstance(batch, int) or isinstance(batch, bool)
                or not 1 <= batch <= MAX_BATCH):
            raise ReferenceError("batch", f"must be an integer in [1, {MAX_BATCH}], got "
                                 f"{batch!r}")
        if h_ns <= 0 or steps < 1:
            raise ReferenceError("steps", f"need h > 0 and at least one step, got h = {h_ns} "
                                 f"ns, {steps} steps")
        self.generator = generator
        self.h_ns = int(h_ns)
        self.end_ns = int(steps) * self.h_ns
        self.lead = lead
        self.batch = batch
        self._ahead: deque[tuple[int, dict[str, FilterOutput], int]] = deque()
        """Produced, not handed out yet: ``(stamp, references, k)``, with ``_states[.][k]``
        the filter states before the reference."""
        self._states: dict[str, np.ndarray] = {}
        self.next_ns: int | None = None
        """The next stamp to produce (None before the first tick)."""
        self.last_tick: int | None = None
        self._recent: dict[int, dict[str, FilterOutput]] = {}
        self._block: tuple[int, int, dict[str, np.ndarray], dict[str, np.ndarray],
                           tuple[int | None, int | None,
                                 dict[int, dict[str, FilterOutput]]]] | None = None
        """The last :meth:`tick_block`: first stamp, count, outputs, states, and the last
        tick, the next stamp and what was held for repeats before it (for :meth:`rewind`)."""

    @classmethod
    def from_scenario(cls, scenario: Scenario, generator: ReferenceGenerator,
                      lead: int = 0, batch: int = 1) -> ReferenceTicker:
        """The ticker of a scenario's step and duration."""
        return cls(generator, scenario.step_ns, scenario.steps, lead, batch)

    def reset(self) -> None:
        """Back to the start (the generator too)."""
        self.generator.reset()
        self.next_ns = None
        self.last_tick = None
        self._recent.clear()
        self._ahead.clear()
        self._block = None

    def tick(self, stamp_ns: int) -> list[tuple[int, dict[str, FilterOutput]]]:
        """References brought by the tick stamped ``stamp_ns``: ``[(stamp, refs), ...]``.

        A tick after the last one brings what is new: the stamps not produced yet up to
        ``lead`` steps ahead (after a gap in the ticks, production resumes at the tick's own
        stamp; the filter is advanced once per reference produced, as in the runner). A
        tick at or before the last one (a repeat: the real tick after a foreign one of the
        same stamp took its place) brings again the references of its stamp and the
        ``lead`` next ones that are still held, unchanged.
        """
        if self.last_tick is not None and stamp_ns <= self.last_tick:
            return [(s, self._recent[s]) for s in
                    range(stamp_ns, stamp_ns + (self.lead + 1) * self.h_ns, self.h_ns)
                    if s in self._recent]
        self.last_tick = stamp_ns
        upto = stamp_ns + self.lead * self.h_ns         # max(stamp, min(stamp + lead h,
        if upto > self.end_ns - self.h_ns:               #     last stamp)), without calls
            upto = self.end_ns - self.h_ns
        if upto < stamp_ns:
            upto = stamp_ns
        nxt = self.next_ns
        if nxt is None or nxt < stamp_ns:
            nxt = stamp_ns
        out = []
        while nxt <= upto:
            refs = self._produce(nxt)
            out.append((nxt, refs))
            self._recent[nxt] = refs
            nxt += self.h_ns
        self.next_ns = nxt
        recent = self._recent
        if len(recent) > KEEP_STEPS + self.lead + 1:   # drop what fell behind: the stamps
            oldest = stamp_ns - KEEP_STEPS * self.h_ns   # came in increasing order
            while recent and (first := next(iter(recent))) < oldest:
                del recent[first]
        return out

    def tick_block(self, stamp_ns: int, count: int) -> dict[str, np.ndarray]:
        """The references of ``count`` ticks, stamped ``stamp_ns`` and the next ones, at once.

        Per channel an array (count, 3, n): row k is the ``(value, rate, accel)`` the tick
        of ``stamp_ns + k h`` would bring, bit for bit, and the ticker is left as those
        ticks leave it (the generator advanced past the last, the last ones held for
        repeats). One kernel call per channel and no object per stamp: the in-process
        runner's compiled blocks. Only without lead (each tick brings its own stamp) and
        for stamps after the last tick, within the run.

        Raises
        ------
        ReferenceError
            ``lead`` not 0, ``stamp_ns`` not after the last tick, or ``count`` not in
            [1, the stamps left].
        """
        if self.lead != 0:
            raise ReferenceError("lead", f"tick_block needs lead 0, got {self.lead}")
        if self.last_tick is not None and stamp_ns <= self.last_tick:
            raise ReferenceError("stamp_ns", f"must be after the last tick {self.last_tick} "
                                 f"ns, got {stamp_ns} ns")
        left = (self.end_ns - stamp_ns) // self.h_ns
        if not isinstance(count, int) or isinstance(count, bool) or not 1 <= count <= left:
            raise ReferenceError("count", f"must be an integer in [1, {left}] (the stamps "
                                 f"left from {stamp_ns} ns), got {count!r}")
        ahead = self._ahead
        if ahead:                                  # back to before the first unused one
            k = ahead[0][2]
            self.generator.restore({name: st[k] for name, st in self._states.items()})
            ahead.clear()
        last = stamp_ns + (count - 1) * self.h_ns
        stamps = range(stamp_ns, last + 1, self.h_ns)
        outputs, states = self.generator.run_arrays([seconds(s) for s in stamps])
        self._block = (stamp_ns, count, outputs, states,
                       (self.last_tick, self.next_ns, dict(self._recent)))
        self._held_after(stamp_ns, outputs, last)
        return outputs

    def rewind(self, stamp_ns: int) -> None:
        """Undo the ticks of the last :meth:`tick_block` from ``stamp_ns`` on.

        The ticker is left as the block's ticks before ``stamp_ns`` leave it (the
        generator back to its state before the reference of ``stamp_ns``): for a run
        that ends inside a block. ``stamp_ns`` past the block's last changes nothing.

        Raises
        ------
        ReferenceError
            no block was ticked, or ``stamp_ns`` is not one of its stamps or the one after.
        """
        if self._block is None:
            raise ReferenceError("stamp_ns", "rewind: no block of ticks to undo")
        start, count, outputs, states, before = self._block
        last_tick, next_ns, recent = before
        j, off = divmod(stamp_ns - start, self.h_ns)
        if off or not 0 <= j <= count:
            raise ReferenceError("stamp_ns", f"rewind: must be a stamp of the last block, "
                                 f"{start} to {start + count * self.h_ns} ns in steps of "
                                 f"{self.h_ns}, got {stamp_ns} ns")
        if j == count:
            return
        self.generator.restore({name: st[j] for name, st in states.items()})
        self._block = (start, j, outputs, states, before)
        self._recent = dict(recent)
        if j == 0:                                 # none of the block's ticks happened
            self.last_tick, self.next_ns = last_tick, next_ns
            return
        self._held_after(start, outputs, start + (j - 1) * self.h_ns)

    def _held_after(self, start: int, outputs: dict[str, np.ndarray], last: int) -> None:
        """The bookkeeping of a block's ticks (``outputs`` from ``start``) up to ``last``.

        The last tick, the next stamp, and the references held for repeats, as as many
        ticks leave them: those of the last :data:`KEEP_STEPS` steps and of ``last``.
        """
        self.last_tick = last
        self.next_ns = last + self.h_ns
        recent = self._recent
        oldest = last - KEEP_STEPS * self.h_ns
        for s in [s for s in recent if s < oldest]:
            del recent[s]
        for s in range(max(start, oldest), last + 1, self.h_ns):
            recent[s] = block_references(outputs, (s - start) // self.h_ns)

    def _produce(self, stamp_ns: int) -> dict[str, FilterOutput]:
        """The references of ``stamp_ns``, the generator advanced past them."""
        if self.batch == 1:
            return self.generator.step(seconds(stamp_ns))
        ahead = self._ahead
        if ahead and ahead[0][0] != stamp_ns:      # stamps skipped: back to before them
            k = ahead[0][2]
            self.generator.restore({name: st[k] for name, st in self._states.items()})
            ahead.clear()
        if not ahead:
            last = min(stamp_ns + (self.batch - 1) * self.h_ns, self.end_ns - self.h_ns)
            stamps = range(stamp_ns, max(last, stamp_ns) + 1, self.h_ns)
            refs, self._states = self.generator.run([seconds(s) for s in stamps])
            ahead.extend(zip(stamps, refs, range(len(refs)), strict=True))
        return ahead.popleft()[1]
