"""`rhyme sim ...` commands and `rhyme data generate` (thin: the work lives in the modules).

The ``data`` group and its other commands live in ``rhyme_data/cli.py``; ``generate`` is
added here because it generates through the simulator.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from rhyme_common.cli import fail, parse_seeds
from rhyme_data.cli import data_app

sim_app = typer.Typer(help="The simulated kitchen and its scripted expert.", no_args_is_help=True)


@sim_app.command("expert")
def expert_cmd(
    tasks: str = typer.Option(
        ..., help='Comma-separated tasks, e.g. "microwave,kettle,light switch,slide cabinet".'
    ),
    seeds: str = typer.Option("0-9", help="Seeds: a range 0-49 or a list 1,5,9."),
    workers: int = typer.Option(2, min=1, help="Parallel processes."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
) -> None:
    """Run the scripted expert over seeds and report per-task and sequence success."""
    from sim.evaluate_expert import evaluate_expert
    from sim.expert import check_order
    from sim.tasks import parse_tasks

    try:
        task_list = check_order(parse_tasks(tasks))
        seed_list = parse_seeds(seeds)
    except ValueError as exc:
        fail(str(exc))
    result = evaluate_expert(task_list, seed_list, workers=workers, progress=not as_json)
    if as_json:
        typer.echo(json.dumps({k: result[k] for k in ("per_task", "sequence_success", "episodes")}))
    else:
        typer.echo(json.dumps(result, indent=2))


@data_app.command("generate")
def generate_cmd(
    preset: str = typer.Option(
        "small", help="tiny | small | paper (the default of every --preset: the CPU reproduction)."
    ),
    out: Path = typer.Option(..., help="Dataset directory (created; a rerun resumes it)."),
    workers: int = typer.Option(2, help="Parallel processes."),
    seed: int = typer.Option(0, min=0, help="Base seed: the dataset is a function of it."),
    holdout: str | None = typer.Option(None, help='Held-out compositions, "a,b,c,d;e,f,g,h".'),
    noisy_share: float | None = typer.Option(
        None, help="Share of robot episodes executed with DART noise, 0-1 (default: the preset's)."
    ),
    noise_sigma: float | None = typer.Option(
        None, help="DART noise per arm joint in rad, redrawn every 8 steps (default 0.02)."
    ),
    demonstrator: list[str] = typer.Option(
        None, "--demonstrator", help="Only these sphere demonstrators (repeatable; default: the preset's)."
    ),
    image_size: int | None = typer.Option(
        None,
        "--image-size",
        min=16,
        help="Frame size in px (default: the preset's; the reference renders 128).",
    ),
) -> None:
    """Generate robot episodes, play clips, paired videos and eval prompts."""
    from sim.generate import generate

    try:
        summary = generate(
            preset,
            out,
            workers=workers,
            seed=seed,
            holdout=holdout,
            noisy_share=noisy_share,
            noise_sigma=noise_sigma,
            demonstrators=tuple(demonstrator) if demonstrator else None,
            image_size=image_size,
        )
    except ValueError as exc:
        fail(str(exc))
    typer.echo(json.dumps(summary, indent=2))


# `generate` heads the `rhyme data` listing, as it did when the group was defined here.
data_app.registered_commands.insert(0, data_app.registered_commands.pop())


def register(app: typer.Typer) -> None:
    app.add_typer(sim_app, name="sim")
