"""``emodiffusion view``: open the web viewer on an animation, its audio and a second animation."""

from __future__ import annotations

import webbrowser
from pathlib import Path
from typing import Annotated, Optional

import typer

from emodiffusion.cli.common import InFps

AnimationArg = Annotated[Optional[Path], typer.Argument(
    help="animation: any file the project writes (ARKit or Audio2Face JSON, .glb, .npy T x 51, .npz, "
         "Live Link Face CSV) or BEAT JSON; shown at its own frame rate",
    show_default=False)]
Audio = Annotated[Optional[Path], typer.Option("--audio", help="audio to play with it (drives the animation's clock)",
                                                show_default=False)]
Compare = Annotated[Optional[Path], typer.Option("--compare", help="a second animation, shown side by side",
                                                  show_default=False)]
Head = Annotated[Optional[Path], typer.Option(
    "--head", help="your own head: a .glb whose morph targets carry ARKit names (default: the built-in head)",
    show_default=False)]
Port = Annotated[int, typer.Option("--port", help="port on 127.0.0.1 (0 picks a free one)")]
NoBrowser = Annotated[bool, typer.Option("--no-browser", help="only print the address; do not open a browser")]


def view_command(animation: AnimationArg = None, audio: Audio = None, compare: Compare = None,
                 head: Head = None, port: Port = 8765, no_browser: NoBrowser = False, in_fps: InFps = None) -> None:
    """Open the web viewer: an animation on a 3D head, in sync with its audio.

    Serves a page on 127.0.0.1 to play, pause and scrub the face with the audio, switch channels
    on and off, plot their curves and compare two animations side by side (docs/viewer.md).
    Files can also be opened in the page itself.
    """
    from emodiffusion.serve import ViewerHTTPServer, ViewerSession

    session = ViewerSession.from_paths(animation, compare=compare, audio=audio, head=head,
                                       npy_fps=25.0 if in_fps is None else in_fps)
    server = ViewerHTTPServer(session, port=port)
    for served in (session.animation, session.compare, session.audio):
        if served is not None and served.note:
            typer.echo(f"{served.path}: {served.note}", err=True)
    typer.echo(f"viewer at {server.url}  (Ctrl-C to stop)")
    if not no_browser:
        webbrowser.open(server.url)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        typer.echo("stopped", err=True)
    finally:
        server.server_close()
