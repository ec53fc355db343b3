"""Phonemes -> viseme targets -> mouth blendshapes with coarticulation.

eSpeak reports IPA phoneme names (with stress marks, length marks and, for Mandarin, whole
finals such as ``iou`` or ``onɡ``). Each name is split into segments, each segment belongs to
a viseme class, and each class has a target mouth pose and a dominance. The mouth at a frame
is the dominance-weighted mean of the targets of the nearby segments (Cohen & Massaro's
coarticulation model): a segment's dominance is its weight inside its interval and decays
exponentially with the distance outside it, so neighbours shape each other and strong
articulations (lip closures, rounding) win over weak ones (t, k, h).
"""

from __future__ import annotations

import unicodedata
from dataclasses import dataclass

import numpy as np

from emodiffusion.blendshapes import NUM_CHANNELS, channel_index


def pose(**values: float) -> np.ndarray:
    """A 51-vector from channel values; a name without Left/Right sets both sides."""
    out = np.zeros(NUM_CHANNELS, np.float32)
    for name, v in values.items():
        try:
            out[channel_index(name)] = v
        except ValueError:
            out[channel_index(name + "Left")] = v
            out[channel_index(name + "Right")] = v
    return out


@dataclass(frozen=True)
class VisemeClass:
    name: str
    target: np.ndarray   # 51-vector (only mouth channels are non-zero)
    dominance: float     # weight inside the segment
    tau: float           # seconds: how far the influence reaches outside the segment
    vowel: bool = False


def _v(name, dominance, tau, vowel=False, **values) -> VisemeClass:
    return VisemeClass(name, pose(**values), dominance, tau, vowel)


# Target poses at normal loudness. Jaw-driven channels are scaled by loudness later.
CLASSES: dict[str, VisemeClass] = {c.name: c for c in [
    _v("sil", 0.6, 0.10, jawOpen=0.02),
    _v("PBM", 3.0, 0.025, jawOpen=0.03, mouthClose=0.22, mouthPress=0.20, mouthRollLower=0.06,
       mouthRollUpper=0.04),
    _v("FV", 2.5, 0.04, jawOpen=0.07, mouthRollLower=0.30, mouthUpperUp=0.25, mouthClose=0.04),
    _v("TH", 1.2, 0.04, jawOpen=0.11, mouthStretch=0.06, mouthUpperUp=0.15, mouthLowerDown=0.10),
    _v("TDN", 0.7, 0.04, jawOpen=0.10, mouthStretch=0.08, mouthLowerDown=0.12, mouthUpperUp=0.08),
    _v("L", 0.6, 0.04, jawOpen=0.14, mouthLowerDown=0.15, mouthUpperUp=0.05),
    _v("S", 1.4, 0.04, jawOpen=0.05, mouthStretch=0.15, mouthSmile=0.05, mouthUpperUp=0.20,
       mouthLowerDown=0.10),
    _v("SH", 2.0, 0.07, jawOpen=0.09, mouthFunnel=0.45, mouthPucker=0.25, mouthUpperUp=0.25,
       mouthShrugUpper=0.10),
    _v("KG", 0.5, 0.04, jawOpen=0.16, mouthStretch=0.03, mouthLowerDown=0.10),
    _v("R", 1.2, 0.06, jawOpen=0.10, mouthPucker=0.28, mouthFunnel=0.30),
    _v("W", 2.5, 0.08, jawOpen=0.05, mouthPucker=0.70, mouthFunnel=0.35),
    _v("J", 1.0, 0.05, jawOpen=0.08, mouthStretch=0.18, mouthSmile=0.10, mouthUpperUp=0.10),
    _v("AA", 1.0, 0.06, True, jawOpen=0.45, mouthLowerDown=0.45, mouthUpperUp=0.20, mouthStretch=0.05,
       mouthFunnel=0.05),
    _v("EH", 1.0, 0.06, True, jawOpen=0.29, mouthStretch=0.15, mouthLowerDown=0.30, mouthUpperUp=0.15,
       mouthFunnel=0.05),
    _v("IY", 1.0, 0.06, True, jawOpen=0.12, mouthStretch=0.24, mouthSmile=0.12, mouthUpperUp=0.15,
       mouthLowerDown=0.10),
    _v("AH", 0.9, 0.06, True, jawOpen=0.24, mouthLowerDown=0.22, mouthUpperUp=0.10, mouthFunnel=0.08),
    _v("OW", 1.2, 0.07, True, jawOpen=0.27, mouthFunnel=0.50, mouthPucker=0.30, mouthLowerDown=0.10),
    _v("UW", 1.4, 0.08, True, jawOpen=0.11, mouthPucker=0.65, mouthFunnel=0.45),
    _v("YY", 1.4, 0.08, True, jawOpen=0.11, mouthPucker=0.55, mouthFunnel=0.25, mouthStretch=0.03),
]}

# One IPA character -> viseme class.
_CHAR_CLASS = {
    **dict.fromkeys("pbmɱ", "PBM"), **dict.fromkeys("ɸβ", "PBM"),
    **dict.fromkeys("fv", "FV"),
    **dict.fromkeys("θð", "TH"),
    **dict.fromkeys("tdnɾɗɳɖʈ", "TDN"), **dict.fromkeys("lɫɭʎ", "L"),
    **dict.fromkeys("szɕʑçʝ", "S"),
    **dict.fromkeys("ʃʒʂʐ", "SH"),
    **dict.fromkeys("kgɡŋxɣχʁqɢhɦʔ", "KG"),
    **dict.fromkeys("ɹrʀɻ", "R"),
    **dict.fromkeys("wʍɥ", "W"),
    **dict.fromkeys("jɲ", "J"),
    **dict.fromkeys("aɑæɐäɶ", "AA"),
    **dict.fromkeys("eɛɜœ", "EH"),
    **dict.fromkeys("iɪɨ", "IY"),
    **dict.fromkeys("əʌɚɘɵɤ", "AH"),
    **dict.fromkeys("oɔɒ", "OW"),
    **dict.fromkeys("uʊɯ", "UW"),
    **dict.fromkeys("yʏø", "YY"),
}
# eSpeak's Mandarin writes retroflexes with a dot (s. = ʂ, i. = the apical vowel of "shi").
_REWRITES = (("ts.", "ʈʂ"), ("s.", "ʂ"), ("z.", "ʐ"), ("i.", "ɨ"), ("n.", "ɳ"))
_IGNORED = set("ˈˌːˑ.-_|'0123456789̃")


class UnknownPhonemeError(ValueError):
    pass


def phoneme_segments(name: str) -> list[tuple[str, float]]:
    """Viseme classes of one eSpeak phoneme name with the share of its duration each takes.

    '' (and the mnemonic pause names) is silence. Affricates and aspirated stops keep the
    class of their fricative part / their stop; vowel sequences (diphthongs, Mandarin finals)
    glide through their parts, the first part taking the largest share.
    """
    raw = unicodedata.normalize("NFC", name)  # keep ç whole; strip only loose marks
    if raw.strip("_:| ") == "":
        return [("sil", 1.0)]
    for a, b in _REWRITES:
        raw = raw.replace(a, b)
    chars = [c for c in raw if c not in _IGNORED and not unicodedata.combining(c)]
    classes = []
    for c in chars:
        if c not in _CHAR_CLASS:
            raise UnknownPhonemeError(f"eSpeak phoneme {name!r}: no viseme for {c!r}")
        classes.append(_CHAR_CLASS[c])
    if not classes:
        raise UnknownPhonemeError(f"eSpeak phoneme {name!r} has no phonetic characters")
    # Consonant clusters inside one phoneme are affricates (t+s, t+ʃ) or aspiration (t+h).
    if not any(CLASSES[c].vowel for c in classes):
        if len(classes) > 1 and chars[-1] in "hɦ":
            return [(classes[0], 1.0)]
        return [(classes[-1], 1.0)]
    merged: list[str] = []
    for c in classes:
        if not merged or merged[-1] != c:
            merged.append(c)
    if len(merged) == 1:
        return [(merged[0], 1.0)]
    first = 0.5 if len(merged) == 2 else 0.4
    rest = (1.0 - first) / (len(merged) - 1)
    return [(merged[0], first)] + [(c, rest) for c in merged[1:]]


@dataclass(frozen=True)
class Segment:
    viseme: str
    start: float  # seconds
    end: float


def segments_from_phones(phones: list[tuple[str, float, float]]) -> list[Segment]:
    """Phone intervals (name, start s, end s) -> viseme segments."""
    out: list[Segment] = []
    for name, start, end in phones:
        t = start
        for viseme, share in phoneme_segments(name):
            d = (end - start) * share
            out.append(Segment(viseme, t, t + d))
            t += d
    return out


def coarticulated_mouth(segments: list[Segment], times: np.ndarray) -> np.ndarray:
    """[frames, 51] mouth pose at ``times`` from dominance-weighted viseme targets."""
    if not segments:
        return np.zeros((len(times), NUM_CHANNELS), np.float32)
    starts = np.array([s.start for s in segments])
    ends = np.array([s.end for s in segments])
    cls = [CLASSES[s.viseme] for s in segments]
    weight = np.array([c.dominance for c in cls])
    tau = np.array([c.tau for c in cls])
    targets = np.stack([c.target for c in cls])                       # [S, 51]
    t = times[:, None]
    outside = np.maximum(starts[None, :] - t, 0.0) + np.maximum(t - ends[None, :], 0.0)
    # A short segment is at least partly "seen" by the frame nearest to it.
    dominance = weight[None, :] * np.exp(-outside / tau[None, :])     # [T, S]
    total = dominance.sum(axis=1, keepdims=True)
    return (dominance @ targets / np.maximum(total, 1e-9)).astype(np.float32)
