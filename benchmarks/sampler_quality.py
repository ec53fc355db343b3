"""Quality against sampling steps and time: DDIM 50 down to 1 step and DPM-Solver++(2M) 20 down to 2.

    nice -n 10 .venv/bin/python benchmarks/sampler_quality.py --corpus ../synth2000 [--limit 60] [--seeds 3]
        [--threads 1] [--settings ddim:50,dpmpp:5,...] [--distilled FOLDER ...] [--out benchmarks/results/sampler_quality]

For each setting: the pipeline's errors from audio alone on the test split (eval_checkpoint's
region_errors: mouth FBE, upper FBE, EBE, FDD; mean and 95 % interval over seeds) and the time
per 10 s of audio (median of ``--runs`` on animate_speed's test signal, the ratio to DDIM 50
measured in the same process, load average recorded). A setting "holds quality" when its mouth
FBE, upper FBE, EBE and FDD lie inside DDIM 50's 95 % seed interval (or below it) and its seed spread
(how far two seeds' animations lie apart, ``seed_spread``) keeps at least ``SPREAD_KEPT`` of DDIM
50's: a sampler that lands every seed on one mean face scores well on FBE and has stopped being a
generative model; FDD catches one that smooths the upper face's motion away. The default is the
setting that holds with the fewest steps (every step costs one denoiser call per region, whatever
the sampler; at equal steps the one listed first: measured times that close differ by noise).
``--distilled FOLDER`` (repeatable): one more row per pipeline folder (a student of tools/distill_one_step.py)
at its own sampler and steps, held to the same gate against the checkpoint's DDIM 50 (it is not
one of the checkpoint's settings, so the choice stays among those).
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

from emodiffusion import fileio, metrics
from emodiffusion.pipeline import DEFAULT_CHECKPOINT
from emodiffusion.data.corpus import Corpus
from emodiffusion.pipeline import EmoDiffusionPipeline
from emodiffusion.schedulers import SAMPLERS
from animate_speed import test_signal
from eval_checkpoint import region_errors

SETTINGS = "ddim:50,ddim:20,ddim:10,ddim:5,ddim:3,ddim:2,ddim:1,dpmpp:20,dpmpp:10,dpmpp:5,dpmpp:3,dpmpp:2"
REFERENCE = ("ddim", 50)
KEYS = ["mouth_FBE", "upper_FBE", "EBE", "FDD"]
CHECKED = ["mouth_FBE", "upper_FBE", "EBE", "FDD"]  # lower is better
SPREAD_KEPT = 0.5


def parse_settings(text: str, *, with_reference: bool = True) -> list[tuple[str, int]]:
    """``ddim:50,dpmpp:5`` -> [("ddim", 50), ("dpmpp", 5)]; DDIM 50 (the reference) is put first
    when missing, unless ``with_reference`` is False."""
    out = []
    for item in (x.strip() for x in text.split(",") if x.strip()):
        sampler, _, steps = item.partition(":")
        if sampler not in SAMPLERS or not steps.isdigit() or int(steps) < 1:
            raise ValueError(f"--settings: {item!r}: expected SAMPLER:STEPS with SAMPLER one of {', '.join(SAMPLERS)} "
                             "and STEPS a whole number >= 1")
        if (sampler, int(steps)) in out:
            raise ValueError(f"--settings: {item!r} given twice")
        out.append((sampler, int(steps)))
    return out if REFERENCE in out or not with_reference else [REFERENCE] + out


def seed_spread(per_seed_preds: list[list[np.ndarray]]) -> float:
    """Mean over clips and seed pairs of the RMS difference between two seeds' animations."""
    dists = [float(np.sqrt(np.mean((a[i] - a[j]) ** 2))) for a in zip(*per_seed_preds)
             for i in range(len(a)) for j in range(i + 1, len(a))]
    return float(np.mean(dists)) if dists else float("nan")


def choose(rows: dict, settings: list[tuple[str, int]]) -> str:
    """The row that holds quality with the fewest steps; at equal steps the one listed first."""
    held = [(n, i, f"{s} {n}") for i, (s, n) in enumerate(settings) if rows[f"{s} {n}"]["holds_quality"]]
    if not held:
        raise SystemExit("no setting holds quality, not even DDIM 50 against itself: look at the table")
    return min(held)[2]


def holds(row: dict, ref: dict) -> bool:
    quality = all(row[k]["mean"] <= ref[k]["mean"] + ref[k]["ci95"] for k in CHECKED)
    spread = not ref["seed_spread"] > 0 or row["seed_spread"] >= SPREAD_KEPT * ref["seed_spread"]
    return quality and spread


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--corpus", type=Path, required=True)
    p.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    p.add_argument("--split", default="test")
    p.add_argument("--limit", type=int, default=60)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--runs", type=int, default=3, help="timing runs per setting (median)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--settings", default=SETTINGS, help="SAMPLER:STEPS, comma-separated (DDIM 50 always added)")
    p.add_argument("--distilled", type=Path, action="append", default=[],
                   help="a distilled pipeline folder: one more row, at its own settings (repeatable)")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/sampler_quality"))
    a = p.parse_args(argv)
    try:
        settings = parse_settings(a.settings)
    except ValueError as e:
        p.error(str(e))
    if a.seeds < 2:
        p.error(f"--seeds: the seed interval and the seed spread need at least 2 seeds, got {a.seeds}")
    torch.set_num_threads(a.threads)
    corpus = Corpus(a.corpus)
    recs = corpus.split(a.split)[: a.limit]
    gts = [corpus.load_blendshapes(r) for r in recs]
    audios = [corpus.load_audio(r) for r in recs]
    pipe = EmoDiffusionPipeline.from_pretrained(a.checkpoint)
    signal = test_signal(10.0)
    t0 = time.perf_counter()

    def evaluate(pipe, sampler: str, steps: int) -> dict:
        per_seed, per_seed_preds = [], []
        for seed in range(a.seeds):
            preds = [pipe.predict(au, g.shape[0], seed=seed, steps=steps, sampler=sampler) for au, g in zip(audios, gts)]
            per_seed.append(region_errors(preds, gts))
            per_seed_preds.append([np.asarray(x, np.float64) for x in preds])
        pipe(signal, 16000, steps=steps, sampler=sampler)  # warm-up
        times = []
        for _ in range(a.runs):
            s0 = time.perf_counter()
            pipe(signal, 16000, steps=steps, sampler=sampler)
            times.append(time.perf_counter() - s0)
        print(f"{sampler} {steps}: done at {time.perf_counter() - t0:.0f} s", flush=True)
        return {**{k: metrics.mean_interval([s[k] for s in per_seed]) for k in KEYS},
                "seed_spread": seed_spread(per_seed_preds),
                "seconds_per_10s": statistics.median(times), "load_average": os.getloadavg()[0]}

    rows = {f"{sampler} {steps}": evaluate(pipe, sampler, steps) for sampler, steps in settings}
    for folder in a.distilled:
        student = EmoDiffusionPipeline.from_pretrained(folder)
        st = student.settings
        rows[f"distilled {folder.name}: {st.sampler} {st.steps}"] = evaluate(student, st.sampler, st.steps)
    ref = rows["%s %d" % REFERENCE]
    for row in rows.values():
        row["holds_quality"] = holds(row, ref)
        row["time_ratio_to_ddim50"] = row["seconds_per_10s"] / ref["seconds_per_10s"]
    choice = choose(rows, settings)
    load = os.getloadavg()
    result = {"corpus": str(a.corpus), "split": a.split, "clips": len(recs), "seeds": a.seeds,
              "audio_seconds": float(sum(len(x) for x in audios) / 16000), "checkpoint": str(a.checkpoint),
              "rows": rows, "choice": choice, "machine": f"{platform.machine()}, {os.cpu_count()} cores, {a.threads} thread(s)",
              "load_average_end": load, "seconds": time.perf_counter() - t0}
    lines = [f"# Sampler quality and speed ({a.corpus.name} {a.split}, {len(recs)} clips, {a.seeds} seeds)", "",
             "| sampler, steps | " + " | ".join(KEYS) + " | seed spread | s per 10 s audio | x DDIM 50 | holds quality |",
             "|---|" + "---|" * (len(KEYS) + 4)]
    for k, r in rows.items():
        lines.append(f"| {k} | " + " | ".join(f"{r[m]['mean']:.4f} ± {r[m]['ci95']:.4f}" for m in KEYS)
                     + f" | {r['seed_spread']:.4f} | {r['seconds_per_10s']:.3f} | {r['time_ratio_to_ddim50']:.2f} | {'yes' if r['holds_quality'] else 'no'} |")
    lines += ["", f"Holds quality: mouth FBE, upper FBE, EBE and FDD at most DDIM 50's mean + its 95 % seed interval, "
              f"and a seed spread (RMS difference between two seeds' animations) at least {SPREAD_KEPT:g} x DDIM 50's. "
              f"Chosen (fewest steps that hold; at equal steps the first listed): **{choice}**.",
              f"Command: `{' '.join(['python benchmarks/sampler_quality.py'] + [shlex.quote(x) for x in (argv if argv is not None else sys.argv[1:])])}`",
              f"{result['machine']}; load average at the end {load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f}; "
              f"{result['seconds']:.0f} s. Times taken under that load: compare the ratios, not the seconds."]
    fileio.write_result_files(a.out, result, "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
