"""The real-speech lip-sync benchmark: writes its table into docs/results.md and a JSON.

    .venv/bin/python benchmarks/real_speech_lipsync.py [--data ../shared/data/real/speech]
        [--checkpoint emodiffusion/weights/default] [--baselines runs/lipsync-baselines/baselines]
        [--baseline-budget TEXT] [--corpus DIR] [--rows loudness shipped-t1 ...] [--threads 1]
        [--key shipped] [--add-from benchmarks/results/real_speech_lipsync.json]

Rows: the RMS loudness envelope (no model), ``--checkpoint`` at temperature 1 (seed 0) and
temperature 0 (keys KEY-t1 and KEY-t0; another pipeline's rows go beside the shipped ones with
``--key NAME --add-from`` the earlier JSON), every baseline model found under ``--baselines`` (trained with
``python -m emodiffusion.train.baselines``) and, with ``--corpus``, the mean face of that
corpus's train split. Each row is scored on clean audio, white noise at 20 and 10 dB SNR and a
synthetic room reverberation (emodiffusion.lipsync; definitions in docs/metrics.md). Phone
alignments are cached in benchmarks/results/real_speech_alignments/. The "Real speech: lip sync"
section of docs/results.md is replaced (or added before "## Configurations"); the rest of the file
is kept.
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emodiffusion import fileio  # noqa: E402

SECTION = "## Real speech: lip sync"
BASELINE_LABELS = {"faceformer": "FaceFormer-style regression (autoregressive)",
                   "mdm": "MDM-style raw-space diffusion", "facediffuser": "FaceDiffuser-style diffusion (GRU decoder)",
                   "codetalker": "CodeTalker-style VQ motion prior"}


def build_rows(args) -> list[tuple[str, str, object]]:
    """(key, label, predictor) for each row asked for."""
    from emodiffusion.lipsync import LoudnessEnvelope
    from emodiffusion.pipeline import EmoDiffusionPipeline

    rows = [("loudness", "RMS loudness envelope (no model)", LoudnessEnvelope())]
    for temp, key in ((1.0, f"{args.key}-t1"), (0.0, f"{args.key}-t0")):
        pipe = EmoDiffusionPipeline.from_pretrained(args.checkpoint)
        pipe.settings.temperature = temp
        rows.append((key, f"{args.label}, temperature {temp:g}" + (" (seed 0)" if temp else ""), pipe))
    if args.baselines is not None:
        from emodiffusion.checkpoint import read_sidecar
        from emodiffusion.evaluate import BaselinePredictor
        from emodiffusion.models.baselines.registry import load_baseline
        from emodiffusion.timing import default_overlap

        for name, label in BASELINE_LABELS.items():
            stem = args.baselines / name / "model"
            if not stem.with_suffix(".json").exists():
                print(f"note: no {name} baseline at {stem}.json; row left out", file=sys.stderr)
                continue
            window = int(read_sidecar(stem)["extra"]["run_config"]["data"]["max_frames"])  # the windows it was trained on
            net = load_baseline(stem)
            rows.append((name, f"{label} (seed 0)", BaselinePredictor(net, name=name, window=window,
                                                                      overlap=default_overlap(window))))
    if args.corpus is not None:
        from emodiffusion.data.corpus import Corpus
        from emodiffusion.models.baselines.mean_face import MeanFaceBaseline

        rows.append(("mean-face", "mean face of the corpus's train split (no emotion label on real speech)",
                     MeanFaceBaseline.fit(Corpus(args.corpus))))
    if args.rows:
        unknown = set(args.rows) - {k for k, _, _ in rows}
        if unknown:
            raise SystemExit(f"--rows: {sorted(unknown)} not available; available: {[k for k, _, _ in rows]}")
        rows = [r for r in rows if r[0] in args.rows]
    return rows


def _earlier_rows(args, clips, computing: set[str]) -> dict:
    """With --add-from: the rows of those JSONs this run does not recompute (checked: same clips)."""
    import json

    out = {}
    for path in args.add_from:
        try:
            old = json.loads(path.read_text())
        except FileNotFoundError:
            raise SystemExit(f"--add-from {path}: no such file") from None
        if old.get("meta", {}).get("clips") != [c.name for c in clips]:
            raise SystemExit(f"--add-from {path}: made on other clips (or not by this script)")
        out.update({k: r for k, r in old["rows"].items() if k not in computing})
    return out


def replace_section(doc: str, section: str) -> str:
    """``doc`` with its SECTION (up to the next '## ') replaced by ``section``, or inserted."""
    lines = doc.splitlines(keepends=True)
    starts = [i for i, l in enumerate(lines) if l.rstrip("\n") == SECTION]
    if len(starts) > 1:
        raise SystemExit(f"docs/results.md has {len(starts)} '{SECTION}' headings; expected at most one")
    if starts:
        i = starts[0]
        j = next((k for k in range(i + 1, len(lines)) if lines[k].startswith("## ")), len(lines))
        return "".join(lines[:i]) + section + ("\n" if j < len(lines) else "") + "".join(lines[j:])
    at = next((k for k, l in enumerate(lines) if l.startswith("## Configurations")), len(lines))
    return "".join(lines[:at]) + section + "\n" + "".join(lines[at:])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "real" / "speech")
    p.add_argument("--checkpoint", type=Path, default=ROOT / "emodiffusion" / "weights" / "default")
    p.add_argument("--label", default="shipped checkpoint", help="what --checkpoint is, in its rows' labels")
    p.add_argument("--key", default="shipped", help="--checkpoint's row keys, KEY-t1 and KEY-t0 (another "
                   "pipeline's rows beside the shipped ones: e.g. --key phones with --add-from)")
    p.add_argument("--baselines", type=Path, default=None, help="folder of NAME/model baseline checkpoints")
    p.add_argument("--baseline-budget", default="", help="how the baselines were trained (printed in the table)")
    p.add_argument("--corpus", type=Path, default=None, help="corpus for the mean-face row")
    p.add_argument("--rows", nargs="*", default=None, help="only these rows (keys: loudness, shipped-t1, ...)")
    p.add_argument("--cache", type=Path, default=ROOT / "benchmarks" / "results" / "real_speech_alignments")
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "results.md")
    p.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "real_speech_lipsync.json")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--add-from", type=Path, nargs="*", default=[], help="also the rows of these earlier JSONs (this "
                   "script's, on the same clips) that this run does not compute; each keeps its own run's "
                   "command, machine and load")
    args = p.parse_args(argv)

    import torch

    from emodiffusion.lipsync import CONDITION_TITLES, EXTRA_PRONUNCIATIONS, format_markdown, prepare, real_speech_clips, run_benchmark
    from emodiffusion.phone_alignment import AlignmentCache

    torch.set_num_threads(args.threads)
    t0 = time.time()
    load_before = os.getloadavg()
    clips = real_speech_clips(args.data)
    cache = AlignmentCache(args.cache, EXTRA_PRONUNCIATIONS)
    prepare(clips, cache)
    results, seconds = {}, {}
    rows = build_rows(args)
    earlier = _earlier_rows(args, clips, {k for k, _, _ in rows})
    for key, label, predictor in rows:
        t = time.time()
        results[key] = run_benchmark(predictor, clips, seed=0)
        seconds[key] = time.time() - t
        print(f"{key}: {seconds[key]:.0f} s; clean lag 0: " + ", ".join(
            f"{c} {results[key]['clean'][c]['lag0']:.3f}" for c in ("open_vs_closure", "open_vs_bilabial", "rounded_vs_spread")),
            file=sys.stderr)
    load_after = os.getloadavg()
    try:
        data_shown = args.data.resolve().relative_to(ROOT.parent)
        data_shown = f"../{data_shown}"
    except ValueError:
        data_shown = str(args.data)
    command = "python benchmarks/real_speech_lipsync.py " + shlex.join(argv if argv is not None else sys.argv[1:])
    machine = (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, {platform.platform()}, "
               f"torch {torch.__version__}, {args.threads} torch thread(s)")
    meta = {"command": command, "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "machine": machine, "load_average_1min": {"before": load_before[0], "after": load_after[0]},
            "data": data_shown, "clips": [c.name for c in clips],
            "frames": results[rows[0][0]]["clean"]["frames"], "alignment_cache": {"hits": cache.hits, "misses": cache.misses},
            "conditions": CONDITION_TITLES, "baseline_budget": args.baseline_budget, "seconds": seconds,
            "wall_seconds": time.time() - t0}
    new = {k: {"label": lab, "run": meta, **results[k]} for k, lab, _ in rows}
    all_rows = {**earlier, **new}
    # the loudness envelope, the default pipeline, any other pipeline's rows, then the baselines
    others = sorted((k for k in all_rows if k.endswith(("-t1", "-t0")) and not k.startswith("shipped-")),
                    key=lambda k: (k[:-3], k.endswith("-t0")))  # each pipeline's t1 row, then its t0
    order = ["loudness", "shipped-t1", "shipped-t0", *others, *BASELINE_LABELS, "mean-face"]
    all_rows = {k: all_rows[k] for k in sorted(all_rows, key=lambda k: order.index(k) if k in order else len(order))}
    fileio.write_json(args.json, {"meta": meta, "rows": all_rows}, overwrite=True)
    table = format_markdown([(r["label"], r) for r in all_rows.values()])
    hours = sum(len(c.audio) for c in clips) / 16000 / 3600
    section = (f"{SECTION}\n\nMade by `{command}` on {meta['date']} ({machine}; 1-minute load average "
               f"{load_before[0]:.1f} before, {load_after[0]:.1f} after; wall {meta['wall_seconds'] / 60:.1f} min). "
               f"Data: `{data_shown}`: {len(clips)} clips of read English speech ({hours * 60:.1f} min; 32 LJ Speech "
               f"clips and jfk.flac), force aligned to phones by pocketsphinx; {meta['frames']} frames at 25 fps, pooled over "
               "all frames of all clips. AUC: the probability that a frame of the first class has the larger value "
               "(ties half); `a (b @ L)`: lag 0, and the best AUC over lags -3..3 with its lag L (L > 0: the mouth "
               "moves L frames after the phone). Definitions: docs/metrics.md, 'Real-speech lip sync'. "
               f"JSON: `{args.json.resolve().relative_to(ROOT) if args.json.resolve().is_relative_to(ROOT) else args.json}`.")
    if args.baseline_budget:
        section += f" Baselines: {args.baseline_budget}."
    for key, r in earlier.items():
        m = r["run"]
        section += (f" Row '{r['label']}' is from an earlier run, `{m['command']}` on {m['date']} (1-minute load "
                    f"average {m['load_average_1min']['before']:.1f} before, {m['load_average_1min']['after']:.1f} after).")
    section += "\n\n" + table
    doc = args.out.read_text() if args.out.exists() else ""
    fileio.write_text(args.out, replace_section(doc, section), overwrite=True)
    print(table)
    print(f"wrote {args.json} and the '{SECTION}' section of {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
