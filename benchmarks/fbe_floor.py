"""What FBE can a perfect model reach on the synthetic test split? The performer answers it.

    .venv/bin/python benchmarks/fbe_floor.py --corpus SYNTH [--limit 200] [--draws 8]
        [--out benchmarks/results/fbe_floor]

The synthetic ground truth is a sample: the performer adds blinks, gaze shifts and drifts that
the audio does not determine (docs/performer.md). This re-renders each test clip from its spec
(the corpus records the generator's seed and size, so the plan is the same; clips are rendered
in the generator's blocks, each in a fresh process, since eSpeak's output depends on what the
process spoke before; the re-rendered face must equal the stored one, or this stops) and performs it again
with ``--draws`` other random seeds, holding the audio, phonemes and emotion schedule fixed:

- "ideal sampler": one other draw, i.e. a model that samples p(face | audio) exactly. Its FBE
  is what a perfect generator scores at temperature 1.
- "ideal deterministic": the mean of the draws, i.e. E[face | audio]; the lowest FBE any single
  animation can expect (up to the draws' count).
- the per-emotion mean face (given the true label), and per emotion and intensity.

Printed as Markdown and written to OUT.{json,md}.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np

from emodiffusion import fileio, metrics
from emodiffusion.blendshapes import DEFAULT_REGIONS
from emodiffusion.data.corpus import Corpus
from emodiffusion.data.synth.clip import render_clip
from emodiffusion.data.synth.generate import BLOCK, GENERATOR, SynthConfig, _context, plan_corpus
from emodiffusion.data.synth.performer import perform


def corpus_plan(corpus: Corpus):
    gen = corpus.meta.get("generator") or {}
    if gen.get("name") != GENERATOR:
        raise SystemExit(f"{corpus.root}: not a synthetic corpus (corpus.json has no {GENERATOR} generator block)")
    cfg = SynthConfig(clips=int(gen["clips"]), seed=int(gen["seed"]), languages=tuple(gen["languages"]),
                      duration=float(gen["duration"]))
    return plan_corpus(cfg)


def perform_block(args) -> dict:
    """In a fresh process: render the block's clips in order; for the wanted ones, return the
    face and ``draws`` more performances of the same speech."""
    specs, wanted, draws = args
    out = {}
    for spec in specs:
        clip = render_clip(spec)
        if spec.clip_id in wanted:
            out[spec.clip_id] = (clip.blendshapes, [
                perform(clip.phones, clip.audio, clip.schedule, np.random.default_rng([spec.seed, 2 + k]))
                for k in range(draws)])
    return out


def performances(corpus: Corpus, ids: list[str], draws: int, workers: int = 2) -> dict:
    plan = corpus_plan(corpus)
    index = {s.clip_id: i for i, s in enumerate(plan)}
    wanted = set(ids)
    jobs = []
    for start in sorted({index[i] // BLOCK * BLOCK for i in ids}):
        block = plan[start:start + BLOCK]
        last = max(k for k, s in enumerate(block) if s.clip_id in wanted)
        jobs.append((block[:last + 1], wanted, draws))
    out: dict = {}
    with _context().Pool(processes=max(1, min(workers, len(jobs))), maxtasksperchild=1) as pool:
        for part in pool.imap(perform_block, jobs, chunksize=1):
            out.update(part)
    return out


def mean_faces(corpus: Corpus, key) -> dict:
    sums: dict = {}
    for r in corpus.split("train"):
        b = corpus.load_blendshapes(r).astype(np.float64)
        s, n = sums.get(key(r), (0.0, 0))
        sums[key(r)] = (s + b.sum(0), n + b.shape[0])
    return {k: (s / n).astype(np.float32) for k, (s, n) in sums.items()}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--corpus", type=Path, required=True)
    p.add_argument("--split", default="test")
    p.add_argument("--limit", type=int, default=None)
    p.add_argument("--draws", type=int, default=8)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/fbe_floor"))
    a = p.parse_args(argv)
    if a.draws < 2:
        p.error("--draws must be at least 2 (one is the sampler, the mean needs more)")
    t0 = time.time()
    corpus = Corpus(a.corpus)
    recs = corpus.split(a.split)[: a.limit]
    rendered = performances(corpus, [r.id for r in recs], a.draws, a.workers)
    gts, sampled, central = [], [], []
    for rec in recs:
        face, draws = rendered[rec.id]
        stored = corpus.load_blendshapes(rec)
        if face.shape != stored.shape or np.abs(face - stored).max() > 1e-4:
            raise SystemExit(f"{rec.id}: re-rendering its spec does not reproduce the stored blendshapes "
                             "(another generator version or eSpeak build?)")
        gts.append(stored)
        sampled.append(draws[0])
        central.append(np.mean(draws, axis=0))
    by_emotion = mean_faces(corpus, lambda r: r.emotion)
    by_cell = mean_faces(corpus, lambda r: (r.emotion, r.intensity))
    rows = {
        "per-emotion mean face (true label)": [np.repeat(by_emotion[r.emotion][None], g.shape[0], 0)
                                               for r, g in zip(recs, gts)],
        "per-emotion-and-intensity mean face (true labels)": [np.repeat(by_cell[(r.emotion, r.intensity)][None], g.shape[0], 0)
                                                              for r, g in zip(recs, gts)],
        "ideal sampler (another performance of the same audio)": sampled,
        f"ideal deterministic (mean of {a.draws} performances)": central,
    }
    up, mo = list(DEFAULT_REGIONS.upper), list(DEFAULT_REGIONS.mouth)
    results = {name: {"mouth_FBE": metrics.fbe(v, gts, mo), "upper_FBE": metrics.fbe(v, gts, up),
                      "FBE": metrics.fbe(v, gts), "EBE": metrics.ebe(v, gts)} for name, v in rows.items()}
    wall = time.time() - t0
    lines = [f"# FBE floor on {a.corpus.name} ({a.split}, {len(recs)} clips)", "",
             "| predictor | mouth FBE | upper FBE | FBE | EBE |", "|---|---|---|---|---|"]
    lines += [f"| {n} | {r['mouth_FBE']:.4f} | {r['upper_FBE']:.4f} | {r['FBE']:.4f} | {r['EBE']:.4f} |"
              for n, r in results.items()]
    lines += ["", f"{platform.machine()}, {wall:.0f} s; `benchmarks/fbe_floor.py --corpus {a.corpus.name} "
              f"--draws {a.draws}" + (f" --limit {a.limit}" if a.limit else "") + "`"]
    print("\n".join(lines))
    fileio.write_json(a.out.with_suffix(".json"), {"corpus": str(a.corpus), "clips": len(recs), "draws": a.draws,
                                                   "results": results, "wall_s": wall}, overwrite=True)
    fileio.write_text(a.out.with_suffix(".md"), "\n".join(lines) + "\n", overwrite=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
