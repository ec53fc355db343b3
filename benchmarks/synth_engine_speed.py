"""Seconds per synthetic clip for each speech engine (one process, one clip at a time).

    .venv/bin/python benchmarks/synth_engine_speed.py [--clips 20] [--seed 0] [--duration 4]

Plans English clips voiced by one engine at a time (its training and held-out voices) and
renders them in this process, timing each; engines not installed are reported and skipped.
Writes benchmarks/results/synth_engine_speed.json with the load average seen (the machine
may be shared).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emodiffusion import fileio  # noqa: E402
from emodiffusion.data.synth import engines  # noqa: E402
from emodiffusion.data.synth.clip import render_clip  # noqa: E402
from emodiffusion.data.synth.generate import SynthConfig, plan_corpus  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clips", type=int, default=20, help="clips per engine")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=4.0)
    ap.add_argument("--out-json", type=Path, default=ROOT / "benchmarks" / "results" / "synth_engine_speed.json")
    args = ap.parse_args()
    found, missing = engines.available()
    for line in missing:
        print("note:", line)
    rows = {}
    for engine in found:
        skip = tuple(f"{engine}:{v}" for v in engines.voices_of(engine) if v not in found[engine])
        # 10x the clips so the test split (10%) holds some held-out voices too
        config = SynthConfig(clips=10 * args.clips, seed=args.seed, languages=("en",), engines=(engine,),
                             duration=args.duration, skip_voices=skip)
        specs = plan_corpus(config)[::10][:args.clips]
        load = os.getloadavg()[0]
        times, audio = [], 0.0
        for spec in specs:
            t0 = time.perf_counter()
            clip = render_clip(spec)
            times.append(time.perf_counter() - t0)
            audio += len(clip.audio) / 16000
        rows[engine] = {"clips": len(specs), "mean_s_per_clip": statistics.mean(times),
                        "median_s_per_clip": statistics.median(times), "audio_s_per_clip": audio / len(specs),
                        "voices": sorted({s.variant for s in specs}), "load_1min_before": load,
                        "load_1min_after": os.getloadavg()[0]}
        r = rows[engine]
        print(f"{engine}: {r['mean_s_per_clip']:.3f} s per clip (median {r['median_s_per_clip']:.3f}) for "
              f"{r['audio_s_per_clip']:.2f} s of audio, {len(specs)} clips, voices {', '.join(r['voices'])}; "
              f"load average {r['load_1min_before']:.1f} -> {r['load_1min_after']:.1f}")
    fileio.write_json(args.out_json, {"cpus": os.cpu_count(), "machine": platform.processor() or platform.machine(),
                                      "engines": rows, "missing": missing}, overwrite=True)


if __name__ == "__main__":
    main()
