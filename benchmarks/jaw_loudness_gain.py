"""Would scaling the jaw by the voice's loudness help? Real-speech AUCs against a real capture.

    .venv/bin/python benchmarks/jaw_loudness_gain.py [--powers 0,0.25,0.5] [--seeds 3]

The shipped mouth separates open vowels from closures a little worse than the loudness envelope
does (docs/results.md, "Real speech: lip sync"). A post-process that multiplies jawOpen by
(frame loudness / the take's loudest frame) ** p lifts those AUCs; this script asks whether it
makes the jaw more like a real one. For each power p: the lag-0 jaw AUCs of the real-speech
benchmark (33 clips, clean and reverberant, temperature 1, seed 0), and, against the one real
capture with its audio (../shared/data/real/livelinkface-speech, Live Link Face, 20 s), the
correlation and mean squared error of the generated jawOpen with the captured one (mean over
``--seeds``), and the synthetic test split's mouth FBE at temperature 0 (``--corpus``).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emodiffusion import fileio, lipsync, metrics  # noqa: E402
from emodiffusion.blendshapes import DEFAULT_REGIONS  # noqa: E402
from emodiffusion.pipeline import DEFAULT_CHECKPOINT, EmoDiffusionPipeline  # noqa: E402

SHARED = ROOT.parent / "shared" / "data" / "real"
J = lipsync.JAW_OPEN


def relative_loudness(audio: np.ndarray, frames: int) -> np.ndarray:
    """Each frame's loudness over the take's loudest frame's (lipsync.frame_loudness)."""
    loud = lipsync.frame_loudness(audio, frames)
    return loud / max(float(loud.max()), 1e-9)


def gained(values: np.ndarray, rel: np.ndarray, p: float) -> np.ndarray:
    """``values`` with jawOpen multiplied by ``rel ** p`` (``rel``: relative_loudness)."""
    out = np.array(values, np.float64)
    out[:, J] *= rel ** p
    return out


def capture():
    """(audio, blendshapes at 25 fps) of the Live Link Face take, imported as the project imports it."""
    from emodiffusion.data.corpus import Corpus
    from emodiffusion.data.importers import ImportOptions, import_captures

    with tempfile.TemporaryDirectory() as tmp:
        import_captures("livelinkface", [SHARED / "livelinkface-speech"], Path(tmp) / "llf",
                        ImportOptions(split="test", language="en"), force=True, echo=lambda *a: None)
        corpus = Corpus(Path(tmp) / "llf")
        rec = corpus.split("test")[0]
        return corpus.load_audio(rec), corpus.load_blendshapes(rec)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    ap.add_argument("--powers", default="0,0.25,0.5")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--corpus", type=Path, default=None, help="a synthetic corpus for the mouth FBE")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "jaw_loudness_gain.md")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    try:
        powers = [float(x) for x in a.powers.split(",")]
    except ValueError:
        ap.error(f"--powers: expected comma-separated numbers, got {a.powers!r}")
    pipe = EmoDiffusionPipeline.from_pretrained(a.checkpoint)
    clips = lipsync.aligned_clips(SHARED / "speech", ROOT / "benchmarks" / "results" / "real_speech_alignments")
    rows = {p: {} for p in powers}
    for cond in ("clean", "reverb"):
        audios = [lipsync.CONDITIONS[cond](c.audio, 1000 + i) for i, c in enumerate(clips)]
        raw = [pipe.predict(x, c.frames, seed=0) for x, c in zip(audios, clips)]
        rels = [relative_loudness(x, c.frames) for x, c in zip(audios, clips)]
        for p in powers:
            r = lipsync.score([gained(y, rel, p) for y, rel in zip(raw, rels)], clips)
            rows[p][cond] = [r[k.name]["lag0"] for k in lipsync.CONTRASTS[:2]]
    audio, truth = capture()
    takes = [pipe.predict(audio, len(truth), seed=s) for s in range(a.seeds)]
    rel = relative_loudness(audio, len(truth))
    for p in powers:
        jaws = [gained(y, rel, p)[:, J] for y in takes]
        rows[p]["r"] = float(np.mean([np.corrcoef(j, truth[:, J])[0, 1] for j in jaws]))
        rows[p]["mse"] = float(np.mean([np.mean((j - truth[:, J]) ** 2) for j in jaws]))
    if a.corpus is not None:
        from emodiffusion.data.corpus import Corpus

        corpus = Corpus(a.corpus)
        recs = corpus.split("test")
        gts = [corpus.load_blendshapes(r) for r in recs]
        auds = [corpus.load_audio(r) for r in recs]
        pipe.settings.temperature = 0.0
        preds = [pipe.predict(x, len(g), seed=0) for x, g in zip(auds, gts)]
        rels = [relative_loudness(x, len(g)) for x, g in zip(auds, gts)]
        for p in powers:
            rows[p]["fbe"] = metrics.fbe([gained(y, rel, p) for y, rel in zip(preds, rels)], gts,
                                         list(DEFAULT_REGIONS.mouth))
    lines = [f"`python benchmarks/jaw_loudness_gain.py {' '.join(argv if argv is not None else sys.argv[1:])}`: "
             f"{platform.machine()}, {os.cpu_count()} cores, one torch thread, load average {os.getloadavg()[0]:.1f} "
             f"at the end; the shipped sampler ({pipe.settings.sampler} {pipe.settings.steps}).", "",
             "| jawOpen x (loudness / peak) ^ p | real speech, clean: open vs closure+silence / open vs bilabial | "
             "reverberant | jaw r with the Live Link Face capture | jaw MSE against it | synthetic mouth FBE, T0 |",
             "|---|---|---|---|---|---|"]
    for p in powers:
        r = rows[p]
        fbe = f"{r['fbe']:.4f}" if "fbe" in r else ""
        lines.append(f"| p = {p:g} | {r['clean'][0]:.3f} / {r['clean'][1]:.3f} | {r['reverb'][0]:.3f} / "
                     f"{r['reverb'][1]:.3f} | {r['r']:.3f} | {r['mse']:.5f} | {fbe} |")
    fileio.write_text(a.out, "\n".join(lines) + "\n", overwrite=True)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
