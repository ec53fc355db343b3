"""The demo end to end on a tiny untrained checkpoint (the shipped one is exercised by make demo)."""

import json
from pathlib import Path

import torch

from emodiffusion import demo
from emodiffusion.emotions import EMOTIONS
from emodiffusion.models.config import ModelConfig
from emodiffusion.models.emodiffusion import EmoDiffusion
from emodiffusion.pipeline import EmoDiffusionPipeline, PipelineSettings

TINY = json.loads((Path(__file__).resolve().parents[1] / "configs" / "tiny-test.json").read_text())["model"]


def test_demo_writes_one_animation_per_emotion_and_a_summary(tmp_path):
    torch.manual_seed(0)
    EmoDiffusionPipeline(EmoDiffusion(ModelConfig.from_json(TINY).validate()),
                         PipelineSettings(window_frames=40, overlap_frames=10, steps=2)).save_pretrained(tmp_path / "ckpt")
    assert demo.main(["--out", str(tmp_path / "out"), "--checkpoint", str(tmp_path / "ckpt")]) == 0
    for e in EMOTIONS:
        assert (tmp_path / "out" / f"{e}.csv").stat().st_size > 1000
        assert (tmp_path / "out" / f"{e}.wav").exists()
    rows = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert [r["emotion"] for r in rows] == list(EMOTIONS)
    assert all(r["seconds_audio"] > 1.0 for r in rows)
    assert "| happy |" in (tmp_path / "out" / "summary.md").read_text()
