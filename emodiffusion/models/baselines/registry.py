"""The trained baselines by name: build, save and load (``evaluate.BaselinePredictor`` runs one).

Checkpoints go through emodiffusion.checkpoint (safetensors + JSON sidecar) with kind
``baseline/<name>``; the sidecar's config is the baseline's config, checked key by key on load.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from emodiffusion.checkpoint import CheckpointError, load_module, read_sidecar, save_module
from emodiffusion.models.baselines.codetalker import CodeTalkerBaseline, CodeTalkerConfig
from emodiffusion.models.baselines.facediffuser import FaceDiffuserBaseline, FaceDiffuserConfig
from emodiffusion.models.baselines.faceformer import FaceFormerBaseline, FaceFormerConfig
from emodiffusion.models.baselines.mdm import MDMBaseline, MDMConfig
from emodiffusion.jsonconfig import ConfigError

BASELINES: dict[str, tuple[type, type]] = {
    "faceformer": (FaceFormerConfig, FaceFormerBaseline),
    "mdm": (MDMConfig, MDMBaseline),
    "facediffuser": (FaceDiffuserConfig, FaceDiffuserBaseline),
    "codetalker": (CodeTalkerConfig, CodeTalkerBaseline),
}
KIND_PREFIX = "baseline/"


def _lookup(name: str) -> tuple[type, type]:
    if name not in BASELINES:
        raise ValueError(f"unknown baseline {name!r}; known: {', '.join(BASELINES)}")
    return BASELINES[name]


def config_from_json(name: str, data: dict, where: str | None = None):
    """A baseline's config from JSON (unknown keys refused, values validated)."""
    cfg_cls, _ = _lookup(name)
    return cfg_cls.from_json(data, where or name)


def build_baseline(name: str, cfg=None) -> nn.Module:
    cfg_cls, model_cls = _lookup(name)
    if cfg is not None and not isinstance(cfg, cfg_cls):
        raise TypeError(f"baseline {name!r} needs a {cfg_cls.__name__}, got {type(cfg).__name__}")
    return model_cls(cfg)


def save_baseline(path: str | Path, model: nn.Module, *, overwrite: bool = False, extra: dict | None = None) -> Path:
    """Weights + config of a trained baseline; returns the .safetensors path."""
    if getattr(model, "kind", None) not in BASELINES:
        raise TypeError(f"{type(model).__name__} is not one of the baselines ({', '.join(BASELINES)})")
    return save_module(path, model, kind=KIND_PREFIX + model.kind, config=model.cfg.to_json(), extra=extra,
                       overwrite=overwrite)


def load_baseline(path: str | Path, *, device: str | torch.device = "cpu") -> nn.Module:
    """The baseline stored at ``path`` (any of the four; the sidecar's kind says which)."""
    meta = read_sidecar(path)
    kind = meta.get("kind", "")
    if not isinstance(kind, str) or not kind.startswith(KIND_PREFIX) or kind[len(KIND_PREFIX):] not in BASELINES:
        raise CheckpointError(f"{path}: field 'kind' is {kind!r}; expected one of "
                              f"{', '.join(KIND_PREFIX + n for n in BASELINES)}")
    name = kind[len(KIND_PREFIX):]
    try:
        cfg = config_from_json(name, meta["config"], where=f"{path}: config")
    except ConfigError as exc:
        raise CheckpointError(str(exc)) from None
    model = build_baseline(name, cfg)
    load_module(path, model, kind=kind)
    return model.to(device).eval()
