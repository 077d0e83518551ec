"""`rhyme encoder ...` commands (thin: the work lives in ``training.encoder``).

``register(app)`` adds one Typer sub-app per component; the policy, evaluation and
reproduce commands join ``_SUBAPPS`` the same way as ``encoder``. Heavy imports (torch)
happen inside the command bodies so that ``rhyme --help`` stays fast.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

encoder_app = typer.Typer(
    help="The vision encoder phi: train, embed, evaluate retrieval.", no_args_is_help=True
)


def _fail(message: str) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


@encoder_app.command("train")
def encoder_train(
    data: Path = typer.Option(..., "--data", help="Dataset directory (rhyme data generate)."),
    demonstrator: str = typer.Option(..., "--demonstrator", help="Whose play videos to train on."),
    preset_name: str = typer.Option("small", "--preset", help="tiny, small or paper."),
    out: Path = typer.Option(..., "--out", help="Run directory (resumed if it holds checkpoints)."),
    steps: int | None = typer.Option(None, help="Override the preset's step count."),
    max_minutes: float | None = typer.Option(None, help="Stop after this much training time (0 = no limit)."),
    seed: int | None = typer.Option(None, help="Override the seed."),
    threads: int | None = typer.Option(None, help="torch threads (0 = torch's default)."),
    task_weight: float | None = typer.Option(
        None, help="Weight of the OT task-alignment loss (needs paired data)."
    ),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
) -> None:
    """Train phi on unpaired robot videos plus one demonstrator's play videos."""
    from training.encoder.config import preset
    from training.encoder.trainer import train

    try:
        cfg = preset(
            preset_name,
            steps=steps,
            max_minutes=max_minutes,
            seed=seed,
            threads=threads,
            task_weight=task_weight,
        )
        ckpt = train(cfg, data, demonstrator, out, progress=not quiet)
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    typer.echo(f"checkpoint: {ckpt}")


@encoder_app.command("embed")
def encoder_embed(
    encoder: Path = typer.Option(..., "--encoder", help="Encoder run directory."),
    data: Path = typer.Option(..., "--data", help="Dataset directory."),
    split: list[str] = typer.Option(None, "--split", help="Only these splits (robot, play, paired, eval)."),
    force: bool = typer.Option(False, "--force", help="Recompute cached files."),
    quiet: bool = typer.Option(False, "--quiet"),
) -> None:
    """Write [T, D] embeddings of every video in the dataset (cached under RUN/embeddings/)."""
    from sim.dataset import KitchenDataset
    from training.encoder.embed import embed_dataset, split_files

    try:
        which = None
        if split:
            which = [(s, d) for s, d, _ in split_files(KitchenDataset(data)) if s in set(split)]
        folder = embed_dataset(encoder, data, which, progress=not quiet, force=force)
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    typer.echo(str(folder))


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
) -> None:
    """Top-1 task accuracy of retrieving demonstrator clips for robot segments: OT, TCC, frame-level."""
    from sim.dataset import KitchenDataset
    from training.encoder.evaluate import evaluate_run

    try:
        demos = list(demonstrator or [])
        if demos == ["all"]:
            demos = KitchenDataset(data).demonstrators
        if not demos:
            meta_path = encoder / "config.json"
            if not meta_path.is_file():
                raise FileNotFoundError(f"{encoder}: no config.json; pass --demonstrator")
            demos = [json.loads(meta_path.read_text())["demonstrator"]]
        prefix = figures if figures is not None else str(encoder / "eval-")
        result = evaluate_run(encoder, data, demos, prefix, frames, max_queries, progress=not as_json)
    except (ValueError, FileNotFoundError, KeyError) as exc:
        _fail(str(exc))
    if as_json:
        typer.echo(json.dumps(result))
        return
    for demo, r in result.items():
        accs = "  ".join(f"{m} {r[m]:.1%}" for m in ("ot", "tcc", "frame_centroid", "frame_best"))
        typer.echo(f"{demo}: {accs}  ({r['queries']} queries, {r['clips']} clips)")


# Sub-apps of the training package; later components (policy, eval, reproduce) add theirs here.
_SUBAPPS: tuple[tuple[str, typer.Typer], ...] = (("encoder", encoder_app),)


def register(app: typer.Typer) -> None:
    """Add the training package's command groups to the top-level ``rhyme`` app."""
    for name, sub in _SUBAPPS:
        app.add_typer(sub, name=name)
