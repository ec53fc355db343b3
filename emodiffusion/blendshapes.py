"""ARKit blendshape names, the orders other tools use, and the face regions.

This module is the single source of truth for channel names. Everything else
(importers, exporters, models, metrics) asks it; nothing else spells out the list.

Orders (all mapped by name, case-insensitively, never by position):

- ``apple52``        Apple's ARFaceAnchor.BlendShapeLocation order, camelCase.
- ``model51``        the model's channels: ``apple52`` without tongueOut.
- ``livelinkface``   the Live Link Face CSV order: Apple's with JawRight before JawLeft
                     and MouthRight before MouthLeft, PascalCase.
- ``alphabetical52`` EmoTalk / 3D-ETF: the 52 names sorted.
- ``alphabetical51`` FaceDiffuser's BEAT code: the 51 names sorted.
- ``mediapipe``      MediaPipe's face blendshapes: ``_neutral`` then the 51 sorted.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

APPLE_52: tuple[str, ...] = (
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft",
    "eyeSquintLeft", "eyeWideLeft", "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight",
    "eyeLookOutRight", "eyeLookUpRight", "eyeSquintRight", "eyeWideRight",
    "jawForward", "jawLeft", "jawRight", "jawOpen",
    "mouthClose", "mouthFunnel", "mouthPucker", "mouthLeft", "mouthRight",
    "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft", "mouthFrownRight",
    "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft", "mouthStretchRight",
    "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper",
    "mouthPressLeft", "mouthPressRight", "mouthLowerDownLeft", "mouthLowerDownRight",
    "mouthUpperUpLeft", "mouthUpperUpRight",
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight",
    "noseSneerLeft", "noseSneerRight", "tongueOut",
)

#: The model's 51 channels (Apple's order without tongueOut), as in the paper and BEAT.
MODEL_51: tuple[str, ...] = APPLE_52[:51]
NUM_CHANNELS = len(MODEL_51)

#: Head and eye rotations that Live Link Face writes after the 52 blendshapes.
LIVE_LINK_ROTATIONS: tuple[str, ...] = (
    "HeadYaw", "HeadPitch", "HeadRoll",
    "LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll",
    "RightEyeYaw", "RightEyePitch", "RightEyeRoll",
)

#: Apple values run 0..1; real captures overshoot a little (seen up to about 1.08).
VALUE_RANGE = (0.0, 1.0)
VALUE_TOLERANCE = 0.1


def to_pascal(name: str) -> str:
    """camelCase -> PascalCase (what Unreal, Live Link Face and VRM perfect sync use)."""
    return name[:1].upper() + name[1:]


def _swap(names: Sequence[str], a: str, b: str) -> list[str]:
    out = list(names)
    i, j = out.index(a), out.index(b)
    out[i], out[j] = out[j], out[i]
    return out


_LLF_CAMEL = _swap(_swap(APPLE_52, "jawLeft", "jawRight"), "mouthLeft", "mouthRight")

ORDERS: dict[str, tuple[str, ...]] = {
    "apple52": APPLE_52,
    "model51": MODEL_51,
    "livelinkface": tuple(to_pascal(n) for n in _LLF_CAMEL),
    "alphabetical52": tuple(sorted(APPLE_52)),
    "alphabetical51": tuple(sorted(MODEL_51)),
    "mediapipe": ("_neutral",) + tuple(sorted(MODEL_51)),
}

# Names that carry no ARKit channel but appear in real orders; dropped by name, never silently
# otherwise.
NON_CHANNEL_NAMES = frozenset({"_neutral"})

_BY_LOWER = {n.lower(): n for n in APPLE_52}


class BlendshapeNameError(ValueError):
    """An unknown, duplicated or missing blendshape name."""


def canonical(name: str, *, where: str = "") -> str:
    """The Apple camelCase spelling of ``name`` (any casing accepted).

    ``where`` names the file or field for the error message.
    """
    key = name.strip().lower()
    if key in _BY_LOWER:
        return _BY_LOWER[key]
    close = difflib.get_close_matches(key, list(_BY_LOWER), n=3)
    hint = f"; did you mean {', '.join(_BY_LOWER[c] for c in close)}?" if close else ""
    loc = f"{where}: " if where else ""
    raise BlendshapeNameError(f"{loc}unknown ARKit blendshape name {name!r}{hint}")


def is_blendshape(name: str) -> bool:
    return name.strip().lower() in _BY_LOWER


def order(name: str) -> tuple[str, ...]:
    """The names of a known order (see the module docstring)."""
    try:
        return ORDERS[name]
    except KeyError:
        raise KeyError(f"unknown order {name!r}; known: {', '.join(ORDERS)}") from None


def index_map(
    source_names: Sequence[str],
    target_names: Sequence[str] = MODEL_51,
    *,
    allow_missing: bool = False,
    where: str = "",
) -> list[int | None]:
    """For each target name, the column of ``source_names`` that holds it (by name, any case).

    Unknown source names raise (except ``_neutral``), duplicated names raise, and a target
    missing from the source raises unless ``allow_missing`` (then its entry is None).
    """
    loc = f"{where}: " if where else ""
    col: dict[str, int] = {}
    for i, raw in enumerate(source_names):
        if raw.strip().lower() in NON_CHANNEL_NAMES:
            continue
        c = canonical(raw, where=where)
        if c in col:
            raise BlendshapeNameError(f"{loc}blendshape {c!r} appears twice (columns {col[c]} and {i})")
        col[c] = i
    out: list[int | None] = []
    missing = []
    for t in target_names:
        if t.strip().lower() in NON_CHANNEL_NAMES:  # e.g. MediaPipe's _neutral: not a channel
            out.append(None)
            continue
        c = canonical(t)
        if c in col:
            out.append(col[c])
        else:
            missing.append(t)
            out.append(None)
    if missing and not allow_missing:
        raise BlendshapeNameError(f"{loc}missing blendshape(s): {', '.join(missing)}")
    return out


def reorder(
    values: np.ndarray,
    source_names: Sequence[str],
    target_names: Sequence[str] = MODEL_51,
    *,
    fill_missing: float | None = None,
    where: str = "",
) -> np.ndarray:
    """Re-arrange the last axis of ``values`` from ``source_names`` to ``target_names`` by name.

    A target missing from the source raises unless ``fill_missing`` gives its value.
    Source channels not in the target (tongueOut when going to 51) are dropped: that is
    the target's definition, not a silent loss.
    """
    values = np.asarray(values)
    if values.shape[-1] != len(source_names):
        loc = f"{where}: " if where else ""
        raise ValueError(f"{loc}{values.shape[-1]} columns but {len(source_names)} names")
    idx = index_map(source_names, target_names, allow_missing=fill_missing is not None, where=where)
    out = np.empty(values.shape[:-1] + (len(target_names),), dtype=values.dtype)
    for j, i in enumerate(idx):
        if i is not None:
            out[..., j] = values[..., i]
        elif target_names[j].strip().lower() in NON_CHANNEL_NAMES:
            out[..., j] = 0.0  # MediaPipe's _neutral score has no ARKit source: written as 0
        else:
            out[..., j] = fill_missing
    return out


def convert(values: np.ndarray, source: str, target: str, *, fill_missing: float | None = None) -> np.ndarray:
    """``reorder`` between two named orders, e.g. ``convert(x, "alphabetical52", "model51")``."""
    return reorder(values, order(source), order(target), fill_missing=fill_missing)


# ----------------------------------------------------------------------------------------------
# Face regions
# ----------------------------------------------------------------------------------------------

#: The paper's upper face: brows, eyelids, eyeballs (19 channels of the 51).
UPPER_FACE_NAMES: tuple[str, ...] = MODEL_51[0:14] + MODEL_51[41:46]
#: Everything else goes with the mouth: jaw, mouth, cheeks, nose (32 channels).
MOUTH_NAMES: tuple[str, ...] = tuple(n for n in MODEL_51 if n not in UPPER_FACE_NAMES)
#: The brow channels EBE looks at.
BROW_NAMES: tuple[str, ...] = ("browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight")


@dataclass(frozen=True)
class FaceRegions:
    """A split of the 51 channels into the two regions the dual VAE models.

    Build a custom one with ``FaceRegions.from_upper_names([...])``; the mouth is the rest.
    """

    upper: tuple[int, ...]
    mouth: tuple[int, ...]

    def __post_init__(self):
        both = sorted(self.upper + self.mouth)
        if both != list(range(NUM_CHANNELS)):
            raise ValueError("face regions must split the 51 channels into two disjoint sets covering all")
        if not self.upper or not self.mouth:
            raise ValueError("face regions: neither region may be empty")

    @classmethod
    def from_upper_names(cls, names: Iterable[str]) -> "FaceRegions":
        upper_set = {canonical(n) for n in names}
        upper = tuple(i for i, n in enumerate(MODEL_51) if n in upper_set)
        mouth = tuple(i for i, n in enumerate(MODEL_51) if n not in upper_set)
        return cls(upper, mouth)

    @property
    def upper_names(self) -> tuple[str, ...]:
        return tuple(MODEL_51[i] for i in self.upper)

    @property
    def mouth_names(self) -> tuple[str, ...]:
        return tuple(MODEL_51[i] for i in self.mouth)

    def split(self, frames):
        """(..., 51) -> ((..., n_upper), (..., n_mouth)); numpy arrays or torch tensors (the inverse:
        ``DualVAE.merge``)."""
        return frames[..., list(self.upper)], frames[..., list(self.mouth)]

    def to_json(self) -> dict:
        return {"upper": list(self.upper_names)}

    @classmethod
    def from_json(cls, d: dict) -> "FaceRegions":
        return cls.from_upper_names(d["upper"])


DEFAULT_REGIONS = FaceRegions.from_upper_names(UPPER_FACE_NAMES)


def channel_index(name: str) -> int:
    """Index of a blendshape among the model's 51 channels."""
    c = canonical(name)
    if c not in MODEL_51:
        raise BlendshapeNameError(f"{c!r} is not one of the model's 51 channels")
    return MODEL_51.index(c)
