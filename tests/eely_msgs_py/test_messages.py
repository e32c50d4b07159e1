"""StepMessages (one compiled call per step) writes the bytes the put_* write one message at
a time."""

import numpy as np
import pytest

from eely_model import load_model
from eely_model.errors import StateError
from eely_msgs_py import MessageError, RunMessages
from eely_msgs_py import topics as T
from eely_msgs_py.messages import StepMessages, allocation_into, step_rows, supervisor_into
from tests.eely_msgs_py.test_cdr import COMPONENTS, JOINTS, THRUSTERS

BASE = [T.ODOMETRY, T.JOINTS, T.HEAD, T.CONTROLLER_STATUS, T.ACTUATORS, T.ALLOCATION_STATUS]
TRUTH = [T.GROUND_TRUTH_ODOMETRY, T.GROUND_TRUTH_JOINTS]


def _values(rng):
    m = len(COMPONENTS)
    x = rng.normal(size=29)
    x[3:7] /= np.linalg.norm(x[3:7])
    truth = x + 0.01 * rng.normal(size=29)
    refs = {"head": tuple(rng.normal(size=(3, 6))), "joints": tuple(rng.normal(size=(3, 8))),
            "sigma": tuple(rng.normal(size=(3, 1)))}
    sup = (int(rng.integers(1, 3)), float(rng.normal()), float(rng.normal()),
           float(rng.normal()), tuple(rng.normal(size=(3, 1))), None)
    return dict(x=x, truth=truth, effort=rng.normal(size=8), true_effort=rng.normal(size=8),
                references=refs, supervisor=sup, e=rng.normal(size=m),
                e_dot=rng.normal(size=m), sigma=float(rng.normal()),
                sigma_dot=float(rng.normal()), u=rng.normal(size=15),
                allocation=(float(rng.normal()), int(rng.integers(0, 15)), 2, 0.75))


def _one_by_one(msgs, model, placed, v):
    """The runner's writes before StepMessages, each message by its put_*."""
    msgs.put_odometry(placed[T.ODOMETRY], v["x"])
    msgs.put_joints(placed[T.JOINTS], v["x"], v["effort"])
    msgs.put_head(placed[T.HEAD], *model.head_pose_of_state(v["truth"]))
    if T.GROUND_TRUTH_ODOMETRY in placed:
        msgs.put_odometry(placed[T.GROUND_TRUTH_ODOMETRY], v["truth"])
        msgs.put_joints(placed[T.GROUND_TRUTH_JOINTS], v["truth"], v["true_effort"])
    for kind, topic in T.REFERENCE_TOPICS.items():
        if topic in placed:
            msgs.put_reference(placed[topic], *v["references"][kind])
    if T.SUPERVISOR_STATUS in placed:
        msgs.put_supervisor(placed[T.SUPERVISOR_STATUS], *v["supervisor"])
    msgs.put_controller(placed[T.CONTROLLER_STATUS], v["e"], v["e_dot"], v["sigma"],
                        v["sigma_dot"])
    msgs.put_actuators(placed[T.ACTUATORS], v["u"])
    msgs.put_allocation(placed[T.ALLOCATION_STATUS], *v["allocation"])


def _into_row(rows, i, v):
    """A step's values into row i of the rows, as the runner fills them."""
    rows.x[i], rows.truth[i] = v["x"], v["truth"]
    rows.effort[i], rows.true_effort[i] = v["effort"], v["true_effort"]
    for kind, dst in (("head", rows.head_ref), ("joints", rows.joint_ref),
                      ("sigma", rows.sigma_ref)):
        dst[i] = np.array(v["references"][kind])
    mode, setpoint, sigma, sigma_dot, ref, activation = v["supervisor"]
    supervisor_into(rows.supervisor[i], float(mode), setpoint, sigma, sigma_dot,
                    float(ref[0][0]), float(ref[1][0]), float(ref[2][0]),
                    float(mode == 2) if activation is None else activation)
    rows.e[i], rows.e_dot[i] = v["e"], v["e_dot"]
    rows.sigma[i], rows.sigma_dot[i] = v["sigma"], v["sigma_dot"]
    rows.u[i] = v["u"]
    allocation_into(rows.allocation[i], *map(float, v["allocation"]))


@pytest.mark.parametrize("topics", [
    BASE + [T.REFERENCE_HEAD, T.SUPERVISOR_STATUS],            # III
    BASE + TRUTH + [T.REFERENCE_HEAD, T.SUPERVISOR_STATUS],    # IV: the ground truth too
    BASE + [T.REFERENCE_JOINTS, T.REFERENCE_HEAD],             # II: no supervisor
    BASE + [T.REFERENCE_SIGMA],                                # a scheduled sigma reference
])
def test_step_messages_write_the_bytes_of_each_put(topics):
    model = load_model()
    msgs = RunMessages(JOINTS, THRUSTERS, COMPONENTS)
    fast = {t: msgs.templates[t].place() for t in topics}
    slow = {t: msgs.templates[t].place() for t in topics}
    rows = step_rows(4, 8, 7, len(COMPONENTS))
    step = StepMessages(msgs, fast, model.kernel.axes, model.kernel.lengths, rows)
    rng = np.random.default_rng(11)
    for k in range(20):
        v = _values(rng)
        if k == 3:
            v["supervisor"] = (*v["supervisor"][:5], 0.4)          # a smooth activation
        _into_row(rows, k % 4, v)
        step.put(k % 4)
        _one_by_one(msgs, model, slow, v)
        for t in topics:
            assert fast[t].tobytes() == slow[t].tobytes(), (k, t)


def test_step_messages_say_which_value_does_not_fit():
    """Rows whose sizes do not fit the run's messages are refused when the writer is made,
    naming the message; a true state that is not finite, with the state's error (nothing
    written)."""
    model = load_model()
    msgs = RunMessages(JOINTS, THRUSTERS, COMPONENTS)
    topics = BASE + [T.REFERENCE_HEAD, T.SUPERVISOR_STATUS]
    placed = {t: msgs.templates[t].place() for t in topics}
    for rows, match in ((step_rows(2, 8, 7, 5), "controller_position: the run's rows hold 6"),
                        (step_rows(2, 8, 6, 7), "actuators: the run's rows hold 14"),
                        (step_rows(2, 7, 8, 7), "joint")):
        with pytest.raises((MessageError, ValueError), match=match):
            StepMessages(msgs, placed, model.kernel.axes, model.kernel.lengths, rows)
    rows = step_rows(2, 8, 7, len(COMPONENTS))
    step = StepMessages(msgs, placed, model.kernel.axes, model.kernel.lengths, rows)
    rng = np.random.default_rng(3)
    v = _values(rng)
    v["truth"][9] = np.inf
    _into_row(rows, 0, v)
    before = {t: placed[t].tobytes() for t in topics}
    with pytest.raises(StateError, match="x: every entry must be finite"):
        step.put(0)
    assert {t: placed[t].tobytes() for t in topics} == before
    _into_row(rows, 1, _values(rng))
    step.put(1)                                                # and it goes on
