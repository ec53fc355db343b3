"""The reader's numpy pitch tracker against Praat's: agreement on real and synthetic speech, and time.

    .venv/bin/python benchmarks/pitch_tracker.py [--corpus /work/synth2000] [--runs 9]

Agreement, per clip then averaged over clips: voicing disagreement (frames voiced by one tracker
and not the other), gross errors (both voiced, more than 2 semitones apart: octave jumps and the
like) and the median |difference| in semitones where both are voiced. Clips: the 32 LJ Speech
clips, jfk.flac and the 6 acted emotional clips in ../shared/data/real, and every 20th clip of the
corpus's test split. Time: the F0 track of 10 s of real speech (LJ001-0001 repeated) and of
benchmarks/animate_speed.py's test signal, both trackers timed alternately in one process,
median of --runs after a warm-up, one thread. Writes benchmarks/results/pitch_tracker.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from emodiffusion import fileio  # noqa: E402
from emodiffusion.audio import prosody  # noqa: E402
from emodiffusion.audio.loading import SAMPLE_RATE, load_audio  # noqa: E402

REAL = ROOT.parent / "shared" / "data" / "real"


def real_clips() -> list[Path]:
    clips = sorted((REAL / "speech" / "ljspeech").glob("LJ*.wav")) + [REAL / "speech" / "misc" / "jfk.flac"]
    clips += sorted((REAL / "emotional-speech").glob("*.wav"))
    missing = [p for p in clips if not p.is_file()]
    if not clips or missing:
        raise SystemExit(f"{REAL}: the real clips are missing ({missing[:1] or 'none found'})")
    return clips


def agreement(tracks: list[tuple[np.ndarray, np.ndarray]]) -> dict:
    vuv, gross, fine = [], [], []
    for ours, praat in tracks:
        vuv.append(np.mean((ours > 0) != (praat > 0)))
        both = (ours > 0) & (praat > 0)
        st = np.abs(12 * np.log2(ours[both] / praat[both]))
        gross.append(np.mean(st > 2.0) if both.any() else 0.0)
        fine.append(np.median(st) if both.any() else 0.0)
    return {"clips": len(tracks), "voicing_disagreement": float(np.mean(vuv)), "gross": float(np.mean(gross)),
            "median_semitones": float(np.mean(fine))}


def both_tracks(audio: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return (prosody.track(audio, SAMPLE_RATE, pitch="autocorrelation").f0,
            prosody.track(audio, SAMPLE_RATE, pitch="praat").f0)


def timing(audio: np.ndarray, runs: int) -> dict:
    """Seconds of each tracker's F0 alone (the energy and tilt are the same code for both)."""
    n = int(len(audio) / (prosody.HOP_S * SAMPLE_RATE))
    peak = prosody._global_peak(audio)
    fns = {"autocorrelation": lambda: prosody._autocorrelation_f0(audio, SAMPLE_RATE, 0, n, peak, prosody.HOP_S),
           "praat": lambda: prosody._praat_f0(audio, SAMPLE_RATE, 0, n, None, prosody.HOP_S)}
    times: dict[str, list[float]] = {k: [] for k in fns}
    for fn in fns.values():
        fn()  # warm-up
    for _ in range(runs):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    med = {k: float(np.median(v)) for k, v in times.items()}
    return {"seconds": med, "ratio": med["autocorrelation"] / med["praat"]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--corpus", type=Path, default=None, help="a synthetic corpus: its test split is compared too")
    p.add_argument("--runs", type=int, default=9)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "pitch_tracker.md")
    a = p.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    load0 = os.getloadavg()[0]
    t_start = time.time()
    groups = {"real speech (LJ Speech, jfk, 6 acted emotional clips)":
              [both_tracks(load_audio(c, SAMPLE_RATE)) for c in real_clips()]}
    if a.corpus is not None:
        from emodiffusion.data.corpus import Corpus

        corpus = Corpus(a.corpus)
        recs = corpus.split("test")[::20]
        groups[f"synthetic ({a.corpus.name} test split, every 20th clip)"] = [both_tracks(corpus.load_audio(r)) for r in recs]
    rows = {k: agreement(v) for k, v in groups.items()}
    from animate_speed import test_signal

    lj = load_audio(REAL / "speech" / "ljspeech" / "LJ001-0001.wav", SAMPLE_RATE)
    ten = int(10 * SAMPLE_RATE)
    speed = {"10 s of real speech (LJ001-0001 repeated)": timing(np.tile(lj, ten // len(lj) + 1)[:ten], a.runs),
             "10 s of benchmarks/animate_speed.py's test signal": timing(test_signal(10.0), a.runs)}
    lines = [
        "# The reader's pitch tracker: numpy autocorrelation against Praat",
        "",
        f"`python benchmarks/pitch_tracker.py{' --corpus ' + str(a.corpus) if a.corpus else ''} --runs {a.runs}` on "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} ({os.uname().machine}, {os.cpu_count()} cores, "
        f"one thread; load average {load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end; "
        f"{time.time() - t_start:.0f} s). Both trackers at 10 ms, 60-600 Hz, Praat's default costs "
        "(emodiffusion/audio/pitch.py). Averages over clips.",
        "",
        "| clips | n | voicing disagreement | gross (> 2 st apart) | median difference (st) |",
        "|---|---|---|---|---|",
    ]
    lines += [f"| {k} | {r['clips']} | {r['voicing_disagreement']:.3f} | {r['gross']:.4f} | {r['median_semitones']:.3f} |"
              for k, r in rows.items()]
    lines += ["", f"| F0 of | numpy autocorrelation | Praat | ratio (median of {a.runs}) |", "|---|---|---|---|"]
    lines += [f"| {k} | {v['seconds']['autocorrelation'] * 1000:.1f} ms | {v['seconds']['praat'] * 1000:.1f} ms "
              f"| {v['ratio']:.2f} |" for k, v in speed.items()]
    text = "\n".join(lines) + "\n"
    fileio.write_text(a.out, text, overwrite=True)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
