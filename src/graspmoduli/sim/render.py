"""Offscreen frames of a validation (where an OpenGL context can be made).

MuJoCo picks its OpenGL backend when it is imported, from ``MUJOCO_GL``; importing :mod:`graspmoduli`
sets ``MUJOCO_GL=egl`` when it is unset and there is no ``DISPLAY`` (headless machines). Without a working
backend :func:`render_keyframes` raises :class:`RenderUnavailableError`, and callers (the CLI) write
the displacement plot only.
"""

from __future__ import annotations

import mujoco
import numpy as np

from graspmoduli.errors import GraspModuliError
from graspmoduli.sim.scene import SimScene

__all__ = ["RenderUnavailableError", "render_keyframes"]


class RenderUnavailableError(GraspModuliError, RuntimeError):
    """No OpenGL context for offscreen rendering (set MUJOCO_GL=egl or osmesa)."""


def render_keyframes(scene: SimScene, keyframes: dict[str, np.ndarray], *, width: int = 320, height: int = 240,
                     distance: float = 0.45, azimuth: float | None = None, elevation: float | None = None
                     ) -> dict[str, np.ndarray]:
    """``{name: (height, width, 3) uint8}`` images of each saved state, camera aimed at the object.

    By default the camera looks along the palm's y axis in the first keyframe — across the approach
    direction and the thumb–finger opposition, so the fingers closing on the object are in view and the
    palm does not hide them; ``azimuth``/``elevation`` (degrees, MuJoCo's free camera) override it.

    Raises:
        RenderUnavailableError: no OpenGL context could be created.
    """
    m, d = scene.model, scene.data
    try:
        renderer = mujoco.Renderer(m, height, width)
    except Exception as exc:
        raise RenderUnavailableError(f"offscreen rendering unavailable ({type(exc).__name__}: {exc}); "
                                     "set MUJOCO_GL=egl or MUJOCO_GL=osmesa") from exc
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance = distance
    saved = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_INTEGRATION))
    mujoco.mj_getState(m, d, saved, mujoco.mjtState.mjSTATE_INTEGRATION)
    images = {}
    try:
        az, el = 135.0, -20.0
        if keyframes:  # look along the palm's y axis in the first keyframe, slightly downwards
            mujoco.mj_setState(m, d, next(iter(keyframes.values())), mujoco.mjtState.mjSTATE_INTEGRATION)
            mujoco.mj_forward(m, d)
            v = scene.palm_pose()[:3, 1]
            v = -v if v[2] > 0 else v
            az = float(np.degrees(np.arctan2(v[1], v[0])))
            el = float(np.clip(np.degrees(np.arcsin(np.clip(v[2], -1, 1))), -60.0, -10.0))
        cam.azimuth = az if azimuth is None else azimuth
        cam.elevation = el if elevation is None else elevation
        for name, st in keyframes.items():
            mujoco.mj_setState(m, d, st, mujoco.mjtState.mjSTATE_INTEGRATION)
            mujoco.mj_forward(m, d)
            cam.lookat[:] = d.xpos[scene.object_body]
            renderer.update_scene(d, camera=cam)
            images[name] = renderer.render().copy()
    finally:
        renderer.close()
        mujoco.mj_setState(m, d, saved, mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(m, d)
    return images
