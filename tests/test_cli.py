"""Every command answers --help, and the CLI wires the commands the README names."""

import pytest
from typer.testing import CliRunner

from emodiffusion.cli import app

COMMANDS = [
    [], ["corpus"], ["corpus", "info"], ["corpus", "validate"], ["corpus", "synth"],
    ["corpus", "import"], ["corpus", "import", "livelinkface"], ["corpus", "import", "beat"],
    ["corpus", "import", "emotalk"], ["corpus", "import", "audio2face"],
    ["animate"], ["evaluate"], ["export"], ["render"], ["view"], ["train"],
]


@pytest.mark.parametrize("cmd", COMMANDS, ids=lambda c: " ".join(c) or "emodiffusion")
def test_help(cmd):
    r = CliRunner().invoke(app, cmd + ["--help"])
    assert r.exit_code == 0, r.output
    assert "Usage" in r.output


def test_corpus_info_and_validate_on_a_tiny_corpus(tmp_path):
    from tests.helpers import make_tiny_corpus

    root = make_tiny_corpus(tmp_path / "c")
    r = CliRunner().invoke(app, ["corpus", "info", str(root)])
    assert r.exit_code == 0 and "clips 6" in r.output
    r = CliRunner().invoke(app, ["corpus", "validate", str(root)])
    assert r.exit_code == 0 and "6 clip(s) checked" in r.output and "ok" in r.output
    (root / "blendshapes" / "clip000.npy").unlink()
    r = CliRunner().invoke(app, ["corpus", "validate", str(root)])
    assert r.exit_code == 1 and "clip000.npy: missing" in r.output
    r = CliRunner().invoke(app, ["corpus", "info", str(tmp_path / "nothing")])
    assert r.exit_code == 2 and "not a corpus folder" in r.output


def test_evaluate_mean_face_writes_json_and_markdown(tmp_path):
    import json

    from tests.helpers import make_tiny_corpus

    root = make_tiny_corpus(tmp_path / "c", n_clips=12)
    out = tmp_path / "eval"
    args = ["evaluate", "--corpus", str(root), "--baseline", "mean-face", "--split", "train", "--seeds", "1",
            "--output", str(out)]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    res = json.loads(out.with_suffix(".json").read_text())
    assert res["predictor"] == "mean-face" and res["clips"] == 8 and res["summary"]["FBE"]["mean"] > 0
    assert "| mean-face | 1 |" in out.with_suffix(".md").read_text()
    r = CliRunner().invoke(app, args)  # no silent overwrite
    assert r.exit_code == 2 and "already exists" in r.output


def test_animate_refuses_a_zero_average_before_loading_anything(tmp_path):
    r = CliRunner().invoke(app, ["animate", str(tmp_path / "a.wav"), "-o", str(tmp_path / "o.csv"), "--average", "0"])
    assert r.exit_code == 2 and "average must be >= 1" in r.output


def test_animate_refuses_an_unknown_sampler_before_loading_anything(tmp_path):
    r = CliRunner().invoke(app, ["animate", str(tmp_path / "a.wav"), "-o", str(tmp_path / "o.csv"), "--sampler", "euler"])
    assert r.exit_code == 2 and "sampler must be one of ddim, dpmpp" in r.output


def test_animate_refuses_more_threads_than_cores_before_loading_anything(tmp_path):
    from emodiffusion.threads import available_cores
    r = CliRunner().invoke(app, ["animate", str(tmp_path / "a.wav"), "-o", str(tmp_path / "o.csv"),
                                 "--threads", str(available_cores() + 1)])
    assert r.exit_code == 2 and "--threads must be an integer in 1.." in r.output
