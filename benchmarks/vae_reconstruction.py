"""Reconstruction error of trained VAEs (the ceiling of any latent denoiser on them).

    .venv/bin/python benchmarks/vae_reconstruction.py --corpus SYNTH RUN [RUN ...] [--window 50]
        [--clips 64] [--out benchmarks/results/vae_reconstruction]

For each run's ``vae/model`` (the VAE stage's export): encode the first ``--window`` frames of
the first ``--clips`` test clips, decode the mean latent, clip to 0..1 as the pipeline does, and
report mouth and upper-face FBE next to the per-emotion mean face (true label).
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import torch

from emodiffusion import fileio, metrics
from emodiffusion.blendshapes import DEFAULT_REGIONS
from emodiffusion.checkpoint import load_module, read_sidecar
from emodiffusion.data.corpus import Corpus
from emodiffusion.models.baselines.mean_face import MeanFaceBaseline
from emodiffusion.models.config import DualVAEConfig
from emodiffusion.models.emodiffusion import upgrade_saved_config
from emodiffusion.models.vae import DualVAE
from emodiffusion.train.stages import KIND_VAE, stage_model_path


def load_vae(run: Path) -> DualVAE:
    path = stage_model_path(run, "vae")
    meta = read_sidecar(path, kind=KIND_VAE)
    cfg = upgrade_saved_config({"vae": meta["config"]})["vae"]
    vae = DualVAE(DualVAEConfig.from_json(cfg, where=f"{path}: config"))
    load_module(path, vae, kind=KIND_VAE)
    return vae.eval()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", type=Path, nargs="+")
    p.add_argument("--corpus", type=Path, required=True)
    p.add_argument("--window", type=int, default=50)
    p.add_argument("--clips", type=int, default=64)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/vae_reconstruction"))
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    corpus = Corpus(a.corpus)
    recs = [r for r in corpus.split("test") if r.frames >= a.window][: a.clips]
    if not recs:
        raise SystemExit(f"{a.corpus}: no test clip of {a.window} frames")
    x = torch.stack([torch.from_numpy(corpus.load_blendshapes(r)[: a.window]) for r in recs])
    mask = torch.ones(x.shape[:2], dtype=torch.bool)
    gts = list(x.numpy())
    up, mo = list(DEFAULT_REGIONS.upper), list(DEFAULT_REGIONS.mouth)
    base = MeanFaceBaseline.fit(corpus)
    rows = {"per-emotion mean face (true label)": [base.predict(None, a.window, record=r) for r in recs]}
    labels = {}
    for run in a.runs:
        vae = load_vae(run)
        v = vae.cfg.vae
        with torch.no_grad():
            rows[str(run)] = list(vae.decode(vae.encode(x, mask), mask).clamp(0.0, 1.0).numpy())
        labels[str(run)] = f"{v.latent_tokens} x {v.latent_dim}"
    results = {k: {"latent": labels.get(k, ""), "mouth_FBE": metrics.fbe(y, gts, mo), "upper_FBE": metrics.fbe(y, gts, up)}
               for k, y in rows.items()}
    wall = time.perf_counter() - t0
    lines = [f"# VAE reconstruction ({len(recs)} test clips of {a.corpus.name}, first {a.window} frames)", "",
             "| VAE | latent | mouth FBE | upper FBE |", "|---|---|---|---|"]
    lines += [f"| {k} | {r['latent']} | {r['mouth_FBE']:.4f} | {r['upper_FBE']:.4f} |" for k, r in results.items()]
    lines += ["", f"{platform.machine()}, {torch.get_num_threads()} threads, {wall:.0f} s"]
    print("\n".join(lines))
    fileio.write_json(a.out.with_suffix(".json"), {"clips": len(recs), "window": a.window, "results": results},
                      overwrite=True)
    fileio.write_text(a.out.with_suffix(".md"), "\n".join(lines) + "\n", overwrite=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
