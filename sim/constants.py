"""The kitchen's domain facts, defined once (no MuJoCo, no torch): every other module imports them.

* Control: an action is held for ``FRAME_SKIP`` physics steps of ``PHYSICS_TIMESTEP``
  seconds, so the robot is commanded at ``CONTROL_HZ`` (12.5 Hz). Videos, uploads and
  embeddings all run at this rate, which is what lets a frame index mean a control step.
* Layout: observations are the D4RL ``qpos`` layout of ``N_QPOS`` (30) values, the robot's
  ``N_ROBOT_Q`` (9: 7 arm joints + 2 fingers) first; actions are ``N_ROBOT_Q`` absolute
  joint targets.
* Horizons: a policy is evaluated on a 4-task composition for ``EVAL_STEPS`` (400)
  control steps.
* Who demonstrates: the robot and three sphere embodiments of growing execution mismatch.
"""

from __future__ import annotations

PHYSICS_TIMESTEP = 0.002  # s, the model's <option timestep>
FRAME_SKIP = 40  # physics steps per control step
CONTROL_HZ = 1.0 / (FRAME_SKIP * PHYSICS_TIMESTEP)  # 12.5

N_ROBOT_Q = 9  # observation [0:9] and the action: 7 arm joints + 2 fingers
N_QPOS = 30  # the D4RL observation: robot [0:9], objects [9:30]
OBS_DIM, ACTION_DIM = N_QPOS, N_ROBOT_Q

EVAL_STEPS = 400  # control steps of a 4-task policy evaluation (and /act's default)

ROBOT = "robot"
SPHERE_DEMONSTRATORS = ("sphere-easy", "sphere-medium", "sphere-hard")  # growing execution mismatch
DEMONSTRATORS = (ROBOT, *SPHERE_DEMONSTRATORS)
