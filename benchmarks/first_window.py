"""Does the first generation window differ in kind from the others? (issue 13, the first-window problem)

    .venv/bin/python benchmarks/first_window.py [--checkpoint DIR] [--emotions sad,auto] [--guidance 1,2,3]
        [--seeds 4] [--clips LJ001-0003,jfk] [--shift]

For long real clips (../shared/data/real/speech: LJ001-0003, jfk.flac), each --emotion and
classifier-free guidance scale and seed: the upper-face mean of each window as the pipeline cut
it, whether the first window's mean lies within the later windows' min-max, and whether the first
window looks surprised (browOuterUp mean above 0.2, the later windows' mean being about 0.02).
``--shift`` also runs each clip with 2 s of its own later speech put in front, to tell a cause in
the window's position (padding, the start) from one in the audio it holds.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emodiffusion.audio.loading import SAMPLE_RATE, load_audio  # noqa: E402
from emodiffusion.blendshapes import DEFAULT_REGIONS, MODEL_51  # noqa: E402
from emodiffusion.pipeline import DEFAULT_CHECKPOINT  # noqa: E402
from emodiffusion.pipeline import EmoDiffusionPipeline  # noqa: E402
from emodiffusion.pipeline import plan_windows  # noqa: E402

SPEECH = ROOT.parent / "shared" / "data" / "real" / "speech"
CLIPS = {"LJ001-0003": SPEECH / "ljspeech" / "LJ001-0003.wav", "jfk": SPEECH / "misc" / "jfk.flac"}
UPPER = list(DEFAULT_REGIONS.upper)
BROW_OUTER = [MODEL_51.index("browOuterUpLeft"), MODEL_51.index("browOuterUpRight")]


def window_means(pipe, audio, emotion, guidance, seed):
    v = pipe(audio, SAMPLE_RATE, emotion=None if emotion == "none" else emotion, seed=seed,
             guidance_scale=guidance).values
    wins = plan_windows(len(v), pipe.settings.window_frames, pipe.settings.overlap_frames)
    upper = [float(v[w.start:w.stop][:, UPPER].mean()) for w in wins]
    brow = [float(v[w.start:w.stop][:, BROW_OUTER].mean()) for w in wins]
    return upper, brow


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    ap.add_argument("--emotions", default="sad,auto")
    ap.add_argument("--guidance", default="1,2,3")
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--clips", default="LJ001-0003,jfk")
    ap.add_argument("--shift", action="store_true")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    pipe = EmoDiffusionPipeline.from_pretrained(a.checkpoint)
    print("| clip | --emotion | guidance | first window within later min-max (of seeds) | first window surprised (of seeds) "
          "| browOuterUp first / later windows (mean over seeds) |")
    print("|---|---|---|---|---|---|")
    for clip in a.clips.split(","):
        audio = load_audio(CLIPS[clip], SAMPLE_RATE)
        variants = [(clip, audio)]
        if a.shift:
            variants.append((clip + " with 2 s of its own speech in front",
                             np.concatenate([audio[2 * SAMPLE_RATE:4 * SAMPLE_RATE], audio])))
        for name, x in variants:
            for emotion in a.emotions.split(","):
                for g in (float(s) for s in a.guidance.split(",")):
                    within = surprised = 0
                    firsts, laters = [], []
                    for seed in range(a.seeds):
                        upper, brow = window_means(pipe, x, emotion, g, seed)
                        within += int(min(upper[1:]) <= upper[0] <= max(upper[1:]))
                        surprised += int(brow[0] > 0.2)
                        firsts.append(brow[0])
                        laters.append(float(np.mean(brow[1:])))
                    print(f"| {name} | {emotion} | {g:g} | {within}/{a.seeds} | {surprised}/{a.seeds} "
                          f"| {np.mean(firsts):.3f} / {np.mean(laters):.3f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
