"""What a recorder holds of a run, topic by topic (eely_bringup.recording)."""

from __future__ import annotations

import numpy as np

from eely_bringup.recording import TopicCoverage
from eely_bringup.run_data import is_run_message
from eely_bringup.runner import run_messages
from eely_model.scenario import load_scenario
from eely_msgs_py import topics as T

H = 2_000_000
GOOD, BAD = b"valid", b"malformed"


def _cov(end_steps: int) -> TopicCoverage:
    return TopicCoverage(H, end_steps * H, lambda data: data == GOOD)


def test_other_messages_at_the_awaited_stamps_do_not_end_the_topic():
    """How a flood cost a graph run its last 70 ms: the run's own last messages were held up
    (a repair) while another node's messages at the latest stamps arrived, one of them at
    the last stamp, and the recording ended on it. Malformed messages can walk the topic
    at most one step at a time; they never complete it."""
    cov = _cov(100)
    for k in range(60):
        assert cov.add(k * H, GOOD)
        if k % 3 == 0:
            assert not cov.add(k * H, BAD)            # the latest stamp again: foreign
    for k in range(60, 101):                          # ahead of the held-up run, step by step
        cov.add(k * H, BAD)
    assert cov.held_ns == 99 * H and not cov.complete  # the end takes the contract's check
    assert not cov.add(200 * H, GOOD) and not cov.add(100 * H + 1, GOOD)
    for k in range(60, 101):                          # the run's held-up messages arrive
        cov.add(k * H, GOOD)
    assert cov.complete and cov.last == 100 * H


def test_a_jump_takes_the_contract_check_a_step_does_not():
    cov = _cov(50)
    for k in range(10):
        cov.add(k * H, GOOD)
    assert cov.checked == 0                           # one step at a time: free
    assert not cov.add(30 * H, BAD) and cov.last == 9 * H    # a jump, malformed
    assert cov.add(12 * H, GOOD) and cov.last == 12 * H      # a jump, valid (a hole)
    assert cov.checked == 2
    assert cov.add(13 * H, BAD) and cov.held_ns == 13 * H    # a step ahead: not checked
    assert (cov.count, cov.foreign) == (12, 1)


def test_stamps_that_are_not_of_the_run_are_foreign():
    cov = _cov(10)
    got = [cov.add(s, GOOD) for s in (0, H, H, H + 7, -H, 11 * H, None, 2 * H)]
    assert got == [True, True, False, False, False, False, False, True]
    assert (cov.count, cov.foreign, cov.last) == (3, 5, 2 * H)
    assert cov.held_ns == 2 * H and _cov(10).held_ns == -1


def test_a_run_that_ended_early_is_complete_at_its_end():
    cov = _cov(100)
    for k in range(31):
        cov.add(k * H, GOOD)
    assert not cov.complete
    cov.end_at(30 * H)
    assert cov.complete
    assert not cov.add(31 * H, GOOD)                  # beyond the end: not of the run
    cov.end_at(90 * H)                                # an end never moves later
    assert cov.end_ns == 30 * H


def test_the_contract_check_keeps_the_run_s_messages_and_none_of_the_injector_s():
    """The recorder's check is the analysis's: every message of a run passes, and every
    malformed kind the fault injector sends on the run's topics fails."""
    from rclpy.serialization import serialize_message

    from eely_bringup.fault_injector import MALFORMED

    sc = load_scenario("III", {"duration": 0.1})
    msgs = run_messages(sc)
    x = np.zeros(msgs.layout.n_x)
    x[msgs.layout.p_b.start] = 1.0
    for stamp in (0, 4 * H):
        assert is_run_message(msgs, T.JOINTS, msgs.joints(stamp, x, np.zeros(8)), H)
        assert is_run_message(msgs, T.ODOMETRY, msgs.odometry(stamp, x), H)
        assert is_run_message(msgs, T.CLOCK, msgs.clock(stamp), H)
    assert not is_run_message(msgs, T.JOINTS, msgs.joints(H + 1, x, np.zeros(8)), H)
    kinds = 0
    for topic, _, make in MALFORMED:
        if topic == T.CLOCK:                          # a /clock of 0: repeated, not malformed
            continue
        assert not is_run_message(msgs, topic, serialize_message(make(8 * H)), H), topic
        kinds += 1
    assert kinds == len(MALFORMED) - 1
