"""`rhyme encoder train / embed / view / ensemble / whiten / eval / q5`: thin commands over ``training.encoder``."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from rhyme_common.cli import fail
from training.cli.options import config_overrides

encoder_app = typer.Typer(
    help="The vision encoder phi: train, embed, evaluate retrieval.", no_args_is_help=True
)


@encoder_app.command("train")
def encoder_train(
    data: Path = typer.Option(..., "--data", help="Dataset directory (rhyme data generate)."),
    demonstrator: str = typer.Option(..., "--demonstrator", help="Whose play videos to train on."),
    preset_name: str = typer.Option("small", "--preset", help="tiny, demo, small or paper."),
    out: Path = typer.Option(..., "--out", help="Run directory (resumed if it holds checkpoints)."),
    steps: int | None = typer.Option(None, help="Override the preset's step count."),
    max_minutes: float | None = typer.Option(None, help="Stop after this much training time (0 = no limit)."),
    seed: int | None = typer.Option(None, help="Override the seed."),
    threads: int | None = typer.Option(None, help="torch threads (0 = torch's default)."),
    task_weight: float | None = typer.Option(
        None, help="Weight of the OT task-alignment loss (needs paired data)."
    ),
    settings: list[str] = typer.Option(
        None, "--set", help="Any EncoderConfig field, KEY=VALUE (JSON value), e.g. --set sampling=spread."
    ),
    device: str = typer.Option(
        "auto", "--device", help="auto (CUDA where there is one, else the CPU), cpu, cuda or cuda:N."
    ),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
) -> None:
    """Train phi on unpaired robot videos plus one demonstrator's play videos."""
    from training.encoder.config import preset
    from training.encoder.trainer import train

    try:
        cfg = preset(
            preset_name,
            **config_overrides(
                settings,
                steps=steps,
                max_minutes=max_minutes,
                seed=seed,
                threads=threads,
                task_weight=task_weight,
            ),
        )
        ckpt = train(cfg, data, demonstrator, out, progress=not quiet, device=device)
    except (ValueError, FileNotFoundError) as exc:
        fail(str(exc))
    typer.echo(f"checkpoint: {ckpt}")


@encoder_app.command("embed")
def encoder_embed(
    encoder: Path = typer.Option(..., "--encoder", help="Encoder run directory."),
    data: Path = typer.Option(..., "--data", help="Dataset directory."),
    split: list[str] = typer.Option(None, "--split", help="Only these splits (robot, play, paired, eval)."),
    force: bool = typer.Option(False, "--force", help="Recompute cached files."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
) -> None:
    """Write [T, D] embeddings of every video in the dataset (cached under RUN/embeddings/)."""
    from rhyme_data.dataset import KitchenDataset
    from training.encoder.embed import embed_dataset, split_files

    try:
        which = None
        if split:
            which = [(s, d) for s, d, _ in split_files(KitchenDataset(data)) if s in set(split)]
        folder = embed_dataset(encoder, data, which, progress=not quiet, force=force)
    except (ValueError, FileNotFoundError) as exc:
        fail(str(exc))
    typer.echo(str(folder))


@encoder_app.command("view")
def encoder_view_cmd(
    encoder: Path = typer.Option(..., "--encoder", help="Trained encoder run."),
    out: Path = typer.Option(..., "--out", help="The view's run directory."),
    whiten: bool = typer.Option(
        ..., "--whiten/--no-whiten", help="Whiten per embodiment (ours) or not (the paper's raw embeddings)."
    ),
    data: Path | None = typer.Option(
        None, "--data", help="With --whiten: fit the statistics now, on this dataset's unlabelled videos."
    ),
) -> None:
    """Make a view of an encoder run: its checkpoints, with whitening switched on or off."""
    from training.encoder.views import encoder_view

    try:
        view = encoder_view(encoder, out, whiten, data)
    except (ValueError, FileNotFoundError) as exc:
        fail(str(exc))
    typer.echo(str(view))


@encoder_app.command("ensemble")
def encoder_ensemble_cmd(
    members: list[Path] = typer.Option(
        ..., "--member", help="A finished encoder run (repeat: two or more of one config, seeds apart)."
    ),
    out: Path = typer.Option(..., "--out", help="The ensemble's run directory (new)."),
) -> None:
    """Join encoder runs into one ensemble encoder (their embeddings side by side; ensemble.py).

    `rhyme encoder train --set members=K` trains one from scratch instead.
    """
    from training.encoder.ensemble import ensemble_from_runs

    try:
        path = ensemble_from_runs(members, out)
    except (ValueError, FileNotFoundError) as exc:
        fail(str(exc))
    typer.echo(f"checkpoint: {path}")


@encoder_app.command("whiten")
def encoder_whiten(
    encoder: Path = typer.Option(..., "--encoder", help="Encoder run directory (its config has whiten on)."),
    videos: Path = typer.Option(
        ..., "--videos", help="A folder of one embodiment's videos (MP4, WebM, GIF, .npz)."
    ),
    embodiment: str = typer.Option(
        ..., "--embodiment", help="Its name, as uploads will give it (e.g. human)."
    ),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
) -> None:
    """Fit per-embodiment whitening for a new embodiment from its unlabelled videos (RUN/whitening/)."""
    from rhyme_data.video_decode import VideoError, VideoLimits, decode_video
    from training.encoder.embed import run_whitens, whiten_from_videos
    from training.encoder.model import load_encoder

    try:
        _, cfg, _ = load_encoder(encoder)
        if not run_whitens(encoder):
            raise ValueError(f"{encoder} does not whiten its embeddings (whiten is off in its config)")
        files = sorted(f for f in videos.iterdir() if f.is_file() and not f.name.startswith("."))
        if not files:
            raise FileNotFoundError(f"{videos}: no video files")
        limits = VideoLimits()  # as the service decodes uploads: resampled to the control rate
        # decoded lazily: whiten_from_videos refuses a known embodiment before reading any
        clips = (decode_video(f.read_bytes(), cfg.resize, limits, f.name) for f in files)
        fitted = whiten_from_videos(encoder, embodiment, clips, progress=not quiet)
    except (ValueError, FileNotFoundError, VideoError) as exc:
        fail(str(exc))
    frames = (fitted.frames or {}).get(embodiment)
    typer.echo(
        f"{embodiment}: whitening fitted on {frames} frames of {len(files)} videos; run has {fitted.embodiments}"
    )


@encoder_app.command("eval")
def encoder_eval(
    encoder: Path = typer.Option(..., "--encoder", help="Encoder run directory."),
    data: Path = typer.Option(..., "--data", help="Dataset directory."),
    demonstrator: list[str] = typer.Option(
        None, "--demonstrator", help="Demonstrators to evaluate (default: the one the run trained on; 'all')."
    ),
    figures: str | None = typer.Option(
        None, help="Path prefix for the t-SNE and OT-cost PNGs (default: RUN/eval-)."
    ),
    frames: int = typer.Option(30, help="Frames every sequence is resampled to."),
    max_queries: int | None = typer.Option(None, help="Evaluate a random subset of queries."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON only."),
    whiten: bool | None = typer.Option(
        None, "--whiten/--no-whiten", help="Per-embodiment whitening of z (default: the run's config)."
    ),
) -> None:
    """Top-1 task accuracy of retrieving demonstrator clips for robot segments: OT, TCC, frame-level."""
    from rhyme_data.dataset import KitchenDataset
    from training.encoder.evaluate import evaluate_run
    from training.runs import RunDir

    try:
        demos = list(demonstrator or [])
        if demos == ["all"]:
            demos = KitchenDataset(data).demonstrators
        if not demos:
            saved = RunDir(encoder).meta().get("demonstrator")
            if not saved:
                raise FileNotFoundError(f"{encoder}: the run names no demonstrator; pass --demonstrator")
            demos = [saved]
        prefix = figures if figures is not None else str(encoder / "eval-")
        result = evaluate_run(
            encoder, data, demos, prefix, frames, max_queries, progress=not as_json, whiten=whiten
        )
    except (ValueError, FileNotFoundError, KeyError) as exc:
        fail(str(exc))
    if as_json:
        typer.echo(json.dumps(result))
        return
    for demo, r in result.items():
        accs = "  ".join(f"{m} {r[m]:.1%}" for m in ("ot", "tcc", "frame_centroid", "frame_best"))
        typer.echo(
            f"{demo}: {accs}  ({r['queries']} queries, {r['clips']} clips; "
            f"its own clips told apart {r['clip_separability']:.1%})"
        )


@encoder_app.command("q5")
def encoder_q5(
    encoder: Path = typer.Option(..., "--encoder", help="The unpaired encoder run to fine-tune."),
    data: Path = typer.Option(..., "--data", help="Dataset directory (with paired episodes)."),
    demonstrator: str = typer.Option(..., "--demonstrator", help="Whose paired episodes to fine-tune on."),
    out: Path = typer.Option(..., "--out", help="Folder for one fine-tuned run per share (resumed)."),
    shares: str = typer.Option("0,0.1,0.25,0.5,1", help="Comma-separated shares of the paired episodes."),
    steps: int = typer.Option(500, help="Fine-tuning steps per share (the same for every share)."),
    task_weight: float = typer.Option(1.0, help="Weight of the OT task-alignment loss when a share > 0."),
    max_queries: int | None = typer.Option(None, help="Evaluate a random subset of queries."),
    json_out: Path | None = typer.Option(None, "--json", help="Write the curve as JSON here."),
    figure: Path | None = typer.Option(None, help="Write the curve as a PNG here."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bars."),
    whiten: bool | None = typer.Option(
        None,
        "--whiten/--no-whiten",
        help="Per-embodiment whitening in every share (default: the base run's).",
    ),
) -> None:
    """The paper's Q5: retrieval accuracy against the share of paired clips used to fine-tune."""
    from training.encoder.q5 import paired_share_curve

    try:
        values = tuple(float(v) for v in shares.split(",") if v.strip())
        curve = paired_share_curve(
            encoder,
            data,
            demonstrator,
            out,
            values,
            steps,
            task_weight,
            max_queries,
            figure,
            not quiet,
            whiten,
        )
    except (ValueError, FileNotFoundError) as exc:
        fail(str(exc))
    curve["command"] = (
        f"rhyme encoder q5 --encoder {encoder} --data {data} --demonstrator {demonstrator} --out {out} "
        f"--shares {shares} --steps {steps} --task-weight {task_weight:g}"
        + (f" --max-queries {max_queries}" if max_queries else "")
        + ({True: " --whiten", False: " --no-whiten"}[whiten] if whiten is not None else "")
    )
    text = json.dumps(curve, indent=2)
    if json_out is not None:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(text + "\n")
    typer.echo(text)
