"""The generated upper face on the 6 real emotional clips: do the emotions' signatures show? (issue 13)

    .venv/bin/python benchmarks/real_emotion_faces.py [--checkpoint DIR] [--emotions none,auto] [--temperature 0]
        [--out benchmarks/results/real_emotion_faces]

For each clip of ../shared/data/real/emotional-speech (evaluation only) and each --emotion
setting: what the reader heard, and the mean of the signatures the issue names: sadness
browInnerUp, anger browDown + eyeSquint (both sides averaged), joy eyeSquint + cheekSquint +
mouthSmile. Targets: sad's browInnerUp above every other clip's; both angry clips' browDown +
eyeSquint above the happy and sad clips'. Prints a table and the two counts, and writes them
(with the command, date and machine) to ``--out``.md and .json.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from interleaved import repo_path, speed_meta  # noqa: E402  (benchmarks/: the date, machine and load of a run)
from emodiffusion import fileio  # noqa: E402
from emodiffusion.blendshapes import MODEL_51  # noqa: E402
from emodiffusion.pipeline import DEFAULT_CHECKPOINT  # noqa: E402
from emodiffusion.pipeline import EmoDiffusionPipeline  # noqa: E402

REAL = ROOT.parent / "shared" / "data" / "real" / "emotional-speech"
CLIPS = ("angry1", "angry2", "disgust", "fearful", "happy", "sad")


def channels(*names):
    out = []
    for n in names:
        out += [MODEL_51.index(n)] if n in MODEL_51 else [MODEL_51.index(n + "Left"), MODEL_51.index(n + "Right")]
    return out


SIGNATURES = {"sad": [channels("browInnerUp")], "angry": [channels("browDown"), channels("eyeSquint")],
              "happy": [channels("eyeSquint"), channels("cheekSquint"), channels("mouthSmile")]}


def signature(values: np.ndarray, name: str) -> float:
    return float(sum(values[:, idx].mean() for idx in SIGNATURES[name]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    ap.add_argument("--emotions", default="none,auto")
    ap.add_argument("--temperature", type=float, default=0.0)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "real_emotion_faces")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    pipe = EmoDiffusionPipeline.from_pretrained(a.checkpoint)
    command = "python benchmarks/real_emotion_faces.py " + shlex.join(argv if argv is not None else sys.argv[1:])
    reader = "no reader" if pipe.reader is None else f"its reader ({pipe.reader.cfg.describe()})"
    meta = speed_meta(1, os.getloadavg()[0], command=command, checkpoint=repo_path(a.checkpoint), reader=reader,
                      temperature=a.temperature)
    head = (f"`{command}` on {meta['date']} ({meta['machine']}, one thread; load average "
            f"{meta['load_average_1min']['before']:.2f} at the start), {meta['checkpoint']} and {reader}, "
            f"temperature {a.temperature:g}.")
    lines = [head, "", "| --emotion | clip | heard | sad: browInnerUp | angry: browDown + eyeSquint "
             "| happy: eyeSquint + cheekSquint + mouthSmile |", "|---|---|---|---|---|---|"]
    print("\n".join(lines))
    counts: list[str] = []
    result = {**meta, "settings": {}}
    for emotion in a.emotions.split(","):
        sig = {}
        for clip in CLIPS:
            anim = pipe(REAL / f"{clip}.wav", emotion=None if emotion == "none" else emotion,
                        temperature=a.temperature, seed=0)
            sig[clip] = {k: signature(anim.values, k) for k in SIGNATURES}
            heard = anim.emotion.summary() if anim.emotion is not None else "-"
            lines.append(f"| {emotion} | {clip} | {heard} | {sig[clip]['sad']:.3f} | {sig[clip]['angry']:.3f} "
                         f"| {sig[clip]['happy']:.3f} |")
            print(lines[-1], flush=True)
        sad_ok = sum(sig["sad"]["sad"] > sig[c]["sad"] for c in CLIPS if c != "sad")
        angry_ok = sum(sig[a_]["angry"] > sig[o]["angry"] for a_ in ("angry1", "angry2") for o in ("happy", "sad"))
        result["settings"][emotion] = {"signatures": sig, "sad_above": sad_ok, "angry_pairs": angry_ok}
        counts.append(f"--emotion {emotion}: sad's browInnerUp above {sad_ok} of 5 other clips'; "
                      f"angry browDown + eyeSquint above happy/sad in {angry_ok} of 4 pairs")
        print(f"\n{counts[-1]}\n")
    fileio.write_result_files(a.out, result, "\n".join(lines) + "\n\n" + "\n\n".join(counts) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
