"""Encoder model, augmentations and config: shapes, normalisation, the window convention."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from training.encoder.augment import augment_sequences, preprocess_eval, to_float
from training.encoder.config import PRESETS, EncoderConfig, preset
from training.encoder.embed import embed_video
from training.encoder.model import Encoder


def _video(t: int = 20, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=(t, 64, 64, 3), dtype=np.uint8)


def test_embed_sequence_shape_and_unit_rows():
    torch.manual_seed(0)
    cfg = preset("tiny")
    model = Encoder(cfg)
    z = model.embed_sequence(torch.rand(2, 12, 3, cfg.crop, cfg.crop) * 2 - 1)
    assert z.shape == (2, 12, cfg.dim)
    np.testing.assert_allclose(z.norm(dim=-1).detach().numpy(), 1.0, rtol=1e-5)


def test_output_is_256_d_by_default_in_every_preset():
    assert {p.dim for p in PRESETS.values()} == {256}
    assert PRESETS["paper"].resize == 124 and PRESETS["paper"].crop == 112
    assert PRESETS["paper"].layers == 8 and PRESETS["paper"].width == 256


def test_embed_video_uses_frame_t_and_t_plus_slide_clamped():
    torch.manual_seed(0)
    cfg = preset("tiny")
    model = Encoder(cfg).eval()
    frames = _video(20)
    z = embed_video(model, frames, batch=7)
    assert z.shape == (20, cfg.dim) and z.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(z, axis=1), 1.0, rtol=1e-5)
    x = preprocess_eval(torch.from_numpy(frames), cfg)
    with torch.no_grad():
        direct = model(x[[3, 15, 19]], x[[3 + cfg.slide, 19, 19]]).numpy()
    np.testing.assert_allclose(z[[3, 15, 19]], direct, atol=1e-5)
    # The window really matters: pairing frame 3 with another frame changes its embedding.
    with torch.no_grad():
        other = model(x[[3]], x[[4]]).numpy()
    assert np.abs(other - z[[3]]).max() > 1e-4


def test_augment_shape_range_and_seeded():
    cfg = preset("tiny")
    x = to_float(torch.from_numpy(_video(6)).unsqueeze(0).repeat(3, 1, 1, 1, 1), cfg.resize)
    a = augment_sequences(x, cfg, torch.Generator().manual_seed(5))
    b = augment_sequences(x, cfg, torch.Generator().manual_seed(5))
    c = augment_sequences(x, cfg, torch.Generator().manual_seed(6))
    assert a.shape == (3, 6, 3, cfg.crop, cfg.crop)
    assert a.min() >= -1 and a.max() <= 1
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_augmenting_uint8_frames_equals_augmenting_them_as_floats():
    """The trainer's fast path (crop the uint8 frames, then convert) makes the views the float
    path makes from the same draws; and resizing once at load is the resize of every step,
    rounded to uint8."""
    from training.encoder.augment import augment_frames
    from training.encoder.data import resize_video

    cfg = preset("small", resize=60, crop=52, grayscale_p=0.5, blur_p=0.5, erase_p=0.5)
    frames = torch.from_numpy(np.stack([_video(4, seed) for seed in range(6)]))  # [6, 4, 64, 64, 3]
    small = torch.from_numpy(np.stack([resize_video(v.numpy(), cfg.resize) for v in frames]))
    assert small.shape == (6, 4, 60, 60, 3) and small.dtype == torch.uint8
    np.testing.assert_allclose(
        to_float(small, cfg.resize).numpy(), to_float(frames, cfg.resize).numpy(), atol=0.5 / 255 + 1e-6
    )
    fast = augment_frames(small, cfg, torch.Generator().manual_seed(7))
    slow = augment_sequences(to_float(small, cfg.resize), cfg, torch.Generator().manual_seed(7))
    assert fast.shape == (6, 4, 3, 52, 52)
    torch.testing.assert_close(fast, slow, atol=1e-5, rtol=0)
    with pytest.raises(ValueError, match="needs frames at resize=60"):
        augment_frames(frames, cfg, torch.Generator())


def test_config_round_trip(tmp_path):
    cfg = preset("small", steps=17, seed=3)
    cfg.save(tmp_path / "c.json")
    assert EncoderConfig.load(tmp_path / "c.json") == cfg


def test_fused_jitter_equals_the_four_steps_in_order():
    """One affine map per sequence = brightness, contrast, saturation, hue applied one by one."""
    import math

    from training.encoder.augment import _GRAY, _RGB2YIQ, _YIQ2RGB, jitter_matrices

    x = 0.3 + 0.4 * torch.rand(1, 3, 8, 8, generator=torch.Generator().manual_seed(0))  # no clipping
    f_b, f_c, f_s, h = (torch.tensor([v]) for v in (1.2, 0.7, 1.1, 0.05))

    def gray(v):
        return (v * _GRAY.view(3, 1, 1)).sum(-3, keepdim=True)

    y = x * f_b
    y = gray(y).mean() + f_c * (y - gray(y).mean())
    y = gray(y) + f_s * (y - gray(y))
    c, s = math.cos(2 * math.pi * 0.05), math.sin(2 * math.pi * 0.05)
    rot = torch.tensor([[1.0, 0, 0], [0, c, -s], [0, s, c]])
    y = torch.einsum("ij,bjhw->bihw", _YIQ2RGB @ rot @ _RGB2YIQ, y)
    m, offset = jitter_matrices(f_b, f_c, f_s, h)
    fused = torch.einsum("ij,bjhw->bihw", m[0], x) + offset[0] * gray(x).mean()
    torch.testing.assert_close(fused, y, atol=1e-5, rtol=1e-5)


def test_cnn_kernels_set_the_feature_map_and_bad_options_are_refused():
    import pytest

    from training.encoder.model import conv_output_size

    assert conv_output_size(56) == 3 and conv_output_size(112) == 10  # the reference's kernels
    fine = ((4, 2), (4, 2), (3, 1))
    assert conv_output_size(56, fine) == 10  # the reference's 10x10 map at half the pixels
    cfg = preset("tiny", cnn_kernels=fine)
    z = Encoder(cfg).embed_sequence(torch.rand(1, 10, 3, cfg.crop, cfg.crop) * 2 - 1)
    assert z.shape == (1, 10, cfg.dim)
    for bad, message in (
        ({"sampling": "dense"}, "sampling"),
        ({"augment_per": "window"}, "needs sampling='spread'"),
        ({"tcn_space": "pixels"}, "tcn_space"),
        ({"no_such_key": 1}, "unknown encoder config keys"),
    ):
        with pytest.raises(ValueError, match=message):
            preset("tiny", **bad)


def test_erased_rectangles_cover_the_drawn_share_at_one_place_per_sequence():
    from training.encoder.augment import erase_rectangles

    gen = torch.Generator().manual_seed(0)
    x = torch.full((64, 3, 3, 40, 40), 0.5)
    # Colours are drawn in [0, 1]: a painted pixel differs from 0.5 in some channel (a.s.).
    out = erase_rectangles(x, 1.0, 1, (0.05, 0.10), gen)
    painted = (out != 0.5).any(2)  # [64, 3, 40, 40]
    assert torch.equal(painted[:, 0], painted[:, 1]) and torch.equal(painted[:, 0], painted[:, 2])
    share = painted[:, 0].float().mean((-1, -2))
    assert float(share.min()) > 0.03 and float(share.max()) < 0.13  # 0.05-0.10 up to rounding
    assert torch.equal(erase_rectangles(x, 0.0, 2, (0.05, 0.10), gen), x)
    half = erase_rectangles(x, 0.5, 2, (0.05, 0.10), gen)
    assert 10 < int((half != 0.5).flatten(1).any(1).sum()) < 54
    with pytest.raises(ValueError, match="erase_p"):
        preset("tiny", erase_p=1.5)
