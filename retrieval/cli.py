"""``rhyme imagine``: Imagine-Demo for every episode of a dataset, offline, for the trainer;
``rhyme store check / recover / backup``: a damaged store named and salvaged, a live one copied."""

from __future__ import annotations

from pathlib import Path

import typer

from rhyme_common.cli import fail  # the one usage-error exit of every rhyme command

store_app = typer.Typer(
    help="The play-clip store's files: check them, salvage a damaged store, back up a live one.",
    no_args_is_help=True,
)


@store_app.command("check")
def store_check(
    directory: Path = typer.Argument(..., help="Clip store directory (read only)."),
    as_json: bool = typer.Option(False, "--json", help="Print the whole report as JSON."),
) -> None:
    """Integrity of the SQLite file, every clip's embeddings against its row, the index's inputs.

    Exit status 0: sound; 1: damaged (what and where in the report); 2: not a store.
    """
    import json

    from retrieval.integrity import StoreDamaged, check_store

    try:
        report = check_store(directory)
    except (StoreDamaged, FileNotFoundError) as exc:
        fail(str(exc))
    doc = report.to_dict()
    if as_json:
        typer.echo(json.dumps(doc, indent=2))
    else:
        typer.echo(
            f"{directory}: {'sound' if report.ok else 'DAMAGED'}; {report.clips} clips, "
            f"{report.readable_rows} readable, {len(report.bad_rows)} with bad contents, "
            f"{len(report.unreadable_keys)} unreadable"
        )
        for line in report.file_errors[:20]:
            typer.echo(f"  file: {line}")
        for clip_id, why in list(report.bad_rows.items())[:20]:
            typer.echo(f"  clip {clip_id}: {why}")
        if report.stale_index_files:
            typer.echo(f"  {INDEX_NOTE}")
        if not report.ok:
            typer.echo(f"salvage it: rhyme store recover {directory} --out NEW")
    raise typer.Exit(0 if report.ok else 1)


INDEX_NOTE = "the on-disk index under index/ is a cache: the next open rebuilds it from the table"


@store_app.command("recover")
def store_recover(
    directory: Path = typer.Argument(..., help="The damaged store (read only; never changed)."),
    out: Path = typer.Option(..., "--out", help="A new store directory for every clip that can be read."),
) -> None:
    """Copy every readable, sound clip into a new store; print how many were recovered and lost."""
    import json

    from retrieval.integrity import StoreDamaged, recover_store

    try:
        result = recover_store(directory, out)
    except (StoreDamaged, FileNotFoundError, FileExistsError) as exc:
        fail(str(exc))
    typer.echo(json.dumps(result, indent=2))
    typer.echo(
        f"recovered {result['recovered']} clips, lost {result['lost']}; serve it: rhyme serve --store {out}"
    )


@store_app.command("backup")
def store_backup(
    directory: Path = typer.Argument(..., help="The store (may be served and written to meanwhile)."),
    out: Path = typer.Option(..., "--out", help="A new directory for the copy."),
) -> None:
    """A consistent copy of a live store (SQLite's online backup), servable with rhyme serve --store OUT."""
    import json

    from retrieval.integrity import StoreDamaged, backup_store

    try:
        result = backup_store(directory, out)
    except (StoreDamaged, FileNotFoundError, FileExistsError) as exc:
        fail(str(exc))
    typer.echo(json.dumps(result))


def imagine_command(
    store: Path = typer.Option(..., "--store", help="Clip store directory (opened read-only)."),
    robot_embeddings: str = typer.Option(
        ...,
        "--robot-embeddings",
        help="Episodes: .npz, .h5[:group] or zarr dir, one [T, D] array per episode.",
    ),
    out: Path = typer.Option(..., "--out", help="Results JSON (per episode: segments, clip ids, distances)."),
    out_embeddings: Path | None = typer.Option(
        None,
        "--out-embeddings",
        help="Also write the imagined demos' embeddings here (.npz, one per episode).",
    ),
    segments: int = typer.Option(
        4, "--segments", help="Chunks the query is cut into (one clip retrieved per chunk)."
    ),
    frames_per_segment: int = typer.Option(
        30,
        "--frames-per-segment",
        help="Frames each chunk is resampled to before it is compared with the clips.",
    ),
    metric: str = typer.Option("ot", "--metric", help="ot or tcc."),
    exact: bool = typer.Option(True, "--exact/--approx", help="Certified exact (default) or approximate."),
    reg: float = typer.Option(0.05, "--reg", help="Sinkhorn regularisation."),
    candidates: int = typer.Option(64, "--candidates", help="Candidates per segment with --approx."),
    index_storage: str = typer.Option(
        "float32", "--index-storage", help="float32 or float16: how the index holds the clips."
    ),
    index_on_disk: bool = typer.Option(
        False,
        "--index-on-disk/--index-in-ram",
        help="Keep the index's clips in a file (a temporary folder), not RAM.",
    ),
    backend: str = typer.Option("local", "--backend", help="local or ray: where the index's shards live."),
    shards: int = typer.Option(1, "--shards", help="Index shards (clips spread by key)."),
) -> None:
    """Answer every episode with the same imagine_demo the service runs."""
    import json

    import numpy as np

    from retrieval.datasets import open_episodes
    from retrieval.errors import RetrievalError
    from retrieval.imagine import imagine_episodes
    from retrieval.store import ClipStore

    episodes = open_episodes(robot_embeddings)
    results: dict[str, dict] = {}
    imagined: dict[str, np.ndarray] = {}
    try:
        opened = ClipStore(
            store,
            read_only=True,
            progress=True,
            index_storage=index_storage,
            index_on_disk=index_on_disk,
            shards=shards,
            backend=backend,
        )
    except (ValueError, RuntimeError) as exc:  # an unknown --index-storage or --backend, Ray missing
        fail(str(exc))
    with opened as clip_store:
        try:
            for name, result in imagine_episodes(
                clip_store,
                episodes,
                segments=segments,
                frames_per_segment=frames_per_segment,
                metric=metric,
                exact=exact,
                include_embeddings=out_embeddings is not None,
                reg=reg,
                approx_candidates=candidates,
            ):
                results[name] = result.to_dict()
                if result.embeddings is not None:
                    imagined[name] = result.embeddings
        except RetrievalError as exc:
            fail(str(exc))
        finally:
            episodes.close()
        summary = {
            "store": str(store),
            "clips": len(clip_store),
            "metric": metric,
            "exact": exact,
            "reg": reg,
            "segments": segments,
            "frames_per_segment": frames_per_segment,
            "episodes": results,
        }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(summary, indent=1))
    if out_embeddings is not None:
        np.savez(out_embeddings, **imagined)
    typer.echo(f"{len(results)} episodes -> {out}")


def register(app: typer.Typer) -> None:
    app.command("imagine")(imagine_command)
    app.add_typer(store_app, name="store")
