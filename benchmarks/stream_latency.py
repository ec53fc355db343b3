"""Streaming generation: latency, keeping up with real time, and quality against offline.

    .venv/bin/python benchmarks/stream_latency.py latency [--seconds 20] [--steps 2] [--busy]
    .venv/bin/python benchmarks/stream_latency.py quality --corpus /work/synth2000 [--clips 40] [--steps 2]

``latency`` feeds real speech (shared/data/real/speech/ljspeech, joined) to the StreamGenerator in
20 ms chunks at real-time pace on one torch thread and reports (1) chunk latency: from the moment
a chunk's last sample exists (its real-time arrival) to the return of the push that completes
frames with it, p50/p95, and (2) frame latency: from the end of a frame's own audio to its
emission (look-ahead wait + compute), p50/p95 (target p95 <= look-ahead + 150 ms), and whether it
kept up (the lag of the last push behind real time). ``--busy`` runs one other process spinning
on a core for the whole run.

``quality`` compares streamed and offline generation: FBE (all, mouth, upper) on the synthetic
test split, and on the real LJ Speech clips the jawOpen correlation with the speech envelope
(metrics.lip_sync) and the correlation of streamed with offline jawOpen. The real-speech
lip-sync AUC (issue 12's benchmark) can score ``emodiffusion.stream.StreamPredictor`` the same way
it scores the pipeline. Writes JSON and Markdown under benchmarks/results/.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from emodiffusion import fileio, metrics  # noqa: E402
from emodiffusion.audio.loading import SAMPLE_RATE, load_audio  # noqa: E402
from emodiffusion.blendshapes import DEFAULT_REGIONS, channel_index  # noqa: E402
from emodiffusion.pipeline import DEFAULT_CHECKPOINT  # noqa: E402
from emodiffusion.pipeline import EmoDiffusionPipeline  # noqa: E402
from emodiffusion.stream import HOP_SAMPLES, StreamGenerator, stream_frames  # noqa: E402

LJ = ROOT.parent / "shared" / "data" / "real" / "speech" / "ljspeech"
CHUNK = 320   # 20 ms
JAW = channel_index("jawOpen")


def lj_clips() -> list[Path]:
    clips = sorted(LJ.glob("*.wav"))
    if not clips:
        sys.exit(f"{LJ}: no LJ Speech clips (the shared data is absent)")
    return clips


def pct(x, q) -> float:
    return float(np.percentile(np.asarray(x) * 1000, q))


def run_latency(pipe, audio: np.ndarray, steps: int) -> dict:
    gen = StreamGenerator(pipe, steps=steps, seed=0)
    chunk_lat, frame_lat, emitted = [], [], 0
    t0 = time.monotonic()
    for i in range(0, len(audio), CHUNK):
        end = min(i + CHUNK, len(audio))
        arrives = t0 + end / SAMPLE_RATE
        now = time.monotonic()
        if arrives > now:
            time.sleep(arrives - now)
        out = gen.push(audio[i:end])
        done = time.monotonic()
        if len(out):
            chunk_lat.append(done - arrives)
            for f in range(emitted, emitted + len(out)):
                frame_lat.append(done - (t0 + (f + 1) * HOP_SAMPLES / SAMPLE_RATE))
            emitted += len(out)
    lag = time.monotonic() - (t0 + len(audio) / SAMPLE_RATE)
    gen.flush()
    return {"seconds": len(audio) / SAMPLE_RATE, "steps": steps, "lookahead_ms": gen.lookahead_samples / 16,
            "chunk_p50_ms": pct(chunk_lat, 50), "chunk_p95_ms": pct(chunk_lat, 95),
            "frame_p50_ms": pct(frame_lat, 50), "frame_p95_ms": pct(frame_lat, 95),
            "frame_max_ms": pct(frame_lat, 100), "final_lag_ms": lag * 1000, "frames_in_push": emitted}


def latency(a) -> None:
    torch.set_num_threads(1)
    pipe = EmoDiffusionPipeline.from_pretrained(DEFAULT_CHECKPOINT)
    audio = np.concatenate([load_audio(p, SAMPLE_RATE) for p in lj_clips()])[: int(a.seconds * SAMPLE_RATE)]
    rows = []
    for busy in ([False, True] if a.busy else [False]):
        proc = subprocess.Popen([sys.executable, "-c", "while True: sum(i * i for i in range(10000))"]) if busy else None
        try:
            time.sleep(0.5 if busy else 0)
            for steps in a.steps:
                r = run_latency(pipe, audio, steps)
                r["other_busy_process"] = busy
                r["loadavg"] = os.getloadavg()[0]
                rows.append(r)
                print(r, flush=True)
        finally:
            if proc is not None:
                proc.kill()
                proc.wait()
    lines = [f"Streaming latency: {rows[0]['seconds']:.0f} s of LJ Speech in 20 ms chunks at real-time pace, one torch "
             f"thread, {os.cpu_count()} CPUs shared with other jobs ({platform.machine()}); look-ahead "
             f"{rows[0]['lookahead_ms']:.0f} ms. Target: frame latency p95 <= look-ahead + 150 ms.", "",
             "| DDIM steps | other busy process | load avg | chunk latency p50 / p95 (ms) | frame latency p50 / p95 / max (ms) | lag at the end (ms) |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['steps']} | {'yes' if r['other_busy_process'] else 'no'} | {r['loadavg']:.1f} | "
                     f"{r['chunk_p50_ms']:.0f} / {r['chunk_p95_ms']:.0f} | {r['frame_p50_ms']:.0f} / "
                     f"{r['frame_p95_ms']:.0f} / {r['frame_max_ms']:.0f} | {r['final_lag_ms']:.0f} |")
    write(a.out, {"rows": rows, "command": " ".join(sys.argv)}, lines)


def quality(a) -> None:
    from emodiffusion.data.corpus import Corpus

    torch.set_num_threads(1)
    pipe = EmoDiffusionPipeline.from_pretrained(DEFAULT_CHECKPOINT)
    corpus = Corpus(a.corpus)
    recs = corpus.split("test")[:: max(1, len(corpus.split("test")) // a.clips)][: a.clips]
    gts = [corpus.load_blendshapes(r) for r in recs]
    audios = [corpus.load_audio(r) for r in recs]
    default = f"offline, the checkpoint's default ({pipe.settings.sampler} {pipe.settings.steps})"
    runs = {default: lambda x: pipe(x, SAMPLE_RATE, seed=0).values,
            f"offline, {a.steps} steps": lambda x: pipe(x, SAMPLE_RATE, seed=0, steps=a.steps).values,
            f"streamed, {a.steps} steps": lambda x: stream_frames(pipe, x, CHUNK, seed=0, steps=a.steps)}
    up, mo = list(DEFAULT_REGIONS.upper), list(DEFAULT_REGIONS.mouth)
    real = [load_audio(p, SAMPLE_RATE) for p in lj_clips()[: a.real_clips]]
    rows, jaws = {}, {}
    for name, fn in runs.items():
        t = time.time()
        preds = [fn(x)[: len(g)] for x, g in zip(audios, gts)]
        preds = [np.concatenate([p, np.repeat(p[-1:], len(g) - len(p), 0)]) for p, g in zip(preds, gts)]
        seqs = [fn(x) for x in real]
        jaws[name] = [y[:, JAW] for y in seqs]
        env_corr = [metrics.lip_sync(y, x)["env_corr"] for y, x in zip(seqs, real)]
        rows[name] = {"FBE": metrics.fbe(preds, gts), "mouth_FBE": metrics.fbe(preds, gts, mo),
                      "upper_FBE": metrics.fbe(preds, gts, up), "jaw_env_corr": float(np.mean(env_corr)),
                      "seconds": time.time() - t}
        print(name, rows[name], flush=True)
    stream_name, off_name = f"streamed, {a.steps} steps", f"offline, {a.steps} steps"
    agree = {n: float(np.mean([np.corrcoef(s, o)[0, 1] for s, o in zip(jaws[stream_name], jaws[n])]))
             for n in runs if n != stream_name}
    base = rows[off_name]["FBE"]
    lines = [f"Streamed against offline generation (shipped checkpoint, seed 0, look-ahead 200 ms, 20 ms chunks): "
             f"FBE on {len(recs)} clips of {a.corpus} (test split, every {max(1, 200 // a.clips)}th), jawOpen on "
             f"{len(real)} LJ Speech clips. One torch thread, {os.cpu_count()} shared CPUs.", "",
             "| generation | FBE | mouth FBE | upper FBE | FBE vs offline same steps | jawOpen-envelope corr (LJ) | jawOpen corr with streamed (LJ) |",
             "|---|---|---|---|---|---|---|"]
    for name, r in rows.items():
        lines.append(f"| {name} | {r['FBE']:.4f} | {r['mouth_FBE']:.4f} | {r['upper_FBE']:.4f} | "
                     f"{(r['FBE'] / base - 1) * 100:+.1f} % | {r['jaw_env_corr']:.3f} | "
                     f"{agree.get(name, 1.0):.3f} |")
    lines += ["", "The real-speech lip-sync AUC of streamed against offline generation: "
              "benchmarks/stream_lipsync.py (benchmarks/results/stream_lipsync.md)."]
    write(a.out, {"rows": rows, "jaw_agreement": agree, "clips": [r.id for r in recs],
                  "command": " ".join(sys.argv)}, lines)


def write(out: Path, result: dict, lines: list[str]) -> None:
    md = "\n".join(lines) + "\n"
    out.parent.mkdir(parents=True, exist_ok=True)
    fileio.write_json(out.with_suffix(".json"), result, overwrite=True)
    fileio.write_text(out.with_suffix(".md"), md, overwrite=True)
    print(md)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("latency")
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--steps", type=lambda s: [int(x) for x in s.split(",")], default=[2])
    p.add_argument("--busy", action="store_true")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/stream_latency"))
    p.set_defaults(fn=latency)
    q = sub.add_parser("quality")
    q.add_argument("--corpus", type=Path, required=True)
    q.add_argument("--clips", type=int, default=40)
    q.add_argument("--real-clips", type=int, default=32)
    q.add_argument("--steps", type=int, default=2)
    q.add_argument("--out", type=Path, default=Path("benchmarks/results/stream_quality"))
    q.set_defaults(fn=quality)
    a = ap.parse_args()
    a.fn(a)


if __name__ == "__main__":
    main()
