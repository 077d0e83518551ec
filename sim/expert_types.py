"""What the scripted expert works with: hand targets, its settings, the episodes it records,
DART execution noise, and the hand orientations and clearances of the kitchen."""

from __future__ import annotations

from dataclasses import dataclass, field

import sim._gl  # noqa: F401  (MUJOCO_GL before the first import of mujoco)

# isort: split
import mujoco
import numpy as np

from sim.ik import N_ARM
from sim.presets import MAX_NOISE_SIGMA

GRIP_OPEN = 0.04
GRIP_CLOSED = 0.0
# Below this height (m) a transit first rises: the kettle and the stove sit under it.
COUNTER_CLEAR_Z = 1.95
KNOB_PANEL_TOP = 2.35  # m: the stove's knobs are below this
KETTLE_BACK_OFF = np.array([0.0, -0.15, 0.0])  # m after putting the kettle down
HINGE_BACK_OFF = 0.12  # m toward the robot after the hinge door (past its handle edge)
HINGE_SIDESTEP = 0.2  # m to -x, clear of the open door's edge
# Grasp point: the finger pads' centre lies this far in front of the end_effector site.
PAD_OFFSET = 0.02


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_axis(axis: np.ndarray, angle: float) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.asarray(axis, dtype=float), angle)
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)


# The hand pointing forward (+y, into the kitchen), fingers closing along world x:
# the pose of the standard start. Columns are the site's x, y, z axes in world.
R_FORWARD = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
# For the kettle: the hand pointing down and tilted 35 degrees forward (about world x),
# fingers closing across the handle, which runs along x. The tilt keeps the wrist back,
# inside the arm's reach over the far burner.
_R_DOWN = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
R_KETTLE = rot_axis(np.array([1.0, 0.0, 0.0]), np.deg2rad(35.0)) @ _R_DOWN


@dataclass
class Target:
    pos: np.ndarray
    rot: np.ndarray
    grip: float
    q: np.ndarray | None = None  # explicit arm joints (joint-space moves); else solved by IK


@dataclass
class ExpertConfig:
    speed: float = 0.045  # m per control step (0.56 m/s) in free space, before the per-episode factor
    approach_speed: float = 0.015  # m per step for the last few cm onto a handle
    carry_speed: float = 0.02  # m per step while holding the kettle
    turn_speed: float = 0.18  # rad per control step for the hand's orientation
    speed_range: tuple[float, float] = (0.8, 1.2)
    jitter: float = 0.008  # m, uniform half-width on approach waypoints
    reach_tol: float = 0.015  # m: a waypoint is reached when the site is this close
    max_wait: int = 12  # steps to wait at a waypoint for the arm to catch up
    task_timeout: int = 110  # steps before a task's script is abandoned
    attempts: int = 2  # tries per task (a retry starts over from the current state)


@dataclass
class Segment:
    task: str
    start: int
    end: int
    success: bool


@dataclass
class ExpertEpisode:
    tasks: list[str]
    observations: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)  # the expert's clean commands
    segments: list[Segment] = field(default_factory=list)
    noise: list[np.ndarray] = field(default_factory=list)  # executed = actions + noise (DART)

    @property
    def success(self) -> bool:
        return bool(self.segments) and all(s.success for s in self.segments)


class ChunkNoise:
    """DART-style execution noise: a Gaussian offset on the arm joints, redrawn every ``chunk`` steps.

    The expert still *records* its clean command; the env executes ``command + offset``, so
    the episode visits the states a slightly imprecise policy would reach, labelled with the
    expert's correction from there (Laskey et al., 2017). The offset is held for ``chunk``
    steps because a chunked policy errs coherently over the actions it executes per call.
    Fingers are left clean: a grip offset opens or closes them, not a precision error.
    """

    def __init__(self, sigma: float, chunk: int = 8, seed: int = 0) -> None:
        if not 0.0 <= sigma <= MAX_NOISE_SIGMA:
            raise ValueError(f"noise sigma must be within [0, {MAX_NOISE_SIGMA}] rad, got {sigma}")
        if chunk < 1:
            raise ValueError(f"noise chunk must be at least 1 step, got {chunk}")
        self.sigma, self.chunk = float(sigma), int(chunk)
        self.rng = np.random.default_rng(seed)
        self._offset = np.zeros(N_ARM + 2)

    def __call__(self, step: int) -> np.ndarray:
        """The offset (9,) to add to the action executed at ``step``."""
        if step % self.chunk == 0:
            self._offset = np.zeros(N_ARM + 2)
            self._offset[:N_ARM] = self.rng.normal(0.0, self.sigma, size=N_ARM)
        return self._offset.copy()
