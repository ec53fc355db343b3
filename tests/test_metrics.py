"""Metrics on small arrays whose answers are worked out by hand in the comments."""

import numpy as np
import pytest

from emodiffusion import metrics as M
from emodiffusion.blendshapes import DEFAULT_REGIONS, channel_index

J = channel_index("jawOpen")
BDL = channel_index("browDownLeft")
BIU = channel_index("browInnerUp")


def zeros(t):
    return np.zeros((t, 51))


def test_fbe_hand_computed():
    # seq 1: error (3, 4) on two channels in both frames -> norm 5 each frame -> 5
    # seq 2: error 1 on one channel in one of 4 frames -> (1 + 0 + 0 + 0) / 4 = 0.25
    p1, g1 = zeros(2), zeros(2)
    p1[:, J], p1[:, BDL] = 3.0, 4.0
    p2, g2 = zeros(4), zeros(4)
    p2[0, J] = 1.0
    assert M.fbe([p1, p2], [g1, g2]) == pytest.approx((5 + 0.25) / 2)
    # mouth variant ignores the brow error: seq 1 -> 3, seq 2 -> 0.25
    assert M.fbe([p1, p2], [g1, g2], DEFAULT_REGIONS.mouth) == pytest.approx((3 + 0.25) / 2)


def test_ebe_is_max_over_brows_then_mean_over_frames():
    p, g = zeros(2), zeros(2)
    p[0, BDL], p[0, BIU] = 0.2, -0.5   # frame 0: max |e| over brows = 0.5
    p[1, BDL] = 0.1                     # frame 1: 0.1
    p[:, J] = 9.0                       # mouth errors do not count
    assert M.ebe([p], [g]) == pytest.approx(0.3)
    # upper-face variant: eyeBlinkLeft error counts there, not among brows
    p[1, channel_index("eyeBlinkLeft")] = 0.7
    assert M.ebe([p], [g]) == pytest.approx(0.3)
    assert M.ebe([p], [g], DEFAULT_REGIONS.upper) == pytest.approx((0.5 + 0.7) / 2)


def test_fdd_hand_computed():
    # GT: browInnerUp alternates 0, 1 -> b^2 alternates 0, 1 -> std 0.5 on 1 of 19 upper channels
    # pred: constant -> std 0. FDD_seq = 0.5 / 19 - 0 ; a second sequence where pred moves and
    # GT does not gives -0.5 / 19.
    g1, p1 = zeros(4), zeros(4)
    g1[:, BIU] = [0, 1, 0, 1]
    g2, p2 = zeros(4), zeros(4)
    p2[:, BIU] = [0, 1, 0, 1]
    d = M.fdd_per_sequence([p1, p2], [g1, g2])
    np.testing.assert_allclose(d, [0.5 / 19, -0.5 / 19])
    f = M.fdd([p1, p2], [g1, g2])
    assert f["abs"] == pytest.approx(0.5 / 19) and f["signed"] == pytest.approx(0.0)
    # mouth motion does not enter FDD
    p1[:, J] = [0, 1, 0, 1]
    assert M.fdd_per_sequence([p1], [g1])[0] == pytest.approx(0.5 / 19)


def test_jitter():
    s = zeros(4)
    s[:, J] = [0, 1, 0, 1]  # second differences on jaw: -2, 2 -> |.| mean 2 over 2 frames, 1 of 51 ch
    assert M.jitter([s], fps=1.0) == pytest.approx(2 / 51)
    assert M.jitter([s], fps=25.0) == pytest.approx(2 / 51 * 625)


def test_shape_errors():
    with pytest.raises(ValueError, match="sequence 0"):
        M.fbe([zeros(3)], [zeros(4)])
    with pytest.raises(ValueError, match="2 predictions for 1"):
        M.fbe([zeros(3), zeros(3)], [zeros(3)])
    with pytest.raises(ValueError, match="frames x 51"):
        M.fbe([np.zeros((3, 52))], [np.zeros((3, 52))])


def test_lip_sync_on_a_mouth_that_follows_the_envelope():
    sr, fps = 16000, 25
    t = np.arange(sr * 4) / sr
    gate = (np.sin(2 * np.pi * 1.5 * t) > 0).astype(float)   # bursts of speech and silence
    audio = 0.3 * np.sin(2 * np.pi * 220 * t) * gate
    env = M.speech_envelope(audio, sr / fps)
    seq = zeros(len(env))
    seq[:, J] = env / env.max() * 0.6
    r = M.lip_sync(seq, audio, sr, fps)
    assert r["env_corr"] > 0.99 and r["best_lag"] == 0
    assert r["silence_closed"] == 1.0 and r["silence_jaw"] < 0.05
    late = np.roll(seq, 3, axis=0)  # a mouth three frames late
    assert M.lip_sync(late, audio, sr, fps)["best_lag"] == 3
    open_mouth = seq.copy()
    open_mouth[:, J] = 0.5
    assert M.lip_sync(open_mouth, audio, sr, fps)["silence_closed"] == 0.0


def test_diversity_and_multimodality():
    f = np.array([[0.0, 0.0], [3.0, 4.0]])
    assert M.diversity(f, pairs=50) == pytest.approx(5.0)  # every pair is the two different points
    same = [np.zeros((3, 2)), np.zeros((3, 2))]
    assert M.multimodality(same) == 0.0
    assert M.multimodality([f]) == pytest.approx(5.0)
    with pytest.raises(ValueError):
        M.diversity(f[:1])


def test_mean_interval_student_t():
    r = M.mean_interval([1.0, 2.0, 3.0])
    # t(0.975, 2) = 4.3027; std (ddof 1) = 1; half-width = 4.3027 / sqrt(3)
    assert r["mean"] == 2.0 and r["ci95"] == pytest.approx(4.3027 / np.sqrt(3), rel=1e-4)


def test_evaluate_sequences_keys_and_zero_error():
    rng = np.random.default_rng(0)
    g = [rng.random((10, 51)) for _ in range(3)]
    r = M.evaluate_sequences(g, g)
    assert r["FBE"] == 0 and r["EBE"] == 0 and r["FDD"] == 0 and r["jitter"] == r["jitter_gt"]
