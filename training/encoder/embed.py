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

A run with ``whiten`` on (``EncoderConfig``) caches under ``...-stepNNNNNN-whitened/``
instead: each video's embeddings whitened for the embodiment that recorded it (the robot's
splits as "robot", every other file as its demonstrator; ``whitening.py``). The statistics
live in the run, ``RUN/whitening/step_NNNNNN.npz``, fitted on the raw embeddings of the
dataset's robot videos and each demonstrator's play clips (no pairs); an embodiment the
file lacks is fitted and added the first time it is asked for.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import torch

from rhyme_common.atomic import atomic_path, write_text_atomic
from rhyme_data.dataset import KitchenDataset
from training.encoder.augment import preprocess_eval
from training.encoder.config import EncoderConfig
from training.encoder.embodiment_norm import embodiment_index
from training.encoder.model import Encoder, load_encoder
from training.encoder.procrustes import fit_rotation, window_descriptors
from training.encoder.whitening import EmbodimentWhitening, fit_whitening
from training.runs import RunDir, latest_checkpoint

EMBEDDINGS = "embeddings"
MANIFEST = "manifest.json"
WHITENING = "whitening"
ROBOT = "robot"


@torch.no_grad()
def embed_video(
    model: Encoder, frames: np.ndarray, batch: int = 512, unit: bool = True, embodiment: str | None = None
) -> np.ndarray:
    """phi of every frame of a uint8 video ``[T, H, W, 3]`` recorded by ``embodiment`` (None: the
    robot) -> float32 ``[T, D]`` (unit rows; ``unit=False``: the representation before its L2
    normalisation, as the reference's policies read it). The embodiment matters only to an
    encoder with ``embodiment_norm``."""
    model.eval()
    cfg = model.cfg
    device = model.prototypes.device
    n = len(frames)
    who = embodiment_index(embodiment)
    feats = torch.cat(
        [
            model.frame_features(
                preprocess_eval(torch.from_numpy(np.asarray(frames[i : i + batch])).to(device), cfg), who
            )
            for i in range(0, n, batch)
        ]
    )
    last = torch.clamp(torch.arange(n) + cfg.slide, max=n - 1)
    head = model.from_features if unit else model.trajectory_representation
    out = torch.cat([head(feats[i : i + batch], feats[last[i : i + batch]]) for i in range(0, n, batch)])
    return out.cpu().numpy().astype(np.float32)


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


def embodiment_of(split: str, demonstrator: str | None = None) -> str:
    """Who recorded a collection's videos: the robot's splits (and eval prompts of "robot") are "robot"."""
    return ROBOT if split == ROBOT or demonstrator in (None, ROBOT) else demonstrator


def checkpoint_step(run: str | Path, checkpoint: str | Path | None = None) -> int:
    """The step of ``checkpoint`` (default: the run's latest), from its file name."""
    path = Path(checkpoint) if checkpoint else latest_checkpoint(run)
    if path is None:
        raise FileNotFoundError(f"{run}: no checkpoints to embed with")
    return int(path.stem.split("_")[-1])


def run_whitens(run: str | Path) -> bool:
    """Whether the run's config (``RUN/config.json``) switches per-embodiment whitening on."""
    try:
        return bool(RunDir(run).config_dict().get("whiten", False))
    except (OSError, ValueError):
        return False


def cache_dir(
    run: str | Path, data_dir: str | Path, checkpoint: str | Path | None = None, whiten: bool | None = None
) -> Path:
    """Where the embeddings of ``data_dir`` by ``checkpoint`` (default: latest) are cached.

    ``whiten`` defaults to the run's config.
    """
    whiten = run_whitens(run) if whiten is None else whiten
    card = (Path(data_dir) / "card.json").read_bytes()
    step = checkpoint_step(run, checkpoint)
    suffix = "-whitened" if whiten else ""
    return Path(run) / EMBEDDINGS / f"{hashlib.sha256(card).hexdigest()[:12]}-step{step:06d}{suffix}"


def whitening_path(run: str | Path, step: int) -> Path:
    return Path(run) / WHITENING / f"step_{step:06d}.npz"


def run_whitening(
    run: str | Path,
    data_dir: str | Path | None,
    embodiments: Iterable[str],
    checkpoint: str | Path | None = None,
    progress: bool = False,
) -> EmbodimentWhitening:
    """The run's whitening at ``checkpoint`` for ``embodiments``, fitting (and saving) any it lacks.

    "robot" is fitted on ``data_dir``'s robot split, a demonstrator on its play clips, both
    embedded raw (and cached so). Without ``data_dir`` only a saved file can answer.
    """
    step = checkpoint_step(run, checkpoint)
    path = whitening_path(run, step)
    saved = EmbodimentWhitening.load(path) if path.is_file() else None
    missing = sorted(set(embodiments) - set(saved.embodiments if saved else ()))
    if not missing:
        assert saved is not None
        return saved
    if data_dir is None:
        have = ", ".join(saved.embodiments) if saved else "none"
        raise FileNotFoundError(
            f"{path}: no whitening for {', '.join(missing)} (fitted: {have}) and no dataset to fit it on"
        )
    cfg = run_config(run)
    raw: dict[str, list[np.ndarray]] = {}
    for name in sorted(set(missing) | ({ROBOT} if cfg.align else set())):
        split = (ROBOT, None) if name == ROBOT else ("play", name)
        videos = load_embeddings(
            run, data_dir, *split, progress=progress, whiten=False, checkpoint=checkpoint
        )
        if not videos:
            raise ValueError(f"{data_dir}: no {split[0]} videos of {name!r} to fit its whitening on")
        raw[name] = list(videos.values())
    fitted = fit_whitening({name: np.concatenate(raw[name]) for name in missing}, cfg.whiten_shrinkage)
    if cfg.align:
        fitted = align_to_robot(
            cfg, merge_whitening(None, fitted, saved), raw, [m for m in missing if m != ROBOT], progress
        )
    return merge_whitening(path, fitted, saved)


def run_config(run: str | Path) -> EncoderConfig:
    """The run's ``EncoderConfig`` (``RUN/config.json``) without loading its weights; the
    defaults for a run without one."""
    return RunDir(run).config(EncoderConfig, default=EncoderConfig())


def align_to_robot(
    cfg: EncoderConfig,
    whitening: EmbodimentWhitening,
    raw: dict[str, list[np.ndarray]],
    embodiments: Iterable[str],
    progress: bool = False,
) -> EmbodimentWhitening:
    """``whitening`` plus a rotation onto the robot's whitened cloud for each of ``embodiments``,
    from their raw videos in ``raw`` (``alignment.py``). The robot's descriptors come from
    ``raw["robot"]`` when given, else from the whitening's saved ``anchor``."""
    embodiments = list(embodiments)
    if not embodiments:
        return whitening
    rng = np.random.default_rng(cfg.seed)
    unrotated = EmbodimentWhitening(whitening.means, whitening.transforms, whitening.shrinkage)

    def descriptors(name: str) -> np.ndarray:
        videos = [unrotated.apply(z, name) for z in raw[name]]
        return window_descriptors(videos, cfg.align_descriptors, cfg.align_window, rng)

    anchor = descriptors(ROBOT) if ROBOT in raw else whitening.anchor
    if anchor is None:
        raise ValueError("no robot videos and no saved robot descriptors to align a demonstrator to")
    rotations = {}
    for name in embodiments:
        fit = fit_rotation(anchor, descriptors(name), cfg.align_restarts, seed=cfg.seed, progress=progress)
        rotations[name] = fit.rotation
    return whitening.with_rotations(rotations, anchor)


def merge_whitening(
    path: Path | None, fitted: EmbodimentWhitening, saved: EmbodimentWhitening | None = None
) -> EmbodimentWhitening:
    """Add (or replace) ``fitted``'s embodiments in the whitening file at ``path``; the merged result.

    ``saved`` is the file's content when the caller has already read it; ``path=None`` merges
    without reading or writing a file.
    """
    if saved is None and path is not None and path.is_file():
        saved = EmbodimentWhitening.load(path)
    if saved is not None:
        fitted = EmbodimentWhitening(
            {**saved.means, **fitted.means},
            {**saved.transforms, **fitted.transforms},
            fitted.shrinkage,
            {**(saved.frames or {}), **(fitted.frames or {})},
            {**(saved.rotations or {}), **(fitted.rotations or {})} or None,
            fitted.anchor if fitted.anchor is not None else saved.anchor,
        )
    if path is not None:
        fitted.save(path)
    return fitted


def whiten_from_videos(
    run: str | Path,
    embodiment: str,
    videos: Iterable[np.ndarray],
    checkpoint: str | Path | None = None,
    progress: bool = False,
) -> EmbodimentWhitening:
    """Fit the whitening of a new ``embodiment`` from its uint8 videos ``[T, H, W, 3]`` (no labels, no pairs).

    What a user runs once for their own demonstrator (e.g. human videos) before its videos
    can be embedded by a run that whitens; a service reading the same run picks it up.
    """
    from tqdm.auto import tqdm

    check_new_embodiment(run, embodiment, checkpoint)
    model, cfg, step = load_encoder(run, checkpoint)
    frames = [
        embed_video(model, v, embodiment=embodiment)
        for v in tqdm(list(videos), desc=f"embed {embodiment}", disable=not progress)
    ]
    if not frames:
        raise ValueError(f"no videos of {embodiment!r} to fit its whitening on")
    fitted = fit_whitening({embodiment: np.concatenate(frames)}, cfg.whiten_shrinkage)
    path = whitening_path(run, step)
    saved = EmbodimentWhitening.load(path) if path.is_file() else None
    if cfg.align:  # against the robot descriptors saved at training time
        if saved is None or saved.anchor is None:
            raise ValueError(f"{path}: no saved robot descriptors to align {embodiment!r} to")
        merged = merge_whitening(None, fitted, saved)
        fitted = align_to_robot(cfg, merged, {embodiment: frames}, [embodiment], progress)
    return merge_whitening(path, fitted, saved)


def check_new_embodiment(run: str | Path, embodiment: str, checkpoint: str | Path | None = None) -> None:
    """ValueError if the run already has statistics for ``embodiment``: embeddings made and stored
    with them (caches, a service's store) would no longer match ones made with new ones."""
    path = whitening_path(run, checkpoint_step(run, checkpoint))
    if path.is_file() and embodiment in EmbodimentWhitening.load(path).means:
        raise ValueError(f"{run} already has whitening statistics for {embodiment!r} ({path})")


def embed_dataset(
    run: str | Path,
    data_dir: str | Path,
    which: Iterable[tuple[str, str | None]] | None = None,
    checkpoint: str | Path | None = None,
    progress: bool = True,
    force: bool = False,
    whiten: bool | None = None,
) -> Path:
    """Embed the chosen ``(split, demonstrator)`` collections (default: all) and return the cache dir.

    Files already in the cache are reused unless ``force``; each file is written atomically.
    ``whiten`` (default: the run's config) whitens each file for its embodiment.
    """
    from tqdm.auto import tqdm

    ds = KitchenDataset(data_dir)
    whiten = run_whitens(run) if whiten is None else whiten
    folder = cache_dir(run, data_dir, checkpoint, whiten)
    folder.mkdir(parents=True, exist_ok=True)
    wanted = None if which is None else {(s, d) for s, d in which}
    todo = [(s, d, f) for s, d, f in split_files(ds) if wanted is None or (s, d) in wanted]
    manifest_path = folder / MANIFEST
    manifest = json.loads(manifest_path.read_text()) if manifest_path.is_file() else {"files": {}}
    model = None
    todo = [t for t in todo if force or not (folder / t[2]).is_file() or t[2] not in manifest["files"]]
    whitening = None
    if whiten and todo:
        whitening = run_whitening(
            run, data_dir, {embodiment_of(s, d) for s, d, _ in todo}, checkpoint, progress
        )
    for split, demo, name in todo:
        if model is None:
            model, cfg, step = load_encoder(run, checkpoint)
        arrays: dict[str, np.ndarray] = {}
        who = embodiment_of(split, demo)
        episodes = list(ds.episodes(split, demo))
        for ep in tqdm(episodes, desc=f"embed {name}", disable=not progress, leave=False):
            z = embed_video(model, ep.group["frames"][:], embodiment=who)
            arrays[ep.path] = z if whitening is None else whitening.apply(z, who)
        with atomic_path(folder / name) as tmp, tmp.open("wb") as fh:
            np.savez(fh, **arrays)
        manifest["files"][name] = {"split": split, "demonstrator": demo, "episodes": len(arrays)}
        manifest.update(
            dataset=str(data_dir),
            card_sha256=hashlib.sha256((Path(data_dir) / "card.json").read_bytes()).hexdigest(),
            step=step,
            dim=cfg.output_dim,
            slide=cfg.slide,
            whitened=bool(whiten),
        )
        write_text_atomic(manifest_path, json.dumps(manifest, indent=2) + "\n")
    return folder


def load_embeddings(
    run: str | Path,
    data_dir: str | Path,
    split: str,
    demonstrator: str | None = None,
    progress: bool = False,
    whiten: bool | None = None,
    checkpoint: str | Path | None = None,
) -> dict[str, np.ndarray]:
    """``{episode group path: [T, D]}`` for one collection, embedding (and caching) it if needed.

    ``whiten`` defaults to the run's config; ``checkpoint`` to its latest.
    """
    folder = embed_dataset(
        run, data_dir, [(split, demonstrator)], checkpoint=checkpoint, progress=progress, whiten=whiten
    )
    with np.load(folder / file_name(split, demonstrator), allow_pickle=False) as data:
        return {k: data[k] for k in data.files}
