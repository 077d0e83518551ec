"""Demonstrator embodiments: the same kitchen tasks, shown by spheres instead of the robot.

* ``robot`` - the Franka as it is (frames of the robot expert's episodes).
* ``sphere-easy`` - the robot hidden; one sphere at the gripper replays the robot's exact
  motion (same states, same object motion): a pure visual gap.
* ``sphere-medium`` - one sphere doing the tasks in its own style: other approach paths
  (arcs over the counter), 1-1.5x faster, and the kettle *lifted and carried* high
  where the robot slides it a few centimetres above the stove.
* ``sphere-hard`` - two spheres, like two hands, each doing one task of a pair at the
  same time.

The sphere demonstrators are kinematic: objects are animated, not simulated, but an
object moves only while a sphere is at its contact point and exactly as the sphere
drags it (the sphere's position is computed from the object's own kinematics at each
frame). A joint the kitchen couples to the dragged one (a knob raises its burner plate,
the switch moves the light) follows it through the model's own joint equality, as the
physics makes it follow under the robot. Every demonstration ends with its tasks complete
under the D4RL success test.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import sim._gl  # noqa: F401  (MUJOCO_GL before the first import of mujoco)

# isort: split
import mujoco
import numpy as np

from sim.assets import AGENT_RADIUS, HIDDEN_AGENT_POS
from sim.constants import DEMONSTRATORS, SPHERE_DEMONSTRATORS  # noqa: F401  (re-exported)
from sim.tasks import TASKS, is_complete

# Where a sphere starts: the gripper's position at the standard start (and, for the
# second hand of sphere-hard, mirrored to the robot's right).
SPHERE_HOME = (np.array([-0.44, 0.16, 2.05]), np.array([-0.12, 0.22, 2.05]))
KETTLE_GOAL = np.array([-0.23, 0.75, 1.62])


@dataclass(frozen=True)
class Contact:
    """Where a sphere touches an articulated object: a point fixed in a moving body."""

    body: str
    site: str
    qadr: int
    target: tuple[float, float]  # range of the final joint value, inside the success band
    offset: tuple[float, float, float]  # world offset of the sphere centre from the site at the start


# Sphere centre offsets put its surface against the side it pushes or pulls from.
R = AGENT_RADIUS
CONTACTS: dict[str, Contact] = {
    "bottom burner": Contact("knob 2", "knob2_site", 11, (-0.98, -0.8), (-0.02, -R, 0.045)),
    "top burner": Contact("knob 4", "knob4_site", 15, (-1.0, -0.82), (-0.02, -R, 0.045)),
    "light switch": Contact("lightswitchroot", "light_site", 17, (-0.7, -0.62), (R + 0.01, -0.01, 0.0)),
    "slide cabinet": Contact("slidelink", "slide_site", 19, (0.33, 0.42), (-R - 0.02, -0.01, 0.0)),
    "hinge cabinet": Contact("hingerightdoor", "hinge_site2", 21, (1.38, 1.52), (0.0, -R - 0.01, 0.0)),
    "microwave": Contact("microdoorroot", "microhandle_site", 22, (-0.85, -0.62), (0.012, -R - 0.01, 0.0)),
}


@dataclass
class DemoStyle:
    """How a sphere demonstrator moves. ``speed`` is metres per frame in free space."""

    # Calibrated so a task takes 1-1.5x less time than the robot expert's ~60-100 steps.
    speed: tuple[float, float] = (0.016, 0.024)
    manip_frames: tuple[int, int] = (20, 32)  # frames spent dragging an object
    arc_height: tuple[float, float] = (0.06, 0.16)  # lift of the travel arc
    kettle_lift: tuple[float, float] = (0.15, 0.22)  # carried high, not slid
    pause: tuple[int, int] = (2, 6)


@dataclass
class Demonstration:
    """A rendered-to-be demonstration: per frame the full 30-dim state and both spheres."""

    tasks: list[str]
    qpos: list[np.ndarray] = field(default_factory=list)
    agents: list[np.ndarray] = field(default_factory=list)  # [2, 3] per frame
    segments: list[tuple[str, int, int]] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.qpos)


class Coupling(NamedTuple):
    """A joint the kitchen drives from another: ``y - y0 = a0 + a1 (x - x0)`` (MuJoCo's joint
    equality, ``y`` the leader a sphere turns, ``x`` this follower), ``x`` kept in ``[lo, hi]``."""

    follower: int  # qpos address of x
    x0: float
    y0: float
    a0: float
    a1: float
    lo: float
    hi: float

    def value(self, y: float) -> float:
        """``x = x0 + (y - y0 - a0) / a1`` inside the follower's range, as its limit holds it."""
        return float(np.clip(self.x0 + (y - self.y0 - self.a0) / self.a1, self.lo, self.hi))


def joint_couplings(model: mujoco.MjModel) -> dict[int, list[Coupling]]:
    """The model's joint equalities as ``{leader qpos address: [Coupling, ...]}``.

    In the kitchen the leader is a burner knob or the light switch and the follower the burner
    plate or the light, with ``y0, x0`` from ``qpos0``. Only linear equalities exist there;
    any other is refused rather than guessed.
    """
    out: dict[int, list[Coupling]] = {}
    for e in range(model.neq):
        if model.eq_type[e] != mujoco.mjtEq.mjEQ_JOINT or model.eq_obj2id[e] < 0:
            continue
        a = model.eq_data[e, :5]
        if a[1] == 0 or np.any(a[2:] != 0):
            raise ValueError(f"joint equality {e} is not linear and invertible: polycoef {a.tolist()}")
        j1, j2 = int(model.eq_obj1id[e]), int(model.eq_obj2id[e])
        leader, follower = int(model.jnt_qposadr[j1]), int(model.jnt_qposadr[j2])
        lo, hi = model.jnt_range[j2] if model.jnt_limited[j2] else (-np.inf, np.inf)
        x0, y0 = float(model.qpos0[follower]), float(model.qpos0[leader])
        out.setdefault(leader, []).append(
            Coupling(follower, x0, y0, float(a[0]), float(a[1]), float(lo), float(hi))
        )
    return out


def follow(couplings: dict[int, list[Coupling]], qadr: int, value: float) -> dict[int, float]:
    """The joint values ``qadr`` set to ``value`` implies, itself included (``joint_couplings``)."""
    return {qadr: value} | {c.follower: c.value(value) for c in couplings.get(qadr, ())}


def _min_jerk(n: int) -> np.ndarray:
    """Smooth 0 -> 1 profile over ``n`` frames (excluding 0, including 1)."""
    s = np.arange(1, n + 1) / n
    return 10 * s**3 - 15 * s**4 + 6 * s**5


class SphereScripter:
    """Generates kinematic sphere demonstrations on a private copy of the kitchen state."""

    def __init__(self, model: mujoco.MjModel, rng: np.random.Generator, style: DemoStyle | None = None):
        self.model = model
        self.data = mujoco.MjData(model)
        self.rng = rng
        self.style = style or DemoStyle()
        self.couplings = joint_couplings(model)

    def _u(self, lo_hi: tuple[float, float]) -> float:
        return float(self.rng.uniform(*lo_hi))

    def _site(self, qpos: np.ndarray, site: str) -> np.ndarray:
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.site(site).xpos.copy()

    def _body_pose(self, qpos: np.ndarray, body: str) -> tuple[np.ndarray, np.ndarray]:
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        b = self.data.body(body)
        return b.xpos.copy(), b.xmat.reshape(3, 3).copy()

    # -- one task, one sphere: a list of (object values, sphere position) per frame ----------
    def _travel(self, start: np.ndarray, goal: np.ndarray) -> list[np.ndarray]:
        """An arc from ``start`` to ``goal``: up and over, then down onto the contact."""
        dist = float(np.linalg.norm(goal - start))
        n = max(4, int(np.ceil(dist / self._u(self.style.speed))))
        lift = self._u(self.style.arc_height)
        side = self.rng.uniform(-0.05, 0.05, size=3) * np.array([1.0, 0.5, 0.0])
        out = []
        for a in _min_jerk(n):
            bump = np.sin(np.pi * a)
            out.append(start + a * (goal - start) + bump * (np.array([0.0, -0.04, lift]) + side))
        return out

    def task_motion(
        self, task: str, qpos: np.ndarray, sphere: np.ndarray
    ) -> tuple[list[dict[int, float]], list[np.ndarray]]:
        """Frames for one task from the scene state ``qpos`` with the sphere at ``sphere``."""
        values: list[dict[int, float]] = []
        spheres: list[np.ndarray] = []
        if task == "kettle":
            return self._kettle_motion(qpos, sphere)
        c = CONTACTS[task]
        v0 = float(qpos[c.qadr])
        bp, br = self._body_pose(qpos, c.body)
        contact0 = self._site(qpos, c.site) + np.asarray(c.offset)
        local = br.T @ (contact0 - bp)  # contact point, fixed in the moving body
        for p in self._travel(sphere, contact0):
            values.append({})
            spheres.append(p)
        for _ in range(int(self.rng.integers(*self.style.pause))):
            values.append({})
            spheres.append(contact0)
        v1 = self._u(c.target)
        n = int(self.rng.integers(*self.style.manip_frames))
        q = qpos.copy()
        for a in _min_jerk(n):
            moved = follow(self.couplings, c.qadr, v0 + a * (v1 - v0))
            q[list(moved)] = list(moved.values())
            bp, br = self._body_pose(q, c.body)
            values.append(moved)
            spheres.append(bp + br @ local)
        # Let go: back off towards the room.
        last = spheres[-1]
        for a in _min_jerk(6):
            values.append({})
            spheres.append(last + a * np.array([0.0, -0.08, 0.03]))
        return values, spheres

    def _kettle_motion(
        self, qpos: np.ndarray, sphere: np.ndarray
    ) -> tuple[list[dict[int, float]], list[np.ndarray]]:
        values: list[dict[int, float]] = []
        spheres: list[np.ndarray] = []
        handle_top = self._site(qpos, "kettle_site") + np.array([0.0, 0.0, 0.032 + AGENT_RADIUS])
        for p in self._travel(sphere, handle_top):
            values.append({})
            spheres.append(p)
        start = qpos[23:26].copy()
        goal = KETTLE_GOAL + np.array([self.rng.uniform(-0.02, 0.02), self.rng.uniform(-0.03, 0.0), 0.0])
        quat0, quat1 = qpos[26:30].copy(), np.array(TASKS["kettle"].goal[3:])
        quat1 = quat1 / np.linalg.norm(quat1)
        lift = self._u(self.style.kettle_lift)
        offset = handle_top - start
        n = int(self.rng.integers(self.style.manip_frames[0] + 4, self.style.manip_frames[1] + 8))
        for a in _min_jerk(n):
            pos = start + a * (goal - start) + np.array([0.0, 0.0, lift * np.sin(np.pi * a)])
            quat = (1 - a) * quat0 + a * quat1  # nlerp: the two orientations are close
            quat /= np.linalg.norm(quat)
            values.append(
                {23 + i: float(pos[i]) for i in range(3)} | {26 + i: float(quat[i]) for i in range(4)}
            )
            spheres.append(pos + offset)
        last = spheres[-1]
        for a in _min_jerk(6):
            values.append({})
            spheres.append(last + a * np.array([0.0, -0.08, 0.06]))
        return values, spheres

    # -- whole demonstrations -----------------------------------------------------------------
    def demonstrate(self, steps: Sequence[Sequence[str]], qpos: np.ndarray) -> Demonstration:
        """Run ``steps`` in order; each step is one task (one sphere) or two tasks done at once
        (two spheres). Returns every frame's state and sphere positions."""
        tasks = [t for step in steps for t in step]
        demo = Demonstration(tasks=tasks)
        q = qpos.copy()
        spheres = [SPHERE_HOME[0].copy(), SPHERE_HOME[1].copy() if any(len(s) > 1 for s in steps) else None]
        demo.qpos.append(q.copy())
        demo.agents.append(self._agents(spheres))
        for step in steps:
            if not 1 <= len(step) <= 2:
                raise ValueError(f"a step has one or two tasks, got {list(step)}")
            order = self._assign(step, q, spheres)
            tracks = [(i, *self.task_motion(task, q, spheres[i])) for i, task in order]
            start = len(demo.qpos) - 1
            n = max(len(t[1]) for t in tracks)
            for f in range(n):
                for i, vals, sph in tracks:
                    k = min(f, len(vals) - 1)
                    if f < len(vals):
                        for idx, v in vals[k].items():
                            q[idx] = v
                    spheres[i] = sph[k]
                demo.qpos.append(q.copy())
                demo.agents.append(self._agents(spheres))
            for task in step:
                demo.segments.append((task, start, len(demo.qpos)))
        for task in tasks:
            if not is_complete(q, task):  # the scripts aim inside the success band
                raise RuntimeError(f"sphere demonstration left {task!r} incomplete")
        return demo

    def _assign(self, step: Sequence[str], q: np.ndarray, spheres: list) -> list[tuple[int, str]]:
        """Which sphere does which task: one task -> sphere 0; two -> the nearer sphere each."""
        if len(step) == 1:
            return [(0, step[0])]
        a, b = step
        pa, pb = (self._site(q, CONTACTS[t].site if t != "kettle" else "kettle_site") for t in step)
        straight = np.linalg.norm(spheres[0] - pa) + np.linalg.norm(spheres[1] - pb)
        crossed = np.linalg.norm(spheres[0] - pb) + np.linalg.norm(spheres[1] - pa)
        return [(0, a), (1, b)] if straight <= crossed else [(0, b), (1, a)]

    @staticmethod
    def _agents(spheres: list) -> np.ndarray:
        return np.stack([s if s is not None else HIDDEN_AGENT_POS for s in spheres])


def pair_steps(tasks: Sequence[str]) -> list[list[str]]:
    """Sphere-hard: a composition done two tasks at a time, in order (a lone last task alone)."""
    return [list(tasks[i : i + 2]) for i in range(0, len(tasks), 2)]


def single_steps(tasks: Sequence[str]) -> list[list[str]]:
    return [[t] for t in tasks]


def pad_center(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Point between the finger pads, where sphere-easy's sphere rides."""
    site = data.site("end_effector")
    return site.xpos + 0.02 * site.xmat.reshape(3, 3)[:, 2]
