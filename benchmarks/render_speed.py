"""Speed of the software preview: 10 s of animation on the built-in head, rendered and encoded.

Reports the median of several runs of (a) one frame rasterised at the chosen size and (b) the whole
``render_video`` (numpy rasteriser + libx264 + AAC through PyAV) for 250 frames at 25 fps with
10 s of audio.

    .venv/bin/python benchmarks/render_speed.py [--size 512] [--supersample 1] [--runs 3]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emodiffusion import fileio  # noqa: E402
from emodiffusion.blendshapes import MODEL_51  # noqa: E402
from emodiffusion.export.render import HeadRenderer, View, render_video  # noqa: E402

FPS = 25
SECONDS = 10


def talking_curves(frames: int) -> np.ndarray:
    """Jaw, lips, blinks and brows moving at speech-like rates."""
    t = np.arange(frames) / FPS
    v = np.zeros((frames, 51), np.float32)
    v[:, MODEL_51.index("jawOpen")] = 0.35 * (1 + np.sin(2 * np.pi * 4.0 * t)) / 2
    v[:, MODEL_51.index("mouthSmileLeft")] = v[:, MODEL_51.index("mouthSmileRight")] = 0.3 * (1 + np.sin(t)) / 2
    blink = (np.mod(t, 3.2) < 0.15).astype(np.float32)
    v[:, MODEL_51.index("eyeBlinkLeft")] = v[:, MODEL_51.index("eyeBlinkRight")] = blink
    v[:, MODEL_51.index("browInnerUp")] = 0.4 * (1 + np.sin(0.7 * t)) / 2
    return v


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--supersample", type=int, default=1)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    view = View(size=args.size, supersample=args.supersample)
    frames = FPS * SECONDS
    values = talking_curves(frames)

    renderer = HeadRenderer(view)
    renderer.frame(values[0])                     # warm-up (builds the head)
    per_frame = []
    for k in range(0, frames, 10):
        start = time.perf_counter()
        renderer.frame(values[k])
        per_frame.append(time.perf_counter() - start)

    whole = {1: [], 2: []}
    with tempfile.TemporaryDirectory() as tmp:
        wav = Path(tmp) / "speech.wav"
        sr = 16000
        t = np.arange(sr * SECONDS) / sr
        fileio.write_wav(wav, (0.2 * np.sin(2 * np.pi * 180 * t)).astype(np.float32), sr)
        for run in range(args.runs):
            for workers in (1, 2):  # interleaved, so both see the same machine load
                out = Path(tmp) / f"preview{run}-{workers}.mp4"
                start = time.perf_counter()
                render_video(values, FPS, out, audio=wav, view=view, workers=workers)
                whole[workers].append(time.perf_counter() - start)
                size_bytes = out.stat().st_size

    frame_ms = statistics.median(per_frame) * 1000
    total_1, total_s = statistics.median(whole[1]), statistics.median(whole[2])
    print(f"machine: {platform.processor() or platform.machine()}, {len(__import__('os').sched_getaffinity(0))} cores")
    print(f"view: {args.size}x{args.size}, supersample {args.supersample}")
    print(f"one frame rasterised: median {frame_ms:.0f} ms over {len(per_frame)} frames")
    print(f"render_video, {frames} frames ({SECONDS} s) + audio, 1 worker: median {total_1:.1f} s over {args.runs} runs")
    print(f"render_video, {frames} frames ({SECONDS} s) + audio, 2 workers: median {total_s:.1f} s over {args.runs} runs "
          f"({SECONDS / total_s:.2f}x real time; {total_1 / total_s:.2f}x faster than 1 worker), {size_bytes} bytes")
    print(f"load average during the runs: {__import__('os').getloadavg()}")


if __name__ == "__main__":
    main()
