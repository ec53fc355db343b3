"""Blinks per minute at temperature 1 and 0 (with and without the sampled blink track), and how far
the shipped checkpoint's raw output leaves 0..1, on real speech (docs/exports.md, "Blinks and clamping").

    python benchmarks/blinks_and_clamping.py [AUDIO ...] [--out STEM]    (default: real clips in ../shared)

The shipped pipeline at its own settings (pipeline.json's sampler and steps), seed 0, one torch
thread. Writes STEM.md (the table, with the command, machine and load) and STEM.json: by default
benchmarks/results/blinks_and_clamping for the default clips; clips given are only printed
unless --out is given too.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from interleaved import speed_meta  # noqa: E402  (benchmarks/: the date, machine and load of a run)
from emodiffusion.blendshapes import MODEL_51  # noqa: E402

REAL = ROOT.parent / "shared" / "data" / "real"
DEFAULT = [REAL / "speech/misc/jfk.flac", REAL / "livelinkface-speech/audio.wav",
           *sorted((REAL / "speech/ljspeech").glob("LJ*.wav"))[:4]]
EYES = [MODEL_51.index("eyeBlinkLeft"), MODEL_51.index("eyeBlinkRight")]


def closings(values: np.ndarray) -> int:
    """Blinks: the mean eyelid crossing 0.5 upwards."""
    eyes = values[:, EYES].mean(axis=1)
    return int(np.sum((eyes[1:] >= 0.5) & (eyes[:-1] < 0.5)))


def main(argv=None) -> int:
    from emodiffusion import fileio
    from emodiffusion.cli.animate import CLAMP_NOTE_BEYOND, DEFAULT_CHECKPOINT
    from emodiffusion.pipeline import EmoDiffusionPipeline

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("audio", nargs="*", type=Path, help="audio files (default: the real clips in ../shared)")
    p.add_argument("--out", type=Path, default=None, help="results stem (default: benchmarks/results/"
                   "blinks_and_clamping for the default clips; print only for clips given)")
    a = p.parse_args(argv)
    paths = a.audio or DEFAULT
    out = a.out if a.out is not None or a.audio else ROOT / "benchmarks/results/blinks_and_clamping"
    torch.set_num_threads(1)
    t_start, load_before = time.time(), os.getloadavg()[0]
    pipe = EmoDiffusionPipeline.from_pretrained(DEFAULT_CHECKPOINT)
    raw: list[np.ndarray] = []
    clip = np.clip

    def spy(x, lo, hi, *args, **kw):   # the pipeline's clamp of [frames, 51] to 0..1: keep what it was given
        if np.isscalar(lo) and np.isscalar(hi) and (lo, hi) == (0.0, 1.0) and getattr(x, "ndim", 0) == 2 and x.shape[1] == 51:
            raw.append(np.array(x))
        return clip(x, lo, hi, *args, **kw)

    np.clip = spy
    totals = {k: [0, 0.0] for k in ("T=1", "T=0", "T=0 sampled blinks")}
    rows, result = [], {"clips": {}}
    for path in paths:
        cells, t0, clip_result = [], time.time(), {}
        for key, temperature, sampled in (("T=1", 1.0, False), ("T=0", 0.0, False), ("T=0 sampled blinks", 0.0, True)):
            raw.clear()
            anim = pipe(path, seed=0, temperature=temperature, sampled_blinks=sampled)
            minutes = anim.frames / anim.fps / 60
            n = closings(anim.values)
            totals[key][0] += n
            totals[key][1] += minutes
            cells.append(f"{n / minutes:.1f}")
            clip_result[f"blinks_per_min {key}"] = n / minutes
            if key == "T=1":
                excess = np.maximum(-raw[0], raw[0] - 1.0)
                seconds = anim.duration
        shares = [float(np.mean(excess > 0)), float(np.mean(excess > 0.01)), float(np.mean(excess > CLAMP_NOTE_BEYOND))]
        clip_result.update(seconds=seconds, outside=shares[0], beyond_001=shares[1], beyond_note=shares[2],
                           max_excess=float(excess.max()))
        result["clips"][path.name] = clip_result
        rows.append(f"| {path.name} | {seconds:.1f} | {' | '.join(cells)} | {shares[0]:.1%} | {shares[1]:.2%} | "
                    f"{shares[2]:.3%} | {excess.max():.3f} |")
        print(rows[-1], f"({time.time() - t0:.0f} s)", file=sys.stderr, flush=True)
    rows.append("| all | | " + " | ".join(f"{n / m:.1f}" for n, m in totals.values()) + " | | | | |")
    s = pipe.settings
    command = ("python benchmarks/blinks_and_clamping.py " + shlex.join(argv if argv is not None else sys.argv[1:])).strip()
    result.update(speed_meta(1, load_before, command=command, settings=f"{s.sampler} {s.steps} steps",
                             all={k: n / m for k, (n, m) in totals.items()}))
    md = "\n".join([
        "# Blinks and clamping on real speech", "",
        f"`{command}` on {result['date']} ({result['machine']}, one thread; the shipped pipeline at its settings, "
        f"{result['settings']}, seed 0; 1-minute load average {load_before:.1f} before, "
        f"{result['load_average_1min']['after']:.1f} after; {(time.time() - t_start) / 60:.1f} min). Blinks: the mean "
        "eyelid crossing 0.5 upwards. \"outside 0..1\" and the rest: the raw values of the temperature-1 run.", "",
        f"| clip | s | {' | '.join(f'blinks/min {k}' for k in totals)} | outside 0..1 | beyond 0.01 | "
        f"beyond {CLAMP_NOTE_BEYOND:g} | max excess |",
        "|---|---|---|---|---|---|---|---|---|", *rows, ""])
    if out is not None:
        fileio.write_result_files(out, result, md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
