"""The ``emodiffusion`` command line. Each command group lives in its own module here."""

from __future__ import annotations

import typer

from emodiffusion.cli import corpus, corpus_import, synth

app = typer.Typer(
    help="EmoDiffusion: speech -> emotional ARKit blendshape animation.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
corpus.app.add_typer(corpus_import.app, name="import")
corpus.app.command("synth")(synth.synth_command)
app.add_typer(corpus.app, name="corpus")


def main() -> None:
    app()
