"""`rhyme reproduce` and `rhyme reproduce-q5`: the whole experiment, stage by stage (``training.reproduce``)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from rhyme_common.cli import fail
from training.cli.options import command_line, parse_settings


def reproduce_command(
    preset_name: str = typer.Option("small", "--preset", help="tiny, demo, small or paper."),
    out: Path = typer.Option(..., "--out", help="Run directory (resumed if it exists)."),
    data: Path | None = typer.Option(
        None, "--data", help="Use this complete dataset instead of generating one."
    ),
    workers: int | None = typer.Option(None, "--workers", help="Data-generation processes."),
    demonstrator: list[str] = typer.Option(None, "--demonstrator", help="Only these demonstrators."),
    mode: list[str] = typer.Option(None, "--mode", help="Only these modes."),
    policy_seeds: int | None = typer.Option(
        None,
        "--policy-seeds",
        min=1,
        help="Policies per cell (seeds 0..N-1); cells report mean ± SE over seeds (default: the preset's).",
    ),
    encoder_set: list[str] = typer.Option(
        None,
        "--encoder-set",
        help="An EncoderConfig field for every encoder of the run, KEY=VALUE (JSON value), "
        "e.g. --encoder-set whiten=false (the paper's unwhitened embeddings); an encoder already "
        "in --out trained otherwise is refused.",
    ),
    report_only: bool = typer.Option(
        False,
        "--report-only",
        help="Only rewrite results.json / REPORT.md / results.png from the run's evaluations on disk.",
    ),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
) -> None:
    """Data -> encoders -> stores -> imagined pairs -> 4 modes x 3 demonstrators -> evaluation -> report."""
    from rhyme_common.configs import preset
    from training.report import markdown_table
    from training.reproduce import PRESETS, encoder_config, report_from_disk, reproduce

    if report_only:
        try:
            document = report_from_disk(out, command_line())
        except (ValueError, FileNotFoundError) as exc:
            fail(str(exc))
        typer.echo(markdown_table(document["results"]))
        typer.echo(f"results: {out / 'results.json'}  report: {out / 'REPORT.md'}")
        return

    try:
        cfg = preset(PRESETS, preset_name)
    except ValueError as exc:
        fail(str(exc))
    changes: dict = {}
    if workers:
        changes["workers"] = workers
    if demonstrator:
        changes["demonstrators"] = tuple(demonstrator)
    if mode:
        changes["modes"] = tuple(mode)
    if policy_seeds:
        changes["policy_seeds"] = policy_seeds
    try:
        if encoder_set:
            changes["encoder_set"] = tuple(parse_settings(encoder_set).items())
            # an unknown field or a bad value fails here, before any stage runs
            encoder_config(cfg.replace(**changes))
        document = reproduce(cfg.replace(**changes), out, data, progress=not quiet, command=command_line())
    except (ValueError, FileNotFoundError) as exc:
        fail(str(exc))
    typer.echo(markdown_table(document["results"]))
    typer.echo(f"results: {out / 'results.json'}  report: {out / 'REPORT.md'}")


def reproduce_combine_command(
    runs: list[Path] = typer.Argument(..., help="Reproduction runs, each of some demonstrators."),
    out: Path = typer.Option(..., "--out", help="Folder for the combined report (a new one)."),
) -> None:
    """One report (results.json, REPORT.md, results.png) from runs of single demonstrators."""
    from training.combine import combine
    from training.report import markdown_table

    try:
        document = combine(list(runs), out, command_line())
    except (ValueError, FileNotFoundError) as exc:
        fail(str(exc))
    typer.echo(markdown_table(document["results"]))
    typer.echo(f"results: {out / 'results.json'}  report: {out / 'REPORT.md'}")


def reproduce_q5_command(
    preset_name: str = typer.Option("small", "--preset", help="tiny, small or paper (as `rhyme reproduce`)."),
    out: Path = typer.Option(
        ..., "--out", help="Run directory (a `rhyme reproduce` run reuses its encoder)."
    ),
    data: Path | None = typer.Option(
        None, "--data", help="Use this complete dataset instead of generating one."
    ),
    demonstrator: str = typer.Option("sphere-hard", "--demonstrator", help="Whose paired clips fine-tune."),
    shares: str = typer.Option("0,0.1,0.25,0.5,1", help="Comma-separated shares of the paired episodes."),
    steps: int = typer.Option(500, help="Encoder fine-tuning steps per share (the same for every share)."),
    task_weight: float = typer.Option(1.0, help="Weight of the OT task-alignment loss when a share > 0."),
    json_out: Path | None = typer.Option(None, "--json", help="Also write the curve document here."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bars."),
) -> None:
    """The paper's Q5 end to end: RHyME-OT task recall against the share of paired clips."""
    from rhyme_common.configs import preset
    from training.reproduce import PRESETS
    from training.reproduce_q5 import reproduce_q5

    try:
        cfg = preset(PRESETS, preset_name)
        values = tuple(float(v) for v in shares.split(",") if v.strip())
        document = reproduce_q5(cfg, out, data, demonstrator, values, steps, task_weight, progress=not quiet)
    except (ValueError, FileNotFoundError) as exc:
        fail(str(exc))
    document["command"] = (
        f"rhyme reproduce-q5 --preset {preset_name} --out {out}"
        + (f" --data {data}" if data else "")
        + f" --demonstrator {demonstrator} --shares {shares} --steps {steps} --task-weight {task_weight:g}"
    )
    text = json.dumps(document, indent=2)
    if json_out is not None:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(text + "\n")
    for share, recall, se in zip(
        document["shares"], document["task_recall"], document["task_recall_stderr"], strict=True
    ):
        typer.echo(f"paired share {share:.0%}: task recall {recall:.1%} ± {(se or 0):.1%}")
    typer.echo(f"curve: {Path(out) / 'q5' / demonstrator / 'q5.json'}")
