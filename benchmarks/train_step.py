"""Median seconds per optimizer step of each training stage for a config, on random data.

    .venv/bin/python benchmarks/train_step.py configs/cpu-small.json [--frames 100] [--repeats 5]

The model is built from the config (the wav2vec2 encoder needs its local folder); batches are
random with the config's batch size and ``--frames`` frames, audio at 16 kHz.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from emodiffusion.models.layers import freeze
from emodiffusion.models.emodiffusion import EmoDiffusion
from emodiffusion.train.config import load_run_config
from emodiffusion.train.stages import AdapterLoss, DenoiserLoss, VAELoss
from emodiffusion.timing import SAMPLES_PER_FRAME


def batch(bs: int, frames: int) -> dict:
    g = torch.Generator().manual_seed(0)
    return {"blendshapes": torch.rand(bs, frames, 51, generator=g), "mask": torch.ones(bs, frames, dtype=torch.bool),
            "audio": torch.randn(bs, frames * SAMPLES_PER_FRAME, generator=g) * 0.1, "lengths": torch.full((bs,), frames),
            "emotion": torch.randint(0, 9, (bs,), generator=g), "intensity": torch.ones(bs), "ids": [""] * bs}


def time_steps(loss_module, params, b, repeats: int, amp: str) -> float:
    opt = torch.optim.AdamW(params, lr=1e-4)
    g = torch.Generator().manual_seed(0)
    times = []
    for i in range(repeats + 1):
        t0 = time.perf_counter()
        ctx = torch.autocast("cpu", dtype=torch.bfloat16) if amp == "bf16" else torch.autocast("cpu", enabled=False)
        with ctx:
            loss = loss_module(b, g)["total"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i > 0:  # the first step warms caches up
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("config")
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    run = load_run_config(args.config)
    torch.manual_seed(0)
    model = EmoDiffusion(run.model)
    bs = {s: getattr(run.train, s).batch_size for s in ("vae", "adapter", "denoiser")}
    print(f"config {args.config}; threads {torch.get_num_threads()}; frames {args.frames}")
    vae_loss = VAELoss(model.vae).train()
    t = time_steps(vae_loss, list(model.vae.parameters()), batch(bs["vae"], args.frames), args.repeats, run.train.amp)
    print(f"vae       batch {bs['vae']:3d}: {t:.3f} s/step")
    ad_loss = AdapterLoss(model.adapter, model.vae.regions).train()
    t = time_steps(ad_loss, list(model.adapter.parameters()), batch(bs["adapter"], args.frames), args.repeats, run.train.amp)
    print(f"adapter   batch {bs['adapter']:3d}: {t:.3f} s/step")
    den_loss = DenoiserLoss(model, run.train.denoiser.lambda_lat, run.train.denoiser.lambda_apt).train()
    params = [p for p in model.parameters() if p.requires_grad]
    t = time_steps(den_loss, params, batch(bs["denoiser"], args.frames), args.repeats, run.train.amp)
    print(f"denoiser  batch {bs['denoiser']:3d}: {t:.3f} s/step")
    freeze(model)
    t0 = time.perf_counter()
    model.generate(torch.randn(1, args.frames * SAMPLES_PER_FRAME) * 0.1, generator=torch.Generator().manual_seed(0))
    print(f"generate  1 clip, {run.model.diffusion.sample_steps} DDIM steps: {time.perf_counter() - t0:.3f} s")


if __name__ == "__main__":
    main()
