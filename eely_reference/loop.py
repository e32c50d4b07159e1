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
