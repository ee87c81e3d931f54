"""Training throughput of the paper's models, and their share of the machine's matmul rate.

    .venv/bin/python benchmarks/train_speed.py [--batches 20] [--repeats 3]

For each batch size, one jitted epoch of ``--batches`` Adam steps (the trainer's own
``make_epoch``, windows gathered from a dataset on the device) is timed after a warm-up
call; the figure is the median of ``--repeats``. FLOPs per step come from XLA's cost
analysis of one compiled training step (the scan's body is counted once by XLA, so the
epoch is not analysed whole). The matmul rate is a 2048 x 2048 float32 product, timed
in the same process. The projection for the paper's 2,000 epochs uses the windows of
``configs/predator_prey_tsm.toml`` (30,000 episodes, 95% for training).

Then the two-robot models of ``configs/two_robot_{mi,gradient,conditional}.toml`` (the
paper's architecture) at their batch of 256, on two-robot exploration data (the speed does
not depend on the data); their projections are for the windows of our MADDPG run's replay
data up to the "short" (650k steps, 868 episodes) and "long" (3.3M steps, 41,363 episodes)
checkpoints, 95% for training.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from matsm.data import Segments, collect
from matsm.data.collect import collect_host
from matsm.data.segments import gather
from matsm.models.config import load_config
from matsm.models.kinds import TSMModel, build
from matsm.models.train import make_epoch


def timed(fn, repeats):
    jax.block_until_ready(fn())
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def matmul_rate(repeats: int) -> float:
    a = jax.random.normal(jax.random.PRNGKey(0), (2048, 2048))
    mm = jax.jit(lambda a: a @ a)
    return 2 * 2048 ** 3 / timed(lambda: mm(a), repeats * 3) / 1e9


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batches", type=int, default=20)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()

    cfg = load_config("configs/predator_prey_tsm.toml")
    data = collect("predator_prey", 2000, 50, seed=0, progress=False)
    seg = Segments(data, cfg.tsm.horizon)
    model = TSMModel(cfg.tsm, seg.channels, seg.offset)
    paper_windows = 30000 * 0.95 * (50 - 2 * cfg.tsm.horizon + 1) * 2

    print(f"jax {jax.__version__}; matmul 2048^2 float32: {matmul_rate(args.repeats):.1f} GFLOP/s")
    print(f"{'model':>12} {'batch':>6} {'segments/s':>11} {'GFLOP/step':>11} {'GFLOP/s':>8} {'of matmul':>9} "
          f"{'s/epoch':>8} {'2000 epochs':>12}")
    for batch in (256, 1024, 4096):
        throughput("tsm", model, cfg, seg, batch, args, paper_windows)

    robot = collect_host("two_robot_coop", 64, 200, seed=0, progress=False)
    windows = {"short": 0.95 * (650_000 - 868 * 39), "long": 0.95 * (3_300_000 - 41_363 * 39)}  # 2H - 1 = 39
    print("two-robot models; 2000 epochs on the replay data up to MADDPG's short and long checkpoints")
    for kind in ("mi", "gradient", "conditional"):
        cfg = load_config(f"configs/two_robot_{kind}.toml")
        model = build(cfg, robot.spec)
        seg = Segments(robot, cfg.tsm.horizon, model.joint_windows)
        rate = throughput(kind, model, cfg, seg, cfg.train.batch_size, args, windows["short"])
        print(f"{'':>12} {'':>6} 2000 epochs: short {windows['short'] / rate * 2000 / 3600:.1f} h, "
              f"long {windows['long'] / rate * 2000 / 3600:.1f} h", flush=True)


def throughput(name, model, cfg, seg, batch, args, windows):
    """Print one row: a jitted epoch of ``args.batches`` steps at this batch; -> segments/s."""
    optimizer = optax.adam(cfg.train.learning_rate)
    epoch = make_epoch(model, optimizer, seg)
    past, future = seg.batch(jnp.arange(batch))
    params = model.init(jax.random.PRNGKey(0), past, future)
    opt_state = optimizer.init(params)

    def one_step(params, opt_state, rows, key):
        p, f = gather(seg.steps, seg.windows[rows], seg.horizon, seg.offset, seg.joint)
        grads = jax.grad(lambda q: model.loss(q, p, f, key)[0])(params)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state

    cost = jax.jit(one_step).lower(params, opt_state, jnp.arange(batch), jax.random.PRNGKey(0)).compile()
    analysis = cost.cost_analysis()
    flops = (analysis[0] if isinstance(analysis, list) else analysis)["flops"]
    idx = seg.epoch(batch, seed=0)[: args.batches]
    seconds = timed(lambda: epoch(params, opt_state, seg.steps, seg.windows, idx, jax.random.PRNGKey(1)),
                    args.repeats)
    rate = idx.size / seconds
    gflops = flops * idx.shape[0] / seconds / 1e9
    mm = matmul_rate(1)
    per_epoch = windows / rate
    print(f"{name:>12} {batch:>6} {rate:>11,.0f} {flops / 1e9:>11.3f} {gflops:>8.1f} {gflops / mm:>8.0%} "
          f"{per_epoch:>8.0f} {per_epoch * 2000 / 3600:>10.1f} h", flush=True)
    return rate


if __name__ == "__main__":
    main()
