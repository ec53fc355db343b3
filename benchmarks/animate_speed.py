"""Time to animate 10 s of speech: audio encoding and sampling apart, 50 and 10 DDIM steps.

    .venv/bin/python benchmarks/animate_speed.py [--checkpoint DIR] [--runs 5] [--seconds 10]

Median of ``--runs`` runs after one warm-up, on a fixed eSpeak-like test signal; the ratio of the
10-step to the 50-step run is measured in the same process.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from emodiffusion import fileio
from emodiffusion.pipeline import DEFAULT_CHECKPOINT
from emodiffusion.pipeline import EmoDiffusionPipeline


def test_signal(seconds: float, sr: int = 16000) -> np.ndarray:
    t = np.arange(int(seconds * sr)) / sr
    syllables = (np.sin(2 * np.pi * 3.0 * t) > -0.2).astype(np.float32)
    return (0.3 * np.sin(2 * np.pi * (140 + 30 * np.sin(2 * np.pi * 0.5 * t)) * t) * syllables).astype(np.float32)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/animate_speed.json"))
    a = p.parse_args(argv)
    pipe = EmoDiffusionPipeline.from_pretrained(a.checkpoint)
    audio = test_signal(a.seconds)
    tensor = torch.from_numpy(audio)[None]
    enc = pipe.model.audio_encoder.eval()

    def encode():
        with torch.no_grad():
            enc(tensor)

    def whole(steps):
        pipe(audio, 16000, steps=steps, seed=0, sampler="ddim")  # DDIM whatever the checkpoint default

    def median(fn, *args) -> float:
        fn(*args)  # warm-up
        times = []
        for _ in range(a.runs):
            t0 = time.perf_counter()
            fn(*args)
            times.append(time.perf_counter() - t0)
        return statistics.median(times)

    res = {"audio_seconds": a.seconds, "runs": a.runs, "threads": torch.get_num_threads(),
           "machine": platform.machine(), "encode_s": median(encode)}
    for steps in (50, 10):
        res[f"total_{steps}_steps_s"] = median(whole, steps)
        res[f"sampling_{steps}_steps_s"] = res[f"total_{steps}_steps_s"] - res["encode_s"]
    res["ratio_10_to_50"] = res["total_10_steps_s"] / res["total_50_steps_s"]
    fileio.write_json(a.out, res, overwrite=True)
    for k, v in res.items():
        print(f"{k}: {v:.3f}" if isinstance(v, float) else f"{k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
