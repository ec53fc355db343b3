"""``emodiffusion evaluate``: the metrics table of a checkpoint (or a baseline) on a corpus split."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from emodiffusion.cli.common import Force, checkpoint_help


def evaluate_command(
    corpus: Optional[Path] = typer.Option(None, "--corpus", help="corpus folder (needed unless --real-speech)"),
    checkpoint: Optional[Path] = typer.Option(None, "--checkpoint", help=checkpoint_help()),
    baseline: Optional[str] = typer.Option(None, "--baseline", help="evaluate a baseline instead: mean-face, or the stem of a "
                                           "saved baseline model (RUN/baselines/NAME/model, from python -m emodiffusion.train.baselines)"),
    window: int = typer.Option(100, "--window", help="with a saved baseline: the frames per window it was trained on"),
    split: str = typer.Option("test", "--split"),
    seeds: int = typer.Option(3, "--seeds", help="sampling seeds (0..N-1); the table gives mean and 95% interval"),
    steps: Optional[int] = typer.Option(None, "--steps", help="DDIM steps"),
    evaluator: Optional[Path] = typer.Option(None, "--evaluator", help="emotion evaluator checkpoint; trained on the corpus's train split when absent"),
    limit: Optional[int] = typer.Option(None, "--limit", help="only the first N clips of the split"),
    output: Path = typer.Option(Path("evaluation"), "-o", "--output", help="writes OUTPUT.json and OUTPUT.md"),
    force: Force = False,
    real_speech: Optional[Path] = typer.Option(None, "--real-speech", help="instead of the corpus metrics: the "
                                               "real-speech lip-sync benchmark (docs/metrics.md) on this folder "
                                               "(ljspeech/ and misc/jfk.flac; e.g. ../shared/data/real/speech)"),
    temperature: Optional[float] = typer.Option(None, "--temperature", help="sampling temperature of the checkpoint"),
) -> None:
    """FBE, EBE, FDD, lip sync, jitter and emotion accuracy, with 95% intervals over seeds."""
    from emodiffusion import fileio
    from emodiffusion.data.corpus import Corpus
    from emodiffusion.evaluate import evaluate, format_markdown
    from emodiffusion.models.evaluator import EmotionEvaluator, train_evaluator

    json_path, md_path = output.with_suffix(".json"), output.with_suffix(".md")
    if corpus is None and (real_speech is None or baseline == "mean-face"):
        raise ValueError("--corpus is needed (the corpus metrics and the mean-face baseline read it)")
    for p in (json_path, md_path):
        fileio.check_writable(p, force)
    c = Corpus(corpus) if corpus is not None else None
    if baseline == "mean-face":
        from emodiffusion.models.baselines.mean_face import MeanFaceBaseline

        predictor = MeanFaceBaseline.fit(c)
    elif baseline is not None:
        from emodiffusion.evaluate import BaselinePredictor
        from emodiffusion.models.baselines.registry import load_baseline
        from emodiffusion.timing import default_overlap

        if not Path(baseline + ".json").exists():
            raise FileNotFoundError(f"--baseline {baseline}.json: not found; expected mean-face or the stem of a "
                                    "saved baseline (RUN/baselines/NAME/model)")
        net = load_baseline(baseline)
        predictor = BaselinePredictor(net, steps=steps, window=window, overlap=default_overlap(window))
    else:
        from emodiffusion.pipeline import DEFAULT_CHECKPOINT, EmoDiffusionPipeline

        predictor = EmoDiffusionPipeline.from_pretrained(checkpoint or DEFAULT_CHECKPOINT)
        if steps is not None:
            predictor.settings.steps = steps
        if temperature is not None:
            predictor.settings.temperature = temperature
    if real_speech is not None:
        _real_speech(predictor, real_speech, seeds, json_path, md_path, force)
        return
    if evaluator is not None:
        judge = EmotionEvaluator.load(evaluator)
    else:
        if not any(r.emotion for r in c.split("train")):
            raise ValueError(f"{corpus}: the train split has no clips with an emotion label, so no emotion "
                             "evaluator can be trained on it; pass --evaluator CHECKPOINT")
        typer.echo("training the emotion evaluator on the ground truth of the train split ...", err=True)
        judge = train_evaluator(c)
    result = evaluate(predictor, c, split, seeds=list(range(seeds)), emotion_classifier=judge, limit=limit)
    table = format_markdown([result])
    fileio.write_json(json_path, result, overwrite=force)
    fileio.write_text(md_path, table, overwrite=force)
    typer.echo(table)
    typer.echo(f"wrote {json_path} and {md_path}")


def _real_speech(predictor, data: Path, seeds: int, json_path: Path, md_path: Path, force: bool) -> None:
    """The real-speech lip-sync table of one predictor (seed 0 .. seeds-1, one row each)."""
    from emodiffusion import fileio
    from emodiffusion.lipsync import EXTRA_PRONUNCIATIONS, format_markdown, prepare, real_speech_clips, run_benchmark
    from emodiffusion.phone_alignment import AlignmentCache

    try:
        clips = prepare(real_speech_clips(data), AlignmentCache(json_path.parent / "real_speech_alignments",
                                                                EXTRA_PRONUNCIATIONS))
    except (FileNotFoundError, ValueError) as exc:  # AlignmentError is a ValueError
        typer.echo(f"error: --real-speech {data}: {exc}", err=True)
        raise typer.Exit(2)
    rows = [(f"{getattr(predictor, 'name', 'model')}, seed {s}", run_benchmark(predictor, clips, seed=s))
            for s in range(seeds)]
    table = format_markdown(rows)
    fileio.write_json(json_path, {"data": str(data), "clips": [c.name for c in clips],
                                  "rows": {label: r for label, r in rows}}, overwrite=force)
    fileio.write_text(md_path, table, overwrite=force)
    typer.echo(table)
    typer.echo(f"wrote {json_path} and {md_path}")
