"""--emotion auto / NAME / NAME:WEIGHT: parsing, refusals, the soft condition, the pipeline and the files."""

import copy
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from emodiffusion.animation import EmotionTrack
from emodiffusion.emotion_steering import EmotionOptionError, condition, parse_emotion
from emodiffusion.emotions import EMOTIONS
from emodiffusion.models.config import ModelConfig
from emodiffusion.models.denoiser import EmotionEmbedding
from emodiffusion.models.emotion_reader import EmotionReader
from emodiffusion.models.emodiffusion import EmoDiffusion
from emodiffusion.pipeline import EmoDiffusionPipeline, PipelineSettings
from tests.test_emotion_reader import voice

TINY = json.loads((Path(__file__).resolve().parents[1] / "configs" / "tiny-test.json").read_text())["model"]


@pytest.fixture(scope="module")
def pipe():
    torch.manual_seed(0)
    cfg = copy.deepcopy(TINY)
    cfg.setdefault("denoiser", {})["emotion_conditioning"] = True
    model = EmoDiffusion(ModelConfig.from_json(cfg).validate())
    with torch.no_grad():  # an untrained embedding is near zero: make the emotions differ
        model.denoisers["upper"].emotion.labels.weight.normal_(0, 1.0)
    return EmoDiffusionPipeline(model, PipelineSettings(window_frames=25, overlap_frames=5, steps=3),
                                reader=EmotionReader())


def test_parse_accepts_the_documented_forms():
    assert parse_emotion(None).mode == "auto" and parse_emotion("AUTO").mode == "auto"
    assert parse_emotion("none").mode == "none"
    r = parse_emotion("Fearful", 0.4)
    assert (r.mode, r.emotion, r.intensity) == ("given", "scared", 0.4)
    r = parse_emotion("angry:0.6")
    assert (r.mode, r.emotion, r.weight) == ("blend", "angry", 0.6)


@pytest.mark.parametrize("value, intensity, match", [
    ("furious", None, "--emotion: unknown emotion 'furious'"),
    ("angry:1.5", None, "--emotion: malformed blend"),
    ("angry:", None, "--emotion: malformed blend"),
    ("angry:x", None, "--emotion: malformed blend"),
    ("sad", 1.2, "--intensity must be a number in 0..1"),
    ("sad", -0.1, "--intensity must be a number in 0..1"),
    ("auto", 0.5, "--intensity needs --emotion NAME"),
])
def test_bad_values_are_refused_naming_the_option(value, intensity, match):
    with pytest.raises(EmotionOptionError, match=match):
        parse_emotion(value, intensity)


def test_a_blend_mixes_the_given_emotion_with_the_read_one():
    p = np.full((2, 9), 1 / 9)
    track = EmotionTrack(np.array([0.0, 2.0], np.float32), p.astype(np.float32), np.array([0.2, 0.2], np.float32))
    w, inten = condition(parse_emotion("angry:0.6", 0.7), track, np.array([1.0]))
    expect = 0.4 / 9 * np.ones(9)
    expect[EMOTIONS.index("angry")] += 0.6
    assert w[0] == pytest.approx(expect) and inten[0] == pytest.approx(0.6 * 0.7 + 0.4 * 0.2)
    with pytest.raises(EmotionOptionError, match="needs an emotion reader"):
        condition(parse_emotion("auto"), None, np.array([1.0]))


def test_soft_weights_interpolate_the_label_embeddings():
    torch.manual_seed(0)
    emb = EmotionEmbedding(8)
    hard = emb(torch.tensor([EMOTIONS.index("sad")]), torch.tensor([0.5]))
    onehot = torch.zeros(1, 9)
    onehot[0, EMOTIONS.index("sad")] = 1.0
    assert torch.equal(emb(onehot, torch.tensor([0.5])), hard)
    mix = torch.zeros(1, 9)
    mix[0, [1, 5]] = torch.tensor([0.3, 0.7])
    want = 0.3 * emb.labels.weight[1] + 0.7 * emb.labels.weight[5] + emb.intensity(torch.tensor([[0.5]]))
    assert torch.allclose(emb(mix, torch.tensor([0.5]))[0, 0], want[0], atol=1e-6)
    with pytest.raises(ValueError, match="sum to 1"):
        emb(torch.full((1, 9), 0.5), None)


def test_pipeline_override_blend_and_auto(pipe):
    a = voice(200.0, seconds=2.5)
    kw = dict(seed=1, temperature=0.0)
    auto = pipe(a, 16000, emotion="auto", **kw)
    assert auto.emotion is not None and auto.emotion.probabilities.shape[1] == 9
    sad = pipe(a, 16000, emotion="sad", **kw).values
    assert np.array_equal(pipe(a, 16000, emotion="sad:1", **kw).values, sad)       # all given
    assert np.array_equal(pipe(a, 16000, emotion="sad:0", **kw).values, auto.values)  # all read
    half = pipe(a, 16000, emotion="sad:0.5", **kw).values
    assert not np.array_equal(half, sad) and not np.array_equal(half, auto.values)
    assert not np.array_equal(pipe(a, 16000, emotion="happy", **kw).values, sad)
    assert not np.array_equal(pipe(a, 16000, emotion="sad", intensity=0.0, **kw).values, sad)
    audio_only = pipe(a, 16000, **kw)
    assert audio_only.emotion is not None  # read and reported even when not steering
    assert not np.array_equal(audio_only.values, sad)


def test_the_emotion_track_survives_json_and_npz(pipe, tmp_path):
    from emodiffusion.export.files import ExportError, export_animation
    from emodiffusion.export.readers import read_animation

    anim = pipe(voice(200.0, seconds=2.5), 16000, emotion="auto", seed=0)
    for fmt, name in (("arkit-json", "a.json"), ("npz", "a.npz")):
        export_animation(anim.values, anim.fps, tmp_path / name, fmt, emotion=anim.emotion)
        back = read_animation(tmp_path / name).emotion
        assert back is not None and np.allclose(back.probabilities, anim.emotion.probabilities, atol=1e-4)
        assert np.allclose(back.times, anim.emotion.times) and np.allclose(back.intensity, anim.emotion.intensity, atol=1e-4)
    res = export_animation(anim.values, anim.fps, tmp_path / "a.npy", "npy", emotion=anim.emotion)
    assert any("emotion track not stored" in n for n in res.notes)
    doc = json.loads((tmp_path / "a.json").read_text())
    doc["emotion"]["names"][0] = "bored"
    (tmp_path / "b.json").write_text(json.dumps(doc))
    with pytest.raises(ExportError, match="b.json: emotion: names must be the nine emotions"):
        read_animation(tmp_path / "b.json")


@pytest.mark.parametrize("args, match", [
    (["--emotion", "furious"], "unknown emotion"),
    (["--emotion", "sad:2"], "malformed blend"),
    (["--emotion", "sad", "--intensity", "3"], "--intensity must be"),
])
def test_cli_refuses_bad_emotion_values(tmp_path, args, match):
    from emodiffusion.cli import app

    r = CliRunner().invoke(app, ["animate", str(tmp_path / "x.wav"), "-o", str(tmp_path / "o.json")] + args)
    assert r.exit_code == 2, r.output
    assert match in " ".join(r.output.split())
