"""Does a trained denoiser use the audio? z_0 estimates with the clip's own audio against another clip's.

    .venv/bin/python benchmarks/denoiser_audio_use.py --corpus SYNTH [--checkpoint DIR | --run DIR --window N]
        [--clips 48] [--timesteps 999,700,400,100]

For the first ``--clips`` test clips (cut to one window), each region's latent is noised to step
t, and the denoiser's z_0 estimate is compared with the true (normalised) latent, once given the
clip's audio and once given the next clip's (the same noise both times). If the two errors are
equal the denoiser ignores the audio. "predict 0" is the error of guessing the mean latent.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from emodiffusion.pipeline import DEFAULT_CHECKPOINT
from emodiffusion.data.corpus import Corpus
from emodiffusion.pipeline import EmoDiffusionPipeline
from emodiffusion.timing import SAMPLES_PER_FRAME


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--corpus", type=Path, required=True)
    p.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    p.add_argument("--run", type=Path, default=None, help="a finished training run instead of a pipeline folder")
    p.add_argument("--window", type=int, default=None, help="the window (frames); default: the pipeline's")
    p.add_argument("--clips", type=int, default=48)
    p.add_argument("--timesteps", default="999,700,400,100")
    a = p.parse_args(argv)
    if a.run is not None:
        pipe = EmoDiffusionPipeline.from_run(a.run, window_frames=a.window)
    else:
        pipe = EmoDiffusionPipeline.from_pretrained(a.checkpoint)
    m = pipe.model.eval()
    win = a.window or pipe.settings.window_frames
    corpus = Corpus(a.corpus)
    recs = [r for r in corpus.split("test") if r.frames >= win][: a.clips]
    if len(recs) < 2:
        raise SystemExit(f"{a.corpus}: fewer than 2 test clips of {win} frames")
    spf = SAMPLES_PER_FRAME
    x = torch.stack([torch.from_numpy(corpus.load_blendshapes(r)[:win]) for r in recs])
    audio = torch.stack([torch.from_numpy(np.ascontiguousarray(corpus.load_audio(r)[: win * spf], np.float32)) for r in recs])
    mask = torch.ones(x.shape[:2], dtype=torch.bool)
    other = torch.roll(torch.arange(len(recs)), 1)
    g = torch.Generator().manual_seed(0)
    print(f"{len(recs)} test clips x {win} frames")
    print("| t | region | z0 error, own audio | z0 error, another clip's audio | predict 0 |")
    print("|---|---|---|---|---|")
    with torch.no_grad():
        z = {part: m.latent_norm[part].normalize(v) for part, v in m.vae.encode(x, mask).items()}
        cond, cmask = m.audio_encoder(audio, None, win)
        for t in (int(s) for s in a.timesteps.split(",")):
            tt = torch.full((len(recs),), t)
            for part, den in m.denoisers.items():
                z_t = m.schedule.q_sample(z[part], tt, torch.randn(z[part].shape, generator=g))
                errs = []
                for c in (cond, cond[other]):
                    z0 = m.schedule.output_to_z0(z_t, tt, den.guided(z_t, tt, c, cmask, None, None, 1.0))
                    errs.append(float(((z0 - z[part]) ** 2).mean()))
                print(f"| {t} | {part} | {errs[0]:.4f} | {errs[1]:.4f} | {float((z[part] ** 2).mean()):.4f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
