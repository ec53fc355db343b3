"""The inference path stays short: the package modules whose code runs between reading the audio
and returning the animation (one call of the shipped pipeline on a short file), counted with a
profiler hook. Not counted: reading the file (audio/loading.py, where the path starts), the command
line (cli/) and the file writers (export/), which run outside the call. Ten: the six of the model's
path plus windows.py and silence.py, split out of pipeline.py, audio/features.py, split out of
models/audio_encoder.py, and models/denoiser.py, split out of models/emodiffusion.py, when each
neared 400 lines (one job per file)."""

import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

import emodiffusion
from emodiffusion.pipeline import DEFAULT_CHECKPOINT, EmoDiffusionPipeline

PACKAGE = Path(emodiffusion.__file__).resolve().parent
NOT_COUNTED = ("audio/loading.py",)
MAX_MODULES = 10


def modules_run(fn) -> list[str]:
    """Package files (relative to the package) whose functions were called while ``fn()`` ran, in order."""
    seen: dict[str, None] = {}

    def hook(frame, event, arg):
        if event == "call":
            path = Path(frame.f_code.co_filename)
            if path.is_relative_to(PACKAGE):
                seen.setdefault(path.relative_to(PACKAGE).as_posix(), None)

    sys.setprofile(hook)
    try:
        fn()
    finally:
        sys.setprofile(None)
    return list(seen)


def counted(modules: list[str]) -> list[str]:
    return [m for m in modules if m not in NOT_COUNTED and not m.startswith(("cli/", "export/"))]


def test_module_counter_sees_what_runs():
    from emodiffusion import metrics

    ran = modules_run(lambda: metrics.jitter([np.zeros((4, 51))]))
    assert ran == ["metrics.py"]


#: The emotion reader runs beside that path: it reads the voice's emotion into Animation.emotion
#: (reported; it steers the face only with emotion="auto" or a blend). Its own modules:
READER = {"models/emotion_reader.py", "audio/prosody.py", "audio/prosody_features.py", "audio/pitch.py", "animation.py"}


def _speech(tmp_path):
    t = np.arange(24000) / 16000
    wav = tmp_path / "speech.wav"
    sf.write(wav, (0.3 * np.sin(2 * np.pi * 180 * t) * (np.sin(2 * np.pi * 2 * t) > 0)).astype(np.float32), 16000)
    return wav


@pytest.mark.skipif(not (DEFAULT_CHECKPOINT / "emodiffusion.safetensors").exists(), reason="no shipped checkpoint")
def test_the_shipped_pipeline_runs_in_at_most_ten_modules(tmp_path):
    pipe = EmoDiffusionPipeline.from_pretrained(DEFAULT_CHECKPOINT)
    ran = modules_run(lambda: pipe(_speech(tmp_path), steps=2, read_emotion=False))
    assert ran[0] == "pipeline.py" and "audio/loading.py" in ran
    path = counted(ran)
    assert len(path) <= MAX_MODULES, f"{len(path)} modules on the inference path: {path}"


@pytest.mark.skipif(not (DEFAULT_CHECKPOINT / "emodiffusion.safetensors").exists(), reason="no shipped checkpoint")
def test_reading_the_emotion_adds_only_the_readers_modules(tmp_path):
    pipe = EmoDiffusionPipeline.from_pretrained(DEFAULT_CHECKPOINT)
    assert pipe.reader is not None
    wav = _speech(tmp_path)
    plain = set(counted(modules_run(lambda: pipe(wav, steps=2, read_emotion=False))))
    read = set(counted(modules_run(lambda: pipe(wav, steps=2))))
    assert plain <= read and read - plain <= READER, f"the reader ran {sorted(read - plain)}"


@pytest.mark.skipif(not (DEFAULT_CHECKPOINT / "emodiffusion.safetensors").exists(), reason="no shipped checkpoint")
def test_the_inference_path_loads_no_gpl_library(tmp_path):
    """The shipped pipeline on a WAV, emotion read as animate reads it, imports neither Praat
    (praat-parselmouth, GPL-3; the optional extra for old readers) nor eSpeak NG (GPL-3; the
    synthetic corpus only), nor PyAV (its wheels' FFmpeg bundles GPL encoders): docs/model.md."""
    import subprocess

    wav = _speech(tmp_path)
    code = ("import sys\nfrom emodiffusion.pipeline import DEFAULT_CHECKPOINT, EmoDiffusionPipeline\n"
            f"anim = EmoDiffusionPipeline.from_pretrained(DEFAULT_CHECKPOINT)({str(wav)!r}, steps=2)\n"
            "assert anim.emotion is not None\n"
            "print(sorted(m for m in ('parselmouth', 'espeakng_loader', 'av') if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
