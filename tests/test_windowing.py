import numpy as np
import pytest

from emodiffusion.silence import silence_gate
from emodiffusion.windows import Window, crossfade_weights, join_windows, plan_windows


def test_plan_covers_with_equal_windows():
    ws = plan_windows(250, 100, 25)
    assert ws[0] == Window(0, 100) and ws[-1].stop == 250
    assert all(w.length == 100 for w in ws)
    assert all(b.start < a.stop for a, b in zip(ws, ws[1:]))  # every pair overlaps
    assert plan_windows(60, 100, 25) == [Window(0, 60)]
    with pytest.raises(ValueError):
        plan_windows(0, 100, 25)
    with pytest.raises(ValueError):
        plan_windows(10, 100, 100)


def test_join_is_exact_inside_windows_and_blends_overlaps():
    ws = plan_windows(180, 100, 20)
    outs = [np.full((w.length, 2), float(i)) for i, w in enumerate(ws)]
    y = join_windows(ws, outs, 180)
    assert np.all(y[:ws[1].start] == 0) and np.all(y[ws[0].stop:] == 1)
    mid = y[ws[1].start:ws[0].stop, 0]
    assert np.all(np.diff(mid) > 0) and 0 < mid[0] < mid[-1] < 1


def test_no_seam_larger_than_inner_motion():
    """Windows that disagree: no jump at a join exceeds the largest change inside the windows."""
    rng = np.random.default_rng(0)
    T, L, O = 400, 100, 25
    ws = plan_windows(T, L, O)
    t = np.arange(T)
    outs = []
    for i, w in enumerate(ws):
        base = 0.5 + 0.3 * np.sin(2 * np.pi * t[w.start:w.stop] / 37.0)
        offset = rng.uniform(-0.15, 0.15)  # each window has its own upper-face "style"
        outs.append(np.stack([base + offset, base], axis=1))
    inner = max(np.abs(np.diff(o, axis=0)).max() for o in outs)
    y = join_windows(ws, outs, T)
    joins = sorted({w.start for w in ws[1:]} | {w.stop for w in ws[:-1]})
    jumps = [np.abs(y[j] - y[j - 1]).max() for j in joins if 0 < j < T]
    assert max(jumps) <= inner
    # whereas butting the windows together without a crossfade would show a jump
    hard = np.concatenate([outs[0][:ws[1].start]] + [o[:ws[k + 1].start - ws[k].start] if k + 1 < len(ws) else o
                                                      for k, o in enumerate(outs[1:], start=1)])
    assert np.abs(np.diff(hard, axis=0)).max() > inner


def test_crossfade_weights_symmetric():
    w = crossfade_weights(25)
    np.testing.assert_allclose(w + w[::-1], 1.0)
    assert 0 < w[0] < 0.01 and w.max() < 1


def test_silence_gate_closes_the_mouth_only_in_silence():
    frames = np.full((40, 51), 0.5, np.float32)
    env = np.full(40, 0.1)
    env[10:30] = 1e-5
    y = silence_gate(frames, env, mouth=[17, 18], ramp=2)
    assert np.all(y[13:27, 17] == 0) and np.all(y[:8, 17] == 0.5) and np.all(y[:, 0] == 0.5)
    assert 0 < y[10, 17] < 0.5  # ramp, not a jump
    loud = silence_gate(frames, np.full(40, 0.1), mouth=[17])
    np.testing.assert_array_equal(loud, frames)
