"""Encoder ensembles: members trained apart (side by side), one embedding of K x dim that the
rest of the product (whitening, runner, policy) takes as one encoder's."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from training.encoder.config import preset
from training.encoder.embed import embed_video
from training.encoder.ensemble import member_dirs
from training.encoder.model import Encoder, EncoderEnsemble, load_encoder
from training.encoder.runner import EncoderRunner
from training.encoder.trainer import train
from training.runs import checkpoint_paths, read_checkpoint


@pytest.fixture(scope="module")
def ensemble_run(tiny_dataset, tmp_path_factory):
    # threads=2: the two members train at once, one process and one thread each
    cfg = preset("tiny", members=2, threads=2)
    out = tmp_path_factory.mktemp("ensemble") / "enc"
    last = train(cfg, tiny_dataset, "sphere-easy", out, progress=False)
    return out, last


def _frames(n: int = 20) -> np.ndarray:
    return np.random.default_rng(0).integers(0, 255, size=(n, 64, 64, 3), dtype=np.uint8)


def test_each_member_is_an_ordinary_run_with_its_own_seed(ensemble_run):
    out, last = ensemble_run
    members = member_dirs(out, 2)
    states = [read_checkpoint(checkpoint_paths(m)[-1]) for m in members]
    assert [s["config"]["seed"] for s in states] == [0, 1]
    assert all(s["config"]["members"] == 1 and s["config"]["threads"] == 1 for s in states)
    assert all(s["step"] == 6 for s in states)
    assert read_checkpoint(last)["member_steps"] == [6, 6]
    a, b = (torch.cat([p.flatten() for p in s["model"].values()]) for s in states)
    assert not torch.equal(a, b)


def test_the_ensemble_embedding_is_its_members_side_by_side(ensemble_run):
    out, _ = ensemble_run
    model, cfg, step = load_encoder(out)
    assert isinstance(model, EncoderEnsemble) and step == 6 and cfg.output_dim == 2 * cfg.dim
    frames = _frames()
    z = embed_video(model, frames)
    assert z.shape == (len(frames), 2 * cfg.dim)
    np.testing.assert_allclose(np.linalg.norm(z, axis=1), 1.0, rtol=1e-5)
    for k, member_dir in enumerate(member_dirs(out, 2)):
        member, _, _ = load_encoder(member_dir)
        assert isinstance(member, Encoder)
        block = z[:, k * cfg.dim : (k + 1) * cfg.dim] * np.sqrt(2)
        np.testing.assert_allclose(block, embed_video(member, frames), atol=1e-5)
    # so a cosine (and the OT cost 1 - cos) is the mean of the members' cosines
    z0, z1 = (embed_video(load_encoder(m)[0], frames) for m in member_dirs(out, 2))
    np.testing.assert_allclose(z[0] @ z[5], 0.5 * (z0[0] @ z0[5] + z1[0] @ z1[5]), atol=1e-5)
    assert model.prototypes.shape == (2 * cfg.prototypes, 2 * cfg.dim)


def test_the_runner_serves_an_ensemble_with_its_whitening(ensemble_run):
    out, _ = ensemble_run
    runner = EncoderRunner.load(out)
    assert runner.dim == 2 * runner.cfg.dim and runner.embodiments == ["robot", "sphere-easy"]
    z = runner.embed(_frames(12), "robot")
    assert z.shape == (12, runner.dim)
    np.testing.assert_allclose(np.linalg.norm(z, axis=1), 1.0, rtol=1e-5)


def test_running_again_resumes_and_writes_nothing_new(ensemble_run, tiny_dataset):
    out, last = ensemble_run
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*.pt")}
    again = train(preset("tiny"), tiny_dataset, "sphere-easy", out, progress=False)  # the saved config wins
    assert again == last
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*.pt")} == before


def test_bad_ensembles_are_refused_with_the_reason(tmp_path, tiny_dataset):
    with pytest.raises(ValueError, match="members must be >= 1"):
        preset("tiny", members=0)
    with pytest.raises(ValueError, match="without init"):
        train(preset("tiny", members=2), tiny_dataset, "sphere-easy", tmp_path / "e", init=tmp_path / "x")
    with pytest.raises(ValueError, match="needs members >= 2"):
        EncoderEnsemble(preset("tiny"))
