"""`rhyme policy train --head {chunk,diffusion}` and `rhyme policy report` on the tiny dataset,
the true-skill oracle on hand-made data, and the errors a user meets."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from rhyme_cli import app

runner = CliRunner()


@pytest.fixture(scope="module")
def tiny_encoder(tiny_reproduction) -> Path:
    return tiny_reproduction / "encoders" / "sphere-easy"


def _train(head: str, data: Path, encoder: Path, out: Path) -> None:
    args = ["policy", "train", "--mode", "xskill+whiten", "--head", head, "--preset", "tiny"]
    args += ["--data", str(data), "--encoder", str(encoder), "--demonstrator", "sphere-easy"]
    result = runner.invoke(app, [*args, "--out", str(out), "--steps", "30", "--quiet"])
    assert result.exit_code == 0, result.output


@pytest.fixture(scope="module")
def tiny_policies(tiny_dataset, tiny_encoder, tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("policies")
    runs = {head: root / head for head in ("chunk", "diffusion")}
    for head, out in runs.items():
        _train(head, tiny_dataset, tiny_encoder, out)
    return runs


def test_both_heads_train_and_record_their_head(tiny_policies):
    from training.policy.runner import PolicyRunner

    for head, run in tiny_policies.items():
        assert json.loads((run / "config.json").read_text())["head"] == head
        policy = PolicyRunner.load(run)
        assert policy.cfg.head == head and policy.step == 30
        chunk = policy.new_session(np.random.default_rng(0).normal(size=(20, policy.cfg.emb_dim))).step(
            np.zeros(30)
        )
        assert chunk.shape == (policy.cfg.action_horizon, 9) and np.all(np.isfinite(chunk))


def test_resuming_with_another_head_is_refused(tiny_policies, tiny_dataset, tiny_encoder):
    args = ["policy", "train", "--mode", "xskill+whiten", "--head", "diffusion", "--preset", "tiny"]
    args += ["--data", str(tiny_dataset), "--encoder", str(tiny_encoder), "--demonstrator", "sphere-easy"]
    result = runner.invoke(app, [*args, "--out", str(tiny_policies["chunk"]), "--quiet"])
    assert result.exit_code == 2 and "chunk head, not diffusion" in result.output


def test_report_measures_every_figure(tiny_policies, tiny_dataset, tiny_encoder, tmp_path):
    out = tmp_path / "policy.json"
    args = ["policy", "report", "--encoder", str(tiny_encoder), "--data", str(tiny_dataset)]
    args += [f"--run={h}={r}" for h, r in tiny_policies.items()]
    result = runner.invoke(
        app,
        [*args, "--out", str(out), "--checkpoints", "1", "--seeds", "1", "--workers", "1", "--quiet"]
        + ["--action-horizon", "4"],
    )
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    assert set(doc["heads"]) == {"chunk", "diffusion"} and doc["command"].startswith("rhyme policy report")
    assert "--action-horizon 4" in doc["command"]
    assert doc["dataset"]["noisy_episodes"] == 1
    for head, figures in doc["heads"].items():
        assert figures["head"] == head and figures["action_horizon"] == 4
        assert figures["hold_rad"] > 0 and figures["open_loop_rad"] > 0 and figures["windows"] > 10
        assert len(figures["single_task"]) == 7 and figures["single_task_trials"] == 1
        assert all(0 <= v <= 1 for v in figures["single_task"].values())
        budget = figures["single_task_budget"]["steps"]  # twice the expert's steps from each start
        assert set(budget) == set(figures["single_task"]) and all(100 <= b[0] <= 320 for b in budget.values())
        assert 0 <= figures["four_task_true_skill_recall"] <= 1
        assert figures["robot_prompt"]["trials"] == figures["trials"] == 2  # 2 robot prompts x 1 checkpoint
        assert figures["train_minutes"] > 0 and figures["act_ms_per_chunk"] > 0
        cached = list((tiny_policies[head] / "reports").glob("*.json"))  # a later report reuses them
        assert len(cached) == 1 and json.loads(cached[0].read_text()) == figures


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--head", "transformer"], "unknown head 'transformer'"),
        (["--mode", "bc"], "unknown mode 'bc'"),
        (["--steps", "30", "--set", "steps=40"], "--set steps=40 contradicts --steps 30"),
    ],
)
def test_bad_policy_options(extra, message, tiny_dataset, tiny_encoder, tmp_path):
    args = ["policy", "train", "--mode", "xskill+whiten", "--preset", "tiny", "--data", str(tiny_dataset)]
    args += ["--encoder", str(tiny_encoder), "--demonstrator", "sphere-easy", "--out", str(tmp_path / "p")]
    result = runner.invoke(app, [*args, *extra])
    assert result.exit_code == 2 and message in result.output


def test_a_dataset_without_actions_is_refused_by_name(tmp_path):
    import zarr

    from rhyme_data.dataset import CARD, STORE, write_episode
    from training.policy.data import load_robot_episodes

    (tmp_path / CARD).write_text(json.dumps({"image_size": 8, "demonstrators": []}))
    root = zarr.open_group(str(tmp_path / STORE), mode="a")
    frames = np.zeros((5, 8, 8, 3), np.uint8)
    write_episode(
        root,
        "robot/ep_000000",
        {"frames": frames, "states": np.zeros((5, 30), np.float32)},
        {
            "tasks": ["kettle"],
            "segments": [["kettle", 0, 5]],
        },
    )
    with pytest.raises(ValueError, match="has no actions array"):
        load_robot_episodes(tmp_path, {"robot/ep_000000": np.zeros((5, 4), np.float32)})
    # A dataset of the first format (no action_noise, no noise_sigma) loads, as clean episodes.
    arrays = {
        "frames": frames,
        "states": np.zeros((5, 30), np.float32),
        "actions": np.ones((5, 9), np.float32),
    }
    write_episode(root, "robot/ep_000001", arrays, {"tasks": ["kettle"], "segments": [["kettle", 0, 5]]})
    names, _, actions, _ = load_robot_episodes(tmp_path, {"robot/ep_000001": np.zeros((5, 4))}, noisy=False)
    assert names == ["robot/ep_000001"] and actions[0].shape == (5, 9)


def test_a_checkpoint_of_the_old_layout_is_refused_clearly(tiny_policies, tmp_path):
    from training.policy.runner import PolicyRunner
    from training.runs import latest_checkpoint

    state = torch.load(latest_checkpoint(tiny_policies["chunk"]), weights_only=False)
    del state["config"]["format"], state["config"]["head"]  # what an earlier version wrote
    (tmp_path / "checkpoints").mkdir()
    torch.save(state, tmp_path / "checkpoints" / "step_000001.pt")
    with pytest.raises(ValueError, match="older layout .* retrain it"):
        PolicyRunner.load(tmp_path)


def test_skill_oracle_returns_the_reference_skill_at_the_nearest_state():
    from training.evaluation.true_skill import SkillOracle

    states = np.zeros((40, 30))
    states[:, :9] = np.linspace(0, 1, 40)[:, None]  # the arm sweeps one way
    z = np.eye(40, 8)[np.minimum(np.arange(40) // 5, 7)]  # a skill per 5-frame stretch
    segments = [("kettle", 0, 20), ("microwave", 20, 40)]
    oracle = SkillOracle.from_references([(states, z, segments)], neighbours=1)
    # where frame 12 was (kettle): its skill, stretch 2
    np.testing.assert_allclose(oracle.skill(states[11:13], "kettle"), z[12])
    # the same arm pose asked for the microwave: the microwave's nearest frame (20, stretch 4)
    np.testing.assert_allclose(oracle.skill(states[11:13], "microwave"), z[20])
    with pytest.raises(ValueError, match="never do 'light switch'"):
        oracle.skill(states[:2], "light switch")


def test_progress_segments_follow_the_success_test_and_stay_done():
    from sim.tasks import TASKS
    from training.evaluation.true_skill import progress_segments

    states = np.zeros((30, 30))
    for name, start in (("kettle", 10), ("microwave", 22)):
        task = TASKS[name]
        states[start:, list(task.indices)] = task.goal  # done from frame `start` on
    states[25:, list(TASKS["kettle"].indices)] = 0.0  # the kettle knocked back: still done
    assert progress_segments(states, ["kettle", "microwave", "light switch"]) == [
        ("kettle", 0, 10),
        ("microwave", 10, 22),
        ("light switch", 22, 30),
    ]


def test_an_option_given_also_as_a_setting_is_merged_when_they_agree():
    from training.cli import config_overrides

    assert config_overrides(["steps=30", "sampler=ddim"], steps=30, seed=None) == {
        "steps": 30,
        "sampler": "ddim",
    }
    assert config_overrides(None, max_minutes=0.0) == {"max_minutes": 0.0}


def test_a_built_store_is_shared_and_a_locked_one_refused_by_name(
    tiny_reproduction, tiny_dataset, tiny_encoder, tmp_path
):
    """Policies trained side by side share one built store (read-only); a store another
    process writes to, which still lacks clips, is refused with the lock's message."""
    import shutil

    from retrieval.store import ClipStore
    from training.policy.prompts import build_play_store

    built = tmp_path / "built"
    shutil.copytree(tiny_reproduction / "stores" / "sphere-easy", built)
    with ClipStore(built) as writer:  # another run holding the writer
        build_play_store(tiny_encoder, tiny_dataset, "sphere-easy", built)
        dim = writer.dim
    empty = tmp_path / "empty"
    with ClipStore(empty, dim=dim):
        args = ["policy", "train", "--mode", "rhyme-ot", "--preset", "tiny", "--data", str(tiny_dataset)]
        args += ["--encoder", str(tiny_encoder), "--demonstrator", "sphere-easy", "--store", str(empty)]
        result = runner.invoke(app, [*args, "--out", str(tmp_path / "p"), "--steps", "2", "--quiet"])
    assert result.exit_code == 2 and "already open for writing" in result.output


def test_imagine_keep_prompts_only_the_surest_episodes_with_their_imagined_demo(
    tiny_dataset, tiny_encoder, tiny_reproduction, tmp_path
):
    """prepare_data leaves the imagined demo out for all but the surest share of episodes."""
    import math

    from training.policy.config import preset
    from training.policy.prompts import PROMPTS
    from training.policy.trainer import prepare_data

    cfg = preset("tiny").replace(mode="rhyme-ot", imagine_keep=0.5)
    store = tiny_reproduction / "stores" / "sphere-easy"
    data = prepare_data(cfg, tmp_path, tiny_dataset, tiny_encoder, "sphere-easy", store, None, False)
    answers = json.loads((tmp_path / PROMPTS / "imagined-ot.json").read_text())
    worst = {n: max(s["distance"] for s in answers[n]["segments"]) for n in data.names}
    kept = [n for n, z in zip(data.names, data.prompts["imagined"], strict=True) if z is not None]
    assert len(kept) == math.ceil(0.5 * len(data.names)) < len(data.names)
    assert max(worst[n] for n in kept) <= min(worst[n] for n in data.names if n not in kept)
    assert all(z is not None for z in data.prompts["robot"])
