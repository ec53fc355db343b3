"""``make demo``: speak one sentence per emotion with eSpeak NG, animate each, write a summary.

    python -m emodiffusion.demo [--out demo-out] [--checkpoint DIR] [--steps 50]

For each of the nine emotions the synthetic corpus's emotional voice (a voice held out of
training) says the same sentence; the shipped checkpoint animates it; the results are written as
Live Link Face CSV, ARKit JSON and WAV into the output folder, with ``summary.md`` comparing each
animation with the synthetic performer's ground truth for that clip.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from emodiffusion import fileio, metrics
from emodiffusion.blendshapes import DEFAULT_REGIONS, channel_index
from emodiffusion.emotions import EMOTIONS

SENTENCE = "the morning train was late again today"
VOICE = "m7"  # one of the synthetic corpus's test-only voices


def speak(emotion: str, seed: int):
    """(16 kHz audio, ground-truth blendshapes) of the demo sentence in ``emotion``."""
    from emodiffusion.data.synth.clip import ClipSpec, render_clip
    from emodiffusion.data.synth.sentences import Phrase

    spec = ClipSpec(clip_id=f"demo-{emotion}", split="test", language="en", variant=VOICE, emotion=emotion,
                    intensity=1.0, phrases=(Phrase("en", tuple(SENTENCE.split())),), target_duration=3.0, seed=seed)
    clip = render_clip(spec)
    return clip.audio, clip.blendshapes


def run(out: Path, checkpoint: Path, steps: int | None, force: bool) -> int:
    from emodiffusion.export.files import export_animation
    from emodiffusion.pipeline import EmoDiffusionPipeline

    from emodiffusion.pipeline_settings import PIPELINE_JSON, pipeline_folder

    try:
        checkpoint = pipeline_folder(checkpoint)  # a path, or a shipped pipeline's name
    except FileNotFoundError:
        pass  # said below
    if not (checkpoint / PIPELINE_JSON).exists():
        print(f"no checkpoint in {checkpoint} (see the README for the command that trains one); "
              "showing the synthetic corpus instead", file=sys.stderr)
        return corpus_only(out / "corpus", force)
    out.mkdir(parents=True, exist_ok=True)
    pipe = EmoDiffusionPipeline.from_pretrained(checkpoint)
    rows = []
    brows = [channel_index(n) for n in ("browDownLeft", "browInnerUp", "browOuterUpLeft")]
    for i, emotion in enumerate(EMOTIONS):
        audio, truth = speak(emotion, seed=100 + i)
        t0 = time.perf_counter()
        anim = pipe(audio, 16000, seed=0, steps=steps)
        seconds = time.perf_counter() - t0
        fileio.write_wav(out / f"{emotion}.wav", audio, 16000, overwrite=force)
        export_animation(anim.values, anim.fps, out / f"{emotion}.csv", "livelinkface-csv", overwrite=force)
        export_animation(anim.values, anim.fps, out / f"{emotion}.json", "arkit-json", overwrite=force)
        n = min(len(truth), len(anim.values))
        pred, gt = anim.values[:n], truth[:n]
        sync = metrics.lip_sync(pred, audio)
        rows.append({
            "emotion": emotion, "seconds_audio": len(audio) / 16000, "seconds_compute": seconds,
            "FBE_mouth": metrics.fbe([pred], [gt], DEFAULT_REGIONS.mouth),
            "EBE": metrics.ebe([pred], [gt]),
            "jaw_env_corr": sync["env_corr"],
            "brows_pred": pred[:, brows].mean(0).round(3).tolist(),
            "brows_truth": gt[:, brows].mean(0).round(3).tolist(),
        })
        print(f"{emotion:>9}: {len(audio) / 16000:.2f} s of speech animated in {seconds:.2f} s; "
              f"mouth FBE {rows[-1]['FBE_mouth']:.3f}, jawOpen-loudness corr {sync['env_corr']:.2f}")
    lines = ["# EmoDiffusion demo", "",
             f"Sentence: \"{SENTENCE}\", voice en+{VOICE} (held out of training), checkpoint `{checkpoint}`.",
             "Brows: mean browDownLeft / browInnerUp / browOuterUpLeft over the clip, generated vs the "
             "synthetic performer's ground truth.", "",
             "| emotion | audio s | compute s | mouth FBE | EBE | jaw-loudness corr | brows generated | brows truth |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['emotion']} | {r['seconds_audio']:.2f} | {r['seconds_compute']:.2f} | {r['FBE_mouth']:.3f} | "
                     f"{r['EBE']:.3f} | {r['jaw_env_corr']:.2f} | {r['brows_pred']} | {r['brows_truth']} |")
    fileio.write_text(out / "summary.md", "\n".join(lines) + "\n", overwrite=True)
    fileio.write_json(out / "summary.json", rows, overwrite=True)
    print(f"wrote {len(rows)} animations (.csv Live Link Face, .json ARKit) and summary.md to {out}/")
    print(f"view one: emodiffusion view {out}/happy.json --audio {out}/happy.wav")
    return 0


def corpus_only(root: Path, force: bool) -> int:
    """Without a checkpoint: synthesise a small corpus and print what ``corpus info`` says."""
    from emodiffusion.data.synth.generate import SynthConfig, generate_corpus
    from emodiffusion.data.validate import corpus_summary, format_summary

    generate_corpus(root, SynthConfig(clips=36, seed=0), workers=2, overwrite=force)
    print(format_summary(corpus_summary(root)))
    return 0


def main(argv=None) -> int:
    from emodiffusion.pipeline import DEFAULT_CHECKPOINT

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("demo-out"))
    p.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    p.add_argument("--steps", type=int, default=None)
    p.add_argument("--keep", action="store_true", help="refuse to overwrite an earlier demo's files")
    a = p.parse_args(argv)
    return run(a.out, a.checkpoint, a.steps, force=not a.keep)


if __name__ == "__main__":
    raise SystemExit(main())
