"""Quality against sampling steps and time: DDIM 50 / 20 / 10 / 5 and DPM-Solver++(2M) 20 / 10 / 5.

    nice -n 10 .venv/bin/python benchmarks/sampler_quality.py --corpus ../synth2000 [--limit 60] [--seeds 3]
        [--threads 1] [--out benchmarks/results/sampler_quality]

For each setting: the pipeline's errors from audio alone on the test split (eval_checkpoint's
region_errors: mouth FBE, upper FBE, EBE, FDD; mean and 95 % interval over seeds) and the time
per 10 s of audio (median of ``--runs`` on animate_speed's test signal, the ratio to DDIM 50
measured in the same process, load average recorded). A setting "holds quality" when its mouth
FBE, upper FBE and EBE lie inside DDIM 50's 95 % seed interval (or below it); the default is the
fastest setting that holds.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from emodiffusion import fileio, metrics
from emodiffusion.pipeline import DEFAULT_CHECKPOINT
from emodiffusion.data.corpus import Corpus
from emodiffusion.pipeline import EmoDiffusionPipeline
from animate_speed import test_signal
from eval_checkpoint import region_errors

SETTINGS = [("ddim", 50), ("ddim", 20), ("ddim", 10), ("ddim", 5), ("dpmpp", 20), ("dpmpp", 10), ("dpmpp", 5)]
KEYS = ["mouth_FBE", "upper_FBE", "EBE", "FDD"]
CHECKED = ["mouth_FBE", "upper_FBE", "EBE"]  # lower is better; FDD is reported, not a criterion


def holds(row: dict, ref: dict) -> bool:
    return all(row[k]["mean"] <= ref[k]["mean"] + ref[k]["ci95"] for k in CHECKED)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--corpus", type=Path, required=True)
    p.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    p.add_argument("--split", default="test")
    p.add_argument("--limit", type=int, default=60)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--runs", type=int, default=3, help="timing runs per setting (median)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/sampler_quality"))
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    corpus = Corpus(a.corpus)
    recs = corpus.split(a.split)[: a.limit]
    gts = [corpus.load_blendshapes(r) for r in recs]
    audios = [corpus.load_audio(r) for r in recs]
    pipe = EmoDiffusionPipeline.from_pretrained(a.checkpoint)
    signal = test_signal(10.0)
    t0 = time.perf_counter()
    rows = {}
    for sampler, steps in SETTINGS:
        per_seed = []
        for seed in range(a.seeds):
            preds = [pipe.predict(au, g.shape[0], seed=seed, steps=steps, sampler=sampler) for au, g in zip(audios, gts)]
            per_seed.append(region_errors(preds, gts))
        pipe(signal, 16000, steps=steps, sampler=sampler)  # warm-up
        times = []
        for _ in range(a.runs):
            s0 = time.perf_counter()
            pipe(signal, 16000, steps=steps, sampler=sampler)
            times.append(time.perf_counter() - s0)
        rows[f"{sampler} {steps}"] = {**{k: metrics.mean_interval([s[k] for s in per_seed]) for k in KEYS},
                                      "seconds_per_10s": statistics.median(times), "load_average": os.getloadavg()[0]}
    ref = rows["ddim 50"]
    for row in rows.values():
        row["holds_quality"] = holds(row, ref)
        row["time_ratio_to_ddim50"] = row["seconds_per_10s"] / ref["seconds_per_10s"]
    held = [k for k, r in rows.items() if r["holds_quality"]]
    choice = min(held, key=lambda k: rows[k]["seconds_per_10s"])
    load = os.getloadavg()
    result = {"corpus": str(a.corpus), "split": a.split, "clips": len(recs), "seeds": a.seeds,
              "audio_seconds": float(sum(len(x) for x in audios) / 16000), "checkpoint": str(a.checkpoint),
              "rows": rows, "choice": choice, "machine": f"{platform.machine()}, {os.cpu_count()} cores, {a.threads} thread(s)",
              "load_average_end": load, "seconds": time.perf_counter() - t0}
    lines = [f"# Sampler quality and speed ({a.corpus.name} {a.split}, {len(recs)} clips, {a.seeds} seeds)", "",
             "| sampler, steps | " + " | ".join(KEYS) + " | s per 10 s audio | x DDIM 50 | holds quality |",
             "|---|" + "---|" * (len(KEYS) + 3)]
    for k, r in rows.items():
        lines.append(f"| {k} | " + " | ".join(f"{r[m]['mean']:.4f} ± {r[m]['ci95']:.4f}" for m in KEYS)
                     + f" | {r['seconds_per_10s']:.3f} | {r['time_ratio_to_ddim50']:.2f} | {'yes' if r['holds_quality'] else 'no'} |")
    lines += ["", f"Holds quality: mouth FBE, upper FBE and EBE at most DDIM 50's mean + its 95 % seed interval. "
              f"Fastest that holds: **{choice}**.",
              f"{result['machine']}; load average at the end {load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f}; "
              f"{result['seconds']:.0f} s. Times taken under that load: compare the ratios, not the seconds."]
    fileio.write_result_files(a.out, result, "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
