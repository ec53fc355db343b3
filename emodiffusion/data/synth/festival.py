"""A driver for the Festival speech synthesiser (Debian package ``festival`` and its voices).

One ``festival --batch`` process per phrase runs a generated Scheme script: it selects the
voice, sets the prosody (``Duration_Stretch`` and the ``int_lr_params`` F0 target mean and
standard deviation for the diphone voices; the HTS engine's ``-r`` speed for the HTS voice,
which ignores both; Festival 2.5's hts_engine 1.07 ignores ``-fm``, so the HTS voice's pitch
level and range are changed after synthesis by WORLD resynthesis, ``audio/voice_shift.py``,
which keeps the timing), synthesises, resamples to 16 kHz inside Festival,
saves the waveform and prints every item of the ``Segment`` relation with its end time. The
segment ends come from the engine's own durations (the HTS engine writes back the durations
it generated), so the face follows the phones the engine actually spoke. A fresh process per
phrase keeps no state between calls: the same call gives the same samples.
"""

from __future__ import annotations

import functools
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import soundfile as sf

from emodiffusion.audio.voice_shift import shift_voice

OUTPUT_RATE = 16000
INSTALL_HINT = "apt-get install festival festvox-kallpc16k festvox-kdlpc16k festvox-us-slt-hts"
# The diphone voices' own F0 targets (their festvox/*.scm), scaled by the emotion.
DIPHONE_F0 = {"kal_diphone": (105.0, 14.0), "ked_diphone": (105.0, 15.0)}
HTS_VOICES = ("cmu_us_slt_arctic_hts",)
TIMEOUT_S = 60


class FestivalError(RuntimeError):
    pass


@dataclass
class Spoken:
    samples: np.ndarray                   # float32 mono, full scale 1
    sample_rate: int
    phones: list[tuple[str, float, float]]  # engine phone name, start s, end s (from 0)


def executable() -> str | None:
    return shutil.which("festival")


@functools.lru_cache(maxsize=1)
def installed_voices() -> tuple[str, ...]:
    """Voices Festival reports (``voice.list``); () when Festival is not installed."""
    exe = executable()
    if exe is None:
        return ()
    return tuple(engine_output([exe, "--batch", "(begin (print (voice.list)))"]).strip().strip("()").split())


def engine_output(args: list[str]) -> str:
    """The standard output of a short engine query (Festival's or flite's voice list); "" when the
    engine cannot run, so it lists no voices."""
    try:
        return subprocess.run(args, capture_output=True, text=True, timeout=TIMEOUT_S, check=False).stdout
    except (OSError, subprocess.TimeoutExpired):
        return ""


def _scheme_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def script(text: str, voice: str, wav: Path, *, stretch: float, semitones: float, range_scale: float) -> str:
    """The Scheme program that speaks ``text`` and prints its segments."""
    if voice in HTS_VOICES:
        # hts_engine: -r speed factor (> 1 faster), -fm additional half-tones.
        # The voice function sets hts_engine_params: add ours after it. -r > 1 is faster.
        prosody = (f"(voice_{voice})\n(set! hts_engine_params (append hts_engine_params "
                   f"(list (list \"-r\" {1.0 / stretch:.4f}))))\n")
    elif voice in DIPHONE_F0:
        mean, std = DIPHONE_F0[voice]
        prosody = (f"(voice_{voice})\n(Parameter.set 'Duration_Stretch {1.1 * stretch:.4f})\n"
                   f"(set! int_lr_params '((target_f0_mean {mean * 2 ** (semitones / 12):.2f}) "
                   f"(target_f0_std {std * range_scale:.2f}) (model_f0_mean 170) (model_f0_std 34)))\n")
    else:
        raise FestivalError(f"Festival voice {voice!r} has no prosody settings; known: "
                            f"{', '.join([*DIPHONE_F0, *HTS_VOICES])}")
    return (prosody
            + f"(set! utt1 (utt.synth (eval (list 'Utterance 'Text {_scheme_string(text)}))))\n"
            + f"(utt.wave.resample utt1 {OUTPUT_RATE})\n"
            + f"(utt.save.wave utt1 {_scheme_string(str(wav))} 'riff)\n"
            + "(mapcar (lambda (s) (format t \"SEG %s %f\\n\" (item.name s) (item.feat s \"end\"))) "
              "(utt.relation.items utt1 'Segment))\n"
            + "(format t \"DONE\\n\")\n")


def parse_segments(stdout: str, where: str) -> list[tuple[str, float]]:
    """(name, end s) of every ``SEG`` line; the output must end with ``DONE``."""
    lines = stdout.strip().splitlines()
    if not lines or lines[-1].strip() != "DONE":
        raise FestivalError(f"{where}: Festival did not finish (output ends {stdout[-300:]!r})")
    segs = []
    for line in lines:
        if line.startswith("SEG "):
            _, name, end = line.split()
            segs.append((name, float(end)))
    if not segs:
        raise FestivalError(f"{where}: Festival printed no segments")
    return segs


def segments_to_phones(segs: list[tuple[str, float]], n_samples: int, sr: int, where: str, *,
                       pauses: tuple[str, ...] = ("pau", "h#"), tolerance_s: float = 0.06,
                       error: type[Exception] = FestivalError) -> list[tuple[str, float, float]]:
    """Segment end times -> intervals covering the audio exactly.

    Diphone voices cut the final pause short (flite's kal16 by up to 0.12 s): the audio may end
    anywhere inside a final pause. Otherwise the last end must lie within ``tolerance_s`` of the
    audio's end. The last interval is moved onto the audio's end; nothing else changes.
    """
    duration = n_samples / sr
    last_start = segs[-2][1] if len(segs) > 1 else 0.0
    cut_pause = segs[-1][0] in pauses and last_start < duration <= segs[-1][1]
    if not cut_pause and abs(segs[-1][1] - duration) > tolerance_s:
        raise error(f"{where}: segments end at {segs[-1][1]:.3f} s but the audio lasts {duration:.3f} s")
    phones, start = [], 0.0
    for i, (name, end) in enumerate(segs):
        if end < start - 1e-9:
            raise error(f"{where}: segment {name!r} ends at {end:.3f} s before the previous one ({start:.3f} s)")
        end = duration if i == len(segs) - 1 else end
        if end > duration + 1e-9:
            raise error(f"{where}: segment {name!r} ends at {end:.3f} s, after the audio ({duration:.3f} s)")
        if end > start:
            phones.append((name, start, end))
        start = max(start, end)
    return phones


def synthesize(text: str, voice: str, *, stretch: float = 1.0, semitones: float = 0.0,
               range_scale: float = 1.0) -> Spoken:
    """Speak ``text`` with Festival's ``voice``; ``stretch`` > 1 is slower."""
    exe = executable()
    if exe is None:
        raise FestivalError(f"Festival is not installed ({INSTALL_HINT})")
    if not text.strip():
        raise FestivalError("cannot synthesise empty text")
    where = f"Festival voice {voice} on {text[:40]!r}"
    with tempfile.TemporaryDirectory(prefix="emod-festival-") as tmp:
        wav = Path(tmp) / "out.wav"
        prog = Path(tmp) / "say.scm"
        prog.write_text(script(text, voice, wav, stretch=stretch, semitones=semitones, range_scale=range_scale))
        res = subprocess.run([exe, "--batch", str(prog)], capture_output=True, text=True, timeout=TIMEOUT_S,
                             check=False)
        if res.returncode != 0 or "SIOD ERROR" in res.stdout + res.stderr or not wav.exists():
            raise FestivalError(f"{where}: festival failed (rc {res.returncode}): {(res.stderr or res.stdout)[-300:]}")
        samples, sr = sf.read(wav, dtype="float32")
    if sr != OUTPUT_RATE or samples.ndim != 1:
        raise FestivalError(f"{where}: expected 16 kHz mono, got {sr} Hz with shape {samples.shape}")
    phones = segments_to_phones(parse_segments(res.stdout, where), len(samples), sr, where)
    if voice in HTS_VOICES:
        samples = shift_voice(samples, sr, semitones=semitones, range_scale=range_scale)
    return Spoken(samples, sr, phones)
