"""The ``eely`` command line."""

from __future__ import annotations

import re

from eely_bringup.cli import main


def test_eely_model_prints_the_calibration(capsys):
    assert main(["model"]) == 0
    out = capsys.readouterr().out
    assert "I-shape: head at [3. 0. 0.] m" in out and "rank B = 13" in out
    assert re.search(r"base at \[-0\.8376\s+2\.3514\s+0\.\s*\] m", out)
    assert "sigma = 0.2854, rank B = 14" in out


def test_eely_model_reports_a_bad_file(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("environment: {rho: -1.0, gravity: 9.81}\n")
    assert main(["model", "--params", str(bad)]) == 2
    assert "eely: error:" in capsys.readouterr().err


def test_eely_scenarios_lists_the_five(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for sid in ("I.I", "I.II", "II", "III", "IV"):
        assert re.search(rf"^{re.escape(sid)}\s", out, re.M)
    assert "sigma (set-based) > head" in out


def test_eely_sim_writes_a_run_directory(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["sim", "I.II", "--controller", "gsta", "--out", str(out), "--duration", "1",
                 "--set", "gains.gsta.head.k1=8"]) == 0
    for name in ("bag/metadata.yaml", "bag/bag.mcap", "metrics.json", "report.md",
                 "plots/errors.png", "plots/sigma.png", "plots/actuators.png",
                 "plots/path3d.png"):
        assert (out / name).is_file(), name
    assert "| q1 [deg] |" in capsys.readouterr().out
    assert main(["sim", "I.II", "--controller", "gsta", "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err


def test_without_out_a_run_goes_to_runs_scenario_law_time(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["sim", "I.I", "--controller", "pid", "--duration", "0.1", "--no-plots"]) == 0
    said = capsys.readouterr()
    (run,) = (tmp_path / "runs").iterdir()
    assert re.fullmatch(r"I\.I-pid-\d{8}T\d{6}Z", run.name)
    assert f"eely: writing the run to runs/{run.name}" in said.err
    assert (run / "metrics.json").is_file() and (run / "bag" / "metadata.yaml").is_file()


def test_a_ctrl_c_no_command_takes_is_one_line_and_exit_130(capsys, monkeypatch):
    """A Ctrl-C outside what a command handles itself (``eely launch`` after its nodes
    have stopped, while it writes the report): one line, no traceback, exit 130."""
    import eely_bringup.cli as cli

    def interrupted() -> int:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_scenarios", interrupted)
    assert main(["scenarios"]) == 130
    err = capsys.readouterr().err
    assert err == ("eely: interrupted (Ctrl-C); what was written is kept (a run without its "
                   "report: eely report DIR)\n"), err


def test_eely_sim_says_when_it_compiles_the_kernels(tmp_path, capsys, monkeypatch):
    """After an install (the kernel caches just dropped) the first step waits for the
    compile: ``eely sim`` says so first; with the caches in place it says nothing."""
    import eely_bringup.cli as cli

    for fresh in (True, False):
        monkeypatch.setattr(cli, "check_kernel_cache", lambda fresh=fresh: fresh)
        assert main(["sim", "I.I", "--controller", "gsta", "--out", str(tmp_path / str(fresh)),
                     "--duration", "0.1", "--no-plots"]) == 0
        assert ("compiling the numerical kernels" in capsys.readouterr().err) is fresh


def test_no_plots_writes_the_same_metrics_and_tables_without_the_figures(tmp_path, capsys):
    """``--no-plots`` (sim and report): no ``plots/`` and no figures in ``report.md``; the
    metrics and the tables are those of the run drawn with its figures."""
    import json

    def metrics(d):
        m = json.loads((d / "metrics.json").read_text())
        m.pop("wall_s")
        return m

    drawn, bare = tmp_path / "drawn", tmp_path / "bare"
    for out, extra in ((drawn, []), (bare, ["--no-plots"])):
        assert main(["sim", "I.II", "--controller", "pid", "--out", str(out), "--duration",
                     "0.5", *extra]) == 0
    capsys.readouterr()
    assert (drawn / "plots" / "snake.gif").is_file() and not (bare / "plots").exists()
    assert "## Figures" in (drawn / "report.md").read_text()
    assert "## Figures" not in (bare / "report.md").read_text()
    assert metrics(bare) == metrics(drawn)

    def tables(d):                    # the report without its figures and wall time
        text = (d / "report.md").read_text().split("\n## Figures")[0]
        return re.sub(r"wall \d+\.\d s", "wall", text)

    assert "| q8 [deg] |" in tables(bare) and tables(bare) == tables(drawn)
    assert main(["report", str(bare), "--no-plots"]) == 0
    assert not (bare / "plots").exists() and metrics(bare) == metrics(drawn)
    assert "| q8 [deg] |" in capsys.readouterr().out
    assert main(["report", str(bare)]) == 0                   # drawn later, from the bag
    capsys.readouterr()
    assert (bare / "plots" / "snake.gif").is_file()
    assert "## Figures" in (bare / "report.md").read_text()


def test_eely_sim_rejects_bad_overrides(tmp_path, capsys):
    assert main(["sim", "III", "--controller", "pid", "--out", str(tmp_path / "a"),
                 "--set", "tasks.1.kind=elbow"]) == 2
    assert re.search(r"tasks\[1\].kind: must be an installed task kind \(head, (.*, )?joints, "
                     r"sigma(, .*)?\), got 'elbow'", capsys.readouterr().err)
    assert main(["sim", "III", "--controller", "pid", "--out", str(tmp_path / "b"),
                 "--set", "durration=5"]) == 2
    assert "durration: unknown key" in capsys.readouterr().err
    assert main(["sim", "V", "--controller", "pid", "--out", str(tmp_path / "c")]) == 2
    assert "unknown scenario 'V'" in capsys.readouterr().err
    assert main(["sim", "III", "--controller", "pid", "--out", str(tmp_path / "d"),
                 "--set", "gains.pid.head.kp=-3"]) == 2
    assert "pid.head.kp: must be in [0, inf)" in capsys.readouterr().err


def test_eely_sim_in_an_imperfect_world(tmp_path, capsys):
    """--set world.* reaches the plant: the seed picks the draw, metrics.json holds it, the
    bag has ground truth and the delivered actuation; bad values stop before anything runs."""
    import json

    from eely_msgs_py import topics as T
    from eely_msgs_py.bag import read_run_info
    runs = {}
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        out = tmp_path / name
        assert main(["sim", "IV", "--controller", "gsta", "--out", str(out), "--duration", "1",
                     "--no-plots", "--set", f"world.seed={seed}",
                     "--set", "world.uncertainty.mass={dist: uniform, low: 0.99, high: 1.01}"]
                    ) == 0
        runs[name] = json.loads((out / "metrics.json").read_text())
    report = capsys.readouterr().out
    assert "| gsta | 3 | yes | completed |" in report
    a, b, c = runs["a"], runs["b"], runs["c"]
    assert a["world"]["seed"] == 3 and c["world"]["seed"] == 4
    assert len(a["world"]["drawn"]["mass"]) == 9 and a["world"]["drawn"] == b["world"]["drawn"]
    assert a["world"]["drawn"] != c["world"]["drawn"]
    assert a["rmse"] == b["rmse"] and a["rmse"] != c["rmse"]
    assert a["survived"] is True and a["world"]["actuators"]["thrust_n"] == [-30.0, 40.0]
    assert read_run_info(tmp_path / "a" / "bag")["world"] == a["world"]
    import yaml
    meta = yaml.safe_load((tmp_path / "a" / "bag" / "metadata.yaml").read_text())
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]}
    assert all(counts[t] == 500 for t in T.WORLD_TOPICS)
    # the perfect world has none of them
    assert main(["sim", "III", "--controller", "gsta", "--out", str(tmp_path / "p"),
                 "--duration", "0.1", "--no-plots"]) == 0
    assert "world" not in json.loads((tmp_path / "p" / "metrics.json").read_text())
    capsys.readouterr()
    bad = tmp_path / "bad"
    assert main(["sim", "IV", "--controller", "pid", "--out", str(bad),
                 "--set", "world.current.speed.std=-1"]) == 2
    assert "world.current.speed.std: must be in [0, 5], got -1" in capsys.readouterr().err
    assert not bad.exists()                                # nothing ran, nothing written


def test_eely_sim_and_report_compare_switch_and_smooth_dls_and_constrained(tmp_path, capsys):
    """``--set allocation.method=constrained`` and ``--set tasks.0.set_based.activation=
    smooth`` from the command line; ``eely report`` puts the runs side by side with the
    command's per-step change at the switches, the switches and the allocation's record."""
    common = ["--controller", "gsta", "--duration", "15", "--set",
              "tasks.0.set_based.sigma_min=0.27"]
    runs = {"switch": [], "smooth": ["--set", "tasks.0.set_based.activation=smooth",
                                     "--set", "allocation.method=constrained"]}
    for name, extra in runs.items():
        assert main(["sim", "III", *common, *extra, "--no-plots", "--out",
                     str(tmp_path / name)]) == 0
    capsys.readouterr()
    assert main(["report", str(tmp_path / "switch"), str(tmp_path / "smooth"),
                 "--no-plots"]) == 0
    out = capsys.readouterr().out
    rows = {m.group(1): m.group(0) for m in re.finditer(
        r"^\| gsta \| (switch|smooth) \| .*$", out, re.M)}
    assert "| dls (fixed) |" in rows["switch"]
    assert "| constrained (adaptive) |" in rows["smooth"]
    cells = {k: [c.strip() for c in v.split("|")[1:-1]] for k, v in rows.items()}
    smooth_du = max(float(c) for c in cells["smooth"][3:5] if c != "-")
    assert float(cells["switch"][3]) > 10 * smooth_du           # du at the switches
    assert int(cells["switch"][5]) > 50 and int(cells["smooth"][5]) <= 5  # switches
    assert cells["smooth"][6] == "100.0 %"                      # the band holds sigma
