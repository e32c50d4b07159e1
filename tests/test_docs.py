"""The documentation: its generated pages are current, and "Getting started" works as printed.

Every ``sh`` block of ``docs/getting-started.md`` runs here exactly as printed, in order: the
install block in a fresh copy of this tree with a fresh virtual environment (as a newcomer
runs it), the others in a directory whose ``.venv`` is this test's own environment (the suite
installed, as after the install block) with this tree first on the path, so that they load
the kernels the other tests compiled.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
GETTING_STARTED = ROOT / "docs" / "getting-started.md"


def _gen_docs():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("gen_docs", ROOT / "tools" / "gen_docs.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_generated_reference_pages_are_what_the_generator_writes() -> None:
    gen = _gen_docs()
    for path, text in gen.pages().items():
        assert path.read_text() == text, (
            f"{path.relative_to(ROOT)} is stale: run python tools/gen_docs.py")


def test_the_generator_says_which_page_is_stale(tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    gen = _gen_docs()
    pages = {tmp_path / path.name: text for path, text in gen.pages().items()}
    for path, text in pages.items():
        path.write_text(text)
    stale = tmp_path / "nodes.md"
    stale.write_text(pages[stale] + "| an edit by hand |\n")
    monkeypatch.setattr(gen, "pages", lambda: pages)
    monkeypatch.setattr(gen, "ROOT", tmp_path)
    assert gen.main(["--check"]) == 1
    stale.write_text(pages[stale])
    assert gen.main(["--check"]) == 0


def _blocks() -> list[str]:
    text = GETTING_STARTED.read_text()
    blocks = re.findall(r"```sh\n(.*?)```", text, re.S)
    assert len(blocks) >= 5, "Getting started lost its commands"
    assert text.count("```") == 2 * len(blocks), "every code block there is a sh block, run"
    return blocks


def _run(block: str, cwd: Path, env: dict[str, str], timeout: float) -> str:
    done = subprocess.run(["bash", "-euo", "pipefail", "-c", block], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, f"{block}\nexit {done.returncode}\n{done.stdout[-3000:]}\n" \
                                 f"{done.stderr[-3000:]}"
    return done.stdout


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return env


def _tree_copy(dst: Path) -> None:
    """This tree's files as a clone has them (tracked and new, not ignored)."""
    listed = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT,
                            capture_output=True, text=True)
    if listed.returncode == 0 and listed.stdout:
        for name in listed.stdout.splitlines():
            src = ROOT / name
            if src.is_file():
                (dst / name).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, dst / name)
    else:
        shutil.copytree(ROOT, dst, dirs_exist_ok=True, symlinks=True,
                        ignore=shutil.ignore_patterns(".venv", "build", "runs", ".git",
                                                      "__pycache__", "*.egg-info"))


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_getting_started_installs_as_printed_in_a_fresh_environment(tmp_path: Path) -> None:
    blocks = _blocks()
    install = [b for b in blocks if "pip install" in b]
    assert len(install) == 1
    tree = tmp_path / "clone"
    tree.mkdir()
    _tree_copy(tree)
    env = {k: v for k, v in _env().items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    env["PATH"] = os.pathsep.join(p for p in env["PATH"].split(os.pathsep)
                                  if not p.startswith(sys.prefix))
    _run(install[0], tree, env, 840)
    listing = _run(blocks[blocks.index(install[0]) + 1], tree, env, 120)
    for name in ("III", "IV", "gsta", "sta_aw", "head", "sigma"):
        assert re.search(rf"\b{re.escape(name)}\b", listing), name


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_getting_started_runs_as_printed(tmp_path: Path) -> None:
    blocks = [b for b in _blocks() if "pip install" not in b]
    (tmp_path / ".venv").symlink_to(sys.prefix)
    (tmp_path / "bags").symlink_to(ROOT / "bags")
    env = _env()
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(
        os.pathsep)
    out = ""
    for block in blocks:
        out += _run(block, tmp_path, env, 900)
    runs = tmp_path / "runs"
    for run in ("first", "first-graph"):
        metrics = json.loads((runs / run / "metrics.json").read_text())
        assert metrics["status"] == "completed" and metrics["controller"] == "gsta", run
        assert metrics["duration_s"] == pytest.approx(5.0)
    compared = (runs / "compare.md").read_text()
    assert compared.count("- scenario I.I, controller gsta: 5.0 s simulated") == 2, compared
    assert "# Scenario I.I" in out   # the report's head, printed
    assert (runs / "III-gsta-switch" / "viz.mcap").stat().st_size > 0
    assert json.loads((runs / "III-gsta-switch" / "metrics.json").read_text())["steps"] > 0
