"""Turn a finished training run into a pipeline folder (what ``animate --checkpoint`` loads).

    .venv/bin/python tools/package_checkpoint.py RUN_DIR OUT_DIR \\
        --corpus synth/ --command "emodiffusion train all ..." [--force]

RUN_DIR is the run's ``train.out_dir``. The training window (``data.max_frames``) is saved with
the model; only a run trained before that was needs ``--window``. Windows overlap by a quarter
of their length (``timing.default_overlap``) unless ``--overlap`` says otherwise. ``--settings-from
DIR`` takes the sampling settings (sampler, steps, temperature, guidance, silence gate) of another
pipeline folder, e.g. the shipped one, so a new model is measured as it would ship; and with
``--reader-from DIR`` that folder's emotion reader goes along.
"""

from __future__ import annotations

import argparse
import datetime
from dataclasses import fields
from pathlib import Path

from emodiffusion import fileio
from emodiffusion.pipeline import EmoDiffusionPipeline
from emodiffusion.pipeline_settings import PIPELINE_JSON, PipelineSettings, read_settings

# what --settings-from takes: every setting but the model's own windows and the record of its training
SAMPLING_KEYS = tuple(f.name for f in fields(PipelineSettings)
                      if f.name not in ("window_frames", "overlap_frames", "trained_on"))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir", type=Path)
    p.add_argument("out_dir", type=Path)
    p.add_argument("--window", type=int, default=None, help="the training window, for runs that did not save it")
    p.add_argument("--overlap", type=int, default=None, help="crossfade frames between windows (default: window / 4)")
    p.add_argument("--corpus", default="")
    p.add_argument("--command", default="")
    p.add_argument("--settings-from", type=Path, default=None, help="a pipeline folder whose sampling settings to use")
    p.add_argument("--reader-from", type=Path, default=None, help="a pipeline folder whose emotion reader to include")
    p.add_argument("--force", action="store_true")
    a = p.parse_args(argv)
    trained_on = {"corpus": a.corpus, "command": a.command, "packaged": datetime.date.today().isoformat()}
    sampling = {}
    if a.settings_from is not None:
        if not (a.settings_from / PIPELINE_JSON).exists():
            raise SystemExit(f"--settings-from {a.settings_from}: no {PIPELINE_JSON} there")
        given = read_settings(a.settings_from)
        sampling = {k: getattr(given, k) for k in SAMPLING_KEYS}
    pipe = EmoDiffusionPipeline.from_run(a.run_dir, window_frames=a.window, overlap_frames=a.overlap,
                                         trained_on=trained_on, **sampling)
    reader_files = {}
    if a.reader_from is not None:
        from emodiffusion.models.emotion_reader import FILE_STEM, EmotionReader

        pipe.reader = EmotionReader.load(a.reader_from / FILE_STEM)
        # its own files, with the sidecar's training command and accuracies, read before anything
        # is written: --reader-from may be OUT_DIR itself (a new model into the shipped folder)
        reader_files = {FILE_STEM + s: (a.reader_from / (FILE_STEM + s)).read_bytes() for s in (".safetensors", ".json")}
    out = pipe.save_pretrained(a.out_dir, overwrite=a.force)
    for name, data in reader_files.items():
        fileio.write_bytes(out / name, data, overwrite=True)
    size = sum(f.stat().st_size for f in out.iterdir())
    print(f"wrote {out} ({size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
