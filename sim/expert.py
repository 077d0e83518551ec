"""Scripted robot expert: solves the 7 kitchen tasks through contact physics.

The expert only acts through the env's own 9-dim joint-position actions. Each task
is a short generator of end-effector targets (one per control step); a damped
least-squares IK (``sim.ik``) turns each target into arm joint angles, and feed-forward
velocity and gravity terms make the force-limited position servos track them.
Transits between objects run in joint space to the stand-off posture the IK finds from
the start posture, so every task is reached in the same arm configuration.

Articulated objects (doors, knobs, switches, the slide) are handled by one
primitive, ``ArmMotion._articulate`` (``sim.expert_motion``, with the servo model and
the moves): the hand pulls, pushes or turns the object by contact. The kettle is
grasped by its handle with the fingers. This module holds the task scripts over those
primitives (each task's parameters: ``sim.expert_tasks``) and the episode loop.

Episodes vary by seed: waypoint jitter, speed (0.8-1.2x) and the env's start noise.
"""

from __future__ import annotations

from collections.abc import Generator, Sequence

import numpy as np

from sim.env import FrankaKitchenEnv
from sim.expert_motion import ArmMotion
from sim.expert_tasks import MOTIONS
from sim.expert_types import (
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
    rot_z,
)
from sim.tasks import TASKS, completed_tasks, is_complete, parse_tasks


class ScriptedExpert(ArmMotion):
    """Drives a :class:`FrankaKitchenEnv` through a sequence of tasks (primitives: ``sim.expert_motion``)."""

    # -- task scripts -------------------------------------------------------------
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
