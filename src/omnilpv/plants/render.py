"""Offscreen rendering of MuJoCo runs (EGL or OSMesa), as an animated GIF.
MuJoCo picks its OpenGL backend when it is first imported: :mod:`omnilpv.plants` asks for
EGL on a Linux machine without a display unless ``MUJOCO_GL`` says otherwise. Where no
offscreen context can be made, :func:`render_gif` says why in one line instead of failing.
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np
from mujoco.rendering.classic import gl_context as _gl_context

from ..io import atomic_write
from .mujoco_plant import MujocoPlant

__all__ = ["render_gif"]


def render_gif(
    plant: MujocoPlant,
    frames: list[np.ndarray],
    path: str | Path,
    *,
    fps: int = 10,
    width: int = 480,
    height: int = 360,
) -> tuple[Path | None, str]:
    """Render the recorded ``qpos`` frames with a camera that follows the chassis.

    Returns ``(path, "")`` on success, ``(None, reason)`` where no offscreen OpenGL exists.
    """
    if not frames:
        return None, "no frames were recorded"
    backend = str(getattr(_gl_context, "_MUJOCO_GL", "")).lower()
    headless = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if backend not in ("egl", "osmesa") and headless:
        # GLFW without a display may abort the process instead of raising: do not try
        return None, (
            f"MuJoCo was loaded with the {backend or 'glfw'} OpenGL backend and there is no display "
            "(set MUJOCO_GL=egl or osmesa before MuJoCo is first imported)"
        )
    try:
        renderer = mujoco.Renderer(plant.model, height, width)
    except Exception as exc:  # noqa: BLE001 - any backend failure means: no offscreen rendering here
        reason = " ".join(str(exc).split()) or type(exc).__name__
        return None, (
            f"no offscreen OpenGL context (MUJOCO_GL=egl or osmesa needs Debian's libegl1 or libosmesa6): {reason}"
        )
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    camera.trackbodyid = plant.chassis
    camera.distance, camera.elevation, camera.azimuth = 0.9, -40.0, 135.0
    images = []
    data = mujoco.MjData(plant.model)
    try:
        for qpos in frames:
            data.qpos[:] = qpos
            mujoco.mj_forward(plant.model, data)
            renderer.update_scene(data, camera=camera)
            images.append(renderer.render().copy())
    finally:
        renderer.close()
    from PIL import Image  # matplotlib's dependency

    pictures = [Image.fromarray(img) for img in images]

    def write(p: Path) -> None:
        pictures[0].save(p, format="GIF", save_all=True, append_images=pictures[1:], duration=int(1000 / fps), loop=0)

    return atomic_write(path, write), ""
