"""Per-embodiment standardisation of the CNN's feature maps (domain-specific batch norm).

Not in the reference. Each embodiment ``e`` (0 = the robot, 1 = the demonstrator) has its own
statistics of the flattened conv map ``a = vec(conv(x)) in R^F``:

    a_hat = (a - mu_e) / sqrt(var_e + eps)

with ``mu_e, var_e`` the batch's statistics of that embodiment's rows while training and their
running averages (momentum ``EmbodimentNorm.momentum``) at inference, as batch norm keeps them;
no affine parameters (the projection after it is linear anyway). What this removes is each body's
mean feature map and scale, e.g. the arm's average footprint in every robot frame, *before* the
transformer and the losses see the features, which the per-embodiment whitening of ``z``
(``whitening.py``) can only do after training. AdaBN (Li et al. 2016) and domain-specific
batch norm (Chang et al. 2019) are the same idea for classifiers.

With ``embodiment_norm_convs`` every convolution's output is standardised too, per channel
(over the batch and the map's positions, before its ReLU: ``spatial=True``), as DSBN places its
norms; the flattened map's standardisation stays.

An embodiment the encoder was not trained on (a user's human videos) is standardised with the
demonstrator's statistics (index 1): ``embodiment_index``.
"""

from __future__ import annotations

import torch
from torch import nn

ROBOT, DEMONSTRATOR = 0, 1


def embodiment_index(name: str | None) -> int:
    """The statistics a video recorded by ``name`` is standardised with: the robot's or the demonstrator's."""
    return ROBOT if name in (None, "robot") else DEMONSTRATOR


class EmbodimentNorm(nn.Module):
    """``[N, F]`` features (or ``[N, C, H, W]`` maps, ``spatial``) and an embodiment per row ->
    each row standardised with its body's statistics (per feature, or per channel)."""

    momentum = 0.05

    def __init__(self, features: int, embodiments: int = 2, spatial: bool = False) -> None:
        super().__init__()
        norm = nn.BatchNorm2d if spatial else nn.BatchNorm1d
        self.norms = nn.ModuleList(
            norm(features, affine=False, momentum=self.momentum) for _ in range(embodiments)
        )

    def forward(self, x: torch.Tensor, embodiment: int | torch.Tensor | None) -> torch.Tensor:
        if embodiment is None:
            raise ValueError("this encoder standardises features per embodiment: say whose frames these are")
        if isinstance(embodiment, int):
            return self.norms[embodiment](x)
        if embodiment.shape != x.shape[:1]:
            raise ValueError(f"one embodiment per row: {tuple(embodiment.shape)} for {tuple(x.shape)}")
        out = torch.empty_like(x)
        for e in torch.unique(embodiment).tolist():
            rows = embodiment == e
            out[rows] = self.norms[e](x[rows])
        return out
