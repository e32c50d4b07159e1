"""The 12 full runs of the study (4 scenarios x 3 controllers), SPEC 7 durations.

The reference set is ``tests/fixtures/metrics_12_runs.portable.json``: the metrics in
portable mode (:mod:`eely_bringup.portable`, ``tools/portable_fixture.py``), which every
x86-64-v2 machine reproduces bit for bit. The 12 runs are made in portable mode and each
``metrics.json`` (apart from ``wall_s``) must equal it exactly.

Natively, the libraries pick their kernels for the host CPU (OpenBLAS's, numpy's loops,
libm's; numba's code gives the same bits on every target): another CPU gives other
round-off, which the sliding-mode laws amplify over 100-300 s (settled errors at their
chattering floor change by up to 80 %, the instant of a flat sigma's minimum by seconds).
The :data:`NATIVE` runs are also made natively and held against the native sets (up to
round-off, rel 1e-9): ``tests/fixtures/metrics_12_runs.json`` (a CPU not recorded) and
``tests/fixtures/metrics_12_runs.znver3.json`` (the libraries' kernels of AMD Zen 3).
On a CPU with a native set the match must be exact; on any other the native runs must agree
with the nearest set, the portable one included, physically (:func:`_physically_close`:
2e-3 m, deg or absolute, or 1 %; the instant of sigma's minimum not compared; mode switches
within 10 %).
"""

import json
import math
from pathlib import Path

import pytest

from eely_bringup.runner import build_run, run_to_directory
from eely_model.jit import check_kernel_cache
from eely_model.scenario import load_scenario
from eely_osf_controller import load_gains
from tests.eely_bringup.workers import run_pool

pytestmark = pytest.mark.slow


SCENARIOS = ("I.I", "I.II", "II", "III")
LAWS = ("pid", "sta", "gsta")
NATIVE = (*((s, law) for s in ("I.I", "I.II") for law in LAWS), ("III", "gsta"))
"""The runs also made natively (the libraries' kernels of this host) and held against the
native sets: the 100 s scenarios with every law, and III with GSTA."""


def _run(out: Path, scenario: str, law: str) -> None:
    check_kernel_cache()          # the metrics are checked here; figures in test_viz, test_cli
    run_to_directory(build_run(load_scenario(scenario), law, load_gains()), out, plots=False,
                     keep_bag=False)        # the same metrics as from the bag, bit for bit


def _run_all(root: Path, portable: bool, which=None) -> Path:
    """The runs ``which`` (default: all 12) into ``root``, one worker process per core (each
    run is single-threaded)."""
    which = [(s, law) for s in SCENARIOS for law in LAWS] if which is None else which
    jobs = sorted(which, key=lambda j: -load_scenario(j[0]).duration)      # longest first
    with run_pool(portable) as pool:
        for f in [pool.submit(_run, root / f"{s}-{law}", s, law) for s, law in jobs]:
            f.result()
    return root


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The :data:`NATIVE` runs, natively."""
    return _run_all(tmp_path_factory.mktemp("full"), portable=False, which=NATIVE)


@pytest.fixture(scope="module")
def portable_runs(tmp_path_factory):
    """All 12 runs in portable mode."""
    return _run_all(tmp_path_factory.mktemp("portable"), portable=True)


def _metrics(root, scenario, law):
    return json.loads((root / f"{scenario}-{law}" / "metrics.json").read_text())


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_full_run_completes(portable_runs, scenario, law):
    m = _metrics(portable_runs, scenario, law)
    assert m["status"] == "completed"
    assert m["steps"] == load_scenario(scenario).steps
    if scenario == "III":
        assert m["sigma"]["min"] >= 0.10 - 0.005
    if scenario in ("I.I", "I.II"):
        settled = m["ame"]["settled"]
        assert max(settled[c] for c in ("x", "y", "z")) < 1e-3
    if scenario == "I.II":
        assert max(settled[f"q{i}"] for i in range(1, 9)) < 0.05


FIXTURES_DIR = Path(__file__).parents[1] / "fixtures"
PORTABLE = FIXTURES_DIR / "metrics_12_runs.portable.json"
REFERENCES = {"reference": (FIXTURES_DIR / "metrics_12_runs.json", None),
              "znver3": (FIXTURES_DIR / "metrics_12_runs.znver3.json", "znver3"),
              "portable": (PORTABLE, None)}
"""Native reference sets: name -> (file, the CPU they were made on; None: any)."""


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_portable_runs_equal_the_portable_fixture_bit_for_bit(portable_runs, scenario, law):
    got = dict(_metrics(portable_runs, scenario, law))
    got.pop("wall_s")
    assert got == json.loads(PORTABLE.read_text())[f"{scenario}-{law}"]


def host_cpu() -> str:
    """The CPU numba compiles the kernels for (LLVM's name: ``znver3``, ``skylake-avx512``)."""
    import llvmlite.binding as llvm

    return str(llvm.get_host_cpu_name())


def _physically_close(got, want, where, mismatches):
    """The same behaviour on another CPU: every number within 2e-3 or 1 %, counts equal."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and set(got) == set(want), f"{where}: keys differ"
        for k in want:
            if k != "min_t":                  # the instant of a flat curve's minimum
                _physically_close(got[k], want[k], f"{where}.{k}", mismatches)
    elif where.endswith("mode_switches") and want is not None and got is not None:
        if abs(got - want) > 0.1 * want + 2:
            mismatches.append(f"{where}: {got!r} != {want!r}")
    elif isinstance(want, float) and isinstance(got, float):
        if not math.isclose(got, want, rel_tol=1e-2, abs_tol=2e-3):
            mismatches.append(f"{where}: {got!r} != {want!r}")
    elif got != want:
        mismatches.append(f"{where}: {got!r} != {want!r}")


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


@pytest.mark.parametrize(("scenario", "law"), NATIVE)
def test_full_run_metrics_equal_the_fixture(runs, scenario, law):
    got = dict(_metrics(runs, scenario, law))
    got.pop("wall_s")
    got = _as_the_first_sets(got)
    name = f"{scenario}-{law}"
    found: dict[str, list[str]] = {}
    for ref, (path, _cpu) in REFERENCES.items():
        found[ref] = []
        want = json.loads(path.read_text())[name]
        _compare(got, _as_the_first_sets(want) if path == PORTABLE else want, name,
                 found[ref])
    if any(not m for m in found.values()):
        return                                # equal to a reference set up to round-off
    cpu = host_cpu()
    known = [ref for ref, (_, c) in REFERENCES.items() if c == cpu]
    assert not known, f"on {cpu}, differs from {known[0]}:\n" + "\n".join(found[known[0]])
    nearest = min(found, key=lambda ref: len(found[ref]))
    want = json.loads(REFERENCES[nearest][0].read_text())[name]
    loose: list[str] = []
    _physically_close(got, _as_the_first_sets(want) if nearest == "portable" else want, name,
                      loose)
    assert not loose, (f"on {cpu} (no reference set), differs physically from {nearest}:\n"
                       + "\n".join(loose))


def _as_the_first_sets(got):
    """The metrics as the first two reference sets hold them: the entries added since are
    checked (a clean run, the study's allocation and switch) and left out."""
    got = dict(got)
    assert got.pop("foreign_messages") == {}          # added after the fixture: a clean run
    assert got.pop("foreign_publishers") == 0
    # added after the fixture: the study's allocation and switch, reported
    assert got.pop("allocation_options") == {"method": "dls", "damping": "fixed",
                                             "lambda": None, "threshold": 0.05, "failed": []}
    assert got.pop("command")["max_step_change"] > 0.0
    alloc = got.pop("allocation")
    assert sum(alloc["steps"].values()) == got["recorded_steps"]
    assert set(alloc["steps"]) <= {"inside", "exceeds"} and alloc["min_scale"] == 1.0
    sigma = dict(got["sigma"])
    assert sigma.pop("activation", "switch") == "switch"
    got["sigma"] = sigma
    return got
