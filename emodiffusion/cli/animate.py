"""``emodiffusion animate AUDIO... -o OUT``: speech files -> blendshape animation files."""

from __future__ import annotations

import math
from pathlib import Path
from typing import List, Optional

import typer

from emodiffusion.cli.common import Force, FormatOpt, Output, OutFps, checkpoint_help, format_name
from emodiffusion.emotions import EMOTIONS
from emodiffusion.pipeline import DEFAULT_CHECKPOINT

DEFAULT_FORMAT = "livelinkface-csv"
#: A generated value this far outside 0..1 is one a rig shows; nearer ones are clamped quietly
#: (measured on the shipped checkpoint: docs/exports.md, "Clamping").
CLAMP_NOTE_BEYOND = 0.05
#: What ``--emotion`` does unless told: audio only; the emotion is read and reported anyway. Real
#: voices decide (docs/model.md, "Steering by the read emotion, measured"): ``auto`` is better on
#: the synthetic test split, but the reader is right on 1 of 5 real emotional clips and steering by
#: it turned the angry clips' faces less angry (1 of 4 pairs against 3 of 4 from audio alone).
DEFAULT_EMOTION = "none"


def output_paths(inputs: list[Path], out: Path, fmt: str) -> list[Path]:
    """One output per input: OUT itself for a single input with a file suffix, else OUT/<stem><ext>.

    Inputs that share a stem (es.wav, es.mp3) keep their suffix in the name (es_wav.csv, es_mp3.csv)."""
    from emodiffusion.export.files import FORMATS

    suffix = FORMATS[fmt].suffixes[0]
    if len(inputs) == 1 and out.suffix:
        return [out]
    stems = [p.stem for p in inputs]
    names = [f"{p.stem}_{p.suffix.lstrip('.').lower()}" if stems.count(p.stem) > 1 else p.stem for p in inputs]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ValueError(f"inputs share the name(s) {', '.join(dupes)} (same name and type in different "
                         "folders); animate them in separate runs or rename them")
    return [out / f"{n}{suffix}" for n in names]


def _check_fps(fps: float | None, fmt: str) -> None:
    if fps is None:
        return
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"--fps {fps:g}: expected a positive number of frames a second")
    if fmt == "livelinkface-csv" and fps != round(fps):
        raise ValueError(f"--fps {fps:g}: a Live Link Face CSV needs a whole number of frames a second "
                         "(60 or 30 as the app records)")


def _steered_by(emotion: str, intensity, track) -> str:
    key = emotion.strip().lower()
    if key in ("none", "off") or (key == "auto" and track is None):
        return "audio only"
    if key == "auto":
        return "the emotion heard"
    if ":" in key:
        name, w = key.split(":", 1)
        return f"{name} blended with the emotion heard (weight {float(w):g})"
    return f"{key} (intensity {1.0 if intensity is None else intensity:g})"


def animate_command(
    audio: List[Path] = typer.Argument(..., help="speech files (WAV, FLAC, MP3, MOV/MP4 audio tracks; any rate, mono or stereo)"),
    output: Output = ...,
    fmt: FormatOpt = None,
    fps: OutFps = None,
    checkpoint: Path = typer.Option(DEFAULT_CHECKPOINT, "--checkpoint", help=checkpoint_help()),
    steps: Optional[int] = typer.Option(None, "--steps", help="sampling steps (default from the checkpoint)"),
    sampler: Optional[str] = typer.Option(None, "--sampler", help="ddim or dpmpp (DPM-Solver++ 2M; default from "
                                          "the checkpoint)"),
    seed: int = typer.Option(0, "--seed", help="sampling seed: same seed, same animation"),
    temperature: Optional[float] = typer.Option(None, "--temperature", help="starting-noise scale: 1 diverse (default), "
                                                "0 one central animation (its blinks come from a sampled draw)"),
    average: Optional[int] = typer.Option(None, "--average", help="average this many samples per window: the central "
                                          "animation (lowest error; its blinks come from a sampled draw)"),
    emotion: str = typer.Option(DEFAULT_EMOTION, "--emotion", help="auto (what the voice carries, read per window), none "
                                "(audio only), NAME (override; one of " + ", ".join(EMOTIONS) + "), or NAME:WEIGHT (a "
                                "blend with what was read, e.g. angry:0.6)"),
    intensity: Optional[float] = typer.Option(None, "--intensity", help="0..1, with --emotion NAME or NAME:WEIGHT (default 1)"),
    reference: Optional[Path] = typer.Option(None, "--reference", help="a neutral clip of the same voice: the emotion "
                                             "reader takes the voice's pitch and energy levels from it"),
    track_path: Optional[str] = typer.Option(None, "--track-path", help="audio2face-json only: the audio file named "
                                             "in trackPath (default: the input)"),
    max_duration: float = typer.Option(600.0, "--max-duration", help="refuse audio longer than this many seconds"),
    threads: Optional[int] = typer.Option(None, "--threads", help="CPU threads (default: the cores free to this "
                                          "process, from its affinity and the load average)"),
    force: Force = False,
    skip_existing: bool = typer.Option(False, "--skip-existing", help="leave inputs whose output exists alone "
                                       "(and animate the rest)"),
) -> None:
    """Animate speech: per-frame ARKit blendshapes, mouth in sync, emotion read from the voice.

    The format comes from --format or the output's suffix (Live Link Face CSV at 60 fps for a folder)."""
    from emodiffusion.audio.loading import AudioError
    from emodiffusion.export.files import write_animation
    from emodiffusion.pipeline import EmoDiffusionPipeline

    name = format_name(fmt, output) if fmt is not None or (len(audio) == 1 and output.suffix) else DEFAULT_FORMAT
    _check_fps(fps, name)
    if steps is not None and steps < 1:
        raise ValueError(f"--steps {steps}: steps must be >= 1")
    if average is not None and average < 1:
        raise ValueError(f"--average {average}: average must be >= 1")
    from emodiffusion.schedulers import SAMPLERS
    if sampler is not None and sampler not in SAMPLERS:
        raise ValueError(f"--sampler {sampler}: sampler must be one of {', '.join(SAMPLERS)}")
    from emodiffusion.threads import use_threads
    use_threads(threads)  # a bad count is a ValueError naming --threads
    if track_path is not None and name != "audio2face-json":
        raise ValueError(f"--track-path applies to --format audio2face-json (a2f) only, not {name}")
    if force and skip_existing:
        raise ValueError("--force replaces existing outputs, --skip-existing keeps them: pick one")
    from emodiffusion.emotion_steering import parse_emotion

    request = parse_emotion(emotion, intensity)   # before any audio is read or model loaded
    if reference is not None and not reference.is_file():
        raise FileNotFoundError(f"--reference {reference}: no such file")
    jobs = list(zip(audio, output_paths(audio, output, name)))
    existing = [dst for _, dst in jobs if dst.exists()]
    if existing and not (force or skip_existing):   # refuse before spending any time on generation
        raise FileExistsError(f"{existing[0]}: already exists ({len(existing)} output(s) in all); pass --force "
                              "to replace or --skip-existing to keep them")
    for src, dst in jobs:
        if skip_existing and dst.exists():
            typer.echo(f"{src}: skipped, {dst} exists")
    jobs = [(s, d) for s, d in jobs if not (skip_existing and d.exists())]
    if not jobs:
        return
    try:
        pipe = EmoDiffusionPipeline.from_pretrained(checkpoint)
    except (FileNotFoundError, ValueError) as exc:
        raise ValueError(f"cannot load the checkpoint {checkpoint}: {exc}") from None
    if pipe.reader is None and request.needs_reader:
        if emotion != DEFAULT_EMOTION:
            raise ValueError(f"--emotion {emotion}: {checkpoint} has no emotion reader (emotion_reader.safetensors); "
                             "use --emotion none or --emotion NAME")
        emotion = "none"
    if request.mode != "none" and not pipe.model.cfg.denoiser.emotion_conditioning:
        if emotion != DEFAULT_EMOTION:
            raise ValueError(f"--emotion {emotion}: {checkpoint} was trained without emotion conditioning; "
                             "use --emotion none")
        emotion = "none"
    failures = 0
    for src, dst in jobs:
        try:
            anim = pipe(src, steps=steps, seed=seed, emotion=None if emotion == "none" else emotion,
                        intensity=intensity, max_duration=max_duration, temperature=temperature, average=average,
                        reference=reference, sampled_blinks=True, sampler=sampler)
        except (AudioError, ValueError) as exc:
            typer.echo(f"error: {exc}", err=True)
            failures += 1
            continue
        opts = {"track_path": track_path if track_path is not None else str(src)} if name == "audio2face-json" else {}
        res = write_animation(anim, dst, name, overwrite=force, out_fps=fps, **opts)
        typer.echo(f"{src} -> {res.path} ({res.frames} frames at {res.fps:g} fps, {anim.duration:.2f} s)")
        heard = anim.emotion.summary() if anim.emotion is not None else "not read (no reader, or no voiced speech)"
        typer.echo(f"  emotion heard: {heard}; face steered by: {_steered_by(emotion, intensity, anim.emotion)}")
        if anim.clamp_excess > CLAMP_NOTE_BEYOND:
            typer.echo(f"  note: model output up to {anim.clamp_excess:.2f} outside 0..1 was clamped into range "
                       f"({anim.clamped} value(s) outside; a rig shows a difference above {CLAMP_NOTE_BEYOND:g})")
    if failures:
        raise typer.Exit(1)
