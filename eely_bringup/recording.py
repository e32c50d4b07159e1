"""What a recorder holds of a run, topic by topic (pure: no ROS).

Any node on the run's domain can publish on a recorded topic (a tool, a careless or hostile
node), also at the stamps the run awaits, and its messages can arrive before the run's own
(whose delivery a repair can hold up). A topic's progress moves with the messages of the
run: on the step grid, within the run, after the topic's last one. What moves it by more
than one step, or to the run's end, must also be a valid message of the run by the
contract's check (as the analysis reads the bag: :func:`eely_bringup.run_data.is_run_message`),
which costs a decode, paid only on those. So another node's messages cannot end a
recording before the run's own last messages are in, and can move the progress the
simulator waits for by at most one step at a time. The run's messages every step
(states, commands, references, status) move it one step at a time for free.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass
class TopicCoverage:
    """The messages of one recorded topic: how far the run's are in.

    Parameters
    ----------
    step_ns : the run's step h [ns]; every stamp of the run is a multiple of it.
    end_ns : the latest stamp of the run on this topic [ns].
    valid : the contract's check of a message (bytes -> whether it is one of the run).

    Attributes
    ----------
    last : stamp of the last message of the run [ns] (-h: none yet).
    count : messages of the run.
    foreign : every other message.
    checked : messages that took the contract's check (jumps and the end).
    """

    step_ns: int
    end_ns: int
    valid: Callable[[bytes | memoryview], bool]
    last: int = field(init=False)
    count: int = 0
    foreign: int = 0
    checked: int = 0

    def __post_init__(self) -> None:
        self.last = -self.step_ns

    def add(self, stamp: int | None, data: bytes | memoryview) -> bool:
        """Count one received message; whether it is one of the run.

        ``stamp`` is its header stamp [ns], None for a message too short to hold one.
        """
        ours = (stamp is not None and stamp % self.step_ns == 0 and self.last < stamp
                <= self.end_ns)
        if ours and (stamp != self.last + self.step_ns or stamp == self.end_ns):
            self.checked += 1
            ours = self.valid(data)
        if ours:
            assert stamp is not None
            self.count += 1
            self.last = stamp
        else:
            self.foreign += 1
        return ours

    def end_at(self, end_ns: int) -> None:
        """The run ended early: its latest stamp on this topic is ``end_ns`` [ns]."""
        self.end_ns = min(self.end_ns, end_ns)

    @property
    def held_ns(self) -> int:
        """The stamp up to which the run's messages are here [ns] (-1: none)."""
        return max(self.last, -1)

    @property
    def complete(self) -> bool:
        """Whether the run's messages are here up to the run's end."""
        return self.last >= self.end_ns
