"""`rhyme data ...` commands that read, convert, import and export datasets (thin: the work
lives in the modules). The ``data`` group is defined here; ``sim/cli.py`` adds ``generate``,
which generates through the simulator, to the same group."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from rhyme_common.cli import fail
from sim.constants import CONTROL_HZ

data_app = typer.Typer(help="Generate and inspect datasets.", no_args_is_help=True)


def _open(data: Path):
    from rhyme_data.dataset import KitchenDataset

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
    from rhyme_data.gallery import make_gallery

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
    from rhyme_data.dataset import group_path
    from rhyme_data.video import write_video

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

    from rhyme_data.dataset import FormatError, all_episodes
    from rhyme_data.hdf5_format import export_hdf5
    from rhyme_data.lerobot_format import export_lerobot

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

    from rhyme_data.dataset import FormatError
    from rhyme_data.hdf5_format import import_hdf5
    from rhyme_data.lerobot_import import import_lerobot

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

    from rhyme_data.labels import LabelsError
    from rhyme_data.video_import import VIDEO_SUFFIXES, import_videos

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
    app.add_typer(data_app, name="data")
