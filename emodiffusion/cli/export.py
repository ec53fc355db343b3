"""``emodiffusion export IN -o OUT [--format F]``: write a blendshape animation in another format."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from emodiffusion.cli.common import Force, FormatOpt, InFps, Output, OutFps, format_name


def export_command(
    input: Path = typer.Argument(..., help="any animation file the project writes: .npy (T x 51), .npz, ARKit "
                                           "or Audio2Face JSON, Live Link Face CSV, .glb"),
    output: Output = ...,
    format: FormatOpt = None,
    fps: OutFps = None,
    in_fps: InFps = None,
    head: Optional[Path] = typer.Option(None, "--head", help="glb only: your own .glb/.gltf head whose morph "
                                                             "targets carry ARKit names (any casing)"),
    track_path: Optional[str] = typer.Option(None, "--track-path", help="audio2face-json only: the audio file "
                                                                        "to name in trackPath"),
    timecode_start: Optional[str] = typer.Option(None, "--timecode-start", help="livelinkface-csv only: first "
                                                                                "timecode, hh:mm:ss:ff"),
    clip: bool = typer.Option(False, "--clip", help="clamp weights into 0..1 instead of refusing values "
                                                    "beyond the tolerance"),
    force: Force = False,
) -> None:
    """Convert a blendshape animation, keeping its frame rate, values and timecodes unless --fps asks."""
    from emodiffusion.export.files import ExportError, write_animation
    from emodiffusion.export.readers import read_animation

    name = format_name(format, output)
    opts = {}
    for option, value, owner in (("head", head, "glb"), ("track_path", track_path, "audio2face-json"),
                                 ("timecode_start", timecode_start, "livelinkface-csv")):
        if value is not None:
            if name != owner:
                raise ExportError(f"--{option.replace('_', '-')} applies to --format {owner} only, not {name}")
            opts[option] = value
    anim = read_animation(input, fps=in_fps)
    result = write_animation(anim, output, name, overwrite=force, out_fps=fps, clip=clip, **opts)
    typer.echo(f"wrote {result.path} ({result.format}, {result.frames} frames at {result.fps:g} fps)")
    for note in (*anim.notes, *result.notes):
        typer.echo(f"  note: {note}")
