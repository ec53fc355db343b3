"""A ctypes driver for the eSpeak NG library that ``espeakng-loader`` ships (no apt step).

It returns the synthesised samples together with the phoneme, word and sentence events and
their sample positions, which the performer needs to place visemes.

Facts this relies on (measured, see /work/shared/docs/toolchain.md): synchronous output at
22050 Hz; ``espeak_EVENT`` is 40 bytes with the event's union at offset 32; the final END
event's sample index equals the number of samples delivered. The library keeps state between
calls, so two identical calls in one process may differ by a few samples: reproducible corpora
come from a fresh process that makes a fixed sequence of calls (see ``generate.py``).
"""

from __future__ import annotations

import ctypes
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# espeak_AUDIO_OUTPUT, options, flags and event types of speak_lib.h.
_AUDIO_OUTPUT_SYNCHRONOUS = 2
_INITIALIZE_PHONEME_EVENTS = 0x0001
_INITIALIZE_PHONEME_IPA = 0x0002
_CHARS_UTF8 = 1
_SSML = 0x10
_ENDPAUSE = 0x1000
_POS_CHARACTER = 1

EVENT_NAMES = {1: "word", 2: "sentence", 3: "mark", 4: "play", 5: "end", 6: "msg_terminated",
               7: "phoneme", 8: "samplerate"}

# espeak_PARAMETER ids.
PARAMETERS = {"rate": 1, "volume": 2, "pitch": 3, "range": 4, "wordgap": 7}
# Documented ranges (rate in words per minute; the others 0..100 except volume 0..200).
PARAMETER_RANGES = {"rate": (80, 450), "volume": (0, 200), "pitch": (0, 100), "range": (0, 100),
                    "wordgap": (0, 100)}


class EspeakError(RuntimeError):
    pass


class _EventId(ctypes.Union):
    _fields_ = [("number", ctypes.c_int), ("name", ctypes.c_char_p), ("string", ctypes.c_char * 8)]


class _Event(ctypes.Structure):
    _fields_ = [
        ("type", ctypes.c_int),
        ("unique_identifier", ctypes.c_uint),
        ("text_position", ctypes.c_int),
        ("length", ctypes.c_int),
        ("audio_position", ctypes.c_int),
        ("sample", ctypes.c_int),
        ("user_data", ctypes.c_void_p),
        ("id", _EventId),
    ]


assert ctypes.sizeof(_Event) == 40, "espeak_EVENT layout changed"

_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int, ctypes.POINTER(_Event))


@dataclass(frozen=True)
class Event:
    """One eSpeak event. ``sample`` counts from the start of the synthesis call."""

    kind: str            # phoneme, word, sentence, end, ...
    sample: int
    text_position: int   # 1-based character position in the text (word / sentence events)
    length: int          # characters of the word (word events)
    name: str = ""       # IPA phoneme name (phoneme events); "" is a pause


@dataclass
class Synthesis:
    samples: np.ndarray  # int16 mono
    sample_rate: int
    events: list[Event]

    @property
    def phonemes(self) -> list[Event]:
        return [e for e in self.events if e.kind == "phoneme"]

    @property
    def duration(self) -> float:
        return len(self.samples) / self.sample_rate


def library_paths() -> tuple[Path, Path]:
    """(shared library, folder that contains espeak-ng-data) from the espeakng-loader package."""
    try:
        import espeakng_loader
    except ImportError as exc:
        raise EspeakError("eSpeak NG is not installed: the synthetic corpus and the demo speak with it "
                          "(pip install 'emodiffusion[synth]', which make demo and make test do)") from exc
    lib = Path(espeakng_loader.get_library_path())
    data = Path(espeakng_loader.get_data_path())
    if not lib.exists():
        raise EspeakError(f"{lib}: eSpeak NG library missing from the espeakng-loader package")
    return lib, data.parent


class EspeakEngine:
    """The process-wide eSpeak NG instance (the C library has one global state).

    Use ``EspeakEngine.get()``; calls are serialised with a lock.
    """

    _instance: "EspeakEngine | None" = None
    _lock = threading.Lock()

    def __init__(self):
        lib_path, data_parent = library_paths()
        self._lib = ctypes.CDLL(str(lib_path))
        self._lib.espeak_Initialize.restype = ctypes.c_int
        self._lib.espeak_Initialize.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_char_p, ctypes.c_int]
        self._lib.espeak_SetVoiceByName.argtypes = [ctypes.c_char_p]
        self._lib.espeak_SetVoiceByName.restype = ctypes.c_int
        self._lib.espeak_SetParameter.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int]
        self._lib.espeak_SetParameter.restype = ctypes.c_int
        self._lib.espeak_Synth.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_uint, ctypes.c_int,
                                           ctypes.c_uint, ctypes.c_uint, ctypes.c_void_p, ctypes.c_void_p]
        self._lib.espeak_Synth.restype = ctypes.c_int
        self._lib.espeak_SetSynthCallback.argtypes = [_CALLBACK]
        self._lib.espeak_ng_SetRandSeed.argtypes = [ctypes.c_long]
        self._lib.espeak_ng_SetRandSeed.restype = None
        rate = self._lib.espeak_Initialize(_AUDIO_OUTPUT_SYNCHRONOUS, 0, str(data_parent).encode(),
                                           _INITIALIZE_PHONEME_EVENTS | _INITIALIZE_PHONEME_IPA)
        if rate <= 0:
            raise EspeakError(f"espeak_Initialize failed (returned {rate}) with data in {data_parent}")
        self.sample_rate = int(rate)
        self._chunks: list[np.ndarray] = []
        self._events: list[Event] = []
        self._callback = _CALLBACK(self._on_audio)  # keep a reference: the C side holds the pointer
        self._lib.espeak_SetSynthCallback(self._callback)
        self._voice: str | None = None

    @classmethod
    def get(cls) -> "EspeakEngine":
        with cls._lock:
            if cls._instance is None:
                cls._instance = cls()
            return cls._instance

    def _on_audio(self, wav, numsamples, events) -> int:
        if numsamples > 0 and wav:
            self._chunks.append(np.ctypeslib.as_array(wav, shape=(numsamples,)).copy())
        i = 0
        while events[i].type != 0:
            ev = events[i]
            kind = EVENT_NAMES.get(ev.type, f"type{ev.type}")
            name = ""
            if ev.type == 7:
                name = bytes(ev.id.string).split(b"\0", 1)[0].decode("utf-8", errors="replace")
            self._events.append(Event(kind, int(ev.sample), int(ev.text_position), int(ev.length), name))
            i += 1
        return 0

    def set_voice(self, name: str) -> None:
        if self._lib.espeak_SetVoiceByName(name.encode()) != 0:
            raise EspeakError(f"eSpeak NG has no voice {name!r} (try e.g. en, en+f3, cmn, es, de)")
        self._voice = name

    def set_parameter(self, name: str, value: int) -> None:
        if name not in PARAMETERS:
            raise EspeakError(f"unknown eSpeak parameter {name!r}; known: {', '.join(PARAMETERS)}")
        lo, hi = PARAMETER_RANGES[name]
        if not lo <= value <= hi:
            raise EspeakError(f"eSpeak parameter {name}={value} is outside {lo}..{hi}")
        if self._lib.espeak_SetParameter(PARAMETERS[name], int(value), 0) != 0:
            raise EspeakError(f"espeak_SetParameter({name}, {value}) failed")

    def synthesize(self, text: str, *, voice: str | None = None, ssml: bool = False, seed: int = 0,
                   **parameters: int) -> Synthesis:
        """Speak ``text`` (UTF-8; SSML markup if ``ssml``) with the voice and parameters given.

        Parameters not given keep their previous values (eSpeak keeps them across calls).
        ``seed`` seeds eSpeak's noise generator (breathy voices) for this call.
        """
        if not text.strip():
            raise EspeakError("cannot synthesise empty text")
        with self._lock:
            if voice is not None:
                self.set_voice(voice)
            for key, value in parameters.items():
                self.set_parameter(key, value)
            self._lib.espeak_ng_SetRandSeed(int(seed) & 0x7FFFFFFF)
            self._chunks, self._events = [], []
            data = text.encode("utf-8") + b"\0"
            flags = _CHARS_UTF8 | (_SSML if ssml else 0)
            err = self._lib.espeak_Synth(data, len(data), 0, _POS_CHARACTER, 0, flags, None, None)
            if err != 0:
                raise EspeakError(f"espeak_Synth failed with error {err} for text {text[:60]!r}")
            samples = np.concatenate(self._chunks) if self._chunks else np.zeros(0, np.int16)
            events = self._events
            self._chunks, self._events = [], []
        ends = [e.sample for e in events if e.kind == "end"]
        # Voices with an echo (variants m2, f2-f5) add its tail after the final END event.
        if not ends or ends[-1] > len(samples) or len(samples) - ends[-1] > self.sample_rate // 5:
            raise EspeakError(f"eSpeak events inconsistent: END at {ends[-1:]} but {len(samples)} samples")
        return Synthesis(samples.astype(np.int16, copy=False), self.sample_rate, events)


def synthesize(text: str, **kwargs) -> Synthesis:
    """``EspeakEngine.get().synthesize(...)``."""
    return EspeakEngine.get().synthesize(text, **kwargs)
