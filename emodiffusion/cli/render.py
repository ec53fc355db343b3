"""``emodiffusion render IN --audio AUDIO -o preview.mp4``: the built-in head, animated, as a video."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from emodiffusion.blendshapes import BlendshapeNameError
from emodiffusion.export.files import ExportError, read_animation
from emodiffusion.fileio import OutputExistsError


def render_command(
    input: Path = typer.Argument(..., help="blendshape file (.npy T x 51, .npz, ARKit/Audio2Face JSON, Live Link Face CSV)"),
    output: Path = typer.Option(..., "-o", "--output", help="video to write (.mp4, H.264)"),
    audio: Optional[Path] = typer.Option(None, "--audio", help="speech to mux in (AAC); any file load_audio reads"),
    fps: Optional[float] = typer.Option(None, "--fps", help="frame rate of an .npy input (default 25)"),
    size: int = typer.Option(512, "--size", help="width and height in pixels (even)"),
    supersample: int = typer.Option(1, "--supersample", help="render at N x the size and average down (smoother, N*N slower)"),
    workers: int = typer.Option(2, "--workers", help="processes that rasterise frames in parallel"),
    force: bool = typer.Option(False, "--force", help="replace OUT if it exists"),
) -> None:
    """Render the animation on the built-in head with software rasterisation (CPU only)."""
    from emodiffusion.export.render import View, render_video

    if output.suffix.lower() != ".mp4":
        typer.echo(f"error: {output}: the video is written as .mp4", err=True)
        raise typer.Exit(1)
    try:
        anim = read_animation(input, fps=fps)
        with typer.progressbar(length=len(anim.values), label="rendering", file=None) as bar:
            notes = render_video(anim.values, anim.fps, output, audio=audio, overwrite=force,
                                 view=View(size=size, supersample=supersample),
                                 progress=lambda done, total: bar.update(1), workers=workers)
    except (ExportError, BlendshapeNameError, OutputExistsError, ValueError, OSError) as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(1)
    typer.echo(f"wrote {output} ({len(anim.values)} frames at {anim.fps:g} fps, {size}x{size})")
    for note in notes:
        typer.echo(f"  note: {note}")
