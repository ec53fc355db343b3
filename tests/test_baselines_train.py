"""Baselines trained by the project's Trainer on a corpus, then run through evaluate()."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from emodiffusion.data.corpus import Corpus
from emodiffusion.evaluate import evaluate, format_markdown
from emodiffusion.fileio import OutputExistsError
from emodiffusion.evaluate import BaselinePredictor
from emodiffusion.models.baselines.registry import load_baseline
from emodiffusion.train.baselines import baseline_config, main, train_baseline
from emodiffusion.models.config import ConfigError
from emodiffusion.train.config import load_run_config
from tests.test_baselines import TINY, tiny_model

REPO = Path(__file__).resolve().parents[1]
TINY_RUN = REPO / "configs" / "tiny-test.json"


def tiny_run(corpus: Path, out: Path, *extra: str):
    return load_run_config(TINY_RUN, [f"data.corpus={corpus}", f"train.out_dir={out}", "train.vae.max_steps=2",
                                      "train.denoiser.max_steps=2", *extra])


@pytest.mark.parametrize("name", ["faceformer", "codetalker"])
def test_train_with_the_project_trainer_then_evaluate(name, tiny_corpus, tmp_path):
    run = tiny_run(tiny_corpus, tmp_path / "run")
    cfg = baseline_config(name, run, TINY[name])
    assert cfg.audio == run.model.audio  # the same audio front end as EmoDiffusion's run
    path = train_baseline(name, run, cfg)
    out = tmp_path / "run" / "baselines" / name
    assert path == out / "model.safetensors"
    for stage in ("vq", "predictor") if name == "codetalker" else ("main",):
        log = (out / stage / "log.csv").read_text().splitlines()
        assert log[0].startswith("step,epoch,lr") and len(log) >= 3, stage
    model = load_baseline(path)
    predictor = BaselinePredictor(model)
    result = evaluate(predictor, Corpus(tiny_corpus), "test")
    assert result["predictor"] == name and result["clips"] >= 1
    assert np.isfinite(result["summary"]["FBE"]["mean"])
    assert name in format_markdown([result])
    with pytest.raises(OutputExistsError, match="--resume"):
        train_baseline(name, run, cfg)


def test_resume_continues_and_stops_early(tiny_corpus, tmp_path):
    run = tiny_run(tiny_corpus, tmp_path / "run", "train.denoiser.max_steps=3")
    cfg = baseline_config("mdm", run, TINY["mdm"])
    assert train_baseline("mdm", run, cfg, stop_after=1) is None
    assert not (tmp_path / "run" / "baselines" / "mdm" / "model.json").exists()
    path = train_baseline("mdm", run, cfg, resume=True)
    log = (tmp_path / "run" / "baselines" / "mdm" / "main" / "log.csv").read_text().splitlines()
    steps = [int(row.split(",")[0]) for row in log[1:]]
    assert max(steps) == 3 and path.exists()


def test_command_line_and_its_errors(tiny_corpus, tmp_path):
    bl = tmp_path / "facediffuser.json"
    bl.write_text(json.dumps({"comment": "tiny", **TINY["facediffuser"]}))
    args = ["facediffuser", "--run-config", str(TINY_RUN), "--baseline-config", str(bl),
            f"data.corpus={tiny_corpus}", f"train.out_dir={tmp_path / 'run'}", "train.denoiser.max_steps=1"]
    main(args)
    model = load_baseline(tmp_path / "run" / "baselines" / "facediffuser" / "model")
    assert model.cfg.d_model == TINY["facediffuser"]["d_model"]
    bl.write_text(json.dumps({"gru_layer": 2}))
    with pytest.raises(ConfigError, match="gru_layer"):
        main(args + ["--force"])
    with pytest.raises(ConfigError, match="no such"):
        main(["faceformer", "--baseline-config", str(tmp_path / "missing.json")])


@pytest.mark.parametrize("name", ["faceformer", "mdm"])
def test_predictor_whole_clip_and_windows(name):
    model = tiny_model(name)
    audio = (0.1 * np.random.default_rng(0).standard_normal(64 * 640 - 300)).astype(np.float32)  # ends early
    whole = BaselinePredictor(model).predict(audio, 64, seed=1)
    assert whole.shape == (64, 51) and whole.dtype == np.float32 and np.isfinite(whole).all()
    np.testing.assert_array_equal(whole, BaselinePredictor(model).predict(audio, 64, seed=1))
    windowed = BaselinePredictor(model, window=30, overlap=10, name="w").predict(audio, 64, seed=1)
    assert windowed.shape == (64, 51) and np.isfinite(windowed).all()
    if name == "faceformer":  # the first window's frames before any overlap come from one pass
        np.testing.assert_allclose(windowed[:20], BaselinePredictor(model).predict(audio[:30 * 640], 30)[:20],
                                   rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="overlap"):
        BaselinePredictor(model, window=10, overlap=10)
    with pytest.raises(ValueError, match="mono"):
        BaselinePredictor(model).predict(np.zeros((640, 2), np.float32), 1)
    assert torch.is_tensor(next(model.parameters()))


@pytest.fixture(scope="module")
def tiny_wav2vec2(tmp_path_factory):
    """A random tiny Wav2Vec2 in a temporary folder (the encoder only reads local folders)."""
    transformers = pytest.importorskip("transformers")
    mp = pytest.MonkeyPatch()
    mp.setenv("HF_HUB_OFFLINE", "1")
    mp.setenv("TRANSFORMERS_OFFLINE", "1")
    folder = tmp_path_factory.mktemp("w2v")
    torch.manual_seed(0)
    conf = transformers.Wav2Vec2Config(hidden_size=32, num_hidden_layers=1, num_attention_heads=2, intermediate_size=64,
                                       conv_dim=(16,) * 7, num_conv_pos_embeddings=16, num_conv_pos_embedding_groups=2)
    transformers.Wav2Vec2Model(conf).save_pretrained(str(folder))
    (folder / "preprocessor_config.json").write_text(json.dumps({"do_normalize": True, "sampling_rate": 16000}))
    yield folder
    mp.undo()


def test_wav2vec2_front_end_uses_the_feature_cache(tiny_corpus, tmp_path, tiny_wav2vec2):
    run = tiny_run(tiny_corpus, tmp_path / "run", "model.audio.kind=wav2vec2", f"model.audio.model_dir={tiny_wav2vec2}",
                   "train.augment.enabled=false")
    cfg = baseline_config("faceformer", run, {**TINY["faceformer"], "autoregressive": False})
    assert cfg.audio.kind == "wav2vec2"
    path = train_baseline("faceformer", run, cfg)
    cached = list((tmp_path / "run" / "feature-cache").rglob("*.npy"))
    assert len(cached) >= 4  # the training clips' frozen features, computed once
    model = load_baseline(path)
    assert model.audio_encoder.frozen_dim == 32
    pred = BaselinePredictor(model).predict(np.zeros(640 * 9, np.float32), 9)
    assert pred.shape == (9, 51) and np.isfinite(pred).all()


def test_evaluate_command_on_a_saved_baseline(tiny_corpus, tmp_path):
    from typer.testing import CliRunner

    from emodiffusion.cli import app

    run = tiny_run(tiny_corpus, tmp_path / "run")
    train_baseline("faceformer", run, baseline_config("faceformer", run, TINY["faceformer"]))
    stem = tmp_path / "run" / "baselines" / "faceformer" / "model"
    out = tmp_path / "eval"
    r = CliRunner().invoke(app, ["evaluate", "--corpus", str(tiny_corpus), "--baseline", str(stem), "--seeds", "1",
                                 "--window", "20", "--output", str(out)])
    assert r.exit_code == 0, r.output
    assert json.loads(out.with_suffix(".json").read_text())["predictor"] == "faceformer"
    r = CliRunner().invoke(app, ["evaluate", "--corpus", str(tiny_corpus), "--baseline", str(tmp_path / "nope"), "--output", str(out) + "2"])
    assert r.exit_code != 0 and "nope.json: not found" in r.output
