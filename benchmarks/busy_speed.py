"""The default setting's speed with two other ``emodiffusion animate`` processes on the same cores.

    nice -n 10 .venv/bin/python benchmarks/busy_speed.py [--runs 5] [--others 2] [--steps N --sampler S]
        [--out benchmarks/results/busy_speed.json]

Quiet: the median time of ``--runs`` animations of 10 s of speech at the default settings, torch
threads from emodiffusion.threads.default_threads() (what ``animate`` picks). Busy: the same
while ``--others`` CLI processes animate a minute of speech over and over at their own default
threads. The issue's target: busy no more than 4 x quiet (fair sharing of the cores among three
processes alone would be 3 x). The load average is recorded with each phase: on a machine that
is busy already the "quiet" phase is not quiet.
"""

from __future__ import annotations

import argparse
import os
import platform
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from emodiffusion import fileio
from emodiffusion.pipeline import DEFAULT_CHECKPOINT, EmoDiffusionPipeline
from emodiffusion.threads import available_cores, use_threads
from animate_speed import test_signal
from long_audio import write_signal


def timed(pipe, audio, runs: int, **kw) -> dict:
    threads = use_threads()  # as a fresh animate process would choose now
    pipe(audio, 16000, seed=0, **kw)  # warm-up
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        pipe(audio, 16000, seed=0, **kw)
        times.append(time.perf_counter() - t0)
    return {"seconds": statistics.median(times), "all": times, "threads": threads, "load_average": os.getloadavg()[0]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--others", type=int, default=2)
    p.add_argument("--steps", type=int, default=None)
    p.add_argument("--sampler", default=None)
    p.add_argument("--settle", type=float, default=180.0,
                   help="at most this many seconds for each other process to finish its first file before timing")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/busy_speed.json"))
    a = p.parse_args(argv)
    pipe = EmoDiffusionPipeline.from_pretrained(a.checkpoint)
    audio = test_signal(10.0)
    kw = {"steps": a.steps, "sampler": a.sampler}
    quiet = timed(pipe, audio, a.runs, **kw)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path.cwd()), os.environ.get("PYTHONPATH", "")])}
    env.pop("OMP_NUM_THREADS", None)  # the others pick their own default threads
    others = []
    with tempfile.TemporaryDirectory() as tmp:
        wav = Path(tmp) / "minute.wav"
        write_signal(wav, 60.0)
        extra = (["--steps", str(a.steps)] if a.steps else []) + (["--sampler", a.sampler] if a.sampler else [])
        for i in range(a.others):
            cmd = (f"while true; do {sys.executable} -c 'from emodiffusion.cli import main; main()' "
                   f"animate {wav} -o {tmp}/out{i}.npz "
                   f"--format npz --force {' '.join(extra)} >/dev/null 2>&1; done")
            others.append(subprocess.Popen(["bash", "-c", cmd], env=env, start_new_session=True))
        try:
            deadline = time.time() + a.settle
            outs = [Path(tmp) / f"out{i}.npz" for i in range(a.others)]
            while not all(o.exists() for o in outs) and time.time() < deadline:
                time.sleep(0.5)  # each other process has finished one file: it is loaded and running
            started = all(o.exists() for o in outs)
            busy = timed(pipe, audio, a.runs, **kw)
            busy["others_were_running"] = started
        finally:
            for proc in others:  # the loops this script started, by their own process group
                os.killpg(proc.pid, signal.SIGTERM)
                proc.wait()
    result = {"quiet": quiet, "busy": busy, "others": a.others, "ratio_busy_to_quiet": busy["seconds"] / quiet["seconds"],
              "target": "ratio <= 4", "settings": {k: v for k, v in kw.items() if v is not None} or "the checkpoint's",
              "machine": f"{platform.machine()}, {available_cores()} cores; torch {torch.__version__}"}
    fileio.write_json(a.out, result, overwrite=True)
    print(f"quiet {quiet['seconds']:.3f} s ({quiet['threads']} threads, load {quiet['load_average']:.1f}); "
          f"with {a.others} other animate processes {busy['seconds']:.3f} s ({busy['threads']} threads, "
          f"load {busy['load_average']:.1f}); ratio {result['ratio_busy_to_quiet']:.2f} (target <= 4)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
