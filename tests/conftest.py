"""One run of the main job on a tiny budget, shared by the tests that check its outputs."""

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")  # before any test module imports mujoco: headless rendering

DEMO = ["--episodes", "40", "--epochs", "2", "--held-out", "10", "--rollouts", "2", "--prey", "exploration",
        "--starts", "2"]


@pytest.fixture(scope="session")
def demo(tmp_path_factory):
    """The folder of ``matsm demo`` with DEMO's arguments (its exit status checked)."""
    from matsm.cli import main

    out = tmp_path_factory.mktemp("demo")
    assert main(["demo", "--out", str(out), *DEMO]) == 0
    return out


def pytest_collection_modifyitems(items):
    """Under pytest-xdist (``--dist loadgroup``) every test of the shared main job runs on
    one worker, so that the session fixture runs once."""
    for item in items:
        if "demo" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.xdist_group("demo"))
