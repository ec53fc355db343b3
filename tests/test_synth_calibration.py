"""The performer's motion statistics against the real Live Link Face takes (needs ../shared)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from emodiffusion.data.synth import face_stats
from emodiffusion.data.synth.generate import SynthConfig, generate_corpus

ROOT = Path(__file__).resolve().parents[1]


def _calibration_module():
    spec = importlib.util.spec_from_file_location("calibrate_performer", ROOT / "benchmarks" / "calibrate_performer.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_blink_detector_counts_blinks_over_a_lowered_baseline():
    frames = np.zeros((250, 51))
    frames[:, [0, 7]] = 0.3                       # lids lowered all along: not blinks
    for start in (20, 100, 180):
        frames[start:start + 3, [0, 7]] = [[0.7, 0.7], [0.95, 0.95], [0.6, 0.6]]
    found = face_stats.blinks(frames, 25)
    assert [a for a, _, _ in found] == [20, 100, 180]
    assert all(0.04 <= d <= 0.2 for _, _, d in found)
    stats = face_stats.pool_stats([face_stats.clip_stats(frames, 25)])
    assert stats["blink_rate"] == pytest.approx(3 / (250 / 25 / 60))


def test_synthetic_motion_is_within_a_factor_of_1_5_of_real(shared_dir, tmp_path):
    cal = _calibration_module()
    real = cal.real_stats(shared_dir / "data" / "real" / "livelinkface-emotion")
    assert {"angry", "scared", "sad", "happy"} <= set(real)
    generate_corpus(tmp_path / "c", SynthConfig(clips=540, seed=0), workers=2)  # as the benchmark
    synth, neutral = cal.synth_stats(tmp_path / "c")
    rows = cal.calibrate(real, synth)
    motion = [r for r in rows if r["what"].split(",")[0] in
              ("blinks per minute", "blink duration (s)", "gaze shifts per minute", "brow speed (/s)")]
    assert len(motion) == 4 + 4
    failed = [r for r in rows if r.get("calibrated", True) and not r["ok"]]
    assert failed == [], failed
    assert len(neutral) > 0
