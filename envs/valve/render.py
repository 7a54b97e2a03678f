"""Headless pictures of valve states with MuJoCo's own renderer (native mujoco.Renderer).

Knows the scene, not who moved it: a caller hands in recorded states (qpos, the valve's mocap
pose and the per-env handle placement) and gets RGB frames or a GIF back. MuJoCo picks its GL
backend from MUJOCO_GL when it is imported (netaif_jax.runtime.configure chooses EGL where
libEGL loads); this module raises RenderUnavailable with the reason when no GL context can be
made, so reports can skip pictures with a clear message instead of failing.
"""

from __future__ import annotations

import os
from typing import Optional, Sequence

import numpy as np


class RenderUnavailable(RuntimeError):
    """No OpenGL context (EGL / OSMesa / GLFW) could be created on this machine."""


def make_renderer(mj_model, width: int = 320, height: int = 240):
    """A mujoco.Renderer, or RenderUnavailable naming what failed and what to set.

    MUJOCO_GL must be set before mujoco is first imported (netaif_jax.runtime.configure sets
    egl where libEGL loads); set afterwards it has no effect, which the message says.
    """
    try:
        import mujoco
        return mujoco.Renderer(mj_model, height=height, width=width)
    except Exception as error:  # mujoco raises several types, depending on the backend
        raise RenderUnavailable(
            f"MuJoCo could not create a {os.environ.get('MUJOCO_GL')!r} GL context ({type(error).__name__}: "
            f"{error}); set MUJOCO_GL=egl (needs libEGL) or MUJOCO_GL=osmesa (needs libOSMesa) before "
            "mujoco is imported") from error


def valve_camera(mj_model, distance_m: float = 0.75, azimuth_deg: float = 140.0, elevation_deg: float = -30.0):
    """A free camera looking at the valve handle from above and in front of the arm."""
    import mujoco
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    base = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, "valve_base")
    camera.lookat[:] = mj_model.body_pos[base] * np.array([0.6, 0.6, 1.0]) + np.array([0.0, 0.0, 0.08])
    camera.distance, camera.azimuth, camera.elevation = distance_m, azimuth_deg, elevation_deg
    return camera


def render_states(mj_model, qpos: np.ndarray, mocap_pos: Optional[np.ndarray] = None,
                  mocap_quat: Optional[np.ndarray] = None, geom_pos: Optional[np.ndarray] = None,
                  width: int = 320, height: int = 240, captions: Optional[Sequence[str]] = None) -> list:
    """RGB frames [height, width, 3] uint8 of recorded states of one env.

    qpos [T, nq]; mocap_pos [T, nmocap, 3] and mocap_quat [T, nmocap, 4] (valve motion);
    geom_pos [ngeom, 3]: that env's geom placement (randomization parks the inactive handles).
    captions: one text per frame, drawn in the top-left corner.
    """
    import copy
    import mujoco
    model = mj_model
    if geom_pos is not None:   # a copy: the caller's model keeps its own placement
        model = copy.deepcopy(model)
        model.geom_pos[:] = geom_pos
    data = mujoco.MjData(model)
    renderer = make_renderer(model, width, height)
    camera = valve_camera(model)
    frames = []
    try:
        for t in range(qpos.shape[0]):
            data.qpos[:] = qpos[t]
            if mocap_pos is not None:
                data.mocap_pos[:] = mocap_pos[t]
            if mocap_quat is not None:
                data.mocap_quat[:] = mocap_quat[t]
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera)
            frame = renderer.render().copy()
            frames.append(_caption(frame, captions[t]) if captions else frame)
    finally:
        renderer.close()
    return frames


def _caption(frame: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw
    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    draw.rectangle((0, 0, 8 + 6 * len(text), 14), fill=(0, 0, 0))
    draw.text((4, 2), text, fill=(255, 255, 255))
    return np.asarray(image)


def save_gif(frames: Sequence[np.ndarray], path: str, fps: float = 10.0) -> str:
    """Writes frames as a looping GIF (Pillow); returns the path."""
    from PIL import Image
    images = [Image.fromarray(np.asarray(f)) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0,
                   optimize=True)
    return path
