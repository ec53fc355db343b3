"""The shipped checkpoint on the real-speech lip-sync benchmark under each sampler setting.

    .venv/bin/python benchmarks/sampler_lipsync.py [--data ../shared/data/real/speech] [--threads 1]
        [--settings ddim:50,dpmpp:5,...]

Rows: each sampler setting (default: DDIM 50, DPM-Solver++(2M) 5, 3 and 2, DDIM 2 and 1), each at
temperature 1 (seed 0) and temperature 0, scored by emodiffusion.lipsync on clean audio, noise and reverb
(docs/metrics.md). Writes benchmarks/results/sampler_lipsync.{md,json}: the real-speech half of
the sampler choice (benchmarks/sampler_quality.py has the synthetic-test half).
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
from emodiffusion.lipsync import aligned_clips, format_markdown, run_benchmark  # noqa: E402
from emodiffusion.pipeline import DEFAULT_CHECKPOINT, EmoDiffusionPipeline  # noqa: E402

from sampler_quality import parse_settings  # noqa: E402

SETTINGS = "ddim:50,dpmpp:5,dpmpp:3,dpmpp:2,ddim:2,ddim:1"
LABELS = {"ddim": "DDIM", "dpmpp": "DPM++"}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "real" / "speech")
    ap.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--settings", default=SETTINGS, help="SAMPLER:STEPS, comma-separated (DDIM 50 always added)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "sampler_lipsync")
    args = ap.parse_args(argv)
    try:
        settings = parse_settings(args.settings)
    except ValueError as e:
        ap.error(str(e))
    torch.set_num_threads(args.threads)
    clips = aligned_clips(args.data, ROOT / "benchmarks" / "results" / "real_speech_alignments")
    rows, seconds = [], {}
    for sampler, steps in settings:
        label = f"{LABELS[sampler]} {steps}"
        for temp in (1.0, 0.0):
            pipe = EmoDiffusionPipeline.from_pretrained(args.checkpoint)
            pipe.settings.sampler, pipe.settings.steps, pipe.settings.temperature = sampler, steps, temp
            name = f"shipped, {label}, temperature {temp:g}" + (" (seed 0)" if temp else "")
            t0 = time.perf_counter()
            rows.append((name, run_benchmark(pipe, clips, seed=0)))
            seconds[name] = round(time.perf_counter() - t0, 1)
            print(f"{name}: {seconds[name]} s", flush=True)
    load = os.getloadavg()
    head = (f"Machine: {platform.machine()}, {os.cpu_count()} cores, {args.threads} torch thread(s), load average "
            f"{load[0]:.1f} at the end; {len(clips)} real clips; command: "
            f"`.venv/bin/python benchmarks/sampler_lipsync.py --threads {args.threads} --settings {args.settings}`\n\n")
    fileio.write_text(args.out.with_suffix(".md"), head + format_markdown(rows), overwrite=True)
    fileio.write_json(args.out.with_suffix(".json"), {"rows": dict(rows), "seconds": seconds, "load": load},
                      overwrite=True)
    print(format_markdown(rows))


if __name__ == "__main__":
    main()
