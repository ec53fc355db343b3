"""``emodiffusion render IN --audio AUDIO -o preview.mp4``: the built-in head, animated, as a video."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from emodiffusion.cli.common import Force, InFps, Output, OutFps


def render_command(
    input: Path = typer.Argument(..., help="any animation file the project writes (.npy, .npz, ARKit/Audio2Face "
                                           "JSON, Live Link Face CSV, .glb)"),
    output: Output = ...,
    audio: Optional[Path] = typer.Option(None, "--audio", help="speech to mux in (AAC); any file load_audio reads"),
    fps: OutFps = None,
    in_fps: InFps = None,
    size: int = typer.Option(512, "--size", help="width and height in pixels (even)"),
    supersample: int = typer.Option(1, "--supersample", help="render at N x the size and average down (smoother, N*N slower)"),
    workers: int = typer.Option(2, "--workers", help="processes that rasterise frames in parallel"),
    force: Force = False,
) -> None:
    """Render the animation on the built-in head with software rasterisation (CPU only), at its own rate."""
    from emodiffusion.animation import resample_linear
    from emodiffusion.export.files import ExportError
    from emodiffusion.export.readers import read_animation
    from emodiffusion.export.render import View, check_view, render_video

    if output.suffix.lower() != ".mp4":
        raise ExportError(f"{output}: the video is written as .mp4")
    view = View(size=size, supersample=supersample)
    check_view(view)
    anim = read_animation(input, fps=in_fps)
    values, rate = anim.values, anim.fps
    if fps is not None and fps != rate:
        values, rate = resample_linear(values, rate, fps), float(fps)
    with typer.progressbar(length=len(values), label="rendering", file=None) as bar:
        notes = render_video(values, rate, output, audio=audio, overwrite=force, view=view,
                             progress=lambda done, total: bar.update(1), workers=workers)
    typer.echo(f"wrote {output} ({len(values)} frames at {rate:g} fps, {size}x{size})")
    for note in (*anim.notes, *notes):
        typer.echo(f"  note: {note}")
