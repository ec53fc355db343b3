"""audio/pitch.py, the reader's numpy pitch tracker: known tones, unvoiced sound, the pruned
Viterbi against a plain one, and agreement with Praat on real speech where both are at hand."""

from pathlib import Path

import numpy as np
import pytest

from emodiffusion.audio import pitch

SR = 16000
REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "speech" / "ljspeech"


def tone(f0, seconds=1.0, harmonics=range(1, 9), seed=0):
    """A harmonic tone (F0 may be an array per sample) with a little noise."""
    t = np.arange(int(seconds * SR)) / SR
    f = np.broadcast_to(np.asarray(f0, dtype=np.float64), t.shape)
    phase = 2 * np.pi * np.cumsum(f) / SR
    x = sum(np.sin(k * phase) / k for k in harmonics)
    return 0.2 * x + 0.001 * np.random.default_rng(seed).standard_normal(t.size)


def track(x, **kw):
    times = (np.arange(int(len(x) / SR / 0.01)) + 0.5) * 0.01
    return times, pitch.track_f0(x, SR, times, floor=60.0, ceiling=600.0, **kw)


def semitones(a, b):
    return np.abs(12 * np.log2(a / b))


@pytest.mark.parametrize("f0", [75.0, 150.0, 300.0, 550.0])
def test_a_harmonic_tone_is_tracked_within_a_tenth_of_a_semitone(f0):
    _, f = track(tone(f0))
    inner = f[5:-5]
    assert np.mean(inner > 0) >= 0.95
    assert np.median(semitones(inner[inner > 0], f0)) < 0.1


def test_a_missing_fundamental_gives_the_fundamental_not_a_harmonic():
    _, f = track(tone(150.0, harmonics=range(2, 7)))
    inner = f[5:-5]
    assert np.mean(inner > 0) >= 0.95
    assert np.all(semitones(inner[inner > 0], 150.0) < 0.5)


def test_a_glide_is_followed_frame_by_frame():
    t = np.arange(2 * SR) / SR
    glide = 100.0 * 3.0 ** (t / 2.0)  # 100 -> 300 Hz
    times, f = track(tone(glide, seconds=2.0))
    truth = 100.0 * 3.0 ** (times / 2.0)
    inner = slice(5, -5)
    ok = f[inner] > 0
    assert np.mean(ok) >= 0.95
    assert np.all(semitones(f[inner][ok], truth[inner][ok]) < 0.3)


def test_silence_and_noise_are_unvoiced():
    _, f = track(np.zeros(SR))
    assert not f.any()
    _, f = track(0.2 * np.random.default_rng(1).standard_normal(SR))
    assert np.mean(f == 0) >= 0.95


def test_a_quiet_block_is_judged_against_the_takes_peak():
    """A block of a long take passes the take's peak: a tone 40 dB below it is then silence."""
    x = 0.01 * tone(200.0)
    _, alone = track(x)
    _, in_take = track(x, peak=100 * float(np.max(np.abs(x))))
    assert np.mean(alone[5:-5] > 0) >= 0.95 and not in_take.any()


def plain_viterbi(freq, strength):
    """Textbook Viterbi over every state of every frame (no pruning), for comparison."""
    T, S = freq.shape
    voiced = freq > 0
    logf = np.log2(np.where(voiced, freq, 1.0))
    local = np.where(np.isfinite(strength), -strength, np.inf)
    delta, back = local[0].copy(), np.zeros((T, S), int)
    for t in range(1, T):
        c = np.zeros((S, S))
        for i in range(S):
            for j in range(S):
                if voiced[t - 1, i] and voiced[t, j]:
                    c[i, j] = pitch.OCTAVE_JUMP_COST * abs(logf[t - 1, i] - logf[t, j])
                elif voiced[t - 1, i] != voiced[t, j]:
                    c[i, j] = pitch.VOICED_UNVOICED_COST
        total = delta[:, None] + c
        back[t] = total.argmin(0)
        delta = total[back[t], np.arange(S)] + local[t]
    path = [int(np.argmin(delta))]
    for t in range(T - 1, 0, -1):
        path.append(back[t, path[-1]])
    return np.array(path[::-1])


@pytest.mark.parametrize("seed", range(5))
def test_the_pruned_path_is_the_plain_viterbi_path(seed):
    """Frames where unvoiced wins by more than two voicing changes skip the S x S step; the
    path must be exactly the textbook one, pauses, near-ties and missing candidates included."""
    rng = np.random.default_rng(seed)
    T, K = 300, pitch.CANDIDATES
    freq = np.concatenate([np.zeros((T, 1)), 80 * 2 ** rng.uniform(0, 2.5, (T, K))], axis=1)
    strength = np.concatenate([np.full((T, 1), 0.45), rng.uniform(0.0, 1.0, (T, K))], axis=1)
    pause = rng.random(T) < 0.3
    strength[pause, 0] = rng.uniform(0.9, 2.5, pause.sum())     # quiet frames: unvoiced strong
    missing = rng.random((T, K)) < 0.2
    freq[:, 1:][missing], strength[:, 1:][missing] = 0.0, -np.inf
    assert np.array_equal(pitch._cheapest_path(freq, strength), plain_viterbi(freq, strength))


def test_the_pruning_margin_is_exactly_two_voicing_changes():
    """Three frames voiced at one F0, the middle one's unvoiced candidate stronger by a margin
    between one and two voicing changes: staying voiced is cheaper (no change costs), so a pruning
    margin below 2 x VOICED_UNVOICED_COST would wrongly force the middle frame unvoiced."""
    for gap in (1.1, 1.5, 1.9):
        freq = np.array([[0.0, 200.0]] * 3)
        strength = np.array([[0.2, 0.8], [0.8 + gap * pitch.VOICED_UNVOICED_COST, 0.8], [0.2, 0.8]])
        assert list(pitch._cheapest_path(freq, strength)) == list(plain_viterbi(freq, strength)) == [1, 1, 1]
    freq = np.array([[0.0, 200.0]] * 3)
    strength = np.array([[0.2, 0.8], [0.8 + 2.1 * pitch.VOICED_UNVOICED_COST, 0.8], [0.2, 0.8]])
    assert list(pitch._cheapest_path(freq, strength)) == list(plain_viterbi(freq, strength)) == [1, 0, 1]


def test_the_quiet_bound_is_where_unvoiced_wins_whatever_the_autocorrelation():
    """_quiet_peak: below it the unvoiced strength beats the strongest voiced candidate (r = 1
    plus the octave bonus at the ceiling) by more than two voicing changes (so skipping the frame's FFTs changes nothing); just above the
    bound without its 1 % safety, it no longer does."""
    q = pitch._quiet_peak(60.0, 600.0)
    need = 1.0 + pitch.OCTAVE_COST * np.log2(600.0 / 60.0) + 2 * pitch.VOICED_UNVOICED_COST
    assert pitch._unvoiced_strength(np.array(q)) > need
    assert pitch._unvoiced_strength(np.array(q / 0.99)) == pytest.approx(need, abs=1e-9)
    assert pitch._unvoiced_strength(np.array(1.01 * q / 0.99)) < need


def test_a_bad_range_is_refused_by_name():
    with pytest.raises(ValueError, match="floor"):
        pitch.track_f0(tone(100.0), SR, np.array([0.5]), floor=600.0, ceiling=60.0)


@pytest.mark.skipif(not REAL.is_dir(), reason="needs ../shared/data/real (the LJ Speech clips)")
def test_it_agrees_with_praat_on_real_speech():
    """Same method, same constants: on real read speech the two trackers should mostly agree
    (measured: benchmarks/pitch_tracker.py)."""
    parselmouth = pytest.importorskip("parselmouth")
    from emodiffusion.audio.loading import load_audio

    disagree, gross = [], []
    for path in sorted(REAL.glob("LJ*.wav"))[:6]:
        x = np.asarray(load_audio(path, SR), dtype=np.float64)
        times, ours = track(x)
        p = parselmouth.Sound(x, sampling_frequency=SR).to_pitch(time_step=0.01, pitch_floor=60.0, pitch_ceiling=600.0)
        xs, hz = p.xs(), p.selected_array["frequency"]
        praat = hz[np.clip(np.searchsorted(xs, times - 1e-6), 0, len(xs) - 1)]
        disagree.append(np.mean((ours > 0) != (praat > 0)))
        both = (ours > 0) & (praat > 0)
        gross.append(np.mean(semitones(ours[both], praat[both]) > 2.0))
    assert np.mean(disagree) < 0.08 and np.mean(gross) < 0.01


def test_skipping_the_quiet_frames_changes_no_decision(monkeypatch):
    """Frames too quiet to be voiced skip the FFTs (_quiet_peak); taking them all must give the
    same voicing and the same F0 (to float32 rounding) on a take with fades and pauses."""
    t = np.arange(3 * SR) / SR
    fade = np.clip(np.sin(2 * np.pi * 0.7 * t) * 1.5, 0, 1) ** 2       # slow fades in and out, and pauses
    x = tone(140.0 * 2 ** (np.sin(2 * np.pi * 0.5 * t) / 6), seconds=3.0) * fade
    x = x + 0.002 * np.random.default_rng(2).standard_normal(len(x))
    _, skipping = track(x)
    times = (np.arange(int(len(x) / SR / 0.01)) + 0.5) * 0.01
    _, local_peak = pitch._autocorrelation(x, np.rint(times * SR - 400).astype(int), 800, 60.0)
    quiet = pitch._quiet_peak(60.0, 600.0) * float(np.max(np.abs(x - x.mean())))
    assert 50 < np.sum(local_peak < quiet) < len(times)   # frames are skipped, not all
    monkeypatch.setattr(pitch, "_quiet_peak", lambda floor, ceiling: 0.0)
    _, every = track(x)
    assert np.array_equal(skipping > 0, every > 0)
    assert np.allclose(skipping, every, rtol=1e-5)
    assert 0.2 < np.mean(every > 0) < 0.9   # the take has both voiced and quiet frames


def test_frames_taken_in_chunks_give_the_whole_takes_track(monkeypatch):
    """Spectra are taken FRAME_CHUNK frames at a time (flat memory on 2-min blocks); no frame may
    change or be lost at a chunk's edge."""
    t = np.arange(2 * SR) / SR
    x = tone(120.0 * 2 ** (np.sin(2 * np.pi * 0.8 * t) / 4), seconds=2.0) * (np.sin(2 * np.pi * 1.5 * t) > -0.3)
    for floor in (60.0, 90.0):   # 90 Hz: an odd window length (533), whose frames start at .5 samples
        times = (np.arange(199) + 0.5) * 0.01
        whole = pitch.track_f0(x, SR, times, floor=floor, ceiling=600.0)
        monkeypatch.setattr(pitch, "FRAME_CHUNK", 7)
        chunked = pitch.track_f0(x, SR, times, floor=floor, ceiling=600.0)
        monkeypatch.setattr(pitch, "FRAME_CHUNK", 1000)
        assert len(chunked) == len(whole) and np.array_equal(chunked, whole)
        assert np.array_equal(pitch.track_f0(x, SR, times[::-1], floor=floor, ceiling=600.0), whole[::-1])


def test_evenly_spaced_frames_are_a_view_with_the_gathers_values():
    """_rows: frames a constant hop apart come as a strided view (no copy), others as a gather;
    both hold exactly x[s:s + width] for each start."""
    x = np.random.default_rng(3).standard_normal(5000).astype(np.float32)
    for starts, is_view in ((np.arange(7, 4000, 160), True), (np.array([0, 5, 9, 300]), False),
                            (np.arange(4000, 7, -160), False), (np.array([42]), False)):
        rows = pitch._rows(x, 800, starts)
        assert np.shares_memory(rows, x) == is_view
        assert np.array_equal(rows, np.stack([x[s:s + 800] for s in starts]))

