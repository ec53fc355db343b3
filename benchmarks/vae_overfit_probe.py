"""Can the mouth VAE reconstruct anything beyond the mean face? A 5-minute probe.

    .venv/bin/python benchmarks/vae_overfit_probe.py --corpus SYNTH [--clips 64] [--steps 300]

Trains a mouth-region MotionVAE (the cpu-small size: d 128, 3 layers) on the first ``--clips``
training clips (first 50 frames each) and reports the reconstruction MSE of those same clips (raw
ARKit units) every 50 steps, with channel standardisation off and on. References printed first:
predicting each channel's mean over all the clips, and each clip's own per-channel mean. Without
standardisation the VAE stays at the first reference (it ignores z); with it, it goes below the
second (it encodes the motion). docs/model.md quotes the figures.
"""

from __future__ import annotations

import argparse
import time

import torch

from emodiffusion.blendshapes import DEFAULT_REGIONS
from emodiffusion.data.corpus import Corpus
from emodiffusion.models.config import TransformerConfig, VAEConfig
from emodiffusion.models.vae import MotionVAE


def probe(x: torch.Tensor, normalize: bool, steps: int, seed: int = 0) -> list[tuple[int, float]]:
    torch.manual_seed(seed)
    cfg = VAEConfig(latent_tokens=1, latent_dim=128, normalize=normalize,
                    transformer=TransformerConfig(layers=3, heads=4, ff_dim=256, dropout=0.0))
    vae = MotionVAE(x.shape[-1], cfg)
    mask = torch.ones(x.shape[:2], dtype=torch.bool)
    vae.set_channel_stats(x, mask)
    opt = torch.optim.AdamW(vae.parameters(), lr=1e-3)
    g = torch.Generator().manual_seed(seed)
    out = []
    for step in range(steps + 1):
        if step % 50 == 0:
            vae.eval()
            with torch.no_grad():
                rec = vae.decode(vae.encode(x, mask, sample=False)[0], mask)
            out.append((step, float(((rec - x) ** 2).mean())))
            vae.train()
        if step == steps:
            break
        idx = torch.randint(0, x.shape[0], (32,), generator=g)
        loss = vae.loss(x[idx], mask[idx], generator=g)["total"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--corpus", required=True)
    p.add_argument("--clips", type=int, default=64)
    p.add_argument("--frames", type=int, default=50)
    p.add_argument("--steps", type=int, default=300)
    a = p.parse_args(argv)
    corpus = Corpus(a.corpus)
    mouth = list(DEFAULT_REGIONS.mouth)
    clips = [corpus.load_blendshapes(r) for r in corpus.split("train")[: a.clips]]
    x = torch.stack([torch.from_numpy(c[: a.frames][:, mouth]) for c in clips if c.shape[0] >= a.frames])
    print(f"{x.shape[0]} clips x {a.frames} frames x {x.shape[2]} mouth channels; torch threads {torch.get_num_threads()}")
    print(f"reference: each channel's mean over all clips  MSE {float(((x - x.mean((0, 1), keepdim=True)) ** 2).mean()):.5f}")
    print(f"reference: each clip's own channel means      MSE {float(((x - x.mean(1, keepdim=True)) ** 2).mean()):.5f}")
    for normalize in (False, True):
        t0 = time.perf_counter()
        curve = probe(x, normalize, a.steps)
        print(f"standardisation {'on ' if normalize else 'off'}: " + ", ".join(f"step {s} {m:.5f}" for s, m in curve)
              + f"  ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
