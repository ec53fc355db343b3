"""The speed table: 10 s of speech through the project and its references, in one run.

    nice -n 10 .venv/bin/python benchmarks/speed_table.py [--runs 3] [--threads N] [--seconds 10]
        [--doc docs/results.md] [--out benchmarks/results/speed_table.json] [--also NAME=FOLDER --note TEXT]

Rows (all on animate_speed's 10-s test signal, random weights except the shipped checkpoint):
EmoDiffusion at its default settings (the shipped pipeline.json: the sampler and steps chosen by
benchmarks/sampler_quality.py), each ``--also`` pipeline folder at its own settings (with and without the emotion reader),
the same under bf16 autocast (not exact: docs/inference.md), and at DDIM 50; the paper-size denoisers (configs/paper.json: 9 layers, d = 256, n = 1)
with the mel front end at DDIM 50, as configured (joint attention) and with
``denoiser.audio_attention = "audio_only"`` (its audio keys/values cached per window); the in-project baselines at their default configs; and
wav2vec2-large-xlsr-53's forward pass (transformers builds it from a config, nothing is
downloaded), the paper's frozen encoder, as the reference. The rows are timed in rounds (each
round times every row once) and the median per row is kept, so a change of load during the run
touches all rows alike. Ratios are to the reference's fastest run, over the rounds and ``--runs``
more runs back to back after them: a 1.2 GB model, its time on the 2-core dev machine swung from
2.3 to 6.7 s across one session's runs of this script (slowest when it ran between the other rows)
while the small rows held still, so its fastest run is its least disturbed one, and a ratio to it
can only be too high, never flattering. Writes the JSON and replaces the
"## Speed" section of ``--doc`` (the rest of the file is kept).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shlex
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from emodiffusion import fileio
from emodiffusion.pipeline import DEFAULT_CHECKPOINT, EmoDiffusionPipeline, PipelineSettings
from emodiffusion.threads import available_cores, default_threads
from animate_speed import test_signal
from mouth_designs import parse_named

SECTION = "## Speed"
# the rows issue 14's targets name (the default is the first row)
DDIM50_ROW = "EmoDiffusion, DDIM 50"
PAPER_ROW = "paper-size denoisers (9 layers, d = 256), mel, DDIM 50"


def wav2vec2_large_xlsr():
    """wav2vec2-large-xlsr-53's architecture with random weights (its published config's sizes)."""
    from transformers import Wav2Vec2Config, Wav2Vec2Model

    cfg = Wav2Vec2Config(hidden_size=1024, num_hidden_layers=24, num_attention_heads=16, intermediate_size=4096,
                         feat_extract_norm="layer", do_stable_layer_norm=True, conv_bias=True,
                         feat_proj_dropout=0.0, hidden_dropout=0.0, attention_dropout=0.0, layerdrop=0.0,
                         mask_time_prob=0.0)
    torch.manual_seed(0)
    return Wav2Vec2Model(cfg).eval()


def paper_size_pipeline(audio_attention: str = "joint") -> EmoDiffusionPipeline:
    from emodiffusion.models.config import ModelConfig
    from emodiffusion.models.emodiffusion import EmoDiffusion

    paper = json.loads(Path("configs/paper.json").read_text())["model"]
    paper["audio"] = {"kind": "mel", "out_dim": paper["audio"]["out_dim"]}  # the mel front end, not wav2vec2
    paper["denoiser"]["audio_attention"] = audio_attention
    torch.manual_seed(0)
    model = EmoDiffusion(ModelConfig.from_json(paper, where="configs/paper.json").validate())
    return EmoDiffusionPipeline(model, PipelineSettings(window_frames=100, overlap_frames=25, steps=50))


def real_speech(samples: int) -> np.ndarray | None:
    """``samples`` of LJ001-0001 repeated (../shared), or None where the clip is absent."""
    path = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "speech" / "ljspeech" / "LJ001-0001.wav"
    if not path.is_file():
        return None
    from emodiffusion.audio.loading import load_audio

    clip = load_audio(path, 16000)
    return np.tile(clip, samples // len(clip) + 1)[:samples]


def bf16(pipe, audio):
    with torch.autocast("cpu", dtype=torch.bfloat16):
        return pipe(audio, 16000, seed=0)


def build_rows(audio: np.ndarray, checkpoint: Path, also: list[tuple[str, Path]] = ()) -> list[tuple[str, object]]:
    from emodiffusion.models.baselines.registry import BASELINES, build_baseline

    pipe = EmoDiffusionPipeline.from_pretrained(checkpoint)
    s = pipe.settings
    paper, paper_cached = paper_size_pipeline(), paper_size_pipeline("audio_only")
    tensor = torch.from_numpy(audio)[None]
    rows = [
        (f"EmoDiffusion, default ({s.sampler} {s.steps}; benchmarks/sampler_quality.py's choice)", lambda: pipe(audio, 16000, seed=0)),
        ("the same without reading the emotion (read_emotion=False; animate reads it to print it)",
         lambda: pipe(audio, 16000, seed=0, read_emotion=False)),
    ]
    real = real_speech(len(audio))
    if real is not None:
        rows.append(("EmoDiffusion, default, on 10 s of real speech (LJ001-0001 repeated)",
                     lambda: pipe(real, 16000, seed=0)))
    for name, folder in also:  # other trained pipelines, each at its own settings
        other = EmoDiffusionPipeline.from_pretrained(folder)
        o = other.settings
        rows += [(f"{name} ({o.sampler} {o.steps})", lambda other=other: other(audio, 16000, seed=0)),
                 (f"{name} ({o.sampler} {o.steps}), without reading the emotion",
                  lambda other=other: other(audio, 16000, seed=0, read_emotion=False)),
                 (f"{name}, DDIM 50", lambda other=other: other(audio, 16000, seed=0, sampler="ddim", steps=50))]
    rows += [
        (f"EmoDiffusion, {s.sampler} {s.steps} under bf16 autocast (not exact)", lambda: bf16(pipe, audio)),
        (DDIM50_ROW, lambda: pipe(audio, 16000, seed=0, sampler="ddim", steps=50)),
        (PAPER_ROW, lambda: paper(audio, 16000, seed=0)),
        ("the same with audio-only attention (audio keys/values cached), DDIM 50",
         lambda: paper_cached(audio, 16000, seed=0)),
    ]
    for name in BASELINES:
        torch.manual_seed(0)
        model = build_baseline(name).eval()
        rows.append((f"{name}-style baseline (default config)",
                     lambda model=model: model.generate(tensor, generator=torch.Generator().manual_seed(0))))
    w2v = wav2vec2_large_xlsr()
    rows.append(("wav2vec2-large-xlsr-53 forward (reference)", lambda: w2v(tensor)))
    return rows


def replace_section(text: str, section: str) -> str:
    """``text`` with its "## Speed" section replaced by ``section`` (inserted before "## Discussion"
    or appended when absent); every other section kept."""
    pattern = re.compile(rf"^{re.escape(SECTION)}\n.*?(?=^## |\Z)", re.S | re.M)
    if pattern.search(text):
        return pattern.sub(lambda _: section, text, count=1)
    m = re.search(r"^## Discussion", text, re.M)
    if m:
        return text[:m.start()] + section + text[m.start():]
    return text.rstrip("\n") + "\n\n" + section


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def targets(ratios: list[float]) -> dict:
    """Issue 14's "done when" on the ratios of (default, DDIM 50, paper-size) to the reference.
    "DDIM 50 within 1.5x of that" is read both ways: of the 1/40 budget, and of the reference."""
    default, ddim50, paper = ratios
    return {"default <= 1/40 of the reference": default <= 1 / 40,
            "DDIM 50 <= 1.5/40 of the reference": ddim50 <= 1.5 / 40,
            "DDIM 50 <= 1.5 x the reference": ddim50 <= 1.5,
            "paper-size denoisers at DDIM 50 < the reference": paper < 1.0}


def render(result: dict) -> str:
    rows = result["rows"]
    fastest = "reference_seconds" in result  # results written before the fastest-run rule hold a median
    ref = result["reference_seconds"] if fastest else rows[result["reference"]]["seconds_median"]
    ls, le = result["load_average_start"], result["load_average_end"]
    # the end's load counts this run's own threads: take them off before judging what others did
    half = 0.5 * result.get("cores", 2)
    busy = ls[0] > half or le[0] - result.get("threads", 0) > half
    lines = [SECTION, "",
             f"Made by `python benchmarks/speed_table.py --runs {result['rounds']}"
             + "".join(f" --also {shlex.quote(x)}" for x in result.get("also", []))
             + (f" --note {shlex.quote(result['note'])}" if result.get("note") else "")
             + (f" --threads {result['threads']}" if result.get("threads_given") else "") + f"` on {result['date']}: "
             f"{result['audio_seconds']:g} s of speech (benchmarks/animate_speed.py's test signal); median of "
             f"{result['rounds']} rounds after a warm-up; "
             + (f"ratios to the reference's fastest run, in the rounds or {result['rounds']} more back to back "
                f"({ref:.3f} s; its median in the rounds {rows[result['reference']]['seconds_median']:.3f} s). "
                if fastest else "ratios to the reference's median. ")
             + f"{result['machine']}; load average {ls[0]:.2f} at the start, "
             f"{le[0]:.2f} at the end" + (f" (this run's own {result['threads']} thread(s) included)" if "threads" in result else "") + (" (a busy machine: seconds are inflated, the ratios less so)" if busy else "")
             + ". Random weights except the shipped checkpoint's rows.", "",
             "| | seconds | x wav2vec2 forward |", "|---|---|---|"]
    lines += [f"| {k} | {r['seconds_median']:.3f} | {r['seconds_median'] / ref:.4f} (1/{ref / r['seconds_median']:.0f}) |"
              if k != result["reference"] or not fastest else f"| {k} | {ref:.3f} (fastest run) | 1.0000 (1/1) |"
              for k, r in rows.items()]
    if result.get("note"):
        lines += ["", result["note"]]
    first = rows[next(iter(rows))].get("seconds_all")
    reference_all = rows[result["reference"]].get("seconds_all", []) + result.get("reference_back_to_back", [])
    lines += [] if not (first and reference_all) else ["", f"The spread, run to run: the default row took {min(first):.3f} to {max(first):.3f} s over the rounds, "
              f"the reference {min(reference_all):.3f} to {max(reference_all):.3f} s."]
    lines += ["", "Targets (issue 14): " + "; ".join(f"{k}: {'met' if v else 'NOT met'}" for k, v in result["targets"].items())
              + ".", ""]
    return "\n".join(lines) + "\n"


@torch.no_grad()
def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    p.add_argument("--runs", type=int, default=3, help="rounds (each row timed once per round, after a warm-up)")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: emodiffusion.threads.default_threads)")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--doc", type=Path, default=Path("docs/results.md"))
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/speed_table.json"))
    p.add_argument("--also", action="append", default=[], metavar="NAME=FOLDER",
                   help="time another pipeline folder beside the shipped one (repeatable)")
    p.add_argument("--note", default="", help="a sentence naming what the --also rows are (printed under the table)")
    p.add_argument("--from-json", type=Path, default=None, help="re-render the section from an earlier run's JSON (no timing)")
    a = p.parse_args(argv)
    if a.from_json is not None:
        result = json.loads(a.from_json.read_text())
    else:
        result = measure(a)
        fileio.write_json(a.out, result, overwrite=True)
    section = render(result)
    fileio.write_text(a.doc, replace_section(a.doc.read_text() if a.doc.exists() else "", section), overwrite=True)
    print(section)
    return 0


def measure(a) -> dict:
    threads = a.threads or default_threads()
    torch.set_num_threads(threads)
    load_start = os.getloadavg()
    audio = test_signal(a.seconds)
    also = [(name, Path(folder)) for name, folder in parse_named(a.also, "--also").items()]
    for name, folder in also:
        if not folder.is_dir():
            raise SystemExit(f"--also {name}: {folder}: no such pipeline folder")
    rows = build_rows(audio, a.checkpoint, also)
    times: dict[str, list[float]] = {name: [] for name, _ in rows}
    for name, fn in rows:
        fn()  # warm-up
    for _ in range(a.runs):
        for name, fn in rows:
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    ref_name = rows[-1][0]
    med = {k: statistics.median(v) for k, v in times.items()}
    back_to_back = []
    for _ in range(a.runs):
        t0 = time.perf_counter()
        rows[-1][1]()
        back_to_back.append(time.perf_counter() - t0)
    ref = min(times[ref_name] + back_to_back)  # its least disturbed run (see the docstring)
    names = [n for n, _ in rows]
    machine = f"{cpu_name()}, {available_cores()} cores, {threads} torch thread(s); torch {torch.__version__}"
    return {"audio_seconds": a.seconds, "rounds": a.runs, "machine": machine, "threads": threads, "threads_given": a.threads is not None, "cores": available_cores(),
            "load_average_start": load_start, "load_average_end": os.getloadavg(),
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "rows": {k: {"seconds_median": med[k], "seconds_all": times[k], "ratio_to_reference": med[k] / ref} for k in names},
            "reference": ref_name, "reference_seconds": ref, "reference_back_to_back": back_to_back,
            "reference_rule": "fastest run, rounds and back to back", "also": a.also, "note": a.note, "targets": targets([med[names[0]] / ref, med[DDIM50_ROW] / ref, med[PAPER_ROW] / ref])}


if __name__ == "__main__":
    raise SystemExit(main())
