"""Two-robot env steps per second, against raw mj_step and Gymnasium's Reacher-v5, one process.

    .venv/bin/python benchmarks/two_robot_speed.py [--steps 400] [--repeats 3] [--threads 2]

``TwoRobot`` (``mujoco.batch.Batch``: B scenes on a thread pool, actions clipped, 4
physics substeps, observations from the sensors, rewards and fall tests) at B = 1, 64 and
1024, with held random torques. The baselines on the same model: a plain Python loop of
``mujoco.mj_step`` (4 substeps per env step) over one MjData, and over 64 MjData one after
the other (one thread), writing ``ctrl`` and doing nothing else. The public anchor:
Gymnasium's Reacher-v5 (one 2-joint arm, frame skip 2), one env, random actions. Figures
are env steps per second (scenes x steps / s), the median of ``--repeats`` runs after a
warm-up; a scene whose object falls keeps running (the rate is of stepping, not episodes).
"""

from __future__ import annotations

import argparse
import time

import jax
import mujoco
import numpy as np

from matsm.envs.exploration import HeldTorques
from matsm.envs.two_robot import TwoRobot, TwoRobotConfig


def median_rate(run, work: int, repeats: int) -> float:
    run()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return work / float(np.median(times))


def two_robot(scenes: int, steps: int, repeats: int, threads: int) -> float:
    env = TwoRobot(TwoRobotConfig(max_steps=10 ** 9), scenes=scenes, seed=0, nthread=threads)
    torques = np.asarray(HeldTorques().torques(jax.random.PRNGKey(0), steps, scenes), np.float64)

    def run():
        for u in torques:
            env.step(u)
    return median_rate(run, scenes * steps, repeats)


def raw(scenes: int, steps: int, repeats: int) -> float:
    env = TwoRobot(scenes=1, seed=0, nthread=1)
    model, skip = env.model, env.config.frame_skip
    datas = [mujoco.MjData(model) for _ in range(scenes)]
    for d in datas:
        d.qpos[:] = env.qpos[0]
    torques = np.asarray(HeldTorques().torques(jax.random.PRNGKey(0), steps, scenes), np.float64)
    torques = torques.reshape(steps, scenes, 4)

    def run():
        for u in torques:
            for d, ui in zip(datas, u):
                d.ctrl[:] = ui
                mujoco.mj_step(model, d, skip)
    return median_rate(run, scenes * steps, repeats)


def reacher(steps: int, repeats: int) -> float:
    import gymnasium as gym

    env = gym.make("Reacher-v5")
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 2))

    def run():
        for u in actions:
            env.step(u)
    return median_rate(run, steps, repeats)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    print(f"mujoco {mujoco.__version__}; env steps per second, {args.steps} steps, median of {args.repeats}")
    rows = [(f"TwoRobot B={b}, {args.threads} threads", two_robot(b, args.steps, args.repeats, args.threads))
            for b in (1, 64, 1024)]
    rows += [("raw mj_step x4, 1 MjData", raw(1, args.steps, args.repeats)),
             ("raw mj_step x4, 64 MjData, 1 thread", raw(64, args.steps, args.repeats)),
             ("Gymnasium Reacher-v5, 1 env", reacher(args.steps, args.repeats))]
    for name, rate in rows:
        print(f"{name:>40} {rate:>10,.0f}")


if __name__ == "__main__":
    main()
