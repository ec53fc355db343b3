"""The ``emodiffusion`` command line. Each command group lives in its own module here.

Options shared by the commands (``-o/--output``, ``--format``, ``--force``, ``--fps``,
``--in-fps``) and the error boundary live in ``cli/common.py``; ``guard_all`` below wraps every
registered command, so a user's mistake anywhere prints one line and exits 2.
"""

from __future__ import annotations

import typer

from emodiffusion.cli import animate, corpus, corpus_import, evaluate, synth
from emodiffusion.cli import export, render
from emodiffusion.cli import view
from emodiffusion.cli.common import guard_all
from emodiffusion.cli import serve as serve_cli, stream as stream_cli
from emodiffusion.train.cli import train_command

app = typer.Typer(
    help="EmoDiffusion: speech -> emotional ARKit blendshape animation.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
corpus.app.add_typer(corpus_import.app, name="import")
corpus.app.command("synth")(synth.synth_command)
app.command("animate")(animate.animate_command)
app.command("evaluate")(evaluate.evaluate_command)
app.add_typer(corpus.app, name="corpus")
app.command("export")(export.export_command)
app.command("render")(render.render_command)
app.command("view")(view.view_command)
app.command("train")(train_command)
app.command("stream")(stream_cli.stream_command)
app.command("serve")(serve_cli.serve_command)
guard_all(app)   # last: after every command is registered


def main() -> None:
    app()
