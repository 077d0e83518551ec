"""Gymnasium environment for the Franka Kitchen, built on MuJoCo directly.

* action: 9 absolute joint-position targets (7 arm joints + 2 fingers), clipped to
  the actuators' ranges, held for 40 physics substeps of 2 ms (12.5 Hz control);
* observation: the D4RL 30-dim ``qpos`` layout (``[0:9]`` robot, ``[9:30]`` objects),
  optionally followed by the 29 velocities;
* ``info["completed_tasks"]``: every task whose D4RL success test holds now;
* reward: the number of the episode's target ``tasks`` newly completed this step;
  ``terminated`` once all of them are complete.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import sim._gl  # noqa: F401  (MUJOCO_GL before the first import of mujoco)

# isort: split
import gymnasium as gym
import mujoco
import numpy as np

from sim.assets import AGENT_NAMES, DEFAULT_CAMERA, HIDDEN_AGENT_POS, shared_model
from sim.constants import CONTROL_HZ, FRAME_SKIP, N_QPOS, N_ROBOT_Q
from sim.tasks import TASK_NAMES, completed_tasks, parse_tasks

# Standard start: the model's keyframe 0.
START_KEYFRAME = 0
# Seeded start noise (uniform half-widths): robot joints (rad / m for fingers), objects.
ROBOT_INIT_NOISE = 0.02
OBJECT_INIT_NOISE = 0.002
# Physics steps run at reset with the arm held, so the kettle (slightly sunk into the
# stove in the keyframe) settles before the first observation.
SETTLE_STEPS = 100


class FrankaKitchenEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}

    def __init__(
        self,
        tasks: Sequence[str] | str | None = None,
        render_mode: str | None = None,
        width: int = 64,
        height: int = 64,
        camera: str = DEFAULT_CAMERA,
        include_velocities: bool = False,
        init_noise: bool = True,
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.tasks: list[str] = parse_tasks(tasks) if tasks else []
        self.render_mode = render_mode
        self.width, self.height, self.camera = width, height, camera
        self.include_velocities = include_velocities
        self.init_noise = init_noise

        self.model = shared_model()  # read-only, one per process; the state lives in self.data
        self.data = mujoco.MjData(self.model)
        if camera not in [self.model.camera(i).name for i in range(self.model.ncam)]:
            raise ValueError(f"unknown camera {camera!r}")
        self._ctrl_low = self.model.actuator_ctrlrange[:, 0].copy()
        self._ctrl_high = self.model.actuator_ctrlrange[:, 1].copy()
        self._renderer = None
        self._done_tasks: set[str] = set()

        obs_dim = N_QPOS + (self.model.nv if include_velocities else 0)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float64)
        self.action_space = gym.spaces.Box(self._ctrl_low, self._ctrl_high, dtype=np.float64)

    # -- state -----------------------------------------------------------------
    def observation(self) -> np.ndarray:
        q = self.data.qpos.copy()
        return np.concatenate([q, self.data.qvel]) if self.include_velocities else q

    def _info(self) -> dict[str, Any]:
        return {"completed_tasks": completed_tasks(self.data.qpos, TASK_NAMES)}

    @property
    def qpos(self) -> np.ndarray:
        return self.data.qpos.copy()

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray | None = None) -> None:
        self.data.qpos[:] = qpos
        self.data.qvel[:] = 0.0 if qvel is None else qvel
        self.data.ctrl[:] = np.clip(qpos[:N_ROBOT_Q], self._ctrl_low, self._ctrl_high)
        mujoco.mj_forward(self.model, self.data)

    def settle(self, steps: int = SETTLE_STEPS) -> None:
        """Let the scene come to rest with the arm held where it is (objects drop into contact)."""
        self.data.ctrl[:] = np.clip(self.data.qpos[:N_ROBOT_Q], self._ctrl_low, self._ctrl_high)
        mujoco.mj_step(self.model, self.data, nstep=steps)
        self.data.qvel[:] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        mujoco.mj_resetDataKeyframe(self.model, self.data, START_KEYFRAME)
        qpos = self.data.qpos.copy()
        if self.init_noise:
            rng = self.np_random
            qpos[:7] += rng.uniform(-ROBOT_INIT_NOISE, ROBOT_INIT_NOISE, size=7)
            qpos[9:23] += rng.uniform(-OBJECT_INIT_NOISE, OBJECT_INIT_NOISE, size=14)
            qpos[23:25] += rng.uniform(-OBJECT_INIT_NOISE, OBJECT_INIT_NOISE, size=2)  # kettle x, y
            # Joints 0..21 have one dof each, their qpos index equals the joint index.
            qpos[:22] = np.clip(qpos[:22], self.model.jnt_range[:22, 0], self.model.jnt_range[:22, 1])
        for name in AGENT_NAMES:
            self.data.mocap_pos[self.model.body(name).mocapid[0]] = HIDDEN_AGENT_POS
        self.set_state(qpos)
        self.settle()
        self._done_tasks = set(completed_tasks(self.data.qpos, self.tasks))
        return self.observation(), self._info()

    def step(self, action: np.ndarray):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (N_ROBOT_Q,):
            raise ValueError(f"action must have shape (9,), got {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError("action contains NaN or Inf")
        self.data.ctrl[:] = np.clip(action, self._ctrl_low, self._ctrl_high)
        mujoco.mj_step(self.model, self.data, nstep=FRAME_SKIP)
        info = self._info()
        now = set(info["completed_tasks"]) & set(self.tasks)
        reward = float(len(now - self._done_tasks))
        self._done_tasks |= now
        terminated = bool(self.tasks) and self._done_tasks >= set(self.tasks)
        return self.observation(), reward, terminated, False, info

    # -- rendering -------------------------------------------------------------
    def render(self, camera: str | None = None, show_robot: bool = True, show_agents: bool = False):
        if self._renderer is None:
            from sim.render import KitchenRenderer

            self._renderer = KitchenRenderer(self.model, self.height, self.width)
        return self._renderer.render(self.data, camera or self.camera, show_robot, show_agents)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
