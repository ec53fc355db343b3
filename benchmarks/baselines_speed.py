"""Median seconds per training step and per generated clip of each baseline, on random data.

    .venv/bin/python benchmarks/baselines_speed.py configs/cpu-small.json [--batch 8] [--frames 100]
        [--clip-seconds 4 20] [--repeats 3] [--threads 2] [--device cpu]

Each baseline uses its default config with the run config's ``model.audio`` (the same front end
as EmoDiffusion). Diffusion baselines sample with their configured steps (50 by default).
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from emodiffusion.models.baselines.registry import BASELINES, build_baseline
from emodiffusion.train.baselines import baseline_config
from emodiffusion.train.config import load_run_config
from emodiffusion.timing import SAMPLE_RATE, SAMPLES_PER_FRAME


def random_batch(bs: int, frames: int, device) -> dict:
    g = torch.Generator().manual_seed(0)
    b = {"blendshapes": torch.rand(bs, frames, 51, generator=g), "mask": torch.ones(bs, frames, dtype=torch.bool),
         "audio": torch.randn(bs, frames * SAMPLES_PER_FRAME, generator=g) * 0.1, "lengths": torch.full((bs,), frames),
         "emotion": torch.zeros(bs, dtype=torch.long), "intensity": torch.ones(bs)}
    return {k: v.to(device) for k, v in b.items()}


def sync(device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def median_time(fn, repeats: int, device) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        sync(device)
        t0 = time.perf_counter()
        fn()
        sync(device)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("config")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--clip-seconds", type=float, nargs="+", default=[4.0, 20.0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--only", nargs="*", default=None, help="a subset of the baselines")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    run = load_run_config(args.config)
    print(f"device {device}, torch threads {torch.get_num_threads()}, batch {args.batch} x {args.frames} frames, "
          f"median of {args.repeats}")
    head = "| baseline | parameters | train step s | " + " | ".join(f"generate {s:g} s clip, s" for s in args.clip_seconds)
    print(head + " |")
    print("|---|---|---|" + "---|" * len(args.clip_seconds))
    for name in args.only or BASELINES:
        torch.manual_seed(0)
        model = build_baseline(name, baseline_config(name, run)).to(device)
        params = sum(p.numel() for p in model.parameters())
        batch = random_batch(args.batch, args.frames, device)
        cells = []
        for stage in model.stages:
            trainable = model.trainable(stage)
            opt = torch.optim.AdamW([p for p in trainable.parameters() if p.requires_grad], lr=1e-4)
            g = torch.Generator(device=device).manual_seed(0)

            def step():
                model.train()
                loss = model(batch, g)["total"]
                opt.zero_grad()
                loss.backward()
                opt.step()
            cells.append(f"{stage} {median_time(step, args.repeats, device):.3f}" if len(model.stages) > 1
                         else f"{median_time(step, args.repeats, device):.3f}")
        gen_cells = []
        for seconds in args.clip_seconds:
            audio = torch.randn(1, int(seconds * SAMPLE_RATE), generator=torch.Generator().manual_seed(1)).to(device) * 0.1
            gen = torch.Generator(device=device)
            gen_cells.append(f"{median_time(lambda: model.generate(audio, generator=gen.manual_seed(0)), args.repeats, device):.3f}")
        print(f"| {name} | {params / 1e6:.2f} M | {'; '.join(cells)} | " + " | ".join(gen_cells) + " |", flush=True)


if __name__ == "__main__":
    main()
