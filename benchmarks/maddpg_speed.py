"""MADDPG training speed on the cooperative two-robot task at the paper's settings, one process.

    .venv/bin/python benchmarks/maddpg_speed.py [--rounds 200] [--scenes 20]

Env steps per second of training, updates included: ``--rounds`` rounds of ``maddpg_run``'s
loop (100 transitions of ``--scenes`` scenes, then 40 updates of both agents on batches of
512 from a buffer of 1e6, then the target update), after a warm-up round that compiles,
with the buffer already past ``learning_starts``. Beside it, in the same run: the rounds'
two halves alone (the host stepping with the jitted actor; the jitted learning phase) and
``TwoRobot`` stepped with random actions at the same batch, the baseline that the training
loop cannot beat. The projection is the time for the paper's 3.3M env steps.
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

from matsm.baselines.maddpg import MADDPGConfig
from matsm.baselines.maddpg_run import MADDPGRunConfig, initial_state, learn_fn
from matsm.baselines.steppers import algorithm, make_env, stepper


def seconds(fn, repeats: int) -> float:
    start = time.perf_counter()
    for i in range(repeats):
        fn(i)
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=200)
    ap.add_argument("--scenes", type=int, default=20)
    args = ap.parse_args()
    cfg = MADDPGRunConfig(env="two_robot_coop", scenes=args.scenes, maddpg=MADDPGConfig(learning_starts=0))
    env = make_env(cfg)
    alg = algorithm(cfg, env)
    play, learn = stepper(env, alg, cfg.scenes, alg.cfg.round // cfg.scenes), learn_fn(alg)
    state = initial_state(cfg, alg, play)
    root = jax.random.PRNGKey(0)
    # fill the buffer to 50k real transitions, so that sampling gathers from a sizeable buffer
    learner, buffer, carry = state["learner"], state["buffer"], state["carry"]
    for r in range(500):
        carry, trans = play.play(learner.actor, carry, jax.random.fold_in(root, r))
        learner, buffer, _ = learn(learner, buffer, trans, jax.random.fold_in(root, r))
    jax.block_until_ready(buffer)
    held = {"learner": learner, "buffer": buffer, "carry": carry}

    def train_round(i):
        k = jax.random.fold_in(root, 10_000 + i)
        held["carry"], trans = play.play(held["learner"].actor, held["carry"], k)
        held["learner"], held["buffer"], losses = learn(held["learner"], held["buffer"], trans, k)
        jax.block_until_ready(losses)

    def play_round(i):
        held["carry"], held["trans"] = play.play(held["learner"].actor, held["carry"], jax.random.fold_in(root, i))

    def learn_round(i):
        held["learner"], held["buffer"], losses = learn(held["learner"], held["buffer"], held["trans"],
                                                        jax.random.fold_in(root, i))
        jax.block_until_ready(losses)

    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (alg.cfg.round // cfg.scenes, cfg.scenes, 2, 2))

    def env_round(i):
        for a in actions:
            env.step(a)

    n, per = args.rounds, alg.cfg.round
    rows = [("training (play + learn)", seconds(train_round, n)), ("host play, jitted actor", seconds(play_round, n)),
            ("learning phase (40 updates)", seconds(learn_round, n)), ("TwoRobot alone, random", seconds(env_round, n))]
    print(f"jax {jax.__version__}; two_robot_coop, {cfg.scenes} scenes, rounds of {per} env steps and "
          f"{alg.cfg.updates} updates (batch {alg.cfg.batch_size}), {n} rounds")
    for name, s in rows:
        print(f"{name:>30}  {s / n * 1000:8.1f} ms/round  {n * per / s:9,.0f} env steps/s")
    total = rows[0][1] / (n * per) * 3_300_000
    print(f"{'3.3M env steps of training':>30}  {total / 3600:8.2f} h")


if __name__ == "__main__":
    main()
