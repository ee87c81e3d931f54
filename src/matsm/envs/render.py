"""Headless rendering of the two-robot scene: MP4 and GIF of an episode, a PNG strip.

MuJoCo renders offscreen through EGL (``MUJOCO_GL=egl``, which ``matsm.envs.two_robot``
sets unless the caller chose another backend before importing mujoco). Frames are the
scene at each recorded ``qpos``, seen from one of the MJCF's cameras ("view": oblique;
"top": straight down on the plane the arms move in).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from matsm.config import ConfigError
from matsm.envs.two_robot import mujoco  # imported there, after choosing the GL backend
from matsm.io import atomic_path

FPS = 50  # the env's 0.02 s per step: videos play in real time
FRAME = (240, 320)  # height, width
FRAME_BYTES = FRAME[0] * FRAME[1] * 3
# Software EGL (no GPU here) takes 110 ms a frame with these, 18 ms without them.
FLAGS_OFF = (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_SKYBOX)


def frames(model: mujoco.MjModel, qpos, camera: str = "view", height: int = FRAME[0],
           width: int = FRAME[1]) -> np.ndarray:
    """The scene at each row of qpos [T, nq], uint8 [T, height, width, 3].

    Args:
        model: the scene's MuJoCo model (``matsm.envs.two_robot.build_model``).
        qpos: the joint positions of each frame [T, nq].
        camera: the MJCF's camera: "view" (oblique) or "top" (straight down).
        height: the frames' height, pixels.
        width: the frames' width, pixels.

    Returns:
        The frames, uint8 [T, height, width, 3].

    Raises:
        ConfigError: when ``MUJOCO_GL``'s backend gives no OpenGL context.
    """
    data = mujoco.MjData(model)
    try:
        with warnings.catch_warnings():  # GLFW warns of each failed step first; the one line below says it
            warnings.simplefilter("ignore")
            renderer = mujoco.Renderer(model, height, width)
    except Exception as err:  # no OpenGL context for MUJOCO_GL's backend: MuJoCo's and PyOpenGL's many errors
        raise ConfigError(f"no OpenGL context with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} ({err}); without a "
                          "display use MUJOCO_GL=egl or osmesa") from None
    try:
        out = []
        for q in np.asarray(qpos):
            data.qpos[:] = q
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=camera)
            for flag in FLAGS_OFF:
                renderer.scene.flags[flag] = False
            out.append(renderer.render().copy())
    finally:
        renderer.close()
    return np.stack(out)


def write_video(images: np.ndarray, path: str | os.PathLike, fps: int = FPS) -> list[Path]:
    """``path`` as MP4 (H.264 through imageio-ffmpeg's bundled ffmpeg) and beside it a GIF
    at a quarter of the frame rate.

    Args:
        images: the frames, uint8 [T, H, W, 3].
        path: where; its suffix is replaced by .mp4 and .gif.
        fps: the MP4's frames per second (the GIF shows every fourth frame, as long each).

    Returns:
        The MP4's and the GIF's paths.
    """
    import imageio.v3 as iio

    mp4, gif = Path(path).with_suffix(".mp4"), Path(path).with_suffix(".gif")
    with atomic_path(mp4) as tmp, warnings.catch_warnings():
        warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)  # ffmpeg's fork is followed by exec at once
        iio.imwrite(tmp, images, extension=".mp4", fps=fps, codec="libx264", macro_block_size=16,
                    output_params=["-f", "mp4"])  # the temporary name has no .mp4 to tell ffmpeg
    with atomic_path(gif) as tmp:
        iio.imwrite(tmp, images[::4], extension=".gif", duration=4000 / fps, loop=0)
    return [mp4, gif]


def write_strip(images: np.ndarray, path: str | os.PathLike, shown: int = 6) -> Path:
    """``shown`` frames evenly spaced over the episode, side by side, as one PNG.

    Args:
        images: the frames, uint8 [T, H, W, 3].
        path: where; its suffix is replaced by .png.
        shown: how many frames (at most T).

    Returns:
        The PNG's path.
    """
    import imageio.v3 as iio

    picks = np.linspace(0, len(images) - 1, min(shown, len(images))).round().astype(int)
    path = Path(path).with_suffix(".png")
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, np.concatenate(list(images[picks]), axis=1), extension=".png")
    return path
