"""The vision encoder phi.

For frame ``t`` of a video ``x_0 .. x_{T-1}`` the embedding is

    z_t = normalise(W h_cls),   h = Transformer([cls, e(x_t) + p_0, e(x_{t+s}) + p_1])

where ``s = slide`` (8), ``t + s`` is clamped to ``T - 1`` near the end of the video, ``e`` is a
small per-frame CNN (conv 8x8/4 -> 4x4/2 -> 3x3/1, ReLU, then a linear map to the transformer
width), ``p_0, p_1`` are learned position embeddings and ``W`` projects the class token to
``dim`` (256). The window's first and last frame are the only images the transformer sees.

SwAV prototypes live on the module too (``prototypes``, ``[K, dim]``), renormalised to unit
rows after every optimiser step (``normalise_prototypes``).

``EncoderEnsemble`` is ``members`` such encoders trained apart (``ensemble.py``) behind the
same interface: ``z = [z^1, ..., z^K] / sqrt(K)``.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from training.encoder.config import EncoderConfig
from training.encoder.embodiment_norm import EmbodimentNorm
from training.runs import CHECKPOINTS, latest_checkpoint, read_checkpoint

# ImageNet-style channel statistics are meaningless here; frames are scaled to [-1, 1].
REFERENCE_KERNELS = ((8, 4), (4, 2), (3, 1))  # (kernel, stride) per conv, for 112 px crops


def conv_output_size(size: int, kernels=REFERENCE_KERNELS) -> int:
    for kernel, stride in kernels:
        size = (size - kernel) // stride + 1
    return size


class FrameCNN(nn.Module):
    """Per-frame features ``[N, 3, H, W]`` (float in [-1, 1]) -> ``[N, width]``."""

    def __init__(
        self,
        image_size: int,
        channels: tuple[int, int, int],
        width: int,
        kernels=REFERENCE_KERNELS,
        embodiment_norm: bool = False,
        embodiment_norm_convs: bool = False,
    ) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c_in = 3
        for c_out, (kernel, stride) in zip(channels, kernels, strict=True):
            layers += [nn.Conv2d(c_in, c_out, kernel, stride), nn.ReLU(inplace=True)]
            c_in = c_out
        self.conv = nn.Sequential(*layers)
        # Per-embodiment, per-channel standardisation of each convolution's output (before its
        # ReLU; kept apart from ``conv`` so checkpoints without it load as before).
        self.conv_norms = (
            nn.ModuleList(EmbodimentNorm(c, spatial=True) for c in channels)
            if embodiment_norm_convs
            else None
        )
        side = conv_output_size(image_size, kernels)
        if side < 1:
            raise ValueError(f"image size {image_size} is too small for the CNN")
        self.proj = nn.Linear(c_in * side * side, width)
        # Per-embodiment standardisation of the flattened map (embodiment_norm.py; off = None).
        self.norm = EmbodimentNorm(c_in * side * side) if embodiment_norm else None
        # Channels-last convolutions: the same maps, 1.3-1.6x faster forward and backward on
        # the CPU at 56-112 px (docs/BENCHMARKS.md, "Encoder at the reference's scale").
        self.conv.to(memory_format=torch.channels_last)

    def forward(self, images: torch.Tensor, embodiment: int | torch.Tensor | None = None) -> torch.Tensor:
        """``embodiment`` (an index, or one per image) is needed only with ``embodiment_norm``."""
        maps = images.contiguous(memory_format=torch.channels_last)
        if self.conv_norms is None:
            maps = self.conv(maps)
        else:
            convs = [m for m in self.conv if isinstance(m, nn.Conv2d)]
            for conv, norm in zip(convs, self.conv_norms, strict=True):
                maps = F.relu(norm(conv(maps), embodiment))
        flat = maps.flatten(1)  # flatten reads C, H, W in the usual order
        return self.proj(flat if self.norm is None else self.norm(flat, embodiment))


class Encoder(nn.Module):
    """phi: frame features of a window's first and last frame -> unit embedding."""

    def __init__(self, cfg: EncoderConfig) -> None:
        super().__init__()
        self.cfg = cfg
        kernels = tuple(tuple(k) for k in cfg.cnn_kernels)
        self.cnn = FrameCNN(
            cfg.crop,
            tuple(cfg.cnn_channels),
            cfg.width,
            kernels,
            cfg.embodiment_norm,
            cfg.embodiment_norm_convs,
        )
        self.cls = nn.Parameter(torch.zeros(1, 1, cfg.width))
        self.pos = nn.Parameter(torch.randn(1, 3, cfg.width) * 0.02)
        layer = nn.TransformerEncoderLayer(
            cfg.width,
            cfg.heads,
            dim_feedforward=4 * cfg.width,
            dropout=0.0,
            batch_first=True,
            norm_first=True,
        )
        self.transformer = nn.TransformerEncoder(layer, cfg.layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(cfg.width)
        self.head = nn.Linear(cfg.width, cfg.dim)
        self.prototypes = nn.Parameter(F.normalize(torch.randn(cfg.prototypes, cfg.dim), dim=1))
        # The embodiment critic of the optional adversarial term (training only; absent when
        # its weight is 0, so such checkpoints load as before).
        if cfg.adversary_weight > 0:
            self.critic = nn.Sequential(
                nn.Linear(cfg.dim, cfg.adversary_width),
                nn.ReLU(inplace=True),
                nn.Linear(cfg.adversary_width, cfg.adversary_width),
                nn.ReLU(inplace=True),
                nn.Linear(cfg.adversary_width, 1),
            )

    def frame_features(
        self, images: torch.Tensor, embodiment: int | torch.Tensor | None = None
    ) -> torch.Tensor:
        """``[N, 3, crop, crop]`` -> ``[N, width]`` (``embodiment``: see ``FrameCNN.forward``)."""
        return self.cnn(images, embodiment)

    def trajectory_representation(self, first: torch.Tensor, last: torch.Tensor) -> torch.Tensor:
        """The window's representation before L2 normalisation ``[N, dim]`` (what the reference's
        policies read as the skill; its losses, like ours, see only the normalised ``z``)."""
        tokens = torch.stack([self.cls.expand(first.shape[0], -1, -1)[:, 0], first, last], dim=1) + self.pos
        return self.head(self.norm(self.transformer(tokens)[:, 0]))

    def from_features(self, first: torch.Tensor, last: torch.Tensor) -> torch.Tensor:
        """Window embeddings from the first and last frames' features ``[N, width]`` -> ``[N, dim]``."""
        return F.normalize(self.trajectory_representation(first, last), dim=-1)

    def forward(self, first: torch.Tensor, last: torch.Tensor, embodiment: int | None = None) -> torch.Tensor:
        """Window embeddings from images of the first and last frames ``[N, 3, crop, crop]``."""
        feats = self.frame_features(torch.cat([first, last]), embodiment)
        return self.from_features(*feats.chunk(2))

    def embed_sequence(self, images: torch.Tensor, embodiment: int | None = None) -> torch.Tensor:
        """Embeddings of every frame of ``[B, L, 3, crop, crop]`` with frame ``t`` paired with ``t + slide``.

        Frames past the end are clamped to the last frame, so the output is ``[B, L, dim]``.
        """
        b, length = images.shape[:2]
        feats = self.frame_features(images.flatten(0, 1), embodiment).view(b, length, -1)
        last_idx = torch.clamp(torch.arange(length) + self.cfg.slide, max=length - 1)
        out = self.from_features(feats.flatten(0, 1), feats[:, last_idx].flatten(0, 1))
        return out.view(b, length, -1)

    @torch.no_grad()
    def normalise_prototypes(self) -> None:
        self.prototypes.copy_(F.normalize(self.prototypes, dim=1))


class EncoderEnsemble(nn.Module):
    """``members`` encoders of one config behind the ``Encoder`` interface (inference only)."""

    def __init__(self, cfg: EncoderConfig) -> None:
        super().__init__()
        if cfg.members < 2:
            raise ValueError(f"an ensemble needs members >= 2, got {cfg.members}")
        self.cfg = cfg
        self.members = nn.ModuleList(Encoder(cfg.member(k)) for k in range(cfg.members))

    @property
    def prototypes(self) -> torch.Tensor:
        """Every member's prototypes in its own block of the ensemble's space ``[K P, K dim]``
        (for the diagnostics: a prototype scores ``z^k . c / sqrt(K)``)."""
        return torch.block_diag(*(m.prototypes for m in self.members))

    def frame_features(
        self, images: torch.Tensor, embodiment: int | torch.Tensor | None = None
    ) -> torch.Tensor:
        """``[N, 3, crop, crop]`` -> the members' features side by side ``[N, K width]``."""
        return torch.cat([m.frame_features(images, embodiment) for m in self.members], dim=-1)

    def _split(self, feats: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return feats.chunk(len(self.members), dim=-1)

    def trajectory_representation(self, first: torch.Tensor, last: torch.Tensor) -> torch.Tensor:
        """The members' representations before normalisation, side by side ``[N, K dim]``."""
        pairs = zip(self.members, self._split(first), self._split(last), strict=True)
        return torch.cat([m.trajectory_representation(f, x) for m, f, x in pairs], dim=-1)

    def from_features(self, first: torch.Tensor, last: torch.Tensor) -> torch.Tensor:
        """``[N, K width]`` twice -> unit ``z = [z^1 .. z^K] / sqrt(K)`` ``[N, K dim]``."""
        pairs = zip(self.members, self._split(first), self._split(last), strict=True)
        z = torch.cat([m.from_features(f, x) for m, f, x in pairs], dim=-1)
        return z / math.sqrt(len(self.members))

    def forward(self, first: torch.Tensor, last: torch.Tensor, embodiment: int | None = None) -> torch.Tensor:
        feats = self.frame_features(torch.cat([first, last]), embodiment)
        return self.from_features(*feats.chunk(2))

    def embed_sequence(self, images: torch.Tensor, embodiment: int | None = None) -> torch.Tensor:
        """As ``Encoder.embed_sequence``: ``[B, L, 3, crop, crop]`` -> ``[B, L, K dim]``."""
        return torch.cat([m.embed_sequence(images, embodiment) for m in self.members], dim=-1) / math.sqrt(
            len(self.members)
        )


def load_encoder(run: str | Path, checkpoint: str | Path | None = None) -> tuple[Encoder, EncoderConfig, int]:
    """The encoder of a run (latest checkpoint unless one is named), in eval mode: ``(model, cfg, step)``.

    An ensemble run (``cfg.members > 1``) gives an ``EncoderEnsemble``, which has the same interface.
    """
    path = Path(checkpoint) if checkpoint else latest_checkpoint(run)
    if path is None:
        raise FileNotFoundError(f"{run}: no checkpoints under {Path(run) / CHECKPOINTS}")
    state = read_checkpoint(path)
    cfg = EncoderConfig.from_dict(state["config"])
    model = EncoderEnsemble(cfg) if cfg.members > 1 else Encoder(cfg)
    model.load_state_dict(state["model"])
    model.eval()
    return model, cfg, int(state["step"])
