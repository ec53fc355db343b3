"""``emodiffusion evaluate``: the metrics table of a checkpoint (or a baseline) on a corpus split."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from emodiffusion.cli.common import Force


def evaluate_command(
    corpus: Path = typer.Option(..., "--corpus", help="corpus folder"),
    checkpoint: Optional[Path] = typer.Option(None, "--checkpoint", help="pipeline folder (default: the shipped one)"),
    baseline: Optional[str] = typer.Option(None, "--baseline", help="evaluate a baseline instead: mean-face, or the stem of a "
                                           "saved baseline model (RUN/baselines/NAME/model, from python -m emodiffusion.models.baselines.train)"),
    window: int = typer.Option(100, "--window", help="with a saved baseline: the frames per window it was trained on"),
    split: str = typer.Option("test", "--split"),
    seeds: int = typer.Option(3, "--seeds", help="sampling seeds (0..N-1); the table gives mean and 95% interval"),
    steps: Optional[int] = typer.Option(None, "--steps", help="DDIM steps"),
    evaluator: Optional[Path] = typer.Option(None, "--evaluator", help="emotion evaluator checkpoint; trained on the corpus's train split when absent"),
    limit: Optional[int] = typer.Option(None, "--limit", help="only the first N clips of the split"),
    output: Path = typer.Option(Path("evaluation"), "-o", "--output", help="writes OUTPUT.json and OUTPUT.md"),
    force: Force = False,
) -> None:
    """FBE, EBE, FDD, lip sync, jitter and emotion accuracy, with 95% intervals over seeds."""
    from emodiffusion import fileio
    from emodiffusion.data.corpus import Corpus
    from emodiffusion.evaluate import evaluate, format_markdown
    from emodiffusion.models.evaluator import EmotionEvaluator, train_evaluator

    json_path, md_path = output.with_suffix(".json"), output.with_suffix(".md")
    for p in (json_path, md_path):
        fileio.check_writable(p, force)
    c = Corpus(corpus)
    if baseline == "mean-face":
        from emodiffusion.models.baselines.mean_face import MeanFaceBaseline

        predictor = MeanFaceBaseline.fit(c)
    elif baseline is not None:
        from emodiffusion.models.baselines.registry import BaselinePredictor, load_baseline
        from emodiffusion.windowing import default_overlap

        if not Path(baseline + ".json").exists():
            raise FileNotFoundError(f"--baseline {baseline}.json: not found; expected mean-face or the stem of a "
                                    "saved baseline (RUN/baselines/NAME/model)")
        net = load_baseline(baseline)
        predictor = BaselinePredictor(net, steps=steps, window=window, overlap=default_overlap(window))
    else:
        from emodiffusion.cli.animate import DEFAULT_CHECKPOINT
        from emodiffusion.pipeline import EmoDiffusionPipeline

        predictor = EmoDiffusionPipeline.from_pretrained(checkpoint or DEFAULT_CHECKPOINT)
        if steps is not None:
            predictor.settings.steps = steps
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
