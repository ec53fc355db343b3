"""Sanity figures of a trained run (docs/model.md, "Runs on the synthetic corpus").

    .venv/bin/python benchmarks/model_sanity.py RUN_DIR CORPUS [--clips 40] [--clip-z0 0 5 3]

On the first ``--clips`` val clips (first 100 frames): the emotion adapter's accuracy on the
ground-truth upper face and on the VAE's reconstruction, then for each DDIM ``clip_z0`` the
generated clips' mouth / upper MSE and jawOpen correlation with the truth (seed 0), next to the
training set's mean face and the VAE's reconstruction.
"""

from __future__ import annotations

import argparse

import torch

from emodiffusion.blendshapes import channel_index
from emodiffusion.data.dataset import ClipDataset, collate_clips
from emodiffusion.models.emodiffusion import load_emodiffusion
from emodiffusion.timing import SAMPLES_PER_FRAME


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("run_dir")
    ap.add_argument("corpus")
    ap.add_argument("--clips", type=int, default=40)
    ap.add_argument("--clip-z0", type=float, nargs="*", default=[0.0, 5.0, 3.0])
    args = ap.parse_args()
    torch.set_num_threads(1)
    m = load_emodiffusion(f"{args.run_dir}/emodiffusion")
    train = ClipDataset(args.corpus, "train", max_frames=100, crop="start")
    tb = collate_clips([train[i] for i in range(0, len(train), 4)])
    mean_face = tb["blendshapes"][tb["mask"]].mean(0)
    val = ClipDataset(args.corpus, "val", max_frames=100, crop="start")
    b = collate_clips([val[i] for i in range(min(args.clips, len(val)))])
    x, mask, emo = b["blendshapes"], b["mask"], b["emotion"]
    up, mo = list(m.vae.regions.upper), list(m.vae.regions.mouth)
    jaw = channel_index("jawOpen")

    def report(name, y):
        mse_m = ((y - x)[..., mo] ** 2)[mask].mean().item()
        mse_u = ((y - x)[..., up] ** 2)[mask].mean().item()
        r = torch.corrcoef(torch.stack([x[..., jaw][mask], y[..., jaw][mask]]))[0, 1].item()
        print(f"{name:28s} mouth MSE {mse_m:.5f}  upper MSE {mse_u:.5f}  jawOpen corr {r:.3f}")

    with torch.no_grad():
        rec = m.vae.decode(m.vae.encode(x, mask), mask)
        lab = emo >= 0
        for name, motion in (("ground truth", x), ("VAE reconstruction", rec)):
            pred = m.adapter(m.vae.regions.split(motion)[0], mask).argmax(-1)
            print(f"adapter accuracy on {name}: {(pred[lab] == emo[lab]).float().mean().item():.3f} ({int(lab.sum())} labelled clips)")
        report("mean face", mean_face.expand_as(x))
        report("VAE reconstruction", rec)
        for c in args.clip_z0:
            m.schedule.cfg.clip_z0 = c
            y, _ = m.generate(b["audio"], b["lengths"] * SAMPLES_PER_FRAME, num_frames=x.shape[1], generator=torch.Generator().manual_seed(0))
            report(f"generated, clip_z0={c:g}", y)


if __name__ == "__main__":
    main()
