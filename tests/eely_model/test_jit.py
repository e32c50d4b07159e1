"""The one explicit numba cache check: every kernel package's cache goes when any kernel
source changes, and nothing happens on import."""

from __future__ import annotations

import subprocess
import sys

from eely_model.jit import check_kernel_cache, kernel_sources


def _tree(root):
    for pkg in ("eely_model", "eely_reference"):
        (root / pkg / "__pycache__").mkdir(parents=True)
        (root / pkg / "k.py").write_text("@kernel\ndef f(x):\n    return x\n")
        (root / pkg / "plain.py").write_text("x = 1\n")
        (root / pkg / "__pycache__" / "k.f-1.py311.nbi").write_text("index")
        (root / pkg / "__pycache__" / "k.f-1.py311.1.nbc").write_text("code")


def test_a_changed_kernel_source_drops_every_package_cache(tmp_path):
    _tree(tmp_path)
    assert [p.parent.name for p in kernel_sources(tmp_path)] == ["eely_model", "eely_reference"]
    assert check_kernel_cache(tmp_path)                  # no stamp yet: dropped
    assert not list(tmp_path.rglob("*.nb[ic]"))
    (tmp_path / "eely_reference" / "__pycache__" / "k.f-1.py311.nbi").write_text("index")
    assert not check_kernel_cache(tmp_path)              # unchanged: kept
    assert list(tmp_path.rglob("*.nbi"))
    (tmp_path / "eely_model" / "plain.py").write_text("x = 2\n")
    assert not check_kernel_cache(tmp_path)              # not a kernel source: kept
    (tmp_path / "eely_model" / "k.py").write_text("@kernel\ndef f(x):\n    return 2 * x\n")
    assert check_kernel_cache(tmp_path)                  # a callee changed: every cache goes
    assert not list(tmp_path.rglob("*.nb[ic]"))


def test_a_module_with_only_inlined_helpers_is_a_kernel_source(tmp_path):
    """A module whose kernels are all ``@inline_kernel`` helpers still counts: its change
    drops every cache (its callers carry its code)."""
    _tree(tmp_path)
    helpers = tmp_path / "eely_model" / "helpers.py"
    helpers.write_text("@inline_kernel\ndef g(x):\n    return x\n")
    assert helpers in kernel_sources(tmp_path)
    assert check_kernel_cache(tmp_path)
    (tmp_path / "eely_model" / "__pycache__" / "k.f-1.py311.nbi").write_text("index")
    assert not check_kernel_cache(tmp_path)
    helpers.write_text("@inline_kernel\ndef g(x):\n    return -x\n")
    assert check_kernel_cache(tmp_path) and not list(tmp_path.rglob("*.nb[ic]"))


def test_inlined_helpers_give_the_bits_of_their_calls():
    """The inlined helpers (here the link Jacobians' column transport and the composite
    inertia's move) give their callers the bits of the same code called out of line."""
    import numba
    import numpy as np

    from eely_model import load_model
    from eely_model.dynamics import add_transformed_inertia, mass_matrix_crba
    from eely_model.kinematics import _transport_columns, chain_placements, link_jacobians

    out_of_line = numba.njit(_transport_columns.py_func)
    moved = numba.njit(add_transformed_inertia.py_func)

    @numba.njit
    def jacobians(r_joint, lengths, axes):
        n = lengths.shape[0]
        jac = np.zeros((n, 6, 5 + n))
        for k in range(6):
            jac[0, k, k] = 1.0
        for j in range(n - 1):
            out_of_line(r_joint, j, lengths[j], jac)
            jac[j + 1, 3:, 6 + j] = axes[j]
        return jac

    @numba.njit
    def composite(mass, r_joint, lengths):
        comp = mass.copy()
        scratch = np.empty((6, 3, 3))
        offset = np.zeros(3)
        for j in range(lengths.shape[0] - 2, -1, -1):
            offset[0] = lengths[j]
            moved(comp[j + 1], r_joint[j], offset, scratch, comp[j])
        return comp[0]

    km = load_model().kernel
    rng = np.random.default_rng(2)
    for _ in range(50):
        _, _, r_joint = chain_placements(rng.normal(size=8), km.axes, km.lengths)
        jac = link_jacobians(r_joint, km.axes, km.lengths)
        assert jac.tobytes() == jacobians(r_joint, km.lengths, km.axes).tobytes()
        m = mass_matrix_crba(km, r_joint, jac)
        assert m[:6, :6].tobytes() == np.ascontiguousarray(
            composite(km.mass, r_joint, km.lengths)).tobytes()


def test_importing_the_kernels_touches_no_cache(tmp_path):
    """In a copy of the packages with a stale stamp, importing every kernel module leaves
    the stamp and the cached kernels alone: only the explicit call checks."""
    import shutil
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    for pkg in ("eely_model", "eely_reference", "eely_osf_controller"):
        shutil.copytree(root / pkg, tmp_path / pkg,
                        ignore=shutil.ignore_patterns("*.nbi", "*.nbc", "*.stamp"))
    cache = tmp_path / "eely_model" / "__pycache__"
    cache.mkdir(exist_ok=True)
    (cache / "eely_kernels.stamp").write_text("stale")
    (cache / "old.nbi").write_text("index")
    code = ("import eely_model, eely_model.model, eely_reference, eely_osf_controller\n"
            "import eely_osf_controller.laws, eely_osf_controller.tasks\nprint('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, check=False, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert (cache / "eely_kernels.stamp").read_text() == "stale"
    assert (cache / "old.nbi").exists()
    assert check_kernel_cache(tmp_path) and not (cache / "old.nbi").exists()
