"""Does the first generation window differ in kind from the others? (issue 13, the first-window problem)

    .venv/bin/python benchmarks/first_window.py [--checkpoint DIR] [--emotions sad,auto] [--guidance 1,2,3]
        [--seeds 4] [--clips LJ001-0003,jfk,lj-long] [--shift] [--settings ddim:2,dpmpp:5] [--out STEM]

For real clips (../shared/data/real/speech: LJ001-0003, jfk.flac, and ``lj-long``, the 32 LJ Speech
clips end to end, 3.5 min of one voice), each --emotion and
classifier-free guidance scale and seed: the upper-face mean of each window as the pipeline cut
it, whether the first window's mean lies within the later windows' min-max, and whether the first
window looks surprised (browOuterUp mean above 0.2, the later windows' mean being about 0.02).
A window no different from the others still falls outside their min-max by chance: among n
exchangeable windows, the first lies inside the other n - 1's range with probability (n - 2) / n
(the "ordinary window" column). So the table also asks it of the mean over seeds (the expected
animation), where the blinks and gaze of one sample average out. ``--settings`` lists sampler
settings (SAMPLER:STEPS; default: the pipeline's own).
``--shift`` also runs each clip with 2 s of its own later speech put in front, to tell a cause in
the window's position (padding, the start) from one in the audio it holds.
``--out STEM`` writes STEM.md (the table under the command, machine, load and time) and STEM.json.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from interleaved import repo_path, speed_meta  # noqa: E402  (benchmarks/: the date, machine and load of a run)
from emodiffusion.audio.loading import SAMPLE_RATE, load_audio  # noqa: E402
from emodiffusion.blendshapes import DEFAULT_REGIONS, MODEL_51  # noqa: E402
from emodiffusion.pipeline import DEFAULT_CHECKPOINT  # noqa: E402
from emodiffusion.pipeline import EmoDiffusionPipeline  # noqa: E402
from emodiffusion.windows import plan_windows  # noqa: E402

SPEECH = ROOT.parent / "shared" / "data" / "real" / "speech"
CLIPS = {"LJ001-0003": SPEECH / "ljspeech" / "LJ001-0003.wav", "jfk": SPEECH / "misc" / "jfk.flac"}
LONG = "lj-long"  # the "a test on a long clip": the 32 LJ Speech clips end to end (3.5 min, one voice)


def clip_audio(name: str) -> np.ndarray:
    if name == LONG:
        clips = sorted((SPEECH / "ljspeech").glob("LJ*.wav"))
        if not clips:
            raise SystemExit(f"{SPEECH / 'ljspeech'}: no LJ Speech clips")
        return np.concatenate([load_audio(c, SAMPLE_RATE) for c in clips])
    if name not in CLIPS:
        raise SystemExit(f"--clips: unknown clip {name!r} (known: {', '.join([*CLIPS, LONG])})")
    return load_audio(CLIPS[name], SAMPLE_RATE)
UPPER = list(DEFAULT_REGIONS.upper)
BROW_OUTER = [MODEL_51.index("browOuterUpLeft"), MODEL_51.index("browOuterUpRight")]


def window_means(pipe, audio, emotion, guidance, seed, setting=None):
    kw = {} if setting is None else {"sampler": setting[0], "steps": setting[1]}
    v = pipe(audio, SAMPLE_RATE, emotion=None if emotion == "none" else emotion, seed=seed,
             guidance_scale=guidance, **kw).values
    wins = plan_windows(len(v), pipe.settings.window_frames, pipe.settings.overlap_frames)
    upper = [float(v[w.start:w.stop][:, UPPER].mean()) for w in wins]
    brow = [float(v[w.start:w.stop][:, BROW_OUTER].mean()) for w in wins]
    return upper, brow


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    ap.add_argument("--emotions", default="sad,auto")
    ap.add_argument("--guidance", default="1,2,3")
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--clips", default="LJ001-0003,jfk")
    ap.add_argument("--shift", action="store_true")
    ap.add_argument("--settings", default=None, help="SAMPLER:STEPS, comma-separated (default: the pipeline's)")
    ap.add_argument("--out", type=Path, default=None, help="results stem: STEM.md and STEM.json (default: print only)")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    t0, load_before = time.time(), os.getloadavg()[0]
    pipe = EmoDiffusionPipeline.from_pretrained(a.checkpoint)
    settings = [None]
    if a.settings:
        from sampler_quality import parse_settings

        try:
            settings = parse_settings(a.settings, with_reference=False)
        except ValueError as e:
            ap.error(str(e))
    lines = ["| clip | sampler | --emotion | guidance | first window within later min-max (of seeds) | an ordinary window "
             "(expected) | mean over seeds: first / later min-max | first window surprised (of seeds) "
             "| browOuterUp first / later windows (mean over seeds) |", "|---|---|---|---|---|---|---|---|---|"]
    print("\n".join(lines))
    rows = []
    for clip in a.clips.split(","):
        audio = clip_audio(clip)
        variants = [(clip, audio)]
        if a.shift:
            variants.append((clip + " with 2 s of its own speech in front",
                             np.concatenate([audio[2 * SAMPLE_RATE:4 * SAMPLE_RATE], audio])))
        for name, x in variants:
            for setting in settings:
                label = "%s %d" % (pipe.settings.sampler, pipe.settings.steps) if setting is None else "%s %d" % setting
                for emotion in a.emotions.split(","):
                    for g in (float(s) for s in a.guidance.split(",")):
                        within = surprised = 0
                        firsts, laters, uppers = [], [], []
                        for seed in range(a.seeds):
                            upper, brow = window_means(pipe, x, emotion, g, seed, setting)
                            within += int(min(upper[1:]) <= upper[0] <= max(upper[1:]))
                            surprised += int(brow[0] > 0.2)
                            firsts.append(brow[0])
                            laters.append(float(np.mean(brow[1:])))
                            uppers.append(upper)
                        n = len(uppers[0])
                        m = np.mean(uppers, axis=0)
                        inside = "yes" if m[1:].min() <= m[0] <= m[1:].max() else "**no**"
                        lines.append(f"| {name} | {label} | {emotion} | {g:g} | {within}/{a.seeds} | "
                                     f"{a.seeds * (n - 2) / n:.1f}/{a.seeds} | {inside}: {m[0]:.4f} / {m[1:].min():.4f}.."
                                     f"{m[1:].max():.4f} | {surprised}/{a.seeds} | {np.mean(firsts):.3f} / {np.mean(laters):.3f} |")
                        print(lines[-1], flush=True)
                        rows.append({"clip": name, "sampler": label, "emotion": emotion, "guidance": g, "windows": n,
                                     "within_of_seeds": within, "seeds": a.seeds, "mean_first": float(m[0]),
                                     "mean_later_min": float(m[1:].min()), "mean_later_max": float(m[1:].max()),
                                     "surprised_of_seeds": surprised, "brow_outer_first": float(np.mean(firsts)),
                                     "brow_outer_later": float(np.mean(laters))})
    if a.out is not None:
        from emodiffusion import fileio

        command = ("python benchmarks/first_window.py " + shlex.join(argv if argv is not None else sys.argv[1:])).strip()
        meta = speed_meta(1, load_before, command=command, checkpoint=repo_path(a.checkpoint),
                          wall_seconds=time.time() - t0, temperature=pipe.settings.temperature,
                          reader="none" if pipe.reader is None else pipe.reader.cfg.describe())
        head = (f"`{command}` on {meta['date']} ({meta['machine']}, one thread; 1-minute load average {load_before:.1f} "
                f"before, {meta['load_average_1min']['after']:.1f} after; {meta['wall_seconds']:.0f} s); {meta['checkpoint']}, "
                f"temperature {pipe.settings.temperature:g}, seeds 0-{a.seeds - 1}; its reader: {meta['reader']}. "
                f"`{LONG}`: the 32 LJ Speech clips end to end (3.5 min).")
        fileio.write_result_files(a.out, {**meta, "rows": rows},
                                  "\n".join(["# The first window against the later ones (issue 13)", "", head, "", *lines, ""]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
