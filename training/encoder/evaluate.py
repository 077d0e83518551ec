"""Retrieval evaluation of an encoder (the paper's Q3): does sequence-level OT find the right
demonstrator clip for a robot task segment where TCC and frame-level similarity fail?

Queries are the robot episodes' task segments (from their segment labels); for a
demonstrator whose clips do two tasks at once (sphere-hard) a query is a robot window
covering two consecutive segments and its label is that pair of tasks. The pool is the
demonstrator's play clips, labelled by their task sets (labels used here only). Every
sequence is resampled to ``frames`` evenly spaced frames (as Imagine-Demo does), then each
query retrieves the top-1 clip by

* ``ot``: min entropic OT cost, cost ``1 - <x, y>`` (``retrieval.distances.ot``, reg 0.05);
* ``tcc``: min TCC cycle-back distance (``retrieval.distances.tcc``, temperature 0.1);
* ``frame_centroid``: max cosine between the normalised mean embeddings;
* ``frame_best``: max cosine over all frame pairs.

A hit is a clip whose task set equals the query's; top-1 accuracy is the share of hits.
``clip_separability`` is the same OT top-1 among the demonstrator's own clips, each left out
of the pool it queries: how well the encoder tells that embodiment's clips apart at all, which
cross-embodiment retrieval rarely beats (an encoder can align embodiments well and still map
two tasks' clips onto one another).
Beside the accuracies each demonstrator gets the alignment diagnostics of
``training.encoder.diagnostics`` (k-NN embodiment purity, paired-frame match, prototype
overlap and span) and the run's final SwAV loss against ``ln K``.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from retrieval.distances.ot import sinkhorn_distances
from retrieval.distances.tcc import tcc_distances
from retrieval.resample import resample_frames
from rhyme_data.dataset import KitchenDataset
from training.encoder.diagnostics import embodiment_figures, paired_match

METHODS = ("ot", "tcc", "frame_centroid", "frame_best")


@dataclass
class Queries:
    sequences: list[np.ndarray]  # [T_i, D]
    labels: list[frozenset[str]]
    sources: list[tuple[str, int, int]]  # (episode path, start, end)


def clip_task_arity(ds: KitchenDataset, demonstrator: str) -> int:
    """How many tasks the demonstrator's clips do at once (max over clips)."""
    return max((len(set(ep.tasks)) for ep in ds.episodes("play", demonstrator)), default=1)


def robot_queries(ds: KitchenDataset, robot: dict[str, np.ndarray], tasks_per_query: int) -> Queries:
    """Windows of ``tasks_per_query`` consecutive task segments of every robot episode."""
    out = Queries([], [], [])
    for ep in ds.episodes("robot"):
        z = robot[ep.path]
        segs = sorted(ep.segments, key=lambda s: s[1])
        for k in range(len(segs) - tasks_per_query + 1):
            group = segs[k : k + tasks_per_query]
            start, end = group[0][1], group[-1][2]
            if end - start < 2:
                continue
            out.sequences.append(z[start:end])
            out.labels.append(frozenset(task for task, _, _ in group))
            out.sources.append((ep.path, start, end))
    return out


def retrieval_distances(queries: list[np.ndarray], pool: np.ndarray) -> dict[str, np.ndarray]:
    """``{method: [Q, B]}`` scores where lower is better, for resampled queries ``[F, D]`` and pool ``[B, F, D]``."""
    centroids = pool.mean(1)
    centroids /= np.linalg.norm(centroids, axis=1, keepdims=True)
    flat = pool.reshape(-1, pool.shape[-1])
    out: dict[str, list[np.ndarray]] = {m: [] for m in METHODS}
    for q in queries:
        out["ot"].append(sinkhorn_distances(q, pool))
        out["tcc"].append(tcc_distances(q, pool))
        c = q.mean(0)
        out["frame_centroid"].append(-(centroids @ (c / np.linalg.norm(c))))
        out["frame_best"].append(-(flat @ q.T).max(1).reshape(len(pool), -1).max(1))
    return {m: np.stack(v) for m, v in out.items()}


def evaluate_demonstrator(
    ds: KitchenDataset,
    robot: dict[str, np.ndarray],
    play: dict[str, np.ndarray],
    demonstrator: str,
    frames: int = 30,
    max_queries: int | None = None,
    seed: int = 0,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Top-1 accuracies for one demonstrator, and the raw material for the figures."""
    arity = clip_task_arity(ds, demonstrator)
    queries = robot_queries(ds, robot, arity)
    if max_queries is not None and len(queries.sequences) > max_queries:
        keep = np.sort(np.random.default_rng(seed).choice(len(queries.sequences), max_queries, replace=False))
        queries = Queries(
            *([getattr(queries, f)[i] for i in keep] for f in ("sequences", "labels", "sources"))
        )
    clips = list(ds.episodes("play", demonstrator))
    if not clips or not queries.sequences:
        raise ValueError(
            f"nothing to evaluate for {demonstrator}: {len(queries.sequences)} queries, {len(clips)} clips"
        )
    clip_labels = [frozenset(ep.tasks) for ep in clips]
    pool = np.stack([resample_frames(play[ep.path], frames) for ep in clips])
    qs = [resample_frames(q, frames) for q in queries.sequences]
    scores = retrieval_distances(qs, pool)
    result: dict[str, Any] = {}
    for method, s in scores.items():
        best = s.argmin(1)
        result[method] = float(
            np.mean([clip_labels[b] == lab for b, lab in zip(best, queries.labels, strict=True)])
        )
    result["clip_separability"] = clip_separability(pool, clip_labels)
    result["queries"] = len(qs)
    result["clips"] = len(clips)
    result["tasks_per_query"] = arity
    # Which task OT retrieves for each query task: a systematic swap (robot A -> clip of B)
    # teaches an imagined-pair policy the swap, unlike scattered misses.
    confusion: dict[str, Counter[str]] = defaultdict(Counter)
    for b, lab in zip(scores["ot"].argmin(1), queries.labels, strict=True):
        confusion[label_name(lab)][label_name(clip_labels[b])] += 1
    result["ot_confusion"] = {q: dict(row.most_common()) for q, row in sorted(confusion.items())}
    extra = {"ot_costs": scores["ot"], "query_labels": queries.labels, "clip_labels": clip_labels}
    return result, extra


def clip_separability(pool: np.ndarray, labels: list[frozenset[str]]) -> float:
    """Leave-one-out OT top-1 of clips ``[B, F, D]`` among themselves: the share whose nearest
    other clip (min entropic OT cost, as ``ot``) has the same task set."""
    hits = []
    for i, clip in enumerate(pool):
        cost = sinkhorn_distances(clip, pool)
        cost[i] = np.inf
        hits.append(labels[int(cost.argmin())] == labels[i])
    return float(np.mean(hits))


def worst_confusions(confusion: dict[str, dict[str, int]]) -> dict[str, tuple[str | None, float]]:
    """Per query task of an OT confusion: its most frequent wrong task and that share of its segments."""
    out: dict[str, tuple[str | None, float]] = {}
    for task, row in confusion.items():
        wrong = [(n, other) for other, n in row.items() if other != task]
        out[task] = (max(wrong)[1], max(wrong)[0] / sum(row.values())) if wrong else (None, 0.0)
    return out


def alignment_of_run(
    run: str | Path,
    ds: KitchenDataset,
    robot: dict[str, np.ndarray],
    play: dict[str, np.ndarray],
    paired: dict[str, np.ndarray],
    demonstrator: str,
    raw: tuple[dict[str, np.ndarray], dict[str, np.ndarray]] | None = None,
) -> dict[str, Any]:
    """The ``diagnostics`` module's figures for one demonstrator, plus the run's last SwAV loss.

    ``raw`` (robot, play) are the unwhitened embeddings of whitened ones: the prototype
    figures and the centroid cosine are taken from them, since the prototypes live in phi's
    own space and whitened clouds are centred (their means are zero by construction).
    """
    import math

    from training.encoder.model import load_encoder
    from training.runs import METRICS, read_metrics

    model, cfg, _ = load_encoder(run)
    protos = model.prototypes.detach().numpy()
    robot_frames = np.concatenate(list(robot.values()))
    play_frames = np.concatenate(list(play.values()))
    out = alignment_diagnostics(robot_frames, play_frames, protos)
    if raw is not None:
        raw_figures = alignment_diagnostics(*(np.concatenate(list(r.values())) for r in raw), protos)
        out.update({k: v for k, v in raw_figures.items() if k.startswith(("prototype", "centroid"))})
    pairs = paired_episodes(ds, robot, paired, demonstrator)
    out["paired_match"] = round(paired_match(*pairs), 4) if pairs[0] else None
    rows = read_metrics(Path(run) / METRICS)
    out["swav_loss_final"] = round(float(rows[-1]["swav"]), 4) if rows else None
    out["ln_k"] = round(math.log(cfg.prototypes), 4)
    return out


def alignment_diagnostics(robot_frames: np.ndarray, demo_frames: np.ndarray, prototypes: np.ndarray) -> dict:
    """``diagnostics.embodiment_figures`` of two embodiments' frames, rounded for the report."""
    return {k: round(v, 4) for k, v in embodiment_figures(robot_frames, demo_frames, prototypes).items()}


def paired_episodes(
    ds: KitchenDataset, robot: dict[str, np.ndarray], paired: dict[str, np.ndarray], demonstrator: str
) -> tuple[list, list]:
    """``(robot pairs, demonstrator pairs)`` as ``(z, segments)`` lists for ``paired_match``."""
    robot_eps = {ep.path.rsplit("/", 1)[-1]: ep for ep in ds.episodes("robot")}
    r_out, d_out = [], []
    for ep in ds.episodes("paired", demonstrator):
        key = ep.path.rsplit("/", 1)[-1]
        if key in robot_eps and ep.path in paired and robot_eps[key].path in robot:
            r_out.append((robot[robot_eps[key].path], robot_eps[key].segments))
            d_out.append((paired[ep.path], ep.segments))
    return r_out, d_out


def worst_row(confusion: dict[str, dict[str, int]]) -> tuple[str, str | None, float] | None:
    """The OT confusion's worst row: ``(task, its most frequent wrong task, that share)``."""
    worst = worst_confusions(confusion)
    task = max(worst, key=lambda t: worst[t][1], default=None)
    return None if task is None else (task, *worst[task])


def label_name(label: frozenset[str]) -> str:
    return " + ".join(sorted(label))


def evaluate_run(
    run: str | Path,
    data_dir: str | Path,
    demonstrators: list[str],
    figures: str | Path | None = None,
    frames: int = 30,
    max_queries: int | None = None,
    progress: bool = False,
    diagnostics: bool = True,
    whiten: bool | None = None,
) -> dict[str, dict[str, Any]]:
    """``{demonstrator: {"ot", "tcc", "frame_centroid", "frame_best", "queries", ...}}``.

    ``whiten`` (default: the run's config) evaluates the per-embodiment whitened embeddings.

    With ``figures`` (a path prefix), writes ``<prefix>tsne-<demo>.png`` and
    ``<prefix>ot-<demo>.png`` per demonstrator. ``diagnostics=False`` leaves out the
    alignment diagnostics (and so the embedding of the paired episodes they need).
    """
    from training.encoder.embed import load_embeddings, run_whitens
    from training.encoder.plots import plot_ot_costs

    ds = KitchenDataset(data_dir)
    whiten = run_whitens(run) if whiten is None else whiten
    robot = load_embeddings(run, data_dir, "robot", progress=progress, whiten=whiten)
    out: dict[str, dict[str, Any]] = {}
    for demo in demonstrators:
        play = load_embeddings(run, data_dir, "play", demo, progress=progress, whiten=whiten)
        result, extra = evaluate_demonstrator(ds, robot, play, demo, frames, max_queries)
        result["whitened"] = whiten
        if diagnostics:
            paired = load_embeddings(run, data_dir, "paired", demo, progress=progress, whiten=whiten)
            raw = None
            if whiten:
                raw = (
                    load_embeddings(run, data_dir, "robot", whiten=False),
                    load_embeddings(run, data_dir, "play", demo, whiten=False),
                )
            result.update(alignment_of_run(run, ds, robot, play, paired, demo, raw))
        out[demo] = result
        if figures is not None:
            prefix = str(figures)
            tsne_points(ds, robot, play, demo, f"{prefix}tsne-{demo}.png")
            rng = np.random.default_rng(0)
            costs = extra["ot_costs"]
            rows = np.sort(rng.choice(costs.shape[0], min(80, costs.shape[0]), replace=False))
            cols = np.sort(rng.choice(costs.shape[1], min(120, costs.shape[1]), replace=False))
            plot_ot_costs(
                costs[np.ix_(rows, cols)],
                [label_name(extra["query_labels"][i]) for i in rows],
                [label_name(extra["clip_labels"][j]) for j in cols],
                f"{prefix}ot-{demo}.png",
                title=f"OT cost: robot segments vs {demo} clips (OT top-1 {result['ot']:.0%})",
            )
    return out


def tsne_points(
    ds: KitchenDataset,
    robot: dict[str, np.ndarray],
    play: dict[str, np.ndarray],
    demonstrator: str,
    path: str | Path,
    per_side: int = 800,
    seed: int = 0,
) -> None:
    """t-SNE of robot frames (labelled by their segment's task) and demonstrator frames (clip task set)."""
    from training.encoder.plots import plot_tsne

    rng = np.random.default_rng(seed)
    r_pts, r_lab = [], []
    for ep in ds.episodes("robot"):
        for task, s, e in ep.segments:
            r_pts.append(robot[ep.path][s:e])
            r_lab += [task] * (e - s)
    d_pts, d_lab = [], []
    for ep in ds.episodes("play", demonstrator):
        d_pts.append(play[ep.path])
        d_lab += [label_name(frozenset(ep.tasks))] * len(play[ep.path])
    rp, dp = np.concatenate(r_pts), np.concatenate(d_pts)
    ri = rng.choice(len(rp), min(per_side, len(rp)), replace=False)
    di = rng.choice(len(dp), min(per_side, len(dp)), replace=False)
    points = np.concatenate([rp[ri], dp[di]])
    labels = [r_lab[i] for i in ri] + [d_lab[i] for i in di]
    is_robot = np.array([True] * len(ri) + [False] * len(di))
    plot_tsne(
        points,
        labels,
        is_robot,
        path,
        title=f"t-SNE of phi: robot (o) and {demonstrator} (x) frames",
        seed=seed,
    )
