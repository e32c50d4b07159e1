"""The packed model (two arrays) is the model: the same fields, the same kernel results."""

import numpy as np
import pytest

from eely_model import load_model, load_parameters
from eely_model.arrays import build_kernel_model, pack_kernel_model, unpack_kernel_model
from eely_model.dynamics import dynamics_at_state, dynamics_at_state_packed
from eely_model.integrators import plant_step, plant_step_packed


@pytest.mark.parametrize("nodes", [None, 3, 11])
def test_unpacked_fields_are_the_models(nodes):
    km = build_kernel_model(load_parameters(), nodes)
    floats, ints = pack_kernel_model(km)
    assert floats.dtype == np.float64 and ints.dtype == np.int64
    back = unpack_kernel_model(floats, ints)
    assert back._fields == km._fields
    for name, a, b in zip(km._fields, km, back, strict=True):
        assert a.dtype == b.dtype and a.shape == b.shape, name
        assert np.array_equal(a, b), name
    assert floats.size == sum(a.size for n, a in zip(km._fields, km, strict=True)
                              if n != "thruster_link")


def test_packed_kernels_give_the_unpacked_ones_results_bit_for_bit():
    """The plant's step and the dynamics (the controller's evaluation is the same code: the
    12 study runs' exact metrics and the fused-step tests check it through the runs)."""
    model = load_model()
    km = model.kernel
    rng = np.random.default_rng(11)
    for _ in range(20):
        x = rng.normal(size=model.n_state)
        x[3:7] /= np.linalg.norm(x[3:7])
        u = rng.normal(size=model.n_inputs) * 20.0
        v_c = rng.normal(size=3) * 0.3
        stages = np.tile(v_c, (3, 1))
        for a, b in zip(dynamics_at_state(km, x, v_c, v_c),
                        dynamics_at_state_packed(*model._packed, x, v_c, v_c), strict=True):
            assert np.array_equal(a, b)
        assert np.array_equal(plant_step(km, x, u, 0.002, stages, stages),
                              plant_step_packed(*model._packed, x, u, 0.002, stages, stages))
        assert np.array_equal(model.step(0.0, x, u, 0.002),
                              plant_step(km, x, u, 0.002, np.zeros((3, 3)), np.zeros((3, 3))))
