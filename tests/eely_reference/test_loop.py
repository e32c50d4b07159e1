"""The reference side of the lockstep loop, without rclpy: lead, grid, end of the run."""

from __future__ import annotations

import numpy as np
import pytest

from eely_model.scenario import load_scenario
from eely_reference import (
    ReferenceError,
    ReferenceGenerator,
    ReferenceParameters,
    SetpointSchedule,
)
from eely_reference.loop import ReferenceTicker


def _ticker(lead: int, duration: float = 0.01) -> ReferenceTicker:
    sc = load_scenario("III", duration=duration)
    return ReferenceTicker.from_scenario(sc, ReferenceGenerator.from_scenario(sc), lead)


def test_each_tick_brings_the_next_steps_references():
    ticker = _ticker(lead=1)
    h = ticker.h_ns

    def stamps(stamp):
        return [s for s, _ in ticker.tick(stamp)]

    assert stamps(0) == [0, h]                        # the first tick: steps 0 and 1
    assert stamps(h) == [2 * h]                       # then one ahead
    assert stamps(3 * h) == [3 * h, 4 * h]            # a tick that skips one: nothing twice
    assert stamps(4 * h) == []                        # 5 steps of 2 ms: none past step 4
    assert ticker.end_ns == 5 * h


def test_lead_does_not_change_the_references():
    """References depend on time alone: any lead gives the same value at every stamp."""
    a, b = _ticker(0, 1.0), _ticker(7, 1.0)
    got_a = {s: r for k in range(500) for s, r in a.tick(k * a.h_ns)}
    got_b = {s: r for k in range(500) for s, r in b.tick(k * b.h_ns)}
    assert sorted(got_a) == sorted(got_b) == [k * a.h_ns for k in range(500)]
    for s, refs in got_a.items():
        for kind, ref in refs.items():
            assert ref.value.tobytes() == got_b[s][kind].value.tobytes()
            assert ref.accel.tobytes() == got_b[s][kind].accel.tobytes()


def _equal_refs(a, b):
    assert a.keys() == b.keys()
    for kind in a:
        for x, y in zip(a[kind], b[kind], strict=True):
            assert x.tobytes() == y.tobytes()


@pytest.mark.parametrize("batch", [2, 37, 4096])
def test_a_batch_gives_the_same_references_bit_for_bit(batch):
    """The in-process runner's batched generator: every tick brings what the step-by-step
    ticker brings, through lead, repeated ticks, ticks that skip stamps (the filters are put
    back) and the end of the run; then a reset starts both again."""
    ticks = [0, 1, 2, 2, 3, 10, 11, 12, 12, 13, 60, 61, 62, 180, 181, 249, 250, 251]
    def generator():
        return ReferenceGenerator(
            {"head": SetpointSchedule(np.zeros(6), [(0.0, np.arange(6.0)), (0.3, -np.ones(6))]),
             "joints": SetpointSchedule(np.zeros(8), [(0.1, np.full(8, 0.5))])},
            ReferenceParameters(), 0.002)

    for lead in (0, 3):
        single = ReferenceTicker(generator(), 2_000_000, 250, lead)
        batched = ReferenceTicker(generator(), 2_000_000, 250, lead, batch)
        for _ in range(2):
            for k in ticks:
                got = batched.tick(k * single.h_ns)
                want = single.tick(k * single.h_ns)
                assert [s for s, _ in got] == [s for s, _ in want]
                for (_, a), (_, b) in zip(got, want, strict=True):
                    _equal_refs(a, b)
            single.reset()
            batched.reset()


def test_reset_starts_again_and_bad_lead_is_named():
    ticker = _ticker(lead=2)
    first = ticker.tick(0)
    ticker.reset()
    again = ticker.tick(0)
    assert [s for s, _ in first] == [s for s, _ in again]
    np.testing.assert_array_equal(first[-1][1]["head"].value, again[-1][1]["head"].value)
    for bad in (-1, 1001, 1.5, True):
        with pytest.raises(ReferenceError, match=r"lead: must be an integer in \[0, 1000\]"):
            _ticker(lead=bad)  # type: ignore[arg-type]
    for bad in (0, 4097, 2.0, True):
        with pytest.raises(ReferenceError, match=r"batch: must be an integer in \[1, 4096\]"):
            ReferenceTicker(ticker.generator, ticker.h_ns, 5, 0, bad)  # type: ignore[arg-type]


def test_a_repeated_tick_brings_the_same_references_again():
    """A foreign /clock of 0 before the run took the first tick's place (its references
    were published before anyone listened): the real tick 0 brings them again, unchanged,
    and the run goes on as if nothing happened."""
    hostile, clean = _ticker(lead=1, duration=1.0), _ticker(lead=1, duration=1.0)
    h = hostile.h_ns
    first = hostile.tick(0)                                # the foreign tick
    again = hostile.tick(0)                                # the real one
    assert [s for s, _ in again] == [s for s, _ in first] == [0, h]
    for (_, a), (_, b) in zip(first, again, strict=True):
        assert a["head"].value.tobytes() == b["head"].value.tobytes()
    ref = {s: r for s, r in clean.tick(0)}
    for k in range(1, 50):
        got = dict(hostile.tick(k * h))
        want = dict(clean.tick(k * h))
        assert got.keys() == want.keys() == {(k + 1) * h}
        ref.update(want)
        assert got[(k + 1) * h]["head"].accel.tobytes() == want[(k + 1) * h]["head"].accel.tobytes()
    assert hostile.tick(0) == []                           # a stale tick later: nothing


def _two_channel_generator():
    return ReferenceGenerator(
        {"head": SetpointSchedule(np.zeros(6), [(0.0, np.arange(6.0)), (0.3, -np.ones(6))]),
         "joints": SetpointSchedule(np.zeros(8), [(0.1, np.full(8, 0.5))])},
        ReferenceParameters(), 0.002)


def _ticker_state(t, filters=True):
    """What a ticker holds; ``filters``: with its generator's (a batch runs it ahead)."""
    return (t.last_tick, t.next_ns, sorted(t._recent),
            {name: f.state.tobytes() for name, f in t.generator.filters.items()}
            if filters else None)


@pytest.mark.parametrize("batch", [1, 37])
def test_a_block_of_ticks_is_the_ticks_bit_for_bit(batch):
    """``tick_block`` against as many ticks, on the grid, after per-stamp ticks (with a
    batch ahead: the filters are put back), after a gap, up to the last stamp: the same
    references, and the ticker left the same (the next ticks and repeats answer alike)."""
    h = 2_000_000
    single = ReferenceTicker(_two_channel_generator(), h, 250, 0, batch)
    blocked = ReferenceTicker(_two_channel_generator(), h, 250, 0, batch)
    plan = [("tick", 0), ("block", 1, 5), ("tick", 6), ("tick", 7), ("block", 8, 100),
            ("tick", 108), ("block", 120, 2), ("block", 122, 3), ("block", 125, 125)]
    for step in plan:
        if step[0] == "tick":
            _equal_refs(dict(blocked.tick(step[1] * h))[step[1] * h],
                        dict(single.tick(step[1] * h))[step[1] * h])
        else:
            _, first, count = step
            got = blocked.tick_block(first * h, count)
            for j in range(count):
                want = dict(single.tick((first + j) * h))[(first + j) * h]
                assert got.keys() == want.keys()
                for kind, rows in got.items():
                    assert rows.shape == (count, 3, want[kind].value.size)
                    for a, b in zip(rows[j], want[kind], strict=True):
                        assert a.tobytes() == b.tobytes()
        assert _ticker_state(blocked, batch == 1) == _ticker_state(single, batch == 1), step
    for k in (249, 247, 246):                          # repeats of the last ticks
        assert [s for s, _ in blocked.tick(k * h)] == [s for s, _ in single.tick(k * h)]


def test_a_rewound_block_leaves_the_ticker_as_its_first_ticks():
    """A run that ends inside a block: ``rewind`` undoes the block's ticks from a stamp on,
    and the ticker is as after the ticks before it: its state, its repeats, its next ticks."""
    h = 2_000_000
    for done in (0, 1, 3, 40, 64):
        single = ReferenceTicker(_two_channel_generator(), h, 250, 0)
        blocked = ReferenceTicker(_two_channel_generator(), h, 250, 0, 37)
        for k in range(10):
            single.tick(k * h)
            blocked.tick(k * h)
        blocked.tick_block(10 * h, 64)
        blocked.rewind((10 + done) * h)
        for k in range(10, 10 + done):
            single.tick(k * h)
        assert _ticker_state(blocked) == _ticker_state(single), done
        for k in (10 + done - 2, 10 + done, 10 + done + 1):       # a repeat, then on
            got, want = blocked.tick(k * h), single.tick(k * h)
            assert [s for s, _ in got] == [s for s, _ in want]
            for (_, a), (_, b) in zip(got, want, strict=True):
                _equal_refs(a, b)


def test_blocks_of_ticks_refuse_what_ticks_would_not_bring():
    h = 2_000_000
    ticker = ReferenceTicker(_two_channel_generator(), h, 250, 0)
    with pytest.raises(ReferenceError, match="rewind: no block of ticks to undo"):
        ticker.rewind(0)
    with pytest.raises(ReferenceError, match="lead: tick_block needs lead 0, got 2"):
        ReferenceTicker(_two_channel_generator(), h, 250, 2).tick_block(0, 3)
    for bad in (0, 251, 2.0, True):
        with pytest.raises(ReferenceError, match=r"count: must be an integer in \[1, 250\]"):
            ticker.tick_block(0, bad)  # type: ignore[arg-type]
    ticker.tick_block(0, 10)
    with pytest.raises(ReferenceError, match="stamp_ns: must be after the last tick"):
        ticker.tick_block(9 * h, 2)
    for bad in (11 * h, 3 * h + 1, -h):
        with pytest.raises(ReferenceError, match="stamp_ns: rewind: must be a stamp of the"):
            ticker.rewind(bad)
    ticker.rewind(10 * h)                                  # the block's end: nothing undone
    assert ticker.last_tick == 9 * h
