"""Live senders: blendshape frames to Unreal Live Link (Live Link Face UDP) and VMC/OSC apps.

livelink.py and vmc.py encode and send one frame at a time; pacing.py keeps them on a monotonic
schedule; playout.py connects a source (audio streamed through emodiffusion.stream, raw PCM on
stdin, or an animation file) to them. ``emodiffusion stream`` is the command line.
"""

from __future__ import annotations


def parse_address(text: str, default_port: int, option: str) -> tuple[str, int]:
    """"HOST", "HOST:PORT" or "[v6]:PORT" -> (host, port), with an error naming the option."""
    text = text.strip()
    host, port = text, default_port
    if text.startswith("["):
        end = text.find("]")
        if end < 0:
            raise ValueError(f"{option} {text!r}: unclosed [ in an IPv6 address")
        host, rest = text[1:end], text[end + 1:]
        if rest:
            if not rest.startswith(":"):
                raise ValueError(f"{option} {text!r}: expected [ADDRESS]:PORT")
            port = rest[1:]
    elif text.count(":") == 1:
        host, port = text.split(":")
    if not host:
        raise ValueError(f"{option} {text!r}: no host; expected HOST or HOST:PORT")
    try:
        port = int(port)
    except ValueError:
        raise ValueError(f"{option} {text!r}: the port must be a number, got {port!r}") from None
    if not 0 < port < 65536:
        raise ValueError(f"{option} {text!r}: the port must be in 1..65535, got {port}")
    return host, port
