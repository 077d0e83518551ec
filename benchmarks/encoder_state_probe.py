"""What an encoder's embeddings keep of the object state, against two references.

Three measurements on one dataset (docs/BENCHMARKS.md, "Encoder"):

1. ``embedding_r2``: held-out R^2 of a ridge regression from the embeddings to each task's
   first object joint, on robot frames, on the demonstrator's play frames, and the robot-fit
   map applied to the demonstrator's frames (a shared space would score there too).
2. ``pixel_r2``: the same regression from the raw frames, mean-pooled to 32 x 32 (what a
   linear reader of the pixels gets; every 3rd episode, every 4th frame).
3. ``state_oracle``: the encoder evaluation's top-1 retrieval (robot task segments against
   the play clips) with "embeddings" built from the object joints alone and their change
   over ``slide`` frames, standardised over both embodiments: what retrieval would reach if
   an encoder kept exactly the object state.

    python benchmarks/encoder_state_probe.py --data data/small --demonstrator sphere-easy \\
        --encoder runs/enc-c --out runs/bench/encoder-state-probe.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from rhyme_data.dataset import KitchenDataset
from sim.tasks import TASKS
from training.encoder.diagnostics import linear_probe_r2
from training.encoder.embed import load_embeddings
from training.encoder.evaluate import evaluate_demonstrator

OBJECTS = slice(9, 30)  # the 21 object joints of the 30-dim state


def task_joints() -> dict[str, int]:
    return {task: TASKS[task].indices[0] for task in TASKS}


def embedding_r2(run: str, ds: KitchenDataset, demonstrator: str, frames: int) -> dict[str, dict[str, float]]:
    joints = list(task_joints().values())
    sets = {}
    for name, split, demo in (("robot", "robot", None), (demonstrator, "play", demonstrator)):
        emb = load_embeddings(run, ds.root, split, demo)
        z = np.concatenate([emb[ep.path] for ep in ds.episodes(split, demo)])
        y = np.concatenate([ep["states"][:, joints] for ep in ds.episodes(split, demo)])
        keep = np.random.default_rng(0).permutation(len(z))[:frames]
        sets[name] = (z[keep], y[keep])
    (zr, yr), (zd, yd) = sets["robot"], sets[demonstrator]
    rows = {
        "robot": linear_probe_r2(zr, yr),
        demonstrator: linear_probe_r2(zd, yd),
        f"robot-fit map on {demonstrator}": linear_probe_r2(zr, yr, scored=(zd, yd)),
    }
    return {k: dict(zip(task_joints(), np.round(v, 3).tolist(), strict=True)) for k, v in rows.items()}


def pixel_r2(ds: KitchenDataset, demonstrator: str, frames: int) -> dict[str, dict[str, float]]:
    joints = list(task_joints().values())
    out = {}
    for name, split, demo in (("robot", "robot", None), (demonstrator, "play", demonstrator)):
        x, y = [], []
        for i, ep in enumerate(ds.episodes(split, demo)):
            if i % 3:
                continue
            img = ep["frames"][::4].astype(np.float32) / 255.0
            h = img.shape[1] // 32
            pooled = img.reshape(len(img), 32, h, 32, h, 3).mean((2, 4))
            x.append(pooled.reshape(len(img), -1))
            y.append(ep["states"][::4][:, joints])
        x, y = np.concatenate(x), np.concatenate(y)
        keep = np.random.default_rng(0).permutation(len(x))[:frames]
        r2 = linear_probe_r2(x[keep], y[keep], ridge=1e-3)
        out[name] = dict(zip(task_joints(), np.round(r2, 3).tolist(), strict=True))
    return out


def state_embeddings(
    ds: KitchenDataset, demonstrator: str, slide: int = 8, velocity_weight: float = 3.0
) -> dict[str, np.ndarray]:
    """Per-frame "embeddings" of the robot's and the demonstrator's play episodes (keyed by
    episode path) from the object state alone: ``z_t = normalise([(q_t - m) / s,
    w (q_{t+slide} - q_t) / s_d])`` with ``q`` the 21 object joints, ``m, s`` their mean and
    standard deviation and ``s_d`` that of their change over both embodiments' frames."""
    raw = {}
    for split, demo in (("robot", None), ("play", demonstrator)):
        for ep in ds.episodes(split, demo):
            obj = ep["states"][:, OBJECTS].astype(np.float64)
            later = obj[np.minimum(np.arange(len(obj)) + slide, len(obj) - 1)]
            raw[ep.path] = (obj, later - obj)
    obj_all = np.concatenate([o for o, _ in raw.values()])
    diff_all = np.concatenate([d for _, d in raw.values()])
    mean, std, dstd = obj_all.mean(0), obj_all.std(0) + 1e-6, diff_all.std(0) + 1e-6
    emb = {}
    for path, (o, d) in raw.items():
        z = np.concatenate([(o - mean) / std, velocity_weight * d / dstd], 1)
        emb[path] = (z / np.linalg.norm(z, axis=1, keepdims=True)).astype(np.float32)
    return emb


def state_oracle(ds: KitchenDataset, demonstrator: str, slide: int = 8, velocity_weight: float = 3.0) -> dict:
    emb = state_embeddings(ds, demonstrator, slide, velocity_weight)
    robot = {k: v for k, v in emb.items() if k.startswith("robot/")}
    play = {k: v for k, v in emb.items() if not k.startswith("robot/")}
    result, _ = evaluate_demonstrator(ds, robot, play, demonstrator)
    return {k: result[k] for k in ("ot", "tcc", "frame_centroid", "frame_best", "queries", "clips")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--demonstrator", default="sphere-easy")
    parser.add_argument("--encoder", action="append", default=[], help="encoder run (repeatable)")
    parser.add_argument("--frames", type=int, default=20000, help="frames per embodiment for the probes")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    ds = KitchenDataset(args.data)
    report = {
        "command": "python benchmarks/encoder_state_probe.py "
        + " ".join(
            [f"--data {args.data}", f"--demonstrator {args.demonstrator}"]
            + [f"--encoder {e}" for e in args.encoder]
            + [f"--out {args.out}"]
        ),
        "embedding_r2": {run: embedding_r2(run, ds, args.demonstrator, args.frames) for run in args.encoder},
        "pixel_r2": pixel_r2(ds, args.demonstrator, args.frames),
        "state_oracle": state_oracle(ds, args.demonstrator),
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
