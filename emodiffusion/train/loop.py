"""The generic training loop shared by the three stages.

Deterministic and resumable: the epoch's clip order comes from (seed, epoch), crops from
(seed, epoch, clip), and every other draw (VAE noise, diffusion steps, augmentation, condition
dropout) from generators saved with each checkpoint, so an interrupted run resumed with
``--resume`` takes exactly the same steps as one that was never stopped.
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.distributed as dist
from torch import nn

from emodiffusion import fileio
from emodiffusion.data.dataset import collate_clips
from emodiffusion.train.config import RunConfig, StageConfig
from emodiffusion.train.state import EMA, load_rng, load_training_state, save_rng, save_training_state


@dataclass
class DistInfo:
    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def setup_distributed(device_pref: str) -> tuple[DistInfo, torch.device]:
    """torchrun sets WORLD_SIZE/RANK/LOCAL_RANK; NCCL on GPUs, gloo on the CPU."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    info = DistInfo(int(os.environ.get("RANK", "0")), world, int(os.environ.get("LOCAL_RANK", "0")))
    if device_pref == "auto":
        device = torch.device(f"cuda:{info.local_rank}" if torch.cuda.is_available() else "cpu")
    else:
        device = torch.device(device_pref)
        if device.type == "cuda" and world > 1:
            device = torch.device(f"cuda:{info.local_rank}")
    if device.type == "cuda":
        torch.cuda.set_device(device)
    if world > 1 and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    return info, device


def autocast_context(amp: str, device: torch.device):
    if amp == "none":
        return contextlib.nullcontext()
    if amp == "fp16" and device.type != "cuda":
        raise ValueError("train.amp = 'fp16' needs a CUDA device (use 'bf16' or 'none' on the CPU)")
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16 if amp == "bf16" else torch.float16)


class CsvLog:
    """Rows of numbers, rewritten atomically on each flush; resumable by step."""

    def __init__(self, path: Path, keep_until_step: int | None):
        self.path = path
        self.rows: list[dict] = []
        if keep_until_step is not None and path.exists():
            with open(path, newline="") as f:
                self.rows = [r for r in csv.DictReader(f) if int(r["step"]) <= keep_until_step]
        self.tb = None
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(path.parent / "tensorboard"))
        except Exception:  # TensorBoard is optional
            self.tb = None

    def add(self, row: dict) -> None:
        self.rows.append(row)
        if self.tb is not None:
            for k, v in row.items():
                if k not in ("step", "epoch") and isinstance(v, (int, float)):
                    self.tb.add_scalar(k, v, row["step"])

    def flush(self) -> None:
        keys: list[str] = []
        for r in self.rows:
            keys += [k for k in r if k not in keys]
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=keys)
        writer.writeheader()
        writer.writerows(self.rows)
        fileio.write_text(self.path, buf.getvalue(), overwrite=True)
        if self.tb is not None:
            self.tb.flush()


class Trainer:
    """Optimises ``trainable`` by minimising ``loss_module(batch, generator)["total"]``.

    ``prepare_items(items, aug_generator)`` may change items before collation (augmentation).
    """

    def __init__(self, *, run: RunConfig, stage: str, stage_cfg: StageConfig, loss_module: nn.Module,
                 trainable: nn.Module, dataset, val_dataset, stage_dir: Path, device: torch.device,
                 dist_info: DistInfo, prepare_items=None):
        self.run, self.stage, self.cfg = run, stage, stage_cfg
        self.loss_module, self.trainable = loss_module, trainable
        self.dataset, self.val_dataset = dataset, val_dataset
        self.stage_dir, self.device, self.dist = stage_dir, device, dist_info
        self.prepare_items = prepare_items
        params = [p for p in trainable.parameters() if p.requires_grad]
        self.optimizer = torch.optim.AdamW(params, lr=stage_cfg.lr, weight_decay=stage_cfg.weight_decay)
        self.ema = EMA(trainable, run.train.ema_decay) if run.train.ema_decay > 0 else None
        seed = run.train.seed + 7919 * dist_info.rank
        self.generator = torch.Generator(device=device).manual_seed(seed)
        self.aug_generator = torch.Generator().manual_seed(seed + 1)
        if run.train.amp == "fp16" and device.type != "cuda":
            raise ValueError("train.amp = 'fp16' needs a CUDA device (use 'bf16' or 'none' on the CPU)")
        self.scaler = torch.amp.GradScaler("cuda") if run.train.amp == "fp16" else None
        self.model = loss_module
        if dist_info.world > 1:
            self.model = nn.parallel.DistributedDataParallel(
                loss_module, device_ids=[device.index] if device.type == "cuda" else None)
        per_rank = len(dataset) // dist_info.world
        if per_rank == 0:
            raise ValueError(f"{len(dataset)} training clips cannot be shared by {dist_info.world} processes")
        self.steps_per_epoch = math.ceil(per_rank / stage_cfg.batch_size)
        total = stage_cfg.epochs * self.steps_per_epoch
        self.total_steps = min(total, stage_cfg.max_steps) if stage_cfg.max_steps else total
        self.step = 0

    # -- data ---------------------------------------------------------------------------------
    def epoch_batches(self, epoch: int) -> list[list[int]]:
        g = torch.Generator().manual_seed(self.run.train.seed * 1_000_003 + epoch)
        order = torch.randperm(len(self.dataset), generator=g).tolist()
        per_rank = len(order) // self.dist.world
        mine = order[self.dist.rank::self.dist.world][:per_rank]
        bs = self.cfg.batch_size
        return [mine[i:i + bs] for i in range(0, len(mine), bs)]

    def _batch(self, indices: list[int], dataset, augment: bool) -> dict:
        items = [dataset[i] for i in indices]
        if augment and self.prepare_items is not None:
            items = self.prepare_items(items, self.aug_generator)
        batch = collate_clips(items)
        return {k: (v.to(self.device) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}

    # -- checkpoints --------------------------------------------------------------------------
    def save(self, epoch: int, batch_in_epoch: int, done: bool) -> None:
        progress = {"step": self.step, "epoch": epoch, "batch_in_epoch": batch_in_epoch, "done": done,
                    "world": self.dist.world}
        if self.dist.is_main:
            save_training_state(self.stage_dir, trainable=self.trainable, ema=self.ema, optimizer=self.optimizer,
                                progress=progress, config=self.run.to_json(),
                                scaler_state=self.scaler.state_dict() if self.scaler else None)
        save_rng(self.stage_dir, self.dist.rank, self.step, {"step": self.generator, "augment": self.aug_generator})
        if self.dist.world > 1:
            dist.barrier()

    def resume(self) -> dict:
        extra = load_training_state(self.stage_dir, trainable=self.trainable, ema=self.ema,
                                    optimizer=self.optimizer, device=self.device)
        progress = extra["progress"]
        if progress.get("world", 1) != self.dist.world:
            raise ValueError(f"{self.stage_dir}: checkpoint was written by {progress.get('world')} processes, "
                             f"resuming with {self.dist.world} would change the data order")
        if self.scaler is not None and extra.get("scaler"):
            self.scaler.load_state_dict(extra["scaler"])
        self.step = progress["step"]
        load_rng(self.stage_dir, self.dist.rank, self.step, {"step": self.generator, "augment": self.aug_generator})
        return progress

    # -- the loop -----------------------------------------------------------------------------
    def _lr(self) -> float:
        warm = self.cfg.warmup_steps
        return self.cfg.lr * (min(1.0, (self.step + 1) / warm) if warm > 0 else 1.0)

    def train_step(self, batch: dict) -> dict:
        for group in self.optimizer.param_groups:
            group["lr"] = self._lr()
        self.loss_module.train()
        with autocast_context(self.run.train.amp, self.device):
            losses = self.model(batch, self.generator)
        total = losses["total"]
        if not torch.isfinite(total):
            raise FloatingPointError(f"{self.stage}: loss is {total.item()} at step {self.step}; "
                                     "lower the learning rate or check the data")
        self.optimizer.zero_grad(set_to_none=True)
        params = [p for g in self.optimizer.param_groups for p in g["params"]]
        if self.scaler is not None:
            self.scaler.scale(total).backward()
            self.scaler.unscale_(self.optimizer)
        else:
            total.backward()
        if self.cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(params, self.cfg.grad_clip)
        if self.scaler is not None:
            self.scaler.step(self.optimizer)
            self.scaler.update()
        else:
            self.optimizer.step()
        if self.ema is not None:
            self.ema.update(self.trainable)
        self.step += 1
        return {k: float(v.detach()) for k, v in losses.items() if isinstance(v, torch.Tensor) and v.numel() == 1}

    @torch.no_grad()
    def validate(self) -> dict:
        if self.val_dataset is None:
            return {}
        self.loss_module.eval()
        g = torch.Generator(device=self.device).manual_seed(self.run.train.seed + 12345)  # same draws each time
        sums: dict[str, float] = {}
        n = 0
        bs = self.cfg.batch_size
        for i in range(0, len(self.val_dataset), bs):
            batch = self._batch(list(range(i, min(i + bs, len(self.val_dataset)))), self.val_dataset, augment=False)
            with autocast_context(self.run.train.amp, self.device):
                losses = self.loss_module(batch, g)
            k = len(batch["ids"])
            for key, v in losses.items():
                if isinstance(v, torch.Tensor) and v.numel() == 1:
                    sums[key] = sums.get(key, 0.0) + float(v) * k
            n += k
        return {f"val/{k}": v / n for k, v in sums.items()}

    def fit(self, *, resume: bool, stop_after: int | None = None) -> bool:
        """Train to the end (True) or until ``stop_after`` steps of this call (False; checkpointed)."""
        from tqdm import tqdm

        start_epoch, skip = 0, 0
        if resume:
            progress = self.resume()
            if progress["done"]:
                if self.ema is not None:
                    self.ema.copy_to(self.trainable)
                return True
            start_epoch, skip = progress["epoch"], progress["batch_in_epoch"]
        log = CsvLog(self.stage_dir / "log.csv", keep_until_step=self.step if resume else None) if self.dist.is_main else None
        bar = tqdm(total=self.total_steps, initial=self.step, desc=self.stage, disable=not self.dist.is_main,
                   dynamic_ncols=True)
        steps_this_call, t0 = 0, time.time()
        epoch = start_epoch
        try:
            while self.step < self.total_steps:
                self.dataset.set_epoch(epoch)
                batches = self.epoch_batches(epoch)
                for b, indices in enumerate(batches):
                    if b < skip:
                        continue
                    losses = self.train_step(self._batch(indices, self.dataset, augment=True))
                    steps_this_call += 1
                    bar.update(1)
                    bar.set_postfix(loss=f"{losses['total']:.4g}", epoch=epoch)
                    end_of_epoch = b == len(batches) - 1
                    finished = self.step >= self.total_steps
                    if log is not None and (self.step % self.run.train.log_every == 0 or finished or end_of_epoch):
                        log.add({"step": self.step, "epoch": epoch, "lr": self._lr(),
                                 "seconds": round(time.time() - t0, 3), **losses})
                    next_pos = (epoch + 1, 0) if end_of_epoch else (epoch, b + 1)
                    if finished:
                        break
                    every = self.run.train.val_every
                    if end_of_epoch and every and (epoch + 1) % every == 0 and log is not None:
                        val = self.validate()  # before any checkpoint, so a resumed log has it too
                        if val:
                            log.add({"step": self.step, "epoch": epoch, **val})
                    if stop_after is not None and steps_this_call >= stop_after:
                        self.save(*next_pos, done=False)
                        if log is not None:
                            log.flush()
                        return False
                    if self.step % self.run.train.checkpoint_every == 0 or end_of_epoch:
                        self.save(*next_pos, done=False)
                        if log is not None:
                            log.flush()
                skip = 0
                if self.step >= self.total_steps:
                    break
                epoch += 1
            val = self.validate() if self.dist.is_main and self.run.train.val_every else {}
            if log is not None:
                if val:
                    log.add({"step": self.step, "epoch": epoch, **val})
                log.flush()
            self.save(epoch, 0, done=True)
        finally:
            bar.close()
        if self.ema is not None:
            self.ema.copy_to(self.trainable)  # the weights to export are the averaged ones
        return True
