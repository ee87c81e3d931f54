"""MADDPG's replay log, every transition of a run in files of one checkpoint interval, and the
datasets made of it (``replay_dataset``: exactly the transitions the buffer had seen)."""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

import matsm
from matsm.baselines.steppers import TRANSITION
from matsm.config import to_dict
from matsm.folder import TrainError
from matsm.io import atomic_path

if TYPE_CHECKING:
    from matsm.baselines.maddpg_run import MADDPGRun


class ReplayLog:
    """Transitions of the rounds since the last flush, written as ``replay/{first step}.npz``
    ([rounds x steps, scenes, ...] per array of ``TRANSITION``)."""

    def __init__(self, folder: Path):
        self.folder, self.parts = folder / "replay", list[dict[str, np.ndarray]]()

    def discard_from(self, step: int) -> None:
        """Remove the files of steps from ``step`` on (written after the checkpoint resumed from).

        Args:
            step: the env step resumed from.
        """
        for f in self.files():
            if first_step(f) >= step:
                f.unlink()

    def files(self) -> list[Path]:
        """The replay files, in step order.

        Returns:
            Their paths (none where ``replay/`` does not exist).
        """
        return sorted(self.folder.glob("*.npz")) if self.folder.exists() else []

    def read(self, scenes: int, upto: int | None = None, keys: tuple[str, ...] = TRANSITION) -> list[dict]:
        """The arrays ``keys`` of the files up to the one that holds step ``upto``.

        They are checked to follow on from step 0 without a gap or an overlap, each holding the
        steps its name says, before any is used: one line names the fault.

        Args:
            scenes: the run's scenes (every array's second axis).
            upto: the env step to read up to, or None for all.
            keys: the arrays to read, of ``TRANSITION``.

        Returns:
            One dict per file, of arrays [rounds x steps, scenes, ...].
        """
        parts, expected, files = [], 0, self.files()
        for f, start in zip(files, [first_step(f) for f in files]):  # every name checked first
            if upto is not None and expected >= upto:
                break
            if start > expected:
                raise TrainError(f"{self.folder}: the replay data of steps {expected:,} to {start:,} are missing "
                                 f"(before {f.name}); the run's data are incomplete")
            if start < expected:
                raise TrainError(f"{self.folder}: the replay data of steps {start:,} to {expected:,} are in two "
                                 f"files ({f.name} and the one before it); remove the one that is not this run's")
            try:
                with np.load(f) as z:
                    part = {k: z[k] for k in keys}
                    held = int(z["first"]) if "first" in z.files else start  # files before "first": unchecked
            except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as err:
                raise TrainError(f"{f}: not a readable replay file ({type(err).__name__}: {err})") from None
            if held != start:
                raise TrainError(f"{f}: holds the steps from {held:,}, not from {start:,} (its name): a copied or "
                                 "renamed file; restore the run's own")
            if len({(a.shape[:2] if a.ndim >= 2 else None) for a in part.values()} | {(len(part["over"]), scenes)}) > 1:
                raise TrainError(f"{f}: not this run's replay file (its arrays are not [rounds x steps, {scenes} "
                                 f"scenes, ...]: {', '.join(f'{k} {v.shape}' for k, v in part.items())})")
            parts.append(part)
            expected += part["over"].shape[0] * scenes
        return parts

    def append(self, trans: dict) -> None:
        """Keep a round's transitions until the next ``flush``.

        Args:
            trans: the round's transitions, one array [steps, scenes, ...] per ``TRANSITION``.
        """
        self.parts.append({k: np.asarray(trans[k]) for k in TRANSITION})

    def flush(self, start: int) -> None:
        """Write the kept rounds as one file, ``replay/{start}.npz``, atomically (nothing if none).

        Args:
            start: the env step that the kept rounds start at.
        """
        if not self.parts:
            return
        self.folder.mkdir(parents=True, exist_ok=True)
        with atomic_path(self.folder / f"{start:010d}.npz") as tmp, open(tmp, "wb") as f:
            arrays = {k: np.concatenate([p[k] for p in self.parts]) for k in TRANSITION}
            np.savez(f, first=np.array(start), **arrays)  # type: ignore[arg-type]  # numpy's stub: **kwds as bool
        self.parts = []


def first_step(f: Path) -> int:
    """The env step a replay file starts at (its name).

    Args:
        f: the replay file.

    Returns:
        The step.
    """
    if not f.stem.isdigit():
        raise TrainError(f"{f}: not one of the run's replay files (each is named by the env step it starts at); "
                         "move it out of replay/")
    return int(f.stem)


def replay_dataset(run: MADDPGRun, upto: int | str | None = None):
    """A dataset of every transition that the buffer had seen at env step ``upto``.

    Each scene's stream is cut into its episodes, ordered by start (then scene); an episode
    still running at ``upto`` ends there.

    Args:
        run: the run's folder.
        upto: a step (a positive multiple of the scenes), a policy's name, or None for all.

    Returns:
        The validated ``Dataset`` (source ``maddpg``).
    """
    from matsm.data.dataset import SCHEMA_VERSION, Dataset
    from matsm.envs import config_of, entry

    cfg = run.cfg
    log = ReplayLog(run.out)
    if not log.files():
        raise TrainError(f"{run.out}: no replay data (train the run first, with replay = true)")
    upto = run.policy_step(upto) if isinstance(upto, str) else upto
    if upto is not None and (upto < cfg.scenes or upto % cfg.scenes):
        raise TrainError(f"upto ({upto}) must be a positive multiple of the run's {cfg.scenes} scenes")
    parts = log.read(cfg.scenes, upto)
    arrays = {k: np.concatenate([p[k] for p in parts]) for k in TRANSITION}
    if upto is None and (last := run.latest()) and arrays["over"].shape[0] * cfg.scenes < last:
        raise TrainError(f"{log.folder}: the replay data reach step {arrays['over'].shape[0] * cfg.scenes:,}, not "
                         f"the run's last checkpoint {last:,}: the last files are missing")
    rows = arrays["over"].shape[0] if upto is None else upto // cfg.scenes
    if rows > arrays["over"].shape[0]:
        raise TrainError(f"{run.out}: replay data reach step {arrays['over'].shape[0] * cfg.scenes}, not {upto}")
    arrays = {k: v[:rows] for k, v in arrays.items()}
    spans: list[tuple[int, int, int]] = []  # (start row, scene, length)
    for b in range(cfg.scenes):
        ends = np.flatnonzero(arrays["over"][:, b]) + 1
        starts = np.concatenate([[0], ends])
        stops = np.concatenate([ends, [rows]])
        spans += [(s, b, e - s) for s, e in zip(starts, stops) if e > s]
    spans.sort()
    lengths = np.array([n for _, _, n in spans], np.int32)
    row = np.concatenate([np.arange(s, s + n) for s, _, n in spans])  # each step's row and scene, in order
    scene = np.repeat([b for _, b, _ in spans], lengths)
    ends_at = np.cumsum(lengths) - 1  # each episode's last step
    obs = np.insert(arrays["obs"][row, scene], ends_at + 1, arrays["next_obs"][row[ends_at], scene[ends_at]], 0)
    dones = np.zeros(row.shape + arrays["rewards"].shape[2:], bool)
    dones[ends_at] = arrays["over"][row[ends_at], scene[ends_at], None]
    env_config = config_of(cfg.env, max_steps=cfg.max_steps)
    env_spec = entry(cfg.env).spec_of(env_config)
    meta = {"schema_version": SCHEMA_VERSION, "matsm_version": matsm.__version__, "env": cfg.env,
            "env_config": to_dict(env_config), "spec": to_dict(env_spec),
            "source": {"kind": "maddpg", "run": str(run.out), "step": rows * cfg.scenes, "seed": cfg.seed,
                       "scenes": cfg.scenes},
            "episodes": len(spans), "steps": int(lengths.max())}
    return Dataset(obs=obs, actions=arrays["actions"][row, scene], rewards=arrays["rewards"][row, scene],
                   dones=dones, lengths=lengths, meta=meta).validate()
