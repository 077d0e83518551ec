"""PolicyConfig: every hyper-parameter of the prompt-conditioned policy and its training.

Defaults follow the reference implementation (docs/REFERENCE_VALUES.md, "Policy"): obs horizon 2, prediction horizon
16, action horizon 8, 100-frame prompt snapshots, a diffusion head (DDPM with 60 steps and
a squaredcos_cap_v2 schedule), AdamW 1e-4 / 1e-6 with a 500-step warm-up and cosine decay,
EMA weights, batch 128. The ``paper`` preset keeps the reference's network sizes and head;
``small`` and ``tiny`` use the deterministic chunk head (``heads.py``: what two CPU cores
can train to the kitchen's precision in minutes) and smaller networks.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from rhyme_common.configs import Config
from rhyme_common.configs import preset as lookup_preset
from training.modes import MODES, metric_of
from training.policy.diffusion import SAMPLERS

HEADS = ("chunk", "diffusion")
HEAD_FEATURES = ("all", "robot")
ROBOT_DIMS = 9  # the first 9 observation dims are the robot's joints (D4RL layout)
# Checkpoints of this layout (standardised features, a head choice); older ones cannot load.
POLICY_FORMAT = 2


@dataclass(frozen=True)
class PolicyConfig(Config):
    what: ClassVar[str] = "policy config"

    preset: str = "small"
    mode: str = "rhyme-ot"
    head: str = "diffusion"  # "chunk" (deterministic L1 regression) or "diffusion" (the paper's)
    format: int = POLICY_FORMAT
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
    skill_weight: float = 1.0  # weight of the skill-prediction MSE beside the head's loss
    sat_batch_size: int = 0  # rows of a batch the transformer trains on (0: all of them)
    # Share of the robot-video prompts taken from *another* robot episode of the same
    # composition instead of the episode's own video (0: the reference's own-video prompts).
    peer_prompt_share: float = 0.0
    # --- the head's skill condition -------------------------------------------------------
    # The head trains on the robot's own z_t, but acts on the transformer's prediction. So a
    # share of its rows is conditioned on that (detached) prediction, and the true z_t of the
    # others is perturbed: z = normalize(z_t + skill_noise * N(0, I / D)).
    predicted_skill_share: float = 0.0
    skill_noise: float = 0.0
    # The skill at step t is the robot's embedding at t + skill_lookahead (clamped to the
    # episode): what the SAT predicts and the head reads (0: the paper's z_t). An embedding
    # covers frames t .. t + slide, which at the start of a motion shows the arm setting off,
    # not where it goes; a later window does (docs/BENCHMARKS.md, "Policy heads").
    skill_lookahead: int = 0
    # Clamp that look-ahead at the end of the current task segment: late in a task the skill
    # is the task's end, not the way to the next one (which differs between episodes, so
    # mid-contact states were trained on conflicting skills).
    lookahead_within_segment: bool = False
    noisy_episodes: bool = True  # train on the DART-noisy robot episodes too (docs/DATASETS.md)
    # Oversample the first segment of episodes whose first task is rare: each first task's
    # first-segment steps get at least start_balance x an even share of all first-segment
    # steps (common ones are never down-weighted; 0: uniform over steps). At the start every
    # episode is in the same state and only the skill tells the tasks apart, so a task that
    # rarely starts an episode is otherwise outvoted there (data.start_weights).
    start_balance: float = 0.0
    # What of the observation the head reads: "all" (robot and objects) or "robot" (the 9 robot
    # joints and their velocity only; the objects then reach it only through the skill z).
    head_features: str = "all"
    # --- chunk head -----------------------------------------------------------------------
    mlp_width: int = 512
    mlp_layers: int = 3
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
    # Share of the robot episodes whose imagined demo prompts the policy: those Imagine-Demo is
    # surest of (lowest largest-segment distance, prompts.confident_episodes); the others are
    # prompted by their own robot video only. 1: every episode, as the paper does.
    imagine_keep: float = 1.0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"unknown mode {self.mode!r}; modes are {list(MODES)}")
        if self.head not in HEADS:
            raise ValueError(f"unknown head {self.head!r}; heads are {list(HEADS)}")
        if self.head_features not in HEAD_FEATURES:
            raise ValueError(
                f"unknown head_features {self.head_features!r}; choose one of {list(HEAD_FEATURES)}"
            )
        if not 0.0 <= self.predicted_skill_share <= 1.0:
            raise ValueError(f"predicted_skill_share must be within [0, 1], got {self.predicted_skill_share}")
        if not 0.0 <= self.peer_prompt_share <= 1.0:
            raise ValueError(f"peer_prompt_share must be within [0, 1], got {self.peer_prompt_share}")
        if not 0.0 <= self.start_balance <= 1.0:
            raise ValueError(f"start_balance must be within [0, 1], got {self.start_balance}")
        if not 0.0 < self.imagine_keep <= 1.0:
            raise ValueError(f"imagine_keep must be within (0, 1], got {self.imagine_keep}")
        if self.skill_lookahead < 0:
            raise ValueError(f"skill_lookahead must be >= 0 steps, got {self.skill_lookahead}")
        if self.skill_noise < 0:
            raise ValueError(f"skill_noise must be >= 0, got {self.skill_noise}")
        if not 0 <= self.sat_batch_size <= self.batch_size:
            raise ValueError(f"sat_batch_size must be within [0, batch_size], got {self.sat_batch_size}")
        if self.predicted_rows > self.sat_rows:
            raise ValueError(
                f"predicted_skill_share {self.predicted_skill_share} of batch {self.batch_size} needs "
                f"{self.predicted_rows} predicted skills, but the transformer sees {self.sat_rows} rows"
            )
        if not 1 <= self.action_horizon <= self.pred_horizon:
            raise ValueError("action_horizon must be between 1 and pred_horizon")
        if not 1 <= self.inference_steps <= self.diffusion_steps:
            raise ValueError("inference_steps must be between 1 and diffusion_steps")
        if self.sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler {self.sampler!r}; samplers are {list(SAMPLERS)}")

    @property
    def sat_rows(self) -> int:
        """Rows of each batch the skill transformer sees (and predicts a skill for)."""
        return self.sat_batch_size or self.batch_size

    @property
    def predicted_rows(self) -> int:
        """Rows of each batch whose head condition is the transformer's (detached) prediction."""
        return int(round(self.predicted_skill_share * self.batch_size))

    @property
    def metric(self) -> str | None:
        """The Imagine-Demo metric of a rhyme mode (None for the others)."""
        return metric_of(self.mode)

    @classmethod
    def from_checkpoint(cls, data: dict[str, Any], where: str | Path) -> PolicyConfig:
        """The config saved in a checkpoint; a clear error for one of an older layout."""
        if data.get("format", 1) != POLICY_FORMAT:
            raise ValueError(
                f"{where} holds a policy of an older layout (format {data.get('format', 1)}, this code "
                f"reads {POLICY_FORMAT}: standardised features and a head choice); retrain it"
            )
        return cls.from_dict(data)


PRESETS: dict[str, PolicyConfig] = {
    # Tests: a few seconds of training on 2 cores.
    "tiny": PolicyConfig(
        preset="tiny",
        head="chunk",
        mlp_width=64,
        mlp_layers=2,
        sat_batch_size=16,
        predicted_skill_share=0.25,
        skill_noise=0.1,
        skill_lookahead=16,
        start_balance=1.0,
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
    # CPU reproduction: minutes per policy on 2 cores. The chunk head, a small transformer
    # that trains on an eighth of each batch, skills 16 steps ahead, and a higher learning rate
    # for the short schedule (each choice measured: docs/BENCHMARKS.md, "Policy heads").
    "small": PolicyConfig(
        preset="small",
        head="chunk",
        sat_width=64,
        sat_layers=2,
        sat_heads=4,
        sat_batch_size=32,
        predicted_skill_share=0.125,
        skill_noise=0.3,
        skill_lookahead=16,
        start_balance=1.0,
        unet_dims=(32, 64, 128),
        timestep_dim=32,
        batch_size=256,
        lr=1e-3,
        warmup_steps=300,
        steps=11000,
        max_minutes=28.0,
        checkpoint_every=500,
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

# The served demo (scripts/serve.sh's first run): the small policy for 2,400 steps, ~4 min at one
# thread (two were no faster) on the demo dataset (docs/BENCHMARKS.md, "The served demo").
PRESETS["demo"] = PRESETS["small"].replace(preset="demo", steps=2400, max_minutes=0.0, keep_checkpoints=2)


def preset(name: str, **overrides: Any) -> PolicyConfig:
    """A copy of preset ``name`` with the non-None ``overrides`` applied."""
    return lookup_preset(PRESETS, name, **overrides)
