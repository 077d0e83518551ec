"""Do the pixels tell a demonstrator's clips apart where an encoder does not?

Cross-embodiment retrieval can only find the right clip if the encoder keeps what makes
one task's clips differ from another's. This script puts the encoders' own leave-one-out
clip retrieval (``clip_separability`` of ``training.encoder.evaluate``: OT top-1 of each
play clip against the other clips) beside two encoder-free views of the same clips:

* ``pixels_last``: the clip's last frame, subsampled by ``stride``, centred over the clips;
* ``pixels_change``: last frame minus first frame (what the clip changed), likewise;

each scored by the same leave-one-out rule with cosine similarity (a hit is a nearest other
clip with the same task set). Writes ``--out`` (JSON).

    python benchmarks/clip_separability.py --data data/small --demonstrator sphere-hard \\
        --run runs/reproduce-small-h6/encoders/sphere-hard --out docs/results/clip-separability.json
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np


def nearest_other_hits(vectors: np.ndarray, labels: list[frozenset[str]]) -> float:
    """Share of rows whose most cosine-similar other row has the same label (rows centred first)."""
    x = vectors - vectors.mean(0)
    x /= np.linalg.norm(x, axis=1, keepdims=True).clip(1e-8)
    sim = x @ x.T
    np.fill_diagonal(sim, -np.inf)
    return float(np.mean([labels[j] == labels[i] for i, j in enumerate(sim.argmax(1))]))


def pixel_views(frames: np.ndarray, stride: int) -> dict[str, np.ndarray]:
    """``{"pixels_last", "pixels_change"}`` of one clip's uint8 frames ``[T, H, W, 3]``, flat float32."""
    last = frames[-1, ::stride, ::stride].astype(np.float32)
    first = frames[0, ::stride, ::stride].astype(np.float32)
    return {"pixels_last": last.ravel(), "pixels_change": (last - first).ravel()}


def pixel_separability(data: Path, demonstrator: str, stride: int) -> dict[str, Any]:
    from rhyme_data.dataset import KitchenDataset

    clips = list(KitchenDataset(data).episodes("play", demonstrator))
    labels = [frozenset(ep.tasks) for ep in clips]
    views = [pixel_views(ep.group["frames"][:], stride) for ep in clips]
    size = int(clips[0].group["frames"].shape[1])
    out: dict[str, Any] = {"clips": len(clips), "image_size": size, "stride": stride}
    for name in ("pixels_last", "pixels_change"):
        out[name] = nearest_other_hits(np.stack([v[name] for v in views]), labels)
    return out


def encoder_separability(run: Path, data: Path, demonstrator: str, frames: int = 30) -> dict[str, Any]:
    from retrieval.resample import resample_frames
    from rhyme_data.dataset import KitchenDataset
    from training.encoder.embed import load_embeddings
    from training.encoder.evaluate import clip_separability
    from training.encoder.model import load_encoder

    clips = list(KitchenDataset(data).episodes("play", demonstrator))
    play = load_embeddings(run, data, "play", demonstrator, whiten=False)
    pool = np.stack([resample_frames(play[ep.path], frames) for ep in clips])
    _, cfg, step = load_encoder(run)
    return {
        "run": str(run),
        "data": str(data),
        "step": step,
        "crop": cfg.crop,
        "clip_separability": clip_separability(pool, [frozenset(ep.tasks) for ep in clips]),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--demonstrator", default="sphere-hard")
    ap.add_argument("--run", type=Path, action="append", default=[], help="Encoder runs (repeatable).")
    ap.add_argument(
        "--run-data", type=Path, action="append", default=[], help="A run's dataset, if not --data."
    )
    ap.add_argument(
        "--stride", type=int, action="append", help="Pixel subsampling (repeatable; default 2 and 4)."
    )
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    if len(args.run_data) > len(args.run):
        ap.error("more --run-data than --run")
    run_data = args.run_data + [args.data] * (len(args.run) - len(args.run_data))
    result = {
        "demonstrator": args.demonstrator,
        "data": str(args.data),
        "pixels": [pixel_separability(args.data, args.demonstrator, s) for s in args.stride or (2, 4)],
        "encoders": [
            encoder_separability(r, d, args.demonstrator) for r, d in zip(args.run, run_data, strict=True)
        ],
        "command": "python benchmarks/clip_separability.py " + shlex.join(sys.argv[1:]),
        "measured": time.strftime("%Y-%m-%d"),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
