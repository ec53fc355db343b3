"""One model's figures for docs/results.md: the synthetic test split and the real recordings.

Used by benchmarks/reproduce_results.py (task ``eval-<model>``). A model is an EmoDiffusion
variant (a finished run folder), a baseline (a saved baseline model), the per-emotion mean face,
or ``ground-truth`` (the captured curves themselves: the reference row of the lip-sync measures).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from emodiffusion import metrics as M
from emodiffusion.timing import default_overlap
from emodiffusion.timing import SAMPLE_RATE, SAMPLES_PER_FRAME



class GroundTruth:
    """Returns the clip's own curves: FBE 0 by construction, the truth's lip-sync figures."""

    name = "ground truth"

    def __init__(self, corpus):
        self.corpus = corpus

    def predict(self, audio, frames, *, record=None, seed=0):
        return self.corpus.load_blendshapes(record)[:frames]


def build_predictor(plan, model: str, corpus):
    """The predictor (emodiffusion.evaluate's protocol) and whether it samples."""
    ev = plan.preset["eval"]
    if model == "mean-face":
        from emodiffusion.models.baselines.mean_face import MeanFaceBaseline

        base = MeanFaceBaseline.fit(corpus)
        base.name = "mean face"
        return base, False
    if model == "ground-truth":
        return GroundTruth(corpus), False
    if model in plan.preset["variants"]:
        from emodiffusion.pipeline import EmoDiffusionPipeline

        run = plan.runs[model]
        window = run["data"]["max_frames"]
        pipe = EmoDiffusionPipeline.from_run(run["train"]["out_dir"], window_frames=window,
                                             overlap_frames=default_overlap(window), steps=int(ev.get("steps", 50)),
                                             temperature=float(ev.get("temperature", 1.0)))
        pipe.name = model
        return pipe, True
    if model in plan.preset["baselines"]:
        from emodiffusion.evaluate import BaselinePredictor
        from emodiffusion.models.baselines.registry import load_baseline
        from emodiffusion.train.baselines import baseline_dir
        from emodiffusion.models.config import from_dict
        from emodiffusion.train.config import RunConfig

        run = from_dict(RunConfig, plan.runs[f"baseline-{model}"], model)
        window = run.data.max_frames
        net = load_baseline(baseline_dir(run, model) / "model")
        stochastic = bool(plan.preset["baselines"][model].get("stochastic", False))
        return BaselinePredictor(net, name=model, steps=int(ev.get("steps", 50)) if stochastic else None,
                                 window=window, overlap=default_overlap(window)), stochastic
    raise ValueError(f"unknown model {model!r}")


def speech_files(root: Path) -> list[Path]:
    from benchmarks.reproduce_results import NOT_SPEECH

    return sorted(p for p in root.rglob("*") if p.suffix.lower() in (".wav", ".flac") and p.name not in NOT_SPEECH)


def evaluate_model(plan, model: str) -> dict:
    from emodiffusion.audio.loading import load_audio
    from emodiffusion.data.corpus import Corpus
    from emodiffusion.evaluate import evaluate
    from emodiffusion.models.evaluator import EmotionEvaluator

    ev = plan.preset["eval"]
    corpus = Corpus(plan.corpus)
    predictor, stochastic = build_predictor(plan, model, corpus)
    seeds = list(range(int(ev.get("seeds", 3)) if stochastic else 1))
    judge = EmotionEvaluator.load(plan.work / "evaluator") if model != "ground-truth" else None
    t0 = time.perf_counter()
    out = {"model": model, "stochastic": stochastic, "seeds": seeds,
           "synthetic": evaluate(predictor, corpus, ev.get("split", "test"), seeds=seeds, emotion_classifier=judge,
                                 limit=ev.get("clips"))}
    real_dir = plan.work / "real" / "livelinkface-speech"
    if (real_dir / "corpus.json").exists():
        real = Corpus(real_dir)
        if model == "ground-truth":
            predictor = GroundTruth(real)
        out["real_capture"] = evaluate(predictor, real, "test", seeds=seeds)
    from benchmarks.reproduce_results import REAL_SPEECH

    if REAL_SPEECH.exists():
        rows = []
        files = speech_files(REAL_SPEECH)[: plan.preset.get("real_speech_files")]  # None: all
        for path in files if model != "ground-truth" else []:
            audio = load_audio(path, SAMPLE_RATE)
            frames = int(len(audio) // SAMPLES_PER_FRAME)
            for seed in seeds[: plan.preset["eval"].get("real_speech_seeds")]:
                pred = predictor.predict(audio, frames, seed=seed)
                rows.append({"file": str(path.relative_to(REAL_SPEECH)), "seed": seed, **M.lip_sync(pred, audio)})
        if rows:
            closed = [r["silence_closed"] for r in rows if np.isfinite(r["silence_closed"])]
            out["real_speech"] = {"files": len({r["file"] for r in rows}), "rows": rows,
                                  "env_corr": float(np.mean([r["env_corr"] for r in rows])),
                                  "silence_closed": float(np.mean(closed)) if closed else float("nan"),
                                  "best_lag": float(np.median([r["best_lag"] for r in rows]))}
    out["seconds"] = time.perf_counter() - t0
    return out
