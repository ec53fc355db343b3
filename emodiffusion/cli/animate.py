"""``emodiffusion animate AUDIO... -o OUT``: speech files -> blendshape animation files."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

#: The checkpoint shipped inside the package (trained on the synthetic corpus; see README).
DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[1] / "weights" / "default"

FORMAT_SUFFIX = {"csv": ".csv", "npy": ".npy", "json": ".json", "npz": ".npz", "glb": ".glb", "a2f": ".json"}
FORMAT_NAME = {"csv": "livelinkface-csv", "npy": "npy", "json": "arkit-json", "npz": "npz", "glb": "glb",
               "a2f": "audio2face-json"}


def output_paths(inputs: list[Path], out: Path, fmt: str) -> list[Path]:
    """One output per input: OUT itself for a single input with a file suffix, else OUT/<stem><ext>."""
    suffix = FORMAT_SUFFIX[fmt]
    if len(inputs) == 1 and out.suffix:
        return [out]
    stems = [p.stem for p in inputs]
    dupes = {s for s in stems if stems.count(s) > 1}
    if dupes:
        raise typer.BadParameter(f"inputs share the name(s) {', '.join(sorted(dupes))}; "
                                 "animate them in separate runs or rename them", param_hint="AUDIO")
    return [out / f"{s}{suffix}" for s in stems]


def animate_command(
    audio: List[Path] = typer.Argument(..., help="speech files (WAV, FLAC, MP3, MOV/MP4 audio tracks; any rate, mono or stereo)"),
    out: Path = typer.Option(..., "-o", "--out", help="output file (one input) or folder"),
    checkpoint: Path = typer.Option(DEFAULT_CHECKPOINT, "--checkpoint", help="pipeline folder (default: the shipped one)"),
    fmt: str = typer.Option("csv", "--format", help="csv (Live Link Face), npy, npz, json (ARKit JSON), a2f (Audio2Face JSON), glb"),
    fps: Optional[float] = typer.Option(None, "--fps", help="25, 30 or 60 (default: 25; Live Link Face CSV: 60)"),
    steps: Optional[int] = typer.Option(None, "--steps", help="sampling steps (default from the checkpoint)"),
    sampler: Optional[str] = typer.Option(None, "--sampler", help="ddim or dpmpp (DPM-Solver++ 2M; default from the checkpoint)"),
    seed: int = typer.Option(0, "--seed", help="sampling seed: same seed, same animation"),
    temperature: Optional[float] = typer.Option(None, "--temperature", help="starting-noise scale: 1 diverse (default), 0 one central animation"),
    average: Optional[int] = typer.Option(None, "--average", help="average this many samples per window: the central animation (lowest error, blinks blurred)"),
    emotion: Optional[str] = typer.Option(None, "--emotion", help="force an emotion (needs an emotion-conditioned checkpoint)"),
    intensity: Optional[float] = typer.Option(None, "--intensity", help="0..1, with --emotion"),
    max_duration: float = typer.Option(600.0, "--max-duration", help="refuse audio longer than this many seconds"),
    threads: Optional[int] = typer.Option(None, "--threads", help="CPU threads (default: the cores free to this process, from its affinity and the load average)"),
    force: bool = typer.Option(False, "--force", help="overwrite existing outputs"),
) -> None:
    """Animate speech: per-frame ARKit blendshapes, mouth in sync, emotion read from the voice."""
    from emodiffusion import fileio
    from emodiffusion.audio.loading import AudioError
    from emodiffusion.export.files import export_animation
    from emodiffusion.pipeline import EmoDiffusionPipeline

    if fmt not in FORMAT_SUFFIX:
        raise typer.BadParameter(f"unknown format {fmt!r}; use one of {', '.join(FORMAT_SUFFIX)}", param_hint="--format")
    if fps is not None and fps not in (25, 30, 60):
        raise typer.BadParameter(f"fps must be 25, 30 or 60, got {fps:g}", param_hint="--fps")
    if steps is not None and steps < 1:
        raise typer.BadParameter("steps must be >= 1", param_hint="--steps")
    from emodiffusion.diffusion import SAMPLERS
    if sampler is not None and sampler not in SAMPLERS:
        raise typer.BadParameter(f"sampler must be one of {', '.join(SAMPLERS)}, got {sampler!r}", param_hint="--sampler")
    if average is not None and average < 1:
        raise typer.BadParameter("average must be >= 1", param_hint="--average")
    from emodiffusion.threads import use_threads
    try:
        use_threads(threads)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--threads")
    targets = output_paths(audio, out, fmt)
    for t in targets:  # refuse before spending any time on generation
        try:
            fileio.check_writable(t, force)
        except fileio.OutputExistsError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2)
    try:
        pipe = EmoDiffusionPipeline.from_pretrained(checkpoint)
    except (FileNotFoundError, ValueError) as exc:
        typer.echo(f"error: cannot load the checkpoint: {exc}", err=True)
        raise typer.Exit(2)
    failures = 0
    for src, dst in zip(audio, targets):
        try:
            anim = pipe(src, steps=steps, seed=seed, emotion=emotion, intensity=intensity, max_duration=max_duration,
                        temperature=temperature, average=average, sampler=sampler)
        except (AudioError, ValueError) as exc:
            typer.echo(f"error: {exc}", err=True)
            failures += 1
            continue
        out_fps = fps if fps is not None else (60.0 if fmt == "csv" else anim.fps)
        res = export_animation(anim.values, anim.fps, dst, FORMAT_NAME[fmt], overwrite=force, out_fps=out_fps)
        typer.echo(f"{src} -> {res.path} ({res.frames} frames at {res.fps:g} fps, {anim.duration:.2f} s)")
        if anim.clamped:
            typer.echo(f"  note: {anim.clamped} model output value(s) outside 0..1 were clamped into range")
    if failures:
        raise typer.Exit(1)
