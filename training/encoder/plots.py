"""Figures: loss curves, t-SNE of embeddings coloured by task, OT-cost matrix."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_losses(
    rows: list[dict[str, Any]], path: str | Path, keys: tuple[str, ...] = ("loss", "swav", "tcn", "task")
) -> None:
    """Loss curves (total and each term in ``keys``; all-zero terms left out) against step."""
    if not rows:
        return
    plt = _pyplot()
    steps = [r["step"] for r in rows]
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=100)
    for key in keys:
        values = [r.get(key, 0.0) for r in rows]
        if key != "loss" and not any(values):
            continue
        ax.plot(steps, values, label=key, lw=1.2)
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.legend(frameon=False)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_alignment(
    losses: list[dict[str, Any]], alignment: list[dict[str, Any]], ln_k: float, path: str | Path
) -> None:
    """Two panels over training: SwAV loss against ln K, and the alignment diagnostics."""
    if not losses and not alignment:
        return
    plt = _pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.5), dpi=100)
    left.plot([r["step"] for r in losses], [r.get("swav", 0.0) for r in losses], lw=1.2, label="SwAV loss")
    left.axhline(ln_k, color="k", ls="--", lw=0.8, label="ln K (uniform codes)")
    left.set_xlabel("step")
    left.legend(frameon=False)
    left.grid(alpha=0.3)
    for key, label in (
        ("knn_purity", "10-NN embodiment purity (0.5 = mixed)"),
        ("centroid_cosine", "cosine of the two mean embeddings"),
        ("paired_match", "paired-frame match (+-8 frames)"),
        ("prototype_overlap", "prototype-usage overlap"),
        ("prototype_span", "share of z in the prototypes' span"),
    ):
        pts = [(r["step"], r[key]) for r in alignment if r.get(key) is not None]
        if pts:
            right.plot(*zip(*pts, strict=True), marker="o", ms=3, lw=1.2, label=label)
    # Every figure lies in [0, 1] but the centroid cosine, which can go below 0.
    lowest = min(
        (r["centroid_cosine"] for r in alignment if r.get("centroid_cosine") is not None), default=0.0
    )
    right.set_ylim(min(0.0, lowest - 0.02), 1.02)
    right.set_xlabel("step")
    right.legend(frameon=False, fontsize=7)
    right.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_tsne(
    points: np.ndarray,
    labels: list[str],
    is_robot: np.ndarray,
    path: str | Path,
    title: str = "",
    seed: int = 0,
) -> None:
    """t-SNE of ``points [N, D]``: colour = task label, marker = robot (o) / demonstrator (x)."""
    from sklearn.manifold import TSNE

    plt = _pyplot()
    xy = TSNE(
        2, perplexity=min(30.0, max(2.0, (len(points) - 1) / 3)), init="pca", random_state=seed
    ).fit_transform(points)
    names = sorted(set(labels))
    cmap = plt.get_cmap("tab20" if len(names) > 10 else "tab10")
    fig, ax = plt.subplots(figsize=(7, 5.5), dpi=90)
    labels_arr = np.asarray(labels)
    for k, name in enumerate(names):
        for robot, marker in ((True, "o"), (False, "x")):
            sel = (labels_arr == name) & (is_robot == robot)
            if sel.any():
                ax.scatter(
                    xy[sel, 0],
                    xy[sel, 1],
                    s=6 if robot else 10,
                    marker=marker,
                    color=cmap(k % cmap.N),
                    label=name if robot or not (labels_arr[is_robot] == name).any() else None,
                    alpha=0.7,
                )
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title or "t-SNE: robot (o) and demonstrator (x) frames by task", fontsize=9)
    ax.legend(fontsize=6, markerscale=2, frameon=False, loc="best")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_ot_costs(
    costs: np.ndarray, row_labels: list[str], col_labels: list[str], path: str | Path, title: str = ""
) -> None:
    """Heat map of OT costs ``[queries, clips]``, rows and columns grouped by task (labels sorted)."""
    plt = _pyplot()
    r_order = np.argsort(row_labels, kind="stable")
    c_order = np.argsort(col_labels, kind="stable")
    m = costs[np.ix_(r_order, c_order)]
    rl = [row_labels[i] for i in r_order]
    cl = [col_labels[i] for i in c_order]
    fig, ax = plt.subplots(figsize=(7, 5.5), dpi=90)
    im = ax.imshow(m, aspect="auto", cmap="viridis_r", interpolation="nearest")
    fig.colorbar(im, ax=ax, label="OT cost (lower = closer)")

    def ticks(labels: list[str]) -> tuple[list[float], list[str], list[float]]:
        centres, names, edges = [], [], []
        start = 0
        for i in range(1, len(labels) + 1):
            if i == len(labels) or labels[i] != labels[start]:
                centres.append((start + i - 1) / 2)
                names.append(labels[start])
                edges.append(i - 0.5)
                start = i
        return centres, names, edges[:-1]

    rc, rn, re = ticks(rl)
    cc, cn, ce = ticks(cl)
    ax.set_yticks(rc, rn, fontsize=6)
    ax.set_xticks(cc, cn, fontsize=6, rotation=60, ha="right")
    for e in re:
        ax.axhline(e, color="w", lw=0.5)
    for e in ce:
        ax.axvline(e, color="w", lw=0.5)
    ax.set_ylabel("robot task segments")
    ax.set_xlabel("demonstrator play clips")
    ax.set_title(title or "OT cost: robot segments vs demonstrator clips", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_paired_share(
    shares: list[float], accuracy: dict[str, list[float]], path: str | Path, title: str = ""
) -> None:
    """Top-1 retrieval accuracy of each method against the share of paired clips (Q5)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5, 3.5), dpi=100)
    percent = [100 * s for s in shares]
    for method, values in accuracy.items():
        ax.plot(percent, values, marker="o", lw=1.4, label=method)
    ax.set_xlabel("paired clips used to fine-tune (%)")
    ax.set_ylabel("top-1 task accuracy")
    ax.set_ylim(0, 1)
    ax.set_title(title, fontsize=9)
    ax.legend(frameon=False)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
