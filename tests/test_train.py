import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from emodiffusion.checkpoint import load_tensors
from emodiffusion.data.corpus import CorpusWriter
from emodiffusion.emotions import EMOTIONS
from emodiffusion.fileio import OutputExistsError
from emodiffusion.models.config import ConfigError
from emodiffusion.checkpoint import read_sidecar
from emodiffusion.models.emodiffusion import load_emodiffusion
from emodiffusion.train import run_training
from emodiffusion.train.config import load_run_config

REPO = Path(__file__).resolve().parents[1]
TINY = REPO / "configs" / "tiny-test.json"


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("corpus")
    rng = np.random.default_rng(0)
    with CorpusWriter(root, name="tiny") as w:
        for i in range(12):
            frames = int(rng.integers(15, 30))
            w.add(f"c{i:03d}", rng.normal(0, 0.1, frames * 640).clip(-1, 1).astype(np.float32),
                  rng.random((frames, 51)).astype(np.float32), split="val" if i % 5 == 4 else "train",
                  emotion=EMOTIONS[i % 9] if i % 3 else None, intensity=1.0)
    return root


def overrides(corpus, out):
    return [f"data.corpus={corpus}", f"train.out_dir={out}"]


def test_all_stages_train_and_export(corpus, tmp_path):
    out = tmp_path / "run"
    assert run_training("all", TINY, overrides(corpus, out))
    for name in ("vae/model", "adapter/model", "emodiffusion"):
        assert (out / f"{name}.safetensors").exists() and (out / f"{name}.json").exists()
    log = (out / "vae" / "log.csv").read_text().splitlines()
    assert log[0].startswith("step,epoch,lr") and "upper/rec" in log[0] and len(log) > 3
    assert "val/total" in (out / "denoiser" / "log.csv").read_text().splitlines()[0]
    model = load_emodiffusion(out / "emodiffusion")
    bs, mask = model.generate(torch.randn(1, 640 * 12) * 0.1, generator=torch.Generator().manual_seed(0))
    assert bs.shape == (1, 12, 51) and torch.isfinite(bs).all()
    # the training window is saved with the model, so packaging it needs no --window
    assert read_sidecar(out / "emodiffusion")["extra"]["window_frames"] == 20  # tiny-test's data.max_frames
    # a second run into the same folder is refused without --resume / --force
    with pytest.raises(OutputExistsError, match="--resume"):
        run_training("vae", TINY, overrides(corpus, out))


def test_interrupted_and_resumed_equals_uninterrupted(corpus, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert run_training("all", TINY, overrides(corpus, a))
    calls = 0
    while not run_training("all", TINY, overrides(corpus, b), resume=True, stop_after=2):
        calls += 1
        assert calls < 20
    assert calls >= 3  # it really was interrupted in every stage
    for name in ("vae/model", "adapter/model", "emodiffusion", "denoiser/last"):
        ta, _ = load_tensors(a / name)
        tb, _ = load_tensors(b / name)
        assert ta.keys() == tb.keys()
        for k in ta:
            assert torch.equal(ta[k], tb[k]), f"{name}: {k} differs"
    # the resumed run's log has the same rows (step, epoch, losses; wall-clock seconds differ)
    import csv
    def rows(path):
        with open(path) as f:
            return [{k: v for k, v in r.items() if k != "seconds"} for r in csv.DictReader(f)]
    assert rows(a / "denoiser" / "log.csv") == rows(b / "denoiser" / "log.csv")


def test_config_overrides_and_errors(corpus):
    run = load_run_config(TINY, ["train.vae.epochs=7", "model.denoiser.fusion=cross", f"data.corpus={corpus}"])
    assert run.train.vae.epochs == 7 and run.model.denoiser.fusion == "cross"
    with pytest.raises(ConfigError, match="unknown key 'train.vae.epoch'"):
        load_run_config(TINY, ["train.vae.epoch=7"])
    with pytest.raises(ConfigError, match="fusion"):
        load_run_config(TINY, ["model.denoiser.fusion=sideways"])
    with pytest.raises(ConfigError, match="no such config"):
        load_run_config("nope.json")
    # a value of the wrong type names the key and the type expected (not a bare TypeError)
    with pytest.raises(ConfigError, match=r"train\.vae\.lr: expected a number, got 'abc'"):
        load_run_config(TINY, ["train.vae.lr=abc"])
    with pytest.raises(ConfigError, match=r"train\.vae\.epochs: expected an integer, got 2\.5"):
        load_run_config(TINY, ["train.vae.epochs=2.5"])
    with pytest.raises(ConfigError, match=r"model\.denoiser\.emotion_conditioning: expected true or false"):
        load_run_config(TINY, ["model.denoiser.emotion_conditioning=3"])
    for preset in ("cpu-small.json", "paper.json"):
        cfg = load_run_config(REPO / "configs" / preset)
        assert cfg.model.vae.vae.latent_tokens == 1
    paper = load_run_config(REPO / "configs" / "paper.json")
    t = paper.model.vae.vae.transformer
    assert (t.layers, t.heads, paper.model.vae.vae.latent_dim) == (9, 4, 256)
    assert (paper.train.vae.epochs, paper.train.denoiser.epochs, paper.train.vae.batch_size) == (1000, 2000, 32)
    assert paper.train.denoiser.lr == 1e-4 and paper.train.denoiser.lambda_apt == 10.0


def test_denoiser_needs_the_vae(corpus, tmp_path):
    with pytest.raises(FileNotFoundError, match="train the vae stage first"):
        run_training("denoiser", TINY, overrides(corpus, tmp_path / "x"))


def test_adapter_needs_labels(tmp_path):
    root = tmp_path / "unlabelled"
    rng = np.random.default_rng(0)
    with CorpusWriter(root) as w:
        for i in range(3):
            w.add(f"u{i}", rng.normal(0, 0.1, 640 * 10).astype(np.float32), rng.random((10, 51)).astype(np.float32), split="train")
    with pytest.raises(ValueError, match="no training clip has an emotion label"):
        run_training("adapter", TINY, overrides(root, tmp_path / "out"))


def test_ddp_two_processes_gloo(corpus, tmp_path):
    out = tmp_path / "ddp"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "emodiffusion.train", "vae", "--config", str(TINY), f"data.corpus={corpus}",
           f"train.out_dir={out}", "train.device=cpu"]
    res = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    meta = json.loads((out / "vae" / "last.json").read_text())
    assert meta["extra"]["progress"]["world"] == 2 and meta["extra"]["progress"]["done"]
    assert (out / "vae" / "rng-rank0.json").exists() and (out / "vae" / "rng-rank1.json").exists()
    # 10 training clips over 2 ranks = 5 each; batch 4: 2 steps per epoch, 2 epochs
    assert meta["extra"]["progress"]["step"] == 4
    assert (out / "vae" / "model.safetensors").exists()


def test_bf16_autocast_on_cpu_and_fp16_refused(corpus, tmp_path):
    assert run_training("vae", TINY, overrides(corpus, tmp_path / "bf16") + ["train.amp=bf16", "train.vae.epochs=1"])
    with pytest.raises(ValueError, match="fp16.*CUDA"):
        run_training("vae", TINY, overrides(corpus, tmp_path / "fp16") + ["train.amp=fp16", "train.device=cpu",
                                                                          "train.vae.epochs=1"])


def test_denoiser_with_cached_wav2vec2_features(corpus, tmp_path):
    transformers = pytest.importorskip("transformers")
    folder = tmp_path / "w2v"
    torch.manual_seed(0)
    conf = transformers.Wav2Vec2Config(hidden_size=32, num_hidden_layers=1, num_attention_heads=2, intermediate_size=32,
                                       conv_dim=(16,) * 7, num_conv_pos_embeddings=16, num_conv_pos_embedding_groups=2)
    transformers.Wav2Vec2Model(conf).save_pretrained(str(folder))
    out, cache = tmp_path / "run", tmp_path / "cache"
    extra = ["model.audio.kind=wav2vec2", f"model.audio.model_dir={folder}", "train.augment.enabled=false",
             f"data.cache_dir={cache}", "train.denoiser.epochs=1"]
    assert run_training("all", TINY, overrides(corpus, out) + extra)
    cached = list(cache.rglob("*.npy"))
    assert len(cached) == 12  # every train and val clip once
    assert np.load(cached[0], allow_pickle=False).shape[1] == 32
    model = load_emodiffusion(out / "emodiffusion")
    assert not any(k.startswith("audio_encoder.backbone") for k in model.state_dict())


def test_a_z0_predicting_denoiser_trains_and_generates(corpus, tmp_path):
    out = tmp_path / "run"
    assert run_training("all", TINY, overrides(corpus, out) + ["model.diffusion.prediction=sample"])
    model = load_emodiffusion(out / "emodiffusion")
    assert model.cfg.diffusion.prediction == "sample"
    bs, _ = model.generate(torch.randn(1, 640 * 12) * 0.1, generator=torch.Generator().manual_seed(0))
    assert bs.shape == (1, 12, 51) and torch.isfinite(bs).all()
    log = (out / "denoiser" / "log.csv").read_text().splitlines()
    assert "upper/apt" in log[0] and "mouth/lat" in log[0]


def test_a_phone_front_end_trains_from_its_cache_and_resumes_exactly(corpus, tmp_path):
    pytest.importorskip("pocketsphinx", reason="pocketsphinx not installed (pip install 'emodiffusion[lipsync]')")
    a, b, cache = tmp_path / "a", tmp_path / "b", tmp_path / "cache"
    extra = ["model.audio.phones=true", "model.audio.mel_dropout=0.5", "train.augment.enabled=true",
             "train.augment.speed_prob=1.0", f"data.cache_dir={cache}", "train.denoiser.epochs=2"]
    import emodiffusion.models.audio_encoder as audio_encoder

    def per_crop(*args, **kw):
        raise AssertionError("a training crop was decoded instead of read from the clip's cached track")
    with pytest.MonkeyPatch.context() as patch:  # generating, below, decodes the audio it is given
        patch.setattr(audio_encoder, "batch_posteriors", per_crop)
        assert run_training("all", TINY, overrides(corpus, a) + extra)
        assert len(list(cache.rglob("*.npy"))) == 12  # one track per train and val clip
        calls = 0
        while not run_training("all", TINY, overrides(corpus, b) + extra, resume=True, stop_after=2):
            calls += 1
            assert calls < 30
    ta, _ = load_tensors(a / "emodiffusion")
    tb, _ = load_tensors(b / "emodiffusion")
    assert all(torch.equal(ta[k], tb[k]) for k in ta)  # mel dropout draws resume with the run
    model = load_emodiffusion(a / "emodiffusion")
    assert model.cfg.audio.phones and model.audio_encoder.frozen_dim == 4 * model.cfg.audio.n_mels + 40
    bs, _ = model.generate(torch.randn(1, 640 * 12) * 0.1, generator=torch.Generator().manual_seed(0))
    assert bs.shape == (1, 12, 51) and torch.isfinite(bs).all()
