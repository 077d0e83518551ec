"""A policy is only paired with the encoder weights it was trained on (``training.encoder.identity``):
an encoder folder retrained in place is refused by evaluation, the service and a resumed run."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch

from training.encoder.identity import EncoderMismatch, check_trained_on, encoder_digest
from training.runs import latest_checkpoint, read_checkpoint, save_checkpoint


def _run_with_weights(run: Path, value: float, step: int = 1) -> Path:
    save_checkpoint(run, {"step": step, "model": {"w": torch.full((4,), value)}}, keep=0)
    return run


def test_the_digest_names_the_latest_checkpoints_bytes(tmp_path):
    run = _run_with_weights(tmp_path / "enc", 0.0)
    first = encoder_digest(run)
    assert len(first) == 16 and encoder_digest(run) == first
    _run_with_weights(run, 1.0, step=2)  # training went on: the latest checkpoint is another one
    assert encoder_digest(run) != first
    with pytest.raises(FileNotFoundError, match="no encoder checkpoints"):
        encoder_digest(tmp_path / "empty")


def test_check_passes_the_same_weights_and_a_policy_without_a_digest(tmp_path):
    run = _run_with_weights(tmp_path / "enc", 0.0)
    check_trained_on({"encoder_digest": encoder_digest(run)}, run, "P")
    check_trained_on({"encoder": str(run), "encoder_step": 1}, run, "P")  # trained before digests


def test_check_refuses_other_weights_in_the_same_folder_and_names_the_fix(tmp_path):
    run = _run_with_weights(tmp_path / "enc", 0.0)
    meta = {"encoder": str(run), "encoder_step": 1, "encoder_digest": encoder_digest(run)}
    shutil.rmtree(run)
    _run_with_weights(run, 2.0)  # retrained in place: same path, same step, other weights
    with pytest.raises(EncoderMismatch) as err:
        check_trained_on(meta, run, "runs/p")
    message = str(err.value)
    assert "runs/p" in message and meta["encoder_digest"] in message and "--encoder" in message


@pytest.fixture
def retrained(tiny_reproduction, tmp_path) -> tuple[Path, Path, Path]:
    """A reproduction policy, the encoder it was trained on, and a copy of that encoder whose
    latest checkpoint holds other weights (as if the folder had been trained again)."""
    from training.policy.runner import PolicyRunner

    policy = tiny_reproduction / "policies" / "sphere-easy" / "rhyme-ot"
    encoder = Path(PolicyRunner.load(policy).meta["encoder"])
    copy = tmp_path / "encoder"
    shutil.copytree(encoder, copy, symlinks=True)
    last = latest_checkpoint(copy)
    state = read_checkpoint(last)
    name = next(k for k, v in state["model"].items() if torch.is_floating_point(v))
    state["model"][name] = state["model"][name] + 1.0
    torch.save(state, last)
    return policy, encoder, copy


def test_the_trainer_records_the_encoders_digest(retrained):
    from training.policy.runner import PolicyRunner

    policy, encoder, _ = retrained
    assert PolicyRunner.load(policy).meta["encoder_digest"] == encoder_digest(encoder)


def test_evaluation_and_the_service_refuse_a_retrained_encoder(retrained, tiny_dataset):
    from server.loading import ModelConfigError, ModelPaths, load_models
    from training.evaluation.evaluate import evaluate_policy

    policy, encoder, copy = retrained
    with pytest.raises(EncoderMismatch, match="retrain the"):
        evaluate_policy(policy, copy, tiny_dataset, "sphere-easy", checkpoints=1, max_prompts=1)
    with pytest.raises(ModelConfigError, match="other weights"):
        load_models(ModelPaths(encoder_run=copy, policy_run=policy))
    _, loaded = load_models(ModelPaths(encoder_run=encoder, policy_run=policy))
    assert loaded.describe()["trained_with_encoder_digest"] == encoder_digest(encoder)


def test_a_resumed_policy_run_refuses_a_retrained_encoder(retrained, tiny_dataset, tmp_path):
    from training.policy.config import PolicyConfig
    from training.policy.trainer import train

    policy, _, copy = retrained
    resumed = tmp_path / "policy"
    shutil.copytree(policy, resumed, symlinks=True)
    cfg = PolicyConfig.from_checkpoint(read_checkpoint(latest_checkpoint(resumed))["config"], resumed)
    with pytest.raises(EncoderMismatch):
        train(cfg, tiny_dataset, copy, "sphere-easy", resumed, store_dir=None, progress=False)
