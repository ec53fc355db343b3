"""Where a trained run loses accuracy: the VAE, the audio embedding, or the latent denoisers.

    .venv/bin/python benchmarks/pipeline_limits.py --corpus SYNTH --run DIR [--window 50]
        [--clips 64] [--samples 8] [--emotion-given] [--out benchmarks/results/pipeline_limits]

On the first ``--clips`` test clips cut to one window (so no window joins are involved), mouth
and upper-face FBE of:

- the per-emotion mean face (true label): the bar to beat;
- the VAE's reconstruction of the ground truth: the best any latent can do;
- the audio-motion head (when the run trained one, ``train.denoiser.lambda_audio_motion``; read
  from the denoiser stage's last training state, EMA weights): a linear readout of the audio
  embedding, i.e. what the audio encoder alone knows about the motion; and that motion passed
  through the VAE (encode, decode);
- the pipeline's outputs: one sample (temperature 1), temperature 0, the mean of ``--samples``
  samples, and the denoiser's one-step z_0 estimate from pure noise (one, and the mean of
  ``--samples``).

``--emotion-given`` also scores the pipeline with each clip's true emotion and intensity (needs
a run trained with ``model.denoiser.emotion_conditioning``), against the mean face per emotion
and intensity as well.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np
import torch

from emodiffusion import fileio, metrics
from emodiffusion.blendshapes import DEFAULT_REGIONS
from emodiffusion.checkpoint import load_tensors
from emodiffusion.data.corpus import Corpus
from emodiffusion.emotions import EMOTIONS
from emodiffusion.models.baselines.mean_face import MeanFaceBaseline
from emodiffusion.pipeline import EmoDiffusionPipeline
from fbe_floor import mean_faces


def load_audio_motion_head(run: Path, dim: int):
    """The audio-motion head from the denoiser stage's last training state (EMA), or None."""
    path = run / "denoiser" / "last"
    if not path.with_suffix(".safetensors").exists():
        return None
    tensors, _ = load_tensors(path)
    if "ema/audio_motion_head.weight" not in tensors:
        return None
    head = torch.nn.Linear(dim, tensors["ema/audio_motion_head.weight"].shape[0])
    head.load_state_dict({"weight": tensors["ema/audio_motion_head.weight"], "bias": tensors["ema/audio_motion_head.bias"]})
    return head.eval()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--corpus", type=Path, required=True)
    p.add_argument("--run", type=Path, required=True, help="a finished training run's out_dir")
    p.add_argument("--window", type=int, default=None, help="the run's training crop (frames), for runs that did not save it")
    p.add_argument("--clips", type=int, default=64)
    p.add_argument("--samples", type=int, default=8)
    p.add_argument("--emotion-given", action="store_true")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/pipeline_limits"))
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    pipe = EmoDiffusionPipeline.from_run(a.run, window_frames=a.window)
    a.window = pipe.settings.window_frames
    m = pipe.model.eval()
    corpus = Corpus(a.corpus)
    recs = [r for r in corpus.split("test") if r.frames >= a.window][: a.clips]
    if not recs:
        raise SystemExit(f"{a.corpus}: no test clip of {a.window} frames")
    W, spf, B = a.window, round(pipe.model.audio_encoder.samples_per_frame), len(recs)
    x = torch.stack([torch.from_numpy(corpus.load_blendshapes(r)[:W]) for r in recs])
    audio = torch.stack([torch.from_numpy(np.ascontiguousarray(corpus.load_audio(r)[: W * spf], np.float32)) for r in recs])
    mask = torch.ones(B, W, dtype=torch.bool)
    gts = list(x.numpy())
    up, mo = list(DEFAULT_REGIONS.upper), list(DEFAULT_REGIONS.mouth)
    rows: dict[str, dict] = {}

    def score(name, y):
        y = list(y.numpy()) if torch.is_tensor(y) else y
        y = [np.clip(v, 0.0, 1.0) for v in y]  # as the pipeline delivers them
        rows[name] = {"mouth_FBE": metrics.fbe(y, gts, mo), "upper_FBE": metrics.fbe(y, gts, up)}
        print(f"{name:60s} mouth {rows[name]['mouth_FBE']:.4f} upper {rows[name]['upper_FBE']:.4f}", flush=True)

    base = MeanFaceBaseline.fit(corpus)
    score("per-emotion mean face (true label)", [base.predict(None, W, record=r) for r in recs])
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        z = m.vae.encode(x, mask)
        score("VAE reconstruction of the ground truth", m.vae.decode(z, mask))
        cond, cmask = m.audio_encoder(audio, None, W)
        head = load_audio_motion_head(a.run, cond.shape[-1])
        if head is not None:
            parts = m.vae.split(head(cond))
            motion = m.vae.merge({k: m.vae.parts[k].destandardize(v) for k, v in parts.items()})
            score("audio-motion head (linear readout of the audio embedding)", motion)
            score("  the same, encoded and decoded by the VAE", m.vae.decode(m.vae.encode(motion, mask), mask))
        samples = [m.generate(audio, num_frames=W, generator=g)[0] for _ in range(a.samples)]
        score("pipeline: one sample (temperature 1)", samples[0])
        score("pipeline: temperature 0", m.generate(audio, num_frames=W, generator=g, temperature=0.0)[0])
        score(f"pipeline: mean of {a.samples} samples", torch.stack(samples).mean(0))
        one_step = []
        for _ in range(a.samples):
            est = {}
            for part, den in m.denoisers.items():
                tt = torch.full((B,), m.schedule.cfg.train_steps - 1)
                z_t = torch.randn(z[part].shape, generator=g)
                out = den(z_t, tt, cond, cmask, None, None)
                est[part] = m.latent_norm[part].denormalize(m.schedule.output_to_z0(z_t, tt, out))
            one_step.append(m.vae.decode(est, mask))
        score("denoiser's one-step z_0 estimate from noise", one_step[0])
        score(f"  mean of {a.samples}", torch.stack(one_step).mean(0))
        if a.emotion_given:
            if not m.cfg.denoiser.emotion_conditioning:
                raise SystemExit(f"{a.run}: trained without emotion conditioning; drop --emotion-given")
            emo = torch.tensor([EMOTIONS.index(r.emotion) for r in recs])
            inten = torch.tensor([float(r.intensity) for r in recs])
            cells = mean_faces(corpus, lambda r: (r.emotion, r.intensity))
            score("per-emotion-and-intensity mean face (true labels)",
                  [np.repeat(cells[(r.emotion, r.intensity)][None], W, 0) for r in recs])
            given = [m.generate(audio, num_frames=W, generator=g, emotion=emo, intensity=inten)[0] for _ in range(a.samples)]
            score("pipeline, emotion given: one sample", given[0])
            score("pipeline, emotion given: temperature 0",
                  m.generate(audio, num_frames=W, generator=g, emotion=emo, intensity=inten, temperature=0.0)[0])
            score(f"pipeline, emotion given: mean of {a.samples} samples", torch.stack(given).mean(0))
    wall = time.perf_counter() - t0
    lines = [f"# Where {a.run.name} loses accuracy ({B} test clips of {a.corpus.name}, first {W} frames)", "",
             "| output | mouth FBE | upper FBE |", "|---|---|---|"]
    lines += [f"| {k.strip()} | {v['mouth_FBE']:.4f} | {v['upper_FBE']:.4f} |" for k, v in rows.items()]
    lines += ["", f"{platform.machine()}, {torch.get_num_threads()} threads, {wall:.0f} s; "
              f"`benchmarks/pipeline_limits.py --corpus {a.corpus.name} --run {a.run} --window {W} --clips {a.clips} "
              f"--samples {a.samples}{' --emotion-given' if a.emotion_given else ''}`"]
    fileio.write_json(a.out.with_suffix(".json"), {"run": str(a.run), "clips": B, "window": W, "rows": rows,
                                                   "seconds": wall}, overwrite=True)
    fileio.write_text(a.out.with_suffix(".md"), "\n".join(lines) + "\n", overwrite=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
