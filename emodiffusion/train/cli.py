"""The ``train`` command (registered by emodiffusion.cli; also ``python -m emodiffusion.train``)."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer


def train_command(
    stage: str = typer.Argument(..., help="vae, adapter, denoiser or all (in that order)"),
    overrides: Optional[List[str]] = typer.Argument(None, help="dotted.key=value settings over the config file"),
    config: Optional[Path] = typer.Option(None, "--config", "-c", help="JSON config (configs/cpu-small.json, ...)"),
    resume: bool = typer.Option(False, "--resume", help="continue the run in train.out_dir exactly where it stopped"),
    force: bool = typer.Option(False, "--force", help="start again even if train.out_dir holds a run"),
    stop_after: Optional[int] = typer.Option(None, "--stop-after", help="checkpoint and stop after N steps (then --resume)"),
) -> None:
    """Train EmoDiffusion: the dual VAE, the Emotion Adapter, the latent denoisers."""
    from emodiffusion.train import run_training

    finished = run_training(stage, config, overrides or [], resume=resume, force=force, stop_after=stop_after)
    if not finished:
        typer.echo("stopped early; continue with --resume")


def main() -> None:
    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    app.command()(train_command)
    app()
