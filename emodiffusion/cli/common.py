"""What every command shares: the option names, the format vocabulary and the error boundary.

A new command takes its options from here (``Output``, ``FormatOpt``, ``Force``, ``OutFps``,
``InFps``) so that every command spells them the same way, and is registered through
``guard`` (``cli/__init__.py`` does it for all) so that a user's mistake ends in one line,
never a traceback.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Annotated, Optional

import typer


def checkpoint_help(extra: str = "") -> str:
    """--checkpoint's help: a folder, or a shipped pipeline's name (README, "Which model")."""
    from emodiffusion.pipeline_settings import shipped_pipeline_names

    return f"pipeline folder, or a shipped one by name: {', '.join(shipped_pipeline_names())} (README, 'Which model'){extra}"


# ------------------------------------------------------------------ the format vocabulary
#: Short names -> the long names of ``export.files.FORMATS``; both are accepted everywhere.
FORMAT_ALIASES = {"csv": "livelinkface-csv", "json": "arkit-json", "a2f": "audio2face-json",
                  "npy": "npy", "npz": "npz", "glb": "glb"}
FORMAT_CHOICES = ", ".join(f"{short}|{long}" if short != long else short for short, long in FORMAT_ALIASES.items())


def format_name(name: str | None, path: Path | None = None) -> str:
    """The long format name for ``--format NAME`` (short or long), else from the suffix of ``path``."""
    from emodiffusion.export.files import ExportError, format_for_path

    if name is None:
        if path is None:
            raise ExportError(f"--format: no format given; use one of {FORMAT_CHOICES}")
        return format_for_path(path)
    key = name.strip().lower()
    if key in FORMAT_ALIASES:
        return FORMAT_ALIASES[key]
    if key in FORMAT_ALIASES.values():
        return key
    raise ExportError(f"--format {name}: unknown format; use one of {FORMAT_CHOICES}")


# ------------------------------------------------------------------ the shared options
Output = Annotated[Path, typer.Option("-o", "--output", help="file to write (or folder, for several inputs)",
                                      show_default=False)]
FormatOpt = Annotated[Optional[str], typer.Option(
    "--format", "-f", help=f"output format (default: from the output's suffix): {FORMAT_CHOICES}", show_default=False)]
Force = Annotated[bool, typer.Option("--force", help="replace outputs that already exist")]
OutFps = Annotated[Optional[float], typer.Option(
    "--fps", help="frame rate of the output (default: the input's own; Live Link Face CSV: 30 or 60 when the "
                  "input's rate is another)", show_default=False)]
InFps = Annotated[Optional[float], typer.Option(
    "--in-fps", help="frame rate of an input that does not state one (.npy: 25 by default)", show_default=False)]


# ------------------------------------------------------------------ the error boundary
def _user_errors() -> tuple[type[BaseException], ...]:
    """Exceptions that mean bad input, a bad option or a missing file, not a bug of ours.

    The project's own errors derive from ValueError (ExportError, CorpusError, ConfigError,
    AudioError, CheckpointError, CaptureImportError, ...) and their messages name the file or
    field; OSError covers missing, unreadable and existing outputs."""
    from emodiffusion.data.synth.espeak import EspeakError
    from emodiffusion.export.render import RenderError
    from emodiffusion.serve.viewer import ViewerSetupError

    return ValueError, OSError, EspeakError, ViewerSetupError, RenderError


def one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return f"error: {text}"


def guard(func):
    """Wrap a command: a user's mistake is printed as ``error: ...`` (one line) and exit code 2."""
    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except _user_errors() as exc:
            typer.echo(one_line(exc), err=True)
            raise typer.Exit(2) from None
    return wrapper


def guard_all(app: typer.Typer) -> typer.Typer:
    """``guard`` every command of ``app`` and of its sub-apps (a command added later is covered too
    when ``guard_all`` runs after it is registered, as ``cli/__init__.py`` does)."""
    for info in app.registered_commands:
        if info.callback is not None and not getattr(info.callback, "__wrapped__", None):
            info.callback = guard(info.callback)
    for group in app.registered_groups:
        if group.typer_instance is not None:
            guard_all(group.typer_instance)
    return app
