"""A model's run: a config (TOML) and a folder.

A run folder holds ``config.json`` (the resolved config), ``data.npz`` (the data, collected
on the first start), ``checkpoints/`` (Orbax: parameters and optimizer state after every
``checkpoint_every`` epochs and at the end), ``metrics.jsonl`` (one line per epoch) and
``tb/`` (TensorBoard events): ``matsm.folder.RunFolder``. Training itself is
``matsm.models.train``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
import optax

from matsm.config import load_toml
from matsm.data import Dataset, Segments, collect, load, save
from matsm.folder import RunFolder, TrainError
from matsm.models.kinds import KINDS, JointConfig, build
from matsm.models.single_step import SingleStepConfig
from matsm.models.tsm import TSMConfig


@dataclass(frozen=True)
class DataConfig:
    env: str = "predator_prey"
    episodes: int = 30000
    steps: int = 50
    seed: int = 0
    random_coast: bool = False  # the exploration policy's coasts: random lengths (ours) or fixed (the paper's)
    directions: str = "sphere"  # its pushes: unit directions (the paper's) or the action box's "corners" (ours)
    # A dataset file to train on instead of collecting (``matsm collect``, or a MADDPG run's replay
    # data from ``matsm maddpg-data``); ``env`` must be its env, and episodes, steps, seed,
    # random_coast and directions are not used.
    file: str = ""

    def __post_init__(self):
        from matsm.envs import entry, known, names
        from matsm.envs.registry import DOCS

        if not (known(self.env) and (self.file or not entry(self.env).host)):  # a host env's data come from files only
            choices = names() if self.file else names(host=False)
            raise ValueError(f"unknown environment {self.env!r}; choose one of {', '.join(choices)} or jaxmarl:NAME "
                             f"(an env of your own: {DOCS})")
        if self.episodes < 1 or self.steps < 1 or not 0 <= self.seed < 2 ** 32:
            raise ValueError("episodes and steps must be positive and the seed in [0, 2**32)")
        if self.directions not in ("sphere", "corners"):
            raise ValueError(f"unknown directions {self.directions!r}: use sphere or corners")


MAX_EPOCHS = 30_000_000  # the paper trains 2,000


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 2000
    batch_size: int = 256
    learning_rate: float = 1e-3  # Adam, otherwise its standard hyperparameters
    validation: float = 0.05  # fraction of episodes held out
    validation_windows: int = 8192  # of which this many windows are scored each epoch
    checkpoint_every: int = 50
    seed: int = 0
    # 0: an epoch passes over every window once; n: an epoch is the first n batches of its shuffle
    # (budgets smaller than one pass over large replay data)
    batches: int = 0

    def __post_init__(self):
        if min(self.epochs, self.batch_size, self.validation_windows, self.checkpoint_every) < 1:
            raise ValueError("epochs, batch_size, validation_windows and checkpoint_every must be positive")
        if self.epochs > MAX_EPOCHS:
            raise ValueError(f"epochs ({self.epochs:g}) beyond {MAX_EPOCHS:,}: at the fastest epoch measured here "
                             "(about a second) that is more than a year of training")
        if self.batches < 0:
            raise ValueError("batches must be >= 0")
        if not 0 < self.learning_rate < float("inf") or not 0 <= self.validation < 1:
            raise ValueError("learning_rate must be positive and finite, and validation in [0, 1)")
        if not 0 <= self.seed < 2 ** 32:
            raise ValueError("the seed must lie in [0, 2**32)")


@dataclass(frozen=True)
class RunConfig:
    """One model, its data and its training. ``model`` picks the kind (``matsm.models.kinds.KINDS``)
    and which of the model tables applies."""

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


def split_episodes(episodes: int, fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(train, validation) episode indices: a seeded shuffle, the first part held out."""
    order = np.random.default_rng([seed, 1]).permutation(episodes)
    n_val = max(1, math.ceil(fraction * episodes)) if fraction > 0 else 0
    return np.sort(order[n_val:]), np.sort(order[:n_val])


def preflight(cfg: RunConfig) -> None:
    """Refuse, before any data is collected, a config whose windows cannot be formed."""
    from matsm.envs import make

    horizon, joint = KINDS[cfg.model].windows(cfg)
    d, t = cfg.data, cfg.train
    if d.file:  # the size of a file's data is known once it is read (``train.windows`` checks it)
        return
    if d.steps < 2 * horizon:
        raise TrainError(f"segments of {horizon} steps need episodes of at least {2 * horizon} steps; "
                         f"data.steps is {d.steps}")
    n_train = d.episodes - (max(1, math.ceil(t.validation * d.episodes)) if t.validation > 0 else 0)
    windows = n_train * (d.steps - 2 * horizon + 1) * (1 if joint else make(d.env).num_agents)
    if n_train < 1 or windows < t.batch_size:
        raise TrainError(f"{n_train} training episodes give {windows} windows, fewer than batch_size "
                         f"{t.batch_size}: collect more episodes, hold out fewer or use smaller batches")


class Run(RunFolder):
    """A model's run folder: its config, data, model and checkpoints."""

    config_type = RunConfig

    def data(self, progress: bool = True) -> Dataset:
        path = self.out / "data.npz"
        if path.exists():
            return load(path)
        d = self.cfg.data
        if d.file:
            data = load(d.file)
            if data.meta["env"] != d.env:
                raise TrainError(f"{d.file} holds data of {data.meta['env']}, not of data.env {d.env}")
        else:
            from matsm.envs import entry

            policy = replace(entry(d.env).explore, random_coast=d.random_coast, directions=d.directions)
            data = collect(d.env, d.episodes, d.steps, d.seed, policy=policy, progress=progress)
        save(path, data)
        return data

    def model_and_params(self):
        """The trained model, its latest parameters and its data."""
        if self.latest() is None:
            raise TrainError(f"{self.out}: no checkpoint to restore; train the run first")
        data = self.data(progress=False)
        model = build(self.cfg, data.spec)
        seg = Segments(data, model.horizon, joint=model.joint_windows, episodes=np.arange(1))
        past, future = seg.batch(jnp.arange(1))
        def fresh():  # only its shapes: restore needs no values, and un-jitted init takes seconds
            params = model.init(jax.random.PRNGKey(0), past, future)
            return {"params": params, "opt_state": optax.adam(self.cfg.train.learning_rate).init(params)}

        return model, self.restore(jax.eval_shape(fresh))["params"], data
