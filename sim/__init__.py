"""The simulated world: MuJoCo Franka Kitchen, its 7 tasks, the scripted expert, the
demonstrator embodiments and the dataset generator.

Importing ``sim`` loads no MuJoCo and sets nothing: the modules that import ``mujoco`` set
``MUJOCO_GL`` first (``sim/_gl.py``), and ``rhyme/FrankaKitchen-v0`` is registered when
Gymnasium loads (``rhyme_gym.pth``, see ``rhyme_gym.py``). The one exception keeps
``gym.make("sim:rhyme/FrankaKitchen-v0")`` working without that hook: when Gymnasium is
already loaded (as it is when it imports ``sim`` for that form), ``sim`` registers the id.
"""

import sys

from rhyme_gym import ENV_ID, MAX_EPISODE_STEPS, register_env

if "gymnasium" in sys.modules:
    register_env()

__all__ = ["ENV_ID", "MAX_EPISODE_STEPS"]
