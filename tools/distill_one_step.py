"""Distil a pipeline's two DDIM steps into one: progressive distillation, one halving (issue 14).

    OMP_NUM_THREADS=1 python tools/distill_one_step.py --corpus /work/synth2000 --out FOLDER
        [--checkpoint emodiffusion/weights/default] [--updates 2000] [--batch 32] [--lr 5e-5] [--seed 0]
        [--emotion-share 0.5] [--pair-weight 0]

Teacher: the pipeline's denoisers at DDIM 2 (its shipped sampler and steps). Student: a copy of
them, trained so that ONE DDIM step from z_T (its z_0 estimate at the one-step schedule's
timestep) lands where the teacher's two steps land from the same z_T and audio (Salimans & Ho
2022, "Progressive distillation", one halving; MSE in the normalised latent of each region).
Plain DDIM 1 on the teacher returns its first z_0 estimate, the mean over the noise: the seeds'
animations collapse toward one another (benchmarks/sampler_quality.py: seed spread 0.032 against
DDIM 50's 0.057, and it fails the quality gate); the student keeps z_T's say in the result.
Audio only (no emotion token: the default's condition) unless ``--emotion-share`` gives the
fraction of windows that get a random emotion and intensity (0.3-1): the teacher then steps with
classifier-free guidance at the pipeline's guidance scale, and so does the student's one step
(its conditional and unconditional passes both trained), as the pipeline steers. The training windows are random
``window_frames`` crops of the corpus's train split (clips shorter than a window are left out and
counted); the audio encoder, the VAE and the adapter stay the teacher's, frozen. Writes a
pipeline folder: the student model, the teacher's settings with ``steps`` 1, its emotion reader.

``--pair-weight W`` (> 0) keeps the seeds apart: each batch holds every crop twice, with the same
condition and two draws of z_T, and adds W times the MSE between the student's and the teacher's
DIFFERENCES of the two z_0 (the part of the result z_T decides, which the plain loss lets shrink:
the students without it lay 0.52-0.77 x as far apart as DDIM 50's seeds, docs/inference.md).
With dropout in the denoisers the two rows of a pair would draw different dropout, and the term
would count that noise too; the shipped denoisers have none.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emodiffusion.data.corpus import Corpus  # noqa: E402
from emodiffusion.emotions import NUM_EMOTIONS  # noqa: E402
from emodiffusion.models.denoiser import NULL_EMOTION  # noqa: E402
from emodiffusion.pipeline import DEFAULT_CHECKPOINT, EmoDiffusionPipeline  # noqa: E402


def crops(audios: list[np.ndarray], samples: int, batch: int, rng: np.random.Generator) -> torch.Tensor:
    """[batch, samples]: a random window of a random clip each."""
    out = np.empty((batch, samples), np.float32)
    for row, k in zip(out, rng.integers(len(audios), size=batch)):
        start = int(rng.integers(len(audios[k]) - samples + 1))
        row[:] = audios[k][start:start + samples]
    return torch.from_numpy(out)


def distil(teacher, student, audio: torch.Tensor, teacher_steps: int, generator: torch.Generator, *,
           emotion: torch.Tensor | None = None, intensity: torch.Tensor | None = None, scale: float = 1.0,
           pair_weight: float = 0.0) -> torch.Tensor:
    """The distillation loss of one batch: per region, the student's one-step z_0 against the
    teacher's ``teacher_steps``-step z_0 from the same z_T; ``emotion`` labels [B] (-1: none) and
    ``intensity`` [B] step both with guidance at ``scale``. ``pair_weight`` > 0: rows i and
    i + B/2 are the same crop and condition (``paired``), and the difference of their z_0 is matched too."""
    if pair_weight > 0 and audio.shape[0] % 2:
        raise ValueError(f"a paired batch needs an even number of rows, got {audio.shape[0]}")
    half = audio.shape[0] // 2
    if pair_weight > 0 and not torch.equal(audio[:half], audio[half:]):
        raise ValueError("a paired batch needs rows i and i + B/2 to be the same crop (distill_one_step.paired)")
    with torch.no_grad():
        cond, mask = teacher.audio_encoder(audio)
    schedule = teacher.schedule
    t_one = torch.full((audio.shape[0],), schedule.ddim_timesteps(1)[0], dtype=torch.long)
    v = teacher.cfg.vae.vae
    shape = (audio.shape[0], v.latent_tokens, v.latent_dim)
    loss = cond.new_zeros(())
    for part, den in teacher.denoisers.items():
        with torch.no_grad():
            prepared = den.prepare(cond, mask)
            z_T = torch.randn(shape, generator=generator)
            eps_fn = lambda z, t, den=den, prepared=prepared: schedule.output_to_eps(  # noqa: E731
                z, t, den.guided(z, t, prepared, None, emotion, intensity, scale))
            target = schedule.sample("ddim", eps_fn, shape, steps=teacher_steps, generator=generator, z_T=z_T)
        s = student.denoisers[part]
        z0 = schedule.output_to_z0(z_T, t_one, s.guided(z_T, t_one, s.prepare(cond, mask), None, emotion, intensity, scale))
        loss = loss + torch.mean((z0 - target) ** 2)
        if pair_weight > 0:
            loss = loss + pair_weight * torch.mean(((z0[:half] - z0[half:]) - (target[:half] - target[half:])) ** 2)
    return loss


def paired(x: torch.Tensor | None) -> torch.Tensor | None:
    """Every row twice: [B, ...] -> [2B, ...], rows i and i + B the same (``distil``'s pairs)."""
    return None if x is None else torch.cat([x, x])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--corpus", type=Path, required=True)
    p.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT, help="the teacher pipeline")
    p.add_argument("--out", type=Path, required=True, help="the student's pipeline folder (new)")
    p.add_argument("--updates", type=int, default=2000)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--lr", type=float, default=5e-5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--emotion-share", type=float, default=0.0, help="fraction of windows with a random emotion (0..1)")
    p.add_argument("--pair-weight", type=float, default=0.0, help="weight of the seed-difference term (0: off)")
    a = p.parse_args(argv)
    if a.pair_weight < 0 or (a.pair_weight > 0 and a.batch % 2):
        p.error(f"--pair-weight needs a value >= 0 and an even --batch, got {a.pair_weight} and {a.batch}")
    if not 0.0 <= a.emotion_share <= 1.0:
        p.error(f"--emotion-share must be in 0..1, got {a.emotion_share}")
    if a.out.exists():
        p.error(f"--out {a.out}: exists; give a new folder")
    torch.set_num_threads(1)
    torch.manual_seed(a.seed)
    pipe = EmoDiffusionPipeline.from_pretrained(a.checkpoint)
    s = pipe.settings
    if s.sampler != "ddim" or s.steps != 2:
        raise SystemExit(f"{a.checkpoint}: the teacher samples with {s.sampler} {s.steps}; this recipe halves DDIM 2")
    teacher = pipe.model.eval()
    student = copy.deepcopy(teacher)
    for name, prm in student.named_parameters():
        prm.requires_grad_(name.startswith("denoisers."))
    student.train()
    corpus = Corpus(a.corpus)
    samples = int(round(s.window_frames / pipe.fps * pipe.sample_rate))
    audios = [corpus.load_audio(r) for r in corpus.split("train")]
    short = sum(len(x) < samples for x in audios)
    audios = [x for x in audios if len(x) >= samples]
    print(f"{len(audios)} training clips ({short} shorter than a {samples}-sample window left out)", flush=True)
    params = [prm for prm in student.parameters() if prm.requires_grad]
    opt = torch.optim.AdamW(params, lr=a.lr, weight_decay=0.0)
    rng, gen = np.random.default_rng(a.seed), torch.Generator().manual_seed(a.seed)
    t0, running = time.time(), []
    scale = teacher.cfg.diffusion.guidance_scale if s.guidance_scale is None else s.guidance_scale
    steered = a.emotion_share > 0 and teacher.cfg.denoiser.emotion_conditioning
    rows = a.batch // 2 if a.pair_weight > 0 else a.batch  # distinct crops per batch
    twice = paired if a.pair_weight > 0 else (lambda x: x)
    for update in range(1, a.updates + 1):
        emotion = intensity = None
        if steered:
            given = torch.from_numpy(rng.random(rows) < a.emotion_share)
            labels = torch.from_numpy(rng.integers(NUM_EMOTIONS, size=rows))
            emotion = torch.where(given, labels, torch.full_like(labels, NULL_EMOTION))
            intensity = torch.from_numpy(rng.uniform(0.3, 1.0, rows).astype(np.float32))
        loss = distil(teacher, student, twice(crops(audios, samples, rows, rng)), s.steps, gen, emotion=twice(emotion),
                      intensity=twice(intensity), scale=scale, pair_weight=a.pair_weight)
        opt.zero_grad()
        loss.backward()
        opt.step()
        running.append(float(loss.detach()))
        if update % 100 == 0 or update == a.updates:
            print(f"update {update}: loss {np.mean(running):.4f} ({time.time() - t0:.0f} s)", flush=True)
            running = []
    student.eval()
    trained_on = {**s.trained_on, "distilled": f"tools/distill_one_step.py --corpus {a.corpus} --checkpoint "
                  f"{a.checkpoint} --updates {a.updates} --batch {a.batch} --lr {a.lr:g} --seed {a.seed} "
                  f"--emotion-share {a.emotion_share:g} --pair-weight {a.pair_weight:g}"}
    settings = dataclasses.replace(s, steps=1, trained_on=trained_on)
    EmoDiffusionPipeline(student, settings, reader=pipe.reader).save_pretrained(a.out)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
