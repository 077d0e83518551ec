"""PolicyConfig: every hyper-parameter of the prompt-conditioned policy and its training.

Defaults follow the reference (REFERENCE.md, "Policy"): obs horizon 2, prediction horizon
16, action horizon 8, 100-frame prompt snapshots, DDPM with 60 steps and a
squaredcos_cap_v2 schedule, AdamW 1e-4 / 1e-6 with a 500-step warm-up and cosine decay,
EMA weights, batch 128. The ``paper`` preset keeps the reference's network sizes; ``small``
shrinks them to train in minutes on 2 CPU cores; ``tiny`` is for tests.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from training.policy.diffusion import SAMPLERS

MODES = ("xskill", "rhyme-ot", "rhyme-tcc", "oracle")


@dataclass(frozen=True)
class PolicyConfig:
    preset: str = "small"
    mode: str = "rhyme-ot"
    # --- shapes -------------------------------------------------------------------------
    obs_dim: int = 30
    action_dim: int = 9
    emb_dim: int = 256  # the encoder's embedding size (set from the encoder run)
    obs_horizon: int = 2
    pred_horizon: int = 16
    action_horizon: int = 8
    snapshot: int = 100  # prompt frames the alignment transformer reads (sorted random sample)
    # --- skill alignment transformer ------------------------------------------------------
    sat_width: int = 256
    sat_layers: int = 16
    sat_heads: int = 4
    sat_dropout: float = 0.0
    skill_weight: float = 1.0  # weight of the skill-prediction MSE beside the diffusion loss
    # --- diffusion head -------------------------------------------------------------------
    unet_dims: tuple[int, ...] = (256, 512, 1024)
    unet_kernel: int = 5
    unet_groups: int = 8
    timestep_dim: int = 256
    diffusion_steps: int = 60  # DDPM training steps
    inference_steps: int = 10  # network calls per action chunk (== diffusion_steps: the full chain)
    sampler: str = "ddpm"  # "ddpm" (ancestral over the respaced chain) or "ddim"; see diffusion.py
    # --- optimisation ---------------------------------------------------------------------
    batch_size: int = 128
    lr: float = 1e-4
    weight_decay: float = 1e-6
    warmup_steps: int = 500
    steps: int = 100_000
    ema_power: float = 0.75  # EMA decay 1 - (1 + step / 10) ** -power, capped at ema_max
    ema_max: float = 0.9999
    max_minutes: float = 0.0  # stop (and checkpoint) after this much training; 0 = no limit
    checkpoint_every: int = 1000
    keep_checkpoints: int = 5  # the evaluation averages over the last checkpoints
    log_every: int = 25
    seed: int = 0
    threads: int = 2
    # --- imagine-demo (rhyme modes) -------------------------------------------------------
    imagine_segments: int = 4
    imagine_frames: int = 30

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"unknown mode {self.mode!r}; modes are {list(MODES)}")
        if not 1 <= self.action_horizon <= self.pred_horizon:
            raise ValueError("action_horizon must be between 1 and pred_horizon")
        if not 1 <= self.inference_steps <= self.diffusion_steps:
            raise ValueError("inference_steps must be between 1 and diffusion_steps")
        if self.sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler {self.sampler!r}; samplers are {list(SAMPLERS)}")

    @property
    def metric(self) -> str | None:
        """The Imagine-Demo metric of a rhyme mode (None for the others)."""
        return self.mode.split("-", 1)[1] if self.mode.startswith("rhyme-") else None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PolicyConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ValueError(f"unknown policy config keys: {sorted(unknown)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    def replace(self, **changes: Any) -> PolicyConfig:
        return dataclasses.replace(self, **changes)


PRESETS: dict[str, PolicyConfig] = {
    # Tests: a few seconds of training on 2 cores.
    "tiny": PolicyConfig(
        preset="tiny",
        sat_width=32,
        sat_layers=1,
        sat_heads=2,
        unet_dims=(32, 64),
        timestep_dim=32,
        batch_size=32,
        warmup_steps=10,
        steps=60,
        checkpoint_every=30,
        log_every=10,
        keep_checkpoints=2,
        inference_steps=4,
        threads=1,  # tiny models are overhead-bound: a second thread only contends
    ),
    # CPU reproduction: minutes per policy on 2 cores (12 policies fit the 6-hour budget).
    # Smaller networks than the reference and a higher learning rate for the short schedule.
    "small": PolicyConfig(
        preset="small",
        sat_width=64,
        sat_layers=2,
        sat_heads=4,
        unet_dims=(32, 64, 128),
        timestep_dim=32,
        batch_size=64,
        lr=5e-4,
        warmup_steps=300,
        steps=3000,
        checkpoint_every=250,
        threads=1,  # small nets: one thread is within ~1.5x of two, and far better when the cores are shared
    ),
    # The reference's sizes (GPU welcome).
    "paper": PolicyConfig(
        preset="paper",
        checkpoint_every=5000,
        inference_steps=60,
        threads=0,
    ),
}


def preset(name: str, **overrides: Any) -> PolicyConfig:
    """A copy of preset ``name`` with the non-None ``overrides`` applied."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {list(PRESETS)}")
    return PRESETS[name].replace(**{k: v for k, v in overrides.items() if v is not None})
