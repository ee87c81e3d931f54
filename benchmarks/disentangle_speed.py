"""Training time of the disentangled models against the plain joint model, in one process.

    .venv/bin/python benchmarks/disentangle_speed.py [--batches 20] [--repeats 5] [--batch 256]

Box-bumper exploration data (1,000 episodes), the architecture of
``configs/medium_box_bumper_*.toml``. For each model, one jitted epoch of ``--batches``
Adam steps (the trainer's own ``make_epoch``) is timed after a warm-up call; the models
take turns within each repeat, so a slow spell of the shared machine hits them alike,
and the figure is the median over repeats, with the ratio to the plain joint model's.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax
import numpy as np
import optax

from matsm.data import Segments, collect
from matsm.models.config import load_config
from matsm.models.kinds import ConditionalTSM, JointTSM
from matsm.models.train import make_epoch


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batches", type=int, default=20)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--batch", type=int, default=256)
    args = p.parse_args()

    cfg = load_config("configs/medium_box_bumper_mi.toml")
    data = collect("box_bumper", 1000, 50, seed=0, progress=False)
    seg = Segments(data, cfg.tsm.horizon, joint=True)
    base = dataclasses.replace(cfg.joint, disentangle="none")
    models = {
        "joint (none)": JointTSM(cfg.tsm, seg.channels, joint=base),
        "mutual information": JointTSM(cfg.tsm, seg.channels, joint=cfg.joint),
        "gradient, random, 1 direction": JointTSM(cfg.tsm, seg.channels, joint=dataclasses.replace(
            base, disentangle="gradient", jacobian="random", directions=1)),
        "gradient, random, 4 directions": JointTSM(cfg.tsm, seg.channels, joint=dataclasses.replace(
            base, disentangle="gradient", jacobian="random", directions=4)),
        "gradient, exact": JointTSM(cfg.tsm, seg.channels, joint=dataclasses.replace(
            base, disentangle="gradient", jacobian="exact")),
        "conditional": ConditionalTSM(cfg.tsm, seg.channels),
    }
    optimizer = optax.adam(cfg.train.learning_rate)
    idx = seg.epoch(args.batch, seed=0)[: args.batches]
    runs = {}
    for name, model in models.items():
        past, future = seg.batch(idx[0])
        params = model.init(jax.random.PRNGKey(0), past, future)
        epoch = make_epoch(model, optimizer, seg)
        state = (params, optimizer.init(params))
        began = time.perf_counter()
        jax.block_until_ready(epoch(*state, seg.steps, seg.windows, idx, jax.random.PRNGKey(1)))
        runs[name] = (epoch, state, time.perf_counter() - began)
    times = {name: [] for name in models}
    for _ in range(args.repeats):
        for name, (epoch, state, _) in runs.items():
            began = time.perf_counter()
            jax.block_until_ready(epoch(*state, seg.steps, seg.windows, idx, jax.random.PRNGKey(2)))
            times[name].append(time.perf_counter() - began)
    plain = float(np.median(times["joint (none)"]))
    print(f"jax {jax.__version__}; box bumper, batch {args.batch}, latent {cfg.tsm.latent} per agent, "
          f"{args.batches} steps per timing, median of {args.repeats}")
    print(f"{'model':<32} {'ms/step':>8} {'x plain':>8} {'compile+first s':>16}")
    for name, ts in times.items():
        t = float(np.median(ts))
        print(f"{name:<32} {1e3 * t / args.batches:8.2f} {t / plain:8.2f} {runs[name][2]:16.1f}")


if __name__ == "__main__":
    main()
