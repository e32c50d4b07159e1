"""Benchmark: cost of one model evaluation and one plant step, against pinocchio.

Prints, on this machine:

* microseconds per full model evaluation (M, C zeta, D zeta, g, B, J_sigma, J_sigma_dot,
  head pose and Jacobians: ``EelyModel.evaluate``), target <= 80 us;
* microseconds per plant step (one Bogacki-Shampine step, ``EelyModel.step``),
  target <= 100 us;
* the ratio of our M + C zeta + g evaluation (``EelyModel.dynamics``, which also returns
  D zeta) to pinocchio's ``crba`` + ``nonLinearEffects`` on the rigid chain with the same
  links and joints, measured in alternating rounds of the same run (median of the
  round-by-round ratios).

Figures are medians over 7 rounds, with the fastest and slowest round beside them (this
2-core machine is noisy: expect +-20 %). Run: ``python bench/model_step.py [--repeat N]``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from eely_model import EelyModel, load_model, load_parameters
from eely_model.jit import check_kernel_cache


def _per_call_us(fn: Callable[[], object], repeat: int, rounds: int = 7) -> float:
    """Median over ``rounds`` of the mean time per call [us]; the spread goes to SPREAD."""
    samples = _alternating([fn], repeat, rounds)[0]
    SPREAD.append((min(samples), max(samples)))
    return statistics.median(samples)


SPREAD: list[tuple[float, float]] = []


def main() -> None:
    check_kernel_cache()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=2000, help="calls per timing round")
    args = parser.parse_args()

    model = load_model()
    rng = np.random.default_rng(0)
    u_shape = np.array([np.pi / 6, 0, np.pi / 6, 0, np.pi / 6, 0, np.pi / 6, 0])
    t_b, p_b = model.base_pose_from_head(u_shape, np.zeros(3), np.array([1.0, 0, 0, 0]))
    x = model.make_state(t_b, p_b, u_shape + 0.1 * rng.normal(size=8),
                         0.2 * rng.normal(size=6), 0.2 * rng.normal(size=8))
    u = rng.normal(size=model.n_inputs)

    t_eval = _per_call_us(lambda: model.evaluate(x), args.repeat)
    t_step = _per_call_us(lambda: model.step(0.0, x, u, 0.002), args.repeat)
    t_rhs = _per_call_us(lambda: model.rhs(0.0, x, u), args.repeat)
    t_dyn = _per_call_us(lambda: model.dynamics(x), args.repeat)
    lo_e, hi_e = SPREAD[0]
    lo_s, hi_s = SPREAD[1]
    print(f"full model evaluation (EelyModel.evaluate)   {t_eval:8.1f} us   target <= 80"
          f"   (rounds {lo_e:.1f}..{hi_e:.1f})")
    print(f"plant step (Bogacki-Shampine, 3 stages)     {t_step:8.1f} us   target <= 100"
          f"  (rounds {lo_s:.1f}..{hi_s:.1f})")
    print(f"state derivative (EelyModel.rhs)            {t_rhs:8.1f} us")
    print(f"M + C zeta + D zeta + g (EelyModel.dynamics) {t_dyn:8.1f} us")

    try:
        import pinocchio as pin
    except ImportError:
        print("pinocchio not installed (pip install pin): ratio not measured")
        return
    from eely_model.crosscheck import pinocchio_chain, pinocchio_configuration

    vacuum = EelyModel(load_parameters().with_environment(rho=0.0))
    pm, pd = pinocchio_chain(vacuum.params)
    q_pin, v_pin = pinocchio_configuration(x, model.n_joints)

    def pin_terms() -> None:
        pin.crba(pm, pd, q_pin)
        pin.nonLinearEffects(pm, pd, q_pin, v_pin)

    # the three in alternating rounds, the ratios taken round by round: this machine's speed
    # drifts by 2x within a minute, so timings taken one after the other do not compare
    rounds = _alternating([pin_terms, lambda: vacuum.dynamics(x), lambda: model.dynamics(x)],
                          args.repeat, 15)
    t_pin, t_vac, t_hyd = (statistics.median(r) for r in rounds)
    r_vac = [v / p for p, v in zip(rounds[0], rounds[1], strict=True)]
    r_hyd = [h / p for p, h in zip(rounds[0], rounds[2], strict=True)]
    print(f"pinocchio crba + nonLinearEffects (rigid)    {t_pin:8.1f} us   (alternating rounds)")
    print(f"ours, same rigid chain in vacuum             {t_vac:8.1f} us")
    print(f"ours, hydrodynamic (EelyModel.dynamics)      {t_hyd:8.1f} us")
    print(f"ratio ours / pinocchio (rigid chain)         {statistics.median(r_vac):8.2f}   "
          f"target <= 4   (rounds {min(r_vac):.2f}..{max(r_vac):.2f})")
    print(f"ratio ours (hydrodynamic) / pinocchio        {statistics.median(r_hyd):8.2f}"
          f"   (rounds {min(r_hyd):.2f}..{max(r_hyd):.2f})")


def _alternating(fns: list[Callable[[], object]], repeat: int, rounds: int
                 ) -> list[list[float]]:
    """Mean time per call [us] of each of ``fns`` in each round, the functions alternating."""
    for fn in fns:
        fn()
    out: list[list[float]] = [[] for _ in fns]
    for _ in range(rounds):
        for fn, samples in zip(fns, out, strict=True):
            t0 = time.perf_counter()
            for _ in range(repeat):
                fn()
            samples.append((time.perf_counter() - t0) / repeat * 1e6)
    return out

if __name__ == "__main__":
    main()
