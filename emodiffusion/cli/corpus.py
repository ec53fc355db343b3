"""``emodiffusion corpus info | validate | import | synth``."""

from __future__ import annotations

import json
from pathlib import Path

import typer

app = typer.Typer(help="Create, import, check and summarise corpora.", no_args_is_help=True)


@app.command("info")
def info_command(
    corpus: Path = typer.Argument(..., help="corpus folder (with corpus.json and clips.jsonl)"),
    as_json: bool = typer.Option(False, "--json", help="print the summary as JSON"),
) -> None:
    """Counts per split, emotion, speaker and language; durations; value ranges."""
    from emodiffusion.data.corpus import CorpusError
    from emodiffusion.data.validate import corpus_summary, format_summary

    try:
        summary = corpus_summary(corpus)
    except CorpusError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2)
    typer.echo(json.dumps(summary, indent=2) if as_json else format_summary(summary))


@app.command("validate")
def validate_command(
    corpus: Path = typer.Argument(..., help="corpus folder"),
    quick: bool = typer.Option(False, help="skip decoding audio samples (headers still checked)"),
) -> None:
    """Check every record; list every problem with its file. Exit 1 when any is found."""
    from emodiffusion.data.validate import validate_corpus

    report = validate_corpus(corpus, check_audio_samples=not quick)
    for p in report.problems:
        typer.echo(str(p))
    status = "ok" if report.ok else f"{len(report.problems)} problem(s)"
    typer.echo(f"{report.clips_checked} clip(s) checked in {corpus}: {status}")
    if not report.ok:
        raise typer.Exit(1)
