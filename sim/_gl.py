"""Headless offscreen rendering by default: ``MUJOCO_GL=egl`` unless the caller chose.

MuJoCo picks its GL backend when it is first imported, so every ``sim`` module that imports
``mujoco`` imports this module first (``import sim._gl`` above ``import mujoco``). Importing
``sim`` itself sets nothing.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
