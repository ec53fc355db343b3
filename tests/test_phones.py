"""Phone posteriors from pocketsphinx's phone recogniser (emodiffusion.audio.phones) and their way
into the mel encoder (model.audio.phones), the dataset's cache and the augmenter."""

import numpy as np
import pytest
import torch

from emodiffusion.audio import phones as ph
from emodiffusion.data import dataset as dataset_module
from emodiffusion.data.dataset import ClipDataset, collate_clips
from emodiffusion.models.audio_encoder import MelAudioEncoder
from emodiffusion.models.config import AudioEncoderConfig, ConfigError, TransformerConfig
from emodiffusion.train.config import load_run_config
from emodiffusion.train.stages import augmenter
from tests.helpers import make_tiny_corpus

AA, M = ph.PHONE_INDEX["AA"], ph.PHONE_INDEX["M"]


def needs_pocketsphinx():
    pytest.importorskip("pocketsphinx", reason="pocketsphinx not installed (pip install 'emodiffusion[lipsync]')")


def test_each_frame_gets_the_share_of_its_span_that_each_phone_covers(monkeypatch):
    # AA over 10 ms frames 0-5, M over 6-9, nothing after (silence)
    monkeypatch.setattr(ph, "recognise", lambda audio, where: [(AA, 0, 5), (M, 6, 9)])
    p = ph.phone_posteriors(np.zeros(6400), 10)  # 0.4 s at 25 fps: 4 recogniser frames per frame
    assert p.shape == (10, len(ph.PHONES)) and p.dtype == np.float32
    assert p[0, AA] == 1.0
    assert p[1, AA] == pytest.approx(0.5) and p[1, M] == pytest.approx(0.5)
    assert p[2, M] == pytest.approx(0.5) and p[2, 0] == pytest.approx(0.5)
    assert (p[3:, 0] == 1.0).all()
    q = ph.phone_posteriors(np.zeros(6400), 12, fps=30.0)  # frames that do not hold whole recogniser frames
    assert np.allclose(q.sum(1), 1.0) and q[0, AA] == 1.0 and 0 < q[1, AA] < 1


@pytest.mark.parametrize("fps", [25.0, 30.0, 50.0, 120.0])
def test_shares_are_the_exact_overlaps_on_long_clips(monkeypatch, fps):
    # phones change every 10 ms frame (label j % 40), so every share is checked against its overlap
    n10 = 600
    monkeypatch.setattr(ph, "recognise", lambda audio, where: [(j % len(ph.PHONES), j, j) for j in range(n10)])
    frames = int(n10 * 0.01 * fps)
    p = ph.phone_posteriors(np.zeros(n10 * 160), frames, fps=fps)
    want = np.zeros_like(p, dtype=np.float64)
    for k in range(frames):
        a, b = k / fps, (k + 1) / fps
        for j in range(int(a * 100) - 1, int(b * 100) + 2):
            if 0 <= j < n10:
                want[k, j % len(ph.PHONES)] += max(0.0, min(b, (j + 1) / 100) - max(a, j / 100))
    want /= want.sum(1, keepdims=True)
    assert np.allclose(p, want, atol=1e-5)


def test_fillers_are_silence_and_an_unknown_phone_is_named():
    assert ph.phone_label("+NSN+") == ph.phone_label("<sil>") == ph.phone_label("SIL") == 0
    assert ph.phone_label("UW") == ph.PHONE_INDEX["UW"]
    with pytest.raises(ValueError, match="unknown phone 'QQ'"):
        ph.phone_label("QQ")


def test_audio_too_short_to_decode_is_silence(monkeypatch):
    def fail(audio, where):
        raise AssertionError("should not decode")
    monkeypatch.setattr(ph, "recognise", fail)
    p = ph.phone_posteriors(np.zeros(800), 2)
    assert (p[:, 0] == 1.0).all()
    with pytest.raises(ValueError, match="frames must be >= 1"):
        ph.phone_posteriors(np.zeros(800), 0)


def _voice(seconds: float, seed: int) -> np.ndarray:
    """A buzz with a moving pitch and vowel-like bursts: something for the recogniser to label."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(16000 * seconds)) / 16000
    f0 = 120 + 30 * np.sin(2 * np.pi * 1.3 * t)
    phase = 2 * np.pi * np.cumsum(f0) / 16000
    buzz = sum(np.sin(k * phase) / k for k in range(1, 12))
    gate = (np.sin(2 * np.pi * 3 * t + rng.uniform(0, 6)) > -0.3).astype(float)
    return (0.2 * buzz * gate + 0.01 * rng.standard_normal(t.size)).astype(np.float32)


def test_a_clip_decodes_the_same_alone_and_after_another():
    needs_pocketsphinx()
    x = _voice(2.0, 0)
    first = ph.phone_posteriors(x, 50)
    ph.phone_posteriors(np.random.default_rng(1).standard_normal(48000).astype(np.float32) * 0.5, 75)
    again = ph.phone_posteriors(x, 50)
    assert np.array_equal(first, again)  # no state (cepstral mean) carried over from the other clip
    assert (first[:, 1:].sum(1) > 0.5).sum() > 10  # the buzz is heard as phones, not silence


def small_encoder(**kw) -> MelAudioEncoder:
    torch.manual_seed(0)
    cfg = AudioEncoderConfig(out_dim=16, n_mels=20, transformer=TransformerConfig(layers=1, heads=2, ff_dim=32, dropout=0.0),
                             **kw)
    return MelAudioEncoder(cfg).eval()


def test_the_encoder_appends_each_clips_own_phones():
    needs_pocketsphinx()
    enc = small_encoder(phones=True)
    assert enc.frozen_dim == 4 * 20 + len(ph.PHONES) and "phones=" in enc.feature_key
    assert "phones" not in small_encoder().feature_key  # the shipped keys unchanged
    a, b = _voice(1.2, 0), _voice(2.0, 1)
    alone, _ = enc.encode_frozen(torch.from_numpy(a)[None])
    batch = torch.zeros(2, b.size)
    batch[0, :a.size], batch[1] = torch.from_numpy(a), torch.from_numpy(b)
    both, mask = enc.encode_frozen(batch, torch.tensor([a.size, b.size]))
    assert torch.equal(both[0, :30], alone[0]) and (both[0, 30:] == 0).all()
    assert torch.equal(alone[0, :, -len(ph.PHONES):], torch.from_numpy(ph.phone_posteriors(a, 30)))
    given = torch.zeros(1, 30, len(ph.PHONES))
    given[..., AA] = 1.0
    feats, _ = enc.encode_frozen(torch.from_numpy(a)[None], phones=given)  # a cached track is used as given
    assert torch.equal(feats[0, :, -len(ph.PHONES):], given[0])
    with pytest.raises(ValueError, match=r"phones must be \[batch, 30, 40\]"):
        enc.encode_frozen(torch.from_numpy(a)[None], phones=given[:, :29])
    assert enc(torch.from_numpy(a)[None])[0].shape == (1, 30, 16)


def test_phones_config_is_checked():
    with pytest.raises(ConfigError, match="audio.phones.*16000 Hz.*22050"):
        AudioEncoderConfig(phones=True, sample_rate=22050).validate()
    with pytest.raises(ConfigError, match="audio.phones.*kind 'mel' only"):
        AudioEncoderConfig(kind="wav2vec2", model_dir="/x", phones=True).validate()
    with pytest.raises(ConfigError, match="audio.phones.*true or false"):
        AudioEncoderConfig(phones="yes").validate()


def test_the_dataset_crops_a_cached_track_with_the_frames(tmp_path, monkeypatch):
    root = make_tiny_corpus(tmp_path / "c", frames=60)
    calls = []

    def ramp(audio, frames, fps, where):  # frame k labelled by k: the crop can be read off
        calls.append(frames)
        out = np.zeros((frames, len(ph.PHONES)), np.float32)
        out[:, 0] = np.arange(frames)
        return out
    monkeypatch.setattr(dataset_module, "phone_posteriors", ramp)
    ds = ClipDataset(root, "train", max_frames=20, crop="random", phones=True, cache_dir=tmp_path / "cache")
    item = ds[1]
    assert item["phones"].shape == (20, len(ph.PHONES))
    assert item["phones"][:, 0].tolist() == list(range(item["start"], item["start"] + 20))
    ClipDataset(root, "train", max_frames=20, phones=True, cache_dir=tmp_path / "cache")[1]  # from the cache
    assert len(calls) == 1
    batch = collate_clips([ds[0], ds[1]])
    assert batch["phones"].shape == (2, 20, len(ph.PHONES))
    with pytest.raises(ValueError, match="needs a cache_dir"):
        ClipDataset(root, "train", phones=True)


def test_speed_perturbation_stretches_the_phones_with_the_blendshapes():
    run = load_run_config(None, ["train.augment.enabled=true", "train.augment.speed_prob=1.0", "train.augment.noise_prob=0",
                                 "train.augment.reverb_prob=0", "train.augment.gain_prob=0", "train.augment.tilt_prob=0",
                                 "train.augment.speed=[0.8,0.8]"])
    bs = torch.linspace(0, 1, 40)[:, None].expand(40, 51).clone()
    track = torch.zeros(40, len(ph.PHONES))
    track[:, 0] = torch.linspace(0, 1, 40)
    item = {"audio": torch.zeros(40 * 640), "blendshapes": bs, "phones": track}
    out = augmenter(run, 16000, 640)([item], torch.Generator().manual_seed(0))[0]
    assert out["blendshapes"].shape == (50, 51) and out["phones"].shape == (50, len(ph.PHONES))
    assert torch.allclose(out["phones"][:, 0], out["blendshapes"][:, 0])


def test_long_audio_is_decoded_in_pieces_on_one_timeline(monkeypatch):
    pieces = []

    def fake(audio, where):  # AA over each piece's first 20 ms
        pieces.append(len(audio))
        return [(AA, 0, 1)]
    monkeypatch.setattr(ph, "recognise", fake)
    monkeypatch.setattr(ph, "CHUNK_S", 1.0)
    p = ph.phone_posteriors(np.zeros(16000 * 2 + 8000), 63)  # 2.5 s: pieces of 1, 1 and 0.5 s
    assert pieces == [16000, 16000, 8000]
    assert [k for k in range(63) if p[k, AA] > 0] == [0, 25, 50]


def test_the_pipeline_decodes_the_clip_once_and_gives_each_window_its_frames(monkeypatch):
    import json
    from pathlib import Path

    from emodiffusion.models import audio_encoder as audio_encoder_module
    from emodiffusion.models.config import ModelConfig
    from emodiffusion.models.emodiffusion import EmoDiffusion
    from emodiffusion.pipeline import EmoDiffusionPipeline, PipelineSettings

    cfg = json.loads((Path(__file__).resolve().parents[1] / "configs" / "tiny-test.json").read_text())["model"]
    cfg["audio"]["phones"] = True
    torch.manual_seed(0)
    pipe = EmoDiffusionPipeline(EmoDiffusion(ModelConfig.from_json(cfg).validate()),
                                PipelineSettings(window_frames=20, overlap_frames=5, steps=2))
    decoded, seen = [], []

    def whole(audio, frames, fps):  # frame k labelled k / 100: a window's frames can be read off
        decoded.append(frames)
        out = np.zeros((frames, len(ph.PHONES)), np.float32)
        out[:, 0] = np.arange(frames) / 100
        return out
    monkeypatch.setattr(audio_encoder_module, "phone_posteriors", whole)
    encode = pipe.model.audio_encoder.encode_frozen

    def spy(audio, lengths=None, num_frames=None, phones=None):
        seen.append(phones[:, :, 0].clone())
        return encode(audio, lengths, num_frames, phones)
    monkeypatch.setattr(pipe.model.audio_encoder, "encode_frozen", spy)
    anim = pipe(_voice(2.0, 0), 16000, temperature=0.0, read_emotion=False)
    assert anim.values.shape == (50, 51) and decoded == [50]
    with pytest.raises(ValueError, match=r"phones: \[19\] frames for pieces of \[20\]"):
        pipe.generate_pieces([np.zeros(20 * 640, np.float32)], generator=torch.Generator(), frames=[20],
                             phones=[np.zeros((19, len(ph.PHONES)), np.float32)])
    from emodiffusion.stream import StreamGenerator
    with pytest.raises(ValueError, match="streaming does not run a model with model.audio.phones"):
        StreamGenerator(pipe)
    starts = sorted(round(float(row[0]) * 100) for s in seen for row in s)
    assert starts == [0, 15, 30]  # windows of 20 frames, 5 overlapping, the last aligned to the end
    assert all(torch.allclose(row, row[0] + torch.arange(20) / 100) for s in seen for row in s)


def test_mel_dropout_silences_whole_clips_mel_while_training_only():
    enc = small_encoder(phones=True, mel_dropout=0.5)
    n = 4 * 20
    feats = torch.randn(16, 10, enc.frozen_dim)
    mask = torch.ones(16, 10, dtype=torch.bool)
    deaf = feats.clone()
    deaf[..., :n] = 0
    heard, only_phones = enc.project(feats, mask), enc.project(deaf, mask)
    enc.train()
    torch.manual_seed(0)
    out = enc.project(feats, mask)
    dropped = [b for b in range(16) if torch.allclose(out[b], only_phones[b], atol=1e-6)]
    kept = [b for b in range(16) if torch.allclose(out[b], heard[b], atol=1e-6)]
    assert dropped and kept and len(dropped) + len(kept) == 16
    enc.eval()
    assert torch.equal(enc.project(feats, mask), heard)
    with pytest.raises(ConfigError, match="mel_dropout.*needs phones"):
        AudioEncoderConfig(mel_dropout=0.5).validate()
    with pytest.raises(ConfigError, match=r"mel_dropout.*\[0, 1\)"):
        AudioEncoderConfig(phones=True, mel_dropout=1.0).validate()


def test_the_baseline_predictor_decodes_the_clip_once(monkeypatch):
    from emodiffusion.evaluate import BaselinePredictor
    from emodiffusion.models import audio_encoder as audio_encoder_module
    from emodiffusion.models.baselines.registry import build_baseline, config_from_json

    cfg = config_from_json("faceformer", {"audio": {"phones": True, "out_dim": 16, "n_mels": 20,
                                                    "transformer": {"layers": 0}}})
    model = build_baseline("faceformer", cfg)
    decoded = []

    def whole(audio, frames, fps):
        decoded.append((frames, fps))
        return np.tile(np.eye(len(ph.PHONES), dtype=np.float32)[0], (frames, 1))
    monkeypatch.setattr(audio_encoder_module, "phone_posteriors", whole)
    monkeypatch.setattr("emodiffusion.models.audio_encoder.batch_posteriors",
                        lambda *a, **k: (_ for _ in ()).throw(AssertionError("decoded per window")))
    y = BaselinePredictor(model, window=20).predict(_voice(2.0, 0), 50)
    assert y.shape == (50, 51) and decoded == [(50, 25.0)]  # the whole clip, at the model's rate


def test_a_model_averaging_repeats_decodes_each_clip_once(monkeypatch):
    import json
    from pathlib import Path

    from emodiffusion.models import audio_encoder as audio_encoder_module
    from emodiffusion.models.config import ModelConfig
    from emodiffusion.models.emodiffusion import EmoDiffusion

    cfg = json.loads((Path(__file__).resolve().parents[1] / "configs" / "tiny-test.json").read_text())["model"]
    cfg["audio"]["phones"] = True
    torch.manual_seed(0)
    model = EmoDiffusion(ModelConfig.from_json(cfg).validate()).eval()
    decoded = []

    def per_clip(audio, lengths, frames, T, fps):  # a track that differs per clip
        decoded.append(audio.shape[0])
        out = torch.zeros(audio.shape[0], T, len(ph.PHONES))
        out[..., AA] = audio[:, :1].abs() * 10
        return out
    monkeypatch.setattr(audio_encoder_module, "batch_posteriors", per_clip)
    audio = torch.from_numpy(np.stack([_voice(0.8, 0), _voice(0.8, 1)]))
    y, _ = model.generate(audio, average=3, steps=2, generator=torch.Generator().manual_seed(0))
    assert decoded == [2]  # both clips once, not six repeats
    given = per_clip(audio, None, None, y.shape[1], 25.0)
    again, _ = model.generate(audio, average=3, steps=2, generator=torch.Generator().manual_seed(0), phones=given)
    assert torch.equal(y, again)
