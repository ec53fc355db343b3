"""VMC protocol over OSC (VSeeFace, VNyan, Warudo, VMagicMirror...): one bundle per frame.

Each bundle holds ``/VMC/Ext/Blend/Val (name, value)`` for the 52 perfect-sync clips (PascalCase;
TongueOut 0, the model has none) followed by ``/VMC/Ext/Blend/Apply``, so a receiver applies
a whole frame at once.
"""

from __future__ import annotations

import numpy as np

from emodiffusion.blendshapes import APPLE_52, MODEL_51, to_pascal

DEFAULT_PORT = 39539
BLEND_VAL = "/VMC/Ext/Blend/Val"
BLEND_APPLY = "/VMC/Ext/Blend/Apply"
PERFECT_SYNC = tuple(to_pascal(n) for n in APPLE_52)
_MODEL_COLUMN = {n: i for i, n in enumerate(MODEL_51)}


def frame_bundle(values51: np.ndarray) -> bytes:
    from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
    from pythonosc.osc_message_builder import OscMessageBuilder

    v = np.asarray(values51, np.float32)
    if v.shape != (len(MODEL_51),):
        raise ValueError(f"a frame has {len(MODEL_51)} values (model51 order), got shape {v.shape}")
    bundle = OscBundleBuilder(IMMEDIATELY)
    for name, pascal in zip(APPLE_52, PERFECT_SYNC):
        msg = OscMessageBuilder(BLEND_VAL)
        msg.add_arg(pascal, "s")
        col = _MODEL_COLUMN.get(name)
        msg.add_arg(float(v[col]) if col is not None else 0.0, "f")
        bundle.add_content(msg.build())
    bundle.add_content(OscMessageBuilder(BLEND_APPLY).build())
    return bundle.build().dgram


class VmcSender:
    """One OSC bundle per frame to HOST:PORT over UDP."""

    def __init__(self, host: str, port: int = DEFAULT_PORT):
        import socket

        info = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
        self._sock = socket.socket(info[0], socket.SOCK_DGRAM)
        self._target = info[4]
        self.address = (host, int(port))
        self.sent = 0

    def send(self, frame: int, values51: np.ndarray, rotations9: np.ndarray | None = None) -> None:
        # head/eye rotations would be bone messages (/VMC/Ext/Bone/Pos); the model makes none
        self._sock.sendto(frame_bundle(values51), self._target)
        self.sent += 1

    def close(self) -> None:
        self._sock.close()
