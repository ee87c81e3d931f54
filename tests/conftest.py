"""One run of the main job on a tiny budget, shared by the tests that check its outputs."""

import os
import shutil
import tempfile

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")  # before any test module imports mujoco: headless rendering
# One JAX compilation cache for the session (set before jax is imported; the xdist workers and the
# tests' subprocesses inherit it): tests that compile the same functions, in-process and in a
# killed-and-resumed subprocess, compile them once. Fresh per session, so nothing stale is reused.
CACHE = os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", tempfile.mkdtemp(prefix="matsm-tests-jax-"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")
# Most tests spend their time compiling, not running: XLA's optimisations off halve them (a planner's
# episode and Table 1's cells: 2x faster). Tests marked ``optimized`` (long training) compile with them.
os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "true")
# XLA:CPU's fusion emitters take 40% of its compile time here (a tiny op: 54 -> 32 ms; the tests' demo
# 268 -> 245 s); the tests' programs are small and run briefly, so the older emitters serve them.
# They round some results differently (tests/golden.json is recorded with them); what holds bit for bit
# only with the default emitters is tested in a subprocess without them (test_data's chunking test).
# Appended once: the xdist workers and the tests' subprocesses inherit it.
LEGACY_EMITTERS = "--xla_cpu_use_fusion_emitters=false"
if LEGACY_EMITTERS not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = " ".join(filter(None, [os.environ.get("XLA_FLAGS"), LEGACY_EMITTERS]))

DEMO = ["--episodes", "40", "--epochs", "2", "--held-out", "10", "--rollouts", "2", "--prey", "exploration",
        "--starts", "2", "--restarts", "2", "--opponents", "2", "--iterations", "3"]


@pytest.fixture(scope="session")
def demo(tmp_path_factory):
    """The folder of ``matsm demo`` with DEMO's arguments (its exit status checked)."""
    from matsm.cli import main

    out = tmp_path_factory.mktemp("demo")
    assert main(["demo", "--out", str(out), *DEMO]) == 0
    return out


def pytest_configure(config):
    config.addinivalue_line("markers", "optimized: compile with XLA's optimisations (a test whose time is in "
                                       "running its programs, not compiling them)")


@pytest.fixture(autouse=True)
def xla_optimizations(request, monkeypatch):
    """XLA's optimisations on for a test marked ``optimized`` and the subprocesses it starts."""
    if request.node.get_closest_marker("optimized") is None:
        yield
        return
    import jax

    # The flag is not part of jit's cache key: without clearing, a program compiled here would serve
    # the worker's later tests (and one compiled before would serve this test), rounding differently
    # from the same program in a subprocess (seen: a killed-and-resumed run 1e-8 off its in-process twin).
    was = jax.config.read("jax_disable_most_optimizations")
    monkeypatch.setenv("JAX_DISABLE_MOST_OPTIMIZATIONS", "false")
    jax.config.update("jax_disable_most_optimizations", False)
    jax.clear_caches()
    yield
    jax.config.update("jax_disable_most_optimizations", was)
    jax.clear_caches()


def pytest_collection_modifyitems(items):
    """Under pytest-xdist (``--dist loadgroup``) every test of the shared main job runs on
    one worker, so that the session fixture runs once."""
    for item in items:
        if "demo" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.xdist_group("demo"))


def pytest_unconfigure(config):
    """The controller (not an xdist worker) removes the session's compilation cache."""
    if not hasattr(config, "workerinput") and os.path.basename(CACHE).startswith("matsm-tests-jax-"):
        shutil.rmtree(CACHE, ignore_errors=True)
