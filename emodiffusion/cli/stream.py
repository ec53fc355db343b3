"""``emodiffusion stream IN --livelink HOST:PORT | --vmc HOST:PORT``: live frames to avatar apps."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer

from emodiffusion.cli.common import checkpoint_help
from emodiffusion.pipeline import DEFAULT_CHECKPOINT


def stream_command(
    source: str = typer.Argument(..., metavar="IN", help="an audio file (streamed at real-time pace), - for raw "
                                 "PCM on stdin (s16le mono), or an animation file (.npy/.npz/.json/.csv: replayed)"),
    livelink: Optional[str] = typer.Option(None, "--livelink", help="HOST[:PORT] of Unreal's Live Link Face source (port 11111)"),
    vmc: Optional[str] = typer.Option(None, "--vmc", help="HOST[:PORT] of a VMC receiver (port 39539)"),
    rate: int = typer.Option(16000, "--rate", help="sample rate of the PCM on stdin"),
    checkpoint: Path = typer.Option(DEFAULT_CHECKPOINT, "--checkpoint", help=checkpoint_help("; a phones model cannot stream")),
    steps: Optional[int] = typer.Option(None, "--steps", help="DDIM steps per window (default 2: real time on a busy 2-core machine)"),
    seed: int = typer.Option(0, "--seed", help="sampling seed"),
    emotion: Optional[str] = typer.Option(None, "--emotion", help="force an emotion"),
    intensity: Optional[float] = typer.Option(None, "--intensity", help="0..1, with --emotion"),
    lookahead_ms: float = typer.Option(200.0, "--lookahead-ms", help="audio past a frame it may wait for"),
    delay_ms: Optional[float] = typer.Option(None, "--delay-ms", help="frame k goes out at start + delay + k/fps "
                                             "(default: look-ahead + 150 ms; 50 ms for an animation file)"),
    fps: Optional[float] = typer.Option(None, "--fps", help="frame rate of a .npy animation (default 25)"),
    subject: str = typer.Option("EmoDiffusion", "--subject", help="Live Link subject name"),
    device_id: Optional[str] = typer.Option(None, "--device-id", help="Live Link device id (default: a fixed UUID)"),
) -> None:
    """Drive an avatar live: Live Link Face UDP (Unreal) and/or VMC over OSC (VSeeFace, Warudo...)."""
    from emodiffusion.senders import livelink as ll
    from emodiffusion.senders import parse_address, playout, vmc as vmc_mod

    if not livelink and not vmc:
        raise typer.BadParameter("name at least one receiver: --livelink HOST[:PORT] or --vmc HOST[:PORT]",
                                 param_hint="--livelink/--vmc")
    if steps is not None and steps < 1:
        raise typer.BadParameter("steps must be >= 1", param_hint="--steps")
    try:
        targets = []
        if livelink:
            targets.append(("livelink", parse_address(livelink, ll.DEFAULT_PORT, "--livelink")))
        if vmc:
            targets.append(("vmc", parse_address(vmc, vmc_mod.DEFAULT_PORT, "--vmc")))
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None
    replaying = source != "-" and playout.is_animation_file(source)
    try:
        anim = None
        if replaying:
            from emodiffusion.export.readers import read_animation

            anim = read_animation(source, fps=fps)
        frame_fps = anim.fps if anim is not None else 25.0
        senders = [ll.LiveLinkSender(*addr, fps=frame_fps, subject=subject, device_id=device_id or ll.DEFAULT_DEVICE_ID)
                   if kind == "livelink" else vmc_mod.VmcSender(*addr) for kind, addr in targets]
        if anim is not None:
            result = playout.replay(anim, senders, **({} if delay_ms is None else {"delay_s": delay_ms / 1000.0}))
        else:
            result = _stream_speech(source, senders, checkpoint=checkpoint, rate=rate, delay_ms=delay_ms,
                                    gen_kw=dict(seed=seed, emotion=emotion, intensity=intensity,
                                                lookahead_ms=lookahead_ms, **({"steps": steps} if steps else {})))
    except (OSError, ValueError) as exc:   # AudioError, ExportError and bad options are ValueErrors
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2)
    p = result.pacing
    where = ", ".join(f"{k} {h}:{port}" for k, (h, port) in targets)
    typer.echo(f"{source}: {result.frames} frames at {result.fps:g} fps to {where}; "
               f"{p.late} late (max {p.max_late_s * 1000:.1f} ms)")
    if result.clamped:
        typer.echo(f"  note: {result.clamped} model output value(s) outside 0..1 were clamped into range")


def _stream_speech(source: str, senders, *, checkpoint: Path, rate: int, delay_ms, gen_kw):
    import torch

    from emodiffusion.audio.loading import SAMPLE_RATE, load_audio
    from emodiffusion.pipeline import EmoDiffusionPipeline
    from emodiffusion.senders import playout
    from emodiffusion.stream import StreamGenerator

    torch.set_num_threads(1)   # one window at a time: a single thread is fastest and leaves a core free
    if source != "-" and rate != SAMPLE_RATE:
        raise ValueError("--rate is for raw PCM on stdin (-); an audio file carries its own rate")
    try:
        pipe = EmoDiffusionPipeline.from_pretrained(checkpoint)
    except (FileNotFoundError, ValueError) as exc:
        raise ValueError(f"cannot load the checkpoint: {exc}") from None
    gen = StreamGenerator(pipe, **gen_kw)
    delay = None if delay_ms is None else delay_ms / 1000.0
    if source == "-":
        return playout.read_pcm(sys.stdin.buffer, gen, senders, rate=rate, delay_s=delay)
    return playout.stream_audio(load_audio(source, SAMPLE_RATE, max_duration=None), gen, senders, delay_s=delay)
