"""Training windows for the policy: observation history, action chunk, skill target, prompts.

A sample is a robot episode ``e`` and a step ``t`` (uniform over all steps of all
episodes, or weighted by ``PolicyData.step_weights``: ``start_weights``). It holds the observations at ``t - obs_horizon + 1 .. t`` and the actions at
``t .. t + pred_horizon - 1`` (indices clamped to the episode, i.e. the first observation
and the last action are repeated at the edges, as Diffusion Policy pads), the robot's own
embedding ``z_t`` as the skill target, and, for the first ``snapshot_rows`` rows (the ones
the skill transformer trains on), one prompt snapshot: a sorted random sample of
``snapshot`` frames (with replacement when shorter) of one of the episode's prompts. The
prompt sources take turns row by row, so every batch holds each source equally (an update
sees both the robot video and the imagined demo) at the cost of one transformer pass; a row
whose episode lacks its turn's source (``imagine_keep`` left its imagined demo out) is
prompted by the episode's own video.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from rhyme_data.dataset import KitchenDataset


@dataclass
class PolicyData:
    names: list[str]
    states: list[np.ndarray]  # [T, obs_dim] per episode
    actions: list[np.ndarray]  # [T, action_dim]
    skills: list[np.ndarray]  # [T, D] the robot's own embeddings
    prompts: dict[str, list[np.ndarray | None]]  # source -> per episode [T', D] (None: not this one)
    # Per episode, the other episodes of the same composition (for peer prompts); empty lists
    # when unknown.
    peers: list[list[int]] | None = None
    # Per episode, a sampling weight per step (start_weights); None: uniform over all steps.
    step_weights: list[np.ndarray] | None = None

    @property
    def lengths(self) -> np.ndarray:
        return np.array([len(s) for s in self.states])

    @functools.cached_property
    def flat(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(states, actions, skills, episode offsets, lengths)``, every episode end to end."""
        lengths = self.lengths
        offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        return (
            np.concatenate(self.states),
            np.concatenate(self.actions),
            np.concatenate(self.skills),
            offsets,
            lengths,
        )

    @functools.cached_property
    def step_cdf(self) -> np.ndarray | None:
        """Cumulative sampling weight over the flat steps (None: uniform)."""
        if self.step_weights is None:
            return None
        return np.cumsum(np.concatenate(self.step_weights), dtype=np.float64)


POLICY_ARRAYS = ("states", "actions")  # what a robot episode needs for either head


def robot_dims(data_dir) -> tuple[int, int]:
    """``(obs_dim, action_dim)`` of the dataset's robot episodes (the kitchen's are 30 and 9)."""
    for ep in KitchenDataset(data_dir).episodes("robot"):
        return int(ep.group["states"].shape[1]), int(ep.group["actions"].shape[1])
    raise ValueError(f"{data_dir}: no robot episodes to train a policy on")


def load_robot_episodes(
    data_dir, robot_embeddings: dict[str, np.ndarray], noisy: bool = True
) -> tuple[list, list, list, list]:
    """``(names, states, actions, skills)`` of every robot episode that has embeddings.

    ``noisy=False`` leaves out the DART episodes (``noise_sigma > 0``; docs/DATASETS.md).
    """
    names, states, actions, skills = [], [], [], []
    for ep in KitchenDataset(data_dir).episodes("robot"):
        if ep.path not in robot_embeddings:
            continue
        if not noisy and float(ep.group.attrs.get("noise_sigma", 0.0)) > 0:
            continue
        missing = [a for a in POLICY_ARRAYS if a not in ep.group]
        if missing:
            raise ValueError(
                f"{data_dir}: robot episode {ep.path} has no {', '.join(missing)} array; "
                f"a policy trains on {' and '.join(POLICY_ARRAYS)} [T, dim] per robot episode"
            )
        z = robot_embeddings[ep.path]
        s, a = ep["states"].astype(np.float32), ep["actions"].astype(np.float32)
        if not len(s) == len(a) == len(z):
            raise ValueError(f"{ep.path}: {len(s)} states, {len(a)} actions, {len(z)} embeddings")
        names.append(ep.path)
        states.append(s)
        actions.append(a)
        skills.append(z.astype(np.float32))
    if not names:
        raise ValueError(f"{data_dir}: no robot episodes with embeddings")
    return names, states, actions, skills


def skill_targets(z: np.ndarray, lookahead: int, segment_ends: Sequence[int] | None = None) -> np.ndarray:
    """The skill of each step of an episode: ``z[min(t + lookahead, cap_t)]`` for ``z [T, D]``.

    ``cap_t = T - 1``, or with ``segment_ends`` (the exclusive ends of the episode's
    consecutive task segments) the last frame of the segment that holds ``t``: the skill of
    a step late in a task is then that task's end, never the way to the next task.
    """
    if lookahead <= 0:
        return z
    t = np.arange(len(z))
    cap = np.full(len(z), len(z) - 1)
    if segment_ends is not None and len(segment_ends):
        ends = np.asarray(sorted(segment_ends))
        seg = np.searchsorted(ends, t, side="right")  # the segment whose end is the first > t
        inside = seg < len(ends)
        cap[inside] = np.minimum(ends[seg[inside]] - 1, len(z) - 1)
    return z[np.minimum(t + lookahead, cap)]


def skill_rule(cfg) -> tuple[int, bool]:
    """``(lookahead, within_segment)``: how a policy's config reads its skill targets off an
    episode's embeddings (``episode_skill_targets``); hashable, so oracles cache by it."""
    return cfg.skill_lookahead, cfg.lookahead_within_segment


def episode_skill_targets(
    z: np.ndarray, segments: Sequence[tuple], lookahead: int, within_segment: bool
) -> np.ndarray:
    """``skill_targets`` of one episode under a policy's rule (``segments``: its recorded
    ``(task, start, end)``, used when ``within_segment``)."""
    return skill_targets(z, lookahead, [int(s[2]) for s in segments] if within_segment else None)


def start_weights(
    first_segments: list[tuple[str, int] | None], lengths: np.ndarray, balance: float
) -> list[np.ndarray]:
    """Per-step sampling weights that lift rare first tasks to a share of the episode starts.

    ``first_segments[e]`` is ``(task, end)`` of episode ``e``'s first segment (None when
    unlabelled: weight 1 throughout). With ``S_k`` the first-segment steps of the episodes
    whose first task is ``k``, ``S = sum_k S_k`` and ``K`` first tasks, those steps get weight
    ``max(1, balance * (S / K) / S_k)``: each first task then holds at least ``balance`` of an
    even share of the start, and no task is sampled less than under uniform sampling.
    """
    steps: dict[str, int] = {}
    for seg in first_segments:
        if seg is not None:
            steps[seg[0]] = steps.get(seg[0], 0) + seg[1]
    even = sum(steps.values()) / max(1, len(steps))
    weights = []
    for seg, length in zip(first_segments, lengths, strict=True):
        w = np.ones(int(length))
        if seg is not None and balance > 0 and steps[seg[0]] > 0:
            w[: seg[1]] = max(1.0, balance * even / steps[seg[0]])
        weights.append(w)
    return weights


def composition_peers(tasks: list[tuple[str, ...]]) -> list[list[int]]:
    """For each episode, the indices of the other episodes with the same task sequence."""
    by_comp: dict[tuple[str, ...], list[int]] = {}
    for i, comp in enumerate(tasks):
        by_comp.setdefault(tuple(comp), []).append(i)
    return [[j for j in by_comp[tuple(comp)] if j != i] for i, comp in enumerate(tasks)]


def snapshot_indices(length: int, size: int, rng: np.random.Generator | None = None) -> np.ndarray:
    """Sorted frame indices of a prompt snapshot: random when ``rng`` is given, else evenly spaced."""
    if rng is None:
        return np.linspace(0, length - 1, size).round().astype(np.int64)
    return np.sort(rng.choice(length, size=size, replace=length < size))


def sample_batch(
    data: PolicyData,
    batch: int,
    obs_horizon: int,
    pred_horizon: int,
    snapshot: int,
    rng: np.random.Generator,
    snapshot_rows: int | None = None,
    peer_share: float = 0.0,
) -> dict[str, torch.Tensor]:
    """Windows for ``batch`` rows; snapshots (and their ``source``) for the first ``snapshot_rows``.

    With ``peer_share``, that share of the rows prompted by the robot's own video are
    prompted by another robot episode of the same composition instead (``data.peers``).
    """
    snapshot_rows = batch if snapshot_rows is None else snapshot_rows
    robot_source = list(data.prompts).index("robot") if "robot" in data.prompts else -1
    states, actions, skills, offsets, lengths = data.flat
    cdf = data.step_cdf
    if cdf is None:
        flat = rng.integers(0, lengths.sum(), size=batch)
    else:
        flat = np.minimum(np.searchsorted(cdf, rng.random(batch) * cdf[-1], side="right"), len(cdf) - 1)
    ep_idx = np.searchsorted(np.cumsum(lengths), flat, side="right")
    t_idx = flat - offsets[ep_idx]
    start, last = offsets[ep_idx][:, None], (lengths[ep_idx] - 1)[:, None]

    def window(steps: np.ndarray) -> np.ndarray:  # [B, len(steps)] flat rows, clamped to each episode
        return start + np.clip(t_idx[:, None] + steps, 0, last)

    snaps, used = [], []
    sources = list(data.prompts.values())
    for row, e in enumerate(ep_idx[:snapshot_rows]):
        src = row % len(sources)
        prompt = sources[src][e]
        if prompt is None:  # a source this episode lacks (imagine_keep): its own video instead
            src, prompt = robot_source, sources[robot_source][e]
        peers = data.peers[e] if data.peers else []
        if src == robot_source and peers and peer_share > 0 and rng.random() < peer_share:
            prompt = sources[src][peers[rng.integers(len(peers))]]
        snaps.append(prompt[snapshot_indices(len(prompt), snapshot, rng)])
        used.append(src)
    return {
        "obs": torch.from_numpy(states[window(np.arange(1 - obs_horizon, 1))]),
        "actions": torch.from_numpy(actions[window(np.arange(pred_horizon))]),
        "skill": torch.from_numpy(skills[flat]),
        "snapshot": torch.from_numpy(np.stack(snaps)),
        "source": torch.tensor(used, dtype=torch.int64),
    }
