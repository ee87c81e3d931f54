"""Trajectory datasets on disk: one uncompressed ``.npz`` with arrays and JSON metadata.

Arrays, for E episodes of n_e steps each, S = n_0 + ... + n_{E-1} steps in all, A agents
with D observation features and actions of U components (schema 3). Episodes lie one after
another, ragged: MADDPG's replay data mix episodes of 20 and 2,000 steps, and padding them
to the longest would take 10-20 times the memory.

========  ================  =======  ==================================================
key       shape             dtype    meaning
========  ================  =======  ==================================================
obs       [S + E, A, D]     float32  each episode's n_e + 1 observations, the initial one
                                     included
actions   [S, A, U]         float32  action taken at the step's observation
rewards   [S, A]            float32  reward after the step's action
dones     [S, A]            bool     episode over after the step's action
lengths   [E]               int32    steps of each episode, n_e
meta      []                str      JSON: see ``Dataset.meta``
========  ================  =======  ==================================================

``Dataset.grid()`` gives the episodes padded to one length, [E, T + 1, A, D] and so on, for
code that wants them as a rectangle; ``Dataset.from_grid`` builds a dataset from that form.

The metadata carries the env's spec (``matsm.envs.spec.EnvSpec``), so a dataset is loaded
and windowed without building its env, and its ``source``: ``{"kind": "exploration",
"policy": ..., "seed": ...}``, ``{"kind": "maddpg", "run": ..., "step": ...}`` or
``{"kind": "file", ...}``. Schema-1 files (fixed-length episodes, no spec, no source) and
schema-2 files (the padded grid) are read and upgraded in memory.

Writes are atomic (``matsm.io.atomic_path``): an interrupted write never leaves a file
under the final name.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from matsm.envs.spec import EnvSpec
from matsm.io import atomic_path, fits

SCHEMA_VERSION = 3
ARRAYS = {"obs": np.float32, "actions": np.float32, "rewards": np.float32, "dones": np.bool_, "lengths": np.int32}
META_KEYS = ("schema_version", "matsm_version", "env", "env_config", "spec", "source", "episodes", "steps")
SOURCES = ("exploration", "maddpg", "file")
MAX_STEPS = 10_000_000  # an episode's longest in metadata (the paper's are 2,000 steps): beyond it, damage


class DatasetError(ValueError):
    """A file that is not a valid matsm dataset; the message says what is wrong."""


def masks(lengths: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray]:
    """Which of T padded steps and T + 1 observations each episode has.

    Args:
        lengths: each episode's steps n_e, [E].
        t: T, the padded steps.

    Returns:
        (step mask [E, T], observation mask [E, T + 1]).
    """
    return np.arange(t)[None] < lengths[:, None], np.arange(t + 1)[None] <= lengths[:, None]


class Grid(NamedTuple):
    """Episodes padded with zeros to T steps: obs [E, T + 1, A, D], actions [E, T, A, U],
    rewards and dones [E, T, A]."""
    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray


@dataclass
class Dataset:
    obs: np.ndarray  # [S + E, A, D]; the module's docstring has the layout
    actions: np.ndarray  # [S, A, U]
    rewards: np.ndarray  # [S, A]
    dones: np.ndarray  # [S, A]
    lengths: np.ndarray  # [E]
    meta: dict  # schema_version, matsm_version, env, env_config, spec, source, episodes, steps

    @classmethod
    def from_grid(cls, obs, actions, rewards, dones, lengths, meta: dict) -> Dataset:
        """From padded arrays (``Grid``'s shapes): each episode's first lengths[e] steps.

        Args:
            obs: [E, T + 1, A, D].
            actions: [E, T, A, U].
            rewards: [E, T, A].
            dones: [E, T, A].
            lengths: each episode's steps, [E].
            meta: the metadata (``Dataset.meta``).

        Returns:
            The dataset, not validated.
        """
        lengths = np.asarray(lengths, np.int32)
        steps, seen = masks(lengths, actions.shape[1])
        return cls(obs=obs[seen], actions=actions[steps], rewards=rewards[steps], dones=dones[steps],
                   lengths=lengths, meta=meta)

    def grid(self) -> Grid:
        """The episodes padded with zeros to the longest an episode may be (``steps``).

        Returns:
            The ``Grid``: obs [E, T + 1, A, D], actions [E, T, A, U], rewards and dones [E, T, A].

        Raises:
            DatasetError: when the padded grid would not fit in memory.
        """
        per_step = self.obs.shape[1] * (self.obs.shape[2] + self.actions.shape[2] + 2) * 4  # bytes, all arrays
        try:
            fits(self.episodes * (self.steps + 1) * per_step,
                 f"the padded grid of {self.episodes} episodes of up to {self.steps:,} steps (metadata's steps)")
        except ValueError as err:
            raise DatasetError(str(err)) from None
        steps, seen = masks(self.lengths, self.steps)

        def pad(a, mask):
            out = np.zeros(mask.shape + a.shape[1:], a.dtype)
            out[mask] = a
            return out
        return Grid(pad(self.obs, seen), *(pad(a, steps) for a in (self.actions, self.rewards, self.dones)))

    @property
    def episodes(self) -> int:
        return self.lengths.shape[0]

    @property
    def steps(self) -> int:
        """The longest an episode may be (T); ``lengths`` says how long each is."""
        return self.meta["steps"]

    @property
    def first(self) -> np.ndarray:
        """Where each episode's steps begin in actions, rewards and dones: [E]. Its
        observations begin at first + e in obs."""
        return np.cumsum(self.lengths) - self.lengths

    def step_obs(self) -> np.ndarray:
        """The observation at each step (before its action).

        Returns:
            obs without each episode's last, [S, A, D].
        """
        return self.obs[np.arange(self.actions.shape[0]) + np.repeat(np.arange(self.episodes), self.lengths)]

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
        """Check the arrays' dtypes and shapes, the metadata, the spec and the values against each other.

        Args:
            source: what the messages call the dataset (a file's path).

        Returns:
            The dataset itself.

        Raises:
            DatasetError: when anything disagrees; the message says what.
        """
        from matsm.config import ConfigError

        for key, dtype in ARRAYS.items():
            a = getattr(self, key)
            if not isinstance(a, np.ndarray) or a.dtype != dtype:
                raise DatasetError(f"{source}: {key} should be a {np.dtype(dtype).name} array, "
                                   f"got {getattr(a, 'dtype', type(a).__name__)}")
        if (self.obs.ndim, self.actions.ndim, self.rewards.ndim, self.dones.ndim, self.lengths.ndim) != (3, 3, 2, 2, 1):
            raise DatasetError(f"{source}: wrong number of dimensions: obs {self.obs.shape}, actions "
                               f"{self.actions.shape}, rewards {self.rewards.shape}, dones {self.dones.shape}, "
                               f"lengths {self.lengths.shape}")
        e, a = self.lengths.shape[0], self.obs.shape[1]
        if e < 1:
            raise DatasetError(f"{source}: no data (no episodes)")
        if self.lengths.min() < 1:
            raise DatasetError(f"{source}: episode lengths must be at least 1, got {self.lengths.min()}")
        s = int(self.lengths.sum())
        expect = {"obs": (s + e, a, self.obs.shape[-1]), "actions": (s, a, self.actions.shape[-1]),
                  "rewards": (s, a), "dones": (s, a)}
        for key, shape in expect.items():
            if getattr(self, key).shape != shape:
                raise DatasetError(f"{source}: {key} has shape {getattr(self, key).shape}, but {e} episodes "
                                   f"of {s} steps in all (lengths) and {a} agents imply {shape}")
        missing = [k for k in META_KEYS if k not in self.meta]
        if missing:
            raise DatasetError(f"{source}: metadata lacks {', '.join(missing)}")
        for key in ("schema_version", "episodes", "steps"):
            if not isinstance(self.meta[key], int) or isinstance(self.meta[key], bool):
                raise DatasetError(f"{source}: metadata's {key} should be an integer, got {self.meta[key]!r}")
        if self.meta["schema_version"] != SCHEMA_VERSION:
            raise DatasetError(f"{source}: schema version {self.meta['schema_version']}, this matsm "
                               f"reads versions 1 to {SCHEMA_VERSION}; collect the data again")
        try:
            spec = self.spec
        except (ConfigError, TypeError) as err:
            raise DatasetError(f"{source}: its spec does not load ({err})") from None
        if self.meta["episodes"] != e:
            raise DatasetError(f"{source}: metadata says {self.meta['episodes']} episodes, lengths {e}")
        if self.meta["steps"] > MAX_STEPS:
            raise DatasetError(f"{source}: metadata says episodes of up to {self.meta['steps']:,} steps, beyond "
                               f"{MAX_STEPS:,} (its longest holds {int(self.lengths.max()):,})")
        if self.lengths.max() > self.meta["steps"]:
            raise DatasetError(f"{source}: episode lengths must lie in [1, {self.meta['steps']}] (steps), "
                               f"got {self.lengths.min()}..{self.lengths.max()}")
        if (spec.num_agents, spec.obs_dim, spec.action_dim) != (a, self.obs.shape[-1], self.actions.shape[-1]):
            raise DatasetError(f"{source}: the arrays hold {a} agents with {self.obs.shape[-1]} observation "
                               f"features and {self.actions.shape[-1]} action components; its spec says "
                               f"{spec.num_agents}, {spec.obs_dim} and {spec.action_dim}")
        src = self.meta["source"]
        if not isinstance(src, dict) or src.get("kind") not in SOURCES:
            raise DatasetError(f"{source}: source should be a table whose kind is one of {', '.join(SOURCES)}, "
                               f"got {src!r}")
        check_env(self.meta, spec, source)
        early = self.dones.copy()
        early[np.cumsum(self.lengths) - 1] = False
        if early.any():
            raise DatasetError(f"{source}: dones ends an episode before its last step (lengths), first at step "
                               f"{int(np.argwhere(early)[0, 0])}")
        for key in ("obs", "actions", "rewards"):
            bad = ~np.isfinite(getattr(self, key))
            if bad.any():
                first = tuple(int(i) for i in np.argwhere(bad)[0])
                raise DatasetError(f"{source}: {key} has {int(bad.sum())} non-finite values, "
                                   f"the first at index {first}")
        return self


def check_env(meta: dict, spec: EnvSpec, source: str) -> None:
    """A registered env's config must load and agree with the spec; an env that is not
    registered here (a file's source) is described by its spec alone.

    Args:
        meta: the dataset's metadata (its env, env config and source).
        spec: the spec it carries.
        source: what the messages call the dataset.

    Raises:
        DatasetError: when the env is unknown (for a source other than a file), its config does not
            load or its spec is not the one carried.
    """
    from matsm.envs import known, names

    if not known(meta["env"]) and meta["source"].get("kind") == "file":
        return
    expected = registered_spec(meta, known, [*names(), "jaxmarl:NAME"], f"{source}: ")
    if expected != spec:
        raise DatasetError(f"{source}: its spec {spec} is not {meta['env']}'s, {expected}")


def registered_spec(meta: dict, known, choices: list[str], where: str) -> EnvSpec:
    """The spec of the metadata's env from its config, in one line if the env is not ``known``
    (``choices`` named) or its config does not load (its checks refuse a negative size, say).

    Args:
        meta: the metadata (its env and env config).
        known: whether an env name is registered, name -> bool.
        choices: the env names the message lists.
        where: the messages' prefix.

    Returns:
        The env's spec.

    Raises:
        DatasetError: when the env is not ``known`` or its config does not load.
    """
    from matsm.envs import spec_of
    from matsm.envs.registry import DOCS

    if not known(meta["env"]):
        raise DatasetError(f"{where}unknown environment {meta['env']!r} (known: {', '.join(choices)}; an env of "
                           f"your own: {DOCS})")
    try:
        return spec_of(meta["env"], meta["env_config"])
    except (ValueError, TypeError) as err:
        raise DatasetError(f"{where}its environment config does not load ({err})") from None


def upgrade(meta: dict, arrays: dict) -> tuple[dict, dict]:
    """A schema-1 or schema-2 file's metadata and arrays in this schema. Schema 1: fixed-length
    episodes, and neither spec (its env's is taken) nor source (its exploration policy and
    seed); schema 2: the padded grid (``Grid``) with lengths.

    Args:
        meta: the file's metadata.
        arrays: the file's arrays by name.

    Returns:
        (metadata, arrays) of schema 3.

    Raises:
        DatasetError: when the metadata lack a key or the padded arrays do not agree.
    """
    if meta.get("schema_version") == 1:
        meta, arrays = upgrade_1(meta, arrays)
    try:
        flat = Dataset.from_grid(**arrays, meta=meta)
    except (IndexError, ValueError, TypeError) as err:
        raise DatasetError(f"its padded arrays do not agree ({err})") from None
    meta = meta | {"schema_version": SCHEMA_VERSION}
    return meta, {k: getattr(flat, k) for k in ARRAYS}


def upgrade_1(meta: dict, arrays: dict) -> tuple[dict, dict]:
    """Schema 1 to schema 2.

    Args:
        meta: a schema-1 file's metadata.
        arrays: its arrays (fixed-length episodes).

    Returns:
        (metadata, arrays) of schema 2, lengths added.

    Raises:
        DatasetError: when the metadata lack a key, or their env is unknown or its config does not load.
    """
    from matsm.config import to_dict
    from matsm.envs import names

    missing = [k for k in ("env", "env_config", "agents", "policy", "seed", "episodes", "steps") if k not in meta]
    if missing:
        raise DatasetError(f"metadata lacks {', '.join(missing)}")
    jax_envs = names(host=False)  # schema 1 predates the host envs
    spec = registered_spec(meta, jax_envs.__contains__, jax_envs, "")

    meta = {k: meta[k] for k in ("matsm_version", "env", "env_config", "episodes", "steps") if k in meta} | {
        "spec": to_dict(spec), "source": {"kind": "exploration", "policy": meta["policy"], "seed": meta["seed"]}}
    lengths = np.full(arrays["obs"].shape[:1], arrays["actions"].shape[1], np.int32)
    return meta, arrays | {"lengths": lengths}


def save(path: str | os.PathLike, data: Dataset) -> Path:
    """Validate and write atomically.

    Args:
        path: the file to write (an ``.npz``).
        data: the dataset.

    Returns:
        The final path.

    Raises:
        DatasetError: when the data are not valid or ``path`` is a folder.
    """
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
    """Read and validate a dataset; schema-1 and schema-2 files are upgraded in memory.

    Args:
        path: the ``.npz`` file.

    Returns:
        The validated dataset.

    Raises:
        DatasetError: on any problem, naming it: no such file, not a matsm dataset, bad metadata or arrays.
    """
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
    if meta.get("schema_version") != 1 and "lengths" not in arrays:
        raise DatasetError(f"{path}: not a matsm dataset (missing lengths)")
    if meta.get("schema_version") in (1, 2):
        try:
            meta, arrays = upgrade(meta, arrays)
        except DatasetError as err:
            raise DatasetError(f"{path}: {err}") from None
    return Dataset(meta=meta, **arrays).validate(str(path))
