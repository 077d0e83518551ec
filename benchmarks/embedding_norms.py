"""Does L2 normalisation of z change what a policy sees? The norms of phi's representation
before normalisation, per embodiment.

Our embeddings are unit rows (the retrieval contract: cosine OT costs); the reference's
policies read the trajectory representation before that normalisation. If its norm is about
the same for every frame of every embodiment, normalising removes nothing a policy could
use; if a demonstrator's norms differ from the robot's, an unnormalised XSkill sees its
prompts further out of distribution than ours does. Per embodiment this reports the norm's
mean, standard deviation and coefficient of variation over frames (robot: the robot
episodes; a demonstrator: its play clips and eval prompts), and the ratio of each
demonstrator's mean norm to the robot's::

    python benchmarks/embedding_norms.py --data data/small --out docs/results/embedding-norms.json \\
        --encoder runs/reproduce-small/encoders/sphere-easy --encoder runs/reproduce-small/encoders/sphere-hard
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from _results import command_line, emit

from rhyme_data.dataset import KitchenDataset
from training.encoder.embed import embed_video
from training.encoder.model import load_encoder
from training.runs import RunDir


def norm_summary(norms: np.ndarray) -> dict:
    mean = float(norms.mean())
    return {
        "mean": mean,
        "std": float(norms.std()),
        "cv": float(norms.std() / mean),
        "frames": int(norms.size),
    }


def encoder_norms(encoder: Path, ds: KitchenDataset, max_videos: int) -> dict:
    """One encoder's norm summary per embodiment (its robot episodes; its demonstrator's play
    clips and eval prompts) and each one's mean relative to the robot's."""
    model, _, step = load_encoder(encoder)
    demo = RunDir(encoder).meta().get("demonstrator")
    collections = {"robot": [("robot", None)], demo: [("play", demo), ("eval", demo)]}
    out: dict = {"encoder": str(encoder), "step": step, "embodiments": {}}
    for who, splits in collections.items():
        norms = []
        for split, d in splits:
            episodes = list(ds.episodes(split, d))
            picks = np.linspace(0, len(episodes) - 1, min(max_videos, len(episodes))).round().astype(int)
            for i in sorted(set(picks.tolist())):
                r = embed_video(model, episodes[i].group["frames"][:], unit=False)
                norms.append(np.linalg.norm(r, axis=1))
        out["embodiments"][who] = norm_summary(np.concatenate(norms))
    robot_mean = out["embodiments"]["robot"]["mean"]
    out["mean_ratio_to_robot"] = {w: s["mean"] / robot_mean for w, s in out["embodiments"].items()}
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--encoder", type=Path, action="append", required=True, help="Encoder run (repeatable).")
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--max-videos", type=int, default=40, help="Videos per collection (evenly spaced).")
    p.add_argument("--out", type=Path)
    args = p.parse_args()
    ds = KitchenDataset(args.data)
    report: dict = {
        "command": command_line("embedding_norms.py"),
        "encoders": [encoder_norms(e, ds, args.max_videos) for e in args.encoder],
    }
    emit(report, args.out)


if __name__ == "__main__":
    main()
