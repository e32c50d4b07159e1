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
