"""The 12 full runs of the study (4 scenarios x 3 controllers), SPEC 7 durations.

Each run's ``metrics.json`` must equal, apart from ``wall_s``, the committed fixture
``tests/fixtures/metrics_12_runs.json``: the metrics of these runs on the commit before the
architecture redesign (issue 9), so that the redesign provably changed no behaviour.
"""

import json
import math
from pathlib import Path

import pytest

from eely_bringup.runner import build_run, run_to_directory
from eely_model.scenario import load_scenario
from eely_osf_controller import load_gains

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    return tmp_path_factory.mktemp("full")


def _metrics(root, scenario, law):
    out = root / f"{scenario}-{law}"
    if not (out / "metrics.json").exists():
        run_to_directory(build_run(load_scenario(scenario), law, load_gains()), out)
    return json.loads((out / "metrics.json").read_text())


@pytest.mark.parametrize("law", ["pid", "sta", "gsta"])
@pytest.mark.parametrize("scenario", ["I.I", "I.II", "II", "III"])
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


@pytest.mark.parametrize("law", ["pid", "sta", "gsta"])
@pytest.mark.parametrize("scenario", ["I.I", "I.II", "II", "III"])
def test_full_run_metrics_equal_the_fixture(runs, scenario, law):
    got = dict(_metrics(runs, scenario, law))
    got.pop("wall_s")
    mismatches: list[str] = []
    _compare(got, FIXTURE[f"{scenario}-{law}"], f"{scenario}-{law}", mismatches)
    assert not mismatches, "\n".join(mismatches)
