"""Live Link Face UDP packets (version 6) for Unreal's Live Link, as the iPhone app sends them.

Layout (big-endian; ../shared/docs/formats.md): version byte 6, device id and subject name (each
an int32 length then UTF-8), int32 frame number, float32 sub-frame, int32 frame-rate numerator
and denominator, a uint8 value count of 61 (Unreal drops other counts), then 61 float32: the 52
blendshapes in Apple's order and the 9 head/eye rotations.
"""

from __future__ import annotations

import socket
import struct
import uuid
from fractions import Fraction

import numpy as np

from emodiffusion.blendshapes import APPLE_52, LIVE_LINK_ROTATIONS, MODEL_51, index_map

PACKET_VERSION = 6
DEFAULT_PORT = 11111
VALUE_COUNT = len(APPLE_52) + len(LIVE_LINK_ROTATIONS)   # 61
DEFAULT_SUBJECT = "EmoDiffusion"
# The phone sends its 36-character UUID; ours is fixed so Unreal keeps one source across runs.
DEFAULT_DEVICE_ID = str(uuid.uuid5(uuid.NAMESPACE_URL, "https://github.com/emodiffusion/live-link"))

_APPLE_FROM_MODEL = index_map(MODEL_51, APPLE_52, allow_missing=True)   # by name; tongueOut: None


def _string(text: str) -> bytes:
    data = text.encode("utf-8")
    return struct.pack(">i", len(data)) + data


def frame_rate(fps: float) -> tuple[int, int]:
    """fps as the numerator/denominator pair Live Link carries (29.97 -> 30000/1001)."""
    r = Fraction(float(fps)).limit_denominator(1001)
    if r <= 0:
        raise ValueError(f"frame rate must be positive, got {fps}")
    return r.numerator, r.denominator


def apple_61(values51: np.ndarray, rotations9: np.ndarray | None = None) -> np.ndarray:
    """One frame's 61 packet values: Apple's 52 (tongueOut 0, the model has none) + 9 rotations."""
    row = np.zeros(VALUE_COUNT, np.float32)
    v = np.asarray(values51, np.float32)
    if v.shape != (len(MODEL_51),):
        raise ValueError(f"a frame has {len(MODEL_51)} values (model51 order), got shape {v.shape}")
    for apple_i, model_i in enumerate(_APPLE_FROM_MODEL):
        if model_i is not None:
            row[apple_i] = v[model_i]
    if rotations9 is not None:
        row[len(APPLE_52):] = np.asarray(rotations9, np.float32).reshape(len(LIVE_LINK_ROTATIONS))
    return row


def encode_packet(frame: int, values51: np.ndarray, rotations9: np.ndarray | None = None, *,
                  fps: float = 60.0, subject: str = DEFAULT_SUBJECT, device_id: str = DEFAULT_DEVICE_ID,
                  sub_frame: float = 0.0) -> bytes:
    num, den = frame_rate(fps)
    return b"".join([
        struct.pack(">B", PACKET_VERSION), _string(device_id), _string(subject),
        struct.pack(">ifiiB", int(frame), float(sub_frame), num, den, VALUE_COUNT),
        struct.pack(f">{VALUE_COUNT}f", *apple_61(values51, rotations9)),
    ])


class LiveLinkSender:
    """One UDP packet per frame to HOST:PORT."""

    def __init__(self, host: str, port: int = DEFAULT_PORT, *, fps: float, subject: str = DEFAULT_SUBJECT,
                 device_id: str = DEFAULT_DEVICE_ID):
        if not subject:
            raise ValueError("--subject must not be empty (Unreal lists the source under it)")
        self.address = (host, int(port))
        self.fps, self.subject, self.device_id = float(fps), subject, device_id
        info = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
        self._sock = socket.socket(info[0], socket.SOCK_DGRAM)
        self._target = info[4]
        self.sent = 0

    def send(self, frame: int, values51: np.ndarray, rotations9: np.ndarray | None = None) -> None:
        self._sock.sendto(encode_packet(frame, values51, rotations9, fps=self.fps, subject=self.subject,
                                        device_id=self.device_id), self._target)
        self.sent += 1

    def close(self) -> None:
        self._sock.close()
