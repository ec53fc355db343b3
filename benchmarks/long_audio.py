"""Long audio: peak resident memory and time against audio length (flat memory, linear time).

    nice -n 10 .venv/bin/python benchmarks/long_audio.py [--durations 10 600] [--steps 2 --sampler ddim]
        [--threads 1] [--out benchmarks/results/long_audio.json]
    # one hour (the issue's target: peak RSS < 1.5 GB, time within 1.2x of 360 x the 10-s time):
    nice -n 10 .venv/bin/python benchmarks/long_audio.py --durations 10 3600

Each duration runs in a fresh child process that animates a WAV file (animate_speed's test
signal, looped to that length) through EmoDiffusionPipeline with ``max_duration`` raised, and
reports its own peak RSS (resource.getrusage) and the pipeline's time, after one warm-up call on
the file's first 2 s (a cold first call pays one-off costs that would make the short reference
slow and every long file look better than linear); lengths up to a minute are timed
``--short-runs`` times and the median kept (one call of 10 s varies by a third).
``--spectrum-chunk`` overrides prosody.SPECTRUM_CHUNK (the reader's spectra per piece) in the
child, to measure that choice. Time per audio second relative to the shortest
duration shows whether time is linear. Sampler and steps: the checkpoint's unless given.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import json, resource, sys, time, torch
from emodiffusion.pipeline import EmoDiffusionPipeline
import statistics
import soundfile as sf
from emodiffusion.audio import prosody
path, checkpoint, steps, sampler, threads, seconds, repeats, chunk = sys.argv[1:9]
torch.set_num_threads(int(threads))
if chunk:
    prosody.SPECTRUM_CHUNK = int(chunk)
pipe = EmoDiffusionPipeline.from_pretrained(checkpoint)
kw = {"steps": int(steps) if steps else None, "sampler": sampler or None}
pipe(sf.read(path, frames=32000, dtype="float32")[0], 16000, seed=0, **kw)  # warm-up (the file is 16 kHz)
rss_loaded = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
times = []
for _ in range(int(repeats)):
    t0 = time.perf_counter()
    anim = pipe(path, seed=0, max_duration=float(seconds) + 1, progress=False, **kw)
    times.append(time.perf_counter() - t0)
took = statistics.median(times)
print(json.dumps({"seconds": took, "runs": len(times), "frames": int(anim.values.shape[0]),
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "rss_after_load_mb": rss_loaded / 1024}))
"""


def write_signal(path: Path, seconds: float) -> None:
    import numpy as np
    import soundfile as sf

    sys.path.insert(0, str(Path(__file__).parent))
    from animate_speed import test_signal

    base = test_signal(10.0)
    with sf.SoundFile(path, "w", samplerate=16000, channels=1, subtype="PCM_16") as f:
        left = int(seconds * 16000)
        while left > 0:  # written in pieces: the parent never holds the hour either
            piece = base[:left]
            f.write(piece)
            left -= len(piece)


def main(argv=None) -> int:
    from emodiffusion import fileio
    from emodiffusion.pipeline import DEFAULT_CHECKPOINT

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--durations", type=float, nargs="+", default=[10.0, 600.0])
    p.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    p.add_argument("--steps", type=int, default=None, help="default: the checkpoint's")
    p.add_argument("--sampler", default=None, help="default: the checkpoint's")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--short-runs", type=int, default=5, help="timed calls for lengths up to 60 s (median)")
    p.add_argument("--spectrum-chunk", type=int, default=None, help="prosody.SPECTRUM_CHUNK in the child")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/long_audio.json"))
    a = p.parse_args(argv)
    if a.short_runs < 1:
        p.error(f"--short-runs: at least 1, got {a.short_runs}")
    if a.spectrum_chunk is not None and a.spectrum_chunk < 1:
        p.error(f"--spectrum-chunk: at least 1 frame, got {a.spectrum_chunk}")
    rows = []
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path.cwd()), os.environ.get("PYTHONPATH", "")])}
    with tempfile.TemporaryDirectory() as tmp:
        for seconds in sorted(a.durations):
            wav = Path(tmp) / f"speech_{seconds:g}s.wav"
            write_signal(wav, seconds)
            load = os.getloadavg()[0]
            out = subprocess.run([sys.executable, "-c", CHILD, str(wav), str(a.checkpoint), str(a.steps or ""), a.sampler or "",
                                  str(a.threads), str(seconds), str(a.short_runs if seconds <= 60 else 1),
                                  str(a.spectrum_chunk or "")], capture_output=True, text=True, env=env)
            if out.returncode:
                raise SystemExit(f"the child for {seconds:g} s failed:\n{out.stderr[-2000:]}")
            row = {"audio_seconds": seconds, **json.loads(out.stdout.strip().splitlines()[-1]), "load_average": load}
            wav.unlink()
            rows.append(row)
            print(json.dumps(row), flush=True)
    base = rows[0]
    for r in rows:
        r["time_vs_linear"] = (r["seconds"] / r["audio_seconds"]) / (base["seconds"] / base["audio_seconds"])
        r["rss_growth_mb"] = r["peak_rss_mb"] - base["peak_rss_mb"]
    from emodiffusion.pipeline_settings import read_settings

    own = read_settings(a.checkpoint)
    result = {"steps": a.steps or own.steps, "sampler": a.sampler or own.sampler, "threads": a.threads,
              "spectrum_chunk": a.spectrum_chunk or "shipped", "checkpoint": str(a.checkpoint),
              "machine": f"{platform.machine()}, {os.cpu_count()} cores", "rows": rows,
              "note": "time_vs_linear = time per audio second / that of the shortest duration (1 = linear)"}
    fileio.write_json(a.out, result, overwrite=True)
    for r in rows:
        print(f"{r['audio_seconds']:>7g} s audio: {r['seconds']:8.2f} s, peak RSS {r['peak_rss_mb']:7.1f} MB "
              f"(+{r['rss_growth_mb']:.1f} over the shortest), time vs linear {r['time_vs_linear']:.2f}, load {r['load_average']:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
