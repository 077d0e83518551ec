"""``rhyme serve``: run the service with uvicorn (models loaded by path or from a manifest)."""

from __future__ import annotations

from pathlib import Path

import typer

from rhyme_common.cli import fail


def serve_command(
    store: Path | None = typer.Option(
        None,
        "--store",
        help="Store directory (created if missing); default: the manifest's store for the demonstrator.",
    ),
    host: str = typer.Option(
        "127.0.0.1", "--host", help="Address to bind (loopback by default; set a token before 0.0.0.0)."
    ),
    port: int = typer.Option(8000, "--port", help="TCP port."),
    encoder: Path | None = typer.Option(None, "--encoder", help="Encoder run: enables video uploads."),
    policy: Path | None = typer.Option(None, "--policy", help="Policy run: enables /act (needs an encoder)."),
    manifest: Path | None = typer.Option(
        None, "--manifest", help="manifest.json from `rhyme reproduce` (with --demonstrator)."
    ),
    demonstrator: str | None = typer.Option(None, "--demonstrator", help="Which manifest entries to load."),
    mode: str | None = typer.Option(
        None, "--mode", help="Manifest policy: xskill, rhyme-ot (default), rhyme-tcc, oracle."
    ),
    dim: int | None = typer.Option(None, "--dim", help="Embedding dimension of a new store."),
    index_storage: str | None = typer.Option(
        None, "--index-storage", help="float32 (default) or float16: how the index holds clips."
    ),
    index_on_disk: bool | None = typer.Option(
        None,
        "--index-on-disk/--index-in-ram",
        help="Keep the index's clips in a file under STORE/index, not RAM.",
    ),
    backend: str | None = typer.Option(
        None, "--backend", help="local (default) or ray: where the index's shards live."
    ),
    shards: int | None = typer.Option(None, "--shards", help="Index shards (default 1; see --backend)."),
    max_body_mb: float | None = typer.Option(None, "--max-body-mb", help="Request body limit (default 64)."),
    reg: float | None = typer.Option(None, "--reg", help="Default Sinkhorn regularisation (0.05)."),
    audit_rate: float | None = typer.Option(
        None, "--audit-rate", help="Share of approximate queries audited."
    ),
    inference_steps: int | None = typer.Option(
        None,
        "--inference-steps",
        help="Denoising network calls per action chunk (default: the policy's own).",
    ),
    log_level: str = typer.Option(
        "info", "--log-level", help="uvicorn log level: critical, error, warning, info, debug, trace."
    ),
    print_openapi: bool = typer.Option(
        False,
        "--print-openapi",
        help="Print the service's OpenAPI document (no store opened, no models loaded) and exit.",
    ),
) -> None:
    """Serve /clips, /imagine, /act, /healthz, /metrics (one process: the index lives in memory).

    RHYME_API_TOKEN, when set, guards writes, /imagine and /act (docs/SECURITY.md).
    """
    import uvicorn
    from pydantic import ValidationError

    from server.app import create_app

    if print_openapi:  # what clients are generated from: docs/openapi.json is this, committed
        import json

        from server.settings import Settings as _Settings

        typer.echo(json.dumps(create_app(_Settings()).openapi(), indent=1, sort_keys=True))
        return
    from server.loading import ModelConfigError, resolve_models
    from server.settings import MB, Settings

    try:
        settings = Settings.from_env(
            dim=dim,
            index_storage=index_storage,
            index_on_disk=index_on_disk,
            index_backend=backend,
            index_shards=shards,
            max_body_bytes=int(max_body_mb * MB) if max_body_mb is not None else None,
            reg=reg,
            audit_rate=audit_rate,
            encoder_run=encoder,
            policy_run=policy,
            manifest=manifest,
            demonstrator=demonstrator,
            mode=mode,
            policy_inference_steps=inference_steps,
        )
    except ValidationError as exc:  # e.g. RHYME_MAX_BODY_BYTES=lots: every bad setting, named
        fail(
            "; ".join(
                f"setting {err['loc'][0]} (RHYME_{str(err['loc'][0]).upper()}): {err['msg']}"
                for err in exc.errors()
            )
        )
    # Check the model paths here, so a typo is one clear line rather than a startup traceback.
    try:
        paths = resolve_models(settings)
    except ModelConfigError as exc:
        fail(str(exc))
    # --store, then RHYME_STORE_DIR, then the manifest's play store of the demonstrator.
    from_env = settings.store_dir if settings.was_given("store_dir") else None
    chosen = store or from_env or paths.store_dir
    if chosen is None:
        fail("--store DIR is needed (no manifest store for the demonstrator)")
    settings = settings.replace(store_dir=Path(chosen))
    # One server per store (the store takes the lock itself; this makes it one clear line).
    from retrieval.errors import StoreLocked
    from retrieval.locks import DirectoryLock

    try:
        settings.store_dir.mkdir(parents=True, exist_ok=True)
        DirectoryLock(settings.store_dir).release()
    except StoreLocked as exc:
        fail(str(exc))
    # A damaged store file: one line naming it and the way back, not a startup traceback.
    from retrieval.integrity import damaged_store_message, quick_check
    from retrieval.store import DB_NAME

    if (settings.store_dir / DB_NAME).is_file():
        problem = quick_check(settings.store_dir)
        if problem is not None:
            fail(damaged_store_message(settings.store_dir, problem))
    from server.protocol import with_header_timeout

    uvicorn.run(
        create_app(settings),
        host=host,
        port=port,
        log_level=log_level,
        workers=1,
        http=with_header_timeout(settings.header_timeout_s),
    )


def register(app: typer.Typer) -> None:
    app.command("serve")(serve_command)
