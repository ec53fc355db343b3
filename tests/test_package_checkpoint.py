"""tools/package_checkpoint.py: a training run into a pipeline folder, settings and reader taken along."""

import json
import sys
from pathlib import Path

import torch

from emodiffusion.checkpoint import save_module
from emodiffusion.models.config import ModelConfig
from emodiffusion.models.emodiffusion import EmoDiffusion
from emodiffusion.models.emotion_reader import FILE_STEM, EmotionReader, ReaderConfig
from emodiffusion.pipeline import EmoDiffusionPipeline, PipelineSettings

ROOT = Path(__file__).resolve().parents[1]
TINY = json.loads((ROOT / "configs" / "tiny-test.json").read_text())["model"]
sys.path.insert(0, str(ROOT / "tools"))
import package_checkpoint  # noqa: E402


def _run(folder: Path, seed: int) -> Path:
    torch.manual_seed(seed)
    model = EmoDiffusion(ModelConfig.from_json(TINY).validate())
    folder.mkdir()
    save_module(folder / "emodiffusion", model, kind="emodiffusion", config=model.cfg.to_json(),
                extra={"window_frames": 20})
    return folder


def test_packaging_into_the_folder_it_takes_settings_and_reader_from(tmp_path):
    """A new model packaged into the very folder whose settings and reader it keeps (as the README
    reships emodiffusion/weights/default): the reader's files stay byte for byte, its sidecar's
    training record included, and the sampling settings are the folder's, not the defaults."""
    shipped = tmp_path / "shipped"
    pipe = EmoDiffusionPipeline(EmoDiffusion(ModelConfig.from_json(TINY).validate()),
                                PipelineSettings(window_frames=20, steps=3, guidance_scale=2.5, sampler="dpmpp"))
    pipe.save_pretrained(shipped)
    EmotionReader(ReaderConfig()).save(shipped / FILE_STEM, extra={"trained_by": "the recipe", "real_top1_of_5": 1},
                                       overwrite=True)
    before = {s: (shipped / (FILE_STEM + s)).read_bytes() for s in (".safetensors", ".json")}
    run = _run(tmp_path / "run", seed=1)
    assert package_checkpoint.main([str(run), str(shipped), "--settings-from", str(shipped),
                                    "--reader-from", str(shipped), "--force"]) == 0
    for s, data in before.items():
        assert (shipped / (FILE_STEM + s)).read_bytes() == data, s
    assert json.loads((shipped / (FILE_STEM + ".json")).read_text())["extra"]["trained_by"] == "the recipe"
    again = EmoDiffusionPipeline.from_pretrained(shipped)
    assert (again.settings.steps, again.settings.guidance_scale, again.settings.sampler) == (3, 2.5, "dpmpp")
    torch.manual_seed(1)  # the run's weights, not the folder's old ones
    new = EmoDiffusion(ModelConfig.from_json(TINY).validate())
    assert all(torch.equal(x, y) for x, y in zip(again.model.state_dict().values(), new.state_dict().values()))
