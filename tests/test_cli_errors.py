"""Every command's error paths: a user's mistake ends in one line naming the input, never a traceback."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from emodiffusion.cli import app
from emodiffusion.data.corpus import CorpusWriter


def _corpus(root: Path, split: str, emotion) -> Path:
    rng = np.random.default_rng(0)
    with CorpusWriter(root, name=root.name) as w:
        for i in range(3):
            w.add(f"c{i}", (0.1 * rng.standard_normal(50 * 640)).astype(np.float32),
                  rng.random((50, 51)).astype(np.float32), split=split, emotion=emotion, speaker="s", language="en")
    return root


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("errors")
    _corpus(d / "unlabelled", "train", None)
    _corpus(d / "notrain", "test", "happy")
    np.save(d / "clip.npy", np.full((10, 51), 0.5, np.float32))
    (d / "exists.csv").write_text("x")
    (d / "notes.txt").write_text("not audio")
    return d


TINY = ["--config", "configs/tiny-test.json"]

# (command line with {d} for the fixture folder, exit code, words the one message must hold)
CASES = [
    ("evaluate --corpus {d}/unlabelled --split train --seeds 1 -o {d}/ev", 2, "no clips with an emotion label"),
    ("evaluate --corpus {d}/nothing -o {d}/ev2", 2, "nothing"),
    ("evaluate --corpus {d}/notrain --baseline {d}/nope -o {d}/ev3", 2, "--baseline"),
    ("train vae {tiny} data.corpus={d}/notrain train.out_dir={d}/run1", 2, "split 'train' has no clips"),
    ("train vae {tiny} data.corpus={d}/unlabelled train.vae.epoch=1 train.out_dir={d}/run2", 2,
     "unknown key 'train.vae.epoch'"),
    ("train vae {tiny} data.corpus={d}/unlabelled nokey train.out_dir={d}/run4", 2, "nokey"),
    ("train vae --config {d}/missing.json", 2, "missing.json"),
    ("export {d}/missing.npy -o {d}/x.csv", 2, "missing.npy: no such file"),
    ("export {d}/clip.npy -o {d}/x.fbx", 2, "--format"),
    ("export {d}/clip.npy -o {d}/x.csv --format fbx", 2, "csv|livelinkface-csv"),
    ("export {d}/clip.npy -o {d}/exists.csv", 2, "exists.csv: already exists; pass --force"),
    ("export {d}/clip.npy -o {d}/x.csv --fps 0", 2, "--fps"),
    ("export {d}/notes.txt -o {d}/x.csv", 2, "notes.txt: unknown input type"),
    ("export {d}/clip.npy -o {d}/x.csv --track-path a.wav", 2, "--track-path applies to --format audio2face-json"),
    ("render {d}/clip.npy -o {d}/r.mp4 --size 333 --workers 2", 2, "view size must be an even number >= 16, got 333"),
    ("render {d}/clip.npy -o {d}/r.avi", 2, "r.avi: the video is written as .mp4"),
    ("render {d}/missing.csv -o {d}/r.mp4", 2, "missing.csv: no such file"),
    ("view {d}/missing.json --no-browser --port 0", 2, "missing.json: no such animation file"),
    ("view {d}/clip.npy --audio {d}/notes.txt --no-browser --port 0", 2, "notes.txt"),
    ("animate {d}/notes.txt -o {d}/exists.csv", 2, "exists.csv: already exists"),
    ("animate {d}/notes.txt -o {d}/a.csv --checkpoint {d}/nockpt", 2, "cannot load the checkpoint"),
    ("animate {d}/notes.txt -o {d}/a.fbx", 2, "--format"),
    ("animate {d}/notes.txt -o {d}/a.csv --fps 29.97", 2, "whole number of frames a second"),
    ("animate {d}/notes.txt -o {d}/a.csv --track-path x.wav", 2, "audio2face-json (a2f) only"),
    ("animate {d}/notes.txt -o {d}/b.csv --steps 2", 1, "notes.txt"),
    ("animate {d}/notes.txt -o {d}/c.json --emotion furious --steps 2", 2, "unknown emotion 'furious'"),
    ("corpus info {d}/nothing", 2, "not a corpus folder"),
    ("corpus validate {d}/nothing", 1, "nothing"),
    ("corpus import livelinkface {d}/nothing -o {d}/imp", 1, "nothing"),
    ("corpus synth {d}/syn --clips 0", 1, "--clips must be at least 1"),
    ("animate {d}/notes.txt -o {d}/a.csv --average 0", 2, "average must be >= 1"),
]


@pytest.mark.parametrize("line,code,words", CASES, ids=[c[0].split(" {d}")[0] + f" #{i}" for i, c in enumerate(CASES)])
def test_a_mistake_is_one_line_not_a_traceback(files, line, code, words):
    args = line.replace("{tiny}", " ".join(TINY)).format(d=files).split()
    r = CliRunner().invoke(app, args)
    out = r.output
    assert r.exit_code == code, out
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    assert "Traceback" not in out
    assert words in " ".join(out.split()), out
    assert sum(1 for s in out.splitlines() if s.startswith("error:")) <= 1


def test_corpus_info_says_unlabelled_not_none(files):
    r = CliRunner().invoke(app, ["corpus", "info", str(files / "unlabelled")])
    assert r.exit_code == 0 and "None" not in r.output and "intensities unlabelled: 3" in r.output
