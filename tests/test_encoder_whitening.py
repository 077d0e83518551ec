"""Per-embodiment whitening: its definition on hand-made embeddings, and a tiny run that uses it."""

from __future__ import annotations

import numpy as np
import pytest

from training.encoder.whitening import (
    MIN_FRAMES,
    EmbodimentWhitening,
    UnknownEmbodiment,
    fit_whitening,
    inverse_sqrt,
)


def _cloud(rng: np.random.Generator, n: int, dim: int) -> np.ndarray:
    """Anisotropic points with a non-zero mean."""
    scales = np.linspace(0.2, 2.0, dim)
    return rng.standard_normal((n, dim)) * scales + rng.standard_normal(dim)


def test_whitened_cloud_has_zero_mean_and_identity_covariance():
    rng = np.random.default_rng(0)
    z = _cloud(rng, 4000, 6)
    w = fit_whitening({"robot": z}, shrinkage=1e-6)
    pre = (z - w.means["robot"]) @ w.transforms["robot"]  # before the renormalisation
    np.testing.assert_allclose(pre.mean(0), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.cov(pre.T), np.eye(6), atol=1e-4)
    out = w.apply(z, "robot")
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-6)
    assert out.dtype == np.float32


def test_a_scaled_and_shifted_embodiment_whitens_onto_the_same_points():
    """Demonstrator = 0.5 * robot + b: the same states differ raw and coincide after whitening."""
    rng = np.random.default_rng(1)
    robot = _cloud(rng, 500, 8)
    demo = 0.5 * robot + 3.0
    w = fit_whitening({"robot": robot, "sphere": demo})
    raw_cos = np.sum(_unit(robot) * _unit(demo), axis=1)
    assert raw_cos.mean() < 0.9
    np.testing.assert_allclose(w.apply(robot, "robot"), w.apply(demo, "sphere"), atol=1e-5)


def test_zca_is_the_symmetric_inverse_square_root():
    rng = np.random.default_rng(2)
    a = rng.standard_normal((5, 5))
    cov = a @ a.T + 0.1 * np.eye(5)
    w = inverse_sqrt(cov, shrinkage=1e-9)
    np.testing.assert_allclose(w, w.T, atol=1e-10)
    np.testing.assert_allclose(w @ cov @ w, np.eye(5), atol=1e-6)


def test_save_and_load_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    w = fit_whitening({"robot": _cloud(rng, 100, 4), "sphere-easy": _cloud(rng, 80, 4)})
    back = EmbodimentWhitening.load(w.save(tmp_path / "w" / "step_000010.npz"))
    assert back.embodiments == ["robot", "sphere-easy"]
    assert back.frames == {"robot": 100, "sphere-easy": 80}
    z = _cloud(rng, 7, 4)
    np.testing.assert_array_equal(back.apply(z, "sphere-easy"), w.apply(z, "sphere-easy"))


def test_bad_input_is_a_clear_error():
    rng = np.random.default_rng(4)
    w = fit_whitening({"robot": _cloud(rng, 50, 4)})
    with pytest.raises(UnknownEmbodiment, match="no whitening for embodiment 'human'; fitted on robot"):
        w.apply(np.zeros((2, 4)), "human")
    with pytest.raises(ValueError, match="dimension 3"):
        w.apply(np.zeros((2, 3)), "robot")
    with pytest.raises(ValueError, match=f"N >= {MIN_FRAMES}"):
        fit_whitening({"robot": _cloud(rng, MIN_FRAMES - 1, 4)})
    bad = _cloud(rng, 50, 4)
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        fit_whitening({"robot": bad})
    with pytest.raises(ValueError, match="different dimensions"):
        fit_whitening({"robot": _cloud(rng, 50, 4), "sphere": _cloud(rng, 50, 5)})
    with pytest.raises(ValueError, match="shrinkage"):
        fit_whitening({"robot": _cloud(rng, 50, 4)}, shrinkage=0.0)
    with pytest.raises(ValueError, match="at least one"):
        fit_whitening({})


def test_a_tiny_run_whitens_what_it_embeds(tiny_dataset, tmp_path):
    """Training writes RUN/whitening/, the cache is whitened per embodiment, the runner refuses strangers."""
    from training.encoder.config import preset
    from training.encoder.embed import cache_dir, embed_video, load_embeddings, run_whitening
    from training.encoder.model import load_encoder
    from training.encoder.runner import EncoderRunner
    from training.encoder.trainer import train
    from training.runs import latest_checkpoint

    run = tmp_path / "enc"
    train(preset("tiny", steps=2), tiny_dataset, "sphere-easy", run, progress=False)
    step = int(latest_checkpoint(run).stem.split("_")[-1])
    assert (run / "whitening" / f"step_{step:06d}.npz").is_file()
    white = load_embeddings(run, tiny_dataset, "play", "sphere-easy")
    raw = load_embeddings(run, tiny_dataset, "play", "sphere-easy", whiten=False)
    assert cache_dir(run, tiny_dataset, whiten=True).name.endswith("-whitened")
    stats = run_whitening(run, None, ["robot", "sphere-easy"])
    key = next(iter(white))
    np.testing.assert_allclose(white[key], stats.apply(raw[key], "sphere-easy"), atol=1e-6)
    assert not np.allclose(white[key], raw[key], atol=1e-3)

    runner = EncoderRunner.load(run)
    assert runner.embodiments == ["robot", "sphere-easy"]
    from rhyme_data.dataset import KitchenDataset

    frames = next(iter(KitchenDataset(tiny_dataset).episodes("play", "sphere-easy"))).group["frames"][:]
    model, _, _ = load_encoder(run)
    np.testing.assert_allclose(
        runner.embed(frames),
        stats.apply(embed_video(model, frames, embodiment="sphere-easy"), "sphere-easy"),
        atol=1e-6,
    )
    with pytest.raises(UnknownEmbodiment, match="sphere-hard"):
        runner.embed(frames, "sphere-hard")
    # The tiny preset aligns: the demonstrator is rotated onto the robot, the robot is not.
    assert set(stats.rotations) == {"sphere-easy"} and stats.anchor is not None
    # A demonstrator the run did not train on is fitted from the dataset's play clips on demand,
    # rotated too; and a new embodiment's videos are aligned to the saved robot descriptors.
    hard = run_whitening(run, tiny_dataset, ["sphere-hard"])
    assert "sphere-hard" in hard.embodiments and set(hard.rotations) == {"sphere-easy", "sphere-hard"}
    np.testing.assert_allclose(hard.rotations["sphere-easy"], stats.rotations["sphere-easy"])
    from training.encoder.embed import whiten_from_videos

    videos = [ep.group["frames"][:] for ep in KitchenDataset(tiny_dataset).episodes("play", "sphere-medium")]
    human = whiten_from_videos(run, "human", videos[:2])
    q = human.rotations["human"]
    np.testing.assert_allclose(q @ q.T, np.eye(len(q)), atol=1e-6)
    np.testing.assert_allclose(human.anchor, stats.anchor)

    # `rhyme encoder whiten`: bad input is a clear error.
    from typer.testing import CliRunner

    from rhyme_cli import app

    empty = tmp_path / "none"
    empty.mkdir()
    out = CliRunner().invoke(
        app, ["encoder", "whiten", "--encoder", str(run), "--videos", str(empty)] + ["--embodiment", "x"]
    )
    assert out.exit_code != 0 and "no video files" in out.output
    (empty / "junk.mp4").write_bytes(b"not a video")
    out = CliRunner().invoke(
        app, ["encoder", "whiten", "--encoder", str(run), "--videos", str(empty)] + ["--embodiment", "x"]
    )
    assert out.exit_code != 0 and "junk.mp4" in out.output
    out = CliRunner().invoke(
        app, ["encoder", "whiten", "--encoder", str(run), "--videos", str(empty), "--embodiment", "robot"]
    )
    assert out.exit_code != 0 and "already has whitening statistics for 'robot'" in out.output
    plain = tmp_path / "plain"
    train(
        preset("tiny", steps=1, whiten=False, align=False), tiny_dataset, "sphere-easy", plain, progress=False
    )
    assert not (plain / "whitening").exists()
    out = CliRunner().invoke(
        app, ["encoder", "whiten", "--encoder", str(plain), "--videos", str(empty)] + ["--embodiment", "x"]
    )
    assert out.exit_code != 0 and "does not whiten" in out.output


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.linalg.norm(x, axis=1, keepdims=True)
