"""Which part of the reference's scale buys retrieval? The sphere-hard encoder trained one
factor at a time from the ``small`` preset towards the reference's, plus the fully paired
bound at the reference's resolution, all scored on the same queries (every robot task-pair
segment against the 360 sphere-hard play clips, ``rhyme encoder eval``).

Runs (each an ordinary encoder run directory under ``--runs``, resumed if interrupted):

* ``paired-bound``: the reference's frames (124 px, random 112 crop, 10 x 10 feature map)
  with the OT task-alignment loss on every paired episode (``task_weight=1``);
* ``small``: the preset as it is (64 px, 56 crop, 3 x 3 map, 2 x 128 transformer, 4 + 4
  sequences x 32 frames per step);
* ``feature-map``: a 10 x 10 map at 64 px (strides 2-2-1: 56 -> 27 -> 12 -> 10);
* ``resolution``: the reference's frames and convolutions (124 / 112 px, 10 x 10 map);
* ``transformer``: 8 layers x 256 wide, at the reference's learning rate (1e-4);
* ``batch``: 8 + 8 sequences x 64 frames per step;
* ``steps``: twice the steps.

Each is scored raw (the reference's embeddings) and with per-embodiment whitening (the
``xskill+whiten`` view); OT top-1, TCC, frame centroid and the paired-frame match come
from ``training.encoder.evaluate``. The 64 px runs read ``--data``, the 124 px ones
``--data-hr`` (the same episodes rendered at 128 px: ``rhyme data generate --preset small
--demonstrator sphere-hard --image-size 128``). Writes ``--out`` (JSON) and a bar chart beside it.

    python benchmarks/encoder_scale.py --data data/small --data-hr data/small-128-hard \\
        --runs runs/encoder-scale --out docs/results/encoder-scale.json
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

DEMONSTRATOR = "sphere-hard"
# The reference's frames: 124 px resizes, random 112 px crops, its 1-2 px blur at 112.
REFERENCE_FRAMES = {"resize": 124, "crop": 112, "blur_sigma": (1.0, 2.0)}
FACTORS: dict[str, dict[str, Any]] = {
    "paired-bound": {**REFERENCE_FRAMES, "task_weight": 1.0},
    "small": {},
    "feature-map": {"cnn_kernels": ((4, 2), (4, 2), (3, 1))},
    "resolution": dict(REFERENCE_FRAMES),
    # at small's 3e-4 the 8 x 256 transformer collapses by step 60 (every embedding alike: the
    # losses sit at ln K and ln 17 from there on); the reference trains it at 1e-4
    "transformer": {"width": 256, "layers": 8, "lr": 1e-4},
    "batch": {"batch_episodes": 16, "frames_per_episode": 64},
    "steps": {"steps_factor": 2},
}


def run_config(name: str, steps: int, threads: int):
    from training.encoder.config import preset

    overrides = dict(FACTORS[name])
    factor = overrides.pop("steps_factor", 1)
    return preset("small", steps=steps * factor, max_minutes=0.0, threads=threads, **overrides)


def feature_map(cfg) -> int:
    from training.encoder.model import conv_output_size

    return conv_output_size(cfg.crop, cfg.cnn_kernels)


# Config fields that do not change what a run learns (so an existing run may stand in).
RUN_ONLY_FIELDS = ("threads", "max_minutes")


def finished_run(run: Path, cfg) -> Path:
    """The last checkpoint of an existing, finished run trained with ``cfg``'s objective and scale.

    Lets a run already made elsewhere (e.g. the reproduction's sphere-hard encoder, which is
    the ``small`` preset at 3,000 steps) be scored as a factor's run instead of training it
    again; its files are only read.
    """
    from training.encoder.config import EncoderConfig
    from training.runs import latest_checkpoint, read_checkpoint

    checkpoint = latest_checkpoint(run)
    if checkpoint is None:
        raise SystemExit(f"--reuse: {run} has no checkpoints")
    state = read_checkpoint(checkpoint)
    saved = EncoderConfig.from_dict(state["config"]).replace(**{f: getattr(cfg, f) for f in RUN_ONLY_FIELDS})
    if saved != cfg or int(state["step"]) < cfg.steps:
        raise SystemExit(
            f"--reuse: {run} (step {state['step']}) is not a finished run of this factor's config"
        )
    return checkpoint


def train_and_score(
    name: str, data: Path, out: Path, steps: int, threads: int, device: str, reuse: bool = False
) -> dict[str, Any]:
    from training.encoder.evaluate import evaluate_run
    from training.encoder.trainer import train
    from training.runs import read_checkpoint

    cfg = run_config(name, steps, threads)
    if reuse:
        checkpoint = finished_run(out, cfg)
    else:
        checkpoint = train(cfg, data, DEMONSTRATOR, out, progress=True, device=device)
    state = read_checkpoint(checkpoint)
    scores = {}
    for whiten in (False, True):
        r = evaluate_run(out, data, [DEMONSTRATOR], None, whiten=whiten)[DEMONSTRATOR]
        keys = ("ot", "tcc", "frame_centroid", "clip_separability", "paired_match", "knn_purity")
        scores["whitened" if whiten else "raw"] = {k: r.get(k) for k in keys}
        scores["queries"], scores["clips"] = r["queries"], r["clips"]
    return {
        "name": name,
        "overrides": FACTORS[name],
        "data": str(data),
        "image_size": int(json.loads((data / "card.json").read_text())["image_size"]),
        "resize": cfg.resize,
        "crop": cfg.crop,
        "feature_map": feature_map(cfg),
        "transformer": [cfg.layers, cfg.width],
        "sequences_x_frames": [cfg.batch_episodes, cfg.frames_per_episode],
        "steps": int(state["step"]),
        # the cosine schedule's length: larger than steps for a run scored at an earlier checkpoint
        "schedule_steps": int(state["config"]["steps"]),
        "threads": int(state["config"]["threads"]),  # a resumed run keeps its own
        "run": str(out),
        "train_seconds": round(float(state["elapsed"]), 1),
        "seconds_per_step": round(float(state["elapsed"]) / max(1, int(state["step"])), 3),
        # raw: the reference's embeddings; the top-level figures are these
        "ot": scores["raw"]["ot"],
        "paired_match": scores["raw"]["paired_match"],
        **scores,
    }


def plot(result: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [result["paired_bound"], *result["factors"]] if result.get("paired_bound") else result["factors"]
    names = [r["name"] for r in rows]
    fig, ax = plt.subplots(figsize=(8, 3.6))
    xs = range(len(rows))
    ax.bar([x - 0.2 for x in xs], [r["raw"]["ot"] for r in rows], 0.4, label="OT top-1, raw")
    ax.bar([x + 0.2 for x in xs], [r["whitened"]["ot"] for r in rows], 0.4, label="OT top-1, whitened")
    ax.plot(
        list(xs),
        [r["raw"].get("clip_separability") for r in rows],
        "k.",
        label="sphere clips told apart (raw)",
    )
    if oracle := result.get("state_oracle"):
        ax.axhline(oracle["ot"], color="grey", ls="--", lw=1, label="OT top-1 of the object state itself")
    ax.set_xticks(list(xs), names, rotation=20)
    ax.set_ylim(0, 1)
    ax.set_ylabel("sphere-hard OT top-1")
    ax.set_title(f"{result['queries']} robot task-pair segments vs {result['clips']} clips")
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="64 px dataset with sphere-hard.")
    ap.add_argument("--data-hr", type=Path, required=True, help="The same episodes at 128 px.")
    ap.add_argument("--runs", type=Path, required=True, help="Folder of the encoder runs (resumed).")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--steps", type=int, default=3000, help="Steps of every run (the small preset's).")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", default="auto")
    ap.add_argument("--only", action="append", choices=list(FACTORS), help="Run these (repeatable).")
    ap.add_argument(
        "--reuse",
        action="append",
        default=[],
        metavar="NAME=RUN",
        help="Score this finished encoder run as factor NAME instead of training one (its config must match).",
    )
    args = ap.parse_args()
    reuse = dict(item.split("=", 1) for item in args.reuse)
    if unknown := set(reuse) - set(FACTORS):
        ap.error(f"--reuse: no factor named {sorted(unknown)}; choose from {list(FACTORS)}")
    names = args.only or list(FACTORS)
    lock = args.runs / "results.lock"
    for name in names:
        data = args.data_hr if FACTORS[name].get("resize", 64) > 64 else args.data
        started = time.time()
        print(f"[encoder-scale] {name} on {data}", flush=True)
        run = Path(reuse[name]) if name in reuse else args.runs / name
        row = train_and_score(name, data, run, args.steps, args.threads, args.device, reuse=name in reuse)
        print(f"[encoder-scale] {name}: {json.dumps(row)} ({time.time() - started:.0f} s)", flush=True)
        command = "python benchmarks/encoder_scale.py " + shlex.join(sys.argv[1:])
        record(args.out, row, command, lock)


@contextlib.contextmanager
def locked(path: Path):
    """An exclusive ``flock`` on ``path``: drivers for different factors may run side by side."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def state_oracle(data: Path) -> dict[str, Any]:
    """Retrieval on the same queries with the object state itself as the embedding
    (``encoder_state_probe.state_oracle``): what an encoder that kept exactly the state would reach."""
    from encoder_state_probe import state_oracle as oracle

    from rhyme_data.dataset import KitchenDataset

    return {"data": str(data), **oracle(KitchenDataset(data), DEMONSTRATOR)}


def record(out: Path, row: dict[str, Any], command: str, lock: Path) -> None:
    """Merge one run's row into ``out`` (re-read under ``lock``) and redraw its figure.

    Written after every run, so partial results survive; each row keeps the command that made it.
    """
    from rhyme_common.atomic import write_text_atomic

    with locked(lock):
        previous = json.loads(out.read_text()) if out.is_file() else {}
        rows = {r["name"]: r for r in previous.get("factors", [])}
        if previous.get("paired_bound"):
            rows["paired-bound"] = previous["paired_bound"]
        rows[row["name"]] = {**row, "command": command}
        data = Path(row["data"])
        oracle = previous.get("state_oracle") or state_oracle(data)
        result = {
            "demonstrator": DEMONSTRATOR,
            "queries": row["queries"],
            "clips": row["clips"],
            "state_oracle": oracle,
            "paired_bound": rows.get("paired-bound"),
            "factors": [rows[n] for n in FACTORS if n in rows and n != "paired-bound"],
            "command": command,
            "measured": time.strftime("%Y-%m-%d"),
        }
        write_text_atomic(out, json.dumps(result, indent=1) + "\n")
        plot(result, out.with_suffix(".png"))


if __name__ == "__main__":
    main()
