"""Encoder losses: each decreases when optimised on a tiny batch; the torch Sinkhorn matches retrieval's."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from retrieval.distances.ot import sinkhorn_distances
from training.encoder.losses import (
    adversary_scale,
    balanced_codes,
    cross_embodiment_nce_loss,
    cross_embodiment_ot_loss,
    embodiment_adversary_loss,
    reverse_gradient,
    sinkhorn_assignments,
    sinkhorn_ot,
    swav_loss,
    task_alignment_loss,
    tcn_indices,
    time_contrastive_loss,
    transport_plan,
)


def _optimise(params: list[torch.Tensor], loss_fn, steps: int = 60, lr: float = 0.05) -> tuple[float, float]:
    opt = torch.optim.Adam(params, lr=lr)
    first = float(loss_fn().detach())
    for _ in range(steps):
        opt.zero_grad()
        loss = loss_fn()
        loss.backward()
        opt.step()
    return first, float(loss_fn().detach())


def test_swav_loss_decreases():
    torch.manual_seed(0)
    inputs = torch.randn(64, 16)
    noise = 0.1 * torch.randn(64, 16)
    net = torch.nn.Linear(16, 32)
    protos = torch.nn.Parameter(F.normalize(torch.randn(8, 32), dim=1))

    def loss():
        z1 = F.normalize(net(inputs), dim=1)
        z2 = F.normalize(net(inputs + noise), dim=1)
        return swav_loss(z1, z2, protos, temperature=0.1, epsilon=0.03, iters=3)

    first, last = _optimise([*net.parameters(), protos], loss)
    assert last < first - 0.1


def test_time_contrastive_loss_decreases():
    torch.manual_seed(0)
    raw = torch.nn.Parameter(torch.randn(3, 30, 16))

    def loss():
        return time_contrastive_loss(
            F.normalize(raw, dim=-1), 4, 12, 16, 0.1, torch.Generator().manual_seed(1)
        )

    first, last = _optimise([raw], loss)
    assert last < 0.5 * first


def test_task_alignment_loss_decreases():
    torch.manual_seed(0)
    robot = torch.nn.Parameter(torch.randn(6, 10, 16))
    demo = torch.nn.Parameter(torch.randn(6, 12, 16))

    def loss():
        return task_alignment_loss(F.normalize(robot, dim=-1), F.normalize(demo, dim=-1), 0.1, 0.05, 10)

    first, last = _optimise([robot, demo], loss, steps=40)
    assert last < 0.5 * first


def test_torch_sinkhorn_matches_retrieval_ot():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(12, 16))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    ys = rng.normal(size=(5, 9, 16))
    ys /= np.linalg.norm(ys, axis=-1, keepdims=True)
    expected = sinkhorn_distances(x.astype(np.float32), ys.astype(np.float32), reg=0.05)
    costs = 1 - torch.einsum("nd,bmd->bnm", torch.tensor(x), torch.tensor(ys))
    got = sinkhorn_ot(costs, reg=0.05, iters=500).numpy()
    np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-5)


def test_torch_sinkhorn_is_differentiable_and_batched():
    costs = torch.rand(2, 3, 7, 5, dtype=torch.float64, requires_grad=True)
    out = sinkhorn_ot(costs, reg=0.1, iters=20)
    assert out.shape == (2, 3)
    out.sum().backward()
    assert torch.isfinite(costs.grad).all() and costs.grad.abs().sum() > 0
    # Each batch element is solved on its own.
    np.testing.assert_allclose(
        out[1, 2].item(), sinkhorn_ot(costs[1, 2], reg=0.1, iters=20).item(), rtol=1e-10
    )


def test_sinkhorn_assignments_equipartition():
    torch.manual_seed(0)
    scores = F.normalize(torch.randn(256, 16), dim=1) @ F.normalize(torch.randn(8, 16), dim=1).t()
    q = sinkhorn_assignments(scores, epsilon=0.05, iters=50)
    np.testing.assert_allclose(q.sum(1).numpy(), 1.0, rtol=1e-4)
    np.testing.assert_allclose(q.sum(0).numpy(), 256 / 8, rtol=1e-2)


@pytest.mark.parametrize("length", [20, 40])
def test_tcn_indices_respect_windows(length):
    anchors, pos, neg = tcn_indices(length, 4, 12, 16, torch.Generator().manual_seed(0))
    d_pos = (anchors - pos).abs()
    assert ((d_pos >= 1) & (d_pos <= 4)).all()
    assert ((anchors[:, None] - neg).abs() >= 12).all()
    assert neg.shape == (len(anchors), 16)


def test_tcn_indices_reject_short_sequences():
    with pytest.raises(ValueError, match="frames"):
        tcn_indices(10, 4, 12, 16, torch.Generator().manual_seed(0))


def test_per_embodiment_balancing_makes_each_embodiment_use_every_prototype():
    """Two embodiments whose frames prefer disjoint halves of the prototypes: one balanced
    problem over the mixed batch lets each keep its half; one per embodiment spreads each
    embodiment over all of them (the reference's design)."""
    k, n = 8, 64
    gen = torch.Generator().manual_seed(0)
    scores = 0.02 * torch.randn(2 * n, k, generator=gen)
    scores[:n, : k // 2] += 0.3  # robot frames score high on prototypes 0-3
    scores[n:, k // 2 :] += 0.3  # demonstrator frames on 4-7
    robot, demo = slice(0, n), slice(n, 2 * n)
    mixed = balanced_codes(scores, None, epsilon=0.03, iters=3)
    split = balanced_codes(scores, [robot, demo], epsilon=0.03, iters=3)
    for codes, label in ((mixed, "mixed"), (split, "per embodiment")):
        assert torch.allclose(codes.sum(1), torch.ones(2 * n), atol=1e-4), label
    # Mixed: the robot's codes put almost nothing on the demonstrator's prototypes.
    assert mixed[robot, k // 2 :].sum(0).max() < 0.05 * n / k
    # Per embodiment: each embodiment's codes carry ~n / k on *every* prototype.
    for rows in (robot, demo):
        mass = split[rows].sum(0)
        assert torch.all(mass > 0.8 * n / k) and torch.all(mass < 1.2 * n / k), mass


def test_the_trainer_balances_each_embodiment_separately(monkeypatch):
    """``swav_balance="embodiment"`` hands swav_loss one row range per embodiment, in order."""
    from encoder_fixtures import synthetic_videos as _videos

    import training.encoder.trainer as trainer_mod
    from training.encoder.config import preset
    from training.encoder.data import TrainingData

    seen = []
    real = trainer_mod.swav_loss

    def spy(*args, **kwargs):
        seen.append(args[6] if len(args) > 6 else kwargs.get("groups"))
        return real(*args, **kwargs)

    monkeypatch.setattr(trainer_mod, "swav_loss", spy)
    data = TrainingData(_videos(3, 60, 0), _videos(4, 45, 1), "synthetic")
    for balance, expected in (("embodiment", [slice(0, 56), slice(56, 112)]), ("batch", None)):
        cfg = preset("tiny", swav_balance=balance)  # 4 sequences: 2 robot, 2 demo, 28 frames each
        trainer_mod.EncoderTrainer(cfg, data).train_step()
        assert seen[-1] == expected
    with pytest.raises(ValueError, match="swav_balance"):
        preset("tiny", swav_balance="per-frame")


def test_reverse_gradient_flips_and_scales_the_gradient_only():
    x = torch.randn(5, 3, requires_grad=True)
    y = reverse_gradient(x, 0.5)
    assert torch.equal(y, x)
    y.sum().backward()
    assert torch.allclose(x.grad, torch.full_like(x, -0.5))


def test_adversary_scale_ramps_from_zero_to_one():
    assert adversary_scale(0, 500) == 0.0
    assert 0.0 < adversary_scale(100, 500) < adversary_scale(250, 500) < 1.0
    assert adversary_scale(500, 500) == pytest.approx(2 / (1 + np.exp(-10)) - 1)
    assert adversary_scale(10_000, 500) == adversary_scale(500, 500)
    assert adversary_scale(3, 0) == 1.0


def test_the_critic_learns_the_embodiment_while_the_encoder_unlearns_it():
    """A critic behind the reversal separates two shifted clouds; the reversed gradient moves
    the clouds together (their mean gap shrinks) while the critic keeps minimising its loss."""
    gen = torch.Generator().manual_seed(0)
    robot = torch.randn(64, 4, generator=gen) + torch.tensor([2.0, 0, 0, 0])
    demo = torch.randn(64, 4, generator=gen) - torch.tensor([2.0, 0, 0, 0])
    labels = torch.cat([torch.zeros(64), torch.ones(64)])
    critic = torch.nn.Linear(4, 1)
    # The critic alone: it learns to tell the two apart.
    first, last = _optimise(
        list(critic.parameters()),
        lambda: embodiment_adversary_loss(critic(torch.cat([robot, demo])).squeeze(-1), labels),
    )
    assert last < first and last < 0.2
    # Encoder-side features behind the reversal: the loss gradient pushes them to confuse it.
    shift = torch.zeros(1, 4, requires_grad=True)
    gap_before = float((robot.mean(0) - demo.mean(0)).norm())
    opt = torch.optim.SGD([shift], lr=0.5)
    for _ in range(30):
        opt.zero_grad()
        moved = torch.cat([robot + shift, demo])
        embodiment_adversary_loss(critic(reverse_gradient(moved, 1.0)).squeeze(-1), labels).backward()
        opt.step()
    gap_after = float(((robot + shift).mean(0) - demo.mean(0)).norm())
    assert gap_after < 0.5 * gap_before


def test_transport_plan_has_uniform_marginals_and_prefers_cheap_pairs():
    costs = torch.rand(6, 4, generator=torch.Generator().manual_seed(0))
    plan = transport_plan(costs, reg=0.05, iters=200)
    assert torch.allclose(plan.sum(1), torch.full((6,), 1 / 6), atol=1e-4)
    assert torch.allclose(plan.sum(0), torch.full((4,), 1 / 4), atol=1e-4)
    # A permutation cost (0 on the matching, 1 elsewhere) is transported along the matching.
    perm = torch.tensor([2, 0, 3, 1])
    plan = transport_plan(1.0 - F.one_hot(perm, 4).float(), reg=0.05, iters=50)
    assert torch.equal(plan.argmax(1), perm)


def test_cross_embodiment_term_pulls_each_window_to_its_transported_partner():
    """Two bodies' windows at the same four states, the demonstrator's displaced off-manifold:
    optimising the term brings each demonstrator window to the robot window of its state (the
    cheapest plan pairs them), and the cost falls; the plan is held fixed, so no gradient
    reaches the plan's own iterations."""
    gen = torch.Generator().manual_seed(0)
    states = F.normalize(torch.randn(4, 8, generator=gen), dim=1)
    robot = states.repeat_interleave(8, 0)  # [32, 8], eight windows per state
    offset = 0.3 * F.normalize(torch.randn(1, 8, generator=gen), dim=1)
    demo_raw = (states.repeat_interleave(6, 0) + offset).clone().requires_grad_(True)  # [24, 8]

    def loss() -> torch.Tensor:
        return cross_embodiment_ot_loss(robot, F.normalize(demo_raw, dim=1), reg=0.05)

    first, last = _optimise([demo_raw], loss, steps=80, lr=0.02)
    assert last < 0.5 * first
    demo = F.normalize(demo_raw.detach(), dim=1)
    nearest_state = (demo @ states.t()).argmax(1)
    assert torch.equal(nearest_state, torch.arange(4).repeat_interleave(6))
    assert float((demo * states.repeat_interleave(6, 0)).sum(1).min()) > 0.99


@pytest.mark.parametrize("kind", ["ot", "nce"])
def test_the_trainer_ramps_the_cross_embodiment_term_in(kind):
    from encoder_fixtures import synthetic_videos as _videos

    from training.encoder.config import preset
    from training.encoder.data import TrainingData
    from training.encoder.trainer import EncoderTrainer

    data = TrainingData(_videos(3, 60, 0), _videos(4, 45, 1), "synthetic")
    trainer = EncoderTrainer(
        preset("tiny", cross_loss=kind, cross_weight=1.0, cross_start=2, cross_ramp=2), data
    )
    scales, crosses = [], []
    for _ in range(4):
        scales.append(trainer.cross_scale())
        crosses.append(trainer.train_step().cross)
    assert scales == [0.0, 0.0, 0.5, 1.0]
    assert crosses[:2] == [0.0, 0.0] and all(c > 0.0 for c in crosses[2:])
    with pytest.raises(ValueError, match="cross_weight"):
        preset("tiny", cross_weight=-1.0)
    with pytest.raises(ValueError, match="cross_loss"):
        preset("tiny", cross_loss="mmd")


def test_cross_embodiment_contrast_mixes_the_bodies_at_matching_states():
    """Two bodies' windows of the same four states, each body with its own offset (k-NN purity
    1.0): optimising the contrast mixes them (purity near chance) with every window's nearest
    other-body window at its own state."""
    from training.encoder.diagnostics import knn_purity

    gen = torch.Generator().manual_seed(1)
    states = F.normalize(torch.randn(4, 8, generator=gen), dim=1)
    labels = torch.arange(4).repeat(8)  # 4 sequences of 8 windows per body, every state in each
    bodies = [
        (states[labels] + 0.6 * F.normalize(torch.randn(1, 8, generator=gen), dim=1))
        .clone()
        .requires_grad_(True)
        for _ in range(2)
    ]

    def unit() -> list[torch.Tensor]:
        return [F.normalize(b + 0.02 * torch.randn(b.shape, generator=gen), dim=1) for b in bodies]

    before = knn_purity(*(u.detach().numpy() for u in unit()), k=5, n=32)
    _optimise(bodies, lambda: cross_embodiment_nce_loss(*unit(), sequence_length=8), steps=150, lr=0.02)
    robot, demo = (u.detach() for u in unit())
    assert before > 0.95
    assert knn_purity(robot.numpy(), demo.numpy(), k=5, n=32) < 0.7
    assert torch.equal(labels[(demo @ robot.t()).argmax(1)], labels)
