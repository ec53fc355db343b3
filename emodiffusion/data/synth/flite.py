"""A driver for the flite speech synthesiser (Debian package ``flite``, its built-in voices).

One ``flite`` process per phrase: ``-psdur`` prints every segment with its end time (the
durations flite itself used), ``--setf duration_stretch`` sets the rate and
``int_f0_target_mean`` / ``int_f0_target_stddev`` the pitch level and range (the ``rms`` voice's
F0 model ignores the two F0 settings: only its rate follows the emotion). flite keeps no state
between processes, so the same call gives the same samples.
"""

from __future__ import annotations

import functools
import shutil
import subprocess
import tempfile
from pathlib import Path

import soundfile as sf

from emodiffusion.data.synth.festival import Spoken, engine_output, segments_to_phones

INSTALL_HINT = "apt-get install flite"
# Each voice's own F0 mean and standard deviation (Hz), scaled by the emotion; its rate in Hz.
VOICE_F0 = {"slt": (170.0, 20.0), "kal16": (105.0, 14.0), "awb": (115.0, 15.0), "rms": (100.0, 15.0)}
SAMPLE_RATE = 16000
TIMEOUT_S = 60


class FliteError(RuntimeError):
    pass


def executable() -> str | None:
    return shutil.which("flite")


@functools.lru_cache(maxsize=1)
def installed_voices() -> tuple[str, ...]:
    """Voices ``flite -lv`` lists; () when flite is not installed."""
    exe = executable()
    if exe is None:
        return ()
    out = engine_output([exe, "-lv"])
    return tuple(out.split(":", 1)[-1].split()) if "Voices available" in out else ()


def parse_psdur(stdout: str, where: str) -> list[tuple[str, float]]:
    """``pau:0.220 dh:0.254 ...`` -> [(name, end s), ...]."""
    segs = []
    for token in stdout.split():
        name, sep, end = token.rpartition(":")
        try:
            segs.append((name, float(end)))
        except ValueError:
            raise FliteError(f"{where}: unexpected -psdur token {token!r}") from None
        if not sep or not name:
            raise FliteError(f"{where}: unexpected -psdur token {token!r}")
    if not segs:
        raise FliteError(f"{where}: flite printed no segments")
    return segs


def synthesize(text: str, voice: str, *, stretch: float = 1.0, semitones: float = 0.0,
               range_scale: float = 1.0) -> Spoken:
    """Speak ``text`` with flite's ``voice``; ``stretch`` > 1 is slower."""
    exe = executable()
    if exe is None:
        raise FliteError(f"flite is not installed ({INSTALL_HINT})")
    if voice not in VOICE_F0:
        raise FliteError(f"flite voice {voice!r} has no prosody settings; known: {', '.join(VOICE_F0)}")
    if not text.strip():
        raise FliteError("cannot synthesise empty text")
    mean, std = VOICE_F0[voice]
    where = f"flite voice {voice} on {text[:40]!r}"
    with tempfile.TemporaryDirectory(prefix="emod-flite-") as tmp:
        wav = Path(tmp) / "out.wav"
        cmd = [exe, "-voice", voice, "-psdur",
               "--setf", f"duration_stretch={stretch:.4f}",
               "--setf", f"int_f0_target_mean={mean * 2 ** (semitones / 12):.2f}",
               "--setf", f"int_f0_target_stddev={std * range_scale:.2f}",
               "-t", text, "-o", str(wav)]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT_S, check=False)
        if res.returncode != 0 or not wav.exists():
            raise FliteError(f"{where}: flite failed (rc {res.returncode}): {res.stderr[-300:]}")
        samples, sr = sf.read(wav, dtype="float32")
    if sr != SAMPLE_RATE or samples.ndim != 1:
        raise FliteError(f"{where}: expected {SAMPLE_RATE} Hz mono, got {sr} Hz with shape {samples.shape}")
    phones = segments_to_phones(parse_psdur(res.stdout, where), len(samples), sr, where, error=FliteError)
    return Spoken(samples, sr, phones)
