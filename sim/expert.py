"""Scripted robot expert: solves the 7 kitchen tasks through contact physics.

The expert only acts through the env's own 9-dim joint-position actions. Each task
is a short generator of end-effector targets (one per control step); a damped
least-squares IK (``sim.ik``) turns each target into arm joint angles, and feed-forward
velocity and gravity terms make the force-limited position servos track them.
Transits between objects run in joint space to the stand-off posture the IK finds from
the start posture, so every task is reached in the same arm configuration.

Articulated objects (doors, knobs, switches, the slide) are handled by one
primitive, :func:`ScriptedExpert._articulate`: once the hand touches or grasps the
object, the hand's pose is expressed in the object's moving frame and the joint is
driven *ahead* of its measured value along its own path, so the hand pulls, pushes
or turns it by contact. The kettle is grasped by its handle with the fingers.

Episodes vary by seed: waypoint jitter, speed (0.8-1.2x) and the env's start noise.
"""

from __future__ import annotations

from collections.abc import Generator, Sequence

import sim._gl  # noqa: F401  (MUJOCO_GL before the first import of mujoco)

# isort: split
import mujoco
import numpy as np

from sim.env import FRAME_SKIP, FrankaKitchenEnv
from sim.expert_tasks import MOTIONS
from sim.expert_types import (
    COUNTER_CLEAR_Z,
    GRIP_CLOSED,
    GRIP_OPEN,
    HINGE_BACK_OFF,
    HINGE_SIDESTEP,
    KETTLE_BACK_OFF,
    KNOB_PANEL_TOP,
    PAD_OFFSET,
    R_FORWARD,
    R_KETTLE,
    ChunkNoise,
    ExpertConfig,
    ExpertEpisode,
    Segment,
    Target,
    rot_axis,
    rot_z,
)
from sim.ik import N_ARM, ArmIK
from sim.tasks import TASKS, completed_tasks, is_complete, parse_tasks


class ScriptedExpert:
    """Drives a :class:`FrankaKitchenEnv` through a sequence of tasks."""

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

    # -- task scripts -------------------------------------------------------------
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

    def _knob(self, site: str, body: str, qadr: int) -> Generator[Target, None, None]:
        """Pinch the knob's bar with the hand on the knob's axis, then roll the wrist."""
        fwd = R_FORWARD[:, 2]
        grasp = self.site(site) - (PAD_OFFSET + 0.01) * fwd
        yield from self._approach(grasp, R_FORWARD, GRIP_OPEN, fwd)
        yield from self._grip(GRIP_CLOSED, steps=4)
        # Stop inside the success band (-0.88 +/- 0.3): an overshot knob fails too.
        yield from self._articulate(
            body,
            qadr,
            goal=-1.0,
            rate=0.12,
            lead=0.2,
            grip=GRIP_CLOSED,
            stop=-0.85,
            turn_hand=True,
        )
        yield from self._grip(GRIP_OPEN, steps=3)
        yield from self._retreat(fwd, GRIP_OPEN)

    def _push(
        self,
        site: str,
        offset: np.ndarray,
        body: str,
        qadr: int,
        goal: float,
        stop: float,
        rate: float,
        lead: float,
    ) -> Generator[Target, None, None]:
        """Closed fingers beside a lever or handle, then push it along its joint's path."""
        fwd = R_FORWARD[:, 2]
        start = self.site(site) + offset
        yield from self._approach(start, R_FORWARD, GRIP_CLOSED, fwd)
        yield from self._articulate(
            body,
            qadr,
            goal=goal,
            rate=rate,
            lead=lead,
            grip=GRIP_CLOSED,
            stop=stop,
        )
        yield from self._retreat(fwd, GRIP_CLOSED)

    def _door(
        self, site: str, body: str, qadr: int, goal: float, stop: float, yaw: float, rate: float, lead: float
    ) -> Generator[Target, None, None]:
        """Grasp a door's round handle and pull it along the door's arc."""
        rot = rot_z(yaw) @ R_FORWARD
        approach = rot[:, 2]
        grasp = self.site(site) - (PAD_OFFSET - 0.005) * approach
        yield from self._approach(grasp, rot, GRIP_OPEN, approach)
        yield from self._grip(GRIP_CLOSED, steps=4)
        yield from self._articulate(
            body,
            qadr,
            goal=goal,
            rate=rate,
            lead=lead,
            grip=GRIP_CLOSED,
            stop=stop,
        )
        yield from self._grip(GRIP_OPEN, steps=3)
        yield from self._retreat(self._cmd.rot[:, 2], GRIP_OPEN)

    def _kettle(self) -> Generator[Target, None, None]:
        """Grasp the handle from above, lift, carry it to the top-left burner, put it down."""
        up = np.array([0.0, 0.0, 1.0])
        approach = R_KETTLE[:, 2]
        # Finger pads straddle the handle (0.064 thick, 0.081 between open fingers).
        grasp = self.site("kettle_site") - 0.004 * approach
        yield from self._approach(grasp, R_KETTLE, GRIP_OPEN, approach, standoff=0.09)
        yield from self._grip(GRIP_CLOSED, steps=5)
        lift = 0.05 * up
        yield from self._move(self._cmd.pos + lift, R_KETTLE, GRIP_CLOSED, tol=0.02, max_wait=4)
        # The handle sits 0.259 above the kettle's origin; the goal is the top-left burner.
        goal = np.array([-0.23, 0.72, 1.62 + 0.259]) - 0.004 * approach + 0.02 * up  # drop from 2 cm
        yield from self._move(
            goal + 0.5 * lift, R_KETTLE, GRIP_CLOSED, speed=self.cfg.carry_speed, tol=0.03, max_wait=6
        )
        yield from self._move(goal, R_KETTLE, GRIP_CLOSED, tol=0.02, max_wait=4)
        yield from self._grip(GRIP_OPEN, steps=4)
        yield from self._retreat(approach, GRIP_OPEN)
        # Back toward the robot before anything rises: straight up from the burner, the arm
        # would brush the stove's knobs (a burner turned on earlier would be turned back).
        yield from self._move(self._cmd.pos + KETTLE_BACK_OFF, R_KETTLE, GRIP_OPEN, tol=0.04, max_wait=3)

    def _hinge_cabinet(self) -> Generator[Target, None, None]:
        """Open the right door to its stop, then leave by its free edge.

        The open door stands out toward the robot, its handle edge just left of where the
        hand lets go, and every other task but the slide cabinet lies further left: going
        straight there drags the edge shut. So: open it fully (the success band is
        1.45 +/- 0.3, the stop is 1.57), back off toward the robot, then sideways past the
        edge, and only then on to the next task. Coming from below the stove's knobs (after
        the kettle), rise straight up first: the joint-space transit would sweep the hand
        through the knob panel and turn a burner back."""
        here = self._cmd.pos
        if here[2] < KNOB_PANEL_TOP:  # straight up first: a joint-space path bulges into the knobs
            yield from self._move(
                np.array([here[0], here[1], KNOB_PANEL_TOP + 0.1]),
                self._cmd.rot,
                GRIP_OPEN,
                tol=0.04,
                max_wait=3,
            )
        yield from self._door(
            "hinge_site2", "hingerightdoor", 21, goal=1.57, stop=1.52, yaw=0.0, rate=0.04, lead=0.08
        )
        back = self._cmd.pos + np.array([0.0, -HINGE_BACK_OFF, 0.0])
        yield from self._move(back, self._cmd.rot, GRIP_OPEN, tol=0.04, max_wait=3)
        yield from self._move(
            back + np.array([-HINGE_SIDESTEP, 0.0, 0.0]), self._cmd.rot, GRIP_OPEN, tol=0.04, max_wait=3
        )

    def _script(self, task: str) -> Generator[Target, None, None]:
        """The task's motion (``sim.expert_tasks.MOTIONS``) on its joint (``sim.tasks``)."""
        if task not in MOTIONS:
            raise ValueError(f"unknown task {task!r}")
        motion = MOTIONS[task]
        if motion.primitive in ("knob", "push", "door"):  # articulated: driven through its joint
            return getattr(self, f"_{motion.primitive}")(qadr=TASKS[task].indices[0], **motion.params)
        return getattr(self, f"_{motion.primitive}")(**motion.params)

    # -- episodes -----------------------------------------------------------------
    def run(
        self,
        tasks: Sequence[str] | str,
        max_steps: int | None = None,
        on_step: callable | None = None,
        noise: ChunkNoise | None = None,
    ) -> ExpertEpisode:
        """Run the task sequence from the env's current state; returns the recorded episode.

        With ``noise`` the env executes ``action + noise(step)`` while the episode records the
        clean ``action`` (and the offset in ``ep.noise``)."""
        tasks = check_order(parse_tasks(tasks))
        ep = ExpertEpisode(tasks=list(tasks))
        pos, rot = self.ee_pose()
        self._cmd = Target(pos, R_FORWARD.copy(), GRIP_OPEN)
        step = 0
        obs = self.env.observation()
        for task in tasks:
            start = step
            # A slipped grasp is retried from the object's current state, as a person would.
            for _attempt in range(self.cfg.attempts):
                for i, target in enumerate(self._script(task)):
                    if i >= self.cfg.task_timeout * 2 or (max_steps is not None and step >= max_steps):
                        break
                    action = self.action_for(target)
                    executed = action
                    if noise is not None:
                        executed = np.clip(action + noise(step), self._ctrl_low, self._ctrl_high)
                    ep.observations.append(obs)
                    ep.actions.append(action)
                    ep.noise.append(executed - action)
                    obs, _, _, _, _ = self.env.step(executed)
                    step += 1
                    if on_step is not None:
                        on_step(self.env)
                if is_complete(self.data.qpos, task) or (max_steps is not None and step >= max_steps):
                    break
            ep.segments.append(Segment(task, start, step, is_complete(self.data.qpos, task)))
        ep.observations.append(obs)
        return ep


# (earlier, later): orders the expert refuses, and why. Every other order of distinct tasks
# is solved (docs/BENCHMARKS.md, "Scripted expert": every ordered pair, and 4-task orders).
BLOCKED_ORDERS: dict[tuple[str, str], str] = {
    ("hinge cabinet", "slide cabinet"): "the open hinge-cabinet door stands in front of the slide "
    "cabinet's handle",
}


def check_order(tasks: list[str]) -> list[str]:
    """``tasks`` if the expert can do them in this order; else a ValueError saying why."""
    for i, earlier in enumerate(tasks):
        for later in tasks[i + 1 :]:
            why = BLOCKED_ORDERS.get((earlier, later))
            if why:
                raise ValueError(
                    f"the scripted expert cannot do the {later} after the {earlier}: {why}; "
                    f"put the {later} first"
                )
    return tasks


def run_expert(
    tasks: Sequence[str] | str, seed: int, config: ExpertConfig | None = None, max_steps: int | None = None
) -> tuple[ExpertEpisode, list[str]]:
    """One seeded episode from the standard start; returns it and the tasks complete at its end."""
    env = FrankaKitchenEnv()
    env.reset(seed=seed)
    expert = ScriptedExpert(env, seed=seed, config=config)
    ep = expert.run(tasks, max_steps=max_steps)
    final = completed_tasks(env.data.qpos)
    env.close()
    return ep, final
