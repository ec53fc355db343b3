"""``emodiffusion corpus synth``: generate the synthetic emotional talking-face corpus."""

import typer


def synth_command(out: str = typer.Argument(..., help="output corpus folder")) -> None:
    """Generate the synthetic corpus (not implemented yet)."""
    raise typer.Exit("not implemented yet")
