"""Streamed against offline generation on the real-speech lip-sync benchmark (issue 15's target:
AUC within 0.01 of offline generation of the same audio).

    .venv/bin/python benchmarks/stream_lipsync.py [--steps 2] [--seeds 0,1,2,3,4] [--jobs 2]

Rows: the shipped checkpoint, DDIM at ``--steps`` (the stream's default sampler and steps),
offline and streamed (20 ms chunks, default 200 ms look-ahead, emodiffusion.stream.StreamPredictor),
at the checkpoint's temperature for each seed, and at temperature 0 (no sampling noise: one run).
One seed's AUC moves by up to 0.03 between seeds (the rounding contrast), so a single seed cannot
tell a 0.01 difference: the target is judged on the mean over seeds and on the temperature-0 pair.
``--lookaheads`` adds temperature-0 streamed rows at other look-aheads: a stream frame comes from
near the end of its window (with 200 ms, the last 6 of 50 frames), an offline frame from anywhere
in a window; a 1 s look-ahead takes the stream's frames from mid-window, as offline's mostly are.
Scored by emodiffusion.lipsync on clean audio, noise and reverb; ``--jobs`` worker processes of
one torch thread each. Writes benchmarks/results/stream_lipsync.{md,json}.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import NamedTuple

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emodiffusion import fileio  # noqa: E402
from emodiffusion.stream import DEFAULT_LOOKAHEAD_MS  # noqa: E402
from emodiffusion.lipsync import CONDITION_TITLES, CONDITIONS, CONTRASTS, aligned_clips, run_benchmark  # noqa: E402

CHUNK = 320  # 20 ms at 16 kHz
KINDS = ("offline", "streamed")


class Run(NamedTuple):
    kind: str                  # KINDS
    seed: int
    temperature: float | None  # None: the checkpoint's
    lookahead: float           # ms (the stream's; offline runs carry the default)
    result: dict               # lipsync.run_benchmark's
    seconds: float
    clips: int


def run_one(job: tuple) -> Run:
    """One (kind, seed, temperature, look-ahead) run in a fresh worker: one torch thread."""
    kind, seed, temperature, steps, data, limit, lookahead = job
    import torch
    torch.set_num_threads(1)
    from emodiffusion.pipeline import DEFAULT_CHECKPOINT, EmoDiffusionPipeline
    from emodiffusion.stream import DEFAULT_STREAM_SAMPLER, StreamPredictor
    clips = aligned_clips(data, ROOT / "benchmarks" / "results" / "real_speech_alignments")[:limit]
    pipe = EmoDiffusionPipeline.from_pretrained(DEFAULT_CHECKPOINT)
    pipe.settings.sampler, pipe.settings.steps = DEFAULT_STREAM_SAMPLER, steps
    if temperature is not None:
        pipe.settings.temperature = temperature
    predictor = pipe if kind == "offline" else StreamPredictor(pipe, chunk=CHUNK, steps=steps,
                                                                         lookahead_ms=lookahead)
    t0 = time.perf_counter()
    result = run_benchmark(predictor, clips, seed=seed)
    return Run(kind, seed, temperature, lookahead, result, round(time.perf_counter() - t0, 1), len(clips))


def lag0(result: dict) -> dict:
    return {cond: {c.name: result[cond][c.name]["lag0"] for c in CONTRASTS} for cond in result}


def summarise(runs: list[Run], seeds: list[int]) -> dict:
    """Per kind: the seed mean and spread of every lag-0 AUC; the temperature-0 run; the differences."""
    main_runs = [r for r in runs if r.lookahead == DEFAULT_LOOKAHEAD_MS]

    def find(kind, seed, temperature):
        return next(lag0(r.result) for r in main_runs if (r.kind, r.seed, r.temperature) == (kind, seed, temperature))
    out: dict = {"sampled": {}, "temperature_0": {}}
    for kind in KINDS:
        per_seed = [find(kind, s, None) for s in seeds]
        out["sampled"][kind] = {cond: {c.name: {"mean": float(np.mean([p[cond][c.name] for p in per_seed])),
                                                "sd": float(np.std([p[cond][c.name] for p in per_seed], ddof=1))
                                                if len(per_seed) > 1 else 0.0,
                                                "seeds": [p[cond][c.name] for p in per_seed]}
                                       for c in CONTRASTS} for cond in CONDITIONS}
        out["temperature_0"][kind] = find(kind, 0, 0.0)
    out["lookaheads"] = {str(r.lookahead): lag0(r.result) for r in runs if r.lookahead != DEFAULT_LOOKAHEAD_MS}
    out["differences"] = {
        "sampled_mean": {cond: {c.name: out["sampled"]["streamed"][cond][c.name]["mean"]
                                - out["sampled"]["offline"][cond][c.name]["mean"] for c in CONTRASTS}
                         for cond in CONDITIONS},
        "temperature_0": {cond: {c.name: out["temperature_0"]["streamed"][cond][c.name]
                                 - out["temperature_0"]["offline"][cond][c.name] for c in CONTRASTS}
                          for cond in CONDITIONS},
        "per_seed": {str(s): {cond: {c.name: find("streamed", s, None)[cond][c.name] - find("offline", s, None)[cond][c.name]
                                     for c in CONTRASTS} for cond in CONDITIONS} for s in seeds},
    }
    out["differences"]["lookaheads"] = {
        la: {cond: {c.name: v[cond][c.name] - out["temperature_0"]["offline"][cond][c.name] for c in CONTRASTS}
             for cond in CONDITIONS} for la, v in out["lookaheads"].items()}
    out["largest"] = {key: max(abs(v) for cond in d.values() for v in cond.values())
                      for key, d in out["differences"].items() if key not in ("per_seed", "lookaheads")}
    out["largest"]["single_seed"] = max(abs(v) for d in out["differences"]["per_seed"].values()
                                        for cond in d.values() for v in cond.values())
    # the quality target: how far the stream falls below offline (a gain is not a loss of quality)
    out["shortfall"] = {key: max(0.0, max(-v for cond in out["differences"][key].values() for v in cond.values()))
                        for key in ("sampled_mean", "temperature_0")}
    out["gain"] = {key: max(0.0, max(v for cond in out["differences"][key].values() for v in cond.values()))
                   for key in ("sampled_mean", "temperature_0")}
    return out


def markdown(summary: dict, seeds: list[int], steps: int, head: str) -> str:
    names = [c.name for c in CONTRASTS]

    def row(label: str, values: dict, cell) -> str:  # values[condition][contrast] -> one table row
        return f"| {label} | " + " | ".join(" / ".join(cell(values[cond][n]) for n in names) for cond in CONDITIONS) + " |"
    auc, diff = "{:.3f}".format, "{:+.3f}".format
    lines = [head, "",
             "Lag-0 AUC open vs closure+silence / open vs bilabial / rounded vs spread, under each condition.",
             f"Sampled rows: mean over seeds {','.join(map(str, seeds))} (seed SD in brackets); "
             "temperature-0 rows: one run (no sampling noise).", "",
             "| generation | " + " | ".join(CONDITION_TITLES[c] for c in CONDITIONS) + " |", "|---" * (len(CONDITIONS) + 1) + "|"]
    lines += [row(f"{kind}, DDIM {steps}, sampled", summary["sampled"][kind], lambda v: f"{v['mean']:.3f} ({v['sd']:.3f})")
              for kind in KINDS]
    lines += [row(f"{kind}, DDIM {steps}, temperature 0", summary["temperature_0"][kind], auc) for kind in KINDS]
    lines += [row(f"streamed, DDIM {steps}, temperature 0, look-ahead {float(la):g} ms", t, auc)
              for la, t in summary["lookaheads"].items()]
    d = summary["differences"]
    lines += [row("streamed - offline, seed means", d["sampled_mean"], diff),
              row("streamed - offline, temperature 0", d["temperature_0"], diff)]
    lines += [row(f"streamed at {float(la):g} ms - offline, temperature 0", dd, diff) for la, dd in d["lookaheads"].items()]
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "real" / "speech")
    ap.add_argument("--steps", type=int, default=2)
    ap.add_argument("--seeds", default="0,1,2,3,4", help="comma-separated seeds of the sampled rows")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (one torch thread each)")
    ap.add_argument("--lookaheads", default="1000", help="comma-separated extra look-aheads (ms) of temperature-0 "
                    "streamed rows; '' for none")
    ap.add_argument("--clips", type=int, default=None, help="only the first N clips (a quick check)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "stream_lipsync")
    args = ap.parse_args(argv)
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        ap.error(f"--seeds: expected comma-separated integers, got {args.seeds!r}")
    if not seeds:
        ap.error("--seeds: give at least one seed")
    try:
        lookaheads = [float(x) for x in args.lookaheads.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--lookaheads: expected comma-separated milliseconds, got {args.lookaheads!r}")
    if DEFAULT_LOOKAHEAD_MS in lookaheads:
        ap.error(f"--lookaheads: {DEFAULT_LOOKAHEAD_MS:g} ms is the default look-ahead, already in the main rows")
    if args.jobs < 1:
        ap.error(f"--jobs: expected at least 1, got {args.jobs}")
    jobs = [(kind, s, None, args.steps, args.data, args.clips, DEFAULT_LOOKAHEAD_MS) for s in seeds for kind in KINDS]
    jobs += [(kind, 0, 0.0, args.steps, args.data, args.clips, DEFAULT_LOOKAHEAD_MS) for kind in KINDS]
    jobs += [("streamed", 0, 0.0, args.steps, args.data, args.clips, la) for la in lookaheads]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        runs = []
        for run in pool.map(run_one, jobs):
            runs.append(run)
            print(f"{run.kind} seed {run.seed} temperature {run.temperature} look-ahead {run.lookahead:g} ms: "
                  f"{run.seconds} s", flush=True)
    summary = summarise(runs, seeds)
    load = os.getloadavg()
    lg = summary["largest"]
    head = (f"Machine: {platform.machine()}, {os.cpu_count()} cores, {args.jobs} worker(s) of 1 torch thread, "
            f"load average {load[0]:.1f} at the end, {time.perf_counter() - t0:.0f} s; {runs[0].clips} real clips; command: "
            f"`.venv/bin/python benchmarks/stream_lipsync.py --steps {args.steps} --seeds {','.join(map(str, seeds))} "
            f"--lookaheads '{args.lookaheads}' --jobs {args.jobs}{f' --clips {args.clips}' if args.clips else ''}`. "
            f"Over contrasts and conditions (lag-0 AUC), the stream falls below offline by at most "
            f"{summary['shortfall']['sampled_mean']:.3f} between seed means and "
            f"{summary['shortfall']['temperature_0']:.3f} at temperature 0 (target: within 0.01), and lies above it "
            f"by at most {summary['gain']['sampled_mean']:.3f} and {summary['gain']['temperature_0']:.3f}; "
            f"largest |difference| {lg['sampled_mean']:.3f} and {lg['temperature_0']:.3f}, "
            f"{lg['single_seed']:.3f} between single seeds.")
    fileio.write_text(args.out.with_suffix(".md"), markdown(summary, seeds, args.steps, head), overwrite=True)
    fileio.write_json(args.out.with_suffix(".json"), {"summary": summary, "seeds": seeds, "steps": args.steps,
                                                      "clips": runs[0].clips, "jobs": args.jobs,
                                                      "wall_seconds": round(time.perf_counter() - t0, 1),
                                                      "seconds": {f"{r.kind} seed {r.seed} T {r.temperature} look-ahead {r.lookahead:g}": r.seconds
                                                                  for r in runs},
                                                      "load": load}, overwrite=True)
    print(markdown(summary, seeds, args.steps, head))


if __name__ == "__main__":
    main()
