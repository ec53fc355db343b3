"""Compare the performer's upper-face motion with real Live Link Face takes.

For the real takes (../shared/data/real/livelinkface-emotion: Angry, Fearful = scared, Sad, Happy;
60 fps, no audio) and for a synthetic corpus alike, on the 25 fps grid: blink rate and duration,
brow speed, gaze-shift rate, and each emotion's mean upper-face activations. A synthetic figure
passes when it is within a factor of 1.5 of the real one; activations whose real mean is under
0.05 are compared by absolute difference (<= 0.05) instead, since a ratio of two near-zero
means says nothing. Synthetic clips: intensity 1.0, no emotion change (the real takes are
acted at full strength, one emotion each).

Reported, not calibrated (one speaker, one take): the mouth channels of the one real speech take
(../shared/data/real/livelinkface-speech/testset.csv) against the synthetic neutral clips.

    .venv/bin/python benchmarks/calibrate_performer.py [--corpus DIR | --clips 540] \
        [--out-json benchmarks/results/calibration.json] [--out-md benchmarks/results/calibration.md]
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emodiffusion import fileio  # noqa: E402
from emodiffusion.blendshapes import channel_index  # noqa: E402
from emodiffusion.data.corpus import Corpus  # noqa: E402
from emodiffusion.data.importers.livelinkface import read_livelinkface_csv  # noqa: E402
from emodiffusion.data.synth import face_stats  # noqa: E402
from emodiffusion.emotions import normalize_emotion  # noqa: E402

FACTOR = 1.5
SMALL = 0.05
REAL_DIR = ROOT.parent / "shared" / "data" / "real" / "livelinkface-emotion"
SPEECH_TAKE = ROOT.parent / "shared" / "data" / "real" / "livelinkface-speech" / "testset.csv"
MOUTH_REPORTED = ("jawOpen", "mouthClose", "mouthFunnel", "mouthPucker", "mouthLowerDownLeft",
                  "mouthUpperUpLeft", "mouthStretchLeft", "mouthSmileLeft", "mouthPressLeft")
CALIBRATED = ("angry", "scared", "sad")   # three takes each; happy has one take (reported only)
MOTION_EMOTIONS = ("angry", "scared", "sad", "happy")


def real_stats(folder: Path) -> dict[str, list[dict]]:
    by_emotion: dict[str, list[dict]] = {}
    files = sorted(folder.glob("*.csv"))
    if not files:
        raise SystemExit(f"{folder}: no Live Link Face CSV files")
    for path in files:
        emotion = normalize_emotion(re.split(r"[_.]", path.name)[0], where=str(path))
        values51, _ = read_livelinkface_csv(path).to_grid(fps=25)
        by_emotion.setdefault(emotion, []).append(face_stats.clip_stats(values51, 25))
    return by_emotion


def synth_stats(corpus_dir: Path) -> tuple[dict[str, list[dict]], np.ndarray]:
    """Stats of the intensity-1 single-emotion clips by emotion, and the neutral clips' frames."""
    corpus = Corpus(corpus_dir)
    by_emotion: dict[str, list[dict]] = {}
    neutral = []
    for rec in corpus:
        if rec.intensity != 1.0 or rec.emotion_segments:
            continue
        frames = corpus.load_blendshapes(rec)
        by_emotion.setdefault(rec.emotion, []).append(face_stats.clip_stats(frames, rec.fps))
        if rec.emotion == "neutral":
            neutral.append(frames)
    return by_emotion, np.concatenate(neutral) if neutral else np.zeros((0, 51), np.float32)


def mouth_rows(speech_take: Path, neutral: np.ndarray) -> list[dict]:
    """Mean and speed of mouth channels: the real speech take against synthetic neutral speech."""
    if not speech_take.exists() or not len(neutral):
        return []
    real, _ = read_livelinkface_csv(speech_take).to_grid(fps=25)
    rows = []
    for name in MOUTH_REPORTED:
        j = channel_index(name)
        rows.append({"what": f"speech: mean {name}", **compare(float(real[:, j].mean()), float(neutral[:, j].mean()),
                                                                small_ok=True), "calibrated": False})
        speed = lambda x: float(np.abs(np.diff(x[:, j])).mean() * 25)  # noqa: E731
        rows.append({"what": f"speech: speed of {name} (/s)", **compare(speed(real), speed(neutral)),
                     "calibrated": False})
    return rows


def compare(real: float, synth: float, *, small_ok: bool = False) -> dict:
    if small_ok and real < SMALL:
        ok = abs(synth - real) <= SMALL
        return {"real": real, "synth": synth, "test": f"|diff| <= {SMALL}", "ok": bool(ok)}
    ratio = synth / real if real > 0 else float("inf")
    return {"real": real, "synth": synth, "ratio": ratio, "test": f"x{FACTOR}",
            "ok": bool(1 / FACTOR <= ratio <= FACTOR)}


def calibrate(real: dict[str, list[dict]], synth: dict[str, list[dict]]) -> list[dict]:
    rows = []
    emotions = [e for e in MOTION_EMOTIONS if e in real and e in synth]
    pooled_real = face_stats.pool_stats([s for e in emotions for s in real[e]])
    pooled_synth = face_stats.pool_stats([s for e in emotions for s in synth[e]])
    for key, label in (("blink_rate", "blinks per minute"), ("blink_duration", "blink duration (s)"),
                       ("gaze_shift_rate", "gaze shifts per minute"), ("brow_speed", "brow speed (/s)")):
        rows.append({"what": f"{label}, {'+'.join(emotions)}", **compare(pooled_real[key], pooled_synth[key])})
    for e in emotions:
        pr, ps = face_stats.pool_stats(real[e]), face_stats.pool_stats(synth[e])
        rows.append({"what": f"blinks per minute, {e}", **compare(pr["blink_rate"], ps["blink_rate"]),
                     "calibrated": e in CALIBRATED})
        for name, value in pr["upper_mean"].items():
            row = compare(value, ps["upper_mean"][name], small_ok=True)
            rows.append({"what": f"mean {name}, {e}", **row, "calibrated": e in CALIBRATED})
    return rows


def to_markdown(rows: list[dict], meta: dict) -> str:
    lines = [f"Real: {meta['real_takes']} Live Link Face takes; synthetic: {meta['synth_clips']} clips "
             f"(intensity 1.0) of {meta['corpus']}. Pass: within x{FACTOR} (or |diff| <= {SMALL} where the "
             f"real mean is under {SMALL}). Rows marked * are reported, not calibrated (one real take each).",
             "",
             "| figure | real | synthetic | ratio | test | pass |", "|---|---|---|---|---|---|"]
    for r in rows:
        star = "" if r.get("calibrated", True) else " *"
        ratio = f"{r['ratio']:.2f}" if "ratio" in r else ""
        lines.append(f"| {r['what']}{star} | {r['real']:.3f} | {r['synth']:.3f} | {ratio} | {r['test']} | "
                     f"{'yes' if r['ok'] else 'NO'} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--real", type=Path, default=REAL_DIR)
    ap.add_argument("--corpus", type=Path, help="an existing synthetic corpus (default: generate one)")
    ap.add_argument("--clips", type=int, default=540, help="clips to generate when --corpus is not given")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out-json", type=Path, default=ROOT / "benchmarks" / "results" / "calibration.json")
    ap.add_argument("--out-md", type=Path, default=ROOT / "benchmarks" / "results" / "calibration.md")
    args = ap.parse_args()

    real = real_stats(args.real)
    with tempfile.TemporaryDirectory(prefix="synth-calibration-") as tmp:
        corpus_dir = args.corpus
        if corpus_dir is None:
            from emodiffusion.data.synth.generate import SynthConfig, generate_corpus

            corpus_dir = Path(tmp) / "corpus"
            generate_corpus(corpus_dir, SynthConfig(clips=args.clips, seed=args.seed), workers=2)
        synth, neutral = synth_stats(corpus_dir)
    rows = calibrate(real, synth) + mouth_rows(SPEECH_TAKE, neutral)
    meta = {"real_takes": sum(len(v) for v in real.values()),
            "synth_clips": sum(len(v) for v in synth.values()),
            "corpus": str(args.corpus) if args.corpus else f"a fresh corpus of {args.clips} clips, seed {args.seed}"}
    md = to_markdown(rows, meta)
    print(md)
    calibrated = [r for r in rows if r.get("calibrated", True)]
    print(f"{sum(r['ok'] for r in calibrated)}/{len(calibrated)} calibrated figures pass")
    fileio.write_json(args.out_json, {"meta": meta, "rows": rows}, overwrite=True)
    fileio.write_text(args.out_md, md, overwrite=True)


if __name__ == "__main__":
    main()
