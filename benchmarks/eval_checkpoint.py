"""The shipped checkpoint's figures on a corpus's test split (the Model issue's closing note).

    .venv/bin/python benchmarks/eval_checkpoint.py --corpus SYNTH [--checkpoint DIR] [--seeds 3]
        [--temperatures 1,0] [--averages 8] [--emotion-given] [--out benchmarks/results/checkpoint_eval]

Reports (1) the VAE's reconstruction error per region (encode the ground truth window by window,
as the pipeline generates, decode the mean latents (with the window's audio where the mouth
decoder reads it), join the windows with the pipeline's
crossfade: mean absolute error and FBE-style L2 per region), and (2) the full pipeline's errors from
audio alone (mouth-region FBE, upper-face EBE and mean absolute error) next to the trivial
baseline, the per-emotion mean face (given the true label; also per emotion and intensity).
``--averages K`` adds the mean of K samples (the central animation, docs/metrics.md), and
``--emotion-given`` gives the pipeline each clip's true emotion and intensity. Writes JSON and Markdown.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np
import torch

from emodiffusion import fileio, metrics
from emodiffusion.blendshapes import DEFAULT_REGIONS
from emodiffusion.pipeline import DEFAULT_CHECKPOINT
from emodiffusion.data.corpus import Corpus
from emodiffusion.emotions import EMOTIONS
from emodiffusion.models.baselines.mean_face import MeanFaceBaseline
from emodiffusion.pipeline import EmoDiffusionPipeline
from emodiffusion.windows import join_windows, plan_windows
from fbe_floor import mean_faces


def region_errors(preds, gts) -> dict:
    up, mo = list(DEFAULT_REGIONS.upper), list(DEFAULT_REGIONS.mouth)
    mae = lambda idx: float(np.mean([np.abs(p[:, idx] - g[:, idx]).mean() for p, g in zip(preds, gts)]))
    return {
        "mouth_FBE": metrics.fbe(preds, gts, mo), "upper_FBE": metrics.fbe(preds, gts, up),
        "mouth_MAE": mae(mo), "upper_MAE": mae(up),
        "EBE": metrics.ebe(preds, gts), "EBE_upper": metrics.ebe(preds, gts, up),
        "FBE": metrics.fbe(preds, gts), "FDD": metrics.fdd(preds, gts)["abs"],
    }


@torch.no_grad()
def vae_round_trip(pipe, face: np.ndarray, audio: np.ndarray, *, clamp: bool = False) -> np.ndarray:
    """Encode each window of ``face`` [frames, 51] as the pipeline cuts it, decode the mean latent
    (a mouth decoder that reads the audio, mouth_decoder_audio, gets that window's audio embedding,
    as in generation; zeros past the end), optionally clipped to 0..1 per window, and join the
    windows with the pipeline's crossfade."""
    model = pipe.model.eval()
    vae = model.vae
    spf = int(round(model.audio_encoder.samples_per_frame))
    windows = plan_windows(face.shape[0], pipe.settings.window_frames, pipe.settings.overlap_frames)
    outs = []
    for w in windows:
        x = torch.from_numpy(face[w.start:w.stop].astype(np.float32))[None]
        mask = torch.ones(1, w.length, dtype=torch.bool)
        emb = None
        if vae.cfg.mouth_decoder_audio:
            seg = np.zeros(w.length * spf, np.float32)
            part = audio[w.start * spf:w.stop * spf]
            seg[:len(part)] = part
            emb, _ = model.audio_encoder(torch.from_numpy(seg)[None], None, w.length)
        y = vae.decode(vae.encode(x, mask), mask, emb)[0]
        outs.append((y.clamp(0.0, 1.0) if clamp else y).numpy())
    return join_windows(windows, outs, face.shape[0])


def vae_reconstruction(pipe, gts, audios) -> dict:
    """The VAE's errors on the ground truth, window by window (``vae_round_trip``)."""
    recs = [vae_round_trip(pipe, g, au) for g, au in zip(gts, audios)]
    return region_errors(recs, gts)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--corpus", type=Path, required=True)
    p.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT, help="a pipeline folder")
    p.add_argument("--run", type=Path, default=None, help="instead: a finished training run's out_dir")
    p.add_argument("--window", type=int, default=None, help="with --run: the training crop (frames), for runs that did not save it")
    p.add_argument("--split", default="test")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--steps", type=int, default=None)
    p.add_argument("--sampler", choices=("ddim", "dpmpp"), default=None,
                   help="default: the checkpoint's (the committed tables: --sampler ddim --steps 50)")
    p.add_argument("--limit", type=int, default=None)
    p.add_argument("--temperatures", default="1,0", help="starting-noise scales to report (1 = plain sampling)")
    p.add_argument("--averages", default="", help="also report the mean of K samples (temperature 1) for each K listed")
    p.add_argument("--emotion-given", action="store_true",
                   help="give the pipeline each clip's true emotion and intensity (an emotion-conditioned checkpoint)")
    p.add_argument("--emotion-read", action="store_true",
                   help="condition on what the pipeline's emotion reader hears (--emotion auto)")
    p.add_argument("--evaluator", action="store_true",
                   help="also train the independent emotion evaluator (seeded) on the train split's ground truth and "
                        "report its accuracy on the generated upper faces against the ground truth's")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/checkpoint_eval"))
    a = p.parse_args(argv)
    corpus = Corpus(a.corpus)
    recs = corpus.split(a.split)[: a.limit]
    gts = [corpus.load_blendshapes(r) for r in recs]
    audios = [corpus.load_audio(r) for r in recs]
    if a.run is not None:
        pipe = EmoDiffusionPipeline.from_run(a.run, window_frames=a.window)
    else:
        pipe = EmoDiffusionPipeline.from_pretrained(a.checkpoint)
    t0 = time.perf_counter()
    vae = vae_reconstruction(pipe, gts, audios)
    pipelines = {}
    settings = [(f"temperature {float(x):g}", float(x), 1) for x in a.temperatures.split(",") if x]
    settings += [(f"mean of {int(k)} samples", 1.0, int(k)) for k in a.averages.split(",") if k]
    given = [{"emotion": r.emotion, "intensity": r.intensity} for r in recs] if a.emotion_given else [{}] * len(recs)
    if a.emotion_given and a.emotion_read:
        p.error("--emotion-given and --emotion-read exclude each other")
    if a.emotion_given:
        settings = [(label + ", emotion given", temp, average) for label, temp, average in settings]
    if a.emotion_read:
        given = [{"emotion": "auto"}] * len(recs)
        settings = [(label + ", emotion read", temp, average) for label, temp, average in settings]
    evaluator = None
    if a.evaluator:
        from emodiffusion.models.evaluator import train_evaluator

        evaluator = train_evaluator(corpus)
        labelled = [i for i, r in enumerate(recs) if r.emotion is not None]
        read_acc = lambda seqs: float(np.mean([evaluator.classify(seqs[i]) == EMOTIONS.index(recs[i].emotion)
                                               for i in labelled]))
    for label, temp, average in settings:
        per_seed = []
        for seed in range(a.seeds if temp > 0 else 1):  # temperature 0 does not depend on the seed
            preds = [pipe.predict(au, g.shape[0], seed=seed, steps=a.steps, temperature=temp, average=average,
                                  sampler=a.sampler, **kw)
                     for au, g, kw in zip(audios, gts, given)]
            per_seed.append(region_errors(preds, gts))
            if evaluator is not None:
                per_seed[-1]["evaluator_acc"] = read_acc(preds)
        pipelines[label] = {k: metrics.mean_interval([s[k] for s in per_seed]) for k in per_seed[0]}
    base = MeanFaceBaseline.fit(corpus)
    floor = region_errors([base.predict(au, g.shape[0], record=r) for au, g, r in zip(audios, gts, recs)], gts)
    cells = mean_faces(corpus, lambda r: (r.emotion, r.intensity))
    floor_cells = region_errors([np.repeat(cells.get((r.emotion, r.intensity), base.overall)[None], g.shape[0], 0)
                                 for g, r in zip(gts, recs)], gts)
    result = {"corpus": str(a.corpus), "corpus_name": corpus.meta.get("name"), "split": a.split, "clips": len(recs),
              "checkpoint": str(a.run or a.checkpoint), "seeds": a.seeds, "steps": a.steps or pipe.settings.steps,
              "sampler": a.sampler or pipe.settings.sampler,
              "vae_reconstruction": vae, "pipeline": pipelines, "mean_face": floor, "mean_face_per_intensity": floor_cells,
              "machine": f"{platform.machine()}, {torch.get_num_threads()} threads", "seconds": time.perf_counter() - t0}
    keys = ["mouth_FBE", "mouth_MAE", "upper_FBE", "upper_MAE", "EBE", "EBE_upper", "FBE", "FDD"]
    if evaluator is not None:
        result["evaluator_acc_ground_truth"] = read_acc(gts)
        keys.append("evaluator_acc")
        for row in (vae, floor, floor_cells):
            row.setdefault("evaluator_acc", float("nan"))
    lines = [f"# Checkpoint on {a.corpus} ({a.split}, {len(recs)} clips)", "",
             "| | " + " | ".join(keys) + " |", "|---|" + "---|" * len(keys),
             "| VAE reconstruction | " + " | ".join(f"{vae[k]:.4f}" for k in keys) + " |",
             *[f"| pipeline from audio, {t} ({pl['FBE']['n']} seed(s), mean ± 95%) | "
               + " | ".join(f"{pl[k]['mean']:.4f}" + (f" ± {pl[k]['ci95']:.4f}" if pl[k]['n'] > 1 else "") for k in keys) + " |"
               for t, pl in pipelines.items()],
             "| per-emotion mean face (true label) | " + " | ".join(f"{floor[k]:.4f}" for k in keys) + " |",
             "| per-emotion-and-intensity mean face (true labels) | " + " | ".join(f"{floor_cells[k]:.4f}" for k in keys) + " |",
             "",
             f"{result['machine']}; {result['seconds']:.0f} s."]
    if evaluator is not None:
        lines.insert(-1, f"Evaluator accuracy on the ground truth: {result['evaluator_acc_ground_truth']:.3f}.\n")
    fileio.write_result_files(a.out, result, "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
