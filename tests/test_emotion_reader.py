"""Prosodic features (speaker-normalised or absolute) and the emotion reader: shapes, invariances, files."""

from pathlib import Path

import numpy as np
import pytest
import torch

from emodiffusion.animation import EmotionTrack
from emodiffusion.audio import prosody, prosody_features
from emodiffusion.checkpoint import CheckpointError
from emodiffusion.emotions import EMOTIONS
from emodiffusion.models.emotion_reader import EmotionReader, ReaderConfig, smooth

SR = 16000


def voice(f0_hz, seconds=3.0, seed=0, glide=2.0):
    """A harmonic buzz with a slow F0 glide and syllable-like gating: something with a pitch."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * SR)) / SR
    f = f0_hz * 2 ** (glide * np.sin(2 * np.pi * 0.5 * t) / 12)  # +-glide semitones
    phase = 2 * np.pi * np.cumsum(f) / SR
    x = sum(np.sin(k * phase) / k for k in range(1, 8))
    gate = np.clip(np.sin(2 * np.pi * 3 * t) * 3, 0, 1)
    return (0.2 * x * gate + 0.001 * rng.standard_normal(t.size)).astype(np.float32)


def test_pitch_is_tracked():
    tr = prosody.track(voice(200.0, glide=0.0), SR)
    f0 = tr.f0[tr.f0 > 0]
    assert len(f0) > 100
    assert abs(np.median(12 * np.log2(f0 / 200.0))) < 0.3


def test_normalised_features_ignore_the_speakers_pitch_and_absolute_ones_do_not():
    low, high = prosody.track(voice(120.0), SR), prosody.track(voice(240.0), SR)  # one octave apart
    f_abs = [prosody_features.window_features(tr, 0.5, 2.5, mode="absolute") for tr in (low, high)]
    f_norm = [prosody_features.window_features(tr, 0.5, 2.5, mode="normalised") for tr in (low, high)]
    i = prosody_features.FEATURE_NAMES.index("f0_level")
    assert f_abs[1][i] - f_abs[0][i] == pytest.approx(12.0, abs=0.6)
    assert f_norm[1][i] == pytest.approx(f_norm[0][i], abs=0.6)
    sd = prosody_features.FEATURE_NAMES.index("f0_sd")
    assert f_norm[1][sd] == pytest.approx(f_norm[0][sd], abs=0.3)   # range in semitones: the same


def test_a_reference_clip_gives_the_level_back():
    take, ref = prosody.track(voice(240.0), SR), prosody.track(voice(120.0, seed=1), SR)
    f = prosody_features.window_features(take, 0.5, 2.5, mode="normalised", speaker=prosody.SpeakerStats.of(ref))
    assert f[prosody_features.FEATURE_NAMES.index("f0_level")] == pytest.approx(12.0, abs=0.8)


def test_silence_is_refused_with_a_message():
    with pytest.raises(prosody.ProsodyError, match="no voiced speech"):
        prosody.SpeakerStats.of(prosody.track(np.zeros(SR, np.float32), SR), "quiet.wav")
    with pytest.raises(ValueError, match="prosody mode"):
        prosody_features.window_features(prosody.track(voice(200.0), SR), 0, 1, mode="loud")


def test_smoothing_is_a_centred_moving_average():
    x = np.array([[0.0], [3.0], [0.0], [0.0]])
    assert smooth(x, 3)[:, 0].tolist() == pytest.approx([1.5, 1.0, 1.0, 0.0])
    assert smooth(x, 1) is x


def test_reader_reads_a_track_and_round_trips_its_file(tmp_path):
    torch.manual_seed(0)
    reader = EmotionReader(ReaderConfig(hop_s=0.25))
    track = reader.read(voice(200.0, seconds=4.0), SR)
    assert track.probabilities.shape == (len(track.times), len(EMOTIONS)) and len(track.times) == 9
    assert np.allclose(track.probabilities.sum(1), 1.0, atol=1e-5)
    assert ((track.intensity >= 0) & (track.intensity <= 1)).all()
    reader.save(tmp_path / "r")
    again = EmotionReader.load(tmp_path / "r")
    assert np.array_equal(again.read(voice(200.0, seconds=4.0), SR).probabilities, track.probabilities)
    with pytest.raises(CheckpointError, match="kind"):
        from emodiffusion.checkpoint import save_tensors
        save_tensors(tmp_path / "x", {"a": torch.zeros(1)}, kind="something-else")
        EmotionReader.load(tmp_path / "x")


def test_reader_reads_under_bf16_autocast():
    """The speed benchmark's bf16 row runs the whole pipeline, reader included, under autocast."""
    torch.manual_seed(0)
    reader = EmotionReader(ReaderConfig(hop_s=0.25))
    plain = reader.read(voice(200.0, seconds=4.0), SR)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        track = reader.read(voice(200.0, seconds=4.0), SR)
    assert track.probabilities.dtype == np.float32 and np.allclose(track.probabilities.sum(1), 1.0, atol=1e-5)
    assert np.allclose(track.probabilities, plain.probabilities, atol=0.05)


def test_summary_line_names_each_stretch():
    p = np.zeros((4, 9), np.float32)
    p[:2, EMOTIONS.index("angry")] = 0.7
    p[:2, EMOTIONS.index("neutral")] = 0.3
    p[2:, EMOTIONS.index("neutral")] = 1.0
    tr = EmotionTrack(np.array([1.0, 1.5, 3.2, 3.7], np.float32), p, np.array([0.8, 0.8, 0.2, 0.2], np.float32))
    assert tr.summary() == "angry 0.70 (intensity 0.8), then neutral 1.00 (intensity 0.2) from 3.2 s"
    with pytest.raises(ValueError, match="emotion track"):
        EmotionTrack(tr.times, p[:3], tr.intensity)


def _tracker(pitch):
    if pitch == "praat":
        pytest.importorskip("parselmouth")
    return pitch


@pytest.mark.parametrize("pitch", prosody.PITCH_TRACKERS)
def test_long_audio_is_tracked_in_blocks_with_the_whole_takes_values(pitch):
    """Blocks keep memory flat for long takes: energy and tilt are per frame, so equal; the pitch
    of each block sees a margin and the take's peak, so its frames equal the whole take's."""
    x = voice(180.0, seconds=9.0123)
    x[SR:SR + 400] *= 4.0   # a loud spot in the first block: the other blocks' voicing thresholds follow it
    whole, blocked = (prosody.track(x, SR, pitch=_tracker(pitch), block_s=b) for b in (prosody.TRACK_BLOCK_S, 2.0))
    assert len(blocked.f0) == len(whole.f0) == int(9.0123 / prosody.HOP_S)
    assert np.array_equal(blocked.energy, whole.energy) and np.array_equal(blocked.tilt, whole.tilt)
    assert np.array_equal(blocked.f0, whole.f0)
    with pytest.raises(ValueError, match="block_s"):
        prosody.track(x, SR, block_s=0.0)


LJ = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "speech" / "ljspeech"


@pytest.mark.skipif(not LJ.is_dir(), reason="needs ../shared/data/real (the LJ Speech clips)")
def test_block_edges_in_real_speech_leave_the_track_as_it_is():
    """The numpy tracker's path runs over the block's margins too, so a block edge inside a voiced
    stretch does not cut it: the 32 LJ clips end to end, in 7-s blocks, give the whole take's
    frames (with the path cut at each block's own edge, 3 of 22,174 frames differed)."""
    from emodiffusion.audio.loading import load_audio

    x = np.concatenate([load_audio(p, SR) for p in sorted(LJ.glob("LJ*.wav"))])
    assert np.array_equal(prosody.track(x, SR, block_s=7.0).f0, prosody.track(x, SR).f0)


def test_blocks_of_a_take_on_the_hop_grid_differ_by_at_most_half_a_hop():
    """Praat's tracker on a take of a whole number of hops: Praat's frames may fall half a hop
    (5 ms) from the block's, so pitch is read 5 ms apart there: near-equal values, voicing edges
    moved a frame. The numpy tracker reads each frame at its own time: equal."""
    x = voice(180.0, seconds=9.0)
    x[SR:SR + 400] *= 4.0
    assert np.array_equal(prosody.track(x, SR, block_s=2.0).f0, prosody.track(x, SR).f0)
    whole, blocked = (prosody.track(x, SR, pitch=_tracker("praat"), block_s=b) for b in (prosody.TRACK_BLOCK_S, 2.0))
    assert np.array_equal(blocked.energy, whole.energy)
    assert np.mean((blocked.f0 > 0) == (whole.f0 > 0)) >= 0.95
    both = (blocked.f0 > 0) & (whole.f0 > 0)
    step = np.abs(12 * np.log2(blocked.f0[both] / whole.f0[both]))
    assert np.mean(step < 0.5) >= 0.95


def test_spectra_taken_in_chunks_equal_the_spectra_of_the_whole_take(monkeypatch):
    """Energy and tilt are computed SPECTRUM_CHUNK frames at a time (fast on long takes); a frame's
    values must not depend on where a chunk starts, nor may a frame be lost at a chunk's edge."""
    x = voice(150.0, seconds=3.4567, seed=3)
    whole = prosody.track(x, SR)
    monkeypatch.setattr(prosody, "SPECTRUM_CHUNK", 7)
    chunked = prosody.track(x, SR)
    assert len(chunked.energy) == len(whole.energy) == len(whole.f0)
    assert np.array_equal(chunked.energy, whole.energy) and np.array_equal(chunked.tilt, whole.tilt)


@pytest.mark.parametrize("args", [["--f0-shift", "6"], ["--mode", "absolute", "--reference", "--f0-shift", "6"],
                                  ["--mode", "absolute", "--f0-shift", "-1"],
                                  ["--mode", "absolute", "--f0-shift", "6", "--shift-copies", "0"]])
def test_the_reader_recipe_refuses_an_f0_shift_that_would_cancel_or_break(args, capsys):
    """A whole-take F0 shift cancels in features taken relative to the take and breaks the tie to a
    reference clip: refused by name before any corpus is read."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    import train_emotion_reader

    with pytest.raises(SystemExit) as e:
        train_emotion_reader.main(["--corpus", "/no/such/corpus", *args])
    assert e.value.code == 2 and "--f0-shift" in capsys.readouterr().err


def test_the_syllable_count_equals_its_frame_by_frame_definition():
    """prosody_features._count_peaks visits only the contour's local maxima; it must count exactly what a
    walk over every frame counts (plateaus, ties and empty windows included)."""
    def walk(env, min_rise_db=3.0):
        if len(env) < 3:
            return 0
        s = np.convolve(env, np.ones(5) / 5, mode="same")
        peaks, low = 0, s[0]
        for i in range(1, len(s) - 1):
            low = min(low, s[i])
            if s[i] >= s[i - 1] and s[i] > s[i + 1] and s[i] - low >= min_rise_db:
                peaks, low = peaks + 1, s[i]
        return peaks

    rng = np.random.default_rng(0)
    for k in range(600):
        n = int(rng.integers(0, 300))
        env = np.cumsum(rng.normal(0, rng.uniform(0.5, 4), n)) if k % 3 else np.round(rng.normal(0, 5, n))
        assert prosody_features._count_peaks(env) == walk(env)


def test_a_reader_saved_before_the_numpy_tracker_reads_with_praat(tmp_path):
    """Readers trained on Praat's pitch have no "pitch" key in their sidecar: they must load as
    pitch = "praat" (their features came from it), new ones as what they were saved with."""
    import json

    EmotionReader(ReaderConfig()).save(tmp_path / "new")
    assert EmotionReader.load(tmp_path / "new").cfg.pitch == "autocorrelation"
    EmotionReader(ReaderConfig(pitch="praat")).save(tmp_path / "old")
    side = tmp_path / "old.json"
    meta = json.loads(side.read_text())
    del meta["config"]["pitch"]
    side.write_text(json.dumps(meta))
    assert EmotionReader.load(tmp_path / "old").cfg.pitch == "praat"
    with pytest.raises(ValueError, match="pitch"):
        ReaderConfig(pitch="yin").validate()


def test_a_praat_reader_without_parselmouth_says_what_to_install(monkeypatch):
    """Praat is an optional extra now: its absence must be an error naming the extra, not a
    silent "no voice" (the reader's caller turns ProsodyError into no reading)."""
    import sys

    monkeypatch.setitem(sys.modules, "parselmouth", None)
    with pytest.raises(ImportError, match=r"emodiffusion\[praat\]"):
        prosody.track(voice(200.0), SR, pitch="praat")
    with pytest.raises(ValueError, match="pitch"):
        prosody.track(voice(200.0), SR, pitch="yin")


def test_a_reader_file_with_a_bad_or_unusable_config_is_refused_by_name(tmp_path, monkeypatch):
    import importlib.util
    import json
    import re

    EmotionReader(ReaderConfig(pitch="praat")).save(tmp_path / "r")
    side = tmp_path / "r.json"
    meta = json.loads(side.read_text())
    for bad in ({**meta["config"], "pitch": "yin"}, None):
        side.write_text(json.dumps({**meta, "config": bad}))
        with pytest.raises(CheckpointError, match=re.escape(f"{tmp_path / 'r'}: field 'config'")):
            EmotionReader.load(tmp_path / "r")
    side.write_text(json.dumps(meta))
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "parselmouth" else real(name, *a))
    with pytest.raises(CheckpointError, match=r"emodiffusion\[praat\]"):
        EmotionReader.load(tmp_path / "r")


def test_a_coarser_track_step_keeps_the_pitch_and_the_take_and_its_reader_records_it(tmp_path):
    """track(hop_s=0.02): half the frames over the same duration, the same pitch; a reader with
    track_hop_s reads on that step, keeps it through its file, and one saved without the key
    (every reader before the option) reads on 10 ms."""
    import json

    x = voice(200.0, seconds=3.0, glide=0.0)
    fine, coarse = prosody.track(x, SR), prosody.track(x, SR, hop_s=0.02)
    assert (len(fine.f0), len(coarse.f0)) == (300, 150) and coarse.duration == pytest.approx(fine.duration)
    assert abs(np.median(12 * np.log2(coarse.f0[coarse.f0 > 0] / 200.0))) < 0.3
    assert np.mean(coarse.f0 > 0) == pytest.approx(np.mean(fine.f0 > 0), abs=0.05)
    i = prosody_features.FEATURE_NAMES.index("rate")   # syllables per second: 3 Hz gating on either step
    rates = [prosody_features.window_features(tr, 0.5, 2.5)[i] for tr in (fine, coarse)]
    assert rates[0] == pytest.approx(rates[1], rel=0.25) and 3.0 < rates[0] < 8.0   # per second of speech
    torch.manual_seed(0)
    reader = EmotionReader(ReaderConfig(track_hop_s=0.02))
    reader.save(tmp_path / "r")
    again = EmotionReader.load(tmp_path / "r")
    assert again.cfg.track_hop_s == 0.02
    assert np.array_equal(again.read(x, SR).probabilities, reader.read(x, SR).probabilities)
    side = tmp_path / "r.json"
    meta = json.loads(side.read_text())
    del meta["config"]["track_hop_s"]
    side.write_text(json.dumps(meta))
    assert EmotionReader.load(tmp_path / "r").cfg.track_hop_s == prosody.HOP_S


@pytest.mark.parametrize("hop", [0.0, 0.0123, 0.1, "0.02", True])
def test_a_bad_track_step_is_refused_by_name(hop):
    with pytest.raises(ValueError, match="track_hop_s"):
        ReaderConfig(track_hop_s=hop).validate()
    with pytest.raises(ValueError, match="hop_s"):
        prosody.track(voice(200.0, seconds=0.5), SR, hop_s=hop)


def test_each_windows_features_are_those_of_its_own_stretch_of_track():
    """windows_features computes the per-frame arrays once for the track: each window's row must
    be what that window's frames alone give (no frame of a neighbour in its F0 changes), and the
    slope the least-squares line's (np.polyfit's)."""
    x = np.concatenate([voice(150.0, seconds=2.0, glide=3.0), voice(230.0, seconds=2.0, seed=1)])
    for hop in (0.01, 0.02):
        tr = prosody.track(x, SR, hop_s=hop)
        take = prosody.SpeakerStats.of(tr)
        wins = prosody_features.reader_windows(tr.duration, 1.0, 0.35)
        rows = prosody_features.windows_features(tr, wins, mode="absolute", take=take)
        assert rows.shape == (len(wins), prosody_features.NUM_FEATURES) and len(wins) >= 8
        for (start, stop), row in zip(wins, rows):
            a, b = int(start / hop), int(round(stop / hop))
            alone = prosody.ProsodyTrack(tr.f0[a:b], tr.energy[a:b], tr.tilt[a:b], hop)
            assert np.allclose(row, prosody_features.window_features(alone, 0.0, (b - a) * hop, mode="absolute", take=take),
                               rtol=1e-9, atol=1e-9)
            voiced = tr.f0[a:b] > 0
            st = 12 * np.log2(tr.f0[a:b][voiced] / 100.0)
            slope = np.polyfit(np.flatnonzero(voiced) * hop, st, 1)[0]
            assert row[prosody_features.FEATURE_NAMES.index("f0_slope")] == pytest.approx(slope, rel=1e-9, abs=1e-9)


def _one_window_at_a_time(tr, windows, mode, speaker, take):
    """windows_features as a plain loop, one window's slices at a time (the reference)."""
    hop, rel = tr.hop_s, mode != "absolute"
    voiced_all = tr.f0 > 0
    semis = 12.0 * np.log2(np.maximum(tr.f0, 1e-6) / 100.0)
    speech_all = tr.energy > take.energy_max - prosody_features.SILENCE_DB
    out = np.zeros((len(windows), prosody_features.NUM_FEATURES))
    for row, (start, stop) in zip(out, windows):
        a, b = int(start / hop), max(int(start / hop) + 1, int(round(stop / hop)))
        en, tl, voiced, speech = tr.energy[a:b], tr.tilt[a:b], voiced_all[a:b], speech_all[a:b]
        if voiced.sum() >= 3:
            st = semis[a:b][voiced]
            row[0] = np.median(st) - (speaker.f0_median if rel else 0.0)
            row[1] = np.median(st) - take.f0_floor
            row[2] = st.std()
            row[3] = np.percentile(st, 90) - np.percentile(st, 10)
            row[4] = np.polyfit(np.flatnonzero(voiced) * hop, st, 1)[0]
            both = voiced[1:] & voiced[:-1]
            row[5] = np.abs(np.diff(semis[a:b]))[both].mean() if both.any() else 0.0
            row[7] = en[voiced].mean() - (speaker.energy_median if rel else 0.0)
            row[9] = tl[voiced].mean() - (speaker.tilt_median if mode == "normalised" else 0.0)
        elif mode == "absolute":
            row[0] = speaker.f0_median
        row[6] = voiced.mean()
        row[8] = en[speech].std() if speech.sum() > 1 else 0.0
        row[10] = prosody_features._count_peaks(en, width=prosody_features._smooth_frames(hop)) / max(speech.sum() * hop, 0.1)
        row[11] = 1.0 - speech.mean()
    return out


def test_windows_features_equal_one_window_at_a_time():
    """All windows at once (one gather, masked statistics) give what each window's own slices
    give with numpy's median, percentile, std and polyfit: windows of unequal length, one past the
    track's end, ones with fewer than 3 voiced frames, in every mode, with a reference speaker."""
    rng = np.random.default_rng(3)
    n, hop = 400, 0.02
    f0 = np.where(rng.random(n) < 0.6, 120 * 2 ** (rng.normal(0, 0.3, n)), 0.0)
    f0[100:160] = 0.0  # a pause: windows inside it have no voiced frame
    f0[200:203] = 150.0
    f0[196:200] = f0[203:207] = 0.0  # a window with exactly 3 voiced frames
    energy = rng.normal(-30, 8, n)
    energy[100:160] = -80.0
    tr = prosody.ProsodyTrack(f0, energy, rng.normal(-10, 3, n), hop)
    take = prosody.SpeakerStats.of(tr)
    other = prosody.SpeakerStats(f0_median=3.0, f0_floor=-2.0, energy_median=-25.0, tilt_median=-8.0, energy_max=-5.0)
    windows = (prosody_features.reader_windows(tr.duration, 2.0, 0.5)
               + [(2.2, 3.0), (3.9, 4.05), (3.93, 4.05), (4.0, 4.02), (4.0, 4.06), (7.5, 9.0), (0.0, 0.01), (3.0, 3.37)])
    voiced_counts = {int((f0[int(a / hop):int(round(b / hop))] > 0).sum()) for a, b in windows}
    assert {0, 1, 2, 3} <= voiced_counts and max(int(round(b / hop)) for _, b in windows) > n  # the cases named
    for mode in prosody_features.MODES:
        for speaker in (None, other):
            got = prosody_features.windows_features(tr, windows, mode=mode, speaker=speaker, take=take)
            want = _one_window_at_a_time(tr, windows, mode, speaker or take, take)
            assert np.allclose(got, want, rtol=1e-9, atol=1e-9), (mode, speaker, np.argwhere(~np.isclose(got, want)))
    with pytest.raises(ValueError, match="window 1 .* starts outside the track"):
        prosody_features.windows_features(tr, [(0.0, 1.0), (8.0, 9.0)], take=take)
    with pytest.raises(ValueError, match="window 0 .* starts outside the track"):
        prosody_features.windows_features(tr, [(-0.5, 1.0)], take=take)


def test_windows_features_are_the_same_a_chunk_at_a_time(monkeypatch):
    """Long takes are gathered WINDOW_CHUNK windows at a time: chunks of 3 give what one chunk gives."""
    rng = np.random.default_rng(5)
    n = 300
    tr = prosody.ProsodyTrack(np.where(rng.random(n) < 0.7, 150 * 2 ** rng.normal(0, 0.2, n), 0.0),
                              rng.normal(-30, 6, n), rng.normal(-10, 2, n), 0.02)
    windows = prosody_features.reader_windows(tr.duration, 1.0, 0.25)
    whole = prosody_features.windows_features(tr, windows, mode="absolute")
    monkeypatch.setattr(prosody_features, "WINDOW_CHUNK", 3)
    assert len(windows) > 3 * 5 and np.array_equal(prosody_features.windows_features(tr, windows, mode="absolute"), whole)


def test_a_reference_clip_is_tracked_as_the_reader_tracks(monkeypatch):
    """read_track with a reference: the neutral clip's levels come from a track with the reader's
    own pitch tracker and step (else its levels would be on another scale), and they move the
    normalised reading."""
    from emodiffusion.models.emotion_reader import read_track

    torch.manual_seed(0)
    reader = EmotionReader(ReaderConfig(mode="normalised", track_hop_s=0.02))
    take, ref = voice(240.0, seconds=3.0), voice(120.0, seconds=3.0, seed=1)
    steps, tracked = [], prosody.track
    monkeypatch.setattr(prosody, "track", lambda *a, **k: steps.append((k.get("hop_s"), k.get("pitch"))) or tracked(*a, **k))
    alone = read_track(reader, take, SR)
    with_ref = read_track(reader, take, SR, reference=ref)
    assert steps == [(0.02, "autocorrelation")] * 3
    assert not np.allclose(alone.probabilities, with_ref.probabilities)
