"""Encoder configuration: one dataclass, three presets (``tiny``, ``small``, ``paper``).

The reference implementation's values (docs/REFERENCE_VALUES.md) are the defaults; the CPU presets shrink only the
model width/depth, the batch and the step count, never the loss definitions. (``small`` also samples
frames as the reference does, ``sampling="spread"``, and decays its learning rate.)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from rhyme_common.configs import Config
from rhyme_common.configs import preset as lookup_preset

SWAV_BALANCE = ("embodiment", "batch")
TCN_SPACES = ("scores", "embedding")
SAMPLINGS = ("windows", "spread")
LR_SCHEDULES = ("constant", "cosine")
CROSS_LOSSES = ("nce", "ot")


@dataclass(frozen=True)
class EncoderConfig(Config):
    """Everything that defines an encoder run (model, losses, augmentation, optimisation)."""

    what: ClassVar[str] = "encoder config"

    preset: str = "small"
    # --- images and windows -------------------------------------------------------------
    resize: int = 64  # frames are resized to resize x resize ...
    crop: int = 56  # ... then randomly cropped (centre-cropped when embedding)
    slide: int = 8  # frame t is encoded from frames t and t + slide (window of slide + 1)
    # --- model --------------------------------------------------------------------------
    cnn_channels: tuple[int, int, int] = (32, 64, 64)
    # (kernel, stride) per conv: the reference's 8x8/4 -> 4x4/2 -> 3x3/1 leaves a 10x10 map of
    # its 112 px crops but only 3x3 of our 56 px ones, where a knob's turn is lost.
    cnn_kernels: tuple[tuple[int, int], ...] = ((8, 4), (4, 2), (3, 1))
    width: int = 128  # transformer width
    layers: int = 2
    heads: int = 4
    dim: int = 256  # output embedding size (L2-normalised)
    # Encoders trained apart (seeds seed .. seed + members - 1) whose embeddings are joined:
    # an output of members x dim (ensemble.py).
    members: int = 1
    # --- SwAV ---------------------------------------------------------------------------
    prototypes: int = 128
    swav_temperature: float = 0.1
    swav_epsilon: float = 0.03
    swav_iters: int = 3
    swav_weight: float = 0.5
    # "embodiment": one balanced (Sinkhorn-Knopp) assignment per embodiment, as the reference
    # does, so each embodiment must use every prototype; "batch": one over the mixed batch,
    # which lets the two embodiments take disjoint prototypes (measured: docs/BENCHMARKS.md).
    swav_balance: str = "embodiment"
    # SwAV's queue: this many earlier embeddings per embodiment join each balancing problem,
    # from step queue_start on (0 = no queue; a queue from step 0 collapsed a trial run).
    queue_size: int = 0
    queue_start: int = 500
    # --- time-contrastive ---------------------------------------------------------------
    tcn_pos_window: int = 4
    tcn_neg_window: int = 12
    tcn_negatives: int = 16
    tcn_temperature: float = 0.1
    tcn_weight: float = 1.0
    # "scores": the time-contrastive term on the prototype scores z C^T (the reference), which
    # keeps the temporal structure inside the prototypes' span where SwAV can act on it;
    # "embedding": on z itself.
    tcn_space: str = "scores"
    # --- optional task alignment (paired snippets; off when weight is 0) ----------------
    task_weight: float = 0.0
    # Share of the paired episodes the task loss may use (a fixed nested subset: the paper's
    # Q5 varies it; data.paired_subset).
    paired_share: float = 1.0
    task_pairs: int = 8  # paired snippets per step
    task_frames: int = 16  # frames per snippet (resampled)
    task_temperature: float = 0.1
    task_ot_reg: float = 0.05
    task_ot_iters: int = 20
    # --- optional embodiment-adversarial term (off when weight is 0) ---------------------
    # A critic MLP tells robot from demonstrator embeddings; the encoder gets its gradient
    # reversed (DANN), so z keeps what SwAV and TCN need but not which body made the frame.
    # Not in the reference: a CPU-scale remedy for the embodiments' separate clusters
    # (docs/BENCHMARKS.md, "Encoder"). Uses embodiment labels only, no pairs.
    adversary_weight: float = 0.0
    adversary_width: int = 128
    adversary_warmup: int = 500  # steps of DANN's ramp of the reversal weight from 0 to 1
    # --- optional cross-embodiment term (off when weight is 0) -------------------------
    # Each step, the entropic OT plan between the batch's robot and demonstrator windows
    # (cost 1 - cosine, held fixed). "ot": its transport cost as a loss, pulling every window
    # towards the other body's windows it is transported to (losses.cross_embodiment_ot_loss);
    # "nce": a contrast with those windows as soft positives and the window's own body's
    # other sequences among the negatives (scale-free; losses.cross_embodiment_nce_loss).
    # Not in the reference; unpaired (embodiment labels only). Ramped in linearly over
    # [cross_start, cross_start + cross_ramp). Neither mixed the bodies' neighbourhoods on
    # sphere-easy (docs/BENCHMARKS.md, "Terms inside training").
    cross_loss: str = "ot"
    cross_weight: float = 0.0
    cross_temperature: float = 0.1
    cross_reg: float = 0.05
    cross_start: int = 250
    cross_ramp: int = 250
    # --- augmentation -------------------------------------------------------------------
    # Not in the reference: whiten each embodiment's embeddings with its own mean and covariance
    # (training/encoder/whitening.py), fitted on the unpaired training videos after training
    # and applied wherever z is made; the shrinkage of its covariance towards a multiple of I.
    whiten: bool = False
    whiten_shrinkage: float = 0.03
    # Not in the reference: standardise the CNN's flattened map with each embodiment's own
    # statistics, in training and at inference (embodiment_norm.py, domain-specific batch norm).
    embodiment_norm: bool = False
    # ... and every convolution's output per channel as well (before its ReLU); needs embodiment_norm.
    embodiment_norm_convs: bool = False
    # Not in the reference: after whitening, rotate each demonstrator's cloud onto the robot's
    # by Wasserstein-Procrustes (training/encoder/procrustes.py), fitted on the same unpaired
    # videos; descriptors are means of ``align_window`` frames, ``align_descriptors`` of them
    # per embodiment (halved: fit / held-out score), ``align_restarts`` restarts. Needs whiten.
    align: bool = False
    align_window: int = 100
    align_descriptors: int = 6000
    align_restarts: int = 8  # sphere-medium draws: .795/.736/.612 with 8, .795/.617/.612 with 4
    jitter: tuple[float, float, float, float] = (0.4, 0.4, 0.1, 0.1)  # brightness, contrast, saturation, hue
    jitter_p: float = 0.8
    grayscale_p: float = 0.2
    blur_p: float = 0.2
    blur_sigma: tuple[float, float] = (0.5, 1.0)  # the reference's 1-2 px at 112 px, at our 56 px crops
    # Not in the reference: random solid rectangles over a sequence (augment.erase_rectangles),
    # for the occlusion by a large body (0 = off; raised the k-NN purity on sphere-easy).
    erase_p: float = 0.0
    erase_count: int = 2
    erase_scale: tuple[float, float] = (0.02, 0.08)
    # --- optimisation -------------------------------------------------------------------
    batch_episodes: int = 8  # sequences per step, half robot and half demonstrator
    frames_per_episode: int = 32  # anchor frames per sequence
    # "windows": each sequence is frames_per_episode consecutive frames (+ slide for the
    # partners); "spread": frames_per_episode sorted random frames over the whole video, each
    # with its t + slide partner (the reference's sampling; twice the images per anchor).
    sampling: str = "windows"
    # "sequence": one augmentation draw per sequence; "window": one per (anchor, partner)
    # window, as the reference does (spread sampling only).
    augment_per: str = "sequence"
    lr: float = 3e-4
    # "constant" (the reference) or "cosine": lr * (0.01 + 0.99 * (1 + cos(pi * step / steps)) / 2),
    # so the last checkpoints of a short run differ little from each other.
    lr_schedule: str = "constant"
    weight_decay: float = 1e-6
    steps: int = 3000
    max_minutes: float = 28.0  # stop (and checkpoint) once training has run this long; 0 = no limit
    checkpoint_every: int = 250
    probe_every: int = 250  # alignment diagnostics on a fixed probe (RUN/alignment.jsonl); 0 = never
    log_every: int = 10
    keep_checkpoints: int = 3
    seed: int = 0
    threads: int = 2

    def __post_init__(self) -> None:
        kernels = tuple(tuple(int(v) for v in k) for k in self.cnn_kernels)  # JSON gives lists
        object.__setattr__(self, "cnn_kernels", kernels)
        object.__setattr__(self, "erase_scale", tuple(float(v) for v in self.erase_scale))
        if self.swav_balance not in SWAV_BALANCE:
            raise ValueError(
                f"unknown swav_balance {self.swav_balance!r}; choose one of {list(SWAV_BALANCE)}"
            )
        if self.sampling not in SAMPLINGS:
            raise ValueError(f"unknown sampling {self.sampling!r}; choose one of {list(SAMPLINGS)}")
        if self.augment_per not in ("sequence", "window"):
            raise ValueError(f"unknown augment_per {self.augment_per!r}; choose sequence or window")
        if self.augment_per == "window" and self.sampling != "spread":
            raise ValueError("augment_per='window' needs sampling='spread' (windows share frames otherwise)")
        if not 0.0 <= self.paired_share <= 1.0:
            raise ValueError(f"paired_share must be within [0, 1], got {self.paired_share}")
        if not 0.0 < self.whiten_shrinkage < 1.0:
            raise ValueError(f"whiten_shrinkage must be within (0, 1), got {self.whiten_shrinkage}")
        if self.align and not self.whiten:
            raise ValueError("align rotates whitened embeddings: it needs whiten")
        if self.align_window < 1 or self.align_descriptors < 8 or self.align_restarts < 1:
            raise ValueError(
                f"align_window >= 1, align_descriptors >= 8 and align_restarts >= 1 required, got "
                f"{self.align_window}, {self.align_descriptors}, {self.align_restarts}"
            )
        if self.embodiment_norm_convs and not self.embodiment_norm:
            raise ValueError("embodiment_norm_convs adds to embodiment_norm: set embodiment_norm=true too")
        if self.task_weight > 0 and self.paired_share == 0:
            raise ValueError("task_weight > 0 needs paired data: paired_share is 0")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"unknown lr_schedule {self.lr_schedule!r}; choose one of {list(LR_SCHEDULES)}")
        if self.cross_weight < 0 or self.cross_reg <= 0 or self.cross_start < 0 or self.cross_ramp < 0:
            raise ValueError(
                f"cross_weight >= 0, cross_reg > 0, cross_start >= 0 and cross_ramp >= 0 required, got "
                f"{self.cross_weight}, {self.cross_reg}, {self.cross_start}, {self.cross_ramp}"
            )
        if (
            not 0.0 <= self.erase_p <= 1.0
            or self.erase_count < 1
            or not 0 < self.erase_scale[0] <= self.erase_scale[1] <= 1
        ):
            raise ValueError(
                f"erase_p in [0, 1], erase_count >= 1 and 0 < erase_scale[0] <= erase_scale[1] <= 1 required, got "
                f"{self.erase_p}, {self.erase_count}, {self.erase_scale}"
            )
        if self.cross_loss not in CROSS_LOSSES:
            raise ValueError(f"unknown cross_loss {self.cross_loss!r}; choose one of {list(CROSS_LOSSES)}")
        if self.adversary_weight < 0:
            raise ValueError(f"adversary_weight must be >= 0, got {self.adversary_weight}")
        if self.members < 1:
            raise ValueError(f"members must be >= 1, got {self.members}")
        if self.tcn_space not in TCN_SPACES:
            raise ValueError(f"unknown tcn_space {self.tcn_space!r}; choose one of {list(TCN_SPACES)}")

    def member(self, k: int, threads: int | None = None) -> EncoderConfig:
        """Member ``k`` of this ensemble config: one encoder, seed ``seed + k`` (ensemble.py)."""
        return self.replace(
            members=1, seed=self.seed + k, threads=self.threads if threads is None else threads
        )

    @property
    def output_dim(self) -> int:
        """The size of phi's embeddings: ``dim``, times ``members`` for an ensemble."""
        return self.dim * self.members


PRESETS: dict[str, EncoderConfig] = {
    # Seconds on 2 cores: a test-sized model and a handful of steps.
    "tiny": EncoderConfig(
        preset="tiny",
        width=32,
        layers=1,
        heads=2,
        prototypes=32,
        batch_episodes=4,
        frames_per_episode=28,
        steps=6,
        max_minutes=0.0,
        checkpoint_every=3,
        log_every=1,
        threads=1,
        whiten=True,
        align=True,  # on here so that the tests go through the rotation's whole path
        align_window=10,
        align_descriptors=200,
        align_restarts=2,
    ),
    # Fits 30 minutes per demonstrator on 2 CPU cores (64 px). The reference's sampling
    # (frames spread over whole videos, each window augmented on its own): its time-contrastive
    # negatives lie far apart in time, where only the object state, not the arm's pose,
    # tells frames apart; with a cosine-decayed rate, which keeps the last checkpoints together,
    # OT top-1 on sphere-easy went 0.26 -> 0.71 (docs/BENCHMARKS.md, "Encoder").
    # Its embeddings are the reference's, raw: per-embodiment whitening (sphere-easy / medium OT
    # top-1 0.71 / 0.51 -> 0.78 / 0.73 on the same encoders) is an addition of ours, so it lives
    # in views of the encoder for the rows that name it (``xskill+whiten``; views.py), and
    # ``--set whiten=true`` trains a whitening encoder. ``align`` (rotating each demonstrator's
    # whitened cloud onto the robot's) stays off: it took one sphere-easy encoder from 0.75 to
    # 0.93-0.95, but lowered a retrained sphere-easy seed 0 (0.84 -> 0.78) and sphere-medium
    # (0.74 -> 0.51) (docs/BENCHMARKS.md, "Rotating the demonstrator onto the robot").
    # ``embodiment_norm`` (each body's CNN features standardised with its own statistics, in
    # training too) is ours as well: whitened OT top-1 on sphere-medium 0.72 / 0.41 -> 0.81 / 0.80
    # and sphere-hard 0.36 / 0.45 -> 0.48 / 0.47 over two seeds (docs/BENCHMARKS.md, "Each body's
    # features standardised on their own"); it is part of the weights, so every row's encoder
    # has it.
    "small": EncoderConfig(
        preset="small", sampling="spread", augment_per="window", lr_schedule="cosine", embodiment_norm=True
    ),
    # The reference sizes (GPU welcome).
    "paper": EncoderConfig(
        preset="paper",
        resize=124,
        crop=112,
        width=256,
        layers=8,
        heads=4,
        batch_episodes=28,
        frames_per_episode=100,
        lr=1e-4,
        steps=20000,
        max_minutes=0.0,
        checkpoint_every=1000,
        log_every=50,
        threads=0,
    ),
}

# The served demo (scripts/serve.sh's first run): the small model and objective for 450 steps
# (~3.5 min on 2 cores) on the demo dataset (docs/BENCHMARKS.md, "The served demo").
PRESETS["demo"] = PRESETS["small"].replace(preset="demo", steps=450, checkpoint_every=150, max_minutes=0.0)


def preset(name: str, **overrides: Any) -> EncoderConfig:
    """A copy of preset ``name`` with the non-None ``overrides`` applied."""
    return lookup_preset(PRESETS, name, **overrides)


__all__ = ["EncoderConfig", "PRESETS", "preset"]
