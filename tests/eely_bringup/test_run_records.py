"""A run's metrics accumulated as it runs equal those of its bag read back, bit for bit."""

import json

import numpy as np
import pytest

from eely_bringup.analysis import measure_run
from eely_bringup.errors import RunError
from eely_bringup.run_data import load_run
from eely_bringup.run_records import RunRecords
from eely_bringup.runner import (
    _step_batch,
    build_run,
    run_info,
    run_to_directory,
    run_topics,
    simulate,
)
from eely_model.jit import check_kernel_cache
from eely_model.scenario import load_scenario
from eely_msgs_py import topics as T
from eely_msgs_py.bag import MemoryBag
from eely_msgs_py.messages import StepMessages, step_rows
from eely_osf_controller import load_gains


def _both(tmp_path, scenario, law, over, plots=False):
    """metrics.json of the run with its bag (read back) and without (as it runs; with
    ``plots``, its figures too)."""
    check_kernel_cache()
    got = {}
    for keep in (True, False):
        objs = build_run(load_scenario(scenario, over), law, load_gains())
        out = tmp_path / f"{scenario}-{law}-{keep}"
        try:
            run_to_directory(objs, out, plots=plots and not keep, keep_bag=keep)
        except RunError as exc:
            assert "metrics.json says so" in str(exc)
        m = json.loads((out / "metrics.json").read_text())
        m.pop("wall_s")
        got[keep] = m
        assert (out / "bag").exists() == keep
    return got[True], got[False], tmp_path / f"{scenario}-{law}-False"


@pytest.mark.parametrize(("scenario", "law", "over"), [
    ("IV", "gsta", {"duration": 3.0}),                # a world: truth, delivered, sensors
    ("IV", "pid", {"duration": 4.0}),                 # diverges; commands beyond the limits
    ("I.I", "sta", {"duration": 12.0, "record_every": 3}),   # the transition; every 3rd
    ("III", "gsta", {"duration": 2.0}),               # the supervisor
    ("IV", "sta", {"duration": 2.0, "estimation": {"filter": "kalman"}}),   # the estimate
])
def test_metrics_as_the_run_goes_are_the_bags_bit_for_bit(tmp_path, scenario, law, over):
    bag, streamed, _ = _both(tmp_path, scenario, law, over)
    assert streamed == bag
    if law == "pid":                                  # the contract's checks, as the reader
        assert bag["status"] == "diverged" and bag["foreign_messages"][T.ACTUATORS] > 0
    if "estimation" in over:
        assert bag["estimation"]["rmse"]["position_m"][0] > 0.0
    if scenario == "I.I":
        assert bag["ame"]["transition"]["x"] is not None
        assert bag["recorded_steps"] == 2000


def test_a_run_without_a_bag_draws_its_figures_from_the_rows_kept(tmp_path):
    bag, streamed, out = _both(tmp_path, "I.II", "gsta", {"duration": 1.0}, plots=True)
    assert streamed == bag
    text = (out / "report.md").read_text()
    for name in ("positions", "errors", "sigma", "actuators"):
        assert (out / "plots" / f"{name}.png").stat().st_size > 0
        assert f"plots/{name}.png" in text


def test_a_long_run_sums_by_the_bag_readers_windows(tmp_path):
    """Past ``single_pass`` recorded steps the reader sums window by window: the run's own
    accumulation groups its sums the same, whatever its own windows."""
    check_kernel_cache()
    sc = load_scenario("IV", {"duration": 3.0})
    objs = build_run(sc, "gsta", load_gains())
    mem = MemoryBag(run_topics(sc))
    mem.add_run_info(run_info(objs, sc.steps, 1))
    result = simulate(objs, mem)
    final = {**result.info, "status": result.status, "reason": result.reason, "wall_s": 0.0}
    mem.add_run_info(final)
    read, rows = measure_run(mem, plot_rows=300, single_pass=1000, window=1024)
    objs = build_run(sc, "gsta", load_gains())
    kernel = objs.plant.model.kernel
    records = RunRecords(objs.messages, run_topics(sc), run_info(objs, sc.steps, 1),
                         kernel.axes, kernel.lengths, plot_rows=300, window=256,
                         single_pass=1000, block=1024)
    simulate(objs, records)
    streamed, kept = records.result(final)
    assert streamed == read
    assert np.array_equal(kept.t, rows.t) and kept.t.size <= 300
    assert np.array_equal(kept.series[T.HEAD]["pose"], rows.series[T.HEAD]["pose"])
    whole, _ = measure_run(mem)                       # read in one pass: summed whole
    objs = build_run(sc, "gsta", load_gains())
    records = RunRecords(objs.messages, run_topics(sc), run_info(objs, sc.steps, 1),
                         kernel.axes, kernel.lengths, plot_rows=0, window=256)
    simulate(objs, records)
    assert records.result(final)[0] == whole
    with pytest.raises(RunError, match="window: must divide the block of 1024 steps"):
        RunRecords(objs.messages, run_topics(sc), {}, kernel.axes, kernel.lengths,
                   window=300, block=1024)


def _bag_of_rows(objs, sc, rows, n, info):
    """The first ``n`` step rows written as the runner writes a bag's messages (a scenario
    without a world or a supervisor), in memory."""
    model = objs.plant.model
    mem = MemoryBag(run_topics(sc))
    mem.add_run_info(info)
    refs = [topic for kind, topic in T.REFERENCE_TOPICS.items() if kind in sc.scheduled_kinds]
    batch = _step_batch(mem, objs.messages, refs, False, False)
    put = StepMessages(objs.messages, batch.messages, model.kernel.axes, model.kernel.lengths,
                       rows)
    for i in range(n):
        put.put(i)
        batch.write(i * objs.plant.h_ns)
    return mem


def test_rows_the_checks_are_unsure_of_are_decided_as_the_readers(tmp_path):
    """A quaternion whose norm is within the margin of a bound of (0.5, 2) is asked of the
    decoder on its message, in the bag's reader and here alike (a state the decoder refuses
    is counted as foreign; the step stays, since no metric reads the odometry)."""
    check_kernel_cache()
    sc = load_scenario("I.I", {"duration": 1.0})
    objs = build_run(sc, "gsta", load_gains())
    model = objs.plant.model
    norms = [1.0, 0.5 - 1e-10, 0.5 + 1e-10, 0.5 + 2e-9, 2.0 - 1e-10, 2.0 + 1e-10, 1.0]
    rows = step_rows(len(norms), model.n_joints, model.n_thrusters,
                     int(objs.controller.offsets[-1]))
    rows.truth[:] = objs.plant.x
    rows.x[:] = objs.plant.x
    for i, norm in enumerate(norms):
        rows.x[i, 3:7] *= norm / np.linalg.norm(rows.x[i, 3:7])
    info = {**run_info(objs, len(norms), 1), "status": "completed", "reason": ""}
    read = load_run(_bag_of_rows(objs, sc, rows, len(norms), info))
    records = RunRecords(objs.messages, run_topics(sc), dict(info), model.kernel.axes,
                         model.kernel.lengths)
    records.bind(rows)
    records.put(0, 1, len(norms), 0)
    _, kept = records.result(info)
    assert kept.foreign == read.foreign and read.foreign[T.ODOMETRY] > 0
    assert np.array_equal(kept.t, read.t) and read.t.size == len(norms)


def test_steps_out_of_the_run_leave_the_sums_grouped_as_the_readers(tmp_path):
    """Steps the checks take out of the run (a joint state that is not finite) shift the
    windows' rows; past one reading the sums still group the run's rows by the reader's
    blocks."""
    check_kernel_cache()
    sc = load_scenario("I.I", {"duration": 1.0})
    objs = build_run(sc, "gsta", load_gains())
    model = objs.plant.model
    n = 60
    rows = step_rows(n, model.n_joints, model.n_thrusters, int(objs.controller.offsets[-1]))
    rng = np.random.default_rng(3)
    rows.truth[:] = objs.plant.x
    rows.truth[:, :3] += rng.normal(scale=0.3, size=(n, 3))    # errors that differ by row
    rows.truth[:, 7:7 + model.n_joints] += rng.normal(scale=0.2, size=(n, model.n_joints))
    rows.x[:] = rows.truth
    rows.delivered[:] = rows.u[:] = rng.normal(scale=50.0, size=rows.u.shape)
    rows.x[[3, 4, 17, 30, 41], 8] = np.nan                # out of the run
    info = {**run_info(objs, n, 1), "status": "completed", "reason": ""}
    read, _ = measure_run(_bag_of_rows(objs, sc, rows, n, info), plot_rows=0, single_pass=10, window=8)
    records = RunRecords(objs.messages, run_topics(sc), dict(info), model.kernel.axes,
                         model.kernel.lengths, plot_rows=0, window=4, single_pass=10, block=8)
    records.bind(rows)
    records.put(0, 1, n, 0)
    streamed, _ = records.result(info)
    assert streamed == read and read["recorded_steps"] == n - 5
    assert read["foreign_messages"] == {T.JOINTS: 5}


def test_a_run_that_records_nothing_is_refused(tmp_path):
    sc = load_scenario("I.I", {"duration": 1.0})
    objs = build_run(sc, "gsta", load_gains())
    kernel = objs.plant.model.kernel
    records = RunRecords(objs.messages, run_topics(sc), run_info(objs, 0, 1), kernel.axes,
                         kernel.lengths)
    with pytest.raises(RunError, match="no /eely/state/head messages recorded"):
        records.result({"status": "completed"})
