"""The generated upper face on the 6 real emotional clips: do the emotions' signatures show? (issue 13)

    .venv/bin/python benchmarks/real_emotion_faces.py [--checkpoint DIR] [--emotions none,auto] [--temperature 0]

For each clip of ../shared/data/real/emotional-speech (evaluation only) and each --emotion
setting: what the reader heard, and the mean of the signatures the issue names: sadness
browInnerUp, anger browDown + eyeSquint (both sides averaged), joy eyeSquint + cheekSquint +
mouthSmile. Targets: sad's browInnerUp above every other clip's; both angry clips' browDown +
eyeSquint above the happy and sad clips'. Prints a table and the two counts.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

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
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    pipe = EmoDiffusionPipeline.from_pretrained(a.checkpoint)
    print("| --emotion | clip | heard | sad: browInnerUp | angry: browDown + eyeSquint | happy: eyeSquint + cheekSquint + mouthSmile |")
    print("|---|---|---|---|---|---|")
    for emotion in a.emotions.split(","):
        sig = {}
        for clip in CLIPS:
            anim = pipe(REAL / f"{clip}.wav", emotion=None if emotion == "none" else emotion,
                        temperature=a.temperature, seed=0)
            sig[clip] = {k: signature(anim.values, k) for k in SIGNATURES}
            heard = anim.emotion.summary() if anim.emotion is not None else "-"
            print(f"| {emotion} | {clip} | {heard} | {sig[clip]['sad']:.3f} | {sig[clip]['angry']:.3f} "
                  f"| {sig[clip]['happy']:.3f} |", flush=True)
        sad_ok = sum(sig["sad"]["sad"] > sig[c]["sad"] for c in CLIPS if c != "sad")
        angry_ok = sum(sig[a_]["angry"] > sig[o]["angry"] for a_ in ("angry1", "angry2") for o in ("happy", "sad"))
        print(f"\n--emotion {emotion}: sad's browInnerUp above {sad_ok} of 5 other clips'; "
              f"angry browDown + eyeSquint above happy/sad in {angry_ok} of 4 pairs\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
