"""Image preprocessing and the training augmentations (reference list: resize, random crop,
colour jitter, grayscale, blur).

Parameters are drawn once per *sequence* and shared by all of its frames, so that the
time-contrastive loss compares frames under one appearance; the two SwAV views of a
sequence get independent draws. All randomness comes from an explicit ``torch.Generator``.
The strengths and probabilities are the reference's (brightness and contrast 0.4,
saturation and hue 0.1, jitter p 0.8, grayscale p 0.2, blur p 0.2 with a sigma scaled to
our half-size crops).

Colour jitter (each factor ``f ~ U[1 - a, 1 + a]``, applied in this order, then clamped):

* brightness  ``x <- f x``
* contrast    ``x <- mean(gray(x)) + f (x - mean(gray(x)))``
* saturation  ``x <- gray(x) + f (x - gray(x))``
* hue         rotation of the chroma plane (YIQ) by ``2 pi h``, ``h ~ U[-a, a]``

with ``gray(x) = 0.299 r + 0.587 g + 0.114 b`` and images in ``[0, 1]``.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from training.encoder.config import EncoderConfig

_GRAY = torch.tensor([0.299, 0.587, 0.114])
_RGB2YIQ = torch.tensor([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]])
_YIQ2RGB = torch.linalg.inv(_RGB2YIQ)


def to_float(frames: torch.Tensor, resize: int) -> torch.Tensor:
    """uint8 ``[..., H, W, 3]`` -> float ``[..., 3, resize, resize]`` in [0, 1]."""
    lead = frames.shape[:-3]
    x = frames.reshape(-1, *frames.shape[-3:]).permute(0, 3, 1, 2).float().div_(255.0)
    if x.shape[-1] != resize or x.shape[-2] != resize:
        x = F.interpolate(x, size=(resize, resize), mode="bilinear", align_corners=False, antialias=True)
    return x.reshape(*lead, 3, resize, resize)


def centre_crop(x: torch.Tensor, crop: int) -> torch.Tensor:
    h, w = x.shape[-2:]
    top, left = (h - crop) // 2, (w - crop) // 2
    return x[..., top : top + crop, left : left + crop]


def normalise_pixels(x: torch.Tensor) -> torch.Tensor:
    """[0, 1] -> [-1, 1], the network's input range."""
    return x * 2.0 - 1.0


def preprocess_eval(frames: torch.Tensor, cfg: EncoderConfig) -> torch.Tensor:
    """Deterministic input: resize, centre crop, scale to [-1, 1]."""
    return normalise_pixels(centre_crop(to_float(frames, cfg.resize), cfg.crop))


def _gray(x: torch.Tensor) -> torch.Tensor:
    return (x * _GRAY.to(x.device).view(3, 1, 1)).sum(-3, keepdim=True)


def _uniform(n: int, lo: float, hi: float, gen: torch.Generator) -> torch.Tensor:
    return lo + (hi - lo) * torch.rand(n, generator=gen)


def jitter_matrices(
    f_b: torch.Tensor, f_c: torch.Tensor, f_s: torch.Tensor, h: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Brightness, contrast, saturation and hue of each sequence as one affine map.

    Each is linear in the pixel (contrast up to the image's mean grey ``m``), and saturation
    and hue leave grey pixels alone, so the four compose to
    ``x' = f_c f_b (H S) x + (1 - f_c) f_b m``. Returns ``(f_c f_b H S [b, 3, 3], (1 - f_c) f_b [b])``.
    """
    b = len(f_b)
    eye = torch.eye(3).expand(b, 3, 3)
    sat = f_s.view(b, 1, 1) * eye + (1 - f_s).view(b, 1, 1) * _GRAY.view(1, 1, 3).expand(b, 3, 3)
    cos, sin = torch.cos(2 * math.pi * h), torch.sin(2 * math.pi * h)
    rot = torch.zeros(b, 3, 3)
    rot[:, 0, 0] = 1
    rot[:, 1, 1], rot[:, 1, 2], rot[:, 2, 1], rot[:, 2, 2] = cos, -sin, sin, cos
    hue = _YIQ2RGB @ rot @ _RGB2YIQ
    return (f_c * f_b).view(b, 1, 1) * (hue @ sat), (1 - f_c) * f_b


def augment_sequences(x: torch.Tensor, cfg: EncoderConfig, gen: torch.Generator) -> torch.Tensor:
    """Augment float sequences ``[B, L, 3, resize, resize]`` in [0, 1] -> ``[B, L, 3, crop, crop]`` in [-1, 1].

    ``random_crop`` then ``colour_augment``: the colour jitter is one fused affine map per
    sequence (``jitter_matrices``) clamped once at the end, and the grayscale and blur run
    only on the sequences that draw them.
    """
    return colour_augment(random_crop(x, cfg.crop, gen), cfg, gen)


def augment_frames(frames: torch.Tensor, cfg: EncoderConfig, gen: torch.Generator) -> torch.Tensor:
    """``augment_sequences`` of uint8 frames ``[B, L, resize, resize, 3]`` (already at
    ``cfg.resize``): the same draws in the same order, so the same output, but the crop is
    taken of the uint8 frames and only the crop is converted to float (a quarter of the bytes
    per copy, and no conversion of the pixels the crop drops)."""
    if frames.shape[-2] != cfg.resize or frames.shape[-3] != cfg.resize:
        raise ValueError(f"augment_frames needs frames at resize={cfg.resize}, got {tuple(frames.shape)}")
    crops = random_crop(frames, cfg.crop, gen, channels_last=True)
    return colour_augment(to_float(crops, cfg.crop), cfg, gen)


def augment_uint8(frames: torch.Tensor, cfg: EncoderConfig, gen: torch.Generator) -> torch.Tensor:
    """The trainer's views of uint8 sequences ``[B, L, H, W, 3]``: frames already at ``resize``
    (``data.load_training_data`` resizes them once) through ``augment_frames``, others resized
    here first, every step (``augment_sequences``). The draws, and so the views, are the same."""
    if frames.shape[-3] == frames.shape[-2] == cfg.resize:
        return augment_frames(frames, cfg, gen)
    return augment_sequences(to_float(frames, cfg.resize), cfg, gen)


def random_crop(
    x: torch.Tensor, crop: int, gen: torch.Generator, channels_last: bool = False
) -> torch.Tensor:
    """One random ``crop x crop`` window per sequence of ``x [B, L, 3, S, S]`` (or, with
    ``channels_last``, of ``[B, L, S, S, 3]``); the offsets are the generator's next ``2 B``
    integers (all tops, then all lefts)."""
    b, size = x.shape[0], x.shape[-2] if channels_last else x.shape[-1]
    span = size - crop + 1
    tops = torch.randint(0, span, (b,), generator=gen).tolist()
    lefts = torch.randint(0, span, (b,), generator=gen).tolist()
    if channels_last:
        return torch.stack(
            [x[i, :, t : t + crop, c : c + crop] for i, (t, c) in enumerate(zip(tops, lefts, strict=True))]
        )
    return torch.stack(
        [x[i, :, :, t : t + crop, c : c + crop] for i, (t, c) in enumerate(zip(tops, lefts, strict=True))]
    )


def colour_augment(x: torch.Tensor, cfg: EncoderConfig, gen: torch.Generator) -> torch.Tensor:
    """Colour jitter, grayscale, blur (and erasing) of cropped sequences ``[B, L, 3, C, C]`` in
    [0, 1] -> the same shape in [-1, 1]; one draw of each per sequence."""
    b, length, _, crop, _ = x.shape

    # Every draw comes from the CPU generator (the same stream on any device) and moves to x's.
    def per_seq(v: torch.Tensor) -> torch.Tensor:
        return v.to(x.device).view(b, 1, 1, 1, 1)

    bri, con, sat, hue = cfg.jitter
    apply = (torch.rand(b, generator=gen) < cfg.jitter_p).float()
    f_b = 1 + apply * (_uniform(b, 1 - bri, 1 + bri, gen) - 1)
    f_c = 1 + apply * (_uniform(b, 1 - con, 1 + con, gen) - 1)
    f_s = 1 + apply * (_uniform(b, 1 - sat, 1 + sat, gen) - 1)
    h = apply * _uniform(b, -hue, hue, gen)
    m, offset = jitter_matrices(f_b, f_c, f_s, h)
    # mean(gray(x)) = sum_c w_c mean(x_c): the channel means first, no full-size product.
    mean = (x.mean(dim=(-1, -2)) @ _GRAY.to(x.device)).view(b, length, 1, 1, 1)
    x = torch.matmul(m.to(x.device).view(b, 1, 3, 3), x.flatten(-2)).view_as(x)
    x.addcmul_(per_seq(offset), mean).clamp_(0, 1)
    # Grayscale, only on the sequences that draw it.
    gray = (torch.rand(b, generator=gen) < cfg.grayscale_p).nonzero().flatten().to(x.device)
    if len(gray):
        x[gray] = _gray(x[gray]).expand(-1, -1, 3, -1, -1)
    # Gaussian blur (5x5 separable, sigma ~ U[blur_sigma]), only on the sequences that draw it.
    blur = torch.rand(b, generator=gen) < cfg.blur_p
    sigma = _uniform(b, *cfg.blur_sigma, gen)
    picked = blur.nonzero().flatten()
    if len(picked):
        r = torch.arange(-2, 3, dtype=torch.float32)
        k1 = torch.exp(-(r[None] ** 2) / (2 * sigma[picked, None] ** 2))
        k1 = k1 / k1.sum(1, keepdim=True)  # [p, 5]
        channels = length * 3
        kernels = k1.repeat_interleave(channels, dim=0).to(x.device)  # [p * L * 3, 5]
        n = len(picked) * channels
        flat = F.pad(x[picked].reshape(1, n, crop, crop), (2, 2, 2, 2), mode="reflect")
        flat = F.conv2d(flat, kernels.view(-1, 1, 1, 5), groups=n)
        flat = F.conv2d(flat, kernels.view(-1, 1, 5, 1), groups=n)
        x[picked.to(x.device)] = flat.view(len(picked), length, 3, crop, crop)
    if cfg.erase_p > 0:
        x = erase_rectangles(x, cfg.erase_p, cfg.erase_count, cfg.erase_scale, gen)
    return x.mul_(2.0).sub_(1.0)  # normalise_pixels, in place


def erase_rectangles(
    x: torch.Tensor, p: float, count: int, scale: tuple[float, float], gen: torch.Generator
) -> torch.Tensor:
    """Paint up to ``count`` solid rectangles of random colour over each sequence that draws one.

    ``x [B, L, 3, S, S]`` in [0, 1]. A sequence draws with probability ``p``; it then gets
    ``count`` rectangles (each kept with probability 1/2 after the first), each covering a
    share ``a ~ U[scale]`` of the frame with aspect ``r ~ U[1/3, 3]``, at the same place in
    every frame. Random erasing (Zhong et al. 2020) as a stand-in for a body that occludes
    the scene: SwAV's two views then disagree about occluders, so phi learns to read the
    scene around one (why: the robot's arm covers ~6 % of a frame, a sphere ~0.1 %).
    """
    b, _, _, size, _ = x.shape
    draws = torch.rand(b, generator=gen) < p
    keep = torch.rand(b, count, generator=gen) < 0.5
    keep[:, 0] = True
    keep &= draws.unsqueeze(1)
    area = _uniform(b * count, *scale, gen).view(b, count) * size * size
    aspect = torch.exp(_uniform(b * count, -math.log(3), math.log(3), gen)).view(b, count)
    h = (area * aspect).sqrt().round().clamp(1, size)
    w = (area / aspect).sqrt().round().clamp(1, size)
    top = (torch.rand(b, count, generator=gen) * (size - h + 1)).floor()
    left = (torch.rand(b, count, generator=gen) * (size - w + 1)).floor()
    colour = torch.rand(b, count, 3, generator=gen)
    pix = torch.arange(size, dtype=torch.float32)
    rows = (pix >= top.unsqueeze(-1)) & (pix < (top + h).unsqueeze(-1))  # [b, count, S]
    cols = (pix >= left.unsqueeze(-1)) & (pix < (left + w).unsqueeze(-1))
    for k in range(count):
        mask = (rows[:, k, :, None] & cols[:, k, None, :] & keep[:, k, None, None]).view(b, 1, 1, size, size)
        x = torch.where(mask.to(x.device), colour[:, k].view(b, 1, 3, 1, 1).to(x.device), x)
    return x
