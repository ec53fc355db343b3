"""``emodiffusion serve [--host 127.0.0.1] [--port 8000]``: the HTTP service (emodiffusion.service)."""

from __future__ import annotations

from pathlib import Path

import typer

from emodiffusion.cli.common import checkpoint_help
from emodiffusion.pipeline import DEFAULT_CHECKPOINT


def serve_command(
    host: str = typer.Option("127.0.0.1", "--host", help="address to bind (loopback unless told; 0.0.0.0 for every interface)"),
    port: int = typer.Option(8000, "--port", help="TCP port"),
    checkpoint: Path = typer.Option(DEFAULT_CHECKPOINT, "--checkpoint", help=checkpoint_help('; a phones model cannot stream (/v1/stream refuses it)')),
    workers: int = typer.Option(1, "--workers", help="requests computed at once (one torch thread each)"),
    queue: int = typer.Option(8, "--queue", help="requests admitted at once (running + waiting); more get 503"),
    max_upload_mb: float = typer.Option(10.0, "--max-upload-mb", help="larger uploads get 413"),
    max_duration: float = typer.Option(60.0, "--max-duration", help="longer audio gets 413 (seconds)"),
    max_steps: int = typer.Option(50, "--max-steps", help="the most DDIM steps a request may ask for"),
    timeout: float = typer.Option(120.0, "--timeout", help="seconds before a request gets 504"),
) -> None:
    """Serve POST /v1/animate, WebSocket /v1/stream, GET /healthz and the web viewer at /."""
    for name, value in (("--workers", workers), ("--queue", queue), ("--max-steps", max_steps)):
        if value < 1:
            raise typer.BadParameter(f"must be >= 1, got {value}", param_hint=name)
    if queue < workers:
        raise typer.BadParameter(f"--queue ({queue}) must be at least --workers ({workers})", param_hint="--queue")
    if not 0 < port < 65536:
        raise typer.BadParameter(f"must be in 1..65535, got {port}", param_hint="--port")
    try:
        import uvicorn

        from emodiffusion.service import ServiceConfig, create_app
    except ImportError as exc:
        typer.echo(f"error: the service needs the live extra (pip install 'emodiffusion[live]'): {exc}", err=True)
        raise typer.Exit(2)
    cfg = ServiceConfig(workers=workers, queue=queue, max_upload_mb=max_upload_mb, max_duration_s=max_duration,
                        max_steps=max_steps, timeout_s=timeout)
    try:
        app = create_app(config=cfg, checkpoint=checkpoint)
    except (FileNotFoundError, ValueError) as exc:
        typer.echo(f"error: cannot load the checkpoint: {exc}", err=True)
        raise typer.Exit(2)
    typer.echo(f"EmoDiffusion service on http://{host}:{port}/ (API schema: /docs)")
    uvicorn.run(app, host=host, port=port, log_level="info")
