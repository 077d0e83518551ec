"""Encoder losses: SwAV, time-contrastive (TCN), the optional OT task-alignment InfoNCE and
the optional embodiment-adversarial term.

All functions are pure: tensors in, scalar loss out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F


@torch.no_grad()
def sinkhorn_assignments(scores: torch.Tensor, epsilon: float = 0.03, iters: int = 3) -> torch.Tensor:
    """SwAV's equipartitioned soft codes for prototype scores ``[N, K]``.

    ``Q = exp(S / eps)`` (stabilised by subtracting the max), then alternately normalised so
    that every prototype gets mass ``1/K`` (columns) and every sample mass ``1/N`` (rows);
    ``iters`` rounds of both. Returned rows sum to 1 (each sample's code over prototypes).
    """
    q = torch.exp((scores - scores.max()) / epsilon).t()  # [K, N]
    q = q / q.sum()
    k, n = q.shape
    for _ in range(iters):
        q = q / q.sum(dim=1, keepdim=True) / k
        q = q / q.sum(dim=0, keepdim=True) / n
    return (q * n).t()


@torch.no_grad()
def balanced_codes(
    scores: torch.Tensor,
    groups: Sequence[slice] | None = None,
    epsilon: float = 0.03,
    iters: int = 3,
    queued: Sequence[torch.Tensor | None] | None = None,
) -> torch.Tensor:
    """``sinkhorn_assignments`` solved separately for each row range in ``groups`` (all rows if None).

    With one group per embodiment every embodiment must spread its own frames over all K
    prototypes; one problem over a mixed batch only asks that of the union, which two
    embodiments can satisfy by taking disjoint halves of the prototypes.

    ``queued[i]``: scores of earlier frames of group ``i`` (SwAV's queue) that join its
    balancing problem, so that a batch much smaller than ``K`` need not be spread one frame
    per prototype; only the batch rows' codes are returned.
    """
    if groups is None:
        groups = [slice(0, len(scores))]
    out = []
    for i, g in enumerate(groups):
        extra = queued[i] if queued is not None else None
        rows = scores[g]
        if extra is None or len(extra) == 0:
            out.append(sinkhorn_assignments(rows, epsilon, iters))
        else:
            out.append(sinkhorn_assignments(torch.cat([extra, rows]), epsilon, iters)[len(extra) :])
    return torch.cat(out)


def swav_loss(
    z1: torch.Tensor,
    z2: torch.Tensor,
    prototypes: torch.Tensor,
    temperature: float = 0.1,
    epsilon: float = 0.03,
    iters: int = 3,
    groups: Sequence[slice] | None = None,
    queues: Sequence[torch.Tensor | None] | None = None,
) -> torch.Tensor:
    """Swapped prediction between two views ``z1, z2 [N, D]`` (unit rows) of the same frames.

    With scores ``s_v = z_v C^T`` against unit prototypes ``C [K, D]``, codes
    ``q_v = Sinkhorn(s_v)`` (no gradient; balanced within each of ``groups`` when given, see
    ``balanced_codes``; the groups must tile the rows in order; ``queues[i]``, earlier
    embeddings of group ``i``, join its balancing problem) and predictions
    ``p_v = softmax(s_v / tau)``:

        L = -1/(2N) sum_n [ <q_2, log p_1> + <q_1, log p_2> ]
    """
    protos = F.normalize(prototypes, dim=1)
    s1, s2 = z1 @ protos.t(), z2 @ protos.t()
    queued = None if queues is None else [None if q is None else q @ protos.t() for q in queues]
    q1 = balanced_codes(s1, groups, epsilon, iters, queued)
    q2 = balanced_codes(s2, groups, epsilon, iters, queued)
    logp1, logp2 = F.log_softmax(s1 / temperature, dim=1), F.log_softmax(s2 / temperature, dim=1)
    return -0.5 * ((q2 * logp1).sum(1).mean() + (q1 * logp2).sum(1).mean())


def tcn_indices(
    length: int,
    pos_window: int,
    neg_window: int,
    negatives: int,
    gen: torch.Generator,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """For each anchor ``i`` in ``0..length-1``: a positive ``j`` with ``1 <= |i - j| <= pos_window``
    and ``negatives`` indices ``k`` with ``|i - k| >= neg_window`` (drawn with replacement).

    Returns ``(anchors [A], positives [A], negatives [A, negatives])`` over the anchors that have
    at least one valid negative (anchors without any are dropped).
    """
    idx = torch.arange(length)
    dist = (idx[:, None] - idx[None, :]).abs()
    pos_ok = (dist >= 1) & (dist <= pos_window)
    neg_ok = dist >= neg_window
    keep = neg_ok.any(1) & pos_ok.any(1)
    anchors = idx[keep]
    if len(anchors) == 0:
        raise ValueError(
            f"sequences of {length} frames have no frame {neg_window} or more apart; "
            "use more frames per sequence or a smaller negative window"
        )
    pos = torch.multinomial(pos_ok[keep].float(), 1, generator=gen)[:, 0]
    neg = torch.multinomial(neg_ok[keep].float(), negatives, replacement=True, generator=gen)
    return anchors, pos, neg


def time_contrastive_loss(
    z: torch.Tensor,
    pos_window: int = 4,
    neg_window: int = 12,
    negatives: int = 16,
    temperature: float = 0.1,
    gen: torch.Generator | None = None,
) -> torch.Tensor:
    """Time-contrastive InfoNCE on sequences ``z [B, L, D]`` (unit embeddings, or prototype scores).

    Each anchor ``z_i`` is pulled towards a nearby frame ``z_j`` (``|i-j| <= pos_window``) and
    pushed from ``negatives`` frames ``z_k`` of the same sequence with ``|i-k| >= neg_window``:

        L = -mean_i log( exp(<z_i, z_j>/tau) / (exp(<z_i, z_j>/tau) + sum_k exp(<z_i, z_k>/tau)) )
    """
    gen = gen if gen is not None else torch.Generator().manual_seed(0)
    _, length, _ = z.shape
    anchors, pos, neg = tcn_indices(length, pos_window, neg_window, negatives, gen)
    za = z[:, anchors]  # [B, A, D]
    sim_pos = (za * z[:, pos]).sum(-1, keepdim=True)  # [B, A, 1]
    sim_neg = (za.unsqueeze(2) * z[:, neg]).sum(-1)  # [B, A, negatives]
    logits = torch.cat([sim_pos, sim_neg], dim=-1) / temperature
    return -F.log_softmax(logits, dim=-1)[..., 0].mean()


def sinkhorn_ot(costs: torch.Tensor, reg: float = 0.05, iters: int = 20) -> torch.Tensor:
    """Differentiable entropic OT costs for a batch of cost matrices ``C [..., n, m]``.

    Uniform marginals ``a = 1/n``, ``b = 1/m``; log-domain Sinkhorn on the dual potentials:

        f_i <- eps log a_i - eps LSE_j((g_j - C_ij) / eps)
        g_j <- eps log b_j - eps LSE_i((f_i - C_ij) / eps)

    after ``iters`` rounds ``P_ij = exp((f_i + g_j - C_ij) / eps)`` and the result is the
    transport cost ``<P, C>`` (no entropy term), the quantity ``retrieval.distances.ot`` returns.
    Gradients flow through the unrolled iterations.
    """
    plan = transport_plan(costs, reg, iters)
    return (plan * costs).sum(dim=(-1, -2))


def task_alignment_loss(
    robot: torch.Tensor,
    demo: torch.Tensor,
    temperature: float = 0.1,
    reg: float = 0.05,
    iters: int = 20,
) -> torch.Tensor:
    """InfoNCE over negative OT distances between paired snippets ``robot, demo [P, n, D]`` (unit rows).

    ``d_ab = OT(robot_a, demo_b)`` with cost ``1 - <x, y>``; the pair ``(a, a)`` is the positive:

        L = -1/(2P) sum_a [ log softmax_b(-d_ab / tau)_a + log softmax_b(-d_ba / tau)_a ]
    """
    costs = 1.0 - torch.einsum("and,bmd->abnm", robot, demo)
    logits = -sinkhorn_ot(costs, reg, iters) / temperature  # [P, P]
    target = torch.arange(len(robot), device=logits.device)
    return 0.5 * (F.cross_entropy(logits, target) + F.cross_entropy(logits.t(), target))


def cross_embodiment_ot_loss(
    robot: torch.Tensor, demo: torch.Tensor, reg: float = 0.05, iters: int = 20
) -> torch.Tensor:
    """Entropic transport cost between one batch's robot and demonstrator windows (unit rows).

    ``robot [N, D]``, ``demo [M, D]``, cost ``C_ij = 1 - <r_i, d_j>``, uniform marginals:

        L = <P*, C>,   P* = argmin_{P in U(1/N, 1/M)} <P, C> - reg H(P)

    with ``P*`` from ``sinkhorn_ot``'s iterations and held fixed (detached), so the gradient
    pulls each window towards the other embodiment's windows it is transported to (the
    DeepJDOT-style alignment term) rather than reshaping the plan. Unpaired: the two sets are
    independent draws of play, never matched states.
    """
    costs = 1.0 - robot @ demo.t()
    with torch.no_grad():
        plan = transport_plan(costs.detach(), reg, iters)
    return (plan * costs).sum()


def cross_embodiment_nce_loss(
    robot: torch.Tensor,
    demo: torch.Tensor,
    sequence_length: int,
    temperature: float = 0.1,
    reg: float = 0.05,
    iters: int = 20,
) -> torch.Tensor:
    """Contrast each window against the other body's windows it is transported to (unit rows).

    ``robot [N, D]`` and ``demo [M, D]`` are rows of whole sequences, ``sequence_length`` rows
    each, in order. ``P*`` is the entropic plan of ``C = 1 - <r_i, d_j>`` (held fixed); each
    robot row's soft partners are its plan row renormalised, ``q_ij = N P*_ij``, and

        L_robot = -1/N sum_i sum_j q_ij log softmax_k(<r_i, x_k> / tau)_j

    with ``k`` over every demonstrator row and every robot row of *other* sequences (a window's
    own sequence is masked: it shares the window's scene). ``L_demo`` mirrors it with ``P*^T``
    and ``L = (L_robot + L_demo) / 2``. Unlike the plain transport cost it is scale-free: the
    partners must be nearer than the window's own embodiment, which is what k-NN purity asks.
    Unpaired: the partners come from the plan, never from matched states.
    """
    n, m = len(robot), len(demo)
    with torch.no_grad():
        plan = transport_plan(1.0 - robot.detach() @ demo.detach().t(), reg, iters)
    return 0.5 * (
        _partner_nce(robot, demo, n * plan, sequence_length, temperature)
        + _partner_nce(demo, robot, m * plan.t(), sequence_length, temperature)
    )


def _partner_nce(
    rows: torch.Tensor, others: torch.Tensor, partners: torch.Tensor, sequence_length: int, temperature: float
) -> torch.Tensor:
    """``-mean_i sum_j partners_ij log softmax([rows_i . others, rows_i . rows_(other sequences)] / tau)_j``."""
    seq = torch.arange(len(rows), device=rows.device) // sequence_length
    own = (rows @ rows.t()).masked_fill(seq.unsqueeze(0) == seq.unsqueeze(1), float("-inf"))
    logits = torch.cat([rows @ others.t(), own], dim=1) / temperature
    log_p = F.log_softmax(logits, dim=1)[:, : len(others)]
    return -(partners * log_p).sum(1).mean()


def transport_plan(costs: torch.Tensor, reg: float = 0.05, iters: int = 20) -> torch.Tensor:
    """The entropic plans ``P [..., n, m]`` of ``sinkhorn_ot`` (uniform marginals; see there)."""
    n, m = costs.shape[-2:]
    log_a, log_b = -math.log(n), -math.log(m)
    f = costs.new_zeros(costs.shape[:-1])
    g = costs.new_zeros(costs.shape[:-2] + (m,))
    for _ in range(iters):
        f = reg * log_a - reg * torch.logsumexp((g.unsqueeze(-2) - costs) / reg, dim=-1)
        g = reg * log_b - reg * torch.logsumexp((f.unsqueeze(-1) - costs) / reg, dim=-2)
    return torch.exp((f.unsqueeze(-1) + g.unsqueeze(-2) - costs) / reg)


class _ReverseGradient(torch.autograd.Function):
    """Identity forward; the gradient times ``-scale`` backward (Ganin & Lempitsky's GRL)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, scale: float) -> torch.Tensor:  # type: ignore[override]
        ctx.scale = scale
        return x.view_as(x)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):  # type: ignore[override]
        return -ctx.scale * grad, None


def reverse_gradient(x: torch.Tensor, scale: float) -> torch.Tensor:
    return _ReverseGradient.apply(x, scale)


def adversary_scale(step: int, warmup: int) -> float:
    """The reversal's weight at ``step``: ``2 / (1 + exp(-10 p)) - 1`` with ``p = step / warmup``
    (capped at 1), DANN's ramp, so the critic learns before it pushes the encoder."""
    if warmup <= 0:
        return 1.0
    return 2.0 / (1.0 + math.exp(-10.0 * min(1.0, step / warmup))) - 1.0


def embodiment_adversary_loss(logits: torch.Tensor, is_demonstrator: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy of a critic's embodiment logits ``[N]`` against labels ``[N]`` (0/1).

    The critic minimises it; the encoder, behind ``reverse_gradient``, maximises it, i.e.
    removes from ``z`` what tells the robot from the demonstrator. Only the embodiment is
    used, never a pairing, so the encoder stays unpaired.
    """
    return F.binary_cross_entropy_with_logits(logits, is_demonstrator.to(logits))
