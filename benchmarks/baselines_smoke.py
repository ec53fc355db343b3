"""Short training of every baseline on a corpus, then the evaluation table against the mean face.

    .venv/bin/python benchmarks/baselines_smoke.py CORPUS OUT [--run-config configs/cpu-small.json]
        [--steps 300] [--batch 16] [--only faceformer mdm] [--limit 40] [--threads 1]

A check that each baseline learns something in a few hundred steps (not the paper's numbers:
those need full training budgets). Writes OUT/<name>/baselines/<name>/ and OUT/smoke.md.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from emodiffusion import fileio
from emodiffusion.data.corpus import Corpus
from emodiffusion.evaluate import evaluate, format_markdown
from emodiffusion.models.baselines.mean_face import MeanFaceBaseline
from emodiffusion.evaluate import BaselinePredictor
from emodiffusion.models.baselines.registry import BASELINES, load_baseline
from emodiffusion.train.baselines import baseline_config, train_baseline
from emodiffusion.train.config import load_run_config


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("corpus", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--run-config", type=Path, default=Path("configs/cpu-small.json"))
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--limit", type=int, default=None, help="evaluate on the first N test clips")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--faceformer-parallel", action="store_true", help="also the non-autoregressive FaceFormer")
    args = ap.parse_args()
    overrides = [f"data.corpus={args.corpus}", f"train.out_dir={args.out}", f"train.threads={args.threads}",
                 "train.val_every=0", "train.checkpoint_every=100000"]
    for stage in ("vae", "denoiser"):
        overrides += [f"train.{stage}.max_steps={args.steps}", f"train.{stage}.batch_size={args.batch}",
                      f"train.{stage}.epochs=100000"]
    torch.set_num_threads(args.threads)
    corpus = Corpus(args.corpus)
    results = [evaluate(MeanFaceBaseline.fit(corpus), corpus, "test", limit=args.limit)]
    timings = []
    jobs = [(name, name, None) for name in (args.only or BASELINES)]
    if args.faceformer_parallel:
        jobs.append(("faceformer-parallel", "faceformer", {"autoregressive": False}))
    for label, name, settings in jobs:
        t0 = time.perf_counter()
        job_run = load_run_config(args.run_config, overrides + [f"train.out_dir={args.out / label}"])
        path = train_baseline(name, job_run, baseline_config(name, job_run, settings), force=True)
        t1 = time.perf_counter()
        res = evaluate(BaselinePredictor(load_baseline(path), name=label), corpus, "test", limit=args.limit)
        timings.append(f"- {label}: training {t1 - t0:.0f} s, evaluation {res['seconds']:.0f} s")
        results.append(res)
        print(format_markdown(results), "\n".join(timings), sep="\n", flush=True)
    text = (f"{args.steps} steps, batch {args.batch}, {args.threads} torch thread(s), run config {args.run_config}, "
            f"corpus {args.corpus}, {results[0]['clips']} test clips\n\n" + format_markdown(results) + "\n"
            + "\n".join(timings) + "\n")
    fileio.write_text(args.out / "smoke.md", text, overwrite=True)
    print(text)


if __name__ == "__main__":
    main()
