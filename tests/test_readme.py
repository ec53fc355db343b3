"""The README's runnable command lines, run on small fixtures, so that the README cannot drift.

A block of command lines is runnable when the line ``<!-- runnable -->`` (invisible on the
rendered page) stands right before it. Its ``.venv/bin/emodiffusion ...`` lines run in README
order in one temporary folder holding fixtures under the file names the README uses (speech.wav,
clip.npy, takes/, ...). SETTINGS shrinks the expensive ones (2000 clips, the CPU config, 50 DDIM
steps) and every entry must be used, so a changed example cannot silently run at full size.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import numpy as np
import soundfile as sf
from typer.testing import CliRunner

REPO = Path(__file__).resolve().parents[1]
MARK = "<!-- runnable -->"
PROGRAM = ".venv/bin/emodiffusion"
SETTINGS = {                                  # README text -> what the test runs instead
    "--clips 2000": "--clips 12 --workers 1",
    "--config configs/cpu-small.json": f"--config {REPO}/configs/tiny-test.json",
    "--checkpoint emodiffusion/weights/default": f"--checkpoint {REPO}/emodiffusion/weights/default",
    "--seeds 3": "--seeds 1 --steps 2 --limit 1",
    "--steps 10": "--steps 2",
    "-o preview.mp4": "-o preview.mp4 --size 32 --workers 1",
}
ANIMATE_STEPS = "--steps 2"                   # every animate line without --steps


def runnable_commands(text: str) -> list[str]:
    """The command lines of every block marked runnable, in order (comments dropped)."""
    lines, commands = text.splitlines(), []
    for i, line in enumerate(lines):
        if line.strip() != MARK:
            continue
        for body in lines[i + 1:]:
            if not body.startswith("    "):
                break
            body = body.strip()
            if body.startswith(PROGRAM + " "):
                commands.append(" ".join(shlex.split(body, comments=True)))
    return commands


def shrink(command: str, used: set[str]) -> list[str]:
    for text, small in SETTINGS.items():
        if text in command:
            command = command.replace(text, small)
            used.add(text)
    args = shlex.split(command)[1:]
    if args[0] == "animate" and "--steps" not in args:
        args += ANIMATE_STEPS.split()
    return args


def _wav(path: Path, seconds: float = 2.0, rate: int = 16000) -> Path:
    t = np.arange(int(rate * seconds)) / rate
    voice = 0.3 * np.sin(2 * np.pi * 160 * t) * (np.sin(2 * np.pi * 2.5 * t) > 0)
    path.parent.mkdir(parents=True, exist_ok=True)
    sf.write(path, voice.astype(np.float32), rate)
    return path


def make_fixtures(root: Path) -> None:
    from emodiffusion.blendshapes import MODEL_51
    from emodiffusion.export import export_animation
    from emodiffusion.export.gltf import head_glb

    frames = 50
    t = np.arange(frames)[:, None] / 25.0
    clip = (0.4 + 0.3 * np.sin(2 * np.pi * t + np.arange(51)[None, :])).astype(np.float32)
    for name in ("speech.wav", "a.wav"):
        _wav(root / name)
    data, rate = sf.read(root / "a.wav")
    sf.write(root / "b.flac", data, rate)
    sf.write(root / "c.mp3", data, rate)
    np.save(root / "clip.npy", clip)
    (root / "avatar.glb").write_bytes(head_glb(clip[:1], 25.0))
    export_animation(clip, 25, root / "takes" / "Angry_1_iPhone.csv")
    _wav(root / "takes" / "Angry_1_iPhone.wav")
    beat = {"names": list(MODEL_51), "frames": [{"time": k / 60, "weights": [0.2] * 51} for k in range(120)]}
    (root / "beat_json").mkdir()
    (root / "beat_json" / "1_wayne_0_1_1.json").write_text(json.dumps(beat))
    _wav(root / "beat_json" / "1_wayne_0_1_1.wav")
    (root / "3d-etf").mkdir()
    np.save(root / "3d-etf" / "clip.npy", np.full((60, 52), 0.2, np.float32))
    _wav(root / "3d-etf" / "clip.wav")
    export_animation(clip, 25, root / "exports" / "line.json", "audio2face-json", track_path="line.wav")
    _wav(root / "exports" / "line.wav")


def test_readme_marks_the_blocks_that_matter():
    commands = runnable_commands((REPO / "README.md").read_text(encoding="utf-8"))
    verbs = {" ".join(shlex.split(c)[1:3]) for c in commands}
    for must in ("animate speech.wav", "export clip.npy", "render take.json", "corpus synth", "corpus import",
                 "train all", "evaluate --checkpoint"):
        assert any(v.startswith(must) for v in verbs), (must, verbs)


def test_readme_commands_run(tmp_path, monkeypatch):
    from emodiffusion.cli import app

    make_fixtures(tmp_path)
    monkeypatch.chdir(tmp_path)
    used: set[str] = set()
    for command in runnable_commands((REPO / "README.md").read_text(encoding="utf-8")):
        args = shrink(command, used)
        r = CliRunner().invoke(app, args)
        assert r.exit_code == 0 and r.exception is None, f"README: {command}\nran: {args}\n{r.output}"
    assert used == set(SETTINGS), f"SETTINGS entries no README line uses: {set(SETTINGS) - used}"
