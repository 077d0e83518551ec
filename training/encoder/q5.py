"""The paper's Q5: how much paired data buys. One unpaired encoder is fine-tuned once per
share of the paired episodes, with the OT task-alignment loss on that share, and each
fine-tune's retrieval accuracy is measured (``rhyme encoder q5``).

Every share fine-tunes from the same checkpoint for the same number of steps; share 0 runs
those steps on the unpaired objective alone, so the curve measures the pairs, not the extra
training. The shares' paired episodes are nested (``data.paired_subset``).

Layout: ``OUT/share-NNN/`` (an encoder run per share, NNN the share in percent), and the
figures the caller asks for. Each share's run resumes, and its embeddings and its scores
(``share-NNN/retrieval.json``, keyed by checkpoint, dataset card, demonstrator and query cap)
are cached, so a rerun only does what is missing.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from training.encoder.embed import cache_dir
from training.encoder.evaluate import evaluate_run
from training.encoder.model import load_encoder
from training.encoder.plots import plot_paired_share
from training.encoder.trainer import train
from training.runs import latest_checkpoint

SHARES = (0.0, 0.1, 0.25, 0.5, 1.0)
METHODS = ("ot", "tcc", "frame_centroid")
SCORES = "retrieval.json"  # a share run's cached retrieval scores


def share_run(out: str | Path, share: float) -> Path:
    return Path(out) / f"share-{round(100 * share):03d}"


def paired_share_curve(
    base: str | Path,
    data_dir: str | Path,
    demonstrator: str,
    out: str | Path,
    shares: tuple[float, ...] = SHARES,
    steps: int = 500,
    task_weight: float = 1.0,
    max_queries: int | None = None,
    figure: str | Path | None = None,
    progress: bool = True,
    whiten: bool | None = None,
) -> dict[str, Any]:
    """``{"shares", "ot", "tcc", "frame_centroid", "queries", ...}``: accuracy per paired share.

    ``whiten`` (default: the base run's config) switches per-embodiment whitening on or off
    for every share's run (fitted on its unpaired videos, as for a headline encoder).
    """
    if not shares or any(not 0.0 <= s <= 1.0 for s in shares):
        raise ValueError(f"shares must lie within [0, 1], got {list(shares)}")
    if steps < 1 or task_weight <= 0:
        raise ValueError(f"need steps >= 1 and task_weight > 0, got {steps} and {task_weight}")
    start = latest_checkpoint(base)
    if start is None:
        raise FileNotFoundError(f"{base}: no encoder checkpoint to fine-tune")
    _, base_cfg, base_step = load_encoder(base)
    whiten = base_cfg.whiten if whiten is None else whiten
    curve: dict[str, Any] = {"shares": sorted(shares), **{m: [] for m in METHODS}}
    for share in curve["shares"]:
        cfg = base_cfg.replace(
            steps=steps,
            max_minutes=0.0,
            task_weight=task_weight if share > 0 else 0.0,
            paired_share=share,
            probe_every=0,
            whiten=whiten,
        )
        run = share_run(out, share)
        checkpoint = train(cfg, data_dir, demonstrator, run, progress=progress, init=start)
        scores = share_scores(run, checkpoint, data_dir, demonstrator, max_queries, progress)
        for m in METHODS:
            curve[m].append(scores[m])
        curve["queries"] = scores["queries"]
    curve.update(
        demonstrator=demonstrator,
        base=str(base),
        base_step=base_step,
        steps=steps,
        task_weight=task_weight,
        whitened=whiten,
    )
    if figure is not None:
        plot_paired_share(
            curve["shares"],
            {m: curve[m] for m in METHODS},
            figure,
            title=f"{demonstrator}: fine-tuned {steps} steps from {Path(base).name} (step {base_step})",
        )
    return curve


def share_scores(
    run: Path,
    checkpoint: Path,
    data_dir: str | Path,
    demonstrator: str,
    max_queries: int | None,
    progress: bool,
) -> dict[str, Any]:
    """One share run's retrieval scores (``METHODS`` and ``queries``), from its cache when that
    was scored on the same checkpoint, data, demonstrator and query cap."""
    key = {
        "checkpoint": checkpoint.name,
        # The dataset by its card hash, as the embedding cache names it: a dataset regenerated
        # at the same path misses the cache, a moved one still hits it.
        "data": cache_dir(run, data_dir, checkpoint).name,
        "demonstrator": demonstrator,
        "max_queries": max_queries,
    }
    cache = run / SCORES
    if cache.is_file():
        saved = json.loads(cache.read_text())
        if saved.get("key") == key:
            return saved["scores"]
    result = evaluate_run(
        run, data_dir, [demonstrator], None, max_queries=max_queries, progress=progress, diagnostics=False
    )[demonstrator]
    scores = {m: round(float(result[m]), 4) for m in METHODS} | {"queries": result["queries"]}
    cache.write_text(json.dumps({"key": key, "scores": scores}, indent=2) + "\n")
    return scores
