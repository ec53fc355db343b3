"""Streamed against offline generation on the real-speech lip-sync benchmark (issue 15's target:
AUC within 0.01 of offline generation of the same audio).

    .venv/bin/python benchmarks/stream_lipsync.py [--steps 2] [--threads 1]

Both rows: the shipped checkpoint, DDIM at ``--steps`` (the stream's default sampler and steps),
seed 0; the stream gets the audio in 20 ms chunks with its default 200 ms look-ahead
(``emodiffusion.stream.StreamPredictor``). Scored by emodiffusion.lipsync on clean audio, noise
and reverb. Writes benchmarks/results/stream_lipsync.{md,json}.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402

from emodiffusion import fileio  # noqa: E402
from emodiffusion.lipsync import CONTRASTS, aligned_clips, format_markdown, run_benchmark  # noqa: E402
from emodiffusion.pipeline import DEFAULT_CHECKPOINT, EmoDiffusionPipeline  # noqa: E402
from emodiffusion.stream import DEFAULT_STREAM_SAMPLER, StreamPredictor  # noqa: E402

CHUNK = 320  # 20 ms at 16 kHz


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "real" / "speech")
    ap.add_argument("--steps", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "stream_lipsync")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    clips = aligned_clips(args.data, ROOT / "benchmarks" / "results" / "real_speech_alignments")
    pipe = EmoDiffusionPipeline.from_pretrained(DEFAULT_CHECKPOINT)
    pipe.settings.sampler, pipe.settings.steps = DEFAULT_STREAM_SAMPLER, args.steps
    predictors = {f"offline, {DEFAULT_STREAM_SAMPLER} {args.steps} steps (seed 0)": pipe,
                  f"streamed, {DEFAULT_STREAM_SAMPLER} {args.steps} steps, 20 ms chunks (seed 0)":
                      StreamPredictor(pipe, chunk=CHUNK, steps=args.steps)}
    rows, seconds = [], {}
    for name, predictor in predictors.items():
        t0 = time.perf_counter()
        rows.append((name, run_benchmark(predictor, clips, seed=0)))
        seconds[name] = round(time.perf_counter() - t0, 1)
        print(f"{name}: {seconds[name]} s", flush=True)
    (_, off), (_, st) = rows
    diffs = {cond: [st[cond][c.name]["lag0"] - off[cond][c.name]["lag0"] for c in CONTRASTS] for cond in off}
    worst = max(abs(d) for v in diffs.values() for d in v)
    load = os.getloadavg()
    head = (f"Machine: {platform.machine()}, {os.cpu_count()} cores, {args.threads} torch thread(s), load average "
            f"{load[0]:.1f} at the end; {len(clips)} real clips; command: "
            f"`.venv/bin/python benchmarks/stream_lipsync.py --steps {args.steps} --threads {args.threads}`. "
            f"Largest |streamed - offline| lag-0 AUC over contrasts and conditions: {worst:.3f} "
            f"(target <= 0.01).\n\n")
    fileio.write_text(args.out.with_suffix(".md"), head + format_markdown(rows), overwrite=True)
    fileio.write_json(args.out.with_suffix(".json"), {"rows": dict(rows), "auc_differences": diffs,
                                                      "largest_difference": worst, "seconds": seconds, "load": load},
                      overwrite=True)
    print(head + format_markdown(rows))


if __name__ == "__main__":
    main()
