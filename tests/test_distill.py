"""tools/distill_one_step.py's loss on a tiny random model: the student's one step is the
sampler's one step, and training it moves one step toward the teacher's two."""

import copy
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))

import distill_one_step as distill  # noqa: E402
from emodiffusion.models.config import (AdapterConfig, AudioEncoderConfig, DenoiserConfig, DiffusionConfig,  # noqa: E402
                                        DualVAEConfig, ModelConfig, TransformerConfig, VAEConfig)
from emodiffusion.models.emodiffusion import EmoDiffusion  # noqa: E402

TINY = TransformerConfig(layers=3, heads=2, ff_dim=32, dropout=0.0)


def tiny(prediction):  # emotion conditioning on, as the shipped denoisers have it
    torch.manual_seed(0)
    cfg = ModelConfig(audio=AudioEncoderConfig(out_dim=16, n_mels=20, transformer=TransformerConfig(layers=1, heads=2, ff_dim=16, dropout=0.0)),
                      vae=DualVAEConfig(vae=VAEConfig(latent_dim=16, transformer=TINY)),
                      denoiser=DenoiserConfig(transformer=TINY, emotion_conditioning=True),
                      adapter=AdapterConfig(d_model=16, transformer=TransformerConfig(layers=4, heads=2, ff_dim=16, dropout=0.0)),
                      diffusion=DiffusionConfig(prediction=prediction))
    return EmoDiffusion(cfg).eval()


def test_the_students_one_step_is_the_samplers_one_step_and_training_closes_the_gap():
    audio = torch.randn(4, 640 * 8) * 0.1
    for prediction in ("epsilon", "sample"):
        teacher = tiny(prediction)
        student = copy.deepcopy(teacher)
        with torch.no_grad():  # the teacher at one step against itself: the same z_0 but for rounding
            same = distill.distil(teacher, student, audio, 1, torch.Generator().manual_seed(0))
            # steered, with guidance: some windows with an emotion, one with none (-1)
            steered = distill.distil(teacher, student, audio, 1, torch.Generator().manual_seed(0),
                                     emotion=torch.tensor([3, -1, 0, 8]), intensity=torch.tensor([1.0, 0.5, 0.3, 0.8]),
                                     scale=3.0)
            differs = distill.distil(teacher, student, audio, 2, torch.Generator().manual_seed(0),
                                     emotion=torch.tensor([3, -1, 0, 8]), intensity=torch.tensor([1.0, 0.5, 0.3, 0.8]),
                                     scale=3.0)
        assert float(same) < 1e-8 and float(steered) < 1e-8, (prediction, float(same), float(steered))
        assert float(differs) > 1e-4
    params = [p for name, p in student.named_parameters() if name.startswith("denoisers.")]
    opt = torch.optim.Adam(params, lr=3e-3)
    losses = []
    for _ in range(30):  # one fixed batch and noise: the student must fit the teacher's two steps
        loss = distill.distil(teacher, student, audio, 2, torch.Generator().manual_seed(1))
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[0] > 1e-4 and losses[-1] < 0.5 * losses[0], losses[::10]


def test_crops_are_windows_of_the_clips():
    rng = np.random.default_rng(0)
    clips = [np.arange(100, dtype=np.float32), np.arange(1000, 1040, dtype=np.float32)]
    out = distill.crops(clips, 40, 50, rng).numpy()
    assert out.shape == (50, 40)
    assert all(np.array_equal(np.diff(row), np.ones(39)) for row in out)   # contiguous samples of one clip
    assert any(row[0] >= 1000 for row in out) and any(row[0] < 100 for row in out)


def test_the_pair_term_matches_the_seed_differences():
    teacher = tiny("sample")
    audio = distill.paired(torch.randn(2, 640 * 8) * 0.1)
    assert torch.equal(audio[0], audio[2]) and torch.equal(audio[1], audio[3])
    with torch.no_grad():
        plain = distill.distil(teacher, copy.deepcopy(teacher), audio, 2, torch.Generator().manual_seed(0))
        with_pairs = distill.distil(teacher, copy.deepcopy(teacher), audio, 2, torch.Generator().manual_seed(0),
                                    pair_weight=2.0)
        same = distill.distil(teacher, copy.deepcopy(teacher), audio, 1, torch.Generator().manual_seed(0), pair_weight=2.0)
    assert float(same) < 1e-8  # the teacher's own one step: no gap, in the z_0 or in their differences
    assert float(with_pairs) > float(plain) + 1e-6  # two steps: the seed differences are not met yet
    # a student that ignores z_T (the same z_0 for both draws of a pair) pays exactly the teacher's
    # seed differences between rows i and i + B/2: the targets recorded as the sampler returns them
    collapsed = copy.deepcopy(teacher)
    for den in collapsed.denoisers.values():
        torch.nn.init.zeros_(den.latent_proj.weight)  # z_t never reaches the stack
    targets = []
    sample = teacher.schedule.sample
    teacher.schedule.sample = lambda *a, **k: targets.append(sample(*a, **k)) or targets[-1]
    try:
        with torch.no_grad():
            c0 = distill.distil(teacher, collapsed, audio, 2, torch.Generator().manual_seed(0))
            targets.clear()
            c1 = distill.distil(teacher, collapsed, audio, 2, torch.Generator().manual_seed(0), pair_weight=1.0)
    finally:
        teacher.schedule.sample = sample
    expected = sum(float(torch.mean((t[:2] - t[2:]) ** 2)) for t in targets)
    assert len(targets) == 2 and expected > 1e-4
    assert abs(float(c1 - c0) - expected) < 1e-6 * max(1.0, expected), (float(c1 - c0), expected)
    with pytest.raises(ValueError, match="even number of rows"):
        distill.distil(teacher, teacher, audio[:3], 2, torch.Generator().manual_seed(0), pair_weight=1.0)
    with pytest.raises(ValueError, match="the same crop"):
        distill.distil(teacher, teacher, audio[[0, 1, 1, 0]], 2, torch.Generator().manual_seed(0), pair_weight=1.0)
