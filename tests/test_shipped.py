"""configs/shipped.json is the recipe of the shipped checkpoint: its model section must be the
model the checkpoint holds, and the pipeline settings must fit its training windows."""

import json
from pathlib import Path

from emodiffusion.pipeline import DEFAULT_CHECKPOINT
from emodiffusion.models.emodiffusion import upgrade_saved_config
from emodiffusion.train.config import load_run_config

REPO = Path(__file__).resolve().parents[1]


def test_shipped_config_describes_the_shipped_checkpoint():
    run = load_run_config(REPO / "configs" / "shipped.json")
    saved = json.loads((Path(DEFAULT_CHECKPOINT) / "emodiffusion.json").read_text())["config"]
    assert upgrade_saved_config(saved) == run.model.to_json()
    settings = json.loads((Path(DEFAULT_CHECKPOINT) / "pipeline.json").read_text())
    assert settings["window_frames"] == run.data.max_frames
    assert run.train.denoiser.lambda_audio_motion > 0 and run.model.diffusion.prediction == "sample"


def test_the_phones_pipeline_is_the_shipped_recipe_with_the_phone_front_end():
    # emodiffusion/weights/phones: the shipped checkpoint's denoiser stage retrained with
    # model.audio.phones (docs/model.md, "A phone recogniser beside the log-mel")
    from emodiffusion.pipeline_settings import SHIPPED_PIPELINES

    run = load_run_config(REPO / "configs" / "shipped.json", ["model.audio.phones=true"])
    folder = SHIPPED_PIPELINES / "phones"
    saved = json.loads((folder / "emodiffusion.json").read_text())["config"]
    assert upgrade_saved_config(saved) == run.model.to_json()
    settings = json.loads((folder / "pipeline.json").read_text())
    default = json.loads((Path(DEFAULT_CHECKPOINT) / "pipeline.json").read_text())
    assert {k: v for k, v in settings.items() if k != "trained_on"} == {k: v for k, v in default.items() if k != "trained_on"}
    assert "model.audio.phones=true" in settings["trained_on"]["command"]
    for name in ("emotion_reader.safetensors", "emotion_reader.json"):  # the reader, its record of training and accuracy
        assert (folder / name).read_bytes() == (Path(DEFAULT_CHECKPOINT) / name).read_bytes()


def test_a_shipped_pipeline_is_found_by_name_and_a_path_wins(tmp_path, monkeypatch):
    import pytest

    from emodiffusion.pipeline_settings import SHIPPED_PIPELINES, pipeline_folder, shipped_pipeline_names

    assert shipped_pipeline_names() == ["default", "phones"]
    assert pipeline_folder("phones") == SHIPPED_PIPELINES / "phones"
    assert pipeline_folder(DEFAULT_CHECKPOINT) == DEFAULT_CHECKPOINT
    monkeypatch.chdir(tmp_path)
    (tmp_path / "phones").mkdir()
    assert pipeline_folder("phones") == SHIPPED_PIPELINES / "phones"  # an empty folder of that name does not hide it
    (tmp_path / "phones" / "pipeline.json").write_text("{}")
    assert pipeline_folder("phones") == Path("phones")  # a pipeline folder of that name here is taken as given
    (tmp_path / "other").mkdir()
    assert pipeline_folder("other") == Path("other")  # loading it says what is missing
    with pytest.raises(FileNotFoundError, match=r"nope: no such pipeline folder, nor the name of a shipped pipeline \(default, phones\)"):
        pipeline_folder("nope")
    with pytest.raises(FileNotFoundError, match="no such pipeline folder"):
        pipeline_folder("some/phones")  # a path of several parts is never read as a name


def test_a_phones_pipeline_without_pocketsphinx_is_refused_when_it_loads(monkeypatch):
    import importlib.util

    import pytest

    from emodiffusion.pipeline import EmoDiffusionPipeline

    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "pocketsphinx" else find_spec(name, *a))
    with pytest.raises(ValueError, match=r"weights/phones needs pocketsphinx \(model.audio.phones\): pip install 'emodiffusion\[lipsync\]'"):
        EmoDiffusionPipeline.from_pretrained("phones")
    assert not EmoDiffusionPipeline.from_pretrained("default").model.cfg.audio.phones  # the default needs nothing more
