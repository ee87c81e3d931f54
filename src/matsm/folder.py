"""Run folders: a config (``config.json``), Orbax checkpoints and metrics.

``RunFolder``, ``Metrics``, ``training`` (start or resume, and clean up a failed start) and
``Loop`` (the NaN guard, the metrics and the checkpoint cadence) are what every kind of run
shares: a model's (``matsm.models.run.Run``, ``matsm.models.train``) and MADDPG's
(``matsm.baselines.maddpg_run``). ``TrainError`` is a run that cannot start or go on;
``diverged`` is the NaN guard's.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TypeVar

import jax
import jax.numpy as jnp

from matsm.config import from_dict, to_dict
from matsm.io import atomic_path

T = TypeVar("T")


class TrainError(Exception):
    """A run that cannot start or go on; the message says why and what to do."""


def all_finite(tree) -> jax.Array:
    """Whether every value of a pytree of arrays is finite (traced into the caller's program,
    or jitted alone).

    Args:
        tree: the pytree of arrays to check (a state, a step's losses).

    Returns:
        A scalar bool array.
    """
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)]))


def diverged(where: str, bad: list[str], last: int | None, ckpt_dir: Path, unit: str) -> TrainError:
    """The NaN guard's error: what was not finite, and the last good checkpoint to go on from.

    Args:
        where: where it was found, the message's start (``epoch 12``).
        bad: the names of what was not finite.
        last: the last good checkpoint's step; None where none was saved.
        ckpt_dir: the run's checkpoint folder.
        unit: what a checkpoint's step counts (``epoch``, ``step``), named before ``last``.

    Returns:
        The ``TrainError`` to raise.
    """
    kept = (f"the last good checkpoint is {unit} {last} in {ckpt_dir}" if last is not None
            else "no checkpoint was saved before it")
    return TrainError(f"{where}: {', '.join(bad)} not finite; training stopped, {kept}")


def read_config(path: Path) -> dict:
    """A run folder's config.json, or one line saying it is unreadable.

    Args:
        path: the config.json.

    Returns:
        Its JSON, as a dict.
    """
    try:
        return json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as err:
        raise TrainError(f"{path}: unreadable ({type(err).__name__}: {err}); restore it from a copy, or start "
                         "the run in a new folder") from None


def checksums(folder: Path) -> dict[str, str]:
    """{path relative to ``folder``: sha256} of every file under it.

    Args:
        folder: the folder to hash (a checkpoint's).

    Returns:
        The hex digests by POSIX path, in path order.
    """
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            with open(p, "rb") as f:
                out[p.relative_to(folder).as_posix()] = hashlib.file_digest(f, "sha256").hexdigest()
    return out


class RunFolder:
    """A run's folder: its config (``config.json``, of type ``config_type``), Orbax checkpoints
    and metrics. ``Run`` (a model) and ``matsm.baselines.maddpg_run.MADDPGRun`` build on it.

    Orbax keeps no checksums, so ``save`` writes one manifest per checkpoint
    (``manifests/FOLDER/STEP.json``: every file's sha256), and ``restore`` verifies it first: a
    flipped bit or a truncated file stops a restore in one line instead of loading wrong values.
    A checkpoint without a manifest (written before them) is restored unverified."""

    config_type: type  # the dataclass of config.json (each kind of run's); it has an ``out`` field

    def __init__(self, cfg):
        self.cfg = cfg
        self.out = Path(cfg.out)
        self.ckpt_dir = (self.out / "checkpoints").absolute()
        self.config_path = self.out / "config.json"
        self.held = None  # the lock file while this process trains the run (``start``)

    @classmethod
    def open(cls, out: str | Path):
        """An existing run folder (for evaluation or resuming).

        Args:
            out: the run's folder; its config's ``out`` is taken to be this (the folder may have moved).

        Returns:
            The run, its config read from its config.json.
        """
        path = Path(out) / "config.json"
        if not path.is_file():
            raise TrainError(f"{out}: not a training run (no config.json)")
        cfg = from_dict(cls.config_type, read_config(path), where=str(path))
        return cls(replace(cfg, out=str(out)))

    @classmethod
    def start(cls, cfg, resume: bool):
        """The run folder of ``cfg``, locked for this process until ``release``: a new one
        (refused where a run exists; a start that failed before any training is redone), or with
        ``resume`` the existing one, refused unless it was started with the same config (its
        ``out`` aside: the folder itself, however it is spelled).

        Args:
            cfg: the run's config (of ``config_type``); its ``out`` names the folder, which may not be ``.``.
            resume: open the existing run rather than start a new one.

        Returns:
            The run folder, started or resumed.
        """
        if Path(cfg.out) == Path("."):  # "" too: a run's files would land among the working folder's own
            raise TrainError(f"out is {cfg.out!r}: name a folder of its own for the run")
        run = cls(cfg)
        saved = run.config_path
        started = run.ckpt_dir.exists() or (run.out / "metrics.jsonl").exists()
        if resume:
            if not saved.exists():
                raise TrainError(f"{run.out}: nothing to resume (no config.json); start without --resume")
            if read_config(saved) | {"out": None} != json.loads(json.dumps(to_dict(cfg))) | {"out": None}:
                raise TrainError(f"{run.out}: the config differs from the one this run started with ({saved}); "
                                 f"resume with that config, or start the new one in another out folder")
            run.lock()
        elif started:
            raise TrainError(f"{run.out} already holds a run; pass --resume to continue it, choose another out, "
                             f"or delete the folder to start over")
        else:
            run.out.mkdir(parents=True, exist_ok=True)
            run.lock()
            (run.out / "data.npz").unlink(missing_ok=True)  # of a start that failed: its config may have changed
            with atomic_path(saved) as tmp:
                tmp.write_text(json.dumps(to_dict(cfg), indent=2))
        return run

    def lock(self) -> None:
        """Hold ``.lock`` (an flock, gone with the process however it ends): one trainer a folder."""
        import fcntl

        self.held = open(self.out / ".lock", "a+")  # noqa: SIM115 (held open: the flock lasts while it is)
        try:
            fcntl.flock(self.held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.held.seek(0)
            pid = self.held.read().strip() or "unknown"
            self.held.close()
            self.held = None
            raise TrainError(f"{self.out} is being trained by another process (pid {pid}); wait for it to end, "
                             "or stop it first") from None
        self.held.truncate(0)
        self.held.write(str(os.getpid()))
        self.held.flush()

    def release(self) -> None:
        """Let go of ``.lock`` if this process holds it (``lock``'s): another may train the folder."""
        if self.held is not None:
            self.held.close()  # closing drops the flock
            self.held = None

    def abandon(self) -> None:
        """Undo a start that failed before any training (no checkpoint, no metrics): its
        config.json, data copy and lock go, and the folder if nothing else is in it."""
        self.release()
        if self.ckpt_dir.exists() or (self.out / "metrics.jsonl").exists():
            return
        for name in ("config.json", "data.npz", ".lock"):
            (self.out / name).unlink(missing_ok=True)
        for folder in (self.out / "tb", self.out):
            with contextlib.suppress(OSError):  # not there, or the user's own files are there too
                folder.rmdir()

    def manager(self, folder: str = "checkpoints", keep: int | None = 2):
        """Orbax's manager of ``folder``, saving synchronously.

        Args:
            folder: the checkpoint folder, under the run's.
            keep: how many of the latest checkpoints to keep; None: all.

        Returns:
            An ``orbax.checkpoint.CheckpointManager``.
        """
        import orbax.checkpoint as ocp

        return ocp.CheckpointManager((self.out / folder).absolute(), options=ocp.CheckpointManagerOptions(
            max_to_keep=keep, enable_async_checkpointing=False))

    def save(self, mngr, step: int, state, folder: str = "checkpoints") -> None:
        """Checkpoint ``state`` at ``step`` with ``mngr``, then its manifest; manifests of the
        checkpoints that the manager dropped go with them.

        Args:
            mngr: the manager of ``folder`` (``manager(folder)``).
            step: the checkpoint's step (an epoch, or env steps).
            state: the pytree to save.
            folder: the checkpoint folder, under the run's.
        """
        import orbax.checkpoint as ocp

        path = self.manifest(folder, step)
        try:
            mngr.save(step, args=ocp.args.StandardSave(state))
            mngr.wait_until_finished()
            path.parent.mkdir(parents=True, exist_ok=True)
            with atomic_path(path) as tmp:
                tmp.write_text(json.dumps(checksums(self.out / folder / str(step)), indent=1))
        except OSError as err:  # a full disk, above all: Orbax commits a checkpoint whole or not at all
            last = max((s for s in mngr.all_steps() if s != step), default=None)
            kept = f"checkpoint {last} is intact" if last is not None else "no checkpoint was saved before it"
            raise TrainError(f"{self.out / folder}: checkpoint {step} not written ({err.strerror or err}); "
                             f"{kept}: free the space and resume with --resume") from None
        steps = {str(s) for s in mngr.all_steps()}
        for old in path.parent.glob("*.json"):
            if old.stem not in steps:
                old.unlink()

    def manifest(self, folder: str, step: int) -> Path:
        """Where checkpoint ``step``'s manifest is (or would be): ``manifests/FOLDER/STEP.json``.

        Args:
            folder: the checkpoint folder, under the run's.
            step: the checkpoint's step.

        Returns:
            The manifest's path.
        """
        return self.out / "manifests" / folder / f"{step}.json"

    def verify(self, step: int, folder: str = "checkpoints") -> None:
        """Checkpoint ``step`` against its manifest; a difference stops here in one line that
        says how to fall back on an earlier checkpoint.

        Args:
            step: the checkpoint's step.
            folder: the checkpoint folder, under the run's.
        """
        path, ckpt = self.manifest(folder, step), self.out / folder / str(step)
        if not path.exists():
            if any(path.parent.glob("*.json")):  # this run writes manifests: a checkpoint without one is not its own
                raise TrainError(f"{ckpt}: a checkpoint without a manifest in a run whose checkpoints have them "
                                 f"(not written by it?); move it out of {folder}/ to go on from the others")
            return
        try:
            recorded = json.loads(path.read_text())
        except (ValueError, UnicodeDecodeError):
            raise TrainError(f"{path}: unreadable checksum manifest; delete it to restore {ckpt} unverified") from None
        now = checksums(ckpt)
        if bad := sorted(k for k in recorded.keys() | now.keys() if recorded.get(k) != now.get(k)):
            earlier = [s for s in self.manager(folder).all_steps() if s < step]
            fallback = (f"to go on from checkpoint {max(earlier)}, move {ckpt} out of {folder}/" if earlier
                        else "no earlier checkpoint is kept: train the run again")
            more = f" and {len(bad) - 1} more files" if len(bad) > 1 else ""
            raise TrainError(f"{ckpt}: checkpoint damaged ({bad[0]}{more} changed since it was saved); {fallback}")

    def latest(self, folder: str = "checkpoints") -> int | None:
        """The latest checkpoint's step (an epoch, or env steps), None if there is none.

        Args:
            folder: the checkpoint folder, under the run's.

        Returns:
            The step, or None.
        """
        return self.manager(folder).latest_step() if (self.out / folder).exists() else None

    def restore(self, target, step: int | None = None, folder: str = "checkpoints"):
        """Checkpoint ``step`` in the structure of ``target``, verified against its manifest first.

        Args:
            target: a pytree of the checkpoint's structure (its leaves' shapes and dtypes are what is read).
            step: the checkpoint's step; None: the latest.
            folder: the checkpoint folder, under the run's.

        Returns:
            The checkpointed state, a pytree like ``target``.
        """
        import orbax.checkpoint as ocp

        step = self.latest(folder) if step is None else step
        if step is None:  # checked before a manager would create the folder
            raise TrainError(f"{self.out}: no checkpoint to restore; train the run first")
        self.verify(step, folder)
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, target)
        try:
            return self.manager(folder).restore(step, args=ocp.args.StandardRestore(abstract))
        except Exception as err:  # Orbax's and TensorStore's many kinds of unreadable: one line
            first = str(err).strip().splitlines()[0][:200] if str(err).strip() else ""
            raise TrainError(f"{self.out / folder / str(step)}: checkpoint unreadable ({type(err).__name__}: "
                             f"{first})") from None


class Metrics:
    """metrics.jsonl and TensorBoard events of a run folder, indexed by ``index`` (an epoch or an
    env step), cut back to ``start`` when resuming."""

    def __init__(self, out: Path, start: int, index: str = "epoch"):
        from tensorboardX import SummaryWriter

        path, self.index = out / "metrics.jsonl", index
        lines = path.read_text(errors="replace").splitlines() if path.exists() else []
        records = []
        for i, ln in enumerate(lines):
            try:
                records.append((json.loads(ln)[index], ln))
            except (ValueError, KeyError, TypeError):
                if i < len(lines) - 1:  # a last line cut short by a kill is dropped; any other is damage
                    raise TrainError(f"{path}, line {i + 1}: not a metrics record; remove it to go on") from None
        with atomic_path(path) as tmp:
            tmp.write_text("".join(ln + "\n" for step, ln in records if step <= start))
        self.file = open(path, "a")  # noqa: SIM115 (appended to for the run's life; closed by close())
        self.writer = SummaryWriter(str(out / "tb"), purge_step=start + 1)

    def write(self, record: dict) -> None:
        """One line of JSON: a value that is not finite is written as the string "nan", "inf" or
        "-inf" (JSON has no such numbers), and as itself to TensorBoard.

        Args:
            record: one unit's values by name, ``index`` among them (every other value's step on TensorBoard).
        """
        valid = {k: str(v) if isinstance(v, float) and not math.isfinite(v) else v for k, v in record.items()}
        self.file.write(json.dumps(valid, allow_nan=False) + "\n")
        self.file.flush()
        for k, v in record.items():
            if k != self.index:
                self.writer.add_scalar(k, v, record[self.index])

    def close(self) -> None:
        """Close metrics.jsonl and the TensorBoard writer."""
        self.file.close()
        self.writer.close()




Folder = TypeVar("Folder", bound=RunFolder)

def training(folder_type: type[Folder], cfg, resume: bool, work: Callable[[Folder], T]) -> T:
    """Start ``cfg``'s run folder (or resume it) and do ``work(run)`` in it, holding its lock: a
    first start that fails leaves nothing behind. Every trainer starts this way.

    Args:
        folder_type: the kind of run folder (``matsm.models.run.Run``, ``MADDPGRun``).
        cfg: its config (with ``out``).
        resume: go on from the folder's last checkpoint rather than start it.
        work: the training, given the folder.

    Returns:
        What ``work`` returns.
    """
    run = folder_type.start(cfg, resume)
    try:
        return work(run)
    except BaseException:
        if not resume:
            run.abandon()
        raise
    finally:
        run.release()


class Loop:
    """The loop every trainer runs in its folder, over units of ``index`` (epochs, env steps):
    from the last checkpoint (``start``, when resuming) on, each unit's record checked by the NaN
    guard and written to the metrics, the state checkpointed every ``every`` units and at
    ``last``. A context: its metrics and checkpoint manager close on leaving it."""

    def __init__(self, run: RunFolder, resume: bool, index: str, every: int, last: int):
        self.run, self.index, self.every, self.last = run, index, every, last
        latest = run.latest() if resume else None
        self.start = latest or 0

    def __enter__(self) -> Loop:
        self.metrics, self.mngr = Metrics(self.run.out, self.start, self.index), self.run.manager()
        return self

    def __exit__(self, *exc) -> None:
        self.metrics.close()
        self.mngr.close()

    def restored(self, state):
        """``state`` as the checkpoint at ``start`` holds it, or itself at 0.

        Args:
            state: a template of the state (a freshly initialised one).

        Returns:
            The restored state, or ``state`` itself where the loop starts at 0.
        """
        return self.run.restore(state, self.start) if self.start else state

    def guard(self, at: int, bad: list[str]) -> None:
        """The NaN guard: training stops where anything is not finite, the last good checkpoint named.

        Args:
            at: the unit (an epoch, an env step) just done.
            bad: the names of what is not finite at ``at``; empty where all is.
        """
        if bad:
            raise diverged(f"{self.index} {at}", bad, self.mngr.latest_step(), self.run.ckpt_dir, self.index)

    def due(self, at: int) -> bool:
        """Whether unit ``at`` is checkpointed: every ``every`` units, and at ``last``.

        Args:
            at: the unit (an epoch, an env step) just done.

        Returns:
            True where ``at`` is due.
        """
        return at % self.every == 0 or at == self.last

    def checkpoint(self, at: int, state) -> None:
        """Checkpoint ``state`` at unit ``at`` where it is ``due``.

        Args:
            at: the unit (an epoch, an env step) just done.
            state: the pytree to save.
        """
        if self.due(at):
            self.run.save(self.mngr, at, state)
