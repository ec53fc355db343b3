"""``emodiffusion evaluate``: the metrics table of a checkpoint (or a baseline) on a corpus split."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer


def evaluate_command(
    corpus: Path = typer.Option(..., "--corpus", help="corpus folder"),
    checkpoint: Optional[Path] = typer.Option(None, "--checkpoint", help="pipeline folder (default: the shipped one)"),
    baseline: Optional[str] = typer.Option(None, "--baseline", help="evaluate a baseline instead: mean-face, or the stem of a "
                                           "saved baseline model (RUN/baselines/NAME/model, from python -m emodiffusion.train.baselines)"),
    window: int = typer.Option(100, "--window", help="with a saved baseline: the frames per window it was trained on"),
    split: str = typer.Option("test", "--split"),
    seeds: int = typer.Option(3, "--seeds", help="sampling seeds (0..N-1); the table gives mean and 95% interval"),
    steps: Optional[int] = typer.Option(None, "--steps", help="DDIM steps"),
    evaluator: Optional[Path] = typer.Option(None, "--evaluator", help="emotion evaluator checkpoint; trained on the corpus's train split when absent"),
    limit: Optional[int] = typer.Option(None, "--limit", help="only the first N clips of the split"),
    out: Path = typer.Option(Path("evaluation"), "--out", help="writes OUT.json and OUT.md"),
    force: bool = typer.Option(False, "--force", help="overwrite OUT.json / OUT.md"),
) -> None:
    """FBE, EBE, FDD, lip sync, jitter and emotion accuracy, with 95% intervals over seeds."""
    from emodiffusion import fileio
    from emodiffusion.data.corpus import Corpus, CorpusError
    from emodiffusion.evaluate import evaluate, format_markdown
    from emodiffusion.models.evaluator import EmotionEvaluator, train_evaluator

    json_path, md_path = out.with_suffix(".json"), out.with_suffix(".md")
    try:
        for p in (json_path, md_path):
            fileio.check_writable(p, force)
        c = Corpus(corpus)
    except (fileio.OutputExistsError, CorpusError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2)
    if baseline == "mean-face":
        from emodiffusion.models.baselines.mean_face import MeanFaceBaseline

        predictor = MeanFaceBaseline.fit(c)
    elif baseline is not None:
        from emodiffusion.checkpoint import CheckpointError
        from emodiffusion.evaluate import BaselinePredictor
        from emodiffusion.models.baselines.registry import load_baseline
        from emodiffusion.timing import default_overlap

        if not Path(baseline + ".json").exists():
            typer.echo(f"error: --baseline {baseline}.json: not found; expected mean-face or the stem of a saved "
                       "baseline (RUN/baselines/NAME/model)", err=True)
            raise typer.Exit(2)
        try:
            net = load_baseline(baseline)
        except CheckpointError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2)
        predictor = BaselinePredictor(net, steps=steps, window=window, overlap=default_overlap(window))
    else:
        from emodiffusion.pipeline import DEFAULT_CHECKPOINT
        from emodiffusion.pipeline import EmoDiffusionPipeline

        predictor = EmoDiffusionPipeline.from_pretrained(checkpoint or DEFAULT_CHECKPOINT)
        if steps is not None:
            predictor.settings.steps = steps
    if evaluator is not None:
        judge = EmotionEvaluator.load(evaluator)
    else:
        typer.echo("training the emotion evaluator on the ground truth of the train split ...", err=True)
        judge = train_evaluator(c)
    result = evaluate(predictor, c, split, seeds=list(range(seeds)), emotion_classifier=judge, limit=limit)
    table = format_markdown([result])
    fileio.write_json(json_path, result, overwrite=force)
    fileio.write_text(md_path, table, overwrite=force)
    typer.echo(table)
    typer.echo(f"wrote {json_path} and {md_path}")
