"""How long the synthetic corpus takes to generate (the issue asks: 2,000 clips of ~4 s in <= 5 min
on a 2-core machine). Reports the median of --runs runs and the load average seen, because the
machine may be shared.

    .venv/bin/python benchmarks/synth_speed.py [--clips 2000] [--workers 2] [--runs 3] [--engines espeak]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emodiffusion import fileio  # noqa: E402
from emodiffusion.data.synth.engines import parse_engines  # noqa: E402
from emodiffusion.data.synth.generate import SynthConfig, generate_corpus  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clips", type=int, default=2000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--engines", default="espeak", help="comma-separated, as corpus synth --engines")
    ap.add_argument("--out-json", type=Path, default=ROOT / "benchmarks" / "results" / "synth_speed.json")
    args = ap.parse_args()

    runs = []
    for i in range(args.runs):
        load_before = os.getloadavg()
        with tempfile.TemporaryDirectory(prefix="synth-speed-") as tmp:
            config = SynthConfig(clips=args.clips, seed=args.seed, engines=parse_engines(args.engines))
            s = generate_corpus(Path(tmp) / "corpus", config, workers=args.workers)
        load_after = os.getloadavg()
        runs.append({"seconds": s["seconds"], "audio_hours": s["audio_hours"], "mean_duration": s["mean_duration"],
                     "load_1min_before": load_before[0], "load_1min_after": load_after[0]})
        print(f"run {i + 1}: {s['clips']} clips ({s['audio_hours']:.2f} h of audio, mean {s['mean_duration']:.2f} s) "
              f"in {s['seconds']:.1f} s; load average {load_before[0]:.2f} before, {load_after[0]:.2f} after")
    median = statistics.median(r["seconds"] for r in runs)
    result = {"clips": args.clips, "engines": args.engines, "workers": args.workers, "cpus": os.cpu_count(), "machine": platform.processor()
              or platform.machine(), "median_seconds": median, "limit_seconds": 300, "runs": runs}
    print(f"median {median:.1f} s for {args.clips} clips with {args.workers} workers on {os.cpu_count()} CPUs "
          f"({'within' if median <= 300 else 'OVER'} the 300 s budget)")
    fileio.write_json(args.out_json, result, overwrite=True)


if __name__ == "__main__":
    main()
