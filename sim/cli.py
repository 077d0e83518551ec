"""`rhyme sim ...` and `rhyme data ...` commands (thin: the work lives in the modules)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import NoReturn

import typer

from sim.constants import CONTROL_HZ

sim_app = typer.Typer(help="The simulated kitchen and its scripted expert.", no_args_is_help=True)
data_app = typer.Typer(help="Generate and inspect datasets.", no_args_is_help=True)


def fail(message: str) -> NoReturn:
    """One line on stderr, exit status 2: how every ``rhyme`` command reports a usage error."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


def parse_seeds(spec: str) -> list[int]:
    """``"0-49"``, ``"3"`` or ``"1,5,9"`` -> seeds."""
    seeds: list[int] = []
    try:
        for part in spec.split(","):
            part = part.strip()
            if "-" in part:
                lo, hi = (int(x) for x in part.split("-", 1))
                if hi < lo:
                    raise ValueError
                seeds.extend(range(lo, hi + 1))
            elif part:
                seeds.append(int(part))
    except ValueError:
        raise ValueError(f"bad --seeds {spec!r}: use a range like 0-49 or a list like 1,5,9") from None
    if not seeds or min(seeds) < 0:
        raise ValueError(f"bad --seeds {spec!r}: need one or more non-negative seeds")
    return seeds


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


def _open(data: Path):
    from sim.dataset import KitchenDataset

    try:
        return KitchenDataset(data)
    except FileNotFoundError as exc:
        fail(str(exc))


@data_app.command("show")
def show_cmd(
    data: Path = typer.Argument(..., help="Dataset directory."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Counts of episodes and frames per split and demonstrator."""
    summary = _open(data).summary()
    typer.echo(json.dumps(summary) if as_json else json.dumps(summary, indent=2))


@data_app.command("gallery")
def gallery_cmd(
    data: Path = typer.Argument(..., help="Dataset directory."),
    out: Path = typer.Option(..., help="PNG to write."),
    frames_per_task: int = typer.Option(3, min=1, max=8, help="Frames shown per task in each row."),
) -> None:
    """A contact sheet: a few frames of each demonstrator doing each task."""
    from sim.gallery import make_gallery

    path = make_gallery(_open(data), out, frames_per_task=frames_per_task)
    typer.echo(str(path))


@data_app.command("export-video")
def export_video_cmd(
    data: Path = typer.Argument(..., help="Dataset directory."),
    split: str = typer.Option(..., help="robot | play | paired | eval"),
    out: Path = typer.Option(..., help="MP4 (or GIF) to write."),
    demonstrator: str | None = typer.Option(
        None, help="sphere-easy | sphere-medium | sphere-hard (| robot for eval)"
    ),
    index: int = typer.Option(0, min=0, help="Which episode of the group, in key order."),
    scale: int = typer.Option(4, min=1, max=16, help="Upscale factor for viewing."),
) -> None:
    """Write one episode's frames as a video."""
    from sim.dataset import group_path
    from sim.video import write_video

    ds = _open(data)
    try:
        path = group_path(split, index, demonstrator)
    except ValueError as exc:
        fail(str(exc))
    if path not in ds.store or not ds.store[path].attrs.get("complete", False):
        fail(f"no complete episode {path} in {data}")
    frames = ds.store[path]["frames"][:]
    write_video(out, frames, fps=CONTROL_HZ, scale=scale)
    typer.echo(str(out))


FORMATS = ("hdf5", "lerobot")  # robomimic-style HDF5; LeRobot v2.1 folders


def _check_format(fmt: str) -> None:
    if fmt not in FORMATS:
        fail(f"unknown format {fmt!r}; this version reads and writes {list(FORMATS)}")


@data_app.command("export")
def export_cmd(
    data: Path = typer.Argument(..., help="Dataset directory."),
    fmt: str = typer.Option(
        "hdf5", "--format", help="hdf5 (robomimic's layout) or lerobot (v2.1 folders); docs/DATASETS.md."
    ),
    out: Path = typer.Option(..., help="The file (.hdf5) or folder (lerobot) to write."),
) -> None:
    """Write a dataset in another format: every split, every array, losslessly."""
    from tqdm.auto import tqdm

    from sim.dataset import FormatError, all_episodes
    from sim.hdf5_format import export_hdf5
    from sim.lerobot_format import export_lerobot

    _check_format(fmt)
    ds = _open(data)
    total = sum(1 for _ in all_episodes(ds))  # reads attributes only
    export = export_hdf5 if fmt == "hdf5" else export_lerobot
    try:
        with tqdm(total=total, desc="export", unit="episode") as bar:
            counts = export(data, out, progress=bar.update)
    except FormatError as exc:
        fail(str(exc))
    typer.echo(json.dumps({"out": str(out), "episodes": counts}))


@data_app.command("import-robot")
def import_robot_cmd(
    source: Path = typer.Argument(
        ...,
        help="An HDF5 file (robomimic layout: data/demo_*) or a LeRobot v2.x folder (or a folder of them).",
    ),
    fmt: str = typer.Option("hdf5", "--format", help="hdf5 or lerobot."),
    out: Path = typer.Option(..., help="Dataset directory to write."),
    labels: Path | None = typer.Option(
        None,
        help='JSON {demo: {"tasks": [...], "segments": [[task, start, end], ...]}} for files without ours.',
    ),
) -> None:
    """Robot episodes (and, from our own exports, every split) into a dataset directory."""
    from tqdm.auto import tqdm

    from sim.dataset import FormatError
    from sim.hdf5_format import import_hdf5
    from sim.lerobot_format import import_lerobot

    _check_format(fmt)
    if not source.exists():
        fail(f"{source} does not exist")
    if labels is not None and not labels.is_file():
        fail(f"labels file {labels} does not exist")
    try:
        with tqdm(desc="import", unit="episode") as bar:
            read = import_hdf5 if fmt == "hdf5" else import_lerobot
            counts = read(source, out, labels, progress=bar.update)
    except (FormatError, json.JSONDecodeError) as exc:
        fail(str(exc))
    typer.echo(json.dumps({"out": str(out), "episodes": counts}))


@data_app.command("import-videos")
def import_videos_cmd(
    folder: Path = typer.Argument(..., help="A folder of videos (MP4, WebM, MKV, MOV, AVI, GIF)."),
    labels: Path = typer.Option(..., help="CSV (file,tasks[,split]; tasks ;-separated) or JSON rows."),
    demonstrator: str = typer.Option(..., help="Name for who is in the videos (e.g. human)."),
    out: Path = typer.Option(..., help="Dataset directory (created, or added to)."),
    image_size: int | None = typer.Option(
        None,
        min=16,
        max=512,
        help="Frame size for a new dataset (default 64; an existing one keeps its own).",
    ),
) -> None:
    """Demonstrator videos into a dataset's play (or eval) split; reruns import nothing twice."""
    from tqdm.auto import tqdm

    from sim.labels import LabelsError
    from sim.video_import import VIDEO_SUFFIXES, import_videos

    if not folder.is_dir():
        fail(f"{folder} is not a folder")
    if not labels.is_file():
        fail(f"labels file {labels} does not exist")
    total = sum(p.suffix.lower() in VIDEO_SUFFIXES for p in folder.iterdir())
    try:
        with tqdm(total=total, desc="import videos", unit="video") as bar:
            report = import_videos(folder, labels, demonstrator, out, image_size, progress=bar.update)
    except (LabelsError, ValueError) as exc:
        fail(str(exc))
    typer.echo(json.dumps(report.to_dict(), indent=2))
    if report.refused:
        typer.echo(f"error: {len(report.refused)} file(s) not imported (listed above)", err=True)
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.add_typer(sim_app, name="sim")
    app.add_typer(data_app, name="data")
