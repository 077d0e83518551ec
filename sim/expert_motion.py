"""The arm's motion primitives the scripted expert's task scripts are written in.

``ArmMotion`` wraps a :class:`FrankaKitchenEnv`: IK targets become joint targets that the
force-limited position servos track (feed-forward velocity and gravity terms), moves in
Cartesian or joint space at speeds the servos sustain, gripping, and ``_articulate``, the
one primitive for every articulated object: once the hand touches or grasps it, the hand's
pose is expressed in the object's moving frame and the joint is driven ahead of its
measured value along its own path, so the hand pulls, pushes or turns it by contact.
Each primitive is a generator of per-step :class:`Target` s (``sim.expert_types``).
"""

from __future__ import annotations

from collections.abc import Generator

import sim._gl  # noqa: F401  (MUJOCO_GL before the first import of mujoco)

# isort: split
import mujoco
import numpy as np

from sim.env import FRAME_SKIP, FrankaKitchenEnv
from sim.expert_types import COUNTER_CLEAR_Z, ExpertConfig, Target, rot_axis
from sim.ik import N_ARM, ArmIK


class ArmMotion:
    """Servo-aware motion primitives on one env; ``ScriptedExpert`` builds task scripts on them."""

    def __init__(self, env: FrankaKitchenEnv, seed: int = 0, config: ExpertConfig | None = None) -> None:
        self.env = env
        self.model, self.data = env.model, env.data
        self.cfg = config or ExpertConfig()
        self.rng = np.random.default_rng(seed)
        self.speed_factor = float(self.rng.uniform(*self.cfg.speed_range))
        self.ik = ArmIK(self.model)
        self._kp = self.model.actuator_gainprm[:N_ARM, 0].copy()
        self._ctrl_low, self._ctrl_high = self.model.actuator_ctrlrange.T.copy()
        self._tau = self.model.dof_damping[:N_ARM] / self._kp  # servo time constants (s)
        self._dt = self.model.opt.timestep * FRAME_SKIP
        self._q_prev: np.ndarray | None = None
        self.home_q = self.data.qpos[:N_ARM].copy()  # the episode's start posture
        # Fastest joint speeds the servos sustain (force limit / damping), with a margin.
        force_limit = self.model.actuator_forcerange[:N_ARM, 1]
        self._qdot_max = 0.7 * force_limit / self.model.dof_damping[:N_ARM]
        self._scratch = mujoco.MjData(self.model)
        self._cmd: Target | None = None

    # -- low level -------------------------------------------------------------
    def site(self, name: str) -> np.ndarray:
        return self.data.site(name).xpos.copy()

    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        s = self.data.site("end_effector")
        return s.xpos.copy(), s.xmat.reshape(3, 3).copy()

    def action_for(self, target: Target) -> np.ndarray:
        """Joint targets that make the damped position servos track the IK solution.

        Each arm joint obeys ``damping * qdot ~= kp * (ctrl - q) - bias`` (inertia aside), so
        ``ctrl = q_des + (damping / kp) * qdot_des + bias / kp`` follows ``q_des`` without
        the lag and gravity sag a plain ``ctrl = q_des`` would have.
        """
        q_des = self.ik.solve(self.data.qpos, target.pos, target.rot) if target.q is None else target.q
        qdot_des = np.zeros(N_ARM) if self._q_prev is None else (q_des - self._q_prev) / self._dt
        self._q_prev = q_des
        q_arm = q_des + self._tau * qdot_des + self.data.qfrc_bias[:N_ARM] / self._kp
        # Record exactly what the env applies: targets inside the actuators' ranges.
        return np.clip(np.concatenate([q_arm, [target.grip, target.grip]]), self._ctrl_low, self._ctrl_high)

    def _jit(self, p: np.ndarray, scale: float = 1.0) -> np.ndarray:
        return p + self.rng.uniform(-1, 1, size=3) * self.cfg.jitter * scale

    # -- primitives (generators of Targets, one per control step) ---------------
    def _move(
        self,
        pos: np.ndarray,
        rot: np.ndarray,
        grip: float,
        tol: float | None = None,
        speed: float | None = None,
        max_wait: int | None = None,
    ) -> Generator[Target, None, None]:
        """Straight line in position, slerp-like in orientation, at bounded speed; then wait
        (at most ``max_wait`` steps) until the site is within ``tol`` of the end point."""
        assert self._cmd is not None
        tol = self.cfg.reach_tol if tol is None else tol
        step = (speed or self.cfg.speed) * self.speed_factor
        turn = self.cfg.turn_speed * self.speed_factor
        start_p, start_r = self._cmd.pos.copy(), self._cmd.rot.copy()
        dist = np.linalg.norm(pos - start_p)
        rel = rot @ start_r.T
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, rel.flatten())
        axis_angle = np.zeros(3)
        mujoco.mju_quat2Vel(axis_angle, quat, 1.0)
        angle = np.linalg.norm(axis_angle)
        # Joint-space duration too: the servos are force-limited to |qdot| <= force / damping,
        # so a pose change that needs a large joint motion is given the time it takes.
        q_goal = self.ik.solve(self.data.qpos, pos, rot, iterations=12)
        joint_steps = np.max(np.abs(q_goal - self.data.qpos[:N_ARM]) / (self._qdot_max * self._dt))
        n = max(1, int(np.ceil(max(dist / step, angle / turn, joint_steps / self.speed_factor))))
        for i in range(1, n + 1):
            a = i / n
            r = rot_axis(axis_angle / angle, a * angle) @ start_r if angle > 1e-9 else rot
            self._cmd = Target(start_p + a * (pos - start_p), r, grip)
            yield self._cmd
        yield from self._hold(pos, rot, grip, tol, self.cfg.max_wait if max_wait is None else max_wait)

    def _hold(
        self, pos: np.ndarray, rot: np.ndarray, grip: float, tol: float, max_wait: int
    ) -> Generator[Target, None, None]:
        """Keep commanding the pose until the site is within ``tol`` of it (at most ``max_wait`` steps)."""
        self._cmd = Target(pos.copy(), rot.copy(), grip)
        for _ in range(max_wait):
            if np.linalg.norm(self.ee_pose()[0] - pos) < tol:
                break
            yield self._cmd

    def _move_joints(
        self, pos: np.ndarray, rot: np.ndarray, grip: float, tol: float = 0.006, max_wait: int = 20
    ) -> Generator[Target, None, None]:
        """Transit to a pose linearly in joint space, as fast as the servos follow.

        The goal posture is the IK solution grown from the episode's start posture, so every
        task reaches its stand-off in the same arm configuration, whatever the task before
        it left the redundant arm's elbow doing."""
        here = self._cmd.pos
        if here[2] < COUNTER_CLEAR_Z:  # rise first, clear of the kettle and an open microwave door
            yield from self._move(
                np.array([here[0], here[1], COUNTER_CLEAR_Z + 0.1]), self._cmd.rot, grip, tol=0.04, max_wait=3
            )
        q0 = self.data.qpos[:N_ARM].copy()
        q_goal = self.data.qpos.copy()
        q_goal[:N_ARM] = self.home_q
        for _ in range(5):
            q_goal[:N_ARM] = self.ik.solve(q_goal, pos, rot, iterations=10)
        delta = q_goal[:N_ARM] - q0
        n = max(1, int(np.ceil(np.max(np.abs(delta) / (self._qdot_max * self._dt)) / self.speed_factor)))
        for i in range(1, n + 1):
            self._cmd = Target(pos.copy(), rot.copy(), grip, q=q0 + (i / n) * delta)
            yield self._cmd
        yield from self._hold(pos, rot, grip, tol, max_wait)

    def _grip(self, grip: float, steps: int = 5) -> Generator[Target, None, None]:
        assert self._cmd is not None
        self._cmd = Target(self._cmd.pos, self._cmd.rot, grip)
        for _ in range(steps):
            yield self._cmd

    def _body_pose_at(self, body: str, qadr: int, value: float) -> tuple[np.ndarray, np.ndarray]:
        d = self._scratch
        d.qpos[:] = self.data.qpos
        d.qpos[qadr] = value
        mujoco.mj_kinematics(self.model, d)
        b = self.model.body(body).id
        return d.xpos[b].copy(), d.xmat[b].reshape(3, 3).copy()

    def _articulate(
        self,
        body: str,
        qadr: int,
        goal: float,
        rate: float,
        lead: float,
        grip: float,
        stop: float,
        turn_hand: bool = False,
    ) -> Generator[Target, None, None]:
        """Drive joint ``qadr`` of ``body`` towards ``goal`` by moving the hand with the object's frame.

        The hand's current command, expressed in the body's frame, is carried along
        while the commanded joint value advances at ``rate`` per step, never more
        than ``lead`` ahead of the measured value (the hand pushes, it does not
        outrun the object). The hand turns with the object only with ``turn_hand``
        (a knob); round handles let the fingers pivot around them. It ends once the
        measured value is past ``stop`` (short of ``goal``: the push's momentum is spent
        inside the success band).
        """
        assert self._cmd is not None
        value0 = float(self.data.qpos[qadr])
        bp, br = self._body_pose_at(body, qadr, value0)
        rel_p = br.T @ (self._cmd.pos - bp)
        rel_r = br.T @ self._cmd.rot
        sign = np.sign(goal - value0)
        cmd_value = value0
        rate *= self.speed_factor
        for _ in range(self.cfg.task_timeout):
            if sign * (self.data.qpos[qadr] - stop) > 0:
                break
            measured = float(self.data.qpos[qadr])
            cmd_value = cmd_value + sign * rate
            cmd_value = measured + sign * min(abs(cmd_value - measured), lead)
            if sign * (cmd_value - goal) > 0:
                cmd_value = goal
            bp, br = self._body_pose_at(body, qadr, cmd_value)
            rot = br @ rel_r if turn_hand else self._cmd.rot
            self._cmd = Target(bp + br @ rel_p, rot, grip)
            yield self._cmd

    # -- approach and retreat ---------------------------------------------------------
    def _approach(
        self, grasp: np.ndarray, rot: np.ndarray, grip: float, direction: np.ndarray, standoff: float = 0.08
    ) -> Generator[Target, None, None]:
        """Fast to a jittered stand-off point behind ``grasp``, then slowly along ``direction`` onto it."""
        stand = self._jit(grasp - standoff * direction, 0.5)
        yield from self._move_joints(stand, rot, grip)
        yield from self._move(grasp, rot, grip, tol=0.006, speed=self.cfg.approach_speed)

    def _retreat(
        self, direction: np.ndarray, grip: float, dist: float = 0.1
    ) -> Generator[Target, None, None]:
        assert self._cmd is not None
        yield from self._move(self._cmd.pos - dist * direction, self._cmd.rot, grip, tol=0.04, max_wait=3)
