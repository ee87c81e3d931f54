"""One run of the main job on a tiny budget, shared by the tests that check its outputs."""

import os
import shutil
import tempfile
import tomllib
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")  # before any test module imports mujoco: headless rendering
# One JAX compilation cache for the session (set before jax is imported; the xdist workers and the
# tests' subprocesses inherit it): tests that compile the same functions, in-process and in a
# killed-and-resumed subprocess, compile them once. Fresh per session, so nothing stale is reused.
CACHE = os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", tempfile.mkdtemp(prefix="matsm-tests-jax-"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")
# XLA as users run it (MATSM_TESTS_XLA=defaults: its optimisations and default CPU emitters) for the
# tests marked ``defaults``: what holds bit for bit, or to a stated tolerance, where users run it (resume
# after a kill, chunk invariance, the host runner against the compiled one, fast decoding against its
# definition). tests/test_defaults.py runs them so, in a subprocess; every other session deselects them.
DEFAULTS = os.environ.get("MATSM_TESTS_XLA") == "defaults"
# Most tests spend their time compiling, not running: XLA's optimisations off halve them (a planner's
# episode and Table 1's cells: 2x faster). Tests marked ``optimized`` (long training) compile with them.
# XLA:CPU's fusion emitters take 40% of its compile time here (a tiny op: 54 -> 32 ms; the tests' demo
# 268 -> 245 s); the tests' programs are small and run briefly, so the older emitters serve them.
# They round some results differently (tests/golden.json is recorded with them).
# Appended once: the xdist workers and the tests' subprocesses inherit it.
LEGACY_EMITTERS = "--xla_cpu_use_fusion_emitters=false"
if not DEFAULTS:
    os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "true")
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
    config.addinivalue_line("markers", "defaults: run with XLA's defaults, as users run it (tests/test_defaults.py)")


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


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist (``--dist loadgroup``) every test of the shared main job runs on
    one worker, so that the session fixture runs once. The tests marked ``defaults`` run only
    with XLA's defaults."""
    for item in items:
        if "demo" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.xdist_group("demo"))
    if not DEFAULTS:
        away = [item for item in items if item.get_closest_marker("defaults")]
        if away:
            config.hook.pytest_deselected(items=away)
            items[:] = [item for item in items if not item.get_closest_marker("defaults")]


ALLOWED = tomllib.loads((Path(__file__).parent / "skips.toml").read_text())["allowed"]
SKIPPED: list[tuple[str, str]] = []  # (node id, reason), on the controller


def pytest_runtest_logreport(report):
    if report.skipped and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        SKIPPED.append((report.nodeid, reason.removeprefix("Skipped: ")))


def pytest_sessionfinish(session):
    """A skip that tests/skips.toml does not allow fails the session: without it, a missing test
    extra or a test that always skips would pass unseen."""
    if hasattr(session.config, "workerinput"):
        return
    unlisted = [(t, r) for t, r in SKIPPED
                if not any(t.startswith(a["test"]) and r.startswith(a["reason"]) for a in ALLOWED)]
    if unlisted:
        reporter = session.config.pluginmanager.get_plugin("terminalreporter")
        reporter.section("skips that tests/skips.toml does not allow (the test extras: scripts/setup.sh test)",
                         red=True)
        for t, r in unlisted:
            reporter.write_line(f"  {t}: {r}", red=True)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_unconfigure(config):
    """The controller (not an xdist worker) removes the session's compilation cache."""
    if not hasattr(config, "workerinput") and os.path.basename(CACHE).startswith("matsm-tests-jax-"):
        shutil.rmtree(CACHE, ignore_errors=True)
