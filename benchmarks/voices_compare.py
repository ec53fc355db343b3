"""What the Festival / flite voices and the augmentations change: one command.

    .venv/bin/python benchmarks/voices_compare.py OUT [--clips 600] [--languages en] [--seed 0]
        [--steps 1500] [--batch 16] [--threads 1] [--workers 2]
        [--variants espeak:none,espeak:default,espeak:voice,mixed:default,mixed:voice]
        [--real-cmd "python benchmarks/<real speech benchmark> --baseline {model} --out {out}"]

1. Generates two corpora of equal size, seed and languages: OUT/corpus-espeak (``--engines
   espeak``) and OUT/corpus-mixed (``--engines espeak,festival,flite``; every engine must be
   installed, ``make voices``). Existing corpora are reused.
2. For each variant ``CORPUS:AUGMENT`` trains the same quick regression, the non-autoregressive
   FaceFormer baseline (``configs/cpu-small.json`` audio front end, ``--steps`` steps), on that
   corpus's train split. AUGMENT: ``none`` (off), ``default`` (the existing noise, reverb, gain,
   tilt, speed), ``voice`` (default plus band limits, pitch and formant shift at p = 0.3).
3. Evaluates every model on the test split of both corpora (the mixed test holds the held-out
   festival ked_diphone and flite awb voices), per engine of the clip: mouth FBE and jaw-loudness
   correlation (``emodiffusion.metrics``), and with ``--real-cmd`` runs the real-speech benchmark
   on each model (``{model}``: the model's .safetensors, ``{out}``: a folder for its results).
Writes OUT/voices_compare.md and .json (``--tag`` renames them: one run per variant keeps each
job short on a small machine; the corpora and models are reused by later runs).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emodiffusion import fileio, metrics as M  # noqa: E402
from emodiffusion.data.corpus import Corpus  # noqa: E402
from emodiffusion.data.synth import engines  # noqa: E402
from emodiffusion.data.synth.generate import SynthConfig, generate_corpus  # noqa: E402
from emodiffusion.evaluate import BaselinePredictor  # noqa: E402
from emodiffusion.models.baselines.registry import load_baseline  # noqa: E402
from emodiffusion.train.baselines import baseline_config, train_baseline  # noqa: E402
from emodiffusion.train.config import load_run_config  # noqa: E402

CORPORA = {"espeak": ("espeak",), "mixed": engines.ENGINES}
AUGMENTS = {
    "none": ["train.augment.enabled=false"],
    "default": ["train.augment.enabled=true"],
    "voice": ["train.augment.enabled=true", "train.augment.band_prob=0.3", "train.augment.pitch_prob=0.3",
              "train.augment.formant_prob=0.3"],
}


def make_corpus(out: Path, name: str, args) -> Path:
    root = out / f"corpus-{name}"
    if (root / "clips.jsonl").exists():
        return root
    found, missing = engines.available(CORPORA[name])
    if set(found) != set(CORPORA[name]) or missing:
        raise SystemExit(f"corpus {name} needs every voice of {', '.join(CORPORA[name])}: " + "; ".join(missing))
    config = SynthConfig(clips=args.clips, seed=args.seed, languages=tuple(args.languages.split(",")),
                         duration=4.0, engines=CORPORA[name])
    s = generate_corpus(root, config, workers=args.workers)
    print(f"corpus {name}: {s['clips']} clips, {s['audio_hours']:.2f} h, engines {s['engines']} in {s['seconds']:.0f} s")
    return root


def per_engine(predictor, corpus: Corpus) -> dict:
    """Mouth FBE and jaw-loudness correlation on the test split, overall and per clip engine."""
    groups = defaultdict(lambda: ([], [], []))
    for rec in corpus.split("test"):
        gt, audio = corpus.load_blendshapes(rec), corpus.load_audio(rec)
        pred = np.asarray(predictor.predict(audio, gt.shape[0], record=rec, seed=0), np.float32)
        for key in ("all", rec.extra.get("engine", "?") + (" held-out" if rec.extra.get("voice_held_out") else "")):
            groups[key][0].append(pred)
            groups[key][1].append(gt)
            groups[key][2].append(audio)
    out = {}
    for key, (preds, gts, audios) in sorted(groups.items()):
        row = M.evaluate_sequences(preds, gts)
        out[key] = {"clips": len(preds), "FBE_mouth": float(row["FBE_mouth"]),
                    "env_corr": float(np.mean([M.lip_sync(p, a)["env_corr"] for p, a in zip(preds, audios)]))}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=Path)
    ap.add_argument("--clips", type=int, default=600)
    ap.add_argument("--languages", default="en")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--run-config", type=Path, default=ROOT / "configs" / "cpu-small.json")
    ap.add_argument("--variants", default="espeak:none,espeak:default,espeak:voice,mixed:default,mixed:voice")
    ap.add_argument("--real-cmd", default=None, help="command run per model; {model} and {out} are filled in")
    ap.add_argument("--tag", default="voices_compare", help="name of the OUT/<tag>.md and .json written")
    args = ap.parse_args()
    variants = [tuple(v.split(":")) for v in args.variants.split(",")]
    for v in variants:
        if len(v) != 2 or v[0] not in CORPORA or v[1] not in AUGMENTS:
            raise SystemExit(f"--variants: {':'.join(v)} is not CORPUS:AUGMENT with CORPUS in {', '.join(CORPORA)} "
                             f"and AUGMENT in {', '.join(AUGMENTS)}")
    torch.set_num_threads(args.threads)
    roots = {name: make_corpus(args.out, name, args) for name in sorted({c for c, _ in variants} | set(CORPORA))}
    corpora = {name: Corpus(root) for name, root in roots.items()}
    results = []
    for corpus_name, augment in variants:
        label = f"{corpus_name}:{augment}"
        overrides = [f"data.corpus={roots[corpus_name]}", f"train.out_dir={args.out / 'runs' / label.replace(':', '-')}",
                     f"train.threads={args.threads}", "train.val_every=0", "train.checkpoint_every=100000",
                     f"train.denoiser.max_steps={args.steps}", f"train.denoiser.batch_size={args.batch}",
                     "train.denoiser.epochs=100000", *AUGMENTS[augment]]
        run = load_run_config(args.run_config, overrides)
        t0 = time.perf_counter()
        path = train_baseline("faceformer", run, baseline_config("faceformer", run, {"autoregressive": False}),
                              force=True)
        seconds = time.perf_counter() - t0
        predictor = BaselinePredictor(load_baseline(path), name=label)
        row = {"variant": label, "model": str(path), "train_seconds": seconds,
               "test": {name: per_engine(predictor, c) for name, c in corpora.items()}}
        if args.real_cmd:
            real_out = args.out / "real" / label.replace(":", "-")
            cmd = args.real_cmd.format(model=shlex.quote(str(path)), out=shlex.quote(str(real_out)))
            row["real_cmd"] = cmd
            row["real_rc"] = subprocess.run(cmd, shell=True, check=False).returncode
        results.append(row)
        print(json.dumps(row, indent=1), flush=True)
    lines = [f"voices_compare: {args.clips} clips per corpus, languages {args.languages}, seed {args.seed}; "
             f"FaceFormer (non-autoregressive) {args.steps} steps x batch {args.batch}, {args.threads} thread(s); "
             f"{os.cpu_count()} CPUs ({platform.processor() or platform.machine()}), load average "
             f"{os.getloadavg()[0]:.1f} at the end", "",
             "| model | train s | test corpus | clips of | clips | mouth FBE x1e-2 | jaw-env corr |", "|---|---|---|---|---|---|---|"]
    for row in results:
        for cname, groups in row["test"].items():
            for key, g in groups.items():
                lines.append(f"| {row['variant']} | {row['train_seconds']:.0f} | {cname} | {key} | {g['clips']} | "
                             f"{100 * g['FBE_mouth']:.2f} | {g['env_corr']:.3f} |")
    text = "\n".join(lines) + "\n"
    fileio.write_text(args.out / f"{args.tag}.md", text, overwrite=True)
    fileio.write_json(args.out / f"{args.tag}.json", {"args": vars(args) | {"out": str(args.out),
                      "run_config": str(args.run_config)}, "results": results}, overwrite=True)
    print(text)


if __name__ == "__main__":
    main()
