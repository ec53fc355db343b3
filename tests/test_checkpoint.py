import json
import pickle
from pathlib import Path

import pytest
import torch

from emodiffusion.checkpoint import (CheckpointError, checkpoint_paths, load_module, load_tensors, read_sidecar,
                                     save_module, save_tensors)
from emodiffusion.fileio import OutputExistsError
from emodiffusion.models.config import (ConfigError, DualVAEConfig, ModelConfig, TransformerConfig, VAEConfig)
from emodiffusion.models.vae import DualVAE


def tiny_dual():
    torch.manual_seed(0)
    cfg = DualVAEConfig(vae=VAEConfig(latent_dim=16, transformer=TransformerConfig(layers=1, heads=2, ff_dim=16, dropout=0.0)))
    return DualVAE(cfg), cfg


def test_round_trip(tmp_path):
    model, cfg = tiny_dual()
    path = save_module(tmp_path / "vae", model, kind="dual_vae", config=cfg.to_json(), extra={"epoch": 3})
    assert path.suffix == ".safetensors" and path.with_suffix(".json").exists()
    meta = read_sidecar(tmp_path / "vae.json", kind="dual_vae")
    cfg2 = DualVAEConfig.from_json(meta["config"])
    assert cfg2 == cfg and meta["extra"] == {"epoch": 3}
    fresh = DualVAE(cfg2)
    torch.manual_seed(1)
    load_module(tmp_path / "vae", fresh, kind="dual_vae")
    for (k, a), (_, b) in zip(model.state_dict().items(), fresh.state_dict().items()):
        assert torch.equal(a, b), k


def test_no_clobber_and_kind_check(tmp_path):
    model, cfg = tiny_dual()
    save_module(tmp_path / "m", model, kind="dual_vae")
    with pytest.raises(OutputExistsError):
        save_module(tmp_path / "m", model, kind="dual_vae")
    save_module(tmp_path / "m", model, kind="dual_vae", overwrite=True)
    with pytest.raises(CheckpointError, match="'kind'"):
        load_module(tmp_path / "m", model, kind="adapter")


def test_other_bytes_are_not_safetensors(tmp_path):
    model, _ = tiny_dual()
    save_module(tmp_path / "m", model, kind="dual_vae")
    tensors, _ = checkpoint_paths(tmp_path / "m")
    tensors.write_bytes(b"\x05\x00\x00\x00\x00\x00\x00\x00hello world")
    with pytest.raises(CheckpointError, match="not a safetensors"):
        load_module(tmp_path / "m", model)


class _LeavesAMark:
    """Unpickling this touches a file: proof that a loader ran pickle code."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


REFUSAL = r"is a pickle / torch\.save file, not safetensors; refusing to load it"


@pytest.mark.parametrize("how", ["torch.save", "pickle.dumps"])
def test_a_pickle_with_a_matching_sidecar_hash_is_refused_unopened(tmp_path, how):
    """The sidecar's hash is right, so only the format check stands between the file and pickle."""
    from emodiffusion import checkpoint

    model, _ = tiny_dual()
    save_module(tmp_path / "m", model, kind="dual_vae")
    tensors, json_path = checkpoint_paths(tmp_path / "m")
    marker = tmp_path / "unpickled"
    payload = {"weights": model.state_dict(), "mark": _LeavesAMark(marker)}
    if how == "torch.save":
        torch.save(payload, tensors)
    else:
        tensors.write_bytes(pickle.dumps(payload, protocol=4))
    meta = json.loads(json_path.read_text())
    meta["sha256"] = checkpoint._sha256(tensors)
    json_path.write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match=REFUSAL):
        load_module(tmp_path / "m", model)
    assert not marker.exists()


def test_tampered_tensor_file_fails_hash(tmp_path):
    model, _ = tiny_dual()
    save_module(tmp_path / "a", model, kind="dual_vae")
    save_tensors(tmp_path / "b", {"x": torch.zeros(2)}, kind="dual_vae")
    (tmp_path / "a.safetensors").write_bytes((tmp_path / "b.safetensors").read_bytes())
    with pytest.raises(CheckpointError, match="hash"):
        load_module(tmp_path / "a", model)


def test_wrong_shapes_and_missing_keys(tmp_path):
    model, _ = tiny_dual()
    state = model.state_dict()
    bad = dict(state)
    key = "parts.upper.input_proj.weight"
    bad[key] = torch.zeros(3, 3)
    del bad["parts.mouth.output_proj.bias"]
    bad["stray"] = torch.zeros(1)
    save_tensors(tmp_path / "bad", bad, kind="dual_vae")
    with pytest.raises(CheckpointError) as err:
        load_module(tmp_path / "bad", model)
    msg = str(err.value)
    assert "missing keys: parts.mouth.output_proj.bias" in msg
    assert "unexpected keys: stray" in msg and key in msg and "[3, 3]" in msg
    assert "bad.safetensors" in msg


def test_sidecar_errors(tmp_path):
    model, _ = tiny_dual()
    save_module(tmp_path / "m", model, kind="dual_vae")
    (tmp_path / "m.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        load_tensors(tmp_path / "m")
    (tmp_path / "m.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(CheckpointError, match="'format'"):
        load_tensors(tmp_path / "m")
    (tmp_path / "m.json").unlink()
    with pytest.raises(CheckpointError, match="sidecar missing"):
        load_tensors(tmp_path / "m")


def test_model_config_round_trips_and_rejects_typos():
    cfg = ModelConfig()
    cfg.vae.vae.latent_tokens = 3
    cfg.denoiser.fusion = "cross"
    text = json.dumps(cfg.to_json())
    assert ModelConfig.from_json(json.loads(text)) == cfg
    data = json.loads(text)
    data["vae"]["vae"]["latnet_dim"] = 5
    with pytest.raises(ConfigError, match=r"ModelConfig\.vae\.vae: unknown key\(s\) latnet_dim"):
        ModelConfig.from_json(data)
    data = json.loads(text)
    data["diffusion"]["schedule"] = "cosine"
    with pytest.raises(ConfigError, match="model.diffusion.schedule"):
        ModelConfig.from_json(data).validate()
