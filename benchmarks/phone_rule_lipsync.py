"""How well does pocketsphinx's phone recogniser alone place the mouth? (the reason for ``model.audio.phones``)

    .venv/bin/python benchmarks/phone_rule_lipsync.py [--corpus /work/mixed2000] \\
        [--out benchmarks/results/phone_rule_lipsync]

No model: each clip is decoded by the recogniser (``audio.phones.phone_posteriors``, no transcript)
and a fixed rule makes the mouth: jawOpen is 1 on open vowels, 0 on bilabials and silence, 0.5
otherwise; mouthFunnel is 1 on rounded vowels, 0 on spread ones, 0.5 otherwise (each weighted by
the frame's posteriors). Scored with the real-speech lip-sync contrasts (emodiffusion.lipsync) on
the 33 real clips, and with ``--corpus`` on the English clips of each engine (eSpeak's test split;
Festival's and flite's every split, voices the eSpeak-only corpora never had), aligned as the real
clips are.
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import sys
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from emodiffusion import fileio  # noqa: E402
from emodiffusion import lipsync as L  # noqa: E402
from emodiffusion.audio.phones import PHONES, phone_posteriors  # noqa: E402
from synthetic_lipsync import align_all, corpus_clips  # noqa: E402

OPEN = [PHONES.index(p) for p in L.OPEN_VOWELS]
SHUT = [PHONES.index(p) for p in L.BILABIALS] + [PHONES.index("SIL")]
ROUND = [PHONES.index(p) for p in L.ROUNDED]
SPREAD = [PHONES.index(p) for p in L.SPREAD]
FUNNEL = L.channel_index("mouthFunnel")


class PhoneRule:
    name = "phone recogniser + fixed rule"

    def predict(self, audio, frames, *, record=None, seed=0):
        p = phone_posteriors(audio, frames)
        y = np.zeros((frames, 51))
        o, c, r, s = (p[:, i].sum(1) for i in (OPEN, SHUT, ROUND, SPREAD))
        y[:, L.JAW_OPEN] = o + 0.5 * (1 - o - c)
        y[:, FUNNEL] = r + 0.5 * (1 - r - s)
        return y


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--corpus", type=Path, default=None, help="a synthetic corpus with eSpeak, Festival and flite clips")
    p.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "real" / "speech")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "phone_rule_lipsync")
    a = p.parse_args(argv)
    from emodiffusion.data.corpus import Corpus
    from emodiffusion.data.synth.engines import parse_engines
    from emodiffusion.phone_alignment import AlignmentCache

    load_before = os.getloadavg()[0]
    rule = PhoneRule()
    real = L.aligned_clips(a.data, ROOT / "benchmarks" / "results" / "real_speech_alignments")
    rows = {"real speech": (len(real), L.run_benchmark(rule, real, conditions=("clean",))["clean"])}
    if a.corpus is not None:
        corpus = Corpus(a.corpus)
        for engine, splits in (("espeak", ["test"]), ("festival", ["train", "val", "test"]), ("flite", ["train", "val", "test"])):
            clips, _ = corpus_clips(corpus, splits, parse_engines(engine))
            clips, _ = align_all(clips, AlignmentCache(a.corpus / "alignments", L.EXTRA_PRONUNCIATIONS))
            rows[f"{engine} ({', '.join(splits)})"] = (len(clips), L.score([rule.predict(c.audio, c.frames) for c in clips], clips))
    command = "python benchmarks/phone_rule_lipsync.py " + shlex.join(argv if argv is not None else sys.argv[1:])
    meta = {"command": command, "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
            "load_average_1min": {"before": load_before, "after": os.getloadavg()[0]}}
    lines = ["# The phone recogniser alone, through a fixed rule", "",
             f"Made by `{command}` on {meta['date']} ({meta['machine']}; load average {load_before:.1f} before, "
             f"{meta['load_average_1min']['after']:.1f} after). Lag-0 AUC open vs closure+silence / open vs bilabial / "
             "rounded vs spread (best lag of each).", "", "| speech | clips | AUCs |", "|---|---|---|"]
    for k, (n, r) in rows.items():
        lines.append(f"| {k} | {n} | " + " / ".join(f"{r[c.name]['lag0']:.3f}" for c in L.CONTRASTS)
                     + " (" + ", ".join(f"{r[c.name]['best_lag']:+d}" for c in L.CONTRASTS) + ") |")
    fileio.write_result_files(a.out, {"meta": meta, "rows": {k: {"clips": n, "result": r} for k, (n, r) in rows.items()}},
                              "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
