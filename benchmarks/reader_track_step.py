"""The emotion reader's track step: what reading costs and what it reads, at each step, in one command.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/reader_track_step.py --corpus /work/synth2000
        [--steps 0.01 0.02 0.03] [--seeds 0 1 2] [--rounds 15] [--cache /work/reader-cache]
        [--out benchmarks/results/reader_track_step]

For each track step (``ReaderConfig.track_hop_s``) and seed, the shipped reader's recipe
(``tools/train_emotion_reader.py --mode absolute --world-lj``, the project's pitch tracker) is
trained and measured as that tool measures it: clip accuracy on the synthetic test split's
held-out and seen voices and on the held-out WORLD LJ clips, and the six real emotional clips as
counts (top-1 of 5, arousal of 5). Then the time of one reading of 10 s of speech
(``emotion_reader.read_track``, what ``animate`` runs), by each step's first-seed reader, on the
speed table's test signal and on LJ001-0001 repeated to 10 s: the steps in interleaved rounds in
one process (benchmarks/interleaved.py), medians, and each step's ratio to the first step's. One
thread (the recipe's), so the times are not comparable with the speed table's two.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT / "tools"))

import train_emotion_reader as recipe  # noqa: E402  (tools/)
from animate_speed import test_signal  # noqa: E402
from interleaved import interleaved_times, speed_meta  # noqa: E402
from speed_table import real_speech  # noqa: E402

from emodiffusion import fileio  # noqa: E402
from emodiffusion.models.emotion_reader import read_track  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--corpus", required=True, help="the reader's training corpus (the shipped one: eSpeak, 2,000 clips)")
    p.add_argument("--steps", type=float, nargs="+", default=[0.01, 0.02, 0.03], help="track steps in seconds")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--rounds", type=int, default=15)
    p.add_argument("--cache", default="/tmp/emotion-reader-cache", help="the recipe's prosody-track cache")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "reader_track_step")
    a = p.parse_args(argv)
    rows, readers = [], {}
    for step in a.steps:
        for seed in a.seeds:
            r = recipe.run(recipe.parse_args(["--corpus", a.corpus, "--mode", "absolute", "--world-lj", "--track-hop",
                                              str(step), "--seed", str(seed), "--cache", a.cache]))
            readers.setdefault(step, r["model"])
            rows.append({"step": step, "seed": seed, **{k: r[k] for k in ("held_out", "seen", "world_lj", "real_top1",
                                                                          "real_arousal")},
                         "real": {k: v[1] for k, v in r["real"].items()}})
            print(f"step {step:g} s, seed {seed}: held-out {r['held_out']:.3f}, seen {r['seen']:.3f}, "
                  f"WORLD {r['world_lj']:.3f}, real {r['real_top1']}/5, arousal {r['real_arousal']}/5", flush=True)
    torch.set_num_threads(1)
    signal = test_signal(10.0)
    real = real_speech(len(signal))
    inputs = {"test signal": signal, **({} if real is None else {"real speech": real})}
    load_before = os.getloadavg()[0]
    timing = {}
    for what, audio in inputs.items():
        _, med = interleaved_times({s: (lambda s=s, audio=audio: read_track(readers[s], audio, 16000))
                                    for s in a.steps}, a.rounds)
        timing[what] = med
    meta = speed_meta(1, load_before, rounds=a.rounds, corpus=a.corpus)
    first = a.steps[0]
    table = ["| step | seed | synth, held-out voices | seen voices | WORLD LJ held out | real top-1 (of 5) "
             "| real arousal (of 5) | real clips read as |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        read = ", ".join(f"{k} {v}" for k, v in r["real"].items())
        table.append(f"| {r['step'] * 1000:g} ms | {r['seed']} | {r['held_out']:.3f} | {r['seen']:.3f} | "
                     f"{r['world_lj']:.3f} | {r['real_top1']} | {r['real_arousal']} | {read} |")
    speed = ["| step | " + " | ".join(f"{w}, s (x {first * 1000:g} ms)" for w in timing) + " |",
             "|---|" + "---|" * len(timing)]
    for s in a.steps:
        speed.append(f"| {s * 1000:g} ms | " + " | ".join(f"{m[s]:.4f} ({m[s] / m[first]:.2f})" for m in timing.values())
                     + " |")
    text = (f"# The emotion reader's track step\n\n`python benchmarks/reader_track_step.py --corpus {a.corpus} --steps "
            f"{' '.join(f'{s:g}' for s in a.steps)} --seeds {' '.join(map(str, a.seeds))} --rounds {a.rounds}` on "
            f"{meta['date']} ({meta['machine']}, one thread; load average {load_before:.2f} before the timing, "
            f"{meta['load_average_1min']['after']:.2f} after).\n\nAccuracy (the shipped recipe, each seed):\n\n"
            + "\n".join(table) + f"\n\nOne reading of 10 s of speech, median of {a.rounds} interleaved rounds:\n\n"
            + "\n".join(speed) + "\n")
    fileio.write_result_files(a.out, {**meta, "rows": rows, "timing": {w: {f"{s:g}": m[s] for s in a.steps}
                                                                        for w, m in timing.items()}}, text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
