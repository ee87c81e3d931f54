"""Trajectory datasets on disk: one uncompressed ``.npz`` with arrays and JSON metadata.

Arrays, for E episodes of T steps and A agents with D observation features:

========  ================  =======  ==================================================
key       shape             dtype    meaning
========  ================  =======  ==================================================
obs       [E, T + 1, A, D]  float32  observations, the initial one included
actions   [E, T, A, 2]      float32  action taken at obs[:, t]
rewards   [E, T, A]         float32  reward after actions[:, t]
dones     [E, T, A]         bool     episode over after actions[:, t]
meta      []                str      JSON: see ``Dataset.meta``
========  ================  =======  ==================================================

Writes are atomic (``matsm.io.atomic_path``): an interrupted write never leaves a file
under the final name.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from matsm.io import atomic_path

SCHEMA_VERSION = 1
ARRAYS = {"obs": np.float32, "actions": np.float32, "rewards": np.float32, "dones": np.bool_}
META_KEYS = ("schema_version", "matsm_version", "env", "env_config", "agents", "policy", "seed",
             "episodes", "steps")


class DatasetError(ValueError):
    """A file that is not a valid matsm dataset; the message says what is wrong."""


@dataclass
class Dataset:
    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    meta: dict  # schema_version, matsm_version, env, env_config, agents, policy, seed, episodes, steps

    @property
    def episodes(self) -> int:
        return self.obs.shape[0]

    @property
    def steps(self) -> int:
        return self.actions.shape[1]

    @property
    def agents(self) -> list[str]:
        return list(self.meta["agents"])

    def validate(self, source: str = "dataset") -> Dataset:
        for key, dtype in ARRAYS.items():
            a = getattr(self, key)
            if not isinstance(a, np.ndarray) or a.dtype != dtype:
                raise DatasetError(f"{source}: {key} should be a {np.dtype(dtype).name} array, "
                                   f"got {getattr(a, 'dtype', type(a).__name__)}")
        if self.obs.ndim != 4 or self.actions.ndim != 4 or self.rewards.ndim != 3 or self.dones.ndim != 3:
            raise DatasetError(f"{source}: wrong number of dimensions: obs {self.obs.shape}, actions "
                               f"{self.actions.shape}, rewards {self.rewards.shape}, dones {self.dones.shape}")
        e, t1, a, _ = self.obs.shape
        expect = {"actions": (e, t1 - 1, a, 2), "rewards": (e, t1 - 1, a), "dones": (e, t1 - 1, a)}
        for key, shape in expect.items():
            if getattr(self, key).shape != shape:
                raise DatasetError(f"{source}: {key} has shape {getattr(self, key).shape}, but obs "
                                   f"{self.obs.shape} implies {shape}")
        missing = [k for k in META_KEYS if k not in self.meta]
        if missing:
            raise DatasetError(f"{source}: metadata lacks {', '.join(missing)}")
        if not isinstance(self.meta["agents"], list) or not all(isinstance(a, str) for a in self.meta["agents"]):
            raise DatasetError(f"{source}: metadata agents should be a list of names, got {self.meta['agents']!r}")
        if self.meta["schema_version"] != SCHEMA_VERSION:
            raise DatasetError(f"{source}: schema version {self.meta['schema_version']}, this matsm "
                               f"reads version {SCHEMA_VERSION}; collect the data again")
        if len(self.meta["agents"]) != a or self.meta["episodes"] != e or self.meta["steps"] != t1 - 1:
            raise DatasetError(f"{source}: metadata (agents, episodes, steps) disagrees with the arrays")
        from matsm.envs import ENVS, make_from_dict

        if self.meta["env"] not in ENVS:
            raise DatasetError(f"{source}: unknown environment {self.meta['env']!r} (known: {', '.join(ENVS)})")
        try:
            env = make_from_dict(self.meta["env"], self.meta["env_config"])
        except (ValueError, TypeError) as e:
            raise DatasetError(f"{source}: its environment config does not load ({e})") from None
        if self.obs.shape[-1] != env.obs_dim or env.agents != self.meta["agents"]:
            raise DatasetError(f"{source}: obs has {self.obs.shape[-1]} features for agents {self.meta['agents']}, "
                               f"{self.meta['env']} has {env.obs_dim} for {env.agents}")
        for key in ("obs", "actions", "rewards"):
            bad = ~np.isfinite(getattr(self, key))
            if bad.any():
                first = tuple(int(i) for i in np.argwhere(bad)[0])
                raise DatasetError(f"{source}: {key} has {int(bad.sum())} non-finite values, "
                                   f"the first at index {first}")
        return self


def save(path: str | os.PathLike, data: Dataset) -> Path:
    """Validate and write atomically; returns the final path."""
    data.validate()
    path = Path(path)
    if path.is_dir():
        raise DatasetError(f"{path} is a folder; give a file name such as {path / 'data.npz'}")
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        arrays = {k: getattr(data, k) for k in ARRAYS}
        np.savez(f, meta=np.array(json.dumps(data.meta, sort_keys=True)), **arrays)
        f.flush()
        os.fsync(f.fileno())
    return path


def load(path: str | os.PathLike) -> Dataset:
    """Read and validate a dataset; any problem raises DatasetError naming it."""
    path = Path(path)
    if path.is_dir():
        raise DatasetError(f"{path} is a folder, not a dataset file")
    if not path.is_file():
        raise DatasetError(f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as f:
            missing = [k for k in (*ARRAYS, "meta") if k not in f.files]
            if missing:
                raise DatasetError(f"{path}: not a matsm dataset (missing {', '.join(missing)})")
            arrays = {k: f[k] for k in ARRAYS}
            meta = json.loads(str(f["meta"]))
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as e:
        if isinstance(e, DatasetError):
            raise
        raise DatasetError(f"{path}: not a readable matsm dataset ({type(e).__name__}: {e})") from None
    if not isinstance(meta, dict):
        raise DatasetError(f"{path}: metadata is not a JSON object")
    return Dataset(meta=meta, **arrays).validate(str(path))
