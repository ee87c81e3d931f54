"""Trajectory datasets on disk: one uncompressed ``.npz`` with arrays and JSON metadata.

Arrays, for E episodes of at most T steps, A agents with D observation features and
actions of U components (schema 2):

========  ================  =======  ==================================================
key       shape             dtype    meaning
========  ================  =======  ==================================================
obs       [E, T + 1, A, D]  float32  observations, the initial one included
actions   [E, T, A, U]      float32  action taken at obs[:, t]
rewards   [E, T, A]         float32  reward after actions[:, t]
dones     [E, T, A]         bool     episode over after actions[:, t]
lengths   [E]               int32    steps of each episode; later entries are padding (0)
meta      []                str      JSON: see ``Dataset.meta``
========  ================  =======  ==================================================

The metadata carries the env's spec (``matsm.envs.spec.EnvSpec``), so a dataset is loaded
and windowed without building its env, and its ``source``: ``{"kind": "exploration",
"policy": ..., "seed": ...}``, ``{"kind": "maddpg", "run": ..., "step": ...}`` or
``{"kind": "file", ...}``. Schema-1 files (fixed-length episodes, no spec, no source) are
read and upgraded in memory.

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

from matsm.envs.spec import EnvSpec
from matsm.io import atomic_path

SCHEMA_VERSION = 2
ARRAYS = {"obs": np.float32, "actions": np.float32, "rewards": np.float32, "dones": np.bool_, "lengths": np.int32}
META_KEYS = ("schema_version", "matsm_version", "env", "env_config", "spec", "source", "episodes", "steps")
SOURCES = ("exploration", "maddpg", "file")


class DatasetError(ValueError):
    """A file that is not a valid matsm dataset; the message says what is wrong."""


@dataclass
class Dataset:
    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    lengths: np.ndarray
    meta: dict  # schema_version, matsm_version, env, env_config, spec, source, episodes, steps

    @property
    def episodes(self) -> int:
        return self.obs.shape[0]

    @property
    def steps(self) -> int:
        """The longest an episode may be (T); ``lengths`` says how long each is."""
        return self.actions.shape[1]

    @property
    def spec(self) -> EnvSpec:
        from matsm.config import from_dict

        return from_dict(EnvSpec, self.meta["spec"], where="dataset spec")

    @property
    def agents(self) -> list[str]:
        return list(self.meta["spec"]["agents"])

    @property
    def source(self) -> dict:
        return self.meta["source"]

    def validate(self, source: str = "dataset") -> Dataset:
        from matsm.config import ConfigError

        for key, dtype in ARRAYS.items():
            a = getattr(self, key)
            if not isinstance(a, np.ndarray) or a.dtype != dtype:
                raise DatasetError(f"{source}: {key} should be a {np.dtype(dtype).name} array, "
                                   f"got {getattr(a, 'dtype', type(a).__name__)}")
        if (self.obs.ndim, self.actions.ndim, self.rewards.ndim, self.dones.ndim, self.lengths.ndim) != (4, 4, 3, 3, 1):
            raise DatasetError(f"{source}: wrong number of dimensions: obs {self.obs.shape}, actions "
                               f"{self.actions.shape}, rewards {self.rewards.shape}, dones {self.dones.shape}, "
                               f"lengths {self.lengths.shape}")
        e, t1, a, _ = self.obs.shape
        if e < 1 or t1 < 2:
            raise DatasetError(f"{source}: no data (obs has shape {self.obs.shape}: {e} episodes of {t1 - 1} steps)")
        expect = {"actions": (e, t1 - 1, a, self.actions.shape[-1]), "rewards": (e, t1 - 1, a),
                  "dones": (e, t1 - 1, a), "lengths": (e,)}
        for key, shape in expect.items():
            if getattr(self, key).shape != shape:
                raise DatasetError(f"{source}: {key} has shape {getattr(self, key).shape}, but obs "
                                   f"{self.obs.shape} implies {shape}")
        if self.lengths.min() < 1 or self.lengths.max() > t1 - 1:
            raise DatasetError(f"{source}: episode lengths must lie in [1, {t1 - 1}], got "
                               f"{self.lengths.min()}..{self.lengths.max()}")
        missing = [k for k in META_KEYS if k not in self.meta]
        if missing:
            raise DatasetError(f"{source}: metadata lacks {', '.join(missing)}")
        if self.meta["schema_version"] != SCHEMA_VERSION:
            raise DatasetError(f"{source}: schema version {self.meta['schema_version']}, this matsm "
                               f"reads versions 1 and {SCHEMA_VERSION}; collect the data again")
        try:
            spec = self.spec
        except (ConfigError, TypeError) as err:
            raise DatasetError(f"{source}: its spec does not load ({err})") from None
        if self.meta["episodes"] != e or self.meta["steps"] != t1 - 1:
            raise DatasetError(f"{source}: metadata (episodes, steps) disagrees with the arrays")
        if (spec.num_agents, spec.obs_dim, spec.action_dim) != (a, self.obs.shape[-1], self.actions.shape[-1]):
            raise DatasetError(f"{source}: the arrays hold {a} agents with {self.obs.shape[-1]} observation "
                               f"features and {self.actions.shape[-1]} action components; its spec says "
                               f"{spec.num_agents}, {spec.obs_dim} and {spec.action_dim}")
        src = self.meta["source"]
        if not isinstance(src, dict) or src.get("kind") not in SOURCES:
            raise DatasetError(f"{source}: source should be a table whose kind is one of {', '.join(SOURCES)}, "
                               f"got {src!r}")
        check_env(self.meta, spec, source)
        for key in ("obs", "actions", "rewards"):
            bad = ~np.isfinite(getattr(self, key))
            if bad.any():
                first = tuple(int(i) for i in np.argwhere(bad)[0])
                raise DatasetError(f"{source}: {key} has {int(bad.sum())} non-finite values, "
                                   f"the first at index {first}")
        return self


def check_env(meta: dict, spec: EnvSpec, source: str) -> None:
    """A registered env's config must load (its checks refuse a negative size, say) and
    agree with the spec; an env that is not registered here is described by its spec alone."""
    from matsm.envs import ENVS, HOST_ENVS, host_config, make_from_dict

    known = {**ENVS, **HOST_ENVS}
    if meta["env"] not in known:
        if meta["source"].get("kind") == "file":
            return
        raise DatasetError(f"{source}: unknown environment {meta['env']!r} (known: {', '.join(known)})")
    try:
        if meta["env"] in HOST_ENVS:
            from matsm.envs.two_robot import spec as two_robot_spec

            expected = two_robot_spec(host_config(meta["env"], meta["env_config"]))
        else:
            expected = make_from_dict(meta["env"], meta["env_config"]).spec
    except (ValueError, TypeError) as err:
        raise DatasetError(f"{source}: its environment config does not load ({err})") from None
    if expected != spec:
        raise DatasetError(f"{source}: its spec {spec} is not {meta['env']}'s, {expected}")


def upgrade(meta: dict, arrays: dict) -> tuple[dict, dict]:
    """A schema-1 file's metadata and arrays in schema 2: full-length episodes, the spec of
    its env, and its exploration policy and seed as the source."""
    from matsm.envs import ENVS, make_from_dict

    missing = [k for k in ("env", "env_config", "agents", "policy", "seed", "episodes", "steps") if k not in meta]
    if missing:
        raise DatasetError(f"metadata lacks {', '.join(missing)}")
    if meta["env"] not in ENVS:
        raise DatasetError(f"unknown environment {meta['env']!r} (known: {', '.join(ENVS)})")
    try:
        spec = make_from_dict(meta["env"], meta["env_config"]).spec
    except (ValueError, TypeError) as err:
        raise DatasetError(f"its environment config does not load ({err})") from None
    from matsm.config import to_dict

    meta = {k: meta[k] for k in ("matsm_version", "env", "env_config", "episodes", "steps") if k in meta} | {
        "schema_version": SCHEMA_VERSION, "spec": to_dict(spec),
        "source": {"kind": "exploration", "policy": meta["policy"], "seed": meta["seed"]}}
    lengths = np.full(arrays["obs"].shape[:1], arrays["actions"].shape[1], np.int32)
    return meta, arrays | {"lengths": lengths}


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
        if not zipfile.is_zipfile(path):
            raise DatasetError(f"{path}: not a matsm dataset (not an .npz archive)")
        with np.load(path, allow_pickle=False) as f:
            needed = [k for k in ARRAYS if k != "lengths"] + ["meta"]  # schema 1 has no lengths
            missing = [k for k in needed if k not in f.files]
            if missing:
                raise DatasetError(f"{path}: not a matsm dataset (missing {', '.join(missing)})")
            arrays = {k: f[k] for k in ARRAYS if k in f.files}
            meta = json.loads(str(f["meta"]))
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as e:
        if isinstance(e, DatasetError):
            raise
        raise DatasetError(f"{path}: not a readable matsm dataset ({type(e).__name__}: {e})") from None
    if not isinstance(meta, dict):
        raise DatasetError(f"{path}: metadata is not a JSON object")
    if meta.get("schema_version") == 1:
        try:
            meta, arrays = upgrade(meta, arrays)
        except DatasetError as err:
            raise DatasetError(f"{path}: {err}") from None
    if "lengths" not in arrays:
        raise DatasetError(f"{path}: not a matsm dataset (missing lengths)")
    return Dataset(meta=meta, **arrays).validate(str(path))
