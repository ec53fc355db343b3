"""Checkpoints as safetensors + a JSON sidecar; loading never unpickles.

    <stem>.safetensors   the tensors (a module's state_dict, or any flat dict of tensors)
    <stem>.json          {"format": "emodiffusion-checkpoint", "version": 1, "kind": ...,
                          "config": {...}, "extra": {...}, "sha256": <of the .safetensors>}

Both files are written atomically (emodiffusion.fileio); the JSON is written last and holds the
tensor file's hash, so a half-replaced or mismatched pair is refused. A file that is not
safetensors (e.g. a torch.save pickle renamed) is refused before any parsing.
"""

from __future__ import annotations

import hashlib
import json
import struct
from pathlib import Path

import torch
from torch import nn

from emodiffusion import fileio

FORMAT_NAME = "emodiffusion-checkpoint"
FORMAT_VERSION = 1
_MAX_HEADER = 100 * 1024 * 1024


class CheckpointError(ValueError):
    """A checkpoint that is missing, malformed, tampered with, or does not fit the model."""


def checkpoint_paths(path: str | Path) -> tuple[Path, Path]:
    """(tensors, sidecar) for ``path`` given as a stem, ``x.safetensors`` or ``x.json``."""
    path = Path(path)
    if path.suffix in (".safetensors", ".json"):
        path = path.with_suffix("")
    return path.with_name(path.name + ".safetensors"), path.with_name(path.name + ".json")


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def save_tensors(path: str | Path, tensors: dict[str, torch.Tensor], *, kind: str, config: dict | None = None,
                 extra: dict | None = None, overwrite: bool = False) -> Path:
    """Write a flat dict of tensors and its JSON sidecar; returns the .safetensors path."""
    from safetensors.torch import save_file

    tensor_path, json_path = checkpoint_paths(path)
    fileio.check_writable(tensor_path, overwrite)
    fileio.check_writable(json_path, overwrite)
    clean = {}
    for name, value in tensors.items():
        if not isinstance(value, torch.Tensor):
            raise TypeError(f"checkpoint entry {name!r} is a {type(value).__name__}, not a tensor")
        clean[name] = value.detach().to("cpu").contiguous().clone()  # clone: no shared storage
    with fileio.atomic_path(tensor_path, overwrite=overwrite) as tmp:
        save_file(clean, str(tmp))
    sidecar = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "kind": kind, "config": config or {},
               "extra": extra or {}, "sha256": _sha256(tensor_path)}
    fileio.write_json(json_path, sidecar, overwrite=overwrite)
    return tensor_path


def save_module(path: str | Path, module: nn.Module, *, kind: str, config: dict | None = None,
                extra: dict | None = None, overwrite: bool = False) -> Path:
    """A module's state_dict (parameters and persistent buffers) plus its config."""
    return save_tensors(path, module.state_dict(), kind=kind, config=config, extra=extra, overwrite=overwrite)


def read_sidecar(path: str | Path, *, kind: str | None = None) -> dict:
    """The JSON sidecar, checked (format, version and, if given, kind)."""
    _, json_path = checkpoint_paths(path)
    if not json_path.is_file():
        raise CheckpointError(f"{json_path}: checkpoint sidecar missing")
    try:
        meta = json.loads(json_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"{json_path}: not valid JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        raise CheckpointError(f"{json_path}: field 'format' must be {FORMAT_NAME!r}")
    if meta.get("version") != FORMAT_VERSION:
        raise CheckpointError(f"{json_path}: field 'version' is {meta.get('version')!r}; this code reads {FORMAT_VERSION}")
    if kind is not None and meta.get("kind") != kind:
        raise CheckpointError(f"{json_path}: field 'kind' is {meta.get('kind')!r}; expected {kind!r}")
    return meta


def _check_safetensors_header(path: Path) -> None:
    """Refuse anything that is not a safetensors file: 8-byte little-endian length, then JSON."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(9)
    if len(head) < 9:
        raise CheckpointError(f"{path}: too short to be a safetensors file ({size} bytes)")
    (n,) = struct.unpack("<Q", head[:8])
    if 2 <= n <= min(size - 8, _MAX_HEADER) and head[8:9] == b"{":
        return
    # Not safetensors; name the likely culprit (a zip from torch.save, or a raw pickle stream).
    if head[:4] == b"PK\x03\x04" or (head[:1] == b"\x80" and 2 <= head[1] <= 5):
        raise CheckpointError(f"{path}: is a pickle / torch.save file, not safetensors; refusing to load it "
                              "(pickles can run code)")
    raise CheckpointError(f"{path}: not a safetensors file (bad header)")


def load_tensors(path: str | Path, *, kind: str | None = None, device: str | torch.device = "cpu"):
    """(tensors, sidecar) of a checkpoint, after the header and hash checks."""
    from safetensors.torch import load_file

    tensor_path, _ = checkpoint_paths(path)
    meta = read_sidecar(path, kind=kind)
    if not tensor_path.is_file():
        raise CheckpointError(f"{tensor_path}: checkpoint tensors missing")
    _check_safetensors_header(tensor_path)
    if meta.get("sha256") != _sha256(tensor_path):
        raise CheckpointError(f"{tensor_path}: its hash does not match the one in its .json sidecar "
                              "(the pair was changed or mixed up)")
    try:
        tensors = load_file(str(tensor_path), device=str(device))
    except Exception as exc:  # the safetensors parser's messages do not name the file
        raise CheckpointError(f"{tensor_path}: cannot read safetensors ({type(exc).__name__}: {exc})") from None
    return tensors, meta


def check_state_dict(tensors: dict[str, torch.Tensor], module: nn.Module, where: str) -> None:
    """Raise naming every missing, unexpected and wrongly shaped entry."""
    expected = module.state_dict()
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    wrong = [f"{k}: file {list(tensors[k].shape)} vs model {list(expected[k].shape)}"
             for k in sorted(set(expected) & set(tensors)) if tensors[k].shape != expected[k].shape]
    problems = []
    if missing:
        problems.append(f"missing keys: {', '.join(missing[:10])}{' ...' if len(missing) > 10 else ''}")
    if unexpected:
        problems.append(f"unexpected keys: {', '.join(unexpected[:10])}{' ...' if len(unexpected) > 10 else ''}")
    if wrong:
        problems.append(f"wrong shapes: {'; '.join(wrong[:10])}")
    if problems:
        raise CheckpointError(f"{where}: does not fit the model ({' | '.join(problems)})")


def load_module(path: str | Path, module: nn.Module, *, kind: str | None = None) -> dict:
    """Load weights into ``module`` (strict: every key, every shape); returns the sidecar."""
    tensors, meta = load_tensors(path, kind=kind)
    check_state_dict(tensors, module, str(checkpoint_paths(path)[0]))
    module.load_state_dict(tensors, strict=True)
    return meta
