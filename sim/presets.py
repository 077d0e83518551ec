"""Dataset presets: how much of each split to generate."""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class DatasetPreset:
    name: str
    robot_episodes: int
    play_clips: int  # per demonstrator
    eval_prompts: int  # per demonstrator
    image_size: int

    def to_dict(self) -> dict:
        return asdict(self)


PRESETS: dict[str, DatasetPreset] = {
    # tests and CI: minutes on 2 cores
    "tiny": DatasetPreset("tiny", robot_episodes=3, play_clips=8, eval_prompts=2, image_size=64),
    # CPU reproduction: ~120 robot episodes, ~30 min of play per demonstrator (12.5 frames/s)
    "small": DatasetPreset("small", robot_episodes=120, play_clips=360, eval_prompts=20, image_size=64),
    # the paper's scale: 580 robot episodes, more than an hour of play per demonstrator
    "paper": DatasetPreset("paper", robot_episodes=580, play_clips=800, eval_prompts=20, image_size=128),
}


def get_preset(name: str) -> DatasetPreset:
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; choose one of {list(PRESETS)}") from None
