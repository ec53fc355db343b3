import json

import numpy as np
import pytest
import torch

from emodiffusion.audio.loading import prepare_audio
from emodiffusion.models.audio_encoder import MelAudioEncoder, Wav2Vec2AudioEncoder, build_audio_encoder
from emodiffusion.audio.features import LogMel, align_to_frames, mel_filterbank
from emodiffusion.models.layers import MEL_STD_FLOOR
from emodiffusion.models.config import AudioEncoderConfig, ConfigError, TransformerConfig


SMALL_T = TransformerConfig(layers=1, heads=2, ff_dim=32, dropout=0.0)


def mel_encoder(**kw):
    torch.manual_seed(0)
    return MelAudioEncoder(AudioEncoderConfig(out_dim=16, n_mels=20, transformer=SMALL_T, **kw)).eval()


def test_logmel_frame_count_and_tone_lands_in_the_right_band():
    lm = LogMel(n_mels=40)
    sr = 16000
    t = torch.arange(sr) / sr
    low, high = torch.sin(2 * torch.pi * 300 * t)[None], torch.sin(2 * torch.pi * 4000 * t)[None]
    a, b = lm(low), lm(high)
    assert a.shape == (1, 1 + sr // 160, 40)
    assert a[0, 50].argmax() < b[0, 50].argmax()
    fb = mel_filterbank(40, 512, sr)
    assert fb.shape == (40, 257) and (fb >= 0).all() and (fb.sum(1) > 0).all()


@pytest.mark.parametrize("bands", [1, 3, 8])
def test_coarse_mel_bands_cover_the_spectrum(bands):
    """A log-mel of a few bands (benchmarks/front_end_norm.py's coarse front ends) still hears
    every frequency between 0 Hz and Nyquist, and with 3 or more bands tells low from high."""
    fb = mel_filterbank(bands, 512, 16000)
    assert fb.shape == (bands, 257) and (fb.sum(1) > 0).all()
    assert (fb.sum(0)[1:-1] > 0).all()  # no interior FFT bin is left out
    if bands >= 3:
        sr = 16000
        t = torch.arange(sr) / sr
        lm = LogMel(n_mels=bands)
        low, high = lm(torch.sin(2 * torch.pi * 300 * t)[None]), lm(torch.sin(2 * torch.pi * 7000 * t)[None])
        assert low[0, 50].argmax() == 0 and high[0, 50].argmax() == bands - 1


def test_align_pairs_and_interpolation():
    x = torch.arange(8.0).view(1, 8, 1)
    assert align_to_frames(x, 50, 25, 4).flatten().tolist() == [0.5, 2.5, 4.5, 6.5]
    # one source frame short: the last frame is repeated
    assert align_to_frames(x[:, :7], 50, 25, 4).flatten().tolist() == [0.5, 2.5, 4.5, 6.0]
    ramp = torch.arange(100.0).view(1, 100, 1)  # 50 Hz ramp onto 30 fps: linear in time
    out = align_to_frames(ramp, 50, 30, 60).flatten()
    assert torch.allclose(out[1:] - out[:-1], torch.full((59,), 50 / 30), atol=1e-5)


def test_mel_encoder_grid_and_batch_invariance():
    enc = mel_encoder()
    g = torch.Generator().manual_seed(0)
    short, long = torch.randn(1, 640 * 5, generator=g) * 0.1, torch.randn(1, 640 * 9, generator=g) * 0.1
    emb_short, mask_short = enc(short)
    assert emb_short.shape == (1, 5, 16) and mask_short.all()
    batch = torch.zeros(2, 640 * 9)
    batch[0, :640 * 5] = short[0]
    batch[1] = long[0]
    emb, mask = enc(batch, torch.tensor([640 * 5, 640 * 9]))
    assert emb.shape == (2, 9, 16)
    assert mask.sum(1).tolist() == [5, 9]
    assert torch.allclose(emb[0, :5], emb_short[0], atol=1e-5)  # padding changed nothing
    assert torch.all(emb[0, 5:] == 0)
    # garbage past the end is ignored too
    batch[0, 640 * 5:] = 0.9
    emb2, _ = enc(batch, torch.tensor([640 * 5, 640 * 9]))
    assert torch.allclose(emb2[0, :5], emb_short[0], atol=1e-5)


@pytest.mark.parametrize("norm", ["window_mean", "window_mean_std"])
def test_window_normalised_mel_removes_a_voice_filter_and_ignores_padding(norm):
    enc = mel_encoder(mel_norm=norm)
    g = torch.Generator().manual_seed(1)
    clip = torch.randn(1, 640 * 6, generator=g) * 0.1
    feats, mask = enc.encode_frozen(clip)
    bands = feats.reshape(1, 6 * 4, 20)
    assert torch.allclose(bands.mean(dim=1), torch.zeros(20), atol=1e-5)  # every band's mean over the window is 0
    if norm == "window_mean_std":  # the mean-removed bands over their spread (plus the floor)
        centred = mel_encoder(mel_norm="window_mean").encode_frozen(clip)[0].reshape(1, 24, 20)
        spread = centred.std(dim=1, unbiased=False, keepdim=True)
        assert torch.allclose(bands, centred / (spread + MEL_STD_FLOOR), atol=1e-5)
    # a fixed gain is a constant in every log-mel band: removed exactly by the window's mean
    if norm == "window_mean":
        louder, _ = enc.encode_frozen(clip * 3.0)
        assert torch.allclose(louder, feats, atol=1e-4)
    # padded inside a batch: the same features, zero past the end (padding never enters the mean)
    batch = torch.zeros(2, 640 * 9)
    batch[0, :640 * 6] = clip[0]
    batch[0, 640 * 6:] = 0.9
    batch[1] = torch.randn(640 * 9, generator=g)
    out, m = enc.encode_frozen(batch, torch.tensor([640 * 6, 640 * 9]))
    assert torch.allclose(out[0, :6], feats[0], atol=1e-5) and torch.all(out[0, 6:] == 0)
    assert enc.feature_key.endswith(f"|norm={norm}") and "norm" not in mel_encoder().feature_key


def test_mel_norm_unknown_is_refused_naming_the_key():
    with pytest.raises(ConfigError, match=r"audio\.mel_norm.*window_mean"):
        AudioEncoderConfig(mel_norm="cmvn").validate()


def test_mel_encoder_fps_parameter_and_num_frames():
    enc = mel_encoder(fps=30.0)
    emb, mask = enc(torch.randn(1, 16000) * 0.1)
    assert emb.shape[1] == 30
    emb, mask = enc(torch.randn(1, 16000) * 0.1, num_frames=28)
    assert emb.shape[1] == 28
    assert not enc.exact_hop and mel_encoder().exact_hop


def test_mel_encoder_is_trainable_and_time_local():
    enc = mel_encoder().train()
    audio = torch.zeros(1, 640 * 20)
    audio[0, 640 * 10:640 * 11] = torch.randn(640) * 0.5  # a burst in frame 10
    feats, mask = enc.encode_frozen(audio)
    energy = feats[0].mean(-1)
    assert energy.argmax().item() in (9, 10)
    emb, _ = enc(audio)
    emb.sum().backward()
    assert enc.input_proj.weight.grad.abs().sum() > 0


def test_feature_fn_for_the_dataset_cache():
    enc = mel_encoder()
    fn = enc.feature_fn()
    feats = fn(np.random.default_rng(0).normal(0, 0.1, 640 * 6).astype(np.float32))
    assert feats.shape == (6, enc.frozen_dim) and feats.dtype == np.float32
    assert "logmel" in enc.feature_key


def test_prepare_audio_stereo_and_rate(tmp_path):
    stereo = np.stack([np.ones(8000), np.zeros(8000)], axis=1).astype(np.float32) * 0.5
    mono = prepare_audio(stereo, 8000)
    assert mono.ndim == 1 and abs(mono.shape[0] - 16000) <= 2
    assert abs(float(mono[4000:12000].mean()) - 0.25) < 1e-2
    with pytest.raises(ValueError, match="sample_rate"):
        prepare_audio(stereo)


def test_bad_audio_shape():
    with pytest.raises(ValueError, match=r"\[batch, samples\]"):
        mel_encoder()(torch.zeros(640))
    with pytest.raises(ConfigError, match="model_dir"):
        AudioEncoderConfig(kind="wav2vec2").validate()


@pytest.fixture(scope="module")
def tiny_wav2vec2(tmp_path_factory):
    """A random tiny Wav2Vec2 saved to a temporary folder, with the hub switched off."""
    transformers = pytest.importorskip("transformers")
    mp = pytest.MonkeyPatch()
    mp.setenv("HF_HUB_OFFLINE", "1")
    mp.setenv("TRANSFORMERS_OFFLINE", "1")
    folder = tmp_path_factory.mktemp("w2v")
    torch.manual_seed(0)
    conf = transformers.Wav2Vec2Config(hidden_size=32, num_hidden_layers=2, num_attention_heads=2, intermediate_size=64,
                                       conv_dim=(16, 16, 16, 16, 16, 16, 16), num_conv_pos_embeddings=16,
                                       num_conv_pos_embedding_groups=2)
    transformers.Wav2Vec2Model(conf).save_pretrained(str(folder))
    (folder / "preprocessor_config.json").write_text(json.dumps({"do_normalize": True, "sampling_rate": 16000}))
    yield folder
    mp.undo()


def test_wav2vec2_offline_frozen_aligned(tiny_wav2vec2):
    cfg = AudioEncoderConfig(kind="wav2vec2", model_dir=str(tiny_wav2vec2), out_dim=16)
    enc = build_audio_encoder(cfg)
    assert isinstance(enc, Wav2Vec2AudioEncoder) and enc.frozen_dim == 32
    assert [n for n, _ in enc.named_parameters()] == ["projection.weight", "projection.bias"]
    assert set(enc.state_dict()) == {"projection.weight", "projection.bias"}
    enc.train()
    assert not enc.backbone.training
    g = torch.Generator().manual_seed(0)
    a = torch.randn(1, 640 * 7, generator=g) * 0.1
    feats, mask = enc.encode_frozen(a)
    assert feats.shape == (1, 7, 32) and mask.all()
    # 50 Hz -> 25 fps: each animation frame is the mean of a pair of backbone frames
    x = (a[0] - a[0].mean()) / torch.sqrt(a[0].var(unbiased=False) + 1e-7)
    with torch.no_grad():
        hidden = enc.backbone(x[None]).last_hidden_state[0]
    assert torch.allclose(feats[0, 0], hidden[:2].mean(0), atol=1e-5)
    # padded in a batch: the same features (each clip runs alone through the backbone)
    batch = torch.zeros(2, 640 * 10)
    batch[0, :640 * 7] = a[0]
    batch[1] = torch.randn(640 * 10, generator=g) * 0.1
    bfeats, bmask = enc.encode_frozen(batch, torch.tensor([640 * 7, 640 * 10]))
    assert torch.allclose(bfeats[0, :7], feats[0], atol=1e-5) and bmask.sum(1).tolist() == [7, 10]
    emb, _ = enc(batch, torch.tensor([640 * 7, 640 * 10]))
    assert emb.shape == (2, 10, 16) and torch.all(emb[0, 7:] == 0)
    emb.sum().backward()
    assert enc.projection.weight.grad is not None
    assert all(p.grad is None for p in enc.backbone.parameters())
    assert "wav2vec2" in enc.feature_key and enc.feature_fn()(a[0].numpy()).shape == (7, 32)


def test_wav2vec2_refuses_non_model_folder(tmp_path):
    (tmp_path / "config.json").write_text(json.dumps({"model_type": "bert"}))
    with pytest.raises(ValueError, match="not a speech encoder"):
        Wav2Vec2AudioEncoder(AudioEncoderConfig(kind="wav2vec2", model_dir=str(tmp_path)))
    with pytest.raises(FileNotFoundError, match="no config.json"):
        Wav2Vec2AudioEncoder(AudioEncoderConfig(kind="wav2vec2", model_dir=str(tmp_path / "nope")))
