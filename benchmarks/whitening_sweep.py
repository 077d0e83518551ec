"""OT / TCC / centroid top-1 of an encoder with per-embodiment whitening at several shrinkages.

The whitening (``training/encoder/whitening.py``) is fitted on the raw embeddings of the
dataset's robot videos and the demonstrator's play clips (no pairs), then the retrieval
evaluation of ``rhyme encoder eval`` runs on the whitened ones. ``0`` in ``--shrinkages``
means no whitening (the raw embeddings).

    python benchmarks/whitening_sweep.py --encoder runs/enc-spread-c --data data/small \\
        --demonstrator sphere-easy --shrinkages 0,0.001,0.01,0.03,0.1,0.3 --out runs/bench/whitening-easy.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--encoder", type=Path, required=True)
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--demonstrator", required=True)
    parser.add_argument("--checkpoint", type=Path, default=None, help="default: the run's latest")
    parser.add_argument("--shrinkages", default="0,0.001,0.01,0.03,0.1,0.3")
    parser.add_argument("--out", type=Path, default=Path("runs/bench/whitening-sweep.json"))
    args = parser.parse_args()

    from rhyme_data.dataset import KitchenDataset
    from training.encoder.embed import load_embeddings
    from training.encoder.evaluate import evaluate_demonstrator, worst_row
    from training.encoder.whitening import fit_whitening

    ds = KitchenDataset(args.data)
    demo = args.demonstrator
    robot = load_embeddings(args.encoder, args.data, "robot", whiten=False, checkpoint=args.checkpoint)
    play = load_embeddings(args.encoder, args.data, "play", demo, whiten=False, checkpoint=args.checkpoint)
    rows = []
    for shrinkage in (float(v) for v in args.shrinkages.split(",")):
        r, p = robot, play
        if shrinkage > 0:
            w = fit_whitening(
                {"robot": np.concatenate(list(robot.values())), demo: np.concatenate(list(play.values()))},
                shrinkage,
            )
            r = {k: w.apply(v, "robot") for k, v in robot.items()}
            p = {k: w.apply(v, demo) for k, v in play.items()}
        result, _ = evaluate_demonstrator(ds, r, p, demo)
        row = {"shrinkage": shrinkage, **{m: round(result[m], 4) for m in ("ot", "tcc", "frame_centroid")}}
        row["worst_row"] = worst_row(result.get("ot_confusion", {}))
        rows.append(row)
        print(json.dumps(row), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps({"encoder": str(args.encoder), "demonstrator": demo, "rows": rows}, indent=2)
    )


if __name__ == "__main__":
    main()
