"""Planning time per MPC decision on JaxMARL's MPE, the ceilings beside the models, Adam beside CEM.

    .venv/bin/python benchmarks/ceiling_speed.py [--env tag|spread] [--decisions 10] [--only NAME]

One decision is one call of Algorithm 1 (``Planner.plan``) for agent 0, at the evaluate
config's planner (``configs/evaluate_tag_small.toml``: N = m = 10, k = 2 segments of H = 5, 30
iterations; ``evaluate_spread_small.toml``: N = m = 4, 10 iterations), on random weights of
the configs' architectures (speed does not depend on them): ours (the TSM of
``small_*_tsm_rc.toml``), the single-step model, and both ceilings, ``oracle_actions`` and
``oracle_prior``, planning on the env's own step from its state (``EnvPhysics``). Each planner
with Adam, and with CEM (``optimizer = "cem"``) at the same N and iterations and at a
population of 3 N: CEM's iteration is forward only. The pasts and states are reset states with
agents at rest. Median and 90th percentile of ``--decisions`` calls after compilation; compile
time separately.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from matsm.config import load_toml
from matsm.envs import entry, make
from matsm.experiments.evaluate import EvaluateConfig
from matsm.models.config import load_config
from matsm.models.kinds import build
from matsm.planning.episode import at_rest
from matsm.planning.mpc import Planner
from matsm.planning.oracle import EnvPhysics

CONFIGS = {"tag": ("evaluate_tag_small", "small_tag_tsm_rc", "small_tag_single_step"),
           "spread": ("evaluate_spread_small", "small_spread_tsm_rc", "small_spread_single_step")}


def measure(name: str, planner: Planner, env, decisions: int) -> float:
    states = jax.vmap(lambda k: env.reset(k)[1])(jax.random.split(jax.random.PRNGKey(1), decisions))
    f = env.spec.model_features

    def decide(state, key):
        obs = env.get_obs(state)
        past = at_rest(jnp.stack([obs[a][:f] for a in env.agents]), planner.steps, env.spec.action_dim)
        return planner.plan(key, None, 0, past, state).z_x

    keys = jax.random.split(jax.random.PRNGKey(2), decisions)
    first = jax.tree.map(lambda x: x[0], states)
    started = time.perf_counter()
    compiled = jax.jit(decide).lower(first, keys[0]).compile()
    compile_s = time.perf_counter() - started
    jax.block_until_ready(compiled(first, keys[0]))
    times = []
    for i in range(decisions):
        state = jax.tree.map(lambda x: x[i], states)
        start = time.perf_counter()
        jax.block_until_ready(compiled(state, keys[i]))
        times.append(time.perf_counter() - start)
    med = float(np.median(times))
    print(f"{name:>34} {med * 1e3:>9.1f} {np.percentile(times, 90) * 1e3:>9.1f} {compile_s:>9.1f}", flush=True)
    return med


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", choices=tuple(CONFIGS), default="tag")
    p.add_argument("--decisions", type=int, default=10)
    p.add_argument("--only", default="", help="time only the rows whose name contains this")
    args = p.parse_args()
    evaluate, ours_cfg, ss_cfg = CONFIGS[args.env]
    cfg = load_toml(EvaluateConfig, f"configs/{evaluate}.toml")
    runs = {n: load_config(f"configs/{c}.toml") for n, c in (("ours", ours_cfg), ("single_step", ss_cfg))}
    name = runs["ours"].data.env
    env, e = make(name), entry(name)
    cost, objective = e.cost(env), "shared" if len(e.teams) < 2 else "zero_sum"
    models = {n: build(r, env.spec) for n, r in runs.items()}
    h = models["ours"].horizon
    window = jnp.zeros((1, h, env.spec.channels))
    params = {n: m.init(jax.random.PRNGKey(0), window[:, :1] if n == "single_step" else window, window)
              for n, m in models.items()}
    kinds = {"ours": (models["ours"], params["ours"]), "single_step": (models["single_step"], params["single_step"]),
             "oracle_actions": (EnvPhysics(env, steps=h), {}),
             "oracle_prior": (EnvPhysics(env, models["ours"]), params["ours"])}
    pc = cfg.planner
    print(f"jax {jax.__version__}; {name}: N = {pc.restarts}, m = {pc.opponent_samples}, k = {pc.segments}, "
          f"H = {h}, {pc.iterations} iterations")
    print(f"{'planner':>34} {'median ms':>9} {'p90 ms':>9} {'compile s':>9}")
    for column, (model, prm) in kinds.items():
        for label, plan_cfg in (("adam", pc), ("cem", dataclasses.replace(pc, optimizer="cem")),
                                (f"cem N={3 * pc.restarts}", dataclasses.replace(pc, optimizer="cem",
                                                                                 restarts=3 * pc.restarts))):
            row = f"{column} {label}"
            if args.only in row:
                planner = Planner(model, prm, cost, plan_cfg, None if model.horizon > 1 else h, objective=objective,
                                  team=e.team)
                measure(row, planner, env, args.decisions)


if __name__ == "__main__":
    main()
