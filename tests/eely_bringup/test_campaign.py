"""Campaign files: validation, expansion into ``eely sim`` runs, rows."""

from __future__ import annotations

import re

import pytest
import yaml

from eely_bringup.campaign import (
    CampaignError,
    Criterion,
    draw_seed,
    expand,
    flatten,
    list_campaigns,
    load_campaign,
    row_of,
    validate_runs,
)
from eely_bringup.overrides import parse_overrides

BASE = {"id": "t", "scenarios": ["IV"], "controllers": ["pid", "gsta"], "draws": 3,
        "seed": 5, "set": {"duration": 2.0},
        "parameters": {"world.current.speed.mean": {"dist": "uniform", "low": 0.1,
                                                    "high": 0.5}},
        "criteria": {"ame.settled.position": {"max": 0.05},
                     "sigma.min": {"min": "sigma.sigma_min", "offset": -0.005}}}


def write(tmp_path, data, name="c.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def test_the_shipped_campaigns_are_listed_and_valid():
    ids = [cid for cid, _, _ in list_campaigns()]
    assert {"IV-robustness", "IV-robust-laws"} <= set(ids)
    laws = load_campaign("IV-robust-laws")
    assert laws.n_runs == 600 and set(laws.controllers) == {"pid", "sta", "gsta", "pid_aw",
                                                             "sta_aw", "gsta_aw"}
    assert len({r.id for r in expand(laws)}) == 600
    camp = load_campaign("IV-robustness")
    assert camp.n_runs == 150 and camp.controllers == ("pid", "sta", "gsta")
    runs = expand(camp)
    assert validate_runs(runs[:6]) == {"dls"}        # what a worker loads the kernels of
    assert len({r.id for r in runs}) == 150


def test_validation_gives_the_allocation_methods_of_the_runs(tmp_path):
    data = {**BASE, "variants": {"dls": {}, "qp": {"allocation.method": "constrained"}}}
    runs = expand(load_campaign(write(tmp_path, data)))
    assert validate_runs(runs) == {"dls", "constrained"}
    assert validate_runs([r for r in runs if r.variant == "dls"]) == {"dls"}


def test_expansion_shares_each_draw_across_controllers(tmp_path):
    camp = load_campaign(write(tmp_path, BASE))
    runs = expand(camp)
    assert [r.index for r in runs] == list(range(6))
    assert [(r.draw, r.controller) for r in runs] == [(0, "pid"), (0, "gsta"), (1, "pid"),
                                                     (1, "gsta"), (2, "pid"), (2, "gsta")]
    for a, b in zip(runs[::2], runs[1::2], strict=True):
        assert a.sets == b.sets and a.seed == b.seed       # common random numbers
    seeds = [r.seed for r in runs[::2]]
    assert len(set(seeds)) == 3 and all(0 <= s < 2 ** 63 for s in seeds)
    speeds = [dict(r.values)["world.current.speed.mean"] for r in runs[::2]]
    assert len(set(speeds)) == 3 and all(0.1 <= v <= 0.5 for v in speeds)
    over = parse_overrides(runs[2].sets)
    assert over == {"duration": 2.0, "world.current.speed.mean": speeds[1],
                    "world.seed": draw_seed(5, 1)}
    assert expand(load_campaign(write(tmp_path, BASE, "d.yaml"))) == runs   # reproducible


def test_grid_and_variants_multiply_the_runs(tmp_path):
    data = dict(BASE, grid={"allocation.method": ["dls", "constrained"]},
                variants={"study": {}, "stiff": {"gains.gsta.head.k1": 9.0}})
    camp = load_campaign(write(tmp_path, data))
    runs = expand(camp)
    assert camp.n_runs == len(runs) == 2 * 2 * 3 * 2
    stiff = [r for r in runs if r.variant == "stiff" and r.grid_point == 1]
    assert all("gains.gsta.head.k1=9.0" in r.sets and "allocation.method=constrained" in r.sets
               for r in stiff)
    assert stiff[0].id == "IV-stiff-pid-g1-d0000"


def test_overrides_go_to_the_campaign_or_to_every_run(tmp_path):
    path = write(tmp_path, BASE)
    camp = load_campaign(path, {"draws": 2, "duration": 1.0, "controllers": ["sta"],
                                "criteria.sigma.min.offset": 0.0})
    assert camp.draws == 2 and camp.controllers == ("sta",) and dict(camp.set)["duration"] == 1.0
    assert [c for c in camp.criteria if c.metric == "sigma.min"][0].offset == 0.0


@pytest.mark.parametrize(("change", "field"), [
    ({"colour": 1}, "colour"),
    ({"id": "a b"}, "id"),
    ({"controllers": ["pid", "lqr"]}, r"controllers\[1\]"),
    ({"scenarios": ["V"]}, r"scenarios\[0\]"),
    ({"draws": 0}, "draws"),
    ({"seed": -1}, "seed"),
    ({"record": "video"}, "record"),
    ({"parameters": {"world.current.speed.mean": {"dist": "beta"}}},
     r"parameters.world.current.speed.mean.dist"),
    ({"parameters": {"duration": {"dist": "uniform", "low": 1.0, "high": 0.5}}},
     r"parameters.duration.high"),
    ({"grid": {"allocation.method": []}}, r"grid.allocation.method"),
    ({"set": {"duration": 2.0, "world.current.speed.mean": 0.2}},
     r"parameters.world.current.speed.mean"),
    ({"criteria": {"sigma.min": {"min": 0.1, "max": 0.2}}}, r"criteria.sigma.min"),
    ({"criteria": {"sigma.min": {"min": 0.1, "offset": "a"}}}, r"criteria.sigma.min.offset"),
])
def test_a_bad_campaign_names_its_field(tmp_path, change, field):
    with pytest.raises(CampaignError, match=field):
        load_campaign(write(tmp_path, dict(BASE, **change)))


def test_a_bad_run_is_named_before_anything_runs(tmp_path):
    data = dict(BASE, parameters={"world.current.speed.mean": {
        "dist": "uniform", "low": 0.1, "high": 9.0}})
    runs = expand(load_campaign(write(tmp_path, data)))
    with pytest.raises(CampaignError, match=r"run IV-default-pid-d000\d: "
                                            r"world.current.speed.mean"):
        validate_runs(runs)


def test_unknown_campaign_lists_the_shipped():
    with pytest.raises(CampaignError, match="IV-robustness"):
        load_campaign("nope")


def test_criteria_and_rows():
    c = Criterion("sigma.min", "min", "sigma.sigma_min", -0.005)
    assert c.holds({"sigma.min": 0.0951, "sigma.sigma_min": 0.1})
    assert not c.holds({"sigma.min": 0.0949, "sigma.sigma_min": 0.1})
    assert not c.holds({"sigma.min": None, "sigma.sigma_min": 0.1})
    assert c.describe() == "sigma.min >= sigma.sigma_min - 0.005"
    assert flatten({"a": {"b": [1.0, 2.0], "c": [[1, 2], [3, 4]]}, "d": "x"}) == {
        "a.b.0": 1.0, "a.b.1": 2.0, "a.c.0.0": 1, "a.c.0.1": 2, "a.c.1.0": 3, "a.c.1.1": 4,
        "d": "x"}
    camp = load_campaign("IV-robustness")
    run = expand(camp)[0]
    metrics = {"status": "completed", "ame": {"settled": {"x": 0.01, "y": 0.04, "z": 0.02}},
               "sigma": {"min": 0.2, "sigma_min": 0.1},
               "world": {"drawn": {"drag": {"C_dx": [0.9, 1.1]}, "thruster_gain": [1.0, 0.5]}}}
    row = row_of(run, camp.id, metrics, "completed", "", camp.criteria, {})
    assert row["ame.settled.position"] == 0.04 and row["pass"] is True
    assert row["world.drawn.drag.mean"] == pytest.approx(1.0)
    assert row["world.drawn.thruster_gain.mean"] == 0.75
    assert row["command"].startswith("eely sim IV --controller pid --set duration=60.0")
    failed = row_of(run, camp.id, metrics, "diverged", "x", camp.criteria, {})
    assert failed["pass"] is False


def test_the_command_line_names_the_fault_and_writes_nothing(tmp_path, capsys):
    from eely_bringup.cli import main

    bad = write(tmp_path, dict(BASE, controllers=["pid", "lqr"]))
    out = tmp_path / "out"
    assert main(["campaign", str(bad), "--out", str(out)]) == 2
    listed = re.search(r"eely: error: controllers\[1\]: must be an installed control law "
                       r"\(([^)]*)\), got 'lqr'", capsys.readouterr().err)
    assert listed and {"pid", "sta", "gsta", "pid_aw", "sta_aw", "gsta_aw"} <= set(
        listed.group(1).split(", "))
    assert main(["campaign", "IV-robustness", "--out", str(out), "--set",
                 "parameters.world.current.speed.mean.high=7.0"]) == 2
    assert "run IV-default-pid-d00" in capsys.readouterr().err
    assert not out.exists()
    assert main(["campaigns"]) == 0
    listed = capsys.readouterr().out
    assert "IV-robustness" in listed and "150 runs" in listed
