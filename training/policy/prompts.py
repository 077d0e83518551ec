"""Where each training mode's prompts come from.

Every mode trains the alignment transformer on the robot's own video (``robot``); the
mode adds one more prompt source per robot episode:

* ``xskill``: nothing more (demonstrator prompts are zero-shot at test time);
* ``rhyme-ot`` / ``rhyme-tcc``: the *imagined* demo, the play clips Imagine-Demo retrieves
  for the episode's segments (OT or TCC) from the demonstrator's play store, composed;
* ``oracle``: the truly paired demonstrator video of the same episode.

The imagined demos are computed once per policy run and cached in ``RUN/prompts/``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from rhyme_common.atomic import atomic_path
from rhyme_data.dataset import KitchenDataset
from training.encoder.embed import load_embeddings, run_whitens
from training.modes import base_mode, encoder_whitening

PROMPTS = "prompts"


def clip_id_of(group_path: str) -> str:
    """A store id for a play clip's zarr group path (``/`` is not allowed in ids)."""
    return group_path.replace("/", ":")


def build_play_store(
    encoder_run: str | Path, data_dir: str | Path, demonstrator: str, store_dir: str | Path
) -> None:
    """The demonstrator's play clips, embedded by the encoder, in a durable ``ClipStore``.

    Idempotent: clips already in the store are skipped. A store that holds them all is only
    opened read-only, so runs sharing a built store (policies trained side by side) do not
    contend for its one writer. Task labels are stored for evaluation and inspection only
    (training never reads them).
    """
    from retrieval.store import DB_NAME, ClipStore, NewClip

    embeddings = load_embeddings(encoder_run, data_dir, "play", demonstrator)
    have: set[str] = set()
    if (Path(store_dir) / DB_NAME).exists():
        with ClipStore(store_dir, read_only=True) as store:
            have = set(store.clip_ids())
    missing = {path: z for path, z in embeddings.items() if clip_id_of(path) not in have}
    if not missing:
        return
    labels = {ep.path: ep.tasks for ep in KitchenDataset(data_dir).episodes("play", demonstrator)}
    with ClipStore(store_dir) as store:
        have = set(store.clip_ids())  # a writer may have added some since the read
        new = [
            NewClip(
                z,
                clip_id_of(path),
                task="+".join(labels.get(path, [])),
                demonstrator=demonstrator,
                meta={"path": path},
            )
            for path, z in sorted(missing.items())
            if clip_id_of(path) not in have
        ]
        if new:
            store.add_many(new)


def imagined_prompts(
    robot: dict[str, np.ndarray],
    metric: str,
    store_dir: str | Path | None = None,
    imagine_url: str | None = None,
    segments: int = 4,
    frames_per_segment: int = 30,
    progress: bool = True,
) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
    """Imagine-Demo for every robot episode: ``({episode: [T', D]}, {episode: answer})``.

    In-process over the store at ``store_dir``, or through a running service at
    ``imagine_url`` (the same ``imagine_demo`` answers both).
    """
    prompts: dict[str, np.ndarray] = {}
    answers: dict[str, dict] = {}
    if imagine_url:
        import dataclasses

        from tqdm.auto import tqdm

        from client import RhymeClient, RhymeError

        with RhymeClient(imagine_url, timeout=300.0) as service:
            for name in tqdm(sorted(robot), desc=f"imagine ({metric})", disable=not progress):
                try:
                    result = service.imagine(
                        robot[name],
                        segments=segments,
                        frames_per_segment=frames_per_segment,
                        metric=metric,
                        include_embeddings=True,
                    )
                except RhymeError as exc:
                    raise RuntimeError(f"{imagine_url}/imagine failed for {name}: {exc}") from exc
                prompts[name] = np.asarray(result.embeddings, dtype=np.float32)
                answers[name] = {k: v for k, v in dataclasses.asdict(result).items() if k != "embeddings"}
        return prompts, answers
    from retrieval.imagine import imagine_episodes
    from retrieval.store import ClipStore

    if store_dir is None:
        raise ValueError("imagined prompts need a play store (store_dir) or a service (imagine_url)")
    with ClipStore(store_dir, read_only=True) as store:
        for name, result in imagine_episodes(
            store,
            robot,
            progress=progress,
            segments=segments,
            frames_per_segment=frames_per_segment,
            metric=metric,
            include_embeddings=True,
        ):
            prompts[name] = result.embeddings
            answers[name] = result.to_dict()
    return prompts, answers


def confident_episodes(answers: dict[str, dict], keep: float) -> set[str]:
    """The ``ceil(keep * n)`` episodes whose imagined demo Imagine-Demo is surest of.

    An imagined demo is as right as its worst segment, so an episode scores
    ``max_i d_i``, the largest distance (OT or TCC) between one of its segments and the
    clip retrieved for it; the lowest scores are kept (ties by name). No labels are read.
    On the `small` data the kept quarter shows exactly the robot's tasks about twice as
    often as all episodes do, yet a policy prompted so scored no better (docs/RESULTS.md,
    "Keeping the surest imagined demos").
    """
    if not 0.0 < keep <= 1.0:
        raise ValueError(f"keep must be within (0, 1], got {keep}")
    scores = {name: max(s["distance"] for s in answer["segments"]) for name, answer in answers.items()}
    ranked = sorted(scores, key=lambda name: (scores[name], name))
    return set(ranked[: math.ceil(keep * len(ranked))])


def paired_prompts(encoder_run: str | Path, data_dir: str | Path, demonstrator: str) -> dict[str, np.ndarray]:
    """The paired demonstrator video of every robot episode, keyed by the robot episode's path."""
    paired = load_embeddings(encoder_run, data_dir, "paired", demonstrator)
    prefix = f"paired/{demonstrator}/"
    return {"robot/" + k[len(prefix) :]: v for k, v in paired.items()}


def mode_prompts(
    mode: str,
    run: Path,
    encoder_run: str | Path,
    data_dir: str | Path,
    demonstrator: str,
    robot: dict[str, np.ndarray],
    store_dir: str | Path | None = None,
    imagine_url: str | None = None,
    segments: int = 4,
    frames_per_segment: int = 30,
    progress: bool = True,
) -> dict[str, dict[str, np.ndarray]]:
    """``{source: {robot episode: [T', D]}}`` for a mode; imagined demos cached under ``run``."""
    given, mode = mode, base_mode(mode)
    sources: dict[str, dict[str, np.ndarray]] = {"robot": robot}
    if mode == "oracle":
        sources["paired"] = paired_prompts(encoder_run, data_dir, demonstrator)
    elif mode.startswith("rhyme-"):
        metric = mode.split("-", 1)[1]
        folder = run / PROMPTS
        cached = folder / f"imagined-{metric}.npz"
        if cached.is_file():
            with np.load(cached) as data:
                sources["imagined"] = {k: data[k] for k in data.files}
        else:
            if store_dir is None and imagine_url is None:
                raise ValueError(f"mode {mode} needs --store or --imagine-url for Imagine-Demo")
            prompts, answers = imagined_prompts(
                robot, metric, store_dir, imagine_url, segments, frames_per_segment, progress
            )
            folder.mkdir(parents=True, exist_ok=True)
            (folder / f"imagined-{metric}.json").write_text(json.dumps(answers, indent=1) + "\n")
            with atomic_path(cached, suffix=".npz") as tmp:
                np.savez(tmp, **prompts)
            sources["imagined"] = prompts
    elif mode != "xskill":
        raise ValueError(f"unknown mode {given!r}")
    missing = [k for k in robot if any(k not in s for s in sources.values())]
    if missing:
        raise ValueError(f"{len(missing)} robot episodes have no {given} prompt, e.g. {missing[0]}")
    return sources


def check_embeddings(mode: str, encoder_run: str | Path) -> None:
    """Refuse an encoder run whose embeddings are not the ones ``mode`` is defined on (the
    ``xskill`` row is the paper's, raw; ``xskill+whiten`` whitened per embodiment)."""
    wanted = encoder_whitening(mode)
    if wanted is None or run_whitens(encoder_run) == wanted:
        return
    flag = "--whiten" if wanted else "--no-whiten"
    raise ValueError(
        f"mode {mode} is defined on {'whitened' if wanted else 'raw'} embeddings, but the encoder run "
        f"{encoder_run} {'does not whiten' if wanted else 'whitens'} them; make a view of it with "
        f"`rhyme encoder view --encoder {encoder_run} {flag} --out VIEW` and pass --encoder VIEW"
    )
