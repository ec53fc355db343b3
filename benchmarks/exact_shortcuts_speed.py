"""The shipped pipeline with and without each of its exact inference shortcuts, timed in one process.

    .venv/bin/python benchmarks/exact_shortcuts_speed.py [--change padding-mask last-block-rows
        position-tables last-block-rows+position-tables] [--seconds 10] [--rounds 9] [--threads 2]
        [--out benchmarks/results/exact_shortcuts_speed]

The shortcuts change no result but by float rounding; the first two run only while generating
(``layers.inference_kernels``, eval mode), the third everywhere (the cached table is the one
computed for its key, bit for bit):
- ``padding-mask``: no all-valid key padding mask is passed, so PyTorch runs its fused kernels
  (``layers._SkipStack._key_padding``);
- ``last-block-rows``: the denoiser's last block computes only the z tokens' rows, the only ones
  read out (``layers._first_rows``);
- ``position-tables``: the sinusoidal position tables are kept per (offset, length) instead of
  recomputed on every call (``layers.SinusoidalPositionalEncoding``).

The face (``predict``: the emotion is not read) of the speed table's test signal is timed as
shipped and with each named shortcut undone (``a+b``: both at once), all interleaved round by round (so a slow stretch of
a shared machine hits every variant); reported: each median, its ratio to the shipped one, and the
largest change in any blendshape value. ``--change padding-mask`` alone is the successor of
``benchmarks/padding_mask_speed.py`` (``benchmarks/results/padding_mask_speed.md``), timed against
today's pipeline, the later shortcuts on.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from pathlib import Path
from unittest import mock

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


def _every_mask(self, mask):
    return layers.padding_mask(mask)


_encoder_forward = layers.SkipTransformerEncoder.forward


def _every_row(self, x, mask=None, attn_mask=None, keep=None):
    return _encoder_forward(self, x, mask, attn_mask)


def _fresh_table(self, x, offset=0):
    pos = torch.arange(offset, offset + x.shape[1], device=x.device)
    return x + layers.sinusoidal_table(pos, self.dim).to(x.dtype)


# each shortcut undone: the code as it ran before the shortcut
UNDO = {"padding-mask": lambda: mock.patch.object(layers._SkipStack, "_key_padding", _every_mask),
        "last-block-rows": lambda: mock.patch.object(layers.SkipTransformerEncoder, "forward", _every_row),
        "position-tables": lambda: mock.patch.object(layers.SinusoidalPositionalEncoding, "forward", _fresh_table)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--change", nargs="+", default=sorted(UNDO), help=f"of {', '.join(sorted(UNDO))}; a+b undoes both")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--rounds", type=int, default=9)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "exact_shortcuts_speed")
    a = p.parse_args(argv)
    for change in a.change:
        unknown = [c for c in change.split("+") if c not in UNDO]
        if unknown:
            p.error(f"--change {change}: unknown {', '.join(unknown)}; known: {', '.join(sorted(UNDO))}")
    torch.set_num_threads(a.threads)
    pipe = EmoDiffusionPipeline.from_pretrained(DEFAULT_CHECKPOINT)
    audio = test_signal(a.seconds)
    frames = int(round(a.seconds * pipe.fps))
    load_before = os.getloadavg()[0]

    def face(undo=None):
        with contextlib.ExitStack() as stack:
            for c in undo.split("+") if undo else ():
                stack.enter_context(UNDO[c]())
            return np.asarray(pipe.predict(audio, frames, seed=0))
    variants = {"shipped": None, **{f"without {c}": c for c in a.change}}
    out = {name: face(undo) for name, undo in variants.items()}  # warm-up, and the outputs compared
    times, med = interleaved_times({name: (lambda u=undo: face(u)) for name, undo in variants.items()}, a.rounds,
                                   warm_up=False)
    diff = {name: float(np.abs(out[name] - out["shipped"]).max()) for name in variants}
    meta = speed_meta(a.threads, load_before, seconds_of_audio=a.seconds, rounds=a.rounds)
    rows = "".join(f"| {name} | {med[name]:.4f} | {med[name] / med['shipped']:.3f} | {diff[name]:.1e} |\n"
                   for name in variants)
    text = (f"# Exact inference shortcuts, each undone\n\n`python benchmarks/exact_shortcuts_speed.py --change "
            f"{' '.join(a.change)} --seconds {a.seconds:g} --rounds {a.rounds} --threads {a.threads}` on {meta['date']} "
            f"({meta['machine']}, {a.threads} thread(s); load average {load_before:.2f} before, "
            f"{meta['load_average_1min']['after']:.2f} after). The face of {a.seconds:g} s of speech (emotion not "
            f"read), median of {a.rounds} interleaved rounds.\n\n"
            f"| variant | seconds | x shipped | largest change in a blendshape value |\n|---|---|---|---|\n{rows}")
    fileio.write_result_files(a.out, {"meta": meta, "seconds": times, "median": med,
                                      "ratio_to_shipped": {k: med[k] / med["shipped"] for k in variants},
                                      "max_abs_change": diff}, text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
