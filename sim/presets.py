"""Dataset presets: how much of each split to generate."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from rhyme_common.configs import Config, preset
from sim.constants import SPHERE_DEMONSTRATORS

# DART noise (sim.expert.ChunkNoise) on a share of the robot episodes. Measured with a chunk
# regressor on held-out compositions (docs/DATASETS.md): sigma 0.02 rad per 8-step chunk on
# ~40 % of the episodes is what closes most of the gap to the expert.
DART_SIGMA = 0.02
DART_CHUNK = 8
# Largest DART noise accepted (rad): the expert itself completes 4 tasks only 29 % of the
# time at 0.08, so more than this is no longer "slightly imprecise".
MAX_NOISE_SIGMA = 0.1


@dataclass(frozen=True)
class DatasetPreset(Config):
    what: ClassVar[str] = "dataset preset"

    name: str
    robot_episodes: int  # 4-task episodes
    play_clips: int  # per demonstrator
    eval_prompts: int  # per demonstrator
    image_size: int
    noisy_share: float = 0.0  # share of robot episodes executed with DART noise
    noise_sigma: float = DART_SIGMA  # rad, per arm joint, redrawn every noise_chunk steps
    noise_chunk: int = DART_CHUNK
    # More robot episodes, of 1-3 tasks from the standard start, the first task cycling through
    # all 7: a 4-task canonical episode only ever starts with one of the first four tasks.
    short_episodes: int = 0
    # Whose play clips, pairs and eval prompts to generate (the robot's eval prompts always).
    demonstrators: tuple[str, ...] = SPHERE_DEMONSTRATORS
    # Render each robot episode's sphere-easy pair (for OraclePairing and the encoder's
    # paired-frame diagnostics; nothing unpaired trains on it). It doubles a robot unit's cost.
    robot_pairs: bool = True

    def __post_init__(self) -> None:
        if not 0.0 <= self.noisy_share <= 1.0:
            raise ValueError(f"noisy share must be within [0, 1], got {self.noisy_share}")
        if not 0.0 < self.noise_sigma <= MAX_NOISE_SIGMA:
            raise ValueError(f"noise sigma must be within (0, {MAX_NOISE_SIGMA}] rad, got {self.noise_sigma}")
        if self.noise_chunk < 1:
            raise ValueError(f"noise chunk must be at least 1 step, got {self.noise_chunk}")
        if self.short_episodes < 0:
            raise ValueError(f"short episodes must be >= 0, got {self.short_episodes}")
        unknown = [d for d in self.demonstrators if d not in SPHERE_DEMONSTRATORS]
        if unknown or not self.demonstrators:
            raise ValueError(
                f"demonstrators must be some of {list(SPHERE_DEMONSTRATORS)}, got {list(self.demonstrators)}"
            )

    @property
    def noisy_episodes(self) -> int:
        """Noisy 4-task episodes (the short ones draw their own, at the same share)."""
        return int(round(self.noisy_share * self.robot_episodes))


PRESETS: dict[str, DatasetPreset] = {
    # tests and CI: minutes on 2 cores
    "tiny": DatasetPreset(
        "tiny", robot_episodes=3, play_clips=8, eval_prompts=2, image_size=64, noisy_share=1 / 3
    ),
    # CPU reproduction: 240 + 168 short robot episodes, ~30 min of play per demonstrator (12.5
    # frames/s). The robot data is what a CPU-sized policy learns the kitchen's contacts from;
    # 24 short episodes per first task (56 gave 8) are what made each task alone from the
    # standard start reliable for every seed (docs/BENCHMARKS.md, "Policy heads"). The play
    # data is what the paper keeps scarce.
    "small": DatasetPreset(
        "small",
        robot_episodes=240,
        play_clips=360,
        eval_prompts=24,  # 4 per default held-out composition
        image_size=64,
        noisy_share=0.4,
        short_episodes=168,
    ),
    # The served demo (scripts/serve.sh's first run): one demonstrator, no pairs, a few
    # minutes on 2 cores; enough for the policy to do the first tasks of a prompt.
    "demo": DatasetPreset(
        "demo",
        robot_episodes=40,
        play_clips=42,
        eval_prompts=6,  # one per default held-out composition
        image_size=64,
        noisy_share=0.4,
        short_episodes=14,
        demonstrators=("sphere-easy",),
        robot_pairs=False,
    ),
    # the paper's scale: 580 robot episodes, more than an hour of play per demonstrator
    "paper": DatasetPreset(
        "paper",
        robot_episodes=580,
        play_clips=800,
        eval_prompts=24,
        image_size=128,
        noisy_share=0.4,
        short_episodes=70,
    ),
}


def get_preset(name: str, **overrides: object) -> DatasetPreset:
    """A copy of preset ``name`` with the non-None ``overrides`` applied."""
    return preset(PRESETS, name, **overrides)
