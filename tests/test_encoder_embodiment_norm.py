"""Per-embodiment standardisation of the CNN's features (``embodiment_norm``)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from encoder_fixtures import synthetic_videos

from training.encoder.config import preset
from training.encoder.data import TrainingData, VideoSet
from training.encoder.embed import embed_video
from training.encoder.embodiment_norm import DEMONSTRATOR, ROBOT, EmbodimentNorm, embodiment_index
from training.encoder.model import load_encoder
from training.encoder.trainer import EncoderTrainer, train


def _videos(n: int, t: int, seed: int, level: int) -> VideoSet:
    """Videos whose brightness ``level`` tells the two bodies apart."""
    return synthetic_videos(n, t, seed, level=level, square=250)


@pytest.fixture(scope="module")
def data() -> TrainingData:
    return TrainingData(_videos(3, 60, 0, 0), _videos(4, 45, 1, 120), "synthetic")


def test_each_embodiment_is_standardised_with_its_own_statistics():
    torch.manual_seed(0)
    norm = EmbodimentNorm(5)
    robot, demo = torch.randn(64, 5) * 3 + 10, torch.randn(32, 5) * 0.5 - 4
    who = torch.cat([torch.full((64,), ROBOT), torch.full((32,), DEMONSTRATOR)])
    out = norm(torch.cat([robot, demo]), who)
    for rows in (slice(0, 64), slice(64, None)):  # batch statistics while training
        np.testing.assert_allclose(out[rows].mean(0).detach().numpy(), 0.0, atol=1e-5)
        np.testing.assert_allclose(out[rows].var(0, unbiased=False).detach().numpy(), 1.0, rtol=1e-3)
    means = [n.running_mean for n in norm.norms]
    assert means[0].mean() > 0 > means[1].mean()  # each body's running mean moved towards its own
    norm.eval()
    np.testing.assert_allclose(norm(robot, ROBOT).detach().numpy(), norm.norms[0](robot).detach().numpy())


def test_rows_without_an_embodiment_are_refused():
    norm = EmbodimentNorm(3)
    with pytest.raises(ValueError, match="embodiment"):
        norm(torch.zeros(4, 3), None)
    with pytest.raises(ValueError, match="one embodiment per row"):
        norm(torch.zeros(4, 3), torch.zeros(3, dtype=torch.long))


def test_a_demonstrator_and_a_new_body_share_the_demonstrators_statistics():
    assert embodiment_index("robot") == embodiment_index(None) == ROBOT
    assert embodiment_index("sphere-easy") == embodiment_index("human") == DEMONSTRATOR


def test_training_round_trips_and_embeds_each_body_with_its_statistics(tmp_path, data):
    cfg = preset("tiny", steps=2, checkpoint_every=2, embodiment_norm=True)
    trainer = EncoderTrainer(cfg, data)
    result = trainer.train_step()
    assert np.isfinite(result.loss)
    run = tmp_path / "norm"
    train(cfg, "unused", "synthetic", run, progress=False, data=data)
    model, loaded, _ = load_encoder(run)
    assert loaded.embodiment_norm
    stats = [n.running_mean for n in model.cnn.norm.norms]
    assert not torch.allclose(stats[0], stats[1])  # the bright demonstrator has its own mean
    video = data.demo.videos[0]
    as_robot = embed_video(model, video, embodiment="robot")
    as_demo = embed_video(model, video, embodiment="synthetic")
    assert as_robot.shape == as_demo.shape and not np.allclose(as_robot, as_demo)
    np.testing.assert_allclose(np.linalg.norm(as_demo, axis=1), 1.0, rtol=1e-5)


def test_switched_off_the_embodiment_changes_nothing(data):
    model = EncoderTrainer(preset("tiny"), data).model
    assert model.cnn.norm is None
    video = data.robot.videos[0]
    np.testing.assert_array_equal(
        embed_video(model, video, embodiment="robot"), embed_video(model, video, embodiment="sphere-easy")
    )


def test_maps_are_standardised_per_channel_over_their_positions():
    norm = EmbodimentNorm(2, spatial=True)
    maps = torch.randn(6, 2, 4, 4) * torch.tensor([5.0, 0.5]).view(1, 2, 1, 1) + 3
    out = norm(maps.contiguous(memory_format=torch.channels_last), torch.tensor([0, 0, 0, 1, 1, 1]))
    for rows in (slice(0, 3), slice(3, None)):
        per_channel = out[rows].transpose(0, 1).flatten(1)
        np.testing.assert_allclose(per_channel.mean(1).detach().numpy(), 0.0, atol=1e-5)
        np.testing.assert_allclose(per_channel.var(1, unbiased=False).detach().numpy(), 1.0, rtol=1e-3)


def test_the_convolutions_norms_train_and_load_with_the_encoder(tmp_path, data):
    with pytest.raises(ValueError, match="embodiment_norm=true"):
        preset("tiny", embodiment_norm_convs=True)
    cfg = preset("tiny", steps=2, checkpoint_every=2, embodiment_norm=True, embodiment_norm_convs=True)
    run = tmp_path / "convs"
    train(cfg, "unused", "synthetic", run, progress=False, data=data)
    model, loaded, _ = load_encoder(run)
    assert loaded.embodiment_norm_convs and len(model.cnn.conv_norms) == len(cfg.cnn_channels)
    first = [n.running_mean for n in model.cnn.conv_norms[0].norms]
    assert not torch.allclose(first[0], first[1])  # per body, from the first convolution on
    video = data.demo.videos[0]
    assert not np.allclose(
        embed_video(model, video, embodiment="robot"), embed_video(model, video, embodiment="x")
    )
