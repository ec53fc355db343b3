"""The results driver end to end on a tiny corpus: every task runs, the report is written, a second
invocation resumes (nothing is redone), and an interrupted training task continues."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import make_tiny_corpus

ROOT = Path(__file__).resolve().parents[1]
DRIVER = ROOT / "benchmarks" / "reproduce_results.py"
PRESET = ROOT / "configs" / "experiments" / "tiny.json"


def run_driver(*args):
    return subprocess.run([sys.executable, str(DRIVER), "--preset", str(PRESET), *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT, timeout=900)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("results")
    corpus = make_tiny_corpus(tmp / "corpus", n_clips=12)
    work, out = tmp / "work", tmp / "results.md"
    proc = run_driver("--corpus", corpus, "--work", work, "--out", out)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return corpus, work, out, proc.stdout


def test_every_model_is_trained_evaluated_and_reported(finished):
    corpus, work, out, _ = finished
    preset = json.loads(PRESET.read_text())
    models = [*preset["variants"], *preset["baselines"], "mean-face", "ground-truth"]
    for m in models:
        ev = json.loads((work / "eval" / f"{m}.json").read_text())
        assert ev["synthetic"]["clips"] == preset["eval"]["clips"]
        assert len(ev["seeds"]) == (preset["eval"]["seeds"] if ev["stochastic"] else 1)
    report = out.read_text()
    for t in preset["tables"]:
        assert f"## {t['title']}" in report
    for m in [*preset["variants"], *preset["baselines"], "mean-face"]:
        assert f"| {m} |" in report
    assert "Wall time:" in report and "clips_sha256" in report and "Hardware:" in report
    assert "Ordering against the paper's" in report
    # variants that differ only after the VAE share one trained VAE
    vaes = sorted(p.name for p in (work / "shared").iterdir() if p.name.startswith("vae-"))
    assert len(vaes) == 4  # dual n=1 (shared by 7 runs), single, latent 3, latent 5


def test_a_second_run_redoes_nothing(finished):
    corpus, work, out, _ = finished
    before = {p.name: p.stat().st_mtime_ns for p in (work / "done").iterdir()}
    proc = run_driver("--corpus", corpus, "--work", work, "--out", out)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert not [line for line in proc.stdout.splitlines() if line.startswith("started")]
    after = {p.name: p.stat().st_mtime_ns for p in (work / "done").iterdir()}
    assert all(after[k] == before[k] for k in after)
    assert len(json.loads((work / "sessions.json").read_text())) == 2


def test_an_interrupted_task_is_rerun_and_its_dependents_follow(finished):
    corpus, work, out, _ = finished
    (work / "done" / "denoiser-cross.json").unlink()
    (work / "done" / "eval-cross.json").unlink()
    proc = run_driver("--corpus", corpus, "--work", work, "--out", out)
    assert proc.returncode == 0, proc.stderr[-2000:]
    started = {line.split()[1] for line in proc.stdout.splitlines() if line.startswith("started")}
    assert started == {"denoiser-cross", "eval-cross"}


def test_bad_preset_is_refused(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**json.loads(PRESET.read_text()), "tables": [{"title": "t", "rows": ["nope"]}]}))
    proc = subprocess.run([sys.executable, str(DRIVER), "--preset", str(bad), "--work", str(tmp_path / "w"), "--dry-run"],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode != 0 and "'nope'" in proc.stderr


def test_tasks_that_unblock_most_start_first(tmp_path):
    sys.path.insert(0, str(ROOT))
    from benchmarks.reproduce_results import load_preset, make_plan, priorities

    corpus = make_tiny_corpus(tmp_path / "corpus", n_clips=12)
    preset = load_preset(ROOT / "configs" / "experiments" / "cpu.json")
    plan = make_plan(preset, tmp_path / "work", corpus, tmp_path / "r.md")
    rank = priorities(plan)
    adapter = next(n for n in plan.tasks if n.startswith("adapter-"))
    # the adapter is short but eight denoisers wait for it: it goes before any baseline
    assert all(rank[adapter] > rank[n] for n in plan.tasks if n.startswith("baseline-"))
    assert rank["evaluator"] > rank["eval-mean-face"]
    assert "corpus" not in plan.tasks  # a given corpus is not generated again
