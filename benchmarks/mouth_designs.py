"""Mouth designs side by side: real-speech lip sync first, the synthetic test split second (issue 12).

    .venv/bin/python benchmarks/mouth_designs.py --corpus SYNTH NAME=PIPELINE_FOLDER ... \\
        [--note NAME="what it is"] [--data ../shared/data/real/speech] [--threads 1] \\
        [--out benchmarks/results/mouth_designs]

For each pipeline folder (``tools/package_checkpoint.py`` makes one from a run; give every
folder the same sampling settings, ``--settings-from``, so only the model differs): the real-speech
lip-sync benchmark (emodiffusion.lipsync: 33 clips, pocketsphinx alignments cached in
benchmarks/results/real_speech_alignments/) at temperature 1 (seed 0) and 0, clean and at 10 dB
SNR, and on the corpus's test split the mouth and upper-face FBE from audio alone (temperature 0,
and temperature 1 seed 0). The RMS loudness envelope is the first row. Writes OUT.md and OUT.json.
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

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from emodiffusion import fileio  # noqa: E402
from emodiffusion.data.corpus import Corpus  # noqa: E402
from emodiffusion.lipsync import CONTRASTS, EXTRA_PRONUNCIATIONS, LoudnessEnvelope, prepare, real_speech_clips, run_benchmark  # noqa: E402
from emodiffusion.phone_alignment import AlignmentCache  # noqa: E402
from emodiffusion.pipeline import EmoDiffusionPipeline  # noqa: E402
from eval_checkpoint import region_errors  # noqa: E402

CONDITIONS = ("clean", "snr10")


def parse_named(values: list[str], what: str) -> dict[str, str]:
    out = {}
    for v in values:
        name, sep, rest = v.partition("=")
        if not sep or not name or not rest:
            raise SystemExit(f"{what} {v!r}: expected NAME=VALUE")
        if name in out:
            raise SystemExit(f"{what}: {name!r} given twice")
        out[name] = rest
    return out


def synthetic(pipe, corpus: Corpus, limit: int | None) -> dict:
    recs = corpus.split("test")[:limit]
    gts = [corpus.load_blendshapes(r) for r in recs]
    audios = [corpus.load_audio(r) for r in recs]
    out = {"clips": len(recs)}
    for temp in (0.0, 1.0):
        preds = [pipe.predict(au, g.shape[0], seed=0, temperature=temp) for au, g in zip(audios, gts)]
        err = region_errors(preds, gts)
        out[f"t{temp:g}"] = {"mouth_FBE": err["mouth_FBE"], "upper_FBE": err["upper_FBE"]}
    return out


def aucs(res: dict, cond: str) -> str:
    r = res[cond]
    return " / ".join(f"{r[c.name]['lag0']:.3f}" for c in CONTRASTS)


def lags(res: dict) -> str:
    return ", ".join(f"{res['clean'][c.name]['best_lag']:+d}" for c in CONTRASTS)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("models", nargs="+", help="NAME=PIPELINE_FOLDER")
    p.add_argument("--note", action="append", default=[], help='NAME="what it is" (the table says it)')
    p.add_argument("--corpus", type=Path, required=True, help="its test split is the synthetic one")
    p.add_argument("--limit", type=int, default=None, help="only the first N test clips")
    p.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "real" / "speech")
    p.add_argument("--cache", type=Path, default=ROOT / "benchmarks" / "results" / "real_speech_alignments")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "mouth_designs")
    a = p.parse_args(argv)
    models, notes = parse_named(a.models, "model"), parse_named(a.note, "--note")
    for name, folder in models.items():
        if not (Path(folder) / "pipeline.json").exists():
            raise SystemExit(f"model {name}: {folder} is not a pipeline folder (no pipeline.json)")
    unknown = set(notes) - set(models)
    if unknown:
        raise SystemExit(f"--note: no model named {', '.join(sorted(unknown))}")
    torch.set_num_threads(a.threads)
    t0, load_before = time.time(), os.getloadavg()[0]
    clips = prepare(real_speech_clips(a.data), AlignmentCache(a.cache, EXTRA_PRONUNCIATIONS))
    corpus = Corpus(a.corpus)
    rows = {"loudness": {"note": "RMS loudness envelope (no model)",
                         "real": {"t1": run_benchmark(LoudnessEnvelope(), clips, conditions=CONDITIONS)}}}
    for name, folder in models.items():
        t = time.time()
        pipe = EmoDiffusionPipeline.from_pretrained(folder)
        real = {}
        for temp in (1.0, 0.0):
            pipe.settings.temperature = temp
            real[f"t{temp:g}"] = run_benchmark(pipe, clips, seed=0, conditions=CONDITIONS)
        pipe.settings.temperature = 1.0
        rows[name] = {"note": notes.get(name, ""), "folder": str(folder), "settings": f"{pipe.settings.sampler} "
                      f"{pipe.settings.steps} steps, guidance {pipe.settings.guidance_scale}",
                      "real": real, "synthetic": synthetic(pipe, corpus, a.limit), "seconds": time.time() - t}
        print(f"{name}: {rows[name]['seconds']:.0f} s; real T0 clean {aucs(real['t0'], 'clean')}", file=sys.stderr)
    command = "python benchmarks/mouth_designs.py " + shlex.join(argv if argv is not None else sys.argv[1:])
    meta = {"command": command, "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "machine": f"{platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, {a.threads} thread(s)",
            "load_average_1min": {"before": load_before, "after": os.getloadavg()[0]},
            "real_clips": len(clips), "real_frames": rows["loudness"]["real"]["t1"]["clean"]["frames"],
            "corpus": str(a.corpus), "wall_seconds": time.time() - t0}
    lines = ["# Mouth designs: real speech first, synthetic second", "",
             f"`{command}` on {meta['date']} ({meta['machine']}; 1-minute load average {load_before:.1f} before, "
             f"{meta['load_average_1min']['after']:.1f} after; {meta['wall_seconds'] / 60:.1f} min). Real speech: "
             f"{len(clips)} clips, {meta['real_frames']} frames, lag-0 AUC open vs closure+silence / open vs bilabial / "
             f"rounded vs spread (best lags at temperature 0 in brackets). Synthetic: {a.corpus}'s test split, "
             "FBE from audio alone.", "",
             "| model | what | real, T1 (seed 0) | real, T0 | real, T0, 10 dB SNR | best lags, T0 | synth mouth FBE T0 / T1 | synth upper FBE T0 / T1 |",
             "|---|---|---|---|---|---|---|---|"]
    for name, r in rows.items():
        real = r["real"]
        t0r = real.get("t0", real["t1"])
        syn = r.get("synthetic")
        s_m = f"{syn['t0']['mouth_FBE']:.4f} / {syn['t1']['mouth_FBE']:.4f}" if syn else ""
        s_u = f"{syn['t0']['upper_FBE']:.4f} / {syn['t1']['upper_FBE']:.4f}" if syn else ""
        lines.append(f"| {name} | {r['note']}{' (' + r['settings'] + ')' if 'settings' in r else ''} | "
                     f"{aucs(real['t1'], 'clean')} | {aucs(t0r, 'clean')} | {aucs(t0r, 'snr10')} | {lags(t0r)} | {s_m} | {s_u} |")
    fileio.write_result_files(a.out, {"meta": meta, "rows": rows}, "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
