"""Seconds per 4 s crop for each training augmentation effect alone (one thread).

    .venv/bin/python benchmarks/augment_speed.py CORPUS [--clips 10]

Times ``augment_clip`` with one effect at probability 1 on the first clips of CORPUS's train
split (cut to 4 s), and prints the mean per effect with the load average seen.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emodiffusion.audio.augment import AugmentConfig, augment_clip  # noqa: E402
from emodiffusion.data.corpus import Corpus  # noqa: E402

EFFECTS = ("noise", "reverb", "gain", "tilt", "speed", "band", "pitch", "formant")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("corpus", type=Path)
    ap.add_argument("--clips", type=int, default=10)
    args = ap.parse_args()
    torch.set_num_threads(1)
    corpus = Corpus(args.corpus)
    clips = []
    for rec in corpus.split("train")[:args.clips]:
        audio = torch.from_numpy(corpus.load_audio(rec))[:64000]
        clips.append((audio, torch.from_numpy(corpus.load_blendshapes(rec))[:100]))
    load = os.getloadavg()[0]
    for effect in EFFECTS:
        cfg = AugmentConfig(enabled=True, **{f"{e}_prob": float(e == effect) for e in EFFECTS})
        g = torch.Generator().manual_seed(0)
        t0 = time.perf_counter()
        for audio, bs in clips:
            augment_clip(audio, bs, cfg, g)
        print(f"{effect}: {(time.perf_counter() - t0) / len(clips):.3f} s per 4 s crop")
    print(f"{len(clips)} clips, 1 thread, {os.cpu_count()} CPUs, load average {load:.1f} -> {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
