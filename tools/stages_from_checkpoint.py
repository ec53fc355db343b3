"""The VAE and adapter stage files of a trained model, so that its denoiser stage can be retrained alone.

    .venv/bin/python tools/stages_from_checkpoint.py emodiffusion/weights/default RUN_DIR [--force]

Writes ``RUN_DIR/vae/model`` and ``RUN_DIR/adapter/model`` (what ``emodiffusion train denoiser``
loads from its ``train.out_dir``) from a pipeline folder or a run's ``emodiffusion`` checkpoint.
Use it when the run that made a checkpoint is gone and a change touches only the denoiser stage
(the audio front end, the denoisers). With ``mouth_decoder_audio`` the denoiser stage also trains
the mouth decoder: its weights here are the trained model's (a warm start, not the VAE stage's),
and its audio input is zeroed, as the VAE stage leaves it, since the audio encoder it read is
retrained. So compare a retrain from these files with a control retrained from the same files,
not with the original run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emodiffusion import fileio  # noqa: E402
from emodiffusion.models.emodiffusion import load_emodiffusion  # noqa: E402
from emodiffusion.train.stages import save_adapter_stage, save_vae_stage, stage_model_path  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", type=Path, help="a pipeline folder (with emodiffusion.json) or a run's emodiffusion stem")
    p.add_argument("run_dir", type=Path)
    p.add_argument("--force", action="store_true", help="replace stage files already in RUN_DIR")
    a = p.parse_args(argv)
    stem = a.checkpoint / "emodiffusion" if a.checkpoint.is_dir() else a.checkpoint
    model = load_emodiffusion(stem)
    targets = [stage_model_path(a.run_dir, s) for s in ("vae", "adapter")]
    for t in targets:
        if t.with_suffix(".json").exists() and not a.force:
            raise fileio.OutputExistsError(f"{t}.json exists; pass --force to replace it")
    zeroed = []
    for name, part in model.vae.parts.items():
        if part.audio_in is not None:
            with torch.no_grad():
                part.audio_in.weight.zero_()
                part.audio_in.bias.zero_()
            zeroed.append(name)
    source = {"from_checkpoint": str(stem), "audio_in_zeroed": zeroed}
    save_vae_stage(a.run_dir, model.vae, model.cfg, source)
    save_adapter_stage(a.run_dir, model.adapter, model.cfg, model.vae.regions.upper_names, source)
    print(f"wrote {targets[0]} and {targets[1]} (audio input zeroed: {', '.join(zeroed) or 'none'})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
