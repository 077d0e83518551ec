"""``rhyme imagine``: Imagine-Demo for every episode of a dataset, offline, for the trainer."""

from __future__ import annotations

from pathlib import Path

import typer

from sim.cli import fail  # the one usage-error exit of every rhyme command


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
