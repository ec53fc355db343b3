"""The emotion reader's prosody tracker against audio length, with its spectra chunked and whole.

    .venv/bin/python benchmarks/prosody_speed.py [--seconds 10 60 120] [--runs 3]

``prosody.track`` takes its energy and tilt spectra ``SPECTRUM_CHUNK`` frames at a time. For each
length of animate_speed's test signal this times the track as shipped and with the spectra of a
whole block taken at once (SPECTRUM_CHUNK set past the block, as before the chunking), checks
that both give the same arrays, and reports seconds per audio second. Each timing is the first
call at that length in a fresh process (after a 2-s warm-up), as a user's one file is: a long
array met for the first time costs its page faults, which a loop over the same length would
hide. Median of ``--runs`` processes, one thread. Writes benchmarks/results/prosody_speed.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emodiffusion import fileio  # noqa: E402
from emodiffusion.audio import prosody  # noqa: E402


CHILD = r"""
import sys, time, numpy as np
sys.path.insert(0, sys.argv[3])
from emodiffusion.audio import prosody
from animate_speed import test_signal
secs, chunk = float(sys.argv[1]), int(sys.argv[2])
prosody.SPECTRUM_CHUNK = chunk
audio = np.tile(test_signal(10.0), int(np.ceil(secs / 10.0)))[: int(secs * 16000)]
prosody.track(audio[:32000], 16000)  # warm-up: imports, FFT plans
t = time.perf_counter()
tr = prosody.track(audio, 16000)
took = time.perf_counter() - t
np.savez(sys.argv[4], f0=tr.f0, energy=tr.energy, tilt=tr.tilt)
print(took)
"""


def timed(secs: float, chunk: int, runs: int, out: Path):
    """Median seconds of ``runs`` fresh processes, and the track of the last."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    times = []
    for _ in range(runs):
        res = subprocess.run([sys.executable, "-c", CHILD, str(secs), str(chunk), str(Path(__file__).parent), str(out)],
                             capture_output=True, text=True, env=env)
        if res.returncode:
            raise SystemExit(f"the child for {secs:g} s failed:\n{res.stderr[-2000:]}")
        times.append(float(res.stdout.strip().splitlines()[-1]))
    return statistics.median(times), np.load(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, nargs="+", default=[10.0, 60.0, 120.0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "prosody_speed.md")
    a = ap.parse_args(argv)
    lines = [f"`python benchmarks/prosody_speed.py {' '.join(argv if argv is not None else sys.argv[1:])}`: "
             f"{platform.machine()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the start; "
             f"median of {a.runs} fresh processes, each timing its first call at that length.", "",
             f"| audio | spectra {prosody.SPECTRUM_CHUNK} frames at a time (shipped) | a whole block at once | "
             "same arrays |", "|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        for secs in a.seconds:
            t_chunk, tr_chunk = timed(secs, prosody.SPECTRUM_CHUNK, a.runs, tmp / "chunked.npz")
            t_whole, tr_whole = timed(secs, 10 ** 9, a.runs, tmp / "whole.npz")
            same = all(np.array_equal(tr_chunk[k], tr_whole[k]) for k in ("f0", "energy", "tilt"))
            lines.append(f"| {secs:g} s | {t_chunk:.3f} s ({t_chunk / secs * 1000:.1f} ms per s) "
                         f"| {t_whole:.3f} s ({t_whole / secs * 1000:.1f} ms per s) | {'yes' if same else '**no**'} |")
            print(lines[-1], flush=True)
    lines += ["", f"Load average at the end {os.getloadavg()[0]:.1f}."]
    fileio.write_text(a.out, "\n".join(lines) + "\n", overwrite=True)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
