"""Embedding every video of a dataset with a trained encoder, cached under the run.

Cache layout (one directory per dataset and checkpoint)::

    RUN/embeddings/<card-sha12>-step<NNNNNN>/
        manifest.json          {"dataset", "card_sha256", "checkpoint", "step", "dim", "files": {...}}
        robot.npz              one float32 [T, D] array per episode
        play-<demo>.npz        (likewise for play clips, paired episodes, eval prompts)
        paired-<demo>.npz
        eval-<demo>.npz        (eval has the extra demonstrator "robot")

Inside each .npz the keys are the episode group paths of ``data.zarr`` (for example
``robot/ep_000000`` or ``play/sphere-hard/clip_000003``); row ``t`` is phi of the window
``t .. t + slide`` (the last frame repeated past the end), L2-normalised, so each array has
exactly as many rows as the video has frames. ``numpy.load(file)[key]`` reads one; the same
file works as ``rhyme imagine --robot-embeddings``.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import torch

from sim.dataset import KitchenDataset
from training.encoder.augment import preprocess_eval
from training.encoder.model import Encoder
from training.encoder.trainer import latest_checkpoint, load_encoder

EMBEDDINGS = "embeddings"
MANIFEST = "manifest.json"


@torch.no_grad()
def embed_video(model: Encoder, frames: np.ndarray, batch: int = 512) -> np.ndarray:
    """phi of every frame of a uint8 video ``[T, H, W, 3]`` -> float32 ``[T, D]`` (unit rows)."""
    model.eval()
    cfg = model.cfg
    n = len(frames)
    feats = torch.cat(
        [
            model.frame_features(preprocess_eval(torch.from_numpy(np.asarray(frames[i : i + batch])), cfg))
            for i in range(0, n, batch)
        ]
    )
    last = torch.clamp(torch.arange(n) + cfg.slide, max=n - 1)
    out = torch.cat(
        [model.from_features(feats[i : i + batch], feats[last[i : i + batch]]) for i in range(0, n, batch)]
    )
    return out.numpy().astype(np.float32)


def split_files(ds: KitchenDataset) -> list[tuple[str, str | None, str]]:
    """``(split, demonstrator, file name)`` for every video collection of a dataset."""
    out: list[tuple[str, str | None, str]] = [("robot", None, "robot.npz")]
    for split in ("play", "paired"):
        out += [(split, d, f"{split}-{d}.npz") for d in ds.demonstrators]
    eval_demos = ds.card.get("eval_demonstrators", ds.demonstrators)
    out += [("eval", d, f"eval-{d}.npz") for d in eval_demos]
    return out


def file_name(split: str, demonstrator: str | None = None) -> str:
    return "robot.npz" if split == "robot" else f"{split}-{demonstrator}.npz"


def cache_dir(run: str | Path, data_dir: str | Path, checkpoint: str | Path | None = None) -> Path:
    """Where the embeddings of ``data_dir`` by ``checkpoint`` (default: latest) are cached."""
    card = (Path(data_dir) / "card.json").read_bytes()
    path = Path(checkpoint) if checkpoint else latest_checkpoint(run)
    if path is None:
        raise FileNotFoundError(f"{run}: no checkpoints to embed with")
    step = int(path.stem.split("_")[-1])
    return Path(run) / EMBEDDINGS / f"{hashlib.sha256(card).hexdigest()[:12]}-step{step:06d}"


def embed_dataset(
    run: str | Path,
    data_dir: str | Path,
    which: Iterable[tuple[str, str | None]] | None = None,
    checkpoint: str | Path | None = None,
    progress: bool = True,
    force: bool = False,
) -> Path:
    """Embed the chosen ``(split, demonstrator)`` collections (default: all) and return the cache dir.

    Files already in the cache are reused unless ``force``; each file is written atomically.
    """
    from tqdm.auto import tqdm

    ds = KitchenDataset(data_dir)
    folder = cache_dir(run, data_dir, checkpoint)
    folder.mkdir(parents=True, exist_ok=True)
    wanted = None if which is None else {(s, d) for s, d in which}
    todo = [(s, d, f) for s, d, f in split_files(ds) if wanted is None or (s, d) in wanted]
    manifest_path = folder / MANIFEST
    manifest = json.loads(manifest_path.read_text()) if manifest_path.is_file() else {"files": {}}
    model = None
    for split, demo, name in todo:
        if not force and (folder / name).is_file() and name in manifest["files"]:
            continue
        if model is None:
            model, cfg, step = load_encoder(run, checkpoint)
        arrays: dict[str, np.ndarray] = {}
        episodes = list(ds.episodes(split, demo))
        for ep in tqdm(episodes, desc=f"embed {name}", disable=not progress, leave=False):
            arrays[ep.path] = embed_video(model, ep.group["frames"][:])
        tmp = folder / f".{name}.tmp"
        with tmp.open("wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, folder / name)
        manifest["files"][name] = {"split": split, "demonstrator": demo, "episodes": len(arrays)}
        manifest.update(
            dataset=str(data_dir),
            card_sha256=hashlib.sha256((Path(data_dir) / "card.json").read_bytes()).hexdigest(),
            step=step,
            dim=cfg.dim,
            slide=cfg.slide,
        )
        manifest_path.write_text(json.dumps(manifest, indent=2) + "\n")
    return folder


def load_embeddings(
    run: str | Path, data_dir: str | Path, split: str, demonstrator: str | None = None, progress: bool = False
) -> dict[str, np.ndarray]:
    """``{episode group path: [T, D]}`` for one collection, embedding (and caching) it if needed."""
    folder = embed_dataset(run, data_dir, [(split, demonstrator)], progress=progress)
    with np.load(folder / file_name(split, demonstrator), allow_pickle=False) as data:
        return {k: data[k] for k in data.files}
