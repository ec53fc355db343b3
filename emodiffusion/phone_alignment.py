"""Forced alignment of a transcript to 16 kHz speech with pocketsphinx, and its JSON cache.

pocketsphinx (the optional extra ``lipsync``) ships a US English acoustic model and the CMU
dictionary, so nothing is downloaded at run time. The decoder is run twice: once with the
transcript as its only allowed word sequence (``set_align_text``) to place the words, then with
``set_alignment`` to place each word's phones; both in its 10 ms frames.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from emodiffusion import fileio
from emodiffusion.audio.phones import pocketsphinx_decoder, to_pcm16

ALIGNER_FRAME_S = 0.01  # pocketsphinx's frame: 10 ms
SILENCE_PHONE = "SIL"


class AlignmentError(ValueError):
    pass


@dataclass(frozen=True)
class Segment:
    label: str
    start: float  # seconds
    end: float

    def to_json(self) -> list:
        return [self.label, round(self.start, 3), round(self.end, 3)]


@dataclass(frozen=True)
class Alignment:
    words: tuple[Segment, ...]
    phones: tuple[Segment, ...]  # in time order, contiguous; silence is SILENCE_PHONE

    def to_json(self) -> dict:
        return {"words": [s.to_json() for s in self.words], "phones": [s.to_json() for s in self.phones]}

    @classmethod
    def from_json(cls, d: dict, where: str) -> "Alignment":
        try:
            words = tuple(Segment(str(a), float(b), float(c)) for a, b, c in d["words"])
            phones = tuple(Segment(str(a), float(b), float(c)) for a, b, c in d["phones"])
        except (KeyError, TypeError, ValueError) as exc:
            raise AlignmentError(f"{where}: expected 'words' and 'phones' as [label, start, end] lists ({exc})") from None
        return cls(words, phones)


def transcript_words(text: str) -> list[str]:
    """Lower-case dictionary tokens: letters and inner apostrophes; everything else separates words."""
    return [w.strip("'") for w in re.split(r"[^a-z']+", text.lower()) if w.strip("'")]


def pcm16(audio: np.ndarray) -> bytes:
    """The 16-bit little-endian samples the decoder reads (and the cache key hashes)."""
    a = np.asarray(audio, dtype=np.float64)
    if a.ndim != 1:
        raise AlignmentError(f"expected mono audio [samples], got shape {a.shape}")
    return to_pcm16(a)


_DECODER = None


def _decoder():
    global _DECODER
    if _DECODER is None:
        # bestpath off: its lattice can give a phone fewer frames than its HMM states, and the
        # second (phone) pass then fails (pocketsphinx PR 500 does the same inside the library)
        _DECODER = pocketsphinx_decoder("forced alignment", AlignmentError, lm=None, bestpath=False)
    return _DECODER


def _decode(dec, pcm: bytes) -> None:
    dec.start_utt()
    dec.process_raw(pcm, full_utt=True)
    dec.end_utt()


def align(audio: np.ndarray, transcript: str, *, where: str = "audio",
          pronunciations: dict[str, str] | None = None) -> Alignment:
    """Word and phone segments (seconds) of ``transcript`` spoken in ``audio`` (16 kHz mono float).

    ``pronunciations`` adds words missing from the shipped dictionary (word -> "PH1 PH2 ...").
    """
    global _DECODER
    words = transcript_words(transcript)
    if not words:
        raise AlignmentError(f"{where}: the transcript has no words to align")
    dec = _decoder()
    for w, phones in (pronunciations or {}).items():
        if w in words and dec.lookup_word(w) is None:
            dec.add_word(w, phones, update=True)
    missing = [w for w in words if dec.lookup_word(w) is None]
    if missing:
        raise AlignmentError(f"{where}: word(s) {', '.join(repr(w) for w in dict.fromkeys(missing))} are not in "
                             "pocketsphinx's US English dictionary; add them to a pronunciations file or spell "
                             "them out in the transcript")
    pcm = pcm16(audio)
    try:
        dec.set_align_text(" ".join(words))
        _decode(dec, pcm)
        if dec.hyp() is None:
            raise AlignmentError(f"{where}: pocketsphinx could not align the transcript to the audio")
        dec.set_alignment()
        _decode(dec, pcm)
    except RuntimeError as exc:
        _DECODER = None  # a failed utterance leaves the decoder unusable: start a fresh one next time
        raise AlignmentError(f"{where}: pocketsphinx could not align the transcript to the audio ({exc})") from None
    result = dec.get_alignment()
    if result is None:
        raise AlignmentError(f"{where}: pocketsphinx gave no phone alignment")
    seg_words, seg_phones = [], []
    for w in result:
        name = re.sub(r"\(\d+\)$", "", w.name)  # "for(2)": the dictionary's second pronunciation
        filler = name.startswith("<") or name.startswith("+")  # <sil>, <s>, </s>, +NSN+ ...: no speech sound
        label = SILENCE_PHONE if filler else name
        seg_words.append(Segment(label, w.start * ALIGNER_FRAME_S, (w.start + w.duration) * ALIGNER_FRAME_S))
        for p in w:
            seg_phones.append(Segment(SILENCE_PHONE if filler else p.name, p.start * ALIGNER_FRAME_S,
                                      (p.start + p.duration) * ALIGNER_FRAME_S))
    aligned = [s.label for s in seg_words if s.label != SILENCE_PHONE]
    if aligned != words:
        raise AlignmentError(f"{where}: the alignment's words {aligned[:8]}... differ from the transcript's {words[:8]}...")
    return Alignment(tuple(seg_words), tuple(seg_phones))


class AlignmentCache:
    """One JSON file per clip in ``folder``, reused while the audio's hash and the transcript match."""

    def __init__(self, folder: str | Path, pronunciations: dict[str, str] | None = None):
        self.folder = Path(folder)
        self.pronunciations = dict(pronunciations or {})
        self.hits = self.misses = 0

    def key(self, audio: np.ndarray, transcript: str) -> dict:
        words = set(transcript_words(transcript))
        extra = {w: p for w, p in sorted(self.pronunciations.items()) if w in words}  # a changed entry realigns
        return {"audio_sha256": hashlib.sha256(pcm16(audio)).hexdigest(), "transcript": transcript,
                "pronunciations": extra}

    def path(self, clip: str) -> Path:
        if not re.fullmatch(r"[A-Za-z0-9._-]+", clip):
            raise AlignmentError(f"clip name {clip!r}: use letters, digits, '.', '_' or '-' (it names the cache file)")
        return self.folder / f"{clip}.json"

    def lookup(self, clip: str, audio: np.ndarray, transcript: str) -> Alignment | None:
        path = self.path(clip)
        if not path.exists():
            return None
        try:
            d = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise AlignmentError(f"{path}: not valid JSON ({exc}); delete it to realign") from None
        key = self.key(audio, transcript)
        if any(d.get(k) != v for k, v in key.items()):
            return None
        return Alignment.from_json(d, str(path))

    def get(self, clip: str, audio: np.ndarray, transcript: str) -> Alignment:
        """The cached alignment, or a new one (written to the cache; a stale entry is replaced)."""
        found = self.lookup(clip, audio, transcript)
        if found is not None:
            self.hits += 1
            return found
        self.misses += 1
        aligned = align(audio, transcript, where=clip, pronunciations=self.pronunciations).to_json()
        result = Alignment.from_json(aligned, clip)  # the stored (rounded) times, as a later hit returns them
        doc = {"clip": clip, **self.key(audio, transcript), "aligner": _aligner_version(), **aligned}
        fileio.write_json(self.path(clip), doc, overwrite=True, indent=None)  # a stale entry (other audio/text) is replaced
        return result


def _aligner_version() -> str:
    try:
        from importlib.metadata import version

        return f"pocketsphinx {version('pocketsphinx')}"
    except Exception:  # noqa: BLE001 - only a label in the cache file
        return "pocketsphinx"
