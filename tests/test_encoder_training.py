"""Trainer: determinism for a seed, checkpoint round trip, resume equals an uninterrupted run."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from encoder_fixtures import synthetic_videos

from training.encoder.config import EncoderConfig, preset
from training.encoder.data import TrainingData
from training.encoder.embed import embed_video
from training.encoder.model import load_encoder
from training.encoder.trainer import EncoderTrainer, train
from training.runs import checkpoint_paths


@pytest.fixture(scope="module")
def data() -> TrainingData:
    return TrainingData(synthetic_videos(3, 60, 0), synthetic_videos(4, 45, 1), "synthetic")


def _params(model: torch.nn.Module) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in model.parameters()])


def test_same_seed_same_model_other_seed_differs(data):
    runs = {}
    for name, seed in (("a", 0), ("b", 0), ("c", 1)):
        trainer = EncoderTrainer(preset("tiny", seed=seed), data)
        results = [trainer.train_step() for _ in range(2)]
        runs[name] = (_params(trainer.model), [r.loss for r in results])
    assert torch.equal(runs["a"][0], runs["b"][0]) and runs["a"][1] == runs["b"][1]
    assert not torch.equal(runs["a"][0], runs["c"][0])


def test_prototypes_stay_normalised(data):
    trainer = EncoderTrainer(preset("tiny"), data)
    trainer.train_step()
    np.testing.assert_allclose(trainer.model.prototypes.detach().norm(dim=1).numpy(), 1.0, rtol=1e-5)


def test_checkpoint_round_trip_and_resume(tmp_path, data):
    cfg = preset("tiny", steps=4, checkpoint_every=2)
    straight = tmp_path / "straight"
    ckpt = train(cfg, "unused", "synthetic", straight, progress=False, data=data)
    assert ckpt.name == "step_000004.pt"
    assert (straight / "losses.png").stat().st_size > 0
    assert json.loads((straight / "run.json").read_text())["demonstrator"] == "synthetic"
    assert EncoderConfig.load(straight / "config.json") == cfg  # the config file holds the config alone
    rows = [json.loads(line) for line in (straight / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [1, 2, 3, 4]

    # Round trip: the loaded encoder embeds exactly like the trainer's model state.
    model, loaded_cfg, step = load_encoder(straight)
    assert step == 4 and loaded_cfg == cfg
    state = torch.load(ckpt, weights_only=False)
    again = EncoderTrainer(cfg, data)
    again.load_state(state)
    video = data.robot.videos[0][:20]
    np.testing.assert_array_equal(embed_video(model, video), embed_video(again.model, video))

    # Resume: 2 steps, then extend the same run to 4 == 4 straight steps.
    resumed = tmp_path / "resumed"
    train(cfg.replace(steps=2), "unused", "synthetic", resumed, progress=False, data=data)
    assert [p.name for p in checkpoint_paths(resumed)] == ["step_000002.pt"]
    train(cfg, "unused", "synthetic", resumed, progress=False, data=data)
    a, _, _ = load_encoder(straight)
    b, _, step_b = load_encoder(resumed)
    assert step_b == 4
    assert torch.equal(_params(a), _params(b))
    rows_b = [json.loads(line)["step"] for line in (resumed / "metrics.jsonl").read_text().splitlines()]
    assert rows_b == [1, 2, 3, 4]


def test_resume_refuses_another_demonstrator(tmp_path, data):
    cfg = preset("tiny", steps=1)
    train(cfg, "unused", "synthetic", tmp_path, progress=False, data=data)
    with pytest.raises(ValueError, match="demonstrator"):
        train(cfg, "unused", "someone-else", tmp_path, progress=False, data=data)


def test_task_loss_enters_training(tmp_path, data):
    from training.encoder.data import PairedSnippets

    pairs = [(i % 3, 0, 30, i % 4, 5, 40) for i in range(6)]
    paired = TrainingData(data.robot, data.demo, "synthetic", PairedSnippets(data.robot, data.demo, pairs))
    trainer = EncoderTrainer(preset("tiny", task_weight=1.0, task_pairs=4, task_frames=8), paired)
    result = trainer.train_step()
    assert result.task > 0 and np.isfinite(result.loss)


def test_last_step_is_always_logged(tmp_path, data):
    train(
        preset("tiny", steps=3, log_every=2, checkpoint_every=10),
        "unused",
        "synthetic",
        tmp_path,
        False,
        data,
    )
    steps = [json.loads(line)["step"] for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert steps == [1, 2, 3]
    assert [p.name for p in checkpoint_paths(tmp_path)] == ["step_000003.pt"]


def test_the_adversarial_term_trains_a_critic_and_round_trips(tmp_path, data):
    cfg = preset("tiny", steps=3, checkpoint_every=3, adversary_weight=0.5, adversary_warmup=2)
    run = tmp_path / "adv"
    train(cfg, "unused", "synthetic", run, progress=False, data=data)
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert all(0.0 < r["adversary"] < 5.0 for r in rows)  # a cross-entropy is logged every step
    model, loaded, _ = load_encoder(run)
    assert loaded.adversary_weight == 0.5 and hasattr(model, "critic")
    assert not hasattr(
        EncoderTrainer(preset("tiny"), data).model, "critic"
    )  # off by default: checkpoints without a critic are unchanged
    with pytest.raises(ValueError, match="adversary_weight"):
        preset("tiny", adversary_weight=-1.0)


def test_cosine_schedule_decays_to_a_hundredth_and_is_a_function_of_the_step(data):
    trainer = EncoderTrainer(preset("tiny", steps=10, lr_schedule="cosine"), data)
    rates = []
    for step in range(11):
        trainer.step = step
        rates.append(trainer.learning_rate())
    assert rates[0] == pytest.approx(trainer.cfg.lr) and rates[-1] == pytest.approx(0.01 * trainer.cfg.lr)
    assert all(a > b for a, b in zip(rates, rates[1:], strict=False))
    trainer.step = 0
    trainer.train_step()
    assert trainer.optim.param_groups[0]["lr"] == pytest.approx(trainer.cfg.lr)
    assert (
        EncoderTrainer(preset("tiny"), data).learning_rate() == preset("tiny").lr
    )  # constant: the reference
    with pytest.raises(ValueError, match="lr_schedule"):
        preset("tiny", lr_schedule="step")


def test_device_option_resolves_here_and_names_the_fix_where_there_is_no_gpu(tmp_path, data):
    from training.runs import resolve_device

    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert resolve_device("auto").type == expected and resolve_device("cpu").type == "cpu"
    with pytest.raises(ValueError, match="unknown device 'tpu'"):
        resolve_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="no CUDA GPU here; use --device cpu"):
            resolve_device("cuda")
    # Every draw stays on the CPU generators: a run on an explicit device is the default run.
    cfg = preset("tiny", steps=2, checkpoint_every=2, whiten=False, align=False)
    for name, device in (("default", None), ("cpu", "cpu"), ("auto", "auto")):
        kwargs = {} if device is None else {"device": device}
        train(cfg, "synthetic", "sphere-easy", tmp_path / name, progress=False, data=data, **kwargs)
    weights = [load_encoder(tmp_path / n)[0] for n in ("default", "cpu", "auto")]
    if expected == "cpu":
        assert torch.equal(_params(weights[0]), _params(weights[1])) and torch.equal(
            _params(weights[0]), _params(weights[2])
        )
    else:  # same objective and draws, other arithmetic: equal within float noise
        assert torch.allclose(_params(weights[0]), _params(weights[2]), atol=1e-3)
