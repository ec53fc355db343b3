"""Training: ``emodiffusion train {vae,adapter,denoiser,all} --config FILE [key=value ...]``.

Stages run in the paper's order (VAE, then the Emotion Adapter, then the denoisers with both
frozen); each writes into ``train.out_dir``. See docs/model.md for the presets and the files.
"""

from __future__ import annotations

from pathlib import Path

from emodiffusion.train.config import STAGES, RunConfig, load_run_config


def run_stage(stage: str, run: RunConfig, *, resume: bool = False, force: bool = False,
              stop_after: int | None = None) -> bool:
    """Train one stage; True when it finished (False: stopped after ``stop_after`` steps)."""
    import torch

    from emodiffusion import fileio

    out_dir = Path(run.train.out_dir)
    stage_dir = out_dir / stage
    last = stage_dir / "last.json"
    if last.exists() and not (resume or force):
        raise fileio.OutputExistsError(f"{stage_dir}: holds a run already; pass --resume to continue it "
                                       "or --force to start it again")
    threads_before = torch.get_num_threads()
    if run.train.threads:
        torch.set_num_threads(run.train.threads)
    try:
        return _run_stage(stage, run, out_dir, stage_dir, last, resume=resume, stop_after=stop_after)
    finally:
        torch.set_num_threads(threads_before)  # a library call must not change the caller's setting


def _run_stage(stage: str, run: RunConfig, out_dir: Path, stage_dir: Path, last: Path, *, resume: bool,
               stop_after: int | None) -> bool:
    import torch

    from emodiffusion.train.loop import Trainer, setup_distributed
    from emodiffusion.train.stages import build_stage

    info, device = setup_distributed(run.train.device)
    torch.manual_seed(run.train.seed)  # same initial weights on every rank and every run
    built = build_stage(stage, run, out_dir, device)
    train_ds, val_ds = built.datasets
    stage_dir.mkdir(parents=True, exist_ok=True)
    trainer = Trainer(run=run, stage=stage, stage_cfg=getattr(run.train, stage), loss_module=built.loss,
                      trainable=built.trainable, dataset=train_ds, val_dataset=val_ds, stage_dir=stage_dir,
                      device=device, dist_info=info, prepare_items=built.prepare)
    finished = trainer.fit(resume=resume and last.exists(), stop_after=stop_after)
    if finished and info.is_main:
        path = built.export()
        print(f"{stage}: wrote {path} ({trainer.step} steps)")
    return finished


def run_training(stage: str, config: str | Path | None, overrides: list[str] = (), *, resume: bool = False,
                 force: bool = False, stop_after: int | None = None) -> bool:
    run = load_run_config(config, list(overrides))
    stages = STAGES if stage == "all" else (stage,)
    if stage != "all" and stage not in STAGES:
        raise ValueError(f"unknown stage {stage!r}; expected one of {', '.join(STAGES)} or all")
    if stage == "all" and run.train.denoiser.lambda_apt == 0:
        stages = ("vae", "denoiser")
    for s in stages:
        if not run_stage(s, run, resume=resume, force=force, stop_after=stop_after):
            return False
    return True
