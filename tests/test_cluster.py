"""``matsm sweep --ray`` on a real Ray cluster of two nodes, each started as its own process
(``ray start``): every model trained once, a worker killed mid-point retried, a driver killed
and run again skipping the points it finished, the driver in another folder than the
workers, and the same results as a local run; addresses checked in one line."""

import contextlib
import dataclasses
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import ray  # a test extra, installed
from test_sweep import configs

from matsm.experiments import sweep

pytestmark = pytest.mark.xdist_group("ray")  # one Ray at a time: the machine's 2 cores
RAY = str(Path(sys.executable).with_name("ray"))


def closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A head and a second node of one CPU each, started from a folder of their own."""
    home, port = tmp_path_factory.mktemp("nodes"), closed_port()
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    env.pop("RAY_ADDRESS", None)
    start = [RAY, "start", "--num-cpus=1", "--disable-usage-stats"]
    subprocess.run([*start, "--head", f"--port={port}", "--include-dashboard=false"], check=True, cwd=home, env=env,
                   capture_output=True)
    subprocess.run([*start, f"--address=127.0.0.1:{port}"], check=True, cwd=home, env=env, capture_output=True)
    yield f"127.0.0.1:{port}"
    # this cluster's processes, no other Ray: those that name its address, and its GCS server (by its port)
    for pid in {*processes(f":{port}"), *processes(f"--gcs_server_port={port}")}:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)


def processes(text: str) -> list[int]:
    """The pids whose command line holds ``text`` (read from /proc: no pgrep on a bare machine)."""
    found = []
    for d in Path("/proc").iterdir():
        try:
            if d.name.isdigit() and text in (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace"):
                found.append(int(d.name))
        except OSError:  # gone meanwhile
            pass
    return [p for p in found if p != os.getpid()]


def point_tasks() -> list[int]:
    """The pids of the workers running a point's task."""
    return processes("ray::point_task")


def cli(*args, cwd, env=None):
    return subprocess.Popen([sys.executable, "-m", "matsm.cli", *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, **(env or {})})


def relative(tmp_path, grid: str):
    """configs() with every path relative to tmp_path (the driver runs there, the nodes elsewhere),
    tasks of one CPU (a node's)."""
    cfg = configs(tmp_path, grid, cpus=1)
    for f in ("sweep.toml", "t1.toml"):
        (tmp_path / f).write_text((tmp_path / f).read_text().replace(f"{tmp_path}/", ""))
    return cfg


def test_a_sweep_on_a_two_node_cluster_trains_each_model_once_and_survives_killed_workers_and_drivers(
        cluster, tmp_path, monkeypatch):
    relative(tmp_path, "seed = [0, 1, 2]\n")  # 3 points on 2 models
    results = tmp_path / "sweep" / "results"
    driver = cli("sweep", "sweep.toml", "--ray", cluster, "--quiet", cwd=tmp_path)
    while driver.poll() is None and not list(results.glob("*/point.json")):
        time.sleep(0.5)
    driver.send_signal(signal.SIGKILL)  # the driver killed after its first point
    said = driver.communicate()[1]
    first = {p: p.stat().st_mtime_ns for p in results.glob("*/point.json")}
    assert len(first) >= 1
    deadline = time.monotonic() + 300
    while point_tasks() and time.monotonic() < deadline:  # its orphaned tasks end (Ray cancels them)
        time.sleep(0.5)

    driver = cli("sweep", "sweep.toml", "--ray", cluster, "--quiet", cwd=tmp_path)
    killed = False
    while driver.poll() is None:
        if not killed and (found := point_tasks()):  # a worker killed mid-point
            os.kill(found[0], signal.SIGKILL)
            killed = True
        time.sleep(0.2)
    out, err = driver.communicate()
    assert driver.returncode == 0, err
    assert killed and "its worker died" in err and "trying again (2 of 3)" in err
    assert {p: p.stat().st_mtime_ns for p in first} == first  # the finished points were not played again
    assert len(list(results.glob("*/point.json"))) == 3
    trained = re.findall(r"matsm sweep: trained (\S+)", said + err)
    assert len(trained) == len(set(trained)) == 2  # each model once, by either driver, though three points share each
    assert f"{3 - len(first)} points played" in err

    monkeypatch.chdir(tmp_path)  # a point of the same sweep in this process, no Ray
    local = dataclasses.replace(sweep.load("sweep.toml"), out="local", grid={"seed": [1]})
    for p in sweep.run(local, progress=False)["points"]:
        there = json.loads((results / p["point"] / "point.json").read_text())["summary"]["rows"]
        for row, r in p["summary"]["rows"].items():
            np.testing.assert_allclose(there[row]["ours_minus_single_step"], r["ours_minus_single_step"], rtol=1e-4)


def test_cluster_addresses_are_checked_in_one_line(tmp_path):
    """Malformed and unreachable addresses (a closed loopback port) are one line, exit status 2,
    within the timeout, before any work."""
    configs(tmp_path, "seed = [0]\n")
    for address, said in (("no-port", "expected local, auto, HOST:PORT"),
                          (f"127.0.0.1:{closed_port()}", "nothing answers there")):
        start = time.monotonic()
        run = cli("sweep", str(tmp_path / "sweep.toml"), "--ray", address, "--quiet", cwd=tmp_path)
        _, err = run.communicate()
        assert run.returncode == 2 and said in err and err.count("\n") == 1, err
        assert time.monotonic() - start < 60
    assert not (tmp_path / "sweep" / "models").exists()


def test_ray_local_starts_its_own_instance_whatever_cluster_the_environment_names(monkeypatch):
    """It crashed ("num_cpus and num_gpus must not be provided") where RAY_ADDRESS named a cluster."""
    from matsm.experiments.cluster import connect

    monkeypatch.setenv("RAY_ADDRESS", f"127.0.0.1:{closed_port()}")
    connect(ray, "local", 1)
    try:
        assert ray.cluster_resources()["CPU"] == 1
    finally:
        ray.shutdown()


def test_tasks_that_no_node_can_hold_are_refused_in_one_line(cluster, tmp_path):
    """A sweep of 2-CPU tasks on nodes of one CPU each waited forever for a node."""
    configs(tmp_path, "seed = [0]\n", cpus=2)
    run = cli("sweep", str(tmp_path / "sweep.toml"), "--ray", cluster, "--quiet", cwd=tmp_path)
    _, err = run.communicate(timeout=300)
    assert run.returncode == 2 and "no node has the 2 CPUs" in err and err.count("\n") == 1, err
