"""``rhyme serve``: run the retrieval service with uvicorn."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("serve")
    def serve(
        store: Path = typer.Option(..., "--store", help="Store directory (created if missing)."),
        host: str = typer.Option("127.0.0.1", "--host"),
        port: int = typer.Option(8000, "--port"),
        dim: int | None = typer.Option(None, "--dim", help="Embedding dimension of a new store."),
        max_body_mb: float | None = typer.Option(
            None, "--max-body-mb", help="Request body limit (default 64)."
        ),
        reg: float | None = typer.Option(None, "--reg", help="Default Sinkhorn regularisation (0.05)."),
        audit_rate: float | None = typer.Option(
            None, "--audit-rate", help="Share of approximate queries audited."
        ),
        log_level: str = typer.Option("info", "--log-level"),
    ) -> None:
        """Serve /clips, /imagine, /healthz, /metrics (one process: the index lives in memory).

        RHYME_API_TOKEN, when set, protects the write endpoints.
        """
        import uvicorn

        from server.app import create_app
        from server.settings import MB, Settings

        settings = Settings.from_env(
            store_dir=store,
            dim=dim,
            max_body_bytes=int(max_body_mb * MB) if max_body_mb is not None else None,
            reg=reg,
            audit_rate=audit_rate,
        )
        uvicorn.run(create_app(settings), host=host, port=port, log_level=log_level, workers=1)
