"""Rollouts at scale: seconds per rollout of one Table 1 cell by batch size, and 1,000 rollouts
in chunks (BENCHMARKS.md, "Rollouts at scale").

    .venv/bin/python benchmarks/rollout_scale.py [--batches 1 5 20 50 100 200] [--total 1000] [--chunk 0]

The cell: the headline's "ours" column at the medium budget (configs/table1_medium.toml):
the predator plans with the paper's planner (N = m = 10, k = 5, 30 Adam iterations) on the
medium recipe's TSM (configs/medium_rc_factored.toml, random weights: speed does not depend
on them) against the evader, from different-sides starts, 50 steps after H steps of warm-up.
Every batch size is one vmapped program (``episode.rollouts``), compiled ahead and timed on its
first call. Memory is XLA's for the program (arguments, outputs and temporaries). Then
``--total`` rollouts in chunks of ``--chunk`` (default: the batch of the least time per
rollout), as Table 1 plays them (``episode.play``), with the process's peak resident set.
"""

from __future__ import annotations

import argparse
import resource
import time

import jax
import numpy as np

from matsm.envs import ExplorationPolicy, make
from matsm.experiments.table1 import load
from matsm.models.config import load_config
from matsm.models.kinds import build
from matsm.planning.episode import play, rollouts
from matsm.planning.mpc import Planner
from matsm.planning.policies import Evader


def cell(steps: int = 50):
    cfg = load("configs/table1_medium.toml")
    run = load_config(cfg.tsm)
    env = make("predator_prey_safe_zone", start="different_sides", max_steps=steps)
    model = build(run, env.spec)
    h = model.horizon
    zeros = jax.numpy.zeros((1, h, env.spec.channels))
    planner = Planner(model, model.init(jax.random.PRNGKey(0), zeros, zeros), env.cost, cfg.planner)
    explore = ExplorationPolicy(random_coast=run.data.random_coast)
    return env, (planner, Evader(env)), explore


def starts(env, n: int, seed: int = 0):
    k_start, k_run = jax.random.split(jax.random.PRNGKey(seed))
    states = jax.vmap(lambda k: env.reset(k)[1])(jax.random.split(k_start, n))
    return jax.random.split(k_run, n), states


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 5, 20, 50, 100, 200])
    parser.add_argument("--total", type=int, default=1000, help="rollouts in chunks after the batches (0: none)")
    parser.add_argument("--chunk", type=int, default=0, help="chunk of the --total run (0: the fastest batch)")
    args = parser.parse_args()
    env, policies, explore = cell()
    print(f"{'batch':>6} {'compile s':>10} {'run s':>8} {'s/rollout':>10} {'XLA MiB':>8}", flush=True)
    per = {}
    for b in args.batches:
        keys, states = starts(env, b)
        t = time.perf_counter()
        compiled = rollouts.lower(env, policies, keys, states, True, explore).compile()
        compile_s = time.perf_counter() - t
        m = compiled.memory_analysis()
        mib = (m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes) / 2 ** 20
        t = time.perf_counter()
        jax.block_until_ready(compiled(policies, keys, states))
        run_s = time.perf_counter() - t
        per[b] = run_s / b
        print(f"{b:6d} {compile_s:10.1f} {run_s:8.2f} {per[b]:10.3f} {mib:8.1f}", flush=True)
    if not args.total:
        return
    chunk = args.chunk or min(per, key=per.get)
    keys, states = starts(env, args.total, seed=1)
    t = time.perf_counter()
    ep = play(env, policies, keys, states, True, explore, chunk=chunk)
    jax.block_until_ready(ep)
    total_s = time.perf_counter() - t
    print(f"\n{args.total} rollouts in chunks of {chunk}: {total_s:.1f} s with compilation "
          f"({total_s / args.total:.3f} s per rollout); {int(np.isfinite(ep.actions).all())} all finite; "
          f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 10:.0f} MiB")


if __name__ == "__main__":
    main()
