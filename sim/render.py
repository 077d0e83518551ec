"""Offscreen rendering of the kitchen: RGB or segmentation, robot shown or hidden.

Uses ``MUJOCO_GL=egl`` (set by ``sim/_gl.py`` before mujoco is imported) and turns off
shadows, reflections and the skybox: with the model's shadow map and MSAA also off
(see ``sim.assets``) this renders tens of frames/s on 2 CPU cores.
"""

from __future__ import annotations

import sim._gl  # noqa: F401  (MUJOCO_GL before the first import of mujoco)

# isort: split
import mujoco
import numpy as np

from sim.assets import DEFAULT_CAMERA, GROUP_AGENT, GROUP_ROBOT

_FAST_FLAGS_OFF = (
    mujoco.mjtRndFlag.mjRND_SHADOW,
    mujoco.mjtRndFlag.mjRND_REFLECTION,
    mujoco.mjtRndFlag.mjRND_SKYBOX,
)


def scene_option(show_robot: bool, show_agents: bool) -> mujoco.MjvOption:
    opt = mujoco.MjvOption()
    opt.geomgroup[GROUP_ROBOT] = int(show_robot)
    opt.geomgroup[GROUP_AGENT] = int(show_agents)
    return opt


class KitchenRenderer:
    """Wraps ``mujoco.Renderer`` with the fast settings and the embodiment switch."""

    def __init__(self, model: mujoco.MjModel, height: int = 64, width: int = 64) -> None:
        if height <= 0 or width <= 0:
            raise ValueError(f"image size must be positive, got {height}x{width}")
        self.height, self.width = height, width
        self._renderer = mujoco.Renderer(model, height=height, width=width)
        for flag in _FAST_FLAGS_OFF:
            self._renderer.scene.flags[flag] = 0
        self._segmenting = False

    def render(
        self,
        data: mujoco.MjData,
        camera: str = DEFAULT_CAMERA,
        show_robot: bool = True,
        show_agents: bool = False,
        segmentation: bool = False,
    ) -> np.ndarray:
        """RGB ``uint8 [H, W, 3]``, or with ``segmentation`` ``int32 [H, W, 2]`` (object id, object type)."""
        if segmentation != self._segmenting:
            if segmentation:
                self._renderer.enable_segmentation_rendering()
            else:
                self._renderer.disable_segmentation_rendering()
            self._segmenting = segmentation
        self._renderer.update_scene(data, camera=camera, scene_option=scene_option(show_robot, show_agents))
        return self._renderer.render().copy()

    def close(self) -> None:
        self._renderer.close()
