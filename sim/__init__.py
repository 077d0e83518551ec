"""The simulated world: MuJoCo Franka Kitchen, its 7 tasks, the scripted expert, the
demonstrator embodiments and the dataset generator.

Importing ``sim`` registers ``rhyme/FrankaKitchen-v0`` with Gymnasium.
"""

import os

# Headless offscreen rendering: must be chosen before mujoco is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

from rhyme_gym import ENV_ID, MAX_EPISODE_STEPS, register_env  # noqa: E402

register_env()

__all__ = ["ENV_ID", "MAX_EPISODE_STEPS"]
