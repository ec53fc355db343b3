"""Run a predictor over a corpus split and tabulate the metrics (``emodiffusion evaluate``).

A predictor is anything with ``predict(audio, frames, *, record, seed) -> [frames, 51]``: the
EmoDiffusion pipeline, each baseline, the mean face. Stochastic predictors are run once per seed;
the table gives the mean and a Student-t 95% half-width over seeds (emotion accuracy, a proportion:
the Wilson 95% interval over every clip of every seed, in brackets).
"""

from __future__ import annotations

import time
from typing import Protocol, Sequence

import numpy as np
import torch
from torch import nn

from emodiffusion import metrics as M
from emodiffusion.blendshapes import MODEL_51
from emodiffusion.data.corpus import ClipRecord, Corpus
from emodiffusion.windows import join_windows, plan_windows
from emodiffusion.timing import default_overlap, samples_per_frame


class Predictor(Protocol):
    name: str

    def predict(self, audio: np.ndarray, frames: int, *, record: ClipRecord | None = None,
                seed: int = 0) -> np.ndarray: ...


class BaselinePredictor:
    """``predict(audio, frames, *, record, seed) -> [frames, 51]`` (emodiffusion.evaluate's protocol).

    The whole clip goes through the model in one pass unless ``window`` is set; then long audio is
    cut into overlapping windows joined by the pipeline's crossfade (the models have no
    length cap, but an autoregressive roll-out costs O(T^2) per frame).
    """

    def __init__(self, model: nn.Module, *, name: str | None = None, steps: int | None = None,
                 window: int | None = None, overlap: int | None = None, device: str | torch.device = "cpu"):
        if window is not None:
            overlap = default_overlap(window) if overlap is None else overlap
            plan_windows(window, window, overlap)  # validates window / overlap now, not mid-evaluation
        self.model = model.to(device).eval()
        self.name = name or model.kind
        self.steps, self.window, self.overlap = steps, window, overlap
        self.device = torch.device(device)
        enc = model.audio_encoder
        spf = samples_per_frame(enc.sample_rate, enc.fps)
        if abs(spf - round(spf)) > 1e-9:
            raise ValueError(f"{enc.sample_rate} Hz is not a whole number of samples per frame at {enc.fps} fps")
        self.samples_per_frame = int(round(spf))

    def _run(self, audio: np.ndarray, frames: int, generator: torch.Generator, phones=None) -> np.ndarray:
        x = torch.from_numpy(np.ascontiguousarray(audio, dtype=np.float32))[None].to(self.device)
        kw = {} if phones is None else {"phones": torch.from_numpy(np.ascontiguousarray(phones))[None].to(self.device)}
        out, mask = self.model.generate(x, num_frames=frames, steps=self.steps, generator=generator, **kw)
        if int(mask.sum()) != frames:
            raise RuntimeError(f"{self.name}: the audio front end gave {int(mask.sum())} frames, expected {frames}")
        return out[0].float().cpu().numpy()

    def predict(self, audio: np.ndarray, frames: int, *, record=None, seed: int = 0) -> np.ndarray:
        audio = np.asarray(audio, dtype=np.float32)
        if audio.ndim != 1:
            raise ValueError(f"{self.name}: expected mono audio [samples] at 16 kHz, got shape {audio.shape}")
        if frames < 1:
            raise ValueError(f"{self.name}: nothing to animate ({frames} frames)")
        need = frames * self.samples_per_frame  # the corpus's audio may end up to a frame early
        audio = np.pad(audio, (0, max(0, need - audio.shape[0])))[:need]
        device = self.device if self.device.type == "cuda" else "cpu"
        generator = torch.Generator(device=device).manual_seed(int(seed))
        track = self.model.audio_encoder.clip_phones(audio, frames)  # a phone front end's, cut per window below
        if self.window is None:
            return self._run(audio, frames, generator, track)
        windows = plan_windows(frames, self.window, self.overlap)
        spf = self.samples_per_frame
        outputs = [self._run(audio[w.start * spf:w.stop * spf], w.length, generator,
                             None if track is None else track[w.start:w.stop]) for w in windows]
        result = join_windows(windows, outputs, frames)
        assert result.shape == (frames, len(MODEL_51))
        return result


# Metrics printed in the main table, with the paper's scaling.
TABLE_COLUMNS = [
    ("FBE", 1e-2, "FBE x1e-2"),
    ("FBE_mouth", 1e-2, "FBE mouth x1e-2"),
    ("EBE", 1e-2, "EBE x1e-2"),
    ("EBE_upper", 1e-2, "EBE upper x1e-2"),
    ("FDD", 1e-4, "FDD x1e-4"),
    ("env_corr", 1.0, "jaw-env corr"),
    ("silence_closed", 1.0, "closed in silence"),
    ("jitter", 1.0, "jitter"),
]


SPREAD_COLUMNS = ("diversity", "multimodality")  # MDM's one-to-many measures (``spread`` in the result)


def evaluate(predictor: Predictor, corpus: Corpus, split: str = "test", seeds: Sequence[int] = (0,),
             *, emotion_classifier=None, limit: int | None = None) -> dict:
    """Metrics of ``predictor`` on ``split``, per seed and summarised over seeds."""
    records = corpus.split(split)[:limit]
    if not records:
        raise ValueError(f"{corpus.root}: split {split!r} has no clips")
    gts = [corpus.load_blendshapes(r) for r in records]
    audios = [corpus.load_audio(r) for r in records]
    per_seed, features, tally = [], [], [0, 0]
    t0 = time.perf_counter()
    for seed in seeds:
        preds = [np.asarray(predictor.predict(a, g.shape[0], record=r, seed=seed), np.float32)
                 for a, g, r in zip(audios, gts, records)]
        row = M.evaluate_sequences(preds, gts)
        sync = [M.lip_sync(p, a) for p, a in zip(preds, audios)]
        row["env_corr"] = float(np.mean([s["env_corr"] for s in sync]))
        closed = [s["silence_closed"] for s in sync if np.isfinite(s["silence_closed"])]
        row["silence_closed"] = float(np.mean(closed)) if closed else float("nan")  # no silence at all
        if emotion_classifier is not None:
            hits, n = emotion_hits(emotion_classifier, preds, records)
            row["emotion_acc"] = hits / n if n else float("nan")
            tally = [tally[0] + hits, tally[1] + n]
        per_seed.append(row)
        features.append(np.stack([M.motion_features(p) for p in preds]))
    summary = {k: M.mean_interval([r[k] for r in per_seed]) for k in per_seed[0]}
    if "emotion_acc" in summary:   # a proportion: Wilson interval over every clip of every seed
        low, high = M.proportion_interval(*tally)
        summary["emotion_acc"].update(low=low, high=high, trials=tally[1])
    spread = one_to_many(features, [M.motion_features(g) for g in gts])
    return {
        "predictor": getattr(predictor, "name", type(predictor).__name__),
        "split": split, "clips": len(records), "seeds": list(seeds),
        "per_seed": per_seed, "summary": summary, "spread": spread,
        "seconds": time.perf_counter() - t0,
    }


def one_to_many(features: list[np.ndarray], gt_features: list[np.ndarray]) -> dict:
    """MDM's diversity (across clips, first seed) and multimodality (across seeds, per clip).

    ``features[s][i]`` describes seed s's prediction for clip i. Multimodality needs two seeds
    (NaN otherwise); the ground truth's diversity is the reference a model should approach.
    """
    out = {"diversity_gt": M.diversity(np.stack(gt_features)) if len(gt_features) > 1 else float("nan"),
           "diversity": M.diversity(features[0]) if len(features[0]) > 1 else float("nan"),
           "multimodality": float("nan")}
    if len(features) > 1:
        out["multimodality"] = M.multimodality([np.stack([f[i] for f in features]) for i in range(len(features[0]))])
    return out


def emotion_hits(classifier, preds: list[np.ndarray], records: list[ClipRecord]) -> tuple[int, int]:
    """(clips the evaluator classifies correctly, labelled clips) for the generated upper faces."""
    from emodiffusion.emotions import EMOTIONS

    hits, n = 0, 0
    for p, r in zip(preds, records):
        if r.emotion is None:
            continue
        hits += int(classifier.classify(p) == EMOTIONS.index(r.emotion))
        n += 1
    return hits, n


def format_markdown(results: list[dict]) -> str:
    """One row per predictor: mean +- 95% half-width where there are several seeds."""
    cols = [c for c in TABLE_COLUMNS if all(c[0] in r["summary"] for r in results)]
    if all("emotion_acc" in r["summary"] for r in results):
        cols.append(("emotion_acc", 1.0, "emotion acc"))
    spread = all("spread" in r for r in results)
    heads = [c[2] for c in cols] + (list(SPREAD_COLUMNS) if spread else [])
    head = "| method | seeds | " + " | ".join(heads) + " |"
    sep = "|---|---|" + "---|" * len(heads)
    lines = [head, sep]
    for r in results:
        cells = []
        for key, scale, _ in cols:
            s = r["summary"][key]
            m = s["mean"] / scale
            ci = s["ci95"] / scale if s["n"] > 1 and np.isfinite(s["ci95"]) else None
            if "low" in s and np.isfinite(s["low"]):   # a proportion's interval, inside 0..1
                cells.append(f"{m:.3f} [{s['low']:.2f}, {s['high']:.2f}]")
                continue
            cells.append(f"{m:.3f}" + (f" ± {ci:.3f}" if ci is not None else ""))
        sp = r.get("spread", {})
        cells += [f"{sp[k]:.3f}" if np.isfinite(sp.get(k, float("nan"))) else "n/a" for k in SPREAD_COLUMNS] if spread else []
        lines.append(f"| {r['predictor']} | {len(r['seeds'])} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
