"""Turn a finished training run into a pipeline folder (what ``animate --checkpoint`` loads).

    .venv/bin/python tools/package_checkpoint.py RUN_DIR OUT_DIR \\
        --corpus synth/ --command "emodiffusion train all ..." [--force]

RUN_DIR is the run's ``train.out_dir``. The training window (``data.max_frames``) is saved with
the model; only a run trained before that was needs ``--window``. Windows overlap by a quarter
of their length (``timing.default_overlap``) unless ``--overlap`` says otherwise.
"""

from __future__ import annotations

import argparse
import datetime
from pathlib import Path

from emodiffusion.pipeline import EmoDiffusionPipeline


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir", type=Path)
    p.add_argument("out_dir", type=Path)
    p.add_argument("--window", type=int, default=None, help="the training window, for runs that did not save it")
    p.add_argument("--overlap", type=int, default=None, help="crossfade frames between windows (default: window / 4)")
    p.add_argument("--corpus", default="")
    p.add_argument("--command", default="")
    p.add_argument("--force", action="store_true")
    a = p.parse_args(argv)
    trained_on = {"corpus": a.corpus, "command": a.command, "packaged": datetime.date.today().isoformat()}
    pipe = EmoDiffusionPipeline.from_run(a.run_dir, window_frames=a.window, overlap_frames=a.overlap,
                                         trained_on=trained_on)
    out = pipe.save_pretrained(a.out_dir, overwrite=a.force)
    size = sum(f.stat().st_size for f in out.iterdir())
    print(f"wrote {out} ({size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
