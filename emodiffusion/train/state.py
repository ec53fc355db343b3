"""Resumable training state: weights, EMA, optimizer, RNG streams, progress.

    <stage>/last.safetensors + last.json   trainable weights ("model/..."), EMA ("ema/..."),
                                           optimizer tensors ("optim/<param>/<name>"); the JSON
                                           holds progress, optimizer hyper-parameters, scaler
    <stage>/rng-rank<r>.json               every RNG stream of rank r (base64), with its step

All through emodiffusion.checkpoint / fileio: atomic files, no pickles.
"""

from __future__ import annotations

import base64
import json
from pathlib import Path

import torch
from torch import nn

from emodiffusion import fileio
from emodiffusion.checkpoint import CheckpointError, check_state_dict, load_tensors, save_tensors


class EMA:
    """Exponential moving average of a module's floating-point parameters and buffers.

    The decay ramps up as min(decay, (1 + n) / (10 + n)) so early averages are not dominated
    by the random initialisation.
    """

    def __init__(self, module: nn.Module, decay: float):
        self.decay = decay
        self.updates = 0
        self.shadow = {k: v.detach().clone() for k, v in module.state_dict().items()}

    @torch.no_grad()
    def update(self, module: nn.Module) -> None:
        self.updates += 1
        d = min(self.decay, (1 + self.updates) / (10 + self.updates))
        for k, v in module.state_dict().items():
            if v.dtype.is_floating_point:
                self.shadow[k].mul_(d).add_(v.detach(), alpha=1 - d)
            else:
                self.shadow[k].copy_(v)

    def copy_to(self, module: nn.Module) -> None:
        module.load_state_dict(self.shadow, strict=True)


def _flatten_optimizer(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    state = opt.state_dict()
    tensors, scalars = {}, {}
    for idx, entries in state["state"].items():
        for name, value in entries.items():
            if isinstance(value, torch.Tensor):
                tensors[f"optim/{idx}/{name}"] = value
            else:
                scalars[f"{idx}/{name}"] = value
    return tensors, {"param_groups": state["param_groups"], "scalars": scalars}


def _unflatten_optimizer(tensors: dict[str, torch.Tensor], meta: dict) -> dict:
    state: dict[int, dict] = {}
    for key, value in tensors.items():
        if key.startswith("optim/"):
            _, idx, name = key.split("/", 2)
            state.setdefault(int(idx), {})[name] = value
    for key, value in meta["scalars"].items():
        idx, name = key.split("/", 1)
        state.setdefault(int(idx), {})[name] = value
    return {"state": state, "param_groups": meta["param_groups"]}


def _b64(t: torch.Tensor) -> str:
    return base64.b64encode(t.cpu().numpy().tobytes()).decode("ascii")


def _unb64(s: str) -> torch.Tensor:
    return torch.frombuffer(bytearray(base64.b64decode(s)), dtype=torch.uint8).clone()


def rng_path(stage_dir: Path, rank: int) -> Path:
    return stage_dir / f"rng-rank{rank}.json"


def save_rng(stage_dir: Path, rank: int, step: int, generators: dict[str, torch.Generator]) -> None:
    data = {"step": step, "torch": _b64(torch.get_rng_state()),
            "generators": {k: _b64(g.get_state()) for k, g in generators.items()}}
    if torch.cuda.is_available():
        data["cuda"] = [_b64(s) for s in torch.cuda.get_rng_state_all()]
    fileio.write_json(rng_path(stage_dir, rank), data, overwrite=True, indent=None)


def load_rng(stage_dir: Path, rank: int, step: int, generators: dict[str, torch.Generator]) -> None:
    path = rng_path(stage_dir, rank)
    if not path.is_file():
        raise CheckpointError(f"{path}: missing (RNG state of rank {rank}); cannot resume exactly")
    data = json.loads(path.read_text())
    if data.get("step") != step:
        raise CheckpointError(f"{path}: RNG state is for step {data.get('step')}, the checkpoint for step {step}")
    torch.set_rng_state(_unb64(data["torch"]))
    if "cuda" in data and torch.cuda.is_available():
        torch.cuda.set_rng_state_all([_unb64(s) for s in data["cuda"]])
    missing = set(generators) - set(data["generators"])
    if missing:
        raise CheckpointError(f"{path}: no state for generator(s) {', '.join(sorted(missing))}")
    for k, g in generators.items():
        g.set_state(_unb64(data["generators"][k]))


def save_training_state(stage_dir: Path, *, trainable: nn.Module, ema: EMA | None, optimizer: torch.optim.Optimizer,
                        progress: dict, scaler_state: dict | None, config: dict) -> None:
    tensors = {f"model/{k}": v for k, v in trainable.state_dict().items()}
    if ema is not None:
        tensors.update({f"ema/{k}": v for k, v in ema.shadow.items()})
    opt_tensors, opt_meta = _flatten_optimizer(optimizer)
    tensors.update(opt_tensors)
    extra = {"progress": progress, "optimizer": opt_meta, "scaler": scaler_state,
             "ema_updates": ema.updates if ema is not None else None}
    save_tensors(stage_dir / "last", tensors, kind="training-state", config=config, extra=extra, overwrite=True)


def load_training_state(stage_dir: Path, *, trainable: nn.Module, ema: EMA | None,
                        optimizer: torch.optim.Optimizer, device) -> dict:
    """Restore weights, EMA and optimizer; returns the sidecar's extra (progress, scaler)."""
    tensors, meta = load_tensors(stage_dir / "last", kind="training-state", device=device)
    where = str(stage_dir / "last.safetensors")
    model_state = {k[len("model/"):]: v for k, v in tensors.items() if k.startswith("model/")}
    check_state_dict(model_state, trainable, where)
    trainable.load_state_dict(model_state)
    if ema is not None:
        shadow = {k[len("ema/"):]: v for k, v in tensors.items() if k.startswith("ema/")}
        if set(shadow) != set(ema.shadow):
            raise CheckpointError(f"{where}: EMA weights missing or mismatched (was the run started with ema_decay = 0?)")
        ema.shadow = shadow
        ema.updates = meta["extra"]["ema_updates"]
    optimizer.load_state_dict(_unflatten_optimizer(tensors, meta["extra"]["optimizer"]))
    return meta["extra"]
