"""``rhyme-client``: the SDK from the shell (``--url`` or ``RHYME_URL``; ``RHYME_API_TOKEN`` for writes)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import typer

from client.errors import RhymeAPIError, RhymeError
from client.sync import DEFAULT_URL, RhymeClient

app = typer.Typer(
    name="rhyme-client",
    help="Talk to a RHyME service: health, add clips, imagine, act.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
_url: dict[str, Any] = {}


@app.callback()
def _options(
    url: str = typer.Option(
        os.environ.get("RHYME_URL", DEFAULT_URL), "--url", help="Service URL (RHYME_URL)."
    ),
    token: str | None = typer.Option(None, "--token", help="Bearer token (default: RHYME_API_TOKEN)."),
    timeout: float = typer.Option(300.0, "--timeout", help="Seconds per request."),
) -> None:
    _url.update(url=url, token=token or os.environ.get("RHYME_API_TOKEN") or None, timeout=timeout)


def _client() -> RhymeClient:
    return RhymeClient(_url["url"], token=_url["token"], timeout=_url["timeout"])


def _echo(doc: Any) -> None:
    typer.echo(json.dumps(doc, indent=2, default=str))


def _run(fn: Any) -> Any:
    try:
        with _client() as c:
            return fn(c)
    except RhymeError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from None


@app.command("health")
def health() -> None:
    """What the service holds and has loaded."""
    h = _run(lambda c: c.health())
    _echo({"status": h.status, "clips": h.clips, "dim": h.dim, "encoder": h.encoder, "policy": h.policy})


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


@app.command("add-clips")
def add_clips(
    npz: Path | None = typer.Argument(
        None, exists=True, dir_okay=False, help=".npz: one [T, D] array per clip (or use --videos)."
    ),
    videos: Path | None = typer.Option(
        None, "--videos", exists=True, file_okay=False, help="A folder of videos, embedded by the server."
    ),
    labels: Path | None = typer.Option(
        None, "--labels", exists=True, dir_okay=False, help="With --videos: CSV or JSON, a row per video."
    ),
    task: str | None = typer.Option(None, help="Task label of every clip (.npz)."),
    demonstrator: str | None = typer.Option(
        None,
        "--demonstrator",
        "--embodiment",  # its deprecated name, still accepted
        help="Demonstrator of every clip (who recorded it, e.g. sphere-easy or human).",
    ),
    keys_as_ids: bool = typer.Option(False, "--keys-as-ids", help="Use the array names as ids ('/' -> ':')."),
    batch: int = typer.Option(1000, min=1, help="Clips per request (.npz)."),
) -> None:
    """Store clips: every array of an .npz (an `rhyme encoder embed` file), or every video of a folder."""
    if (npz is None) == (videos is None):
        typer.echo("error: give an .npz file or --videos DIR (one of them)", err=True)
        raise typer.Exit(2)
    if videos is not None:
        if labels is None:
            typer.echo("error: --videos needs --labels FILE (a row per video: file, tasks)", err=True)
            raise typer.Exit(2)
        _add_videos(videos, labels, demonstrator)
        return
    arrays = _load_npz(npz)
    clips = []
    for key, emb in arrays.items():
        clip: dict[str, Any] = {
            "embeddings": emb,
            "task": task,
            "demonstrator": demonstrator,
            "meta": {"key": key},
        }
        if keys_as_ids:
            clip["id"] = key.replace("/", ":")
        clips.append(clip)
    ids = _run(lambda c: c.add_clips(clips, batch=batch))
    _echo({"added": len(ids), "ids": ids})


def _add_videos(folder: Path, labels: Path, demonstrator: str | None) -> None:
    """One POST /clips per video, its id from its content, so a rerun adds only what is missing."""
    import hashlib

    from tqdm.auto import tqdm

    from rhyme_data.labels import LabelsError, read_labels
    from rhyme_data.video_import import VIDEO_SUFFIXES

    try:
        rows = {row.file: row for row in read_labels(labels)}
    except LabelsError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    files = sorted(p.name for p in folder.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES)
    added: list[str] = []
    already: list[str] = []
    refused = [
        {"file": f, "why": "labels row names a video that is not in the folder"}
        for f in sorted(set(rows) - set(files))
    ]
    with _client() as c, tqdm(total=len(files), desc="add clips", unit="video") as bar:
        for name in files:
            row = rows.get(name)
            if row is None:
                refused.append({"file": name, "why": "no labels row for it"})
            else:
                data = (folder / name).read_bytes()
                clip_id = "v-" + hashlib.sha256(data).hexdigest()[:40]
                try:
                    c.add_clip(
                        video=data,
                        id=clip_id,
                        task=" + ".join(row.tasks),
                        demonstrator=demonstrator,
                        meta={"source": name, "tasks": row.tasks},
                    )
                    added.append(clip_id)
                except RhymeAPIError as exc:
                    if exc.status == 409 and "already exists" in str(exc.detail):
                        already.append(name)  # added by an earlier run
                    else:
                        refused.append({"file": name, "why": f"HTTP {exc.status}: {exc.detail}"})
                except RhymeError as exc:  # the service is gone: what was added stays, a rerun goes on
                    _echo({"added": len(added), "already_stored": len(already), "refused": refused})
                    typer.echo(
                        f"error: stopped at {name}: {exc}; run the same command again to go on", err=True
                    )
                    raise typer.Exit(1) from None
            bar.update()
    _echo({"added": len(added), "already_stored": len(already), "refused": refused})
    if refused:
        typer.echo(f"error: {len(refused)} file(s) not added (listed above)", err=True)
        raise typer.Exit(1)


@app.command("imagine")
def imagine(
    video: Path | None = typer.Option(None, "--video", exists=True, dir_okay=False, help="A video to embed."),
    embeddings: Path | None = typer.Option(
        None, "--embeddings", exists=True, help=".npz or .npy embeddings."
    ),
    key: str | None = typer.Option(None, "--key", help="Which array of the .npz (default: the first)."),
    segments: int = typer.Option(4, help="Chunks the query is cut into (one clip retrieved per chunk)."),
    frames_per_segment: int = typer.Option(
        30, help="Frames each chunk is resampled to before it is compared with the clips."
    ),
    metric: str = typer.Option("ot", help="ot or tcc."),
    approx: bool = typer.Option(False, "--approx", help="Approximate search (fixed candidates)."),
) -> None:
    """Imagine-Demo for a video (needs the server's encoder) or an embedding sequence."""
    if (video is None) == (embeddings is None):
        typer.echo("error: give exactly one of --video or --embeddings", err=True)
        raise typer.Exit(2)
    emb = None
    if embeddings is not None:
        if embeddings.suffix == ".npy":
            emb = np.load(embeddings, allow_pickle=False)
        else:
            arrays = _load_npz(embeddings)
            if key is not None and key not in arrays:
                typer.echo(
                    f"error: {embeddings} has no array {key!r} (it has {sorted(arrays)[:10]})", err=True
                )
                raise typer.Exit(2)
            emb = arrays[key] if key else next(iter(arrays.values()))
    result = _run(
        lambda c: c.imagine(
            emb,
            video=video,
            segments=segments,
            frames_per_segment=frames_per_segment,
            metric=metric,
            exact=not approx,
        )
    )
    _echo(
        {
            "segments": [s.__dict__ for s in result.segments],
            "reg": result.reg,
            "metric": result.metric,
            "exact": result.exact,
            "timings_ms": result.timings_ms,
        }
    )


@app.command("act")
def act(
    video: Path = typer.Argument(
        ..., exists=True, dir_okay=False, help="Prompt video (MP4, WebM, GIF, .npz)."
    ),
    seed: int = typer.Option(0, help="Seed of the rollout's start noise (and the policy's sampling)."),
    max_steps: int | None = typer.Option(None, help="Control steps (server default 400)."),
    save_video: Path | None = typer.Option(None, "--save-video", help="Write the rollout MP4 here."),
    actions_out: Path | None = typer.Option(None, "--actions-out", help="Write the actions [N, 9] as .npy."),
    full: bool = typer.Option(False, "--full", help="Print every action, not only the shape."),
) -> None:
    """Roll the service's policy out in the sim for a prompt video."""
    result = _run(lambda c: c.act(video, seed=seed, max_steps=max_steps, save_video=save_video))
    if actions_out is not None:
        np.save(actions_out, result.actions)
    doc: dict[str, Any] = {
        "actions_shape": list(result.actions.shape),
        "completed_tasks": result.completed_tasks,
        "steps": result.steps,
        "seed": result.seed,
        "prompt_frames": result.prompt_frames,
        "timings_ms": result.timings_ms,
        "video_url": result.video_url,
    }
    if save_video is not None:
        doc["video"] = str(save_video)
    if full:
        doc["actions"] = result.actions.tolist()
    _echo(doc)


if __name__ == "__main__":
    app()
