"""Blinks per minute at temperature 1 and 0 (with and without the sampled blink track), and how far
the shipped checkpoint's raw output leaves 0..1, on real speech (docs/exports.md, "Blinks and clamping").

    python benchmarks/blinks_and_clamping.py [AUDIO ...]    (default: real clips in ../shared)
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emodiffusion.blendshapes import MODEL_51  # noqa: E402

REAL = ROOT.parent / "shared" / "data" / "real"
DEFAULT = [REAL / "speech/misc/jfk.flac", REAL / "livelinkface-speech/audio.wav",
           *sorted((REAL / "speech/ljspeech").glob("LJ*.wav"))[:4]]
EYES = [MODEL_51.index("eyeBlinkLeft"), MODEL_51.index("eyeBlinkRight")]


def closings(values: np.ndarray) -> int:
    """Blinks: the mean eyelid crossing 0.5 upwards."""
    eyes = values[:, EYES].mean(axis=1)
    return int(np.sum((eyes[1:] >= 0.5) & (eyes[:-1] < 0.5)))


def main(paths: list[Path]) -> None:
    from emodiffusion.cli.animate import CLAMP_NOTE_BEYOND, DEFAULT_CHECKPOINT
    from emodiffusion.pipeline import EmoDiffusionPipeline

    torch.set_num_threads(1)
    pipe = EmoDiffusionPipeline.from_pretrained(DEFAULT_CHECKPOINT)
    raw: list[np.ndarray] = []
    clip = np.clip

    def spy(a, lo, hi, *args, **kw):   # the pipeline's clamp: keep what it was given
        if lo == 0.0 and hi == 1.0 and getattr(a, "ndim", 0) == 2 and a.shape[1] == 51:
            raw.append(np.array(a))
        return clip(a, lo, hi, *args, **kw)

    np.clip = spy
    totals = {k: [0, 0.0] for k in ("T=1", "T=0", "T=0 sampled blinks")}
    print(f"| clip | s | {' | '.join(f'blinks/min {k}' for k in totals)} | outside 0..1 | beyond 0.01 | "
          f"beyond {CLAMP_NOTE_BEYOND:g} | max excess |")
    print("|---|---|---|---|---|---|---|---|---|")
    for path in paths:
        cells, t0 = [], time.time()
        for key, temperature, sampled in (("T=1", 1.0, False), ("T=0", 0.0, False), ("T=0 sampled blinks", 0.0, True)):
            raw.clear()
            anim = pipe(path, seed=0, temperature=temperature, sampled_blinks=sampled)
            minutes = anim.frames / anim.fps / 60
            n = closings(anim.values)
            totals[key][0] += n
            totals[key][1] += minutes
            cells.append(f"{n / minutes:.1f}")
            if key == "T=1":
                excess = np.maximum(-raw[0], raw[0] - 1.0)
                seconds = anim.duration
        out = [f"{np.mean(excess > 0):.1%}", f"{np.mean(excess > 0.01):.2%}",
               f"{np.mean(excess > CLAMP_NOTE_BEYOND):.3%}", f"{excess.max():.3f}"]
        print(f"| {path.name} | {seconds:.1f} | {' | '.join(cells)} | {' | '.join(out)} |", flush=True)
        print(f"  ({time.time() - t0:.0f} s)", file=sys.stderr)
    print("| all | | " + " | ".join(f"{n / m:.1f}" for n, m in totals.values()) + " | | | | |")


if __name__ == "__main__":
    main([Path(p) for p in sys.argv[1:]] or DEFAULT)
