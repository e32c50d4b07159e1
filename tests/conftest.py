"""Shared fixtures: the default model, seeded random states, the study's shapes."""

from __future__ import annotations

import numpy as np
import pytest

from eely_model import EelyModel, load_model, load_parameters
from eely_model.jit import check_kernel_cache
from eely_osf_controller import plugins

U_SHAPE = np.array([np.pi / 6, 0, np.pi / 6, 0, np.pi / 6, 0, np.pi / 6, 0])
I_SHAPE = np.zeros(8)
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


@pytest.fixture(scope="session")
def model() -> EelyModel:
    return load_model()


@pytest.fixture(scope="session")
def conservative_model() -> EelyModel:
    """Added mass kept; damping, current and restoring forces off."""
    params = load_parameters().with_hydrodynamics(C_dx=0.0, C_dphi=0.0, C_dc=0.0, C_dl=0.0)
    return EelyModel(params.with_environment(buoyancy_ratio=1.0, current=(0.0, 0.0, 0.0)))


def random_state(model: EelyModel, rng: np.random.Generator, speed: float = 0.3) -> np.ndarray:
    """A seeded random state: pose, joint angles in [-1, 1] rad, twist and rates ~ speed."""
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    return model.make_state(rng.normal(size=3), quat, rng.uniform(-1.0, 1.0, model.n_joints),
                            speed * rng.normal(size=6), speed * rng.normal(size=model.n_joints))


def simulate(model: EelyModel, x0: np.ndarray, u: np.ndarray, h: float, steps: int
             ) -> np.ndarray:
    """Trajectory (steps + 1, n_x) with ``u`` held."""
    out = np.empty((steps + 1, x0.size))
    out[0] = x0
    for k in range(steps):
        out[k + 1] = model.step(k * h, out[k], u, h)
    return out


MODULE = "tests.eely_osf_controller.plugin_laws"
ENTRY_POINTS = f"""[eely.laws]
pd = {MODULE}:PdLaw
broken = no_such_module_anywhere:Law
notalaw = json:dumps
misnamed = {MODULE}:MisnamedLaw
incomplete = {MODULE}:IncompleteLaw
negative = {MODULE}:NegativeLaw
wrong_shape = {MODULE}:WrongShapeLaw
"""


def _install(root, name: str, entry_points: str) -> None:
    """A distribution's dist-info folder (metadata, entry points) under ``root``."""
    dist = root / f"{name.replace('-', '_')}-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(entry_points)


@pytest.fixture
def fake_plugins(tmp_path, monkeypatch):
    """The fake distribution ``fake-eely-plugins`` installed (on sys.path) for one test: the
    laws of tests/eely_osf_controller/plugin_laws.py, a working PD and broken ones."""
    _install(tmp_path, "fake-eely-plugins", ENTRY_POINTS)
    monkeypatch.syspath_prepend(str(tmp_path))
    plugins.refresh()
    yield tmp_path
    monkeypatch.undo()
    plugins.refresh()


def pytest_configure(config: pytest.Config) -> None:
    """The suite's one numba cache check, before any kernel runs (eely_model.jit)."""
    check_kernel_cache()


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """A run that collects no test fails (exit 1), so pytest's exit 5 cannot pass CI."""
    if exitstatus == pytest.ExitCode.NO_TESTS_COLLECTED:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
