"""The shipped checkpoint on real speech: the central animation still blinks; the clamping note is rare."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from emodiffusion.blendshapes import MODEL_51


def _blinks_per_minute(values: np.ndarray, fps: float) -> float:
    eyes = values[:, [MODEL_51.index("eyeBlinkLeft"), MODEL_51.index("eyeBlinkRight")]].mean(axis=1)
    closings = int(np.sum((eyes[1:] >= 0.5) & (eyes[:-1] < 0.5)))
    return closings / (len(values) / fps / 60)


@pytest.fixture(scope="module")
def jfk(shared_dir):
    return shared_dir / "data/real/speech/misc/jfk.flac"


@pytest.fixture(scope="module")
def pipe():
    from emodiffusion.pipeline import DEFAULT_CHECKPOINT
    from emodiffusion.pipeline import EmoDiffusionPipeline

    return EmoDiffusionPipeline.from_pretrained(DEFAULT_CHECKPOINT)


def test_temperature_zero_still_blinks_at_a_natural_rate(pipe, jfk):
    central = pipe(jfk, seed=0, temperature=0.0, steps=20)
    assert _blinks_per_minute(central.values, central.fps) < 1      # the mean face averages blinks away
    kept = pipe(jfk, seed=0, temperature=0.0, steps=20, sampled_blinks=True)
    assert 5 <= _blinks_per_minute(kept.values, kept.fps) <= 40      # people blink 10-20 times a minute
    mouth = [MODEL_51.index("jawOpen")]
    np.testing.assert_array_equal(kept.values[:, mouth], central.values[:, mouth])   # only the eyelids change


def test_animate_on_real_speech_prints_no_clamping_note(jfk, tmp_path):
    from emodiffusion.cli import app

    r = CliRunner().invoke(app, ["animate", str(jfk), "-o", str(tmp_path / "j.json"), "--steps", "20"])
    assert r.exit_code == 0, r.output
    assert "clamped" not in r.output and "note" not in r.output, r.output


def test_the_phones_pipeline_animates_by_name(pipe, jfk, tmp_path):
    pytest.importorskip("pocketsphinx", reason="the phones pipeline needs pocketsphinx (pip install 'emodiffusion[lipsync]')")
    from emodiffusion.cli import app
    from emodiffusion.pipeline import EmoDiffusionPipeline

    out = tmp_path / "j.npz"
    r = CliRunner().invoke(app, ["animate", str(jfk), "-o", str(out), "--checkpoint", "phones", "--temperature", "0"])
    assert r.exit_code == 0, r.output
    with np.load(out) as f:
        values = f["values"]
    phones = EmoDiffusionPipeline.from_pretrained("phones")
    assert phones.model.cfg.audio.phones
    np.testing.assert_array_equal(values, phones(jfk, seed=0, temperature=0.0, sampled_blinks=True).values)  # as animate
    jaw = MODEL_51.index("jawOpen")
    assert np.abs(values[:, jaw] - pipe(jfk, seed=0, temperature=0.0).values[:, jaw]).max() > 0.05  # another model
