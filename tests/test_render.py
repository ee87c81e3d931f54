"""Headless rendering of the two-robot scene: the frames show the scene's state."""

import numpy as np
import pytest

from matsm.envs.two_robot import TwoRobot, mujoco


def renders() -> bool:
    try:
        mujoco.Renderer(mujoco.MjModel.from_xml_string("<mujoco/>"), 8, 8).close()
        return True
    except Exception:  # no EGL (or other GL) on this machine
        return False


pytestmark = pytest.mark.skipif(not renders(), reason="no offscreen OpenGL here (MUJOCO_GL=egl)")


def green_centre(image):
    """Mean pixel column of the green cube in an RGB frame."""
    r, g, b = (image[..., i].astype(int) for i in range(3))
    cols = np.nonzero((g > 150) & (g - r > 60) & (g - b > 60))[1]
    return cols.mean()


def test_the_top_view_shows_the_object_where_it_is():
    from matsm.envs.render import frames

    env = TwoRobot(scenes=1, seed=0)
    q = env.qpos[0].copy()
    left, right = q.copy(), q.copy()
    left[env.object_adr] = -0.3
    right[env.object_adr] = 0.3
    images = frames(env.model, np.stack([left, right]), camera="top")
    assert images.shape == (2, 240, 320, 3) and images.dtype == np.uint8
    assert green_centre(images[0]) + 40 < green_centre(images[1])  # 0.6 m to the right is ~80 px here


def test_render_writes_the_episodes_frames(tmp_path, capsys):
    import imageio.v3 as iio

    from matsm.cli import main
    from matsm.envs.render import frames

    out = tmp_path / "ep.mp4"
    assert main(["render", "two_robot_coop", "--steps", "40", "--seed", "2", "--out", str(out)]) == 0
    video = iio.imread(out)
    assert video.shape == (41, 240, 320, 3), "the start and every step"
    assert np.abs(video[-1].astype(int) - video[0]).mean() > 0.5, "the arms moved"
    start = frames(TwoRobot(scenes=1, seed=2).model, TwoRobot(scenes=1, seed=2).qpos[:1].copy())[0]
    assert np.abs(video[0].astype(int) - start).mean() < 4, "the first frame is the start, up to compression"
    gif = iio.imread(out.with_suffix(".gif"))
    assert gif.shape[0] == 11 and gif.shape[1:3] == (240, 320)
    strip = iio.imread(out.with_suffix(".png"))
    assert strip.shape[:2] == (240, 6 * 320)
    assert main(["render", "two_robot_coop", "--steps", "42", "--out", str(out)]) == 2
    assert "multiple of the policy's 5-step holds" in capsys.readouterr().err
    folder = tmp_path / "videos"
    folder.mkdir()
    assert main(["render", "two_robot_coop", "--steps", "5", "--out", str(folder)]) == 0
    assert (folder / "two_robot_coop.mp4").exists() and not (tmp_path / "videos.mp4").exists()
