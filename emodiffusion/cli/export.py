"""``emodiffusion export IN --format F -o OUT``: write a blendshape animation in another format."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from emodiffusion.blendshapes import BlendshapeNameError
from emodiffusion.export.files import FORMATS, ExportError, export_animation, format_for_path, read_animation
from emodiffusion.export.gltf import GltfError
from emodiffusion.fileio import OutputExistsError

_FORMAT_HELP = "; ".join(f"{f.name} ({'/'.join(f.suffixes)}): {f.description}" for f in FORMATS.values())


def export_command(
    input: Path = typer.Argument(..., help="blendshape file: corpus clip .npy (T x 51), .npz, ARKit or "
                                           "Audio2Face JSON, or a Live Link Face CSV"),
    output: Path = typer.Option(..., "-o", "--output", help="file to write"),
    format: Optional[str] = typer.Option(None, "--format", "-f",
                                         help=f"output format (default: from the suffix). {_FORMAT_HELP}"),
    fps: Optional[float] = typer.Option(None, "--fps", help="frame rate of an .npy input (default 25); for a "
                                                            "Live Link Face CSV its timecode rate if not detected"),
    out_fps: Optional[float] = typer.Option(None, "--out-fps", help="resample the output to this rate "
                                                                    "(Live Link Face CSV: 60 by default, or 30)"),
    head: Optional[Path] = typer.Option(None, "--head", help="glb only: your own .glb/.gltf head whose morph "
                                                             "targets carry ARKit names (any casing)"),
    track_path: Optional[str] = typer.Option(None, "--track-path", help="audio2face-json only: the audio file "
                                                                        "to name in trackPath"),
    timecode_start: Optional[str] = typer.Option(None, "--timecode-start", help="livelinkface-csv only: first "
                                                                                "timecode, hh:mm:ss:ff"),
    clip: bool = typer.Option(False, "--clip", help="clamp weights into 0..1 instead of refusing values "
                                                    "beyond the tolerance"),
    force: bool = typer.Option(False, "--force", help="replace OUT if it exists"),
) -> None:
    """Convert a blendshape animation to an ARKit / Audio2Face JSON, .npy/.npz, Live Link Face CSV or GLB."""
    try:
        name = format if format is not None else format_for_path(output)
        opts = {}
        for option, value, owner in (("head", head, "glb"), ("track_path", track_path, "audio2face-json"),
                                     ("timecode_start", timecode_start, "livelinkface-csv")):
            if value is not None:
                if name != owner:
                    raise ExportError(f"--{option.replace('_', '-')} applies to --format {owner} only")
                opts[option] = value
        anim = read_animation(input, fps=fps)
        result = export_animation(anim.values, anim.fps, output, name, rotations=anim.rotations,
                                  overwrite=force, out_fps=out_fps, clip=clip, **opts)
    except (ExportError, GltfError, BlendshapeNameError, OutputExistsError, ValueError, OSError) as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(1)
    typer.echo(f"wrote {result.path} ({result.format}, {result.frames} frames at {result.fps:g} fps)")
    for note in result.notes:
        typer.echo(f"  note: {note}")
