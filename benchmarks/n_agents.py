"""The cost of N agents: one MPC decision of one agent (``Planner.plan``) as the agents grow.

    .venv/bin/python benchmarks/n_agents.py [--agents 2 3 4 6] [--decisions 10]

With independent dynamics (the TSM, the single-step model) an agent's plan decodes its own N
restarts per iteration and the others' m (A - 1) samples once, outside the optimisation
loop; the cost of the N x m pairs, which sees every agent, grows with A too. The planner is
the paper's predator-prey one (N = m = 10, k = 5 segments of H = 10, 30 Adam iterations)
on the paper-sized TSM with random
weights (speed does not depend on them) and simple spread's cost generalised to A agents
(``SpreadCost``, its landmark features zero). Printed: compile seconds, the median decision
in ms and its ratio to A = 2, measured in the same process.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from matsm.envs.jaxmarl import SpreadCost
from matsm.models.kinds import TSMModel
from matsm.models.tsm import TSMConfig
from matsm.planning import PlannerConfig
from matsm.planning.mpc import Planner


def decision(agents: int, decisions: int) -> tuple[float, float]:
    cfg = TSMConfig()
    f, u = 10, 2
    model = TSMModel(cfg, f + u, (2, 3), u)
    params = model.init(jax.random.PRNGKey(0), jnp.zeros((1, cfg.horizon, f + u)), jnp.zeros((1, cfg.horizon, f + u)))
    planner = Planner(model, params, SpreadCost(), PlannerConfig(), objective="shared")
    plan = jax.jit(lambda key, past: planner.plan(key, None, 0, past).x)
    pasts = 0.3 * jax.random.normal(jax.random.PRNGKey(1), (decisions + 1, cfg.horizon, agents, f + u))
    start = time.perf_counter()
    plan(jax.random.PRNGKey(2), pasts[0]).block_until_ready()
    compiled = time.perf_counter() - start
    times = []
    for i in range(decisions):
        start = time.perf_counter()
        plan(jax.random.PRNGKey(3 + i), pasts[i + 1]).block_until_ready()
        times.append(time.perf_counter() - start)
    return compiled, float(np.median(times))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", type=int, nargs="+", default=[2, 3, 4, 6])
    p.add_argument("--decisions", type=int, default=10)
    args = p.parse_args()
    base = None
    print("| agents | compile s | decision ms | vs 2 agents |\n|---|---|---|---|")
    for a in args.agents:
        compiled, median = decision(a, args.decisions)
        base = base or median
        print(f"| {a} | {compiled:.1f} | {1e3 * median:.0f} | {median / base:.2f} |", flush=True)


if __name__ == "__main__":
    main()
