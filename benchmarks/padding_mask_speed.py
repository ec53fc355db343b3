"""The shipped pipeline with and without the eval-mode drop of an all-valid padding mask.

    .venv/bin/python benchmarks/padding_mask_speed.py [--seconds 10] [--rounds 9] [--threads 2]
        [--out benchmarks/results/padding_mask_speed]

In eval mode the skip transformers pass no key padding mask when nothing is padded
(``layers._SkipStack._key_padding``), so PyTorch runs its fused inference kernels. This times the
face (``predict``, emotion not read) on the speed table's test signal both ways, the two
interleaved round by round in one process (so a slow stretch of a shared machine hits both), and
reports the median of each, their ratio, and the largest change in the blendshapes.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from animate_speed import test_signal  # noqa: E402
from emodiffusion import fileio  # noqa: E402
from interleaved import interleaved_times, speed_meta  # noqa: E402  (benchmarks/, the script's own folder)
from emodiffusion.models import layers  # noqa: E402
from emodiffusion.pipeline import DEFAULT_CHECKPOINT, EmoDiffusionPipeline  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--rounds", type=int, default=9)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "padding_mask_speed")
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    pipe = EmoDiffusionPipeline.from_pretrained(DEFAULT_CHECKPOINT)
    audio = test_signal(a.seconds)
    frames = int(round(a.seconds * pipe.fps))
    dropping = layers._SkipStack._key_padding
    variants = {"mask kept (before)": lambda self, mask: layers.padding_mask(mask), "mask dropped (shipped)": dropping}
    load_before = os.getloadavg()[0]

    def face(fn):  # the face with one way of taking the mask
        layers._SkipStack._key_padding = fn
        return np.asarray(pipe.predict(audio, frames, seed=0))
    try:
        out = {name: face(fn) for name, fn in variants.items()}  # warm-up, and the outputs compared
        times, med = interleaved_times({name: (lambda fn=fn: face(fn)) for name, fn in variants.items()}, a.rounds,
                                       warm_up=False)
    finally:
        layers._SkipStack._key_padding = dropping
    kept, dropped = med["mask kept (before)"], med["mask dropped (shipped)"]
    diff = float(np.abs(out["mask kept (before)"] - out["mask dropped (shipped)"]).max())
    meta = speed_meta(a.threads, load_before, seconds_of_audio=a.seconds, rounds=a.rounds)
    text = (f"# The all-valid padding mask dropped in eval mode\n\n`python benchmarks/padding_mask_speed.py "
            f"--seconds {a.seconds:g} --rounds {a.rounds} --threads {a.threads}` on {meta['date']} ({meta['machine']}, "
            f"{a.threads} thread(s); load average {load_before:.2f} before, {meta['load_average_1min']['after']:.2f} "
            f"after). The face of {a.seconds:g} s of speech (emotion not read), median of {a.rounds} interleaved rounds.\n\n"
            f"| | seconds |\n|---|---|\n| mask kept (before) | {kept:.4f} |\n| mask dropped (shipped) | {dropped:.4f} |\n\n"
            f"Ratio {dropped / kept:.3f}; largest change in any blendshape value {diff:.1e}.\n")
    fileio.write_result_files(a.out, {"meta": meta, "seconds": times, "median": med,
                                      "ratio_dropped_to_kept": dropped / kept, "max_abs_change": diff}, text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
