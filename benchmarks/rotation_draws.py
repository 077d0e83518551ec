"""OT top-1 of an encoder whitened, then rotated onto the robot (Wasserstein-Procrustes), over
several random draws of the descriptors the rotation is fitted on.

The rotation (``training/encoder/procrustes.py``) is fitted without labels or pairs; its
problem has local optima, so one fit is a draw. This script fits ``--draws`` of them (each
from its own descriptors, ``fit_rotation`` with the run's restarts), evaluates each with
``rhyme encoder eval``'s retrieval on the same queries, and prints the whitened baseline
(no rotation) beside them. The run's whitening is fitted here on its raw embeddings (its
config's shrinkage), so the run's own files are left alone. ``--every-restart`` also scores
each restart's rotation (does the kept, lowest-cost one retrieve best?); ``--clusters K``
starts all but the first restart from k-means centroid matchings instead of the identity.

    python benchmarks/rotation_draws.py --encoder runs/enc-small-s1 --data data/small \\
        --demonstrator sphere-easy --draws 4 --out runs/bench/alignment-draws-easy-s1.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--encoder", type=Path, required=True)
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--demonstrator", required=True)
    parser.add_argument("--draws", type=int, default=4)
    parser.add_argument("--restarts", type=int, default=None, help="default: the run's align_restarts")
    parser.add_argument(
        "--clusters",
        type=int,
        default=0,
        help="> 0: restarts from k-means centroid matchings (fit_rotation)",
    )
    parser.add_argument("--window", type=int, default=None, help="default: the run's align_window")
    parser.add_argument(
        "--every-restart",
        action="store_true",
        help="also score each restart's rotation, not only the kept one",
    )
    parser.add_argument("--out", type=Path, default=Path("runs/bench/alignment-draws.json"))
    args = parser.parse_args()

    from rhyme_data.dataset import KitchenDataset
    from training.encoder.embed import load_embeddings, run_config
    from training.encoder.evaluate import evaluate_demonstrator, worst_row
    from training.encoder.procrustes import fit_rotation, window_descriptors
    from training.encoder.whitening import EmbodimentWhitening, fit_whitening

    cfg = run_config(args.encoder)
    restarts = args.restarts or cfg.align_restarts
    clusters = args.clusters
    window = args.window or cfg.align_window
    ds = KitchenDataset(args.data)
    demo = args.demonstrator
    raw_robot = load_embeddings(args.encoder, args.data, "robot", whiten=False)
    raw_play = load_embeddings(args.encoder, args.data, "play", demo, whiten=False)
    w = fit_whitening(
        {"robot": np.concatenate(list(raw_robot.values())), demo: np.concatenate(list(raw_play.values()))},
        cfg.whiten_shrinkage,
    )
    robot = {k: w.apply(v, "robot") for k, v in raw_robot.items()}
    play = {k: w.apply(v, demo) for k, v in raw_play.items()}

    def score(rotated: EmbodimentWhitening | None) -> dict:
        p = play if rotated is None else {k: rotated.apply(v, demo) for k, v in raw_play.items()}
        result, _ = evaluate_demonstrator(ds, robot, p, demo)
        return {
            **{m: round(result[m], 4) for m in ("ot", "tcc", "frame_centroid")},
            "worst_row": worst_row(result["ot_confusion"]),
        }

    rows = [{"draw": None, **score(None)}]
    print(json.dumps(rows[0]), flush=True)
    for draw in range(args.draws):
        rng = np.random.default_rng(1000 + draw)
        anchor = window_descriptors(list(robot.values()), cfg.align_descriptors, window, rng)
        other = window_descriptors(list(play.values()), cfg.align_descriptors, window, rng)
        start = time.perf_counter()
        fit = fit_rotation(anchor, other, restarts, seed=draw, clusters=clusters)
        fit_s = round(time.perf_counter() - start, 1)
        # Each scored rotation is one full retrieval: the kept one is scored once, not twice.
        scored = fit.rotations if args.every_restart else [fit.rotation]
        scores = [score(w.with_rotations({demo: q}, anchor)) for q in scored]
        row = {
            "draw": draw,
            "fit_s": fit_s,
            "held_out_costs": [round(c, 4) for c in fit.costs],
            **scores[fit.kept if args.every_restart else 0],
        }
        if args.every_restart:
            row["restart_ot"] = [s["ot"] for s in scores]
        rows.append(row)
        print(json.dumps(row), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    summary = {
        "encoder": str(args.encoder),
        "demonstrator": demo,
        "restarts": restarts,
        "clusters": clusters,
        "window": window,
        "rows": rows,
    }
    args.out.write_text(json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
