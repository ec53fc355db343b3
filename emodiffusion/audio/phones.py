"""Phone posteriors per animation frame from pocketsphinx's phone recogniser (no transcript).

pocketsphinx (the optional extra ``lipsync``) ships a US English acoustic model trained on human
speech and a phone language model, so its phone-loop ("allphone") decoding needs no download and
no text. Rhubarb Lip Sync, a lip-sync tool animators already use, is built on the same
recogniser. Here it gives the mouth what the project's synthetic voices cannot teach: which
sound a human voice is making. Each animation frame gets the fraction of its span that each
phone covers (rows sum to 1 over valid frames), an input next to the log-mel features
(``model.audio.phones``, docs/model.md).

Decoding runs at about 0.06 x real time on one core (10 s of speech in 0.6 s), so training reads
each clip's track from a disk cache (computed once on the clean clip) instead of decoding every
augmented crop.
"""

from __future__ import annotations

import importlib.util
import os

import numpy as np

from emodiffusion.timing import FPS, SAMPLE_RATE

# CMU ARPAbet (pocketsphinx's US English phone set) and silence; noise fillers count as silence.
PHONES = ("SIL", "AA", "AE", "AH", "AO", "AW", "AY", "B", "CH", "D", "DH", "EH", "ER", "EY", "F", "G", "HH",
          "IH", "IY", "JH", "K", "L", "M", "N", "NG", "OW", "OY", "P", "R", "S", "SH", "T", "TH", "UH", "UW",
          "V", "W", "Y", "Z", "ZH")
PHONE_INDEX = {p: i for i, p in enumerate(PHONES)}
RECOGNISER_FRAME_S = 0.01  # pocketsphinx's 10 ms frames
CHUNK_S = 30.0  # longer audio is decoded 30 s at a time (a whole number of recogniser frames)
RECOGNISER = "pocketsphinx allphone, en-us model, default weights, shares v2"  # the feature and cache key

_DECODER = None


def pocketsphinx_decoder(what: str, error=ImportError, **options):
    """A pocketsphinx Decoder at the project's rate (``options`` its settings; ``what`` needs it)."""
    try:
        from pocketsphinx import Decoder
    except ImportError:
        raise error(f"{what} needs pocketsphinx: pip install 'emodiffusion[lipsync]' "
                    "(or pip install 'pocketsphinx>=5')") from None
    return Decoder(loglevel="FATAL", samprate=float(SAMPLE_RATE), **options)


def to_pcm16(audio: np.ndarray) -> bytes:
    """The 16-bit little-endian samples pocketsphinx reads, from float audio in -1..1."""
    return (np.clip(np.asarray(audio, dtype=np.float64), -1.0, 1.0) * 32767.0).round().astype("<i2").tobytes()


def _decoder():
    global _DECODER
    if _DECODER is None:
        try:
            from pocketsphinx import get_model_path
            lm = os.path.join(get_model_path(), "en-us", "en-us-phone.lm.bin")
        except ImportError:
            lm = None  # pocketsphinx_decoder says what to install
        # cmn "batch": the cepstral mean of this utterance alone, not a running one
        _DECODER = pocketsphinx_decoder("model.audio.phones", ValueError, allphone=lm, lm=None, bestpath=False, cmn="batch")
    return _DECODER


def check_recogniser(what: str) -> None:
    """ValueError naming ``what`` when pocketsphinx is not installed: a model that needs it is
    refused when it loads, not at its first audio."""
    if importlib.util.find_spec("pocketsphinx") is None:
        raise ValueError(f"{what} needs pocketsphinx (model.audio.phones): pip install 'emodiffusion[lipsync]' "
                         "(or pip install 'pocketsphinx>=5')")


def phone_label(name: str) -> int:
    """The PHONES index of a recogniser label ("+NSN+", "<sil>" and other fillers are silence)."""
    if name.startswith("+") or name.startswith("<") or name == "SIL":
        return 0
    if name not in PHONE_INDEX:
        raise ValueError(f"the phone recogniser gave an unknown phone {name!r}; expected one of {', '.join(PHONES)}")
    return PHONE_INDEX[name]


def recognise(audio: np.ndarray, where: str = "audio") -> list[tuple[int, int, int]]:
    """(PHONES index, first 10 ms frame, last 10 ms frame inclusive) for 16 kHz mono float audio."""
    a = np.asarray(audio, dtype=np.float64)
    if a.ndim != 1:
        raise ValueError(f"{where}: phone recognition expects mono audio [samples], got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{where}: phone recognition: the audio has non-finite samples")
    pcm = to_pcm16(a)
    global _DECODER
    dec = _decoder()
    try:
        dec.reinit_feat()  # no feature state (noise and cepstral estimates) from the last clip
        dec.start_utt()
        dec.process_raw(pcm, full_utt=True)
        dec.end_utt()
        segs = [(phone_label(s.word), s.start_frame, s.end_frame) for s in dec.seg()]
    except RuntimeError as exc:
        _DECODER = None  # a failed utterance leaves the decoder unusable: start a fresh one next time
        raise ValueError(f"{where}: phone recognition failed ({exc})") from None
    return segs


def phone_posteriors(audio: np.ndarray, frames: int, fps: float = FPS, where: str = "audio") -> np.ndarray:
    """[frames, len(PHONES)] float32: the share of animation frame k's span covered by each phone.

    Frame k spans [k / fps, (k + 1) / fps); time the recogniser did not label (a clip too short
    to decode, its last few ms) counts as silence, so every row sums to 1.
    """
    if frames < 1:
        raise ValueError(f"phone_posteriors: frames must be >= 1, got {frames}")
    n10 = int(np.ceil(frames / fps / RECOGNISER_FRAME_S))
    labels = np.zeros(n10, dtype=np.int64)  # silence unless a segment says otherwise
    step = int(CHUNK_S * SAMPLE_RATE)  # long audio in pieces: the decoder's memory grows with the utterance
    for c0 in range(0, len(audio), step):
        piece = audio[c0:c0 + step]
        if len(piece) < SAMPLE_RATE // 10:  # under 0.1 s the recogniser has nothing to decode
            continue
        off = c0 // int(RECOGNISER_FRAME_S * SAMPLE_RATE)
        for idx, first, last in recognise(piece, where):
            labels[max(off + first, 0):min(off + last + 1, n10)] = idx
    # each 10 ms frame's share of each animation frame, by overlap of their spans
    edges = np.arange(frames + 1) / fps
    out = np.zeros((frames, len(PHONES)), dtype=np.float64)
    starts = np.arange(n10) * RECOGNISER_FRAME_S
    for j in range(n10):
        s, e = starts[j], starts[j] + RECOGNISER_FRAME_S
        k = min(max(int(np.floor(s * fps + 1e-9)), 0), frames - 1)  # rounding may start one frame early: skipped
        while k < frames and edges[k] < e - 1e-12:
            ov = min(e, edges[k + 1]) - max(s, edges[k])
            if ov > 0:
                out[k, labels[j]] += ov
            k += 1
    out /= out.sum(axis=1, keepdims=True)
    return out.astype(np.float32)


def batch_posteriors(audio, lengths, frames, num_frames: int, fps: float = FPS):
    """audio [B, S] tensor, valid samples and frames per clip [B] -> posteriors [B, num_frames, len(PHONES)]
    (zero past each clip's frames), each clip decoded alone so padding never changes it."""
    import torch

    out = torch.zeros(audio.shape[0], num_frames, len(PHONES))
    for b, (n, f) in enumerate(zip(lengths.tolist(), frames.tolist())):
        out[b, :f] = torch.from_numpy(phone_posteriors(audio[b, :n].detach().cpu().numpy(), f, fps))
    return out.to(audio.device)
