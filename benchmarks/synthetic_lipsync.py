"""The real-speech lip-sync contrasts on a synthetic corpus's English test clips: the in-domain ceiling.

    .venv/bin/python benchmarks/synthetic_lipsync.py --corpus /work/mixed2000 [--split test]
        [--checkpoint emodiffusion/weights/default] [--cache DIR] [--out benchmarks/results/synthetic_lipsync]

The same aligner (pocketsphinx on the clip's text), frames and AUCs as the real-speech benchmark
(emodiffusion.lipsync), scored on synthetic speech instead of real speech, pooled and per engine
(eSpeak, Festival, flite). Rows: the RMS loudness envelope, the corpus's own ground-truth face (the
performer's: how well the aligner's classes and the training targets agree), the checkpoint at
temperature 0. If the checkpoint scores near the ground truth here but far below it on real
speech, the voices (not the model) hold the real-speech mouth back; if it is far below here too,
the model does. Clips the aligner cannot align (words missing from its dictionary) are counted
and named in the output, never dropped silently. Alignments are cached in ``--cache`` (default:
``<corpus>/alignments``).
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import sys
import time
from collections import defaultdict
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emodiffusion import fileio  # noqa: E402
from emodiffusion import lipsync as L  # noqa: E402


def corpus_clips(corpus, splits: list[str], engines: list[str] | None) -> tuple[list[L.RealClip], dict]:
    """English clips of ``splits`` (of ``engines``, all if None) as benchmark clips, and each one's engine."""
    clips, engine = [], {}
    for rec in (r for s in splits for r in corpus.split(s)):
        if rec.language != "en" or not rec.text:
            continue
        name = (rec.extra or {}).get("engine", "espeak")  # version-1 corpora: all eSpeak
        if engines is not None and name not in engines:
            continue
        clip = L.RealClip(rec.id, corpus.path(rec.audio), rec.text)
        clip.audio = corpus.load_audio(rec)
        clips.append(clip)
        engine[rec.id] = name
    return clips, engine


def align_all(clips: list[L.RealClip], cache) -> tuple[list[L.RealClip], list[str]]:
    """The clips the aligner could align (through ``cache``), and the others, each with why."""
    from emodiffusion.phone_alignment import AlignmentError

    aligned, left_out = [], []
    for c in clips:
        try:
            c.alignment = cache.get(c.name, c.audio, c.transcript)
            aligned.append(c)
        except AlignmentError as exc:
            left_out.append(f"{c.name}: {exc}")
    return aligned, left_out


def fit_frames(y: np.ndarray, frames: int) -> np.ndarray:
    """The ground truth on the benchmark's frame count (the audio's, which may differ by one frame)."""
    if abs(len(y) - frames) > 1:
        raise ValueError(f"ground truth has {len(y)} frames, the audio {frames}: more than one frame apart")
    return y[:frames] if len(y) >= frames else np.concatenate([y, y[-1:].repeat(frames - len(y), 0)])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--corpus", type=Path, required=True)
    p.add_argument("--split", default="test", help="split(s), comma-separated")
    p.add_argument("--engines", default=None, help="only clips of these engines, comma-separated (e.g. festival,flite: "
                   "voices a model trained on an eSpeak-only corpus never heard)")
    p.add_argument("--checkpoint", type=Path, default=ROOT / "emodiffusion" / "weights" / "default")
    p.add_argument("--label", default="shipped checkpoint", help="what --checkpoint is, in its rows' labels")
    p.add_argument("--baselines", type=Path, default=None, help="folder of NAME/model baseline checkpoints")
    p.add_argument("--rows", nargs="*", default=None, help="only these rows (real_speech_lipsync.py's keys, "
                   "and ground-truth)")
    p.add_argument("--cache", type=Path, default=None)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "synthetic_lipsync")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)

    import torch

    from emodiffusion.data.corpus import Corpus
    from emodiffusion.data.synth.engines import parse_engines
    from emodiffusion.phone_alignment import AlignmentCache
    from real_speech_lipsync import build_rows  # noqa: E402  (benchmarks/, the script's own folder)

    torch.set_num_threads(args.threads)
    t0, load_before = time.time(), os.getloadavg()
    corpus = Corpus(args.corpus)
    splits = args.split.split(",")
    clips, engine = corpus_clips(corpus, splits, parse_engines(args.engines) if args.engines else None)
    aligned, left_out = align_all(clips, AlignmentCache(args.cache or args.corpus / "alignments", L.EXTRA_PRONUNCIATIONS))
    if not aligned:
        raise SystemExit(f"{args.corpus}: no {args.split} clip in English could be aligned")
    records = {r.id: r for s in splits for r in corpus.split(s)}
    truth = {c.name: fit_frames(corpus.load_blendshapes(records[c.name]), c.frames) for c in aligned}
    asked = args.rows
    model_rows = argparse.Namespace(**{**vars(args), "corpus": None,  # no mean-face row: the truth is here
                                       "rows": [r for r in asked if r != "ground-truth"] if asked else None})
    predictors = {"ground-truth": ("the corpus's ground-truth face", lambda c: truth[c.name])}
    if model_rows.rows != []:
        for key, label, model in build_rows(model_rows):
            predictors[key] = (label, lambda c, model=model: np.asarray(model.predict(c.audio, c.frames, seed=0), np.float64))
    if asked and "ground-truth" not in asked:
        del predictors["ground-truth"]
    groups = defaultdict(list)
    for c in aligned:
        groups["all"].append(c)
        groups[engine[c.name]].append(c)
    rows = {}
    for key, (label, fn) in predictors.items():
        seqs = {c.name: fn(c) for c in aligned}
        rows[key] = {"label": label, **{g: L.score([seqs[c.name] for c in cs], cs) for g, cs in groups.items()}}
        print(f"{key}: " + ", ".join(f"{rows[key]['all'][con.name]['lag0']:.3f}" for con in L.CONTRASTS), file=sys.stderr)
    load_after = os.getloadavg()
    command = "python benchmarks/synthetic_lipsync.py " + shlex.join(argv if argv is not None else sys.argv[1:])
    meta = {"command": command, "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch "
                       f"{torch.__version__}, {args.threads} torch thread(s)",
            "load_average_1min": {"before": load_before[0], "after": load_after[0]},
            "clips": {g: len(cs) for g, cs in groups.items()}, "left_out": left_out,
            "wall_seconds": time.time() - t0}
    fileio.write_json(args.out.with_suffix(".json"), {"meta": meta, "rows": rows}, overwrite=True)
    engines = f" of {args.engines}" if args.engines else ""
    lines = [f"# Lip-sync contrasts on {args.corpus.name}'s English {args.split} clips{engines}", "",
             f"Made by `{command}` on {meta['date']} ({meta['machine']}; 1-minute load average {load_before[0]:.1f} "
             f"before, {load_after[0]:.1f} after). Lag-0 AUC open vs closure+silence / open vs bilabial / rounded vs "
             "spread (best lag of each); pocketsphinx alignments of each clip's text, as on real speech "
             f"(docs/metrics.md). Clips: {', '.join(f'{g} {n}' for g, n in meta['clips'].items())}; left out "
             f"(not alignable): {len(left_out)}.", "",
             "| row | " + " | ".join(groups) + " |", "|---" * (len(groups) + 1) + "|"]
    for r in rows.values():
        cells = [" / ".join(f"{r[g][con.name]['lag0']:.3f}" for con in L.CONTRASTS)
                 + " (" + ", ".join(f"{r[g][con.name]['best_lag']:+d}" for con in L.CONTRASTS) + ")" for g in groups]
        lines.append(f"| {r['label']} | " + " | ".join(cells) + " |")
    lines += [""] + [f"- left out: {x}" for x in left_out]
    fileio.write_text(args.out.with_suffix(".md"), "\n".join(lines) + "\n", overwrite=True)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
