"""A model's run: a config (TOML) and a folder.

A run folder holds ``config.json`` (the resolved config), ``data.npz`` (the data, collected
on the first start), ``checkpoints/`` (Orbax: parameters and optimizer state after every
``checkpoint_every`` epochs and at the end), ``metrics.jsonl`` (one line per epoch) and
``tb/`` (TensorBoard events): ``matsm.folder.RunFolder``. Training itself is
``matsm.models.train``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import optax

from matsm.data import Dataset, Segments, collect, load, save
from matsm.folder import RunFolder, TrainError
from matsm.models.config import KINDS, RunConfig
from matsm.models.kinds import build


def split_episodes(episodes: int, fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(train, validation) episode indices: a seeded shuffle, the first part held out.

    Args:
        episodes: E, the dataset's episodes.
        fraction: the fraction held out: 0 for none, else at least one episode.
        seed: the shuffle's seed.

    Returns:
        (training indices, validation indices), each sorted.
    """
    order = np.random.default_rng([seed, 1]).permutation(episodes)
    n_val = max(1, math.ceil(fraction * episodes)) if fraction > 0 else 0
    return np.sort(order[n_val:]), np.sort(order[:n_val])


def preflight(cfg: RunConfig) -> None:
    """Refuse, before any data is collected, a config whose windows cannot be formed.

    Raises ``TrainError`` when episodes are shorter than 2H or give fewer training windows than a batch; a
    config that trains on a file is checked once its data are read (``train.windows``).

    Args:
        cfg: the run config.
    """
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
        """The run's dataset: its ``data.npz``, else the config's file or a new collection, saved there.

        Args:
            progress: whether to show a progress bar while collecting.

        Returns:
            The dataset.
        """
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
        """The trained model, its latest parameters and its data.

        Returns:
            (model, params, data).
        """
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
