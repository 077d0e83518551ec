"""The simulated world: MuJoCo Franka Kitchen, its 7 tasks, the scripted expert, the
demonstrator embodiments and the dataset generator.

Importing ``sim`` registers ``rhyme/FrankaKitchen-v0`` with Gymnasium.
"""

import os

# Headless offscreen rendering: must be chosen before mujoco is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

from gymnasium.envs.registration import register, registry  # noqa: E402

ENV_ID = "rhyme/FrankaKitchen-v0"
MAX_EPISODE_STEPS = 280

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="sim.env:FrankaKitchenEnv", max_episode_steps=MAX_EPISODE_STEPS)
