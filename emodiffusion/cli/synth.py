"""``emodiffusion corpus synth``: generate the synthetic emotional talking-face corpus."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from emodiffusion.fileio import OutputExistsError

Out = Annotated[Path, typer.Argument(help="output corpus folder", show_default=False)]
Clips = Annotated[int, typer.Option(help="number of clips (the paper's 3D-BEF has about 2,000)")]
Seed = Annotated[int, typer.Option(help="random seed: the same seed gives a byte-identical corpus")]
Workers = Annotated[int, typer.Option(help="worker processes (the corpus does not depend on it)")]
Languages = Annotated[str, typer.Option(help="comma-separated languages: en, cmn, es, de")]
Duration = Annotated[float, typer.Option(help="target clip length in seconds (clips vary around it)")]
Engines = Annotated[str, typer.Option(
    help="comma-separated speech engines: espeak, festival, flite (Festival and flite speak the English "
         "clips, taking turns with espeak). Default: every installed engine; each missing one is named "
         "with its install command")]
Force = Annotated[bool, typer.Option("--force", help="replace an existing corpus in OUT")]


def synth_command(out: Out, clips: Clips = 2000, seed: Seed = 0, workers: Workers = 2,
                  languages: Languages = "en,cmn,es,de", duration: Duration = 4.0, engines: Engines = "",
                  force: Force = False) -> None:
    """Generate the synthetic corpus: eSpeak NG speech in nine emotions with ground-truth faces."""
    from emodiffusion.data.synth import engines as synth_engines
    from emodiffusion.data.synth.generate import SynthConfig, generate_corpus

    langs = tuple(x.strip() for x in languages.split(",") if x.strip())
    try:
        asked = synth_engines.parse_engines(engines) if engines.strip() else synth_engines.ENGINES
    except ValueError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from None
    found, missing = synth_engines.available(asked)
    for line in missing:
        typer.echo(("" if engines.strip() else "note: ") + line, err=True)
    if engines.strip() and any(e not in found for e in asked):
        typer.echo(f"error: --engines {engines}: {', '.join(e for e in asked if e not in found)} not installed", err=True)
        raise typer.Exit(1)
    chosen = tuple(e for e in asked if e in found)
    skipped = tuple(f"{e}:{v}" for e in chosen for v in synth_engines.voices_of(e) if v not in found[e])
    config = SynthConfig(clips=clips, seed=seed, languages=langs, duration=duration, engines=chosen,
                         skip_voices=skipped)
    last = [0]

    def progress(done: int, total: int) -> None:
        if done - last[0] >= max(1, total // 10) or done == total:
            typer.echo(f"  {done}/{total} clips", err=True)
            last[0] = done

    try:
        config.check()
        summary = generate_corpus(out, config, workers=workers, overwrite=force, progress=progress)
    except (OutputExistsError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from None
    s = summary
    typer.echo(f"wrote {s['clips']} clips ({s['audio_hours']:.2f} h of audio, mean {s['mean_duration']:.1f} s) "
               f"to {s['out']} in {s['seconds']:.1f} s")
    typer.echo("splits: " + ", ".join(f"{k} {v}" for k, v in s["splits"].items())
               + "; languages: " + ", ".join(f"{k} {v}" for k, v in s["languages"].items())
               + f"; clips with an emotion change: {s['emotion_changes']}"
               + "; engines: " + ", ".join(f"{k} {v}" for k, v in s["engines"].items()))
