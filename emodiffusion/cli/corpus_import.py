"""``emodiffusion corpus import FORMAT ...``: importers of real captures (see data/importers/).

One command per format; all share the options below. Every input is checked before anything is
written, so a failed import leaves no half-written corpus.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from emodiffusion.data.importers import ImportOptions, import_captures, parse_emotion_map
from emodiffusion.data.importers.write_corpus import INPUT_ERRORS
from emodiffusion.fileio import OutputExistsError

app = typer.Typer(help="Import real captures into a corpus folder.", no_args_is_help=True)

Inputs = Annotated[list[Path], typer.Argument(help="capture files, or folders searched recursively", show_default=False)]
Out = Annotated[Path, typer.Option("-o", "--output", help="corpus folder to write", show_default=False)]
Fps = Annotated[Optional[float], typer.Option("--in-fps", help="the captures' frame rate, overriding the detected "
                                                               "or stated one (the corpus is always 25 fps)")]
Emotion = Annotated[Optional[str], typer.Option(help="emotion of every clip (or of files --emotion-map misses)")]
EmotionMap = Annotated[Optional[str], typer.Option(
    help="slate / folder / file stem -> emotion: 'Angry=angry,Fearful=scared' or a JSON file")]
Split = Annotated[str, typer.Option(help="split of the clips: train, val or test")]
Speaker = Annotated[Optional[str], typer.Option(help="speaker of the clips")]
Language = Annotated[Optional[str], typer.Option(help="language code of the clips (en, de, cmn, ...)")]
SkipBad = Annotated[bool, typer.Option("--skip-bad-rows", help="drop broken rows (reported) instead of failing")]
NoAudio = Annotated[bool, typer.Option("--no-audio", help="captures without audio: write silence, marked extra.audio='none'")]
Audio = Annotated[Optional[Path], typer.Option(help="audio file of a single capture (default: found beside it)")]
AudioOffset = Annotated[float, typer.Option(
    help="seconds of audio before the first frame (cut); negative puts silence before the audio")]
Force = Annotated[bool, typer.Option("--force", help="replace an existing corpus in --out")]
DryRun = Annotated[bool, typer.Option("--dry-run", help="check and summarise every input, write nothing")]
Order = Annotated[Optional[str], typer.Option(
    help="column order of the .npy (default alphabetical52; see blendshapes.ORDERS)")]


def _run(fmt: str, inputs, out, *, fps, emotion, emotion_map, split, speaker, language, skip_bad_rows,
         no_audio, audio, audio_offset, force, dry_run, order=None) -> None:
    try:
        opts = ImportOptions(
            split=split, speaker=speaker, language=language, emotion=emotion,
            emotion_map=parse_emotion_map(emotion_map), skip_bad_rows=skip_bad_rows, no_audio=no_audio,
            audio=audio, audio_offset=audio_offset, fps=fps, order=order)
        import_captures(fmt, inputs, out, opts, force=force, dry_run=dry_run, echo=typer.echo)
    except (*INPUT_ERRORS, OutputExistsError, ValueError) as exc:  # ValueError: a bad option value
        typer.echo(f"error: {exc}", err=True)   # exit 1 (not the boundary's 2): the importers' documented code
        raise typer.Exit(1) from None


def _make_command(fmt: str, doc: str):
    def command(inputs: Inputs, out: Out, fps: Fps = None, emotion: Emotion = None,
                emotion_map: EmotionMap = None, split: Split = "train", speaker: Speaker = None,
                language: Language = None, skip_bad_rows: SkipBad = False, no_audio: NoAudio = False,
                audio: Audio = None, audio_offset: AudioOffset = 0.0, force: Force = False,
                dry_run: DryRun = False) -> None:
        _run(fmt, inputs, out, fps=fps, emotion=emotion, emotion_map=emotion_map, split=split,
             speaker=speaker, language=language, skip_bad_rows=skip_bad_rows, no_audio=no_audio,
             audio=audio, audio_offset=audio_offset, force=force, dry_run=dry_run)

    command.__doc__ = doc
    return command


app.command("livelinkface")(_make_command("livelinkface", (
    "Import Live Link Face takes (CSV + its audio).\n\n"
    "The audio is the take's .wav or .mov beside the CSV (same name, also without _cal/_raw), or the only "
    "audio file of a folder holding one CSV. Timecodes give the frame times (30 or 60 fps, detected); curves "
    "are resampled onto the 25 fps grid; head and eye rotations are kept.")))
app.command("beat")(_make_command("beat", """Import BEAT face JSON files (names + frames, 60 fps) with the .wav beside each."""))
app.command("audio2face")(_make_command("audio2face", (
    "Import NVIDIA Audio2Face blendshape JSON exports.\n\n"
    "The audio is found beside the JSON by its stem or by the file name in trackPath.")))

@app.command("emotalk")
def emotalk_command(inputs: Inputs, out: Out, fps: Fps = None, emotion: Emotion = None,
                    emotion_map: EmotionMap = None, split: Split = "train", speaker: Speaker = None,
                    language: Language = None, skip_bad_rows: SkipBad = False, no_audio: NoAudio = False,
                    audio: Audio = None, audio_offset: AudioOffset = 0.0, force: Force = False,
                    dry_run: DryRun = False, order: Order = None) -> None:
    """Import EmoTalk / 3D-ETF .npy files (T x 52, alphabetical, 30 fps) with the .wav beside each."""
    _run("emotalk", inputs, out, fps=fps, emotion=emotion, emotion_map=emotion_map, split=split,
         speaker=speaker, language=language, skip_bad_rows=skip_bad_rows, no_audio=no_audio, audio=audio,
         audio_offset=audio_offset, force=force, dry_run=dry_run, order=order)
