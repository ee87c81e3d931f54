"""Environment steps per second: our predator-prey against JaxMARL and mpe2, one process.

    .venv/bin/python benchmarks/env_speed.py [--steps 2000] [--repeats 5]

Ours and JaxMARL's MPE_simple_tag_v3 (one predator, one prey, one obstacle, continuous
actions) run the same loop: one jitted ``lax.scan`` over steps of ``vmap(env.step)``
(the public step, auto-reset included), random actions drawn beforehand, a fresh key per
step. ``step_env`` (no auto-reset; what data collection uses) is timed too, and ``step``
with the episodes of a batch out of step with each other, so that some episode ends at
nearly every step (our auto-reset then has to run the reset every step, as JaxMARL's
always does). mpe2's
simple_tag_v4 with the same agents is stepped in its own Python loop, one environment.
Each figure is the median of ``--repeats`` timed runs after a warm-up run. Last, the
paper's dataset (30,000 episodes of 50 steps) is collected and written, timed whole
(compilation included).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

from matsm.data import collect, save
from matsm.envs import make


def jax_rate(env, batch: int, steps: int, repeats: int, action_dim: int, low: float, public: bool,
             stagger: bool = False):
    """Steps per second (environments x steps / s) of a scanned, vmapped env loop.

    stagger: start the environments at different steps of their episodes, so that some
    episode ends at nearly every step (the worst case for our auto-reset)."""
    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    _, state = jax.vmap(env.reset)(keys)
    if stagger:
        state = state.replace(step=jnp.arange(batch, dtype=state.step.dtype) % env.max_steps)
    actions = {a: jax.random.uniform(jax.random.PRNGKey(i), (steps, batch, action_dim), minval=low, maxval=1.0)
               for i, a in enumerate(env.agents)}
    step = env.step if public else env.step_env

    @jax.jit
    def run(state, actions):
        def body(state, xs):
            t, act = xs
            k = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(1), t), batch)
            _, state, reward, _, _ = jax.vmap(step)(k, state, act)
            return state, reward[env.agents[0]]
        return jax.lax.scan(body, state, (jnp.arange(steps), actions))

    jax.block_until_ready(run(state, actions))  # compile and warm up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(run(state, actions))
        times.append(time.perf_counter() - start)
    return batch * steps / float(np.median(times))


def mpe2_rate(steps: int, repeats: int) -> float:
    from mpe2 import simple_tag_v4

    env = simple_tag_v4.parallel_env(num_good=1, num_adversaries=1, num_obstacles=1, max_cycles=50,
                                     continuous_actions=True)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(steps):
            actions = {a: rng.uniform(0, 1, 5).astype(np.float32) for a in env.agents}
            _, _, term, trunc, _ = env.step(actions)
            if not env.agents or any(term.values()) or any(trunc.values()):
                env.reset()
        rates.append(steps / (time.perf_counter() - start))
    return float(np.median(rates))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=2000, help="steps per timed run (default: 2000)")
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()

    import jaxmarl

    ours = make("predator_prey")
    theirs = jaxmarl.make("MPE_simple_tag_v3", num_good_agents=1, num_adversaries=1, num_obs=1,
                          action_type="Continuous")
    print(f"jax {jax.__version__}, {os.cpu_count()} cpus, steps per run {args.steps}, median of {args.repeats}")
    print(f"{'batch':>6} {'ours step':>13} {'jaxmarl step':>13} {'ratio':>6} {'ours step_env':>14} "
          f"{'jaxmarl step_env':>17} {'ratio':>6}")
    for batch in (1, 64, 1024):
        steps = args.steps if batch < 1024 else max(args.steps // 10, 50)
        row = []
        for public in (True, False):
            a = jax_rate(ours, batch, steps, args.repeats, 2, -1.0, public)
            b = jax_rate(theirs, batch, steps, args.repeats, 5, 0.0, public)
            row += [a, b, a / b]
        print(f"{batch:>6} {row[0]:>13,.0f} {row[1]:>13,.0f} {row[2]:>5.1f}x {row[3]:>14,.0f} {row[4]:>17,.0f} "
              f"{row[5]:>5.1f}x")
    for batch in (64, 1024):
        steps = args.steps if batch < 1024 else max(args.steps // 10, 50)
        a = jax_rate(ours, batch, steps, args.repeats, 2, -1.0, True, stagger=True)
        b = jax_rate(theirs, batch, steps, args.repeats, 5, 0.0, True, stagger=True)
        print(f"{batch:>6} staggered episodes: ours step {a:,.0f}, jaxmarl step {b:,.0f}, ratio {a / b:.1f}x")
    print(f"mpe2 simple_tag_v4, one env: {mpe2_rate(args.steps, args.repeats):,.0f} steps/s")

    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        data = collect("predator_prey", 30000, 50, seed=0, progress=False)
        collected = time.perf_counter() - start
        path = save(os.path.join(tmp, "pp.npz"), data)
        total = time.perf_counter() - start
        print(f"paper dataset (30,000 x 50 steps): collected in {collected:.2f} s, written "
              f"({path.stat().st_size / 1e6:.0f} MB) by {total:.2f} s, compilation included")


if __name__ == "__main__":
    main()
