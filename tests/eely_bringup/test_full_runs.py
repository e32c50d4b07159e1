"""The 12 full runs of the study (4 scenarios x 3 controllers), SPEC 7 durations.

Each run's ``metrics.json`` must equal, apart from ``wall_s``, the committed fixture
``tests/fixtures/metrics_12_runs.json``: the metrics of these runs on the commit before the
architecture redesign (issue 9), so that the redesign provably changed no behaviour.
"""

import json
import math
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from eely_bringup.runner import build_run, run_to_directory
from eely_model.jit import check_kernel_cache
from eely_model.scenario import load_scenario
from eely_osf_controller import load_gains

pytestmark = pytest.mark.slow


SCENARIOS = ("I.I", "I.II", "II", "III")
LAWS = ("pid", "sta", "gsta")


def _run(out: Path, scenario: str, law: str) -> None:
    check_kernel_cache()          # the metrics are checked here; figures in test_viz, test_cli
    run_to_directory(build_run(load_scenario(scenario), law, load_gains()), out, plots=False)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """All 12 runs, one worker process per core (each run is single-threaded)."""
    root = tmp_path_factory.mktemp("full")
    jobs = sorted(((s, law) for s in SCENARIOS for law in LAWS),
                  key=lambda j: -load_scenario(j[0]).duration)      # longest first
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=max(1, min(2, os.cpu_count() or 1)),
                             mp_context=ctx) as pool:
        for f in [pool.submit(_run, root / f"{s}-{law}", s, law) for s, law in jobs]:
            f.result()
    return root


def _metrics(root, scenario, law):
    return json.loads((root / f"{scenario}-{law}" / "metrics.json").read_text())


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_full_run_completes(runs, scenario, law):
    m = _metrics(runs, scenario, law)
    assert m["status"] == "completed"
    assert m["steps"] == load_scenario(scenario).steps
    if scenario == "III":
        assert m["sigma"]["min"] >= 0.10 - 0.005
    if scenario in ("I.I", "I.II"):
        settled = m["ame"]["settled"]
        assert max(settled[c] for c in ("x", "y", "z")) < 1e-3
    if scenario == "I.II":
        assert max(settled[f"q{i}"] for i in range(1, 9)) < 0.05


FIXTURE = json.loads((Path(__file__).parents[1] / "fixtures" / "metrics_12_runs.json")
                     .read_text())


def _compare(got, want, where, mismatches):
    if isinstance(want, dict):
        assert isinstance(got, dict) and set(got) == set(want), f"{where}: keys differ"
        for k in want:
            _compare(got[k], want[k], f"{where}.{k}", mismatches)
    elif isinstance(want, float) and isinstance(got, float):
        if got != want and not math.isclose(got, want, rel_tol=1e-9, abs_tol=0.0):
            mismatches.append(f"{where}: {got!r} != {want!r}")
    else:
        if got != want:
            mismatches.append(f"{where}: {got!r} != {want!r}")


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_full_run_metrics_equal_the_fixture(runs, scenario, law):
    got = dict(_metrics(runs, scenario, law))
    got.pop("wall_s")
    assert got.pop("foreign_messages") == {}          # added after the fixture: a clean run
    assert got.pop("foreign_publishers") == 0
    # added after the fixture (issue 11): the study's allocation and switch, reported
    assert got.pop("allocation_options") == {"method": "dls", "damping": "fixed",
                                             "lambda": None, "threshold": 0.05, "failed": []}
    assert got.pop("command")["max_step_change"] > 0.0
    alloc = got.pop("allocation")
    assert sum(alloc["steps"].values()) == got["recorded_steps"]
    assert set(alloc["steps"]) <= {"inside", "exceeds"} and alloc["min_scale"] == 1.0
    sigma = dict(got["sigma"])
    assert sigma.pop("activation", "switch") == "switch"
    got["sigma"] = sigma
    mismatches: list[str] = []
    _compare(got, FIXTURE[f"{scenario}-{law}"], f"{scenario}-{law}", mismatches)
    assert not mismatches, "\n".join(mismatches)
