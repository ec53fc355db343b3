"""Train a baseline with the project's Trainer on exactly EmoDiffusion's data and audio features.

    python -m emodiffusion.train.baselines NAME --run-config configs/cpu-small.json \
        [--baseline-config my_faceformer.json] [dotted.key=value ...] [--resume]

The run config is the one EmoDiffusion was trained with: its ``data`` block gives the corpus,
the splits and the crop length, its ``train`` block the seed, EMA, augmentation and logging, and
its ``model.audio`` block the audio front end (used unless the baseline config sets ``audio``).
Training budgets: the single-stage baselines use ``train.denoiser`` (the stage that learns
audio -> motion in EmoDiffusion); CodeTalker's VQ stage uses ``train.vae`` (the motion prior)
and its predictor stage ``train.denoiser``. Output: ``<train.out_dir>/baselines/<name>/``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from emodiffusion import fileio
from emodiffusion.models.baselines.registry import BASELINES, build_baseline, config_from_json, save_baseline
from emodiffusion.jsonconfig import ConfigError
from emodiffusion.train.config import RunConfig, StageConfig, load_run_config
from emodiffusion.timing import samples_per_frame

STAGE_BUDGET = {"main": "denoiser", "vq": "vae", "predictor": "denoiser"}


def baseline_dir(run: RunConfig, name: str) -> Path:
    return Path(run.train.out_dir) / "baselines" / name


def baseline_config(name: str, run: RunConfig, data: dict | None = None, where: str = "baseline config"):
    """The baseline's config; ``audio`` defaults to the run's (the same front end as EmoDiffusion)."""
    data = dict(data or {})
    data.setdefault("audio", run.model.audio.to_json())
    return config_from_json(name, data, where)


def train_baseline(name: str, run: RunConfig, cfg=None, *, resume: bool = False, force: bool = False,
                   stop_after: int | None = None, stage_cfgs: dict[str, StageConfig] | None = None) -> Path | None:
    """Train every stage of baseline ``name``; the saved model's path, or None if stopped early."""
    from emodiffusion.train.loop import Trainer, setup_distributed
    from emodiffusion.train.stages import augmenter, feature_cache_dir, make_datasets

    cfg = cfg if cfg is not None else baseline_config(name, run)
    out = baseline_dir(run, name)
    if (out / "model.json").exists() and not (resume or force):
        raise fileio.OutputExistsError(f"{out}: holds a trained {name} already; pass --resume or --force")
    if run.train.threads:
        torch.set_num_threads(run.train.threads)
    info, device = setup_distributed(run.train.device)
    torch.manual_seed(run.train.seed)  # the same initial weights for the same seed
    model = build_baseline(name, cfg).to(device)
    enc = model.audio_encoder
    spf = round(samples_per_frame(enc.sample_rate, enc.fps))
    use_cache = cfg.audio.kind == "wav2vec2" and not run.train.augment.enabled
    train_ds, val_ds = make_datasets(run, feature_encoder=enc if use_cache else None, cache_dir=feature_cache_dir(run),
                                     phones=cfg.audio.phones)
    prepare = augmenter(run, enc.sample_rate, spf) if run.train.augment.enabled else None
    for stage in model.stages:
        stage_cfg = (stage_cfgs or {}).get(stage) or getattr(run.train, STAGE_BUDGET[stage])
        stage_dir = out / stage
        last = stage_dir / "last.json"
        if last.exists() and not (resume or force):
            raise fileio.OutputExistsError(f"{stage_dir}: holds a run already; pass --resume or --force")
        trainable = model.trainable(stage)
        stage_dir.mkdir(parents=True, exist_ok=True)
        trainer = Trainer(run=run, stage=f"{name}/{stage}", stage_cfg=stage_cfg, loss_module=model, trainable=trainable,
                          dataset=train_ds, val_dataset=val_ds, stage_dir=stage_dir, device=device, dist_info=info,
                          prepare_items=prepare)
        if not trainer.fit(resume=resume and last.exists(), stop_after=stop_after):
            return None
    model.eval()
    if not info.is_main:
        return None
    path = save_baseline(out / "model", model, overwrite=True, extra={"run_config": run.to_json()})
    print(f"{name}: wrote {path}")
    return path


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m emodiffusion.train.baselines", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("name", choices=sorted(BASELINES))
    p.add_argument("overrides", nargs="*", help="dotted.key=value settings over the run config")
    p.add_argument("--run-config", type=Path, default=None, help="the EmoDiffusion run config (data, train, model.audio)")
    p.add_argument("--baseline-config", type=Path, default=None, help="JSON of the baseline's own settings")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--force", action="store_true")
    p.add_argument("--stop-after", type=int, default=None)
    args = p.parse_intermixed_args(argv)
    run = load_run_config(args.run_config, args.overrides)
    data = None
    if args.baseline_config is not None:
        try:
            data = json.loads(args.baseline_config.read_text())
        except FileNotFoundError:
            raise ConfigError(f"{args.baseline_config}: no such baseline config file") from None
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{args.baseline_config}: not valid JSON ({exc})") from None
        if isinstance(data, dict):
            data.pop("comment", None)  # a free-text note at the top level is allowed
    cfg = baseline_config(args.name, run, data, where=str(args.baseline_config or "baseline config"))
    if train_baseline(args.name, run, cfg, resume=args.resume, force=args.force, stop_after=args.stop_after) is None:
        print("stopped early; continue with --resume")


if __name__ == "__main__":
    main()
