"""Planning latency per MPC decision at the paper's settings, in both domains.

    .venv/bin/python benchmarks/plan_speed.py [--decisions 30] [--two-robot-decisions 3] [--only NAME]

One decision is one call of Algorithm 1 (``Planner.plan``), random weights (speed does not
depend on them):

* predator-prey, N = 10 restarts, m = 10 opponent samples, k = 5 segments, 30 Adam
  iterations, on the paper-sized TSM (``configs/predator_prey_tsm.toml``), on the same
  TSM with each dynamics network (``tsm.dynamics`` "segment" and "steps", ours; "steps"
  is the Table 1 recipe's) and on the paper's single-step MLP over the same 50 steps;
* two-robot, N = m = 10, k = 20 segments of 20 steps, 30 iterations, cooperative (best
  case), on the paper's two-robot architecture (``configs/two_robot_mi.toml``: the joint
  model, whose decoding is the same with either disentanglement term, and
  ``two_robot_conditional.toml``), against the tables' cost (``two_robot.PushCost``; the
  figures in BENCHMARKS.md were taken before it existed, with a stand-in objective as cheap
  to compute: the cube's distance from the platform's centre); then the joint model with one setting changed at a time.

Compilation is timed separately; the latencies are the median and 90th percentile of
``--decisions`` calls from different pasts and keys. FLOPs per decision are the matrix
products' (2 M N K each, elementwise work not counted), counted on the decision's jaxpr
with every loop body times its trip count (XLA's cost analysis counts a loop body once);
"roof" is those FLOPs at the rate of a 2048 x 2048 float32 product in the same process.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from matsm.envs import make
from matsm.envs.two_robot import PushCost, TwoRobotConfig, spec
from matsm.models.config import load_config
from matsm.models.kinds import SingleStepModel, TSMModel, build
from matsm.models.single_step import SingleStepConfig
from matsm.planning import PlannerConfig
from matsm.planning.mpc import Planner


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


def measure(name, planner: Planner, decisions: int, mm: float):
    h, c = planner.steps, planner.model.channels
    pasts = jax.random.normal(jax.random.PRNGKey(1), (decisions, h, 2, c)) * 0.3
    keys = jax.random.split(jax.random.PRNGKey(2), decisions)

    def decide(past, key):
        return planner.plan(key, None, 0, past).z_x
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
    print(f"{name:>28} {med * 1e3:>9.1f} {p90 * 1e3:>9.1f} {compile_s:>9.1f} {flops / 1e9:>8.2f} "
          f"{flops / mm / 1e6:>8.1f} {flops / med / 1e9:>8.1f} {flops / med / 1e9 / mm:>9.0%}", flush=True)


def header(title: str, mm: float) -> None:
    print(f"{title}; matmul 2048^2 float32: {mm:.1f} GFLOP/s")
    print(f"{'planner':>28} {'median ms':>9} {'p90 ms':>9} {'compile s':>9} {'GFLOP':>8} {'roof ms':>8} "
          f"{'GFLOP/s':>8} {'of matmul':>9}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--decisions", type=int, default=30)
    p.add_argument("--two-robot-decisions", type=int, default=3)
    p.add_argument("--only", default="", help="time only the rows whose name contains this")
    args = p.parse_args()
    print(f"jax {jax.__version__}")

    def timed(name, *rest):
        if args.only in name:
            measure(name, *rest)

    env = make("predator_prey_safe_zone")
    cfg = PlannerConfig(restarts=10, opponent_samples=10, segments=5, iterations=30)
    run = load_config("configs/predator_prey_tsm.toml")
    zeros = jnp.zeros((1, run.tsm.horizon, 8))

    def planner(model, horizon=None, plan_cfg=cfg, cost=env.cost, past=zeros):
        return Planner(model, model.init(jax.random.PRNGKey(0), past, past), cost, plan_cfg, horizon)

    header("predator-prey: N=10 m=10 k=5, 30 iterations", matmul_rate())
    for mode in ("none", "segment", "steps"):
        m = TSMModel(dataclasses.replace(run.tsm, dynamics=mode), 8, (0, 1))
        timed("tsm" if mode == "none" else f"tsm_{mode}", planner(m), args.decisions, matmul_rate())
    timed("single_step", planner(SingleStepModel(SingleStepConfig(), 8, (0, 1)), run.tsm.horizon),
          args.decisions, matmul_rate())

    robot = spec(TwoRobotConfig())
    paper = PlannerConfig(restarts=10, opponent_samples=10, segments=20, iterations=30, aggregate="best")
    past = jnp.zeros((1, 20, 2, robot.channels))
    header("two-robot: N=10 m=10 k=20 (H=20), 30 iterations, best case", matmul_rate())
    joint = build(load_config("configs/two_robot_mi.toml"), robot)
    for name, model in (("joint (mi, gradient)", joint),
                        ("conditional", build(load_config("configs/two_robot_conditional.toml"), robot))):
        timed(name, planner(model, plan_cfg=paper, cost=PushCost.of(TwoRobotConfig()), past=past),
              args.two_robot_decisions, matmul_rate())
    changes = {"k=10": {"segments": 10}, "k=5": {"segments": 5}, "N=m=5": {"restarts": 5, "opponent_samples": 5},
               "10 iterations": {"iterations": 10}, "worst case": {"aggregate": "worst"},
               "mean over samples": {"aggregate": "mean"},
               "no optimisation (N=20, 0 it.)": {"restarts": 20, "iterations": 0},
               "no restarts (N=1)": {"restarts": 1}}
    for name, change in changes.items():
        timed(f"joint, {name}", planner(joint, plan_cfg=dataclasses.replace(paper, **change),
                                        cost=PushCost.of(TwoRobotConfig()), past=past),
              args.two_robot_decisions, matmul_rate())


if __name__ == "__main__":
    main()
