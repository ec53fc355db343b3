"""``emodiffusion corpus import FORMAT ...``: importers of real captures (see data/importers/)."""

import typer

app = typer.Typer(help="Import real captures into a corpus folder.", no_args_is_help=True)
