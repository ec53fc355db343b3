"""Which audio front end carries the mouth to voices it never heard?

    .venv/bin/python benchmarks/front_end_norm.py --corpus /work/synth2000 --unseen /work/mixed2000 \
        [--front-ends fixed window_mean window_mean_std phones] [--seeds 0 1] [--runs /work/runs] \
        [--out benchmarks/results/front_end_norm]

Front ends: a ``model.audio.mel_norm`` (fixed, window_mean, window_mean_std), or the log-mel plus
pocketsphinx's phone posteriors (``model.audio.phones``; their cache in ``RUNS/phone-cache``):
``phones`` (fixed map), ``phones_drop`` (fixed map, ``mel_dropout`` 0.5), ``phones_mean`` (window_mean);
or a log-mel of 1, 3 or 8 bands, window_mean (``energy``, ``bands3``, ``phones_energy``, ``phones_bands3``,
``phones_bands8``). For each front end and training seed, the FaceFormer-style regression (the cheapest
in-project model that learns audio -> mouth with the project's front end) is trained on
``--corpus`` (an eSpeak-only corpus: 600 steps, 12 epochs of ``configs/experiments/cpu-run.json``,
one thread; skipped when ``RUNS/reg-NORM-sSEED`` holds a trained one) and scored with the
real-speech lip-sync contrasts (emodiffusion.lipsync) on
- real speech: the 33 clips of the real-speech benchmark, clean and at 10 dB SNR;
- unseen voices: ``--unseen``'s English clips of ``--unseen-engines`` (Festival and flite: engines
  the eSpeak-only corpus never had), aligned by pocketsphinx as the real clips are;
- the real Live Link Face take with its audio (20 s): the correlation of the predicted jawOpen with
  the captured one, lag 0 and best lag in -3..3. No pocketsphinx in it, so it checks the phone front
  end on a measure that does not share its acoustic model with the benchmark's aligner.
The voices differ, the sentences' phones are the same kind, so the gap between the two columns
and an in-domain score shows what the voice alone costs.
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emodiffusion import fileio  # noqa: E402
from emodiffusion import lipsync as L  # noqa: E402
from synthetic_lipsync import align_all, corpus_clips  # noqa: E402  (benchmarks/, the script's own folder)

RECIPE = ["--run-config", "configs/experiments/cpu-run.json", "train.threads=1", "train.denoiser.epochs=12"]
# a mel_norm alone, or phones with: the fixed map, the fixed map and half the clips' mel dropped in
# training (model.audio.mel_dropout 0.5), window_mean
PHONE_FRONT_ENDS = {"phones": ("fixed", 0.0), "phones_drop": ("fixed", 0.5), "phones_mean": ("window_mean", 0.0)}
# Front ends that keep little of the voice: the log-mel cut to ONE band (a loudness the window's mean
# is taken from, so only its rise and fall remain), three or eight, with or without the phones. A voice's
# timbre, which differs most between synthetic and human voices, cannot reach the model through them.
COARSE_FRONT_ENDS = {"energy": (1, False), "bands3": (3, False), "phones_energy": (1, True), "phones_bands3": (3, True),
                     "phones_bands8": (8, True)}
FRONT_ENDS = ("fixed", "window_mean", "window_mean_std", *PHONE_FRONT_ENDS, *COARSE_FRONT_ENDS)


def front_end_overrides(name: str, runs: Path) -> list[str]:
    cache = [f"data.cache_dir={runs / 'phone-cache'}"]
    if name in PHONE_FRONT_ENDS:
        norm, drop = PHONE_FRONT_ENDS[name]
        return [f"model.audio.mel_norm={norm}", "model.audio.phones=true", f"model.audio.mel_dropout={drop}", *cache]
    if name in COARSE_FRONT_ENDS:
        bands, phones = COARSE_FRONT_ENDS[name]
        return ["model.audio.mel_norm=window_mean", f"model.audio.n_mels={bands}",
                *(["model.audio.phones=true", *cache] if phones else [])]
    return [f"model.audio.mel_norm={name}"]


def train(run_dir: Path, corpus: Path, front_end: str, seed: int) -> Path:
    model = run_dir / "baselines" / "faceformer" / "model"
    if not model.with_suffix(".json").exists():
        cmd = [sys.executable, "-m", "emodiffusion.train.baselines", "faceformer", *RECIPE, f"data.corpus={corpus}",
               f"train.out_dir={run_dir}", f"train.seed={seed}", *front_end_overrides(front_end, run_dir.parent)]
        print("training:", shlex.join(cmd), file=sys.stderr)
        subprocess.run(cmd, check=True, cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"})
    return model


def lag0(result: dict) -> list[float]:
    return [result[c.name]["lag0"] for c in L.CONTRASTS]


def capture_jaw(model, audio: np.ndarray, truth: np.ndarray) -> dict:
    """Correlation of predicted and captured jawOpen, by lag (lag L pairs prediction t + L with capture t)."""
    pred = np.asarray(model.predict(audio, truth.shape[0], seed=0), np.float64)[:, L.JAW_OPEN]
    cap = np.asarray(truth, np.float64)[:, L.JAW_OPEN]
    by_lag = {}
    for lag in L.LAGS:
        a, b = (pred[lag:], cap[:len(cap) - lag]) if lag >= 0 else (pred[:lag], cap[-lag:])
        by_lag[lag] = float(np.corrcoef(a, b)[0, 1])
    best = max(by_lag, key=lambda k: (by_lag[k], -abs(k)))
    return {"lag0": by_lag[0], "best_lag": best, "best": by_lag[best]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--corpus", type=Path, required=True, help="the training corpus (eSpeak only)")
    p.add_argument("--unseen", type=Path, required=True, help="a corpus holding the unseen engines' clips")
    p.add_argument("--unseen-engines", default="festival,flite")
    p.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "real" / "speech")
    p.add_argument("--front-ends", "--norms", dest="front_ends", nargs="+", choices=FRONT_ENDS,
                   default=["fixed", "window_mean", "window_mean_std"])
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    p.add_argument("--runs", type=Path, default=ROOT / "runs")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "front_end_norm")
    args = p.parse_args(argv)

    import torch

    from emodiffusion.checkpoint import read_sidecar
    from emodiffusion.data.corpus import Corpus
    from emodiffusion.data.synth.engines import parse_engines
    from emodiffusion.evaluate import BaselinePredictor
    from emodiffusion.models.baselines.registry import load_baseline
    from emodiffusion.phone_alignment import AlignmentCache
    from emodiffusion.timing import default_overlap
    from jaw_loudness_gain import capture  # benchmarks/, the script's own folder

    torch.set_num_threads(1)
    t0, load_before = time.time(), os.getloadavg()
    real = L.aligned_clips(args.data, ROOT / "benchmarks" / "results" / "real_speech_alignments")
    unseen, _ = corpus_clips(Corpus(args.unseen), ["train", "val", "test"], parse_engines(args.unseen_engines))
    unseen, left_out = align_all(unseen, AlignmentCache(args.unseen / "alignments", L.EXTRA_PRONUNCIATIONS))
    take_audio, take_truth = capture()
    rows = {}
    for norm in args.front_ends:
        for seed in args.seeds:
            stem = train(args.runs / f"reg-{norm}-s{seed}", args.corpus, norm, seed)
            window = int(read_sidecar(stem)["extra"]["run_config"]["data"]["max_frames"])
            model = BaselinePredictor(load_baseline(stem), name="faceformer", window=window, overlap=default_overlap(window))
            res = L.run_benchmark(model, real, conditions=("clean", "snr10"))
            seqs = [np.asarray(model.predict(c.audio, c.frames, seed=0), np.float64) for c in unseen]
            rows[f"{norm}-s{seed}"] = {"norm": norm, "seed": seed, "real": res, "unseen": L.score(seqs, unseen),
                                       "capture_jaw": capture_jaw(model, take_audio, take_truth)}
            print(f"{norm} seed {seed}: real {lag0(res['clean'])}, unseen {lag0(rows[f'{norm}-s{seed}']['unseen'])}",
                  file=sys.stderr)
    load_after = os.getloadavg()
    command = "python benchmarks/front_end_norm.py " + shlex.join(argv if argv is not None else sys.argv[1:])
    meta = {"command": command, "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
                       "1 torch thread", "load_average_1min": {"before": load_before[0], "after": load_after[0]},
            "real_clips": len(real), "unseen_clips": len(unseen), "unseen_left_out": left_out,
            "wall_seconds": time.time() - t0}
    fmt = lambda xs: " / ".join(f"{x:.3f}" for x in xs)  # noqa: E731
    lines = ["# Audio front ends: the mouth on voices the training never had", "",
             f"Made by `{command}` on {meta['date']} ({meta['machine']}; 1-minute load average {load_before[0]:.1f} "
             f"before, {load_after[0]:.1f} after). FaceFormer-style regression, 600 steps on `{args.corpus}` "
             f"(eSpeak only). Lag-0 AUC open vs closure+silence / open vs bilabial / rounded vs spread. Real: "
             f"{len(real)} clips of the real-speech benchmark; unseen voices: {len(unseen)} English clips of "
             f"{args.unseen_engines} in `{args.unseen}`. Capture r: jawOpen against the real Live Link Face take's "
             "(no pocketsphinx), lag 0 (best lag in -3..3).", "",
             "| front end | seed | real, clean | real, 10 dB SNR | unseen voices | capture r |", "|---|---|---|---|---|---|"]
    cap = lambda c: f"{c['lag0']:.3f} ({c['best']:.3f} @ {c['best_lag']:+d})"  # noqa: E731
    for norm in args.front_ends:
        rs = [r for r in rows.values() if r["norm"] == norm]
        for r in rs:
            lines.append(f"| {norm} | {r['seed']} | {fmt(lag0(r['real']['clean']))} | {fmt(lag0(r['real']['snr10']))} | "
                         f"{fmt(lag0(r['unseen']))} | {cap(r['capture_jaw'])} |")
        if len(rs) > 1:
            mean = lambda key, cond=None: np.mean([lag0(r[key][cond] if cond else r[key]) for r in rs], axis=0)  # noqa: E731
            lines.append(f"| {norm} | mean | {fmt(mean('real', 'clean'))} | {fmt(mean('real', 'snr10'))} | "
                         f"{fmt(mean('unseen'))} | {np.mean([r['capture_jaw']['lag0'] for r in rs]):.3f} |")
    fileio.write_result_files(args.out, {"meta": meta, "rows": rows}, "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
