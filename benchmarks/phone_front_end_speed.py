"""What a phone front end (``model.audio.phones``) costs at inference.

    .venv/bin/python benchmarks/phone_front_end_speed.py --phones PIPELINE_FOLDER [--seconds 10]
        [--rounds 5] [--threads 2] [--out benchmarks/results/phone_front_end_speed]

Times, interleaved round by round in one process (so a slow stretch of a shared machine hits all
three): the shipped pipeline's face of ``--seconds`` of the speed table's test signal (emotion not
read), the same with the pipeline folder ``--phones`` (a model trained with phones), and the phone
recogniser alone on that audio (``audio.phones.phone_posteriors``). Reports medians and the ratio
of the phones pipeline to the shipped one.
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

from animate_speed import test_signal  # noqa: E402
from emodiffusion import fileio  # noqa: E402
from interleaved import interleaved_times, speed_meta  # noqa: E402  (benchmarks/, the script's own folder)
from emodiffusion.audio.phones import phone_posteriors  # noqa: E402
from emodiffusion.pipeline import DEFAULT_CHECKPOINT, EmoDiffusionPipeline  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--phones", type=Path, required=True, help="a pipeline folder of a model with model.audio.phones")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "phone_front_end_speed")
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    shipped = EmoDiffusionPipeline.from_pretrained(DEFAULT_CHECKPOINT)
    phones = EmoDiffusionPipeline.from_pretrained(a.phones)
    if not phones.model.cfg.audio.phones:
        raise SystemExit(f"{a.phones}: its model has no phone front end (model.audio.phones is false)")
    audio = test_signal(a.seconds)
    frames = int(round(a.seconds * shipped.fps))
    runs = {"shipped pipeline": lambda: shipped.predict(audio, frames, seed=0),
            "phones pipeline": lambda: phones.predict(audio, frames, seed=0),
            "phone recogniser alone": lambda: phone_posteriors(audio, frames)}
    load_before = os.getloadavg()[0]
    times, med = interleaved_times(runs, a.rounds)
    ratio = med["phones pipeline"] / med["shipped pipeline"]
    meta = speed_meta(a.threads, load_before, seconds_of_audio=a.seconds, rounds=a.rounds, phones_pipeline=str(a.phones))
    rows = "".join(f"| {k} | {v:.3f} |\n" for k, v in med.items())
    text = (f"# What the phone front end costs at inference\n\n`python benchmarks/phone_front_end_speed.py --phones "
            f"{a.phones} --seconds {a.seconds:g} --rounds {a.rounds} --threads {a.threads}` on {meta['date']} "
            f"({meta['machine']}, {a.threads} thread(s); load average {load_before:.2f} before, "
            f"{meta['load_average_1min']['after']:.2f} after). {a.seconds:g} s of speech, the face only (emotion not "
            f"read), median of {a.rounds} interleaved rounds.\n\n| | seconds |\n|---|---|\n{rows}\n"
            f"The phones pipeline takes {ratio:.1f} times as long as the shipped one.\n")
    fileio.write_result_files(a.out, {"meta": meta, "seconds": times, "median": med, "ratio_phones_to_shipped": ratio}, text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
