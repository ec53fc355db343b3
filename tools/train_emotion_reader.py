"""Train and measure the emotion reader (emodiffusion/models/emotion_reader.py); seeded, one thread.

    python tools/train_emotion_reader.py --corpus /work/synth2000 [--mode normalised] [--pitch praat] [--world-lj] [--track-hop 0.02]
        [--reference] [--f0-shift 6 --shift-copies 2] [--save emodiffusion/weights/default/emotion_reader]
        [--cache /tmp/emotion-reader-cache]

Training data: the synthetic corpus's train split and, with --world-lj, the LJ Speech clips in
../shared/data/real/speech/ljspeech (real neutral speech) re-synthesised with WORLD under each
emotion's cue profile (emodiffusion/data/world_prosody.py); LJ001-0025..0032 are held out.
``--f0-shift ST`` (absolute features, no reference) adds ``--shift-copies`` copies of every
training track with its F0 moved by a random offset per take in -ST..ST semitones (seeded):
speakers differ in F0 level more than emotions do, so the classifier is shown the same emotion
at other voice heights.
``--track-hop S``: the prosody tracks' step (ReaderConfig's, 20 ms, unless given; the reader
records it; 10 ms before 2026-12-24): docs/model.md, "The track step".
Measured: clip accuracy on the synthetic test split (held-out and seen voices, per language),
on the held-out WORLD clips, and on the real emotional clips in ../shared/data/real/emotional-speech
(evaluation only; never trained on) as counts: top-1 of the five with a class, arousal of the
five with a known arousal, and what is read for disgust. Prints one markdown table row.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emodiffusion import fileio  # noqa: E402
from emodiffusion.audio import prosody, prosody_features  # noqa: E402
from emodiffusion.audio.loading import SAMPLE_RATE, load_audio  # noqa: E402
from emodiffusion.data.corpus import Corpus  # noqa: E402
from emodiffusion.emotions import EMOTIONS, HIGH_AROUSAL  # noqa: E402
from emodiffusion.models.emotion_reader import EmotionReader, ReaderConfig, track_features  # noqa: E402

LJ_DIR = ROOT.parent / "shared" / "data" / "real" / "speech" / "ljspeech"
REAL_DIR = ROOT.parent / "shared" / "data" / "real" / "emotional-speech"
REAL_LABELS = {"angry1": "angry", "angry2": "angry", "fearful": "scared", "happy": "happy", "sad": "sad",
               "disgust": None}
LJ_HELD_OUT = {f"LJ001-00{i}" for i in range(25, 33)}
FPS = 25.0


def _cache_path(cache: Path, name: str, pitch: str, hop_s: float) -> Path:
    """The tracks' cache file: per pitch tracker, per version of the project's (a changed
    tracker gives new tracks), and per track step (the 10 ms files keep their old names)."""
    from emodiffusion.audio.pitch import VERSION

    step = "" if hop_s == prosody.HOP_S else f"_hop{round(hop_s * SAMPLE_RATE)}"
    return cache / f"{name}_{pitch}{VERSION if pitch == 'autocorrelation' else ''}{step}.npz"


def _tracks(cache: Path, name: str, items, pitch: str, hop_s: float):
    """{key: ProsodyTrack} for (key, audio-thunk) items, cached as one npz per pitch tracker and step (no pickle)."""
    path = _cache_path(cache, name, pitch, hop_s)
    if path.is_file():
        z = np.load(path, allow_pickle=False)
        keys = sorted({k.rsplit("/", 1)[0] for k in z.files})
        return {k: prosody.ProsodyTrack(z[f"{k}/f0"], z[f"{k}/energy"], z[f"{k}/tilt"], hop_s) for k in keys}
    out = {k: prosody.track(thunk(), SAMPLE_RATE, pitch=pitch, hop_s=hop_s) for k, thunk in items}
    arrays = {f"{k}/{f}": getattr(tr, f) for k, tr in out.items() for f in ("f0", "energy", "tilt")}
    with fileio.atomic_path(path, overwrite=True) as tmp:  # runs side by side write their own temporaries
        np.savez(tmp, **arrays)
    return out


def _label_at(rec, t: float):
    if rec.emotion_segments:
        f = int(t * FPS)
        for seg in rec.emotion_segments:
            if seg[0] <= f < seg[1]:
                return seg[2], float(seg[3])
    return rec.emotion, float(rec.intensity if rec.intensity is not None else 1.0)


def synth_data(corpus, tracks, cfg, split, use_reference):
    refs = {}
    if use_reference:  # the first neutral clip of each voice in this split (never the clip itself)
        for r in corpus.split(split):
            if r.emotion == "neutral" and not r.emotion_segments:
                refs.setdefault(r.speaker, []).append(r.id)
    X, Y, I, clip = [], [], [], []
    for r in corpus.split(split):
        if r.emotion is None:
            continue
        ref = None
        if use_reference:
            others = [c for c in refs.get(r.speaker, []) if c != r.id]
            ref = prosody.SpeakerStats.of(tracks[others[0]]) if others else None
        wins, x = track_features(tracks[r.id], cfg, ref)
        for (a, b), row in zip(wins, x):
            emo, inten = _label_at(r, (a + b) / 2)
            X.append(row)
            Y.append(EMOTIONS.index(emo))
            I.append(inten)
            clip.append(r.id)
    return np.array(X, np.float32), np.array(Y), np.array(I, np.float32), np.array(clip)


def world_lj(cache: Path, seed: int, pitch: str, hop_s: float):
    """{(clip, emotion): track} of WORLD renditions, and {clip: track} of the originals. The
    renditions' audio is cached too (float32 npz), so another pitch tracker needs no WORLD run."""
    from emodiffusion.data.world_prosody import WorldAnalysis

    clips = sorted(p.stem for p in LJ_DIR.glob("LJ*.wav"))
    if not clips:
        raise SystemExit(f"{LJ_DIR}: no LJ Speech clips (needed by --world-lj)")
    audio = {c: load_audio(LJ_DIR / f"{c}.wav", SAMPLE_RATE) for c in clips}
    originals = _tracks(cache, "lj_original", [(c, lambda c=c: audio[c]) for c in clips], pitch, hop_s)
    wav_path = cache / f"lj_world_seed{seed}_audio.npz"
    items = []
    if not _cache_path(cache, f"lj_world_seed{seed}", pitch, hop_s).is_file():
        if not wav_path.is_file():
            rng = np.random.default_rng(seed)
            for j, c in enumerate(clips):
                wa = WorldAnalysis(audio[c], SAMPLE_RATE)
                for k, e in enumerate(EMOTIONS):
                    inten = (0.5, 1.0)[(j + k) % 2]
                    y = wa.render(e, inten, rng)
                    items.append((f"{c}|{e}|{inten}", lambda y=y: y))
            with fileio.atomic_path(wav_path, overwrite=True) as tmp:
                np.savez(tmp, **{k: np.asarray(f(), np.float32) for k, f in items})
        z = np.load(wav_path, allow_pickle=False)  # every tracker reads the same (saved) samples
        items = [(k, lambda k=k: z[k]) for k in z.files]
    rendered = _tracks(cache, f"lj_world_seed{seed}", items, pitch, hop_s)
    return rendered, originals


def lj_data(rendered, originals, cfg, held_out: bool, use_reference: bool):
    X, Y, I, clip = [], [], [], []
    for key, tr in sorted(rendered.items()):
        c, e, inten = key.split("|")
        if (c in LJ_HELD_OUT) != held_out:
            continue
        ref = prosody.SpeakerStats.of(originals[c]) if use_reference else None
        _, x = track_features(tr, cfg, ref)
        X += list(x)
        Y += [EMOTIONS.index(e)] * len(x)
        I += [float(inten)] * len(x)
        clip += [key] * len(x)
    return np.array(X, np.float32), np.array(Y), np.array(I, np.float32), np.array(clip)


def shifted(tracks: dict, rng: np.random.Generator, semitones: float) -> dict:
    """The tracks with each take's F0 moved by one random offset in -semitones..semitones."""
    out = {}
    for k, tr in tracks.items():
        factor = 2.0 ** (rng.uniform(-semitones, semitones) / 12.0)
        out[k] = prosody.ProsodyTrack(f0=tr.f0 * factor, energy=tr.energy, tilt=tr.tilt, hop_s=tr.hop_s)
    return out


def train(X, Y, I, cfg, seed, epochs=60):
    torch.manual_seed(seed)
    gen = np.random.default_rng(seed)
    model = EmotionReader(cfg)
    model.set_normaliser(X)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3, weight_decay=1e-2)
    Xt, Yt, It = torch.from_numpy(X), torch.from_numpy(Y).long(), torch.from_numpy(I)
    model.train()
    for _ in range(epochs):
        order = torch.from_numpy(gen.permutation(len(X)))
        for b in range(0, len(order), 128):
            idx = order[b:b + 128]
            logits, inten = model(Xt[idx])
            loss = torch.nn.functional.cross_entropy(logits, Yt[idx]) + torch.nn.functional.mse_loss(inten, It[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
    return model.eval()


@torch.no_grad()
def clip_accuracy(model, X, Y, clip):
    probs = torch.softmax(model(torch.from_numpy(X))[0], -1).numpy()
    hits = []
    for c in np.unique(clip):
        sel = clip == c
        hits.append(int(probs[sel].mean(0).argmax() == np.bincount(Y[sel]).argmax()))
    return float(np.mean(hits)) if hits else float("nan"), len(hits)


def real_counts(model):
    rows = {}
    for name, label in REAL_LABELS.items():
        path = REAL_DIR / f"{name}.wav"
        if not path.is_file():
            raise SystemExit(f"{path}: missing (the real emotional clips are needed for the counts)")
        tr = model.read(load_audio(path, SAMPLE_RATE), SAMPLE_RATE, where=str(path))
        p = tr.probabilities.mean(0)
        arousal = float(sum(p[EMOTIONS.index(e)] for e in HIGH_AROUSAL))
        rows[name] = (label, EMOTIONS[int(p.argmax())], float(p.max()), arousal, float(tr.intensity.mean()))
    top1 = sum(r[1] == r[0] for r in rows.values() if r[0])
    ar = sum((r[3] > 0.5) == (r[0] in HIGH_AROUSAL) for r in rows.values() if r[0])
    return rows, top1, ar


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--corpus", required=True, help="the synthetic corpus (train and test splits)")
    ap.add_argument("--mode", default="normalised", choices=prosody_features.MODES)
    ap.add_argument("--pitch", default="autocorrelation", choices=prosody.PITCH_TRACKERS,
                    help="the F0 tracker (prosody.PITCH_TRACKERS; praat needs praat-parselmouth)")
    ap.add_argument("--track-hop", type=float, default=ReaderConfig.track_hop_s,
                    help="seconds between track frames (the reader records it; 0.01 for the readers before 2026-12-24)")
    ap.add_argument("--world-lj", action="store_true", help="add WORLD renditions of the LJ Speech clips")
    ap.add_argument("--no-synth", action="store_true", help="train on the WORLD clips only")
    ap.add_argument("--reference", action="store_true", help="levels re a neutral clip of the same voice")
    ap.add_argument("--smooth", type=int, default=7,
                    help="windows the read probabilities are averaged over (odd); 7 = 3.5 s, longer than a phrase's "
                         "declination, which a shorter span reads as an emotion change (docs/model.md)")
    ap.add_argument("--f0-shift", type=float, default=0.0, help="semitones: train on F0-shifted copies too")
    ap.add_argument("--shift-copies", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--epochs", type=int, default=60)
    ap.add_argument("--cache", default="/tmp/emotion-reader-cache", help="prosody tracks are cached here")
    ap.add_argument("--save", help="write the reader to this checkpoint stem")
    ap.add_argument("--force", action="store_true", help="overwrite --save")
    a = ap.parse_args(argv)
    if a.f0_shift < 0 or a.shift_copies < 1:
        ap.error("--f0-shift must be >= 0 and --shift-copies >= 1")
    if a.f0_shift > 0 and (a.mode != "absolute" or a.reference):
        # a whole-take shift cancels in features taken relative to the take, and would break the
        # tie between a take and its reference clip
        ap.error("--f0-shift: only with --mode absolute and without --reference")
    return a


def run(a: argparse.Namespace) -> dict:
    """Train one reader as ``a`` says and measure it: its accuracies, the real clips' readings and
    counts, and the model itself (``"model"``)."""
    torch.set_num_threads(1)
    t0 = time.time()
    cfg = ReaderConfig(mode=a.mode, smooth_windows=a.smooth, pitch=a.pitch, track_hop_s=a.track_hop)
    cfg.validate("--mode/--smooth/--pitch/--track-hop")
    cache = Path(a.cache)
    corpus = Corpus(a.corpus)
    recs = [r for s in ("train", "test") for r in corpus.split(s)]
    tracks = _tracks(cache, "synth_" + Path(a.corpus).name, [(r.id, lambda r=r: corpus.load_audio(r)) for r in recs],
                     a.pitch, a.track_hop)
    parts = []
    if not a.no_synth:
        parts.append(synth_data(corpus, tracks, cfg, "train", a.reference))
    lj_val = None
    if a.world_lj or a.no_synth:
        rendered, originals = world_lj(cache, a.seed, a.pitch, a.track_hop)
        parts.append(lj_data(rendered, originals, cfg, False, a.reference))
        lj_val = lj_data(rendered, originals, cfg, True, a.reference)
    rng = np.random.default_rng(a.seed + 1)
    train_ids = {r.id for r in corpus.split("train")}
    train_tracks = {k: v for k, v in tracks.items() if k in train_ids}  # the tracks' order: the seeded draws
    for _ in range(a.shift_copies if a.f0_shift > 0 else 0):
        if not a.no_synth:
            parts.append(synth_data(corpus, shifted(train_tracks, rng, a.f0_shift), cfg, "train", a.reference))
        if a.world_lj or a.no_synth:
            parts.append(lj_data(shifted(rendered, rng, a.f0_shift), originals, cfg, False, a.reference))
    X, Y, I = (np.concatenate([p[i] for p in parts]) for i in range(3))
    model = train(X, Y, I, cfg, a.seed, a.epochs)
    Xs, Ys, _, cs = synth_data(corpus, tracks, cfg, "test", a.reference)
    held = {r.id for r in corpus.split("test") if (r.extra or {}).get("voice_held_out")}
    lang = {r.id: r.language for r in corpus.split("test")}
    sel = np.array([c in held for c in cs])
    acc_held, n_held = clip_accuracy(model, Xs[sel], Ys[sel], cs[sel])
    acc_seen, n_seen = clip_accuracy(model, Xs[~sel], Ys[~sel], cs[~sel])
    per_lang = {}
    for lg in sorted(set(lang.values())):
        m = np.array([lang[c] == lg for c in cs]) & sel
        per_lang[lg] = clip_accuracy(model, Xs[m], Ys[m], cs[m])[0]
    lj_acc = clip_accuracy(model, *[lj_val[i] for i in (0, 1, 3)])[0] if lj_val else float("nan")
    rows, top1, ar = real_counts(model)
    return {"model": model, "windows": len(X), "seconds": time.time() - t0, "held_out": acc_held,
            "n_held_out": n_held, "seen": acc_seen, "n_seen": n_seen, "per_language": per_lang, "world_lj": lj_acc,
            "real": rows, "real_top1": top1, "real_arousal": ar}


def main(argv=None) -> int:
    a = parse_args(argv)
    r = run(a)
    model, rows, top1, ar, acc_held = r["model"], r["real"], r["real_top1"], r["real_arousal"], r["held_out"]
    print(f"training windows {r['windows']}; {r['seconds']:.0f} s")
    for name, (label, read, p, arousal, inten) in rows.items():
        print(f"  {name}: label {label or '(no class)'}, read {read} {p:.2f}, arousal {arousal:.2f}, intensity {inten:.2f}")
    print("| mode | training | reference | synth test, held-out voices | seen voices | held-out voices per language "
          "| WORLD LJ held out | real top-1 (of 5) | real arousal (of 5) | disgust read as |")
    train_desc = "+".join((["synth"] if not a.no_synth else []) + (["WORLD-LJ"] if (a.world_lj or a.no_synth) else []))
    if a.f0_shift > 0:
        train_desc += f", F0 shifted +-{a.f0_shift:g} st x{a.shift_copies}"
    langs = ", ".join(f"{k} {v:.2f}" for k, v in r["per_language"].items())
    print(f"| {a.mode} | {train_desc} | {'yes' if a.reference else 'no'} | {acc_held:.3f} ({r['n_held_out']}) "
          f"| {r['seen']:.3f} ({r['n_seen']}) | {langs} | {r['world_lj']:.3f} | {top1}/5 | {ar}/5 | {rows['disgust'][1]} |")
    if a.save:
        extra = {"trained_by": "tools/train_emotion_reader.py " + " ".join(argv if argv is not None else sys.argv[1:]),
                 "synth_test_held_out_voices": acc_held, "real_top1_of_5": top1, "real_arousal_of_5": ar}
        model.save(a.save, extra=extra, overwrite=a.force)
        print(f"saved {a.save}.safetensors")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
