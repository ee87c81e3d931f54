"""Planning latency per MPC decision at the paper's settings, TSM and single-step planners.

    .venv/bin/python benchmarks/plan_speed.py [--decisions 30]

One decision is one call of Algorithm 1 (``matsm.planning.plan``) with N = 10 restarts,
m = 10 opponent samples, k = 5 segments and 30 Adam iterations, on the paper-sized
predator-prey TSM (``configs/predator_prey_tsm.toml``, random weights: speed does not
depend on them), on the same TSM with each dynamics network (``tsm.dynamics`` "segment"
and "steps", ours) and on the paper's single-step MLP over the same 50 steps. Compilation is
timed separately; the latencies are the median and 90th percentile of ``--decisions``
calls from different pasts and keys. FLOPs per decision are the matrix products' (2 M N K
each, elementwise work not counted), counted on the decision's jaxpr with every loop body
times its trip count (XLA's cost analysis counts a loop body once); the matmul rate is a
2048 x 2048 float32 product in the same process.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from matsm.baselines.single_step import SingleStepConfig
from matsm.envs import make
from matsm.models.kinds import SingleStepModel, TSMModel
from matsm.planning import PlannerConfig, plan
from matsm.planning.mpc import Planner, zero_sum
from matsm.runs import load_config


def matmul_rate() -> float:
    a = jax.random.normal(jax.random.PRNGKey(0), (2048, 2048))
    mm = jax.jit(lambda a: a @ a)
    jax.block_until_ready(mm(a))
    start = time.perf_counter()
    for _ in range(10):
        jax.block_until_ready(mm(a))
    return 2 * 2048 ** 3 * 10 / (time.perf_counter() - start) / 1e9


def matmul_flops(jaxpr) -> float:
    """FLOPs of the dot_generals of a closed jaxpr, loop bodies times their lengths."""
    total = 0.0
    for eqn in jaxpr.eqns:
        if eqn.primitive.name == "dot_general":
            (contract, _), _ = eqn.params["dimension_numbers"]
            a = eqn.invars[0].aval.shape
            total += 2 * np.prod(eqn.outvars[0].aval.shape) * np.prod([a[i] for i in contract])
        times = eqn.params.get("length", 1) if eqn.primitive.name == "scan" else 1
        for sub in jax.core.jaxprs_in_params(eqn.params):
            total += times * matmul_flops(getattr(sub, "jaxpr", sub))
    return float(total)


def measure(name, planner: Planner, cfg: PlannerConfig, env, decisions: int, mm: float):
    def decide(past, key, iterations=cfg.iterations):
        c = PlannerConfig(**{**cfg.__dict__, "iterations": iterations})
        roll = lambda who: (lambda z: planner.rollout(past[:, who], z))  # noqa: E731
        return plan(c, roll(0), roll(1), zero_sum(env.cost, 0), planner.shape(), key).z_x

    h = planner.steps
    pasts = jax.random.normal(jax.random.PRNGKey(1), (decisions, h, 2, 8)) * 0.3
    keys = jax.random.split(jax.random.PRNGKey(2), decisions)
    started = time.perf_counter()
    compiled = jax.jit(decide).lower(pasts[0], keys[0]).compile()
    compile_s = time.perf_counter() - started
    flops = matmul_flops(jax.make_jaxpr(decide)(pasts[0], keys[0]).jaxpr)
    jax.block_until_ready(compiled(pasts[0], keys[0]))
    times = []
    for p, k in zip(pasts, keys):
        start = time.perf_counter()
        jax.block_until_ready(compiled(p, k))
        times.append(time.perf_counter() - start)
    med, p90 = np.median(times), np.percentile(times, 90)
    print(f"{name:>12} {med * 1e3:>8.1f} {p90 * 1e3:>8.1f} {compile_s:>9.1f} {flops / 1e9:>9.2f} "
          f"{flops / med / 1e9:>8.1f} {flops / med / 1e9 / mm:>9.0%}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--decisions", type=int, default=30)
    args = p.parse_args()
    env = make("predator_prey_safe_zone")
    cfg = PlannerConfig(restarts=10, opponent_samples=10, segments=5, iterations=30)
    run = load_config("configs/predator_prey_tsm.toml")
    zeros = jnp.zeros((1, run.tsm.horizon, 8))
    tsm_model = TSMModel(run.tsm, 8, (0, 1))
    ss_model = SingleStepModel(SingleStepConfig(), 8, (0, 1))
    mm = matmul_rate()
    print(f"jax {jax.__version__}; matmul 2048^2 float32: {mm:.1f} GFLOP/s; N=10 m=10 k=5, 30 iterations")
    print(f"{'planner':>12} {'median ms':>8} {'p90 ms':>8} {'compile s':>9} {'GFLOP':>9} {'GFLOP/s':>8} "
          f"{'of matmul':>9}")
    def planner(model, horizon=None):
        return Planner(model, model.init(jax.random.PRNGKey(0), zeros, zeros), env.cost, cfg, horizon)

    measure("tsm", planner(tsm_model), cfg, env, args.decisions, mm)
    for mode in ("segment", "steps"):
        m = TSMModel(dataclasses.replace(run.tsm, dynamics=mode), 8, (0, 1))
        measure(f"tsm_{mode}", planner(m), cfg, env, args.decisions, mm)
    measure("single_step", planner(ss_model, run.tsm.horizon), cfg, env, args.decisions, mm)


if __name__ == "__main__":
    main()
