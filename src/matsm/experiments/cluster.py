"""A sweep's task graph on Ray (``matsm sweep --ray ADDRESS``).

Each distinct run config of the points to play is one training task; a point's task is
submitted once every model it uses is finished, with those models as objects. Workers read
no config file and share no disk with the driver: a training task gets its resolved run
config and its data file's bytes and returns the finished run folder as an archive, which
the driver unpacks into its own ``OUT/models`` (so a later local run reuses it); a point task
unpacks its models in a temporary folder of its own and returns its result files, which the
driver keeps (``sweep.keep``). A task whose worker or node dies is submitted again up to the
sweep's ``retries``, saying so in one line; any other failure is for good: one line, the
points that needed it are failed too, and the rest go on.

The address is checked before Ray sees it: ``local`` (a new instance of the sweep's
``cpus`` CPUs on this machine, whatever cluster the environment names), ``auto`` (the
cluster of ``ray start`` on this machine or of ``RAY_ADDRESS``), or ``HOST:PORT`` /
``ray://HOST:PORT``, reached first with a timeout (``ClusterError``: one line).
"""

from __future__ import annotations

import io
import json
import logging
import os
import re
import shutil
import socket
import sys
import tarfile
import tempfile
from dataclasses import replace
from pathlib import Path

from matsm.config import to_dict

TIMEOUT = 10.0  # seconds to reach a cluster's address
ADDRESS = re.compile(r"^(ray://)?([A-Za-z0-9.\-]+|\[[0-9a-fA-F:]+\]):(\d{1,5})$")


class ClusterError(Exception):
    """A cluster that cannot be reached or used: one line."""


def archive(folder: Path) -> bytes:
    """A run folder as a tar archive (its lock left out).

    Args:
        folder: the run folder.

    Returns:
        The archive's bytes.
    """
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        for p in sorted(folder.rglob("*")):
            if p.is_file() and p.name != ".lock":
                tar.add(p, arcname=p.relative_to(folder).as_posix(), recursive=False)
    return buf.getvalue()


def unpack(blob: bytes, folder: Path, cfg=None) -> Path:
    """An archive unpacked as ``folder`` (atomically: beside it, then renamed; an existing
    ``folder`` is kept). With ``cfg`` its config.json is rewritten as that config, the run as
    this side would have started it (a worker's temporary paths replaced).

    Args:
        blob: the archive's bytes (``archive``'s).
        folder: where it goes.
        cfg: the run config to write as its config.json, or None to keep the archive's.

    Returns:
        The folder.
    """
    folder = Path(folder)
    if folder.exists():
        return folder
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}-"))
    with tarfile.open(fileobj=io.BytesIO(blob)) as tar:
        tar.extractall(tmp, filter="data")
    if cfg is not None:
        (tmp / "config.json").write_text(json.dumps(to_dict(cfg), indent=2))
    try:
        tmp.rename(folder)
    except OSError:  # another task unpacked it first
        shutil.rmtree(tmp, ignore_errors=True)
    return folder


def train_task(rc, data: bytes | None) -> bytes:
    """On a worker: the run of ``rc`` trained in a temporary folder (on ``data``, its data
    file's bytes, where it names one), returned as an archive.

    Args:
        rc: the resolved run config.
        data: its data file's bytes, or None where it names none.

    Returns:
        The finished run folder as an archive (``archive``'s).
    """
    from matsm.experiments.runs import trained

    with tempfile.TemporaryDirectory(prefix="matsm-train-") as tmp:
        if data is not None:
            (Path(tmp) / "data.npz").write_bytes(data)
            rc = replace(rc, data=replace(rc.data, file=str(Path(tmp) / "data.npz")))
        return archive(Path(trained(replace(rc, out=str(Path(tmp) / "run")), progress=False)))


def point_task(play_point, point, *blobs: bytes) -> dict:
    """On a worker: a point played by ``play_point`` on its models in a temporary folder; its result files.

    Args:
        play_point: the sweep's ``play_point``.
        point: the point, resolved (a ``sweep.Point``).
        *blobs: its models' archives, in the order of ``point.runs`` (top-level arguments, so that Ray hands
            the objects over).

    Returns:
        The bytes of its result files, by file name.
    """
    with tempfile.TemporaryDirectory(prefix="matsm-point-") as tmp:
        folders = {w: str(unpack(b, Path(tmp) / w)) for w, b in zip(point.runs, blobs)}
        point = replace(point, experiment=replace(point.experiment, out=str(Path(tmp) / "point")))
        return play_point(point, folders, progress=False)


def threads(cpus: int) -> dict:
    """A task's environment: XLA's CPU threads limited to its CPUs where it has one, after the
    driver's own XLA flags (XLA has no flag for a number above one; Ray's own OMP_NUM_THREADS
    is set from num_cpus).

    Args:
        cpus: the task's CPUs.

    Returns:
        The environment variables to set (none for more than one CPU).
    """
    if cpus > 1:
        return {}
    flags = os.environ.get("XLA_FLAGS", "")
    return {"XLA_FLAGS": f"{flags} --xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1".strip()}


def connect(ray, address: str, cpus: int) -> None:
    """ray.init for ``address``, after checking it (``ClusterError``).

    Args:
        ray: the ``ray`` module.
        address: ``local``, ``auto``, ``HOST:PORT`` or ``ray://HOST:PORT``.
        cpus: the CPUs of a local instance.
    """
    if address == "local":
        os.environ.pop("RAY_ADDRESS", None)
        ray.init(address="local", num_cpus=cpus, include_dashboard=False, log_to_driver=False,
                 ignore_reinit_error=True, logging_level=logging.WARNING)
        return
    if address != "auto":
        m = ADDRESS.match(address)
        if not m or not 0 < int(m.group(3)) < 65536:
            raise ClusterError(f"--ray {address!r}: expected local, auto, HOST:PORT or ray://HOST:PORT")
        host, port = m.group(2).strip("[]"), int(m.group(3))
        try:
            socket.create_connection((host, port), timeout=TIMEOUT).close()
        except OSError as err:
            raise ClusterError(f"--ray {address}: nothing answers there within {TIMEOUT:g} s ({err.strerror or err}); "
                               "is the cluster's head started (ray start --head)?") from None
    try:
        ray.init(address=address, include_dashboard=False, log_to_driver=False, ignore_reinit_error=True,
                 logging_level=logging.WARNING)  # no INFO lines about connecting: a refusal stays one line
    except (ConnectionError, RuntimeError, ValueError) as err:
        raise ClusterError(f"--ray {address}: {str(err).strip().splitlines()[0]}") from None


def disconnect() -> None:
    """End this process's Ray connection, and with it a local instance: a process that never
    runs its atexit handlers (a pytest-xdist worker) would leave its GCS server running."""
    import ray

    if ray.is_initialized():
        ray.shutdown()


def say(text: str) -> None:
    """One line on stderr, after ``matsm sweep:``.

    Args:
        text: the line.
    """
    print(f"matsm sweep: {text}", file=sys.stderr, flush=True)


def run(cfg, todo: list, runs: dict, address: str, keep, play_point, progress: bool = True) -> list[str]:
    """The points of ``todo`` on their models (``runs``: {folder: run config}) played as a Ray
    task graph by ``play_point``, each kept by ``keep`` (the sweep's); the names of those that
    failed for good.

    Args:
        cfg: the sweep config (its ``cpus``, ``memory_gb`` and ``retries`` per task).
        todo: the points to play (``sweep.Point``).
        runs: the run configs of their models, by folder.
        address: the Ray address (``connect``).
        keep: the sweep's ``keep``, called with each finished point's result files.
        play_point: the sweep's ``play_point``, run in each point's task.
        progress: whether to show a progress bar over the points.

    Returns:
        The names of the points that failed for good.
    """
    import ray

    from matsm.progress import progress_bar

    connect(ray, address, cfg.cpus)
    largest = max((n["Resources"].get("CPU", 0) for n in ray.nodes() if n["Alive"]), default=0)
    if largest < cfg.cpus:
        raise ClusterError(f"--ray {address}: no node has the {cfg.cpus} CPUs a task asks for (cpus; the largest "
                           f"has {largest:g})")
    opts = {"num_cpus": cfg.cpus, "max_retries": 0, "runtime_env": {"env_vars": threads(cfg.cpus)}}
    if cfg.memory_gb:
        opts["memory"] = int(cfg.memory_gb * 2 ** 30)
    train, play = ray.remote(**opts)(train_task), ray.remote(**opts)(point_task)
    ready: dict = {}  # model folder -> its archive's object
    trained = played = retried = 0
    pending: dict = {}  # object ref -> ("model", folder) or ("point", point)
    tries: dict = {}
    failed: list[str] = []

    def label(kind, item) -> str:
        return f"the model {item}" if kind == "model" else f"point {item.name}"

    def submit(kind, item):
        tries[label(kind, item)] = tries.get(label(kind, item), 0) + 1
        if kind == "model":
            rc = runs[item]
            data = Path(rc.data.file).read_bytes() if rc.data.file else None
            pending[train.remote(rc, data)] = ("model", item)
        else:
            pending[play.remote(play_point, item, *(ready[rc.out] for rc in item.runs.values()))] = ("point", item)

    def start_points():
        for p in list(waiting):
            if all(rc.out in ready for rc in p.runs.values()):
                waiting.remove(p)
                submit("point", p)

    for out, rc in runs.items():
        if finished(rc):
            ready[out] = ray.put(archive(Path(out)))
        else:
            submit("model", out)
    waiting = list(todo)
    start_points()
    with progress_bar("sweep", total=len(todo), unit="points", enabled=progress) as bar:
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            kind, item = pending.pop(ref)
            what = label(kind, item)
            try:
                value = ray.get(ref)
            except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                    ray.exceptions.ActorDiedError, ray.exceptions.ObjectLostError) as err:
                n = tries[what]
                if n <= cfg.retries:
                    say(f"{what}: its worker died ({type(err).__name__}); trying again ({n + 1} of {cfg.retries + 1})")
                    retried += 1
                    submit(kind, item)
                    continue
                value, err_line = None, f"its worker died {n} times ({type(err).__name__})"
            except ray.exceptions.RayTaskError as err:
                value, err_line = None, _line(err)
            if value is None:
                lost = [p for p in waiting if kind == "model" and any(rc.out == item for rc in p.runs.values())]
                say(f"{what} failed: {err_line}" + (f"; so do {', '.join(p.name for p in lost)}" if lost else ""))
                failed += [p.name for p in lost] + ([item.name] if kind == "point" else [])
                for p in lost:
                    waiting.remove(p)
                bar.advance(len(lost) + (kind == "point"), failed=len(failed))
                continue
            if kind == "model":
                if Path(item).exists():  # a run the driver had started: the finished one replaces it
                    shutil.rmtree(item)
                unpack(value, Path(item), runs[item])
                ready[item] = ray.put(value)
                trained += 1
                say(f"trained {item}")
                start_points()
            else:
                keep(cfg, item.name, value)
                played += 1
                bar.advance(1, done=item.name, failed=len(failed))
    say(f"{trained} models trained, {played} points played, {retried} tasks retried, {len(failed)} points failed")
    return failed


def finished(rc) -> bool:
    """Whether the driver holds the run of ``rc``, trained to the end.

    Args:
        rc: the run config (its ``out`` the driver's folder).

    Returns:
        True where its config.json exists and its latest checkpoint is its last epoch.
    """
    from matsm.models.run import Run

    return (Path(rc.out) / "config.json").exists() and Run(rc).latest() == rc.train.epochs


def _line(err) -> str:
    """A task's exception in one line: its type and first line, without Ray's traceback."""
    cause = getattr(err, "cause", None)
    if cause is not None:
        text = str(cause).strip().splitlines()
        return f"{type(cause).__name__}: {text[0] if text else ''}"
    return str(err).strip().splitlines()[-1]
