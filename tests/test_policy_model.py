"""The policy's parts: noise schedule, samplers, U-Net, heads, normalisers, features, snapshots; and
both heads overfitting one episode."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from training.policy.config import PolicyConfig, preset
from training.policy.data import (
    PolicyData,
    episode_skill_targets,
    sample_batch,
    skill_targets,
    snapshot_indices,
    start_weights,
)
from training.policy.diffusion import NoiseSchedule, cosine_alpha_bars
from training.policy.features import ObservationFeatures
from training.policy.model import PromptPolicy
from training.policy.normalizer import StandardNormalizer
from training.policy.runner import Execution, PolicyRunner, PromptSession
from training.policy.skill_transformer import SkillAlignmentTransformer
from training.policy.trainer import PolicyTrainer, warmup_cosine
from training.policy.unet import ConditionalUnet1D


def test_cosine_schedule_is_monotone_and_ends_near_pure_noise():
    abar = cosine_alpha_bars(60)
    assert abar.shape == (60,)
    assert torch.all(abar[1:] < abar[:-1])
    assert 0.99 < abar[0] < 1.0 and abar[-1] < 1e-3


def test_ddim_timesteps_are_descending_subsets():
    sched = NoiseSchedule(60)
    assert sched.timesteps(60) == list(range(59, -1, -1))
    ts = sched.timesteps(10)
    assert len(ts) == 10 and ts == sorted(ts, reverse=True) and ts[-1] == 0 and ts[0] < 60


def test_samplers_recover_a_known_x0_with_the_true_noise_predictor():
    """With the exact eps of a fixed x0, ancestral DDPM and DDIM land on x0 at any step count."""
    sched = NoiseSchedule(60)
    x0 = torch.rand(3, 16, 9) * 1.6 - 0.8
    abars = sched.alpha_bars

    def true_eps(x, t):
        a = abars[t[0]].float()
        return (x - a.sqrt() * x0) / (1 - a).sqrt()

    for method in ("ddpm", "ddim"):
        for steps in (60, 10, 3):
            gen = torch.Generator().manual_seed(0)
            out = sched.sample(true_eps, tuple(x0.shape), steps, generator=gen, method=method)
            assert torch.allclose(out, x0, atol=1e-4), (method, steps)


def test_samplers_differ_and_unknown_ones_are_rejected():
    sched = NoiseSchedule(60)
    eps = lambda x, t: torch.zeros_like(x)  # noqa: E731  (a model that predicts no noise)
    draws = {
        m: sched.sample(eps, (2, 16, 9), 10, generator=torch.Generator().manual_seed(0), method=m)
        for m in ("ddpm", "ddim")
    }
    assert not torch.allclose(draws["ddpm"], draws["ddim"])  # ancestral steps add fresh noise
    with pytest.raises(ValueError, match="unknown sampler"):
        sched.sample(eps, (1, 16, 9), 10, method="euler")
    with pytest.raises(ValueError, match="unknown sampler"):
        PolicyConfig(sampler="euler")


def test_unet_keeps_shape_and_uses_its_condition():
    net = ConditionalUnet1D(9, cond_dim=12, dims=(16, 32, 64), timestep_dim=16)
    x, t = torch.randn(4, 16, 9), torch.randint(0, 60, (4,))
    c1, c2 = torch.zeros(4, 12), torch.ones(4, 12)
    out = net(x, t, c1)
    assert out.shape == x.shape
    assert not torch.allclose(out, net(x, t, c2))


def test_skill_transformer_equals_a_full_pre_norm_encoder():
    """Reading out only the observation token in the last block changes no number."""
    torch.manual_seed(0)
    sat = SkillAlignmentTransformer(12, 16, 9, 32, 3, 4, 0.0).eval()
    layer = torch.nn.TransformerEncoderLayer(
        32, 4, 128, dropout=0.0, activation="gelu", batch_first=True, norm_first=True
    )
    full = torch.nn.TransformerEncoder(layer, 3, enable_nested_tensor=False).eval()
    full.load_state_dict(sat.encoder.state_dict())
    obs, prompt = torch.randn(5, 12), torch.randn(5, 9, 16)
    with torch.no_grad():
        tokens = torch.cat([sat.obs_proj(obs)[:, None], sat.prompt_proj(prompt)], dim=1) + sat.position
        expected = torch.nn.functional.normalize(sat.head(sat.norm(full(tokens)[:, 0])), dim=-1)
        torch.testing.assert_close(sat(obs, prompt), expected, atol=1e-6, rtol=1e-5)


def test_standard_normalizer_round_trip_and_constant_dims():
    data = np.random.default_rng(0).normal(3.0, 0.2, size=(1000, 3)).astype(np.float32)
    data[:, 2] = 5.0  # a joint that never moves
    norm = StandardNormalizer(3).fit(data)
    x = torch.from_numpy(data)
    y = norm.normalize(x)
    assert torch.allclose(y[:, :2].mean(0), torch.zeros(2), atol=1e-4)
    assert torch.allclose(y[:, :2].std(0), torch.ones(2), atol=1e-2)
    assert torch.allclose(y[:, 2], torch.zeros(1000))  # centred, not stretched
    assert torch.allclose(norm.unnormalize(y), x, atol=1e-5)
    assert torch.allclose(norm.lo, y.min(0).values) and torch.allclose(norm.hi, y.max(0).values)
    with pytest.raises(ValueError, match="no data"):
        StandardNormalizer(3).fit(np.zeros((0, 3)))


def test_observation_features_are_state_and_standardised_velocity():
    rng = np.random.default_rng(0)
    states = [np.cumsum(rng.normal(0, 0.01, (50, 4)), axis=0).astype(np.float32) + 1.0 for _ in range(3)]
    feats = ObservationFeatures(4, 2).fit(states)
    assert feats.dim == 8
    s = torch.from_numpy(states[0])
    out = feats(torch.stack([s[:-1], s[1:]], dim=1))  # histories (o_{t-1}, o_t)
    torch.testing.assert_close(out[:, :4], feats.state.normalize(s[1:]))
    torch.testing.assert_close(out[:, 4:], feats.velocity.normalize(s[1:] - s[:-1]))
    assert 0.5 < float(out[:, 4:].std()) < 1.5  # velocities at unit scale, not ~0.01
    still = feats(torch.stack([s[:1], s[:1]], dim=1))  # a repeated first observation: no motion
    torch.testing.assert_close(still[:, 4:], feats.velocity.normalize(torch.zeros(1, 4)))


def test_snapshot_indices_sorted_and_deterministic_without_rng():
    assert list(snapshot_indices(5, 5)) == [0, 1, 2, 3, 4]
    idx = snapshot_indices(300, 100)
    assert idx[0] == 0 and idx[-1] == 299 and np.all(np.diff(idx) > 0)
    rnd = snapshot_indices(30, 100, np.random.default_rng(0))  # shorter prompt: with replacement
    assert len(rnd) == 100 and np.all(np.diff(rnd) >= 0) and rnd.max() < 30


def test_skill_targets_look_ahead_within_the_episode():
    z = np.arange(10, dtype=np.float32)[:, None].repeat(3, 1)
    assert skill_targets(z, 0) is z
    shifted = skill_targets(z, 4)
    assert shifted[:, 0].tolist() == [4, 5, 6, 7, 8, 9, 9, 9, 9, 9]
    with pytest.raises(ValueError, match="skill_lookahead"):
        PolicyConfig(skill_lookahead=-1)


def test_batch_windows_are_clamped_slices_of_one_episode():
    lengths = [1, 5, 40]
    # state (e, t, ...), action (e, t, ...), skill (e, t): every value says where it came from
    states = [np.array([[e, t] + [0] * 28 for t in range(n)], np.float32) for e, n in enumerate(lengths)]
    actions = [s[:, :9].copy() for s in states]
    skills = [s[:, :4].copy() for s in states]
    data = PolicyData(["a", "b", "c"], states, actions, skills, {"robot": skills})
    batch = sample_batch(data, 200, 2, 16, 4, np.random.default_rng(0), snapshot_rows=8)
    for obs, act, skill in zip(
        batch["obs"].numpy(), batch["actions"].numpy(), batch["skill"].numpy(), strict=True
    ):
        e, t = int(skill[0]), int(skill[1])
        last = lengths[e] - 1
        assert obs[:, 0].tolist() == [e, e] and obs[:, 1].tolist() == [max(t - 1, 0), t]
        assert act[:, 0].tolist() == [e] * 16 and act[:, 1].tolist() == [min(t + k, last) for k in range(16)]
    assert batch["snapshot"].shape == (8, 4, 4)


def test_an_episode_without_an_imagined_demo_is_prompted_by_its_own_video():
    states = [np.zeros((10, 30), np.float32) + e for e in range(2)]
    skills = [np.full((10, 3), e, np.float32) for e in range(2)]
    imagined = [np.full((6, 3), 7.0, np.float32), None]  # episode 1's demo was left out
    data = PolicyData(
        ["a", "b"], states, [s[:, :9] for s in states], skills, {"robot": skills, "imagined": imagined}
    )
    batch = sample_batch(data, 400, 2, 4, 5, np.random.default_rng(0))
    episode = batch["skill"][:, 0].long()
    source = batch["source"]
    value = batch["snapshot"][:, 0, 0]
    assert torch.all(source[episode == 1] == 0) and torch.all(value[episode == 1] == 1.0)
    from_a = episode == 0
    assert set(source[from_a].tolist()) == {0, 1}  # both sources still take turns for episode 0
    assert torch.all(value[from_a & (source == 1)] == 7.0) and torch.all(value[from_a & (source == 0)] == 0.0)


def test_confident_episodes_keep_the_lowest_worst_segment_distance():
    from training.policy.prompts import confident_episodes

    answers = {
        "e1": {"segments": [{"distance": 0.1}, {"distance": 0.9}]},  # one bad segment: worst 0.9
        "e2": {"segments": [{"distance": 0.4}, {"distance": 0.5}]},
        "e3": {"segments": [{"distance": 0.3}, {"distance": 0.3}]},
        "e4": {"segments": [{"distance": 0.6}]},
    }
    assert confident_episodes(answers, 0.5) == {"e3", "e2"}
    assert confident_episodes(answers, 0.6) == {"e3", "e2", "e4"}  # ceil(2.4)
    assert confident_episodes(answers, 1.0) == set(answers)
    with pytest.raises(ValueError, match="keep"):
        confident_episodes(answers, 0.0)
    with pytest.raises(ValueError, match="imagine_keep"):
        PolicyConfig(imagine_keep=1.5)


def test_start_weights_lift_rare_first_tasks_to_an_even_share():
    # 3 episodes start with "a" (10 first-segment steps each), 1 with "b" (6), 1 unlabelled
    firsts = [("a", 10)] * 3 + [("b", 6), None]
    lengths = np.array([20, 20, 20, 12, 8])
    w = start_weights(firsts, lengths, 1.0)
    assert [len(x) for x in w] == lengths.tolist()
    assert np.all(w[0] == 1) and np.all(w[4] == 1)  # common start and unlabelled: unchanged
    assert w[3][:6].sum() == pytest.approx((30 + 6) / 2) and np.all(w[3][6:] == 1)
    assert all(np.all(x == 1) for x in start_weights(firsts, lengths, 0.0))
    with pytest.raises(ValueError, match="start_balance"):
        PolicyConfig(start_balance=1.5)


def test_weighted_batches_follow_the_step_weights():
    states = [np.zeros((10, 30), np.float32) + e for e in range(2)]
    skills = [np.stack([np.full(10, e), np.arange(10)], 1).astype(np.float32) for e in range(2)]
    weights = [np.ones(10), np.r_[np.full(2, 9.0), np.zeros(8)]]  # episode 1: only steps 0-1
    data = PolicyData(
        ["a", "b"], states, [s[:, :9] for s in states], skills, {"robot": skills}, None, weights
    )
    rows = sample_batch(data, 4000, 2, 4, 2, np.random.default_rng(0), snapshot_rows=2)["skill"].numpy()
    from_b = rows[rows[:, 0] == 1]
    assert set(from_b[:, 1].tolist()) <= {0.0, 1.0}
    assert len(from_b) / len(rows) == pytest.approx(18 / 28, abs=0.03)


def test_warmup_cosine():
    assert warmup_cosine(0, 10, 100) == 0.1
    assert warmup_cosine(9, 10, 100) == 1.0
    assert abs(warmup_cosine(100, 10, 100)) < 1e-12


def _one_episode(T: int = 48, D: int = 16, seed: int = 0) -> PolicyData:
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, T)[:, None]
    actions = np.sin(2 * np.pi * t * np.arange(1, 10) / 3 + np.arange(9)).astype(np.float32)
    states = np.concatenate([actions, np.cumsum(rng.normal(0, 0.05, (T, 21)), axis=0)], 1).astype(np.float32)
    skills = rng.normal(size=(T, D)).astype(np.float32)
    skills = np.cumsum(skills, axis=0)
    skills /= np.linalg.norm(skills, axis=1, keepdims=True)
    return PolicyData(["ep"], [states], [actions], [skills], {"robot": [skills]})


@pytest.mark.parametrize(("head", "steps", "tolerance"), [("chunk", 400, 0.05), ("diffusion", 600, 0.1)])
def test_policy_overfits_a_single_episode(head, steps, tolerance):
    data = _one_episode()
    cfg = preset(
        "tiny",
        head=head,
        emb_dim=16,
        steps=steps,
        lr=1e-3,
        warmup_steps=20,
        batch_size=32,
        sat_batch_size=16,
        snapshot=16,
        threads=1,
        unet_dims=(64, 128),
        mlp_width=128,
    )
    trainer = PolicyTrainer(cfg, data)
    first = trainer.train_step()
    for _ in range(cfg.steps - 1):
        last = trainer.train_step()
    assert last["head"] < 0.3 * first["head"]
    assert last["skill"] < 0.3 * first["skill"]
    # Chunks (diffusion: the full 60-step DDPM) reproduce the episode's actions at random windows.
    model = trainer.model.eval()
    batch = sample_batch(data, 16, cfg.obs_horizon, cfg.pred_horizon, cfg.snapshot, np.random.default_rng(1))
    actions, z_hat = model.act(
        batch["obs"], batch["snapshot"], generator=torch.Generator().manual_seed(0), inference_steps=60
    )
    span = torch.from_numpy(data.actions[0].max(0) - data.actions[0].min(0))
    err = ((actions - batch["actions"]).abs() / span).mean()
    assert err < tolerance, float(err)
    assert torch.nn.functional.cosine_similarity(z_hat, batch["skill"]).mean() > 0.8
    # The true skill given directly drives the same head.
    direct = model.act_with_skill(
        batch["obs"], batch["skill"], generator=torch.Generator().manual_seed(0), inference_steps=60
    )
    assert ((direct - batch["actions"]).abs() / span).mean() < tolerance


def test_session_validates_and_returns_chunks(tmp_path):
    cfg = PolicyConfig(**{**preset("tiny").to_dict(), "emb_dim": 8, "snapshot": 10})
    runner = PolicyRunner(PromptPolicy(cfg), step=0, meta={}, path=tmp_path)
    session = runner.new_session(np.random.default_rng(0).normal(size=(25, 8)))
    assert isinstance(session, PromptSession)
    chunk = session.step(np.zeros(30))
    assert chunk.shape == (cfg.action_horizon, 9) and chunk.dtype == np.float32
    assert session.step(np.zeros((3, 30))).shape == (cfg.action_horizon, 9)
    for bad in (np.zeros(29), np.full(30, np.nan), np.zeros((0, 30))):
        try:
            session.step(bad)
        except ValueError as exc:
            assert "observation" in str(exc)
        else:
            raise AssertionError(f"accepted {bad.shape}")
    for prompt in (np.zeros((0, 8)), np.zeros((5, 7)), np.full((5, 8), np.inf)):
        try:
            runner.new_session(prompt)
        except ValueError as exc:
            assert "prompt" in str(exc)
        else:
            raise AssertionError("accepted a bad prompt")


def test_runner_loads_ema_weights_and_overrides_inference_steps(tmp_path):
    from training.runs import save_checkpoint

    cfg = preset("tiny", emb_dim=16, snapshot=16, steps=3)
    trainer = PolicyTrainer(cfg, _one_episode())
    for _ in range(3):
        trainer.train_step()
    save_checkpoint(tmp_path, trainer.state({"demonstrator": "sphere-easy"}), keep=2)
    runner = PolicyRunner.load(tmp_path)
    assert runner.step == 3 and runner.meta["demonstrator"] == "sphere-easy"
    assert runner.cfg.inference_steps == cfg.inference_steps
    for a, b in zip(runner.model.parameters(), trainer.ema.parameters(), strict=True):
        assert torch.equal(a, b)
    assert PolicyRunner.load(tmp_path, execution=Execution(inference_steps=2)).cfg.inference_steps == 2
    shorter = PolicyRunner.load(tmp_path, execution=Execution(action_horizon=4))
    assert shorter.cfg.action_horizon == 4 and shorter.cfg.inference_steps == cfg.inference_steps
    assert shorter.new_session(np.zeros((5, 16), np.float32)).step(np.zeros(30, np.float32)).shape == (4, 9)
    for bad, field in (
        (Execution(inference_steps=0), "inference_steps"),
        (Execution(action_horizon=17), "action_horizon"),
    ):
        with pytest.raises(ValueError, match=field):
            PolicyRunner.load(tmp_path, execution=bad)


def test_skill_targets_stop_at_the_end_of_the_current_segment():
    z = np.arange(20, dtype=np.float32)[:, None]
    clamped = skill_targets(z, 4, segment_ends=[6, 12, 20])
    # frame 1 -> 5 (inside [0, 6)); frame 3 -> 5 (its segment's last frame, not 7); 10 -> 11; 18 -> 19
    assert clamped[[1, 3, 5, 6, 10, 18], 0].tolist() == [5, 5, 5, 10, 11, 19]
    # frames after the last recorded end fall back to the episode's end
    assert skill_targets(z, 4, segment_ends=[10])[[8, 12, 17], 0].tolist() == [9, 16, 19]

    # an episode's rule: its recorded segments' ends only when the policy asks for the clamp
    segments = [("kettle", 0, 6), ("microwave", 6, 12), ("light switch", 12, 20)]
    assert episode_skill_targets(z, segments, 4, True)[3, 0] == 5
    assert episode_skill_targets(z, segments, 4, False)[3, 0] == 7
    assert PolicyConfig().lookahead_within_segment is False
