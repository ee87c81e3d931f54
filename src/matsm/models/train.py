"""Training: a run is a config (TOML) and a folder; one jitted function per epoch.

A run folder holds ``config.json`` (the resolved config), ``data.npz`` (the exploration
data, collected on the first start), ``checkpoints/`` (Orbax: parameters and optimizer
state after every ``checkpoint_every`` epochs and at the end), ``metrics.jsonl`` (one
line per epoch) and ``tb/`` (TensorBoard events).

Every random choice is a function of the seed and the epoch (the shuffle and the
reparameterization noise of epoch e use ``seed`` and ``e`` only), so a run killed at any
moment and resumed from its last checkpoint ends with exactly the parameters of an
uninterrupted run.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
import optax

from matsm.baselines.single_step import SingleStepConfig
from matsm.config import from_dict, load_toml, to_dict
from matsm.data import POLICIES, Dataset, Segments, collect, load, save
from matsm.data.segments import gather
from matsm.envs import make_from_dict
from matsm.io import atomic_path
from matsm.models.kinds import ConditionalTSM, JointConfig, JointTSM, SingleStepModel, TSMModel
from matsm.models.tsm import TSMConfig
from matsm.progress import progress_bar


class TrainError(Exception):
    """A run that cannot start or go on; the message says why and what to do."""


@dataclass(frozen=True)
class DataConfig:
    env: str = "predator_prey"
    episodes: int = 30000
    steps: int = 50
    seed: int = 0
    random_coast: bool = False  # the exploration policy's coasts: random lengths (ours) or fixed (the paper's)

    def __post_init__(self):
        from matsm.envs import ENVS

        if self.env not in ENVS:
            raise ValueError(f"unknown environment {self.env!r}; choose one of {', '.join(ENVS)}")
        if self.episodes < 1 or self.steps < 1 or not 0 <= self.seed < 2 ** 32:
            raise ValueError("episodes and steps must be positive and the seed in [0, 2**32)")


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 2000
    batch_size: int = 256
    learning_rate: float = 1e-3  # Adam, otherwise its standard hyperparameters
    validation: float = 0.05  # fraction of episodes held out
    validation_windows: int = 8192  # of which this many windows are scored each epoch
    checkpoint_every: int = 50
    seed: int = 0

    def __post_init__(self):
        if min(self.epochs, self.batch_size, self.validation_windows, self.checkpoint_every) < 1:
            raise ValueError("epochs, batch_size, validation_windows and checkpoint_every must be positive")
        if not self.learning_rate > 0 or not 0 <= self.validation < 1:
            raise ValueError("learning_rate must be positive and validation in [0, 1)")
        if not 0 <= self.seed < 2 ** 32:
            raise ValueError("the seed must lie in [0, 2**32)")


@dataclass(frozen=True)
class RunConfig:
    """One model, its data and its training. ``model`` picks which of the model tables applies."""

    out: str = "runs/tsm"
    model: Literal["tsm", "conditional", "joint", "single_step"] = "tsm"
    data: DataConfig = field(default_factory=DataConfig)
    tsm: TSMConfig = field(default_factory=TSMConfig)
    joint: JointConfig = field(default_factory=JointConfig)
    single_step: SingleStepConfig = field(default_factory=SingleStepConfig)
    train: TrainConfig = field(default_factory=TrainConfig)


def load_config(path: str | Path, **overrides) -> RunConfig:
    """A RunConfig from a TOML file; keyword arguments replace top-level fields."""
    return load_toml(RunConfig, path, **overrides)


def build(cfg: RunConfig, data: Dataset):
    env = make_from_dict(data.meta["env"], data.meta["env_config"])
    channels = env.model_features + 2
    if cfg.model == "tsm":
        return TSMModel(cfg.tsm, channels)
    if cfg.model == "conditional":
        return ConditionalTSM(cfg.tsm, channels)
    if cfg.model == "joint":
        return JointTSM(cfg.tsm, channels, cfg.joint)
    return SingleStepModel(cfg.single_step, channels, tuple(env.offset_features))


def split_episodes(episodes: int, fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(train, validation) episode indices: a seeded shuffle, the first part held out."""
    order = np.random.default_rng([seed, 1]).permutation(episodes)
    n_val = max(1, math.ceil(fraction * episodes)) if fraction > 0 else 0
    return np.sort(order[n_val:]), np.sort(order[:n_val])


def make_epoch(model, optimizer, segments: Segments):
    """A jitted epoch: (params, opt_state, steps, windows, idx [n, B], key) -> (params, opt_state,
    mean loss terms). One ``lax.scan`` over the batches; each gathers its windows by index."""
    horizon, offset, joint = segments.horizon, segments.offset, segments.joint

    @jax.jit
    def epoch(params, opt_state, steps, windows, idx, key):
        def update(carry, xs):
            params, opt_state = carry
            rows, k = xs
            past, future = gather(steps, windows[rows], horizon, offset, joint)
            (_, terms), grads = jax.value_and_grad(model.loss, has_aux=True)(params, past, future, k)
            updates, opt_state = optimizer.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state), terms

        keys = jax.random.split(key, idx.shape[0])
        (params, opt_state), terms = jax.lax.scan(update, (params, opt_state), (idx, keys))
        finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(params)]))
        return params, opt_state, jax.tree.map(jnp.mean, terms) | {"parameters": jnp.where(finite, 0.0, jnp.nan)}

    return epoch


@partial(jax.jit, static_argnums=(0, 4, 5, 6))
def evaluate(model, params, steps, windows, horizon, offset, joint, key):
    """Loss terms on the given windows (one batch)."""
    past, future = gather(steps, windows, horizon, offset, joint)
    return model.loss(params, past, future, key)[1]


class Run:
    """A run folder: its config, data, model and checkpoints."""

    def __init__(self, cfg: RunConfig):
        self.cfg = cfg
        self.out = Path(cfg.out)
        self.ckpt_dir = (self.out / "checkpoints").absolute()

    @classmethod
    def open(cls, out: str | Path) -> Run:
        """An existing run folder (for evaluation or resuming)."""
        path = Path(out) / "config.json"
        if not path.is_file():
            raise TrainError(f"{out}: not a training run (no config.json)")
        return cls(from_dict(RunConfig, json.loads(path.read_text()), where=str(path)))

    def data(self, progress: bool = True) -> Dataset:
        path = self.out / "data.npz"
        if path.exists():
            return load(path)
        d = self.cfg.data
        policy = replace(POLICIES[d.env], random_coast=d.random_coast)
        data = collect(d.env, d.episodes, d.steps, d.seed, policy=policy, progress=progress)
        save(path, data)
        return data

    def manager(self):
        import orbax.checkpoint as ocp

        return ocp.CheckpointManager(self.ckpt_dir, options=ocp.CheckpointManagerOptions(
            max_to_keep=2, enable_async_checkpointing=False))

    def latest_epoch(self) -> int | None:
        return self.manager().latest_step() if self.ckpt_dir.exists() else None

    def restore(self, target: dict, epoch: int | None = None) -> dict:
        import orbax.checkpoint as ocp

        mngr = self.manager()
        epoch = mngr.latest_step() if epoch is None else epoch
        if epoch is None:
            raise TrainError(f"{self.out}: no checkpoint to restore")
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, target)
        return mngr.restore(epoch, args=ocp.args.StandardRestore(abstract))

    def model_and_params(self):
        """The trained model and its latest parameters."""
        data = self.data(progress=False)
        model = build(self.cfg, data)
        seg = Segments(data, model.horizon, joint=model.joint_windows, episodes=np.arange(1))
        past, future = seg.batch(jnp.arange(1))
        params = model.init(jax.random.PRNGKey(0), past, future)
        target = {"params": params, "opt_state": optax.adam(self.cfg.train.learning_rate).init(params)}
        return model, self.restore(target)["params"], data


def preflight(cfg: RunConfig) -> None:
    """Refuse, before any data is collected, a config whose windows cannot be formed."""
    from matsm.envs import make

    horizon = 1 if cfg.model == "single_step" else cfg.tsm.horizon
    d, t = cfg.data, cfg.train
    if d.steps < 2 * horizon:
        raise TrainError(f"segments of {horizon} steps need episodes of at least {2 * horizon} steps; "
                         f"data.steps is {d.steps}")
    n_train = d.episodes - (max(1, math.ceil(t.validation * d.episodes)) if t.validation > 0 else 0)
    agents = 1 if cfg.model in ("conditional", "joint") else make(d.env).num_agents
    windows = n_train * (d.steps - 2 * horizon + 1) * agents
    if n_train < 1 or windows < t.batch_size:
        raise TrainError(f"{n_train} training episodes give {windows} windows, fewer than batch_size "
                         f"{t.batch_size}: collect more episodes, hold out fewer or use smaller batches")


def train(cfg: RunConfig, resume: bool = False, progress: bool = True, stop_after: int | None = None):
    """Train (or resume) the run; returns (model, params). ``stop_after`` ends the call after
    that many epochs of this call (for tests of resuming)."""
    preflight(cfg)
    run = Run(cfg)
    saved = run.out / "config.json"
    if resume:
        if not saved.exists():
            raise TrainError(f"{run.out}: nothing to resume (no config.json); start without --resume")
        if json.loads(saved.read_text()) != json.loads(json.dumps(to_dict(cfg))):
            raise TrainError(f"{run.out}: the config differs from the one this run started with ({saved}); "
                             f"resume with that config, or start the new one in another out folder")
    elif saved.exists() or run.ckpt_dir.exists():
        raise TrainError(f"{run.out} already holds a run; pass --resume to continue it, choose another out, "
                         f"or delete the folder to start over")
    else:
        run.out.mkdir(parents=True, exist_ok=True)
        with atomic_path(saved) as tmp:
            tmp.write_text(json.dumps(to_dict(cfg), indent=2))

    t = cfg.train
    data = run.data(progress)
    model = build(cfg, data)
    train_eps, val_eps = split_episodes(data.episodes, t.validation, t.seed)
    train_seg = Segments(data, model.horizon, joint=model.joint_windows, episodes=train_eps)
    val_seg = Segments(data, model.horizon, joint=model.joint_windows, episodes=val_eps) if len(val_eps) else None
    if len(train_seg) < t.batch_size:
        raise TrainError(f"batch size {t.batch_size} exceeds the {len(train_seg)} training windows")

    optimizer = optax.adam(t.learning_rate)
    past, future = train_seg.batch(jnp.arange(2))
    params = model.init(jax.random.PRNGKey(t.seed), past, future)
    state = {"params": params, "opt_state": optimizer.init(params)}
    start = 0
    if resume and run.latest_epoch() is not None:
        start = run.latest_epoch()
        state = run.restore(state, start)
    metrics_path = run.out / "metrics.jsonl"
    lines = metrics_path.read_text().splitlines() if metrics_path.exists() else []
    kept = [ln for ln in lines if json.loads(ln)["epoch"] <= start]
    with atomic_path(metrics_path) as tmp:
        tmp.write_text("".join(ln + "\n" for ln in kept))

    from tensorboardX import SummaryWriter

    writer = SummaryWriter(str(run.out / "tb"), purge_step=start + 1)
    epoch_fn = make_epoch(model, optimizer, train_seg)
    if val_seg is not None:
        val_windows = val_seg.windows[val_seg.order(t.seed)[: t.validation_windows]]
    mngr = run.manager()
    end = t.epochs if stop_after is None else min(t.epochs, start + stop_after)
    try:
        with progress_bar(f"training {cfg.model}", total=t.epochs, unit="epochs", enabled=progress) as bar, \
                open(metrics_path, "a") as log:
            bar.advance(start)
            for epoch in range(start + 1, end + 1):
                began = time.perf_counter()
                idx = train_seg.epoch(t.batch_size, seed=t.seed * 1_000_003 + epoch)
                key = jax.random.fold_in(jax.random.PRNGKey(t.seed), epoch)
                params, opt_state, terms = epoch_fn(state["params"], state["opt_state"], train_seg.steps,
                                                    train_seg.windows, idx, key)
                finite = terms.pop("parameters")
                record = {"epoch": epoch, **{f"train/{k}": float(v) for k, v in terms.items()}}
                if val_seg is not None:
                    val = evaluate(model, params, val_seg.steps, val_windows, model.horizon, val_seg.offset,
                                   val_seg.joint, jax.random.PRNGKey(t.seed + 1))
                    record |= {f"val/{k}": float(v) for k, v in val.items()}
                bad = [k for k, v in record.items() if k != "epoch" and not math.isfinite(v)]
                bad += [] if math.isfinite(float(finite)) else ["the parameters"]
                if bad:
                    last = mngr.latest_step()
                    raise TrainError(f"epoch {epoch}: {', '.join(bad)} not finite; training stopped, "
                                     f"the last good checkpoint is epoch {last} in {run.ckpt_dir}")
                state = {"params": params, "opt_state": opt_state}
                record["seconds"] = round(time.perf_counter() - began, 3)
                log.write(json.dumps(record) + "\n")
                log.flush()
                for k, v in record.items():
                    if k != "epoch":
                        writer.add_scalar(k, v, epoch)
                if epoch % t.checkpoint_every == 0 or epoch == t.epochs:
                    import orbax.checkpoint as ocp

                    mngr.save(epoch, args=ocp.args.StandardSave(state))
                bar.advance(1, **{k.split("/")[-1] if k.startswith("train") else k: v
                                  for k, v in record.items() if k.startswith(("train/", "val/"))})
    finally:
        writer.close()
        mngr.close()
    return model, state["params"]
