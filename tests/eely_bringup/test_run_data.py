"""The run's time series read whole or window by window: the same rows, the same metrics."""

import gc
import json
import math
import struct
import weakref

import numpy as np
import pytest

from eely_bringup.analysis import MetricsAccumulator, compute_metrics, measure_run
from eely_bringup.errors import RunError
from eely_bringup.run_data import (
    StepSet,
    batches_of_run,
    iter_windows,
    load_run,
    messages_of_run,
    one_pass_windows,
)
from eely_bringup.runner import build_run, run_to_directory
from eely_model.jit import check_kernel_cache
from eely_model.scenario import load_scenario
from eely_msgs_py import RunMessages
from eely_msgs_py import topics as T
from eely_msgs_py.bag import (
    BagWriter,
    MemoryBag,
    read_message_chunks,
    read_messages,
    read_run_info,
)
from eely_osf_controller import load_gains

MEANS = {("rmse",), ("allocation", "residual_mean"), ("actuation", "mean_abs_thrust_n")}
"""Metrics that are sums over the run: window by window they agree up to round-off."""


@pytest.fixture(scope="module")
def dirty(tmp_path_factory):
    """6 s of IV (a world: ground truth, delivered actuators, the allocation's record),
    rewritten with what a bag of the graph may hold: foreign messages, a step one topic
    missed (out of the run), commands missing at some steps (NaN rows), messages written
    out of log-time order."""
    check_kernel_cache()
    root = tmp_path_factory.mktemp("rundata")
    run_to_directory(build_run(load_scenario("IV", {"duration": 6.0}), "gsta", load_gains()),
                     root / "clean", plots=False)
    info = read_run_info(root / "clean" / "bag")
    msgs = RunMessages(info["joint_names"], info["thruster_names"], info["components"])
    topics = {topic for topic, _, _ in read_messages(root / "clean" / "bag")}
    out = root / "dirty"
    out.mkdir()
    held: list[tuple[str, int, bytes]] = []
    with BagWriter(out / "bag", {t: T.TOPIC_TYPES[t] for t in topics},
                   flush_interval_ns=50_000_000) as w:      # many chunks
        w.add_run_info(info)
        for topic, stamp, data in read_messages(root / "clean" / "bag"):
            if topic == T.HEAD and stamp == 2_000_000_000:
                continue                                     # the step leaves the run
            if topic == T.ACTUATORS and stamp % 700_000_000 == 0:
                continue                                     # a gap: NaN row
            if topic == T.JOINTS and stamp % 500_000_000 == 0:
                held.append((topic, stamp, data))            # written late
                continue
            w.write(topic, stamp, data)
            if topic == T.ACTUATORS and stamp % 300_000_000 == 0:
                w.write(topic, stamp + 1, msgs.actuators(stamp + 1, np.zeros(15)))  # off-grid
            if len(held) > 3:
                for item in held:
                    w.write(*item)
                held.clear()
        for item in held:
            w.write(*item)
    return root


def _same_rows(whole, parts, meta=True):
    assert sum(p.t.size for p in parts) == whole.t.size
    assert np.array_equal(np.concatenate([p.t for p in parts]), whole.t)
    assert {topic: set(s) for topic, s in whole.series.items()} == \
        {topic: set(s) for topic, s in parts[0].series.items()}
    for topic, slots in whole.series.items():
        for k, v in slots.items():
            got = np.concatenate([p.series[topic][k] for p in parts])
            assert got.dtype == v.dtype and got.shape == v.shape, (topic, k)
            assert np.array_equal(got, v, equal_nan=True), (topic, k)
    for p in parts if meta else ():
        assert p.foreign == whole.foreign
        assert p.events.keys() == whole.events.keys()
        for topic, slots in whole.events.items():
            for k, v in slots.items():
                assert np.array_equal(p.events[topic][k], v)


def _close(a, b, path=()):
    """Equal, or within 1e-12 relative where the metric is a sum over the run."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            _close(a[k], b[k], (*path, k))
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for x, y in zip(a, b, strict=True):
            _close(x, y, path)
    elif isinstance(a, float) and any(path[:len(m)] == m for m in MEANS):
        assert math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-300), (path, a, b)
    else:
        assert a == b, (path, a, b)


def _windowed_metrics(source, window, block=None):
    acc = None
    for w in iter_windows(source, window):
        if acc is None:
            acc = MetricsAccumulator(w.info, block)
        acc.add(w)
    return acc.result()


@pytest.mark.parametrize("window", [1, 997, 10**6])
def test_windows_hold_the_rows_of_the_whole_run(dirty, window):
    whole = load_run(dirty / "dirty")
    assert whole.foreign == {T.ACTUATORS: 17}        # every 0.3 s but where a gap is
    assert whole.t.size == 2999                       # the step without a head state left
    assert np.isnan(whole.series[T.ACTUATORS]["effort"]).any(axis=1).sum() == 9
    parts = list(iter_windows(dirty / "dirty", window))
    assert [p.window.offset for p in parts] == list(range(0, whole.t.size, window))
    assert all(p.window.total == whole.t.size and p.window.last_t == whole.t[-1]
               for p in parts)
    assert max(p.t.size for p in parts) == min(window, whole.t.size)
    _same_rows(whole, parts)


@pytest.mark.parametrize("window", [7, 997, 10**6])
def test_one_reading_gives_the_windows_of_two_where_the_bag_allows(dirty, window):
    """A bag whose topics bring their messages in stamp order (in log-time order: the dirty
    bag's late writes are merged back) is read once, into the windows the two readings
    give (rows, values, events, foreign counts)."""
    for name in ("clean", "dirty"):
        got = []
        done = one_pass_windows(dirty / name, window, got.append)
        assert done is not None, name
        events, foreign = done
        two = list(iter_windows(dirty / name, window))
        assert [w.window.offset for w in got] == [w.window.offset for w in two]
        _same_rows(load_run(dirty / name), got, meta=False)
        assert foreign == two[0].foreign
        assert events.keys() == two[0].events.keys() == {T.SIM_STATUS}
        for k, v in events[T.SIM_STATUS].items():
            assert np.array_equal(v, two[0].events[T.SIM_STATUS][k])


def test_a_message_logged_after_a_later_stamps_is_left_to_two_readings(dirty, tmp_path):
    info = read_run_info(dirty / "clean" / "bag")
    topics = {topic for topic, _, _ in read_messages(dirty / "clean" / "bag")}
    with BagWriter(tmp_path / "late" / "bag", {t: T.TOPIC_TYPES[t] for t in topics}) as w:
        w.add_run_info(info)
        for topic, stamp, data in read_messages(dirty / "clean" / "bag"):
            late = topic == T.JOINTS and stamp % 400_000_000 == 0
            w.write(topic, stamp + 5_000_000 * late, data)     # logged 5 ms after its stamp
    assert one_pass_windows(tmp_path / "late", 997, [].append) is None
    _same_rows(load_run(tmp_path / "late"), list(iter_windows(tmp_path / "late", 997)))
    metrics, _ = measure_run(tmp_path / "late", plot_rows=0, single_pass=100, window=997)
    assert metrics == _windowed_metrics(tmp_path / "late", 997, 997)


def test_a_topic_gone_silent_holds_the_rows_until_the_end_or_gives_up(dirty, tmp_path,
                                                                      monkeypatch):
    """A topic that stops early holds every later step back: read once to the end, the same
    windows; past the rows one reading may hold, left to two readings."""
    from eely_bringup import run_data

    info = read_run_info(dirty / "clean" / "bag")
    topics = {topic for topic, _, _ in read_messages(dirty / "clean" / "bag")}
    with BagWriter(tmp_path / "silent" / "bag", {t: T.TOPIC_TYPES[t] for t in topics}) as w:
        w.add_run_info(info)
        for topic, stamp, data in read_messages(dirty / "clean" / "bag"):
            if not (topic == T.ALLOCATION_STATUS and stamp > 2_000_000_000):
                w.write(topic, stamp, data)
    got = []
    assert one_pass_windows(tmp_path / "silent", 997, got.append) is not None
    two = list(iter_windows(tmp_path / "silent", 997))
    assert two[-1].t[-1] == 2.0
    _same_rows(load_run(tmp_path / "silent"), got, meta=False)
    monkeypatch.setattr(run_data, "ONE_PASS_HELD", 0.5)
    assert one_pass_windows(tmp_path / "silent", 997, [].append) is None


def test_a_clean_run_reads_the_same_from_its_bag_and_from_memory(dirty):
    mem = MemoryBag()
    mem.add_run_info(read_run_info(dirty / "clean" / "bag"))
    for item in read_messages(dirty / "clean" / "bag"):
        mem.write(*item)
    _same_rows(load_run(dirty / "clean"), list(iter_windows(mem, 500)))


def test_metrics_of_windows_are_the_whole_runs(dirty):
    """Summed over the whole run, exactly whatever the windows; summed window by window,
    up to round-off."""
    for name in ("clean", "dirty"):
        whole = compute_metrics(load_run(dirty / name))
        assert _windowed_metrics(dirty / name, 997) == whole
        assert _windowed_metrics(dirty / name, 10**6, 10**6) == whole   # one window
        by_windows = _windowed_metrics(dirty / name, 997, 997)
        _close(by_windows, whole)
        assert by_windows["rmse"] != whole["rmse"]          # the sums' order is another
    written = json.loads((dirty / "clean" / "metrics.json").read_text())
    assert json.loads(json.dumps(compute_metrics(load_run(dirty / "clean")))) == written


def test_a_long_run_is_measured_in_windows_and_its_figures_see_every_kth_step(dirty):
    whole = load_run(dirty / "dirty")
    metrics, rows = measure_run(dirty / "dirty", plot_rows=400, single_pass=100, window=256)
    _close(metrics, compute_metrics(whole))
    k = math.ceil(whole.t.size / 400)
    assert rows.t.size <= 400
    assert np.array_equal(rows.t, whole.t[::k])
    assert np.array_equal(rows.series[T.HEAD]["pose"], whole.series[T.HEAD]["pose"][::k])
    short, all_rows = measure_run(dirty / "dirty")                  # one pass, every row
    assert short == compute_metrics(whole) and all_rows.t.size == whole.t.size


def test_nothing_kept_from_a_window_holds_it_alive(dirty):
    """What the accumulator and the figures keep of a window are copies: once reduced, a
    window's arrays are freed (a view would keep each whole window: memory growing with
    the run, as the first version of this reader did over a 1-hour run)."""
    acc, kept, refs = None, [], []
    for w in iter_windows(dirty / "dirty", 256):
        if acc is None:
            acc = MetricsAccumulator(w.info, 256)
        acc.add(w)
        kept.append(w.rows(slice(0, None, 7)))
        refs += [weakref.ref(v) for slots in w.series.values() for v in slots.values()]
    del w
    gc.collect()
    assert len(refs) > 100 and all(r() is None for r in refs)
    assert acc.result()["recorded_steps"] == 2999


def test_a_bag_without_a_head_state_is_refused_in_both_readers(tmp_path, dirty):
    info = read_run_info(dirty / "clean" / "bag")
    with BagWriter(tmp_path / "bag", {T.JOINTS: T.TOPIC_TYPES[T.JOINTS]}) as w:
        w.add_run_info(info)
        for topic, stamp, data in read_messages(dirty / "clean" / "bag", {T.JOINTS}):
            w.write(topic, stamp, data)
    for read in (load_run, lambda p: list(iter_windows(p))):
        with pytest.raises(RunError, match="no /eely/state/head messages"):
            read(tmp_path)
    with pytest.raises(RunError, match="window: must be at least 1"):
        list(iter_windows(dirty / "clean", 0))


def test_step_set_is_a_set_of_stamps_on_the_grid():
    h = 2_000_000
    steps = StepSet(h, capacity=4)
    rng = np.random.default_rng(7)
    ref: set[int] = set()
    for k in rng.integers(0, 5000, 600):
        steps.add(int(k) * h)
        ref.add(int(k) * h)
    far = [-h, -7 * h, (1 << 40) * h, (1 << 21) * h]     # before 0, far beyond
    for stamp in far:
        steps.add(stamp)
        ref.add(stamp)
    assert steps._bits.size < 20_000                 # the far stamps did not grow it
    for k in range(-10, 6000):
        assert (k * h in steps) == (k * h in ref)
    assert all(stamp in steps for stamp in far)
    assert np.array_equal(steps.stamps(), np.array(sorted(ref), dtype=np.int64))
    probe = np.array([k * h for k in range(-10, 6000)] + far, dtype=np.int64)
    assert np.array_equal(steps.contains(probe), np.array([s in ref for s in probe]))
    late = StepSet(h, capacity=4)                 # a far stamp the bitmap grows to cover
    late.add((1 << 21) * h)
    for k in range(0, (1 << 21) + 5, 1 << 18):
        late.add(k * h)
    assert (1 << 21) * h in late and late._far == set()
    other = StepSet(h, capacity=4)
    for k in (3, 7, 4000, -2):
        other.add(k * h)
    both = steps & other
    assert np.array_equal(both.stamps(), np.array(sorted(ref & {3 * h, 7 * h, 4000 * h, -2 * h}),
                                                  dtype=np.int64))
    many = StepSet(h, capacity=4)                 # many at once: the same set
    for chunk in np.array_split(np.array(sorted(ref, key=lambda s: (s % 7, s))), 9):
        many.add_many(chunk.astype(np.int64))
    assert np.array_equal(many.stamps(), steps.stamps())
    assert many._bits.size < 20_000 and many._far == {s for s in far if not 0 <= s < (1 << 20) * h}


def _hostile(msgs, rng, topic, stamp, data):
    """Messages a foreign or broken publisher could put beside one of the run's."""
    tpl = msgs.templates[topic]
    vals = tpl.decode(data)
    names = list(vals)

    def with_(name, k, value):
        new = {n: (np.array(v) if isinstance(v, np.ndarray) else v) for n, v in vals.items()}
        new[name][k] = value
        return tpl.encode(*(new[n] for n in names))

    out = []
    floats = [n for n in names if isinstance(vals[n], np.ndarray) and vals[n].size]
    if floats:
        name = floats[rng.integers(len(floats))]
        k = int(rng.integers(vals[name].size))
        bad = [np.nan, np.inf, -1e301, 2000.0, 0.5 * vals[name][k], 1e-300][rng.integers(6)]
        out.append(with_(name, k, bad))                     # a value: finite, huge, NaN
        out.append(with_(name, k, vals[name][k] + 1.0))     # the same stamp, other values
    b = bytearray(data)
    i = int(rng.integers(4, len(b)))
    b[i] ^= 0xFF
    out.append(bytes(b))                                    # a byte of the layout, or a value
    out.append(data + bytes(int(rng.choice([4, 8, 9]))))    # trailing bytes: 8 allowed
    sec, nsec = divmod(stamp, 1_000_000_000)
    if sec:
        out.append(data[:4] + struct.pack("<iI", sec - 1, nsec + 1_000_000_000) + data[12:])
    out.append(data[:4] + struct.pack("<iI", -3, 0) + data[12:])       # before the run
    out.append(data[:4] + struct.pack("<iI", 10**6, 0) + data[12:])    # far past the bitmap
    out.append(data[:4] + struct.pack("<iI", sec, nsec + 1) + data[12:])  # off the grid
    if topic in (T.ODOMETRY, T.GROUND_TRUTH_ODOMETRY):
        pose = np.array(vals["pose"])
        q = pose[3:7] / np.linalg.norm(pose[3:7])
        for norm in (0.5, 0.5 * (1 + 1e-15), 0.5 * (1 - 1e-15), 2.0, 2.0 * (1 - 1e-15),
                     0.49, 2.01, 1.0 + 1e-11):
            pose[3:7] = q * norm
            out.append(tpl.encode(*({**vals, "pose": pose}[n] for n in names)))
    if topic == T.SUPERVISOR_STATUS:
        pos = np.array(vals["position"])
        for mode, act in ((3.0, 0.0), (1.0, 0.5), (2.0, 0.0), (2.0, 1.5), (2.0, 0.25)):
            pos[0], pos[7] = mode, act
            out.append(tpl.encode(*({**vals, "position": pos}[n] for n in names)))
    rng.shuffle(out)
    return out


def _per_topic(items):
    got = {}
    for topic, stamps, vals in items:
        s, v = got.setdefault(topic, ([], []))
        s.append(stamps)
        v.append(vals)
    return got


@pytest.mark.parametrize("source", ["memory", "file"])
def test_batches_are_the_messages_of_the_run_one_by_one(dirty, tmp_path, source):
    """The batch reader (row checks on arrays) against the one-message reader (the
    contract's decoders), on every kind of message a broken or foreign publisher sends:
    the same messages with the same values, foreign counts and stamps seen; from memory
    and from a bag file read chunk by chunk as arrays."""
    from eely_bringup.run_data import EVENT_TOPICS, _legacy_status_template

    info = read_run_info(dirty / "dirty" / "bag")
    msgs = RunMessages(info["joint_names"], info["thruster_names"], info["components"])
    legacy = _legacy_status_template(T.SUPERVISOR_STATUS, T.LEGACY_SUPERVISOR_NAMES)
    rng = np.random.default_rng(15)
    mem = MemoryBag()
    mem.add_run_info(info)
    for topic, stamp, data in read_messages(dirty / "dirty" / "bag"):
        if stamp > 1_500_000_000:
            break
        extra = _hostile(msgs, rng, topic, stamp, data) if rng.random() < 0.3 else []
        if topic == T.SUPERVISOR_STATUS and rng.random() < 0.3:
            pos = msgs.templates[topic].decode(data)["position"]
            extra.append(legacy.encode(stamp, pos[:7]))           # before ``activation``
        if rng.random() < 0.5:
            extra.insert(0, data)
        else:
            extra.append(data)
        for d in extra:
            mem.write(topic, stamp, d)
    if source == "file":
        with BagWriter(tmp_path / "bag", T.TOPIC_TYPES, flush_interval_ns=30_000_000) as w:
            w.add_run_info(info)
            for item in mem.messages():
                w.write(*item)
        assert read_message_chunks(tmp_path / "bag") is not None
        mem = tmp_path / "bag"
    skip = frozenset({T.ODOMETRY, T.CLOCK})
    one_seen, one_foreign = {}, {}
    one = {}
    for topic, stamp, vals in messages_of_run(mem, info, one_foreign, decode_skip=skip,
                                              seen=one_seen):
        s, v = one.setdefault(topic, ([], []))
        s.append(stamp)
        v.append(vals)
    assert sum(one_foreign.values()) > 2000 and set(one_foreign) >= set(one) - EVENT_TOPICS
    for batch in (1, 5, 2048):
        seen, foreign = {}, {}
        got = _per_topic(batches_of_run(mem, info, foreign, decode_skip=skip, seen=seen,
                                        batch=batch))
        assert foreign == one_foreign, batch
        assert got.keys() == one.keys()
        assert {t: s.stamps().tolist() for t, s in seen.items()} == \
            {t: s.stamps().tolist() for t, s in one_seen.items()}
        for topic, (stamps, vals) in one.items():
            assert np.concatenate(got[topic][0]).tolist() == stamps, (topic, batch)
            if topic in skip:
                assert all(v is None for v in got[topic][1]) and all(v is None for v in vals)
                continue
            for k in vals[0]:
                whole = np.concatenate([v[k] for v in got[topic][1]])
                assert whole.dtype == np.float64
                assert np.array_equal(whole, np.array([v[k] for v in vals]), equal_nan=True), k
