"""Damped least-squares inverse kinematics on the Franka's ``end_effector`` site.

For a target pose (position ``p*``, rotation ``R*``) the 6-vector error is
``e = [p* - p, log(R* R^T)]`` (orientation as an axis-angle in world frame) and
one DLS step is ``dq = J^T (J J^T + lambda^2 I)^{-1} W e`` over the 7 arm joints,
with ``J = [J_pos; J_rot]`` from ``mj_jacSite``. Iterating a few steps from the
previous solution converges to the pose; joint limits clip each step.
"""

from __future__ import annotations

import sim._gl  # noqa: F401  (MUJOCO_GL before the first import of mujoco)

# isort: split
import mujoco
import numpy as np

N_ARM = 7
SITE = "end_effector"


def rotation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Axis-angle vector (world frame) rotating ``current`` onto ``target`` (both 3x3)."""
    err = target @ current.T
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, err.flatten())
    vel = np.zeros(3)
    mujoco.mju_quat2Vel(vel, quat, 1.0)
    return vel


class ArmIK:
    """Solves the arm's joint angles for a site pose on a private scratch ``MjData``."""

    def __init__(self, model: mujoco.MjModel, damping: float = 0.05, rot_weight: float = 0.5) -> None:
        self.model = model
        self.scratch = mujoco.MjData(model)
        self.site_id = model.site(SITE).id
        self.damping = damping
        self.rot_weight = rot_weight
        self.low = model.jnt_range[:N_ARM, 0]
        self.high = model.jnt_range[:N_ARM, 1]
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))

    def site_pose(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.scratch.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.scratch)
        return self.scratch.site_xpos[self.site_id].copy(), self.scratch.site_xmat[self.site_id].reshape(
            3, 3
        ).copy()

    def solve(
        self,
        qpos: np.ndarray,
        target_pos: np.ndarray,
        target_rot: np.ndarray | None,
        iterations: int = 4,
        max_step: float = 0.2,
    ) -> np.ndarray:
        """Arm joints (7,) reaching the target from ``qpos`` (full 30-dim state, objects ignored)."""
        d = self.scratch
        d.qpos[:] = qpos
        q = d.qpos[:N_ARM]
        lam2 = self.damping**2
        for _ in range(iterations):
            mujoco.mj_kinematics(self.model, d)
            mujoco.mj_comPos(self.model, d)
            pos = d.site_xpos[self.site_id]
            err_p = target_pos - pos
            mujoco.mj_jacSite(self.model, d, self._jacp, self._jacr, self.site_id)
            if target_rot is None:
                jac, err = self._jacp[:, :N_ARM], err_p
            else:
                err_r = rotation_error(target_rot, d.site_xmat[self.site_id].reshape(3, 3))
                jac = np.vstack([self._jacp[:, :N_ARM], self.rot_weight * self._jacr[:, :N_ARM]])
                err = np.concatenate([err_p, self.rot_weight * err_r])
            dq = jac.T @ np.linalg.solve(jac @ jac.T + lam2 * np.eye(jac.shape[0]), err)
            norm = np.linalg.norm(dq)
            if norm > max_step:
                dq *= max_step / norm
            q[:] = np.clip(q + dq, self.low, self.high)
        return q.copy()
