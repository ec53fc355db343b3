"""Where the shipped mouth loses on real speech: the phone-driven target, its VAE round trip, the model.

    .venv/bin/python benchmarks/lipsync_limits.py [--data ../shared/data/real/speech]
        [--checkpoint emodiffusion/weights/default] [--out benchmarks/results/lipsync_limits]

On the real-speech benchmark's clips and frames (emodiffusion.lipsync), three rows separate the
causes:
- **performer target**: the synthetic corpus's own performer (emodiffusion.data.synth.performer)
  driven by the clip's forced-aligned phones (ARPAbet mapped to its IPA viseme table) and its real
  audio, neutral emotion: the face the training data would have paired with this speech. Its
  AUCs are what imitating the corpus perfectly can score.
- **VAE round trip**: that target encoded and decoded by the checkpoint's VAE (mean latent, the
  pipeline's windows and crossfade, clipped to 0..1; eval_checkpoint.vae_round_trip, which gives a
  mouth decoder that reads the audio the clip's audio): what the latent space keeps of it.
- **model from audio**: the checkpoint at temperature 0, with and without its silence gate.
Also the mouth FBE of each row against the performer target (as the synthetic test split's FBE).
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emodiffusion import fileio, metrics  # noqa: E402
from emodiffusion import lipsync as L  # noqa: E402
from eval_checkpoint import vae_round_trip  # noqa: E402  (benchmarks/, the script's own folder)

# ARPAbet (pocketsphinx) -> the IPA characters the performer's viseme table reads
ARPABET_IPA = {
    "AA": "ɑ", "AE": "æ", "AH": "ʌ", "AO": "ɔ", "AW": "aʊ", "AY": "aɪ", "EH": "ɛ", "ER": "ɚ", "EY": "eɪ",
    "IH": "ɪ", "IY": "i", "OW": "oʊ", "OY": "ɔɪ", "UH": "ʊ", "UW": "u", "B": "b", "CH": "tʃ", "D": "d",
    "DH": "ð", "F": "f", "G": "g", "HH": "h", "JH": "dʒ", "K": "k", "L": "l", "M": "m", "N": "n", "NG": "ŋ",
    "P": "p", "R": "ɹ", "S": "s", "SH": "ʃ", "T": "t", "TH": "θ", "V": "v", "W": "w", "Y": "j", "Z": "z",
    "ZH": "ʒ", "SIL": "",
}


def performer_target(clip: L.RealClip, seed: int) -> np.ndarray:
    from emodiffusion.data.corpus import frames_for_duration
    from emodiffusion.data.synth.performer import EmotionSegment, perform

    phones = []
    for p in clip.alignment.phones:
        if p.label not in ARPABET_IPA:
            raise ValueError(f"{clip.name}: phone {p.label!r} has no entry in ARPABET_IPA")
        phones.append((ARPABET_IPA[p.label], p.start, p.end))
    n = clip.frames
    m = frames_for_duration(len(clip.audio) / 16000)  # the performer's own frame count
    y = perform(phones, clip.audio, [EmotionSegment(0, m, "neutral", 0.0)], np.random.default_rng(seed))
    if y.shape[0] < n:
        y = np.concatenate([y, np.repeat(y[-1:], n - y.shape[0], axis=0)])
    return y[:n]


class Recording:
    """The pipeline's predictions, keeping the first len(clips) of them (run_benchmark's clean pass)."""

    def __init__(self, pipe, name, keep):
        self.pipe, self.name, self.keep, self.kept = pipe, name, keep, []

    def predict(self, audio, frames, *, record=None, seed=0):
        y = self.pipe.predict(audio, frames, seed=seed)
        if len(self.kept) < self.keep:
            self.kept.append(y)
        return y


class Fixed:
    """Returns precomputed faces in clip order (for rows that do not listen to the audio)."""

    def __init__(self, name, faces):
        self.name, self.faces, self.i = name, faces, 0

    def predict(self, audio, frames, *, record=None, seed=0):
        y = self.faces[self.i % len(self.faces)]
        self.i += 1
        return y


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "real" / "speech")
    p.add_argument("--checkpoint", type=Path, default=ROOT / "emodiffusion" / "weights" / "default")
    p.add_argument("--cache", type=Path, default=ROOT / "benchmarks" / "results" / "real_speech_alignments")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "lipsync_limits")
    p.add_argument("--conditions", nargs="*", default=["clean"], help="for the model rows (the main table has all)")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    from emodiffusion.phone_alignment import AlignmentCache
    from emodiffusion.pipeline import EmoDiffusionPipeline

    torch.set_num_threads(args.threads)
    t0, load0 = time.time(), os.getloadavg()[0]
    clips = L.prepare(L.real_speech_clips(args.data), AlignmentCache(args.cache, L.EXTRA_PRONUNCIATIONS))
    pipe = EmoDiffusionPipeline.from_pretrained(args.checkpoint)
    targets = [performer_target(c, i) for i, c in enumerate(clips)]
    recon = [vae_round_trip(pipe, t, c.audio, clamp=True) for t, c in zip(targets, clips)]
    mouth = list(pipe.model.vae.regions.mouth)
    rows = {"performer target (phones + audio, neutral)": L.run_benchmark(Fixed("target", targets), clips,
                                                                          conditions=["clean"]),
            "VAE round trip of the target": L.run_benchmark(Fixed("vae", recon), clips, conditions=["clean"])}
    fbe = {"VAE round trip of the target": metrics.fbe(recon, targets, mouth)}
    for temp, gate in ((0.0, True), (0.0, False)):  # temperature 1 is in the main table
        pipe.settings.temperature, pipe.settings.silence_gate = temp, gate
        label = f"model from audio, temperature {temp:g}" + ("" if gate else ", silence gate off")
        rec = Recording(pipe, label, len(clips))
        rows[label] = L.run_benchmark(rec, clips, conditions=["clean", *[c for c in args.conditions if c != "clean"]])
        fbe[label] = metrics.fbe(rec.kept, targets, mouth)
    table = L.format_markdown(list(rows.items()))
    fbe_lines = ["| row | mouth FBE against the performer target (clean audio) |", "|---|---|"]
    fbe_lines += [f"| {k} | {v:.3f} |" for k, v in fbe.items()]
    command = "python benchmarks/lipsync_limits.py " + shlex.join(argv if argv is not None else sys.argv[1:])
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, {args.threads} thread(s)"
    head = (f"# Where the mouth loses on real speech\n\nMade by `{command}` ({machine}; 1-minute load average "
            f"{load0:.1f} before, {os.getloadavg()[0]:.1f} after; {(time.time() - t0) / 60:.1f} min). "
            f"{len(clips)} clips, frames pooled; AUC cells `lag 0 (best @ lag)`; definitions in docs/metrics.md.\n\n")
    md = head + table + "\n" + "\n".join(fbe_lines) + "\n"
    fileio.write_json(args.out.with_suffix(".json"), {"command": command, "machine": machine, "rows": rows, "mouth_fbe": fbe},
                      overwrite=True)
    fileio.write_text(args.out.with_suffix(".md"), md, overwrite=True)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
