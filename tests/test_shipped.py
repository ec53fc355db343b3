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
