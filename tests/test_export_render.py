"""The software rasteriser and the MP4 preview of the built-in head."""

from __future__ import annotations

import numpy as np
import pytest

from emodiffusion.blendshapes import MODEL_51
from emodiffusion.export.render import BACKGROUND, HeadRenderer, View, rasterize, render_video
from emodiffusion.fileio import OutputExistsError

RED, GREEN = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)


def _triangle(z, color, offset=0.0):
    pts = np.array([[-0.5 + offset, -0.5, z], [0.5 + offset, -0.5, z], [0.0, 0.5, z]])   # counter-clockwise
    return pts, np.array([color] * 3), np.array([[0, 1, 2]])


def test_rasterize_fills_the_triangle_only():
    pts, col, tri = _triangle(0.0, RED)
    img = rasterize(pts, col, tri, 64, 50.0)
    assert np.allclose(img[32, 32], RED)                   # centre of the picture: inside
    assert np.allclose(img[2, 2], BACKGROUND)              # corner: outside
    covered = np.all(np.isclose(img, RED), axis=-1).mean()
    assert abs(covered - (50 * 50 / 2) / 64**2) < 0.03     # area of the triangle in pixels


def test_rasterize_keeps_the_nearest_and_culls_back_faces():
    a_pts, a_col, a_tri = _triangle(0.0, RED)
    b_pts, b_col, b_tri = _triangle(0.1, GREEN, offset=0.2)              # nearer the camera (+z)
    pts, col = np.concatenate([a_pts, b_pts]), np.concatenate([a_col, b_col])
    for tris in (np.concatenate([a_tri, b_tri + 3]), np.concatenate([b_tri + 3, a_tri])):  # order must not matter
        img = rasterize(pts, col, tris, 64, 50.0)
        assert np.allclose(img[32, 36], GREEN)
    back = rasterize(a_pts, a_col, a_tri[:, ::-1], 64, 50.0)               # clockwise: facing away
    assert np.allclose(back, BACKGROUND)
    inside = rasterize(a_pts, a_col, a_tri[:, ::-1], 64, 50.0, back_color=(0.0, 0.0, 1.0))
    assert np.allclose(inside[32, 32], (0.0, 0.0, 1.0))


def test_head_frame_changes_where_the_face_moves():
    renderer = HeadRenderer(View(size=128, yaw_deg=0.0, pitch_deg=0.0))
    rest = renderer.frame(np.zeros(51)).astype(int)
    assert rest.shape == (128, 128, 3) and rest.dtype != np.float64
    w = np.zeros(51)
    w[MODEL_51.index("jawOpen")] = 1.0
    open_jaw = renderer.frame(w).astype(int)
    changed = np.abs(open_jaw - rest).sum(axis=-1) > 30
    rows = np.flatnonzero(changed.any(axis=1))
    assert len(rows) > 5
    assert rows.min() > 64                       # only below the picture's middle (the eyes stay)
    w[:] = 0
    w[MODEL_51.index("eyeBlinkLeft")] = 1.0
    blink = np.abs(renderer.frame(w).astype(int) - rest).sum(axis=-1) > 30
    cols = np.flatnonzero(blink.any(axis=0))
    assert len(cols) and cols.min() > 64          # the character's left is the picture's right


def test_render_video_has_frames_and_audio(tmp_path):
    import av
    import soundfile as sf

    sr = 16000
    sf.write(tmp_path / "speech.wav", (0.1 * np.sin(np.arange(sr // 2) / sr * 2 * np.pi * 200)).astype(np.float32), sr)
    values = np.zeros((12, 51), np.float32)
    values[:, MODEL_51.index("jawOpen")] = np.linspace(0, 1, 12)
    out = tmp_path / "preview.mp4"
    render_video(values, 25, out, audio=tmp_path / "speech.wav", view=View(size=64))
    with av.open(str(out)) as container:
        video = container.streams.video[0]
        assert video.codec_context.name == "h264" and (video.width, video.height) == (64, 64)
        assert len(container.streams.audio) == 1 and container.streams.audio[0].codec_context.name == "aac"
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    assert len(frames) == 12
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).max() > 40     # the jaw opened
    with pytest.raises(OutputExistsError):
        render_video(values, 25, out, view=View(size=64))


def test_render_refuses_bad_input(tmp_path):
    with pytest.raises(ValueError, match="even"):
        HeadRenderer(View(size=63))
    bad = np.zeros((5, 51), np.float32)
    bad[2, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        render_video(bad, 25, tmp_path / "x.mp4", view=View(size=32))
    assert not (tmp_path / "x.mp4").exists()


def test_parallel_frames_equal_serial_frames():
    from emodiffusion.export.render import View, frames

    rng = np.random.default_rng(1)
    values = rng.uniform(0, 1, (6, 51)).astype(np.float32)
    view = View(size=64, supersample=1)
    serial = list(frames(values, view, workers=1))
    parallel = list(frames(values, view, workers=2))
    assert len(parallel) == 6
    for a, b in zip(serial, parallel):
        np.testing.assert_array_equal(a, b)


def _render_in_thread(tmp_path, frames, size, kill_a_worker=False):
    """render_video with 2 workers in a thread (a hang must fail the test, not stall it): its error."""
    import multiprocessing as mp
    import os
    import signal
    import threading
    import time

    errors = []

    def run():
        try:
            render_video(np.zeros((frames, len(MODEL_51)), np.float32), 25, tmp_path / "v.mp4",
                         view=View(size=size), workers=2)
        except Exception as exc:  # noqa: BLE001 - handed to the test
            errors.append(exc)

    job = threading.Thread(target=run, daemon=True)
    job.start()
    if kill_a_worker:
        deadline = time.time() + 60
        while not mp.active_children() and time.time() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)                      # let the workers start rendering
        os.kill(mp.active_children()[0].pid, signal.SIGKILL)
    job.join(60)
    assert not job.is_alive(), "the render did not end"
    assert not (tmp_path / "v.mp4").exists()
    return errors[0] if errors else None


def test_a_bad_size_with_several_workers_ends_with_the_message(tmp_path):
    """Before: each spawned worker failed in its initializer and the pool restarted it for ever."""
    error = _render_in_thread(tmp_path, 40, 333)
    assert "view size must be an even number >= 16, got 333" in str(error)


def test_a_killed_worker_ends_the_render_with_an_error(tmp_path):
    from emodiffusion.export.render import RenderError

    error = _render_in_thread(tmp_path, 4000, 32, kill_a_worker=True)
    assert isinstance(error, RenderError) and "worker process died" in str(error)
