"""The synthetic corpus generator: plan every clip from the seed, render in fresh processes.

Voices: eSpeak NG speaks every language; Festival and flite voices (``engines.py``) speak the
English clips when selected (``SynthConfig.engines``), taking turns with eSpeak.

Reproducibility: eSpeak keeps state between calls within a process, so the clips are cut into
fixed blocks (by index, whatever the number of workers) and every block is rendered by a fresh
process (``maxtasksperchild=1``) in the same call order. Same seed -> byte-identical corpus.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from emodiffusion import fileio
from emodiffusion.data.corpus import ClipRecord, CorpusWriter, FPS, SPLITS
from emodiffusion.data.synth import engines, prosody
from emodiffusion.data.synth.clip import ClipSpec, render_clip
from emodiffusion.data.synth.sentences import LANGUAGES, draw_phrases
from emodiffusion.emotions import EMOTIONS

GENERATOR = "emodiffusion.data.synth"
GENERATOR_VERSION = 2  # 2: the engine and its voice recorded per clip (extra.engine, extra.voice)
BLOCK = 50              # clips per fresh process
SPLIT_SHARES = {"val": 0.1, "test": 0.1}  # the rest is train
CHANGE_EVERY = 10       # one clip in this many changes emotion part way through
DEFAULT_LANGUAGES = ("en", "cmn", "es", "de")
CELLS = tuple((e, i) for e in EMOTIONS for i in prosody.INTENSITIES)  # balanced label cells


@dataclass(frozen=True)
class SynthConfig:
    clips: int = 2000
    seed: int = 0
    languages: tuple[str, ...] = DEFAULT_LANGUAGES
    duration: float = 4.0
    engines: tuple[str, ...] = ("espeak",)  # the CLI's default is every installed engine
    skip_voices: tuple[str, ...] = ()        # "engine:voice" left out (not installed here)

    def voices(self, engine: str, held_out: bool) -> tuple[str, ...]:
        """The engine's voices for held-out or seen clips (its training voices when it has no
        held-out one left)."""
        keep = [v for v in engines.voices_of(engine) if f"{engine}:{v}" not in self.skip_voices]
        mine = tuple(v for v in engines.voices_of(engine, held_out=held_out) if v in keep)
        return mine or tuple(v for v in engines.voices_of(engine, held_out=False) if v in keep)

    def check(self) -> None:
        if self.clips < 1:
            raise ValueError(f"--clips must be at least 1, got {self.clips}")
        if not 1.0 <= self.duration <= 20.0:
            raise ValueError(f"--duration must be within 1..20 s, got {self.duration}")
        unknown = [lang for lang in self.languages if lang not in LANGUAGES]
        if unknown or not self.languages:
            raise ValueError(f"--languages: unknown {', '.join(unknown) or '(none given)'}; "
                             f"known: {', '.join(LANGUAGES)}")
        if len(set(self.languages)) != len(self.languages):
            raise ValueError(f"--languages lists a language twice: {', '.join(self.languages)}")
        engines.parse_engines(",".join(self.engines))
        for engine in self.engines:
            if not self.voices(engine, False):
                raise ValueError(f"--engines {engine}: none of its training voices is left "
                                 f"(skipped: {', '.join(self.skip_voices)})")
        others = [lang for lang in self.languages if lang != "en"]
        if "espeak" not in self.engines and others:
            raise ValueError(f"--engines {','.join(self.engines)} speak only en; --languages {','.join(others)} "
                             "needs espeak too")


def split_sizes(n: int) -> dict[str, int]:
    val = int(round(n * SPLIT_SHARES["val"]))
    test = int(round(n * SPLIT_SHARES["test"]))
    return {"train": n - val - test, "val": val, "test": test}


def plan_corpus(config: SynthConfig) -> list[ClipSpec]:
    """Every clip's spec, from the seed alone.

    Within each split, clip j takes label cell j mod 18 (emotion x intensity) and language
    (j + j // 18) mod L: labels and languages are each balanced to within one clip, and a
    cell moves to the next language on every round of 18. Train and val use the training voices; half the test clips use held-out voices.
    English clips take the selected engines in turn (per split and held-out status); with eSpeak
    alone the plan is the one generator version 1 made.
    Each clip reserves its own phrases, drawn without replacement, so no text is shared.
    """
    config.check()
    rng = np.random.default_rng(config.seed)
    sizes = split_sizes(config.clips)
    per_clip_phrases = max(2, math.ceil(config.duration / 1.5) + 1)
    slots: list[tuple[str, int]] = []
    languages: list[str] = []
    for split in SPLITS:
        offset = len(slots)  # continue the language cycle across splits: balanced overall too
        slots += [(split, j) for j in range(sizes[split])]
        languages += [config.languages[(offset + j + j // len(CELLS)) % len(config.languages)]
                      for j in range(sizes[split])]
    pools = {}
    for lang in config.languages:  # fixed order: the pools depend on the seed only
        need = languages.count(lang) * per_clip_phrases
        pools[lang] = iter(draw_phrases(lang, need, rng))
    cell_order = {s: rng.permutation(len(CELLS)) for s in SPLITS}
    turns: dict[tuple[str, bool], int] = {}
    specs = []
    for index, ((split, j), lang) in enumerate(zip(slots, languages)):
        emotion, intensity = CELLS[cell_order[split][j % len(CELLS)]]
        held_out = split == "test" and j % 2 == 1
        engine = "espeak"
        if lang == "en":
            turn = turns.get((split, held_out), 0)
            turns[(split, held_out)] = turn + 1
            engine = config.engines[turn % len(config.engines)]
        variants = config.voices(engine, held_out)
        variant = variants[int(rng.integers(len(variants)))]
        first_emotion = first_intensity = None
        if index % CHANGE_EVERY == CHANGE_EVERY - 1:
            others = [e for e in EMOTIONS if e != emotion]
            first_emotion = others[int(rng.integers(len(others)))]
            first_intensity = float(prosody.INTENSITIES[int(rng.integers(len(prosody.INTENSITIES)))])
        phrases = tuple(next(pools[lang]) for _ in range(per_clip_phrases))
        specs.append(ClipSpec(
            clip_id=f"synth_{index:05d}", split=split, language=lang, variant=variant, emotion=emotion,
            intensity=float(intensity), phrases=phrases, target_duration=config.duration,
            seed=int(rng.integers(2 ** 62)), first_emotion=first_emotion, first_intensity=first_intensity,
            engine=engine,
        ))
    return specs


def render_block(args: tuple[list[ClipSpec], str, bool]) -> list[dict]:
    """Render and write one block of clips (runs in a fresh worker process)."""
    specs, root, overwrite = args
    root_path = Path(root)
    records = []
    for spec in specs:
        clip = render_clip(spec)
        rec = ClipRecord(
            id=spec.clip_id, audio=f"audio/{spec.clip_id}.wav", blendshapes=f"blendshapes/{spec.clip_id}.npy",
            fps=FPS, frames=int(clip.blendshapes.shape[0]), duration=len(clip.audio) / 16000.0,
            split=spec.split, emotion=spec.emotion, intensity=spec.intensity, speaker=spec.speaker,
            language=spec.language, text=clip.text, source=f"{GENERATOR} v{GENERATOR_VERSION}",
            emotion_segments=[s.to_json() for s in clip.schedule] if len(clip.schedule) > 1 else None,
            extra={"voice_held_out": spec.variant in engines.voices_of(spec.engine, held_out=True),
                   "phrases": clip.phrases_used, "engine": spec.engine, "voice": spec.voice},
        )
        fileio.write_wav(root_path / rec.audio, clip.audio, 16000, overwrite=overwrite)
        fileio.write_npy(root_path / rec.blendshapes, clip.blendshapes, overwrite=overwrite)
        records.append(rec.to_json())
    return records


def _context():
    methods = mp.get_all_start_methods()
    # forkserver/spawn start each worker from a clean interpreter: no eSpeak state inherited.
    return mp.get_context("forkserver" if "forkserver" in methods else "spawn")


def generate_corpus(out: str | Path, config: SynthConfig, *, workers: int = 2, overwrite: bool = False,
                    progress=None) -> dict:
    """Write the corpus to ``out``; returns a summary (counts, seconds)."""
    if workers < 1:
        raise ValueError(f"--workers must be at least 1, got {workers}")
    start = time.perf_counter()
    specs = plan_corpus(config)
    found, found_missing = engines.available(config.engines)
    needed = sorted({(s.engine, s.variant) for s in specs if s.engine != "espeak"})
    absent = [f"{e} voice {v}" for e, v in needed if v not in found.get(e, ())]
    if absent:
        raise ValueError(f"--engines: {', '.join(absent)} not installed here; "
                         f"{' / '.join(found_missing)}")
    writer = CorpusWriter(
        out, name="synthetic emotional talking faces", overwrite=overwrite,
        generator={"name": GENERATOR, "version": GENERATOR_VERSION, "seed": config.seed,
                   "clips": config.clips, "languages": list(config.languages), "duration": config.duration,
                   "train_voices": list(prosody.TRAIN_VARIANTS), "test_only_voices": list(prosody.TEST_VARIANTS),
                   "engines": list(config.engines), "skipped_voices": list(config.skip_voices),
                   "engine_voices": {e: {"train": list(engines.voices_of(e, held_out=False)),
                                         "test_only": list(engines.voices_of(e, held_out=True))}
                                     for e in config.engines}},
    )
    blocks = [(specs[i:i + BLOCK], str(writer.root), overwrite) for i in range(0, len(specs), BLOCK)]
    done = 0
    with _context().Pool(processes=min(workers, len(blocks)), maxtasksperchild=1) as pool:
        for records in pool.imap(render_block, blocks, chunksize=1):  # imap keeps the plan's order
            for d in records:
                writer.add_record(ClipRecord.from_json(d, where=f"worker record {d.get('id')}"))
            done += len(records)
            if progress:
                progress(done, len(specs))
    writer.close()
    recs = writer.records
    return {
        "out": str(writer.root), "clips": len(recs), "seconds": time.perf_counter() - start,
        "audio_hours": sum(r.duration for r in recs) / 3600.0,
        "splits": {s: sum(r.split == s for r in recs) for s in SPLITS},
        "languages": {lang: sum(r.language == lang for r in recs) for lang in config.languages},
        "engines": {e: sum(r.extra.get("engine") == e for r in recs) for e in config.engines},
        "emotion_changes": sum(r.emotion_segments is not None for r in recs),
        "mean_duration": float(np.mean([r.duration for r in recs])),
    }
