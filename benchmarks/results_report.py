"""docs/results.md from the evaluations in the work folder (benchmarks/reproduce_results.py).

Every figure in the report is read from ``<work>/eval/*.json``, ``<work>/done/*.json`` and
``<work>/sessions.json``; the paper's figures come from the preset (quoted from its Tables 2-4)
and are used only to compare orderings. A hand-written discussion, if present in
benchmarks/results_discussion.md, is appended verbatim (it holds no figures).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import time
from pathlib import Path

from emodiffusion import fileio

ROOT = Path(__file__).resolve().parents[1]
DISCUSSION = ROOT / "benchmarks" / "results_discussion.md"

# (key in the summary, scale, header); the paper's scaling for FBE, EBE and FDD
SYNTH_COLUMNS = [("FBE", 1e-2, "FBE x1e-2"), ("FBE_mouth", 1e-2, "mouth FBE x1e-2"), ("EBE", 1e-2, "EBE x1e-2"),
                 ("EBE_upper", 1e-2, "upper EBE x1e-2"), ("FDD", 1e-4, "FDD x1e-4"), ("emotion_acc", 1.0, "emotion acc"),
                 ("env_corr", 1.0, "jaw-env corr"), ("silence_closed", 1.0, "closed in silence"), ("jitter", 1.0, "jitter")]
REAL_COLUMNS = [("FBE", 1e-2, "FBE x1e-2"), ("FBE_mouth", 1e-2, "mouth FBE x1e-2"), ("EBE", 1e-2, "EBE x1e-2"),
                ("FDD", 1e-4, "FDD x1e-4"), ("env_corr", 1.0, "jaw-env corr"), ("silence_closed", 1.0, "closed in silence")]
PAPER_METRICS = [("FBE", 1e-2), ("EBE", 1e-2), ("FDD", 1e-4)]


def _fmt(stat: dict, scale: float) -> str:
    m = stat["mean"]
    if m is None or not math.isfinite(m):
        return "n/a"
    ci = stat.get("ci95")
    text = f"{m / scale:.3f}"
    if stat.get("n", 1) > 1 and ci is not None and math.isfinite(ci):
        text += f" ± {ci / scale:.3f}"
    return text


def _label(plan, model: str) -> str:
    if model in plan.preset["variants"]:
        return plan.preset["variants"][model].get("label", model)
    if model in plan.preset["baselines"]:
        return plan.preset["baselines"][model].get("label", model)
    return {"mean-face": "per-emotion mean face (true label)", "ground-truth": "ground truth"}.get(model, model)


def _table(plan, evals: dict, rows: list[str], section: str, columns) -> list[str]:
    rows = [r for r in rows if r in evals and section in evals[r]]
    cols = [c for c in columns if any(c[0] in evals[r][section]["summary"] for r in rows)]
    out = ["| run | method | seeds | " + " | ".join(c[2] for c in cols) + " |", "|---|---|---|" + "---|" * len(cols)]
    for r in rows:
        s = evals[r][section]["summary"]
        cells = [_fmt(s[k], scale) if k in s else "" for k, scale, _ in cols]
        out.append(f"| {r} | {_label(plan, r)} | {len(evals[r]['seeds'])} | " + " | ".join(cells) + " |")
    return out


def _spread(plan, evals: dict, rows: list[str]) -> list[str]:
    out = ["| method | diversity | multimodality |", "|---|---|---|"]
    gt = None
    for r in rows:
        if r not in evals:
            continue
        sp = evals[r]["synthetic"].get("spread", {})
        gt = sp.get("diversity_gt", gt)
        cell = lambda k: f"{sp[k]:.3f}" if k in sp and math.isfinite(sp[k]) else "n/a"
        out.append(f"| {_label(plan, r)} | {cell('diversity')} | {cell('multimodality')} |")
    if gt is not None:
        out.append(f"| ground truth | {gt:.3f} | |")
    return out


def ordering(plan, evals: dict, table: dict) -> list[str]:
    """Pairs of rows whose order on a metric differs between the paper and this run."""
    paper = table.get("paper", {})
    rows = [r for r in table["rows"] if r in paper and r in evals]
    lines = []
    for metric, scale in PAPER_METRICS:
        have = [r for r in rows if metric in paper[r] and metric in evals[r]["synthetic"]["summary"]]
        if len(have) < 2:
            continue
        ours = {r: evals[r]["synthetic"]["summary"][metric]["mean"] for r in have}
        p_order = sorted(have, key=lambda r: paper[r][metric])
        o_order = sorted(have, key=lambda r: ours[r])
        flips = [(a, b) for i, a in enumerate(p_order) for b in p_order[i + 1:]
                 if paper[a][metric] < paper[b][metric] and ours[a] > ours[b]]
        pairs = len(have) * (len(have) - 1) // 2
        verdict = "same order" if not flips else f"{len(flips)} of {pairs} pairs in the other order"
        lines.append(f"- {metric}: paper (best first) {' < '.join(p_order)}; here {' < '.join(o_order)}: **{verdict}**"
                     + (" (" + "; ".join(f"paper {a} < {b}, here the reverse" for a, b in flips) + ")" if flips else ""))
    return lines


def corpus_facts(corpus: Path) -> dict:
    meta = json.loads((corpus / "corpus.json").read_text())
    clips = (corpus / "clips.jsonl").read_bytes()
    splits: dict[str, int] = {}
    for line in clips.decode().splitlines():
        if line.strip():
            s = json.loads(line).get("split", "?")
            splits[s] = splits.get(s, 0) + 1
    return {"path": str(corpus), "name": meta.get("name"), "format_version": meta.get("version"),
            "generator": meta.get("generator") or meta.get("source"), "splits": splits,
            "clips_sha256": hashlib.sha256(clips).hexdigest()[:16]}


def hardware() -> str:
    import torch

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    return f"{cpu}, {os.cpu_count()} cores, {gpu}; {platform.platform()}; Python {platform.python_version()}, torch {torch.__version__}"


def write_report(plan) -> Path:
    work, preset = plan.work, plan.preset
    evals = {p.stem: json.loads(p.read_text()) for p in sorted((work / "eval").glob("*.json"))}
    done = {p.stem: json.loads(p.read_text()) for p in sorted((work / "done").glob("*.json"))}
    sessions = json.loads((work / "sessions.json").read_text()) if (work / "sessions.json").exists() else []
    wall = sum(s["seconds"] for s in sessions)
    task_sum = sum(d.get("seconds", 0.0) for d in done.values())
    ev = preset["eval"]
    lines = [
        "# Results: baselines and ablations on one corpus",
        "",
        "Made by `" + " ".join(["python benchmarks/reproduce_results.py", "--preset",
                                 os.path.relpath(preset["_path"], ROOT) if "_path" in preset else "?",
                                 *([] if plan.corpus == work / "corpus" else ["--corpus", str(plan.corpus)])]) + "`"
        + f" on {time.strftime('%Y-%m-%d')}; every figure below is read from that run's files. Lower is better for "
        "FBE, EBE, FDD and jitter; higher for emotion accuracy, jaw-envelope correlation and 'closed in silence'. "
        "Metrics: docs/metrics.md. Stochastic models: mean ± 95% interval over the sampling seeds.",
        "",
        f"- Corpus: {json.dumps(corpus_facts(plan.corpus))}",
        f"- Evaluation: split `{ev.get('split', 'test')}`, first {ev.get('clips') or 'all'} clips, seeds "
        f"0..{int(ev.get('seeds', 3)) - 1} for sampling models, {ev.get('steps', 50)} DDIM / sampling steps, "
        f"temperature {ev.get('temperature', 1.0)}; emotion accuracy judged by the separate evaluator classifier "
        f"(test accuracy on ground truth: {done.get('evaluator', {}).get('test_accuracy_on_ground_truth', float('nan')):.3f}).",
        f"- Hardware: {hardware()}; {preset.get('workers', 1)} tasks at a time, {preset.get('threads') or 'default'} torch thread(s) each.",
        f"- Wall time: {wall / 60:.1f} min over {len(sessions)} invocation(s) of the command "
        f"(the tasks' own times add up to {task_sum / 60:.1f} min).",
        "",
    ]
    for t in preset["tables"]:
        lines += [f"## {t['title']}", "", t.get("note", ""), ""] if t.get("note") else [f"## {t['title']}", ""]
        lines += _table(plan, evals, t["rows"], "synthetic", SYNTH_COLUMNS) + [""]
        order = ordering(plan, evals, t)
        if order:
            lines += [f"Ordering against the paper's {t.get('paper_table', 'table')} (runs named as in the first column; "
                      "the paper's figures are quoted in the preset):", ""]
            lines += order + [""]
    all_models = [m for m in plan.models if m in evals]
    lines += ["## One-to-many behaviour (MDM's diversity and multimodality, synthetic test split)", ""]
    lines += _spread(plan, evals, all_models) + [""]
    if any("real_capture" in e for e in evals.values()):
        lines += ["## Real data: the Live Link Face take with its audio (livelinkface-speech, 20 s)", "",
                  "Models trained on the synthetic corpus only, against the real iPhone capture.", ""]
        lines += _table(plan, evals, ["ground-truth", *all_models], "real_capture", REAL_COLUMNS) + [""]
    if any("real_speech" in e for e in evals.values()):
        files = max(e["real_speech"]["files"] for e in evals.values() if "real_speech" in e)
        lines += [f"## Real speech without ground truth ({files} recordings in shared/data/real/speech)", "",
                  "| method | jaw-env corr | closed in silence | median best lag (frames) |", "|---|---|---|---|"]
        for m in all_models:
            rs = evals[m].get("real_speech")
            if rs:
                f = lambda v: f"{v:.3f}" if math.isfinite(v) else "n/a"
                lines.append(f"| {_label(plan, m)} | {f(rs['env_corr'])} | {f(rs['silence_closed'])} | {rs['best_lag']:g} |")
        lines.append("")
    lines += ["## Configurations", "", f"Base: `{preset['base_config']}` with `{' '.join(preset.get('overrides', []))}`.", "",
              "| run | overrides | VAE | epochs vae / adapter / denoiser |", "|---|---|---|---|"]
    for name, v in preset["variants"].items():
        tr = plan.runs[name]["train"]
        lines.append(f"| {name} | `{' '.join(v.get('overrides', [])) or '-'}` | {plan.vae_key[name]} | "
                     f"{tr['vae']['epochs']} / {tr['adapter']['epochs']} / {tr['denoiser']['epochs']} |")
    for name, b in preset["baselines"].items():
        tr = plan.runs[f"baseline-{name}"]["train"]
        lines.append(f"| baseline {name} | `{' '.join(b.get('overrides', [])) or '-'}` "
                     f"{json.dumps(b.get('config', {}))} | | {tr['vae']['epochs']} (VQ stage) / - / {tr['denoiser']['epochs']} |")
    seed = plan.runs[next(iter(preset["variants"]))]["train"]["seed"]
    lines += ["", f"Training seed {seed} for every run; the resolved run configs are in `{work}/runs/*/`.", "",
              "## Wall time per task", "", "| task | seconds | finished |", "|---|---|---|"]
    for name, d in sorted(done.items(), key=lambda kv: -kv[1].get("seconds", 0)):
        lines.append(f"| {name} | {d.get('seconds', 0):.0f} | {d.get('finished', '')} |")
    lines.append("")
    if DISCUSSION.exists():
        lines += ["## Discussion", "", DISCUSSION.read_text().strip(), ""]
    fileio.write_text(plan.out, _keep_lipsync_section(plan.out, "\n".join(lines)), overwrite=True)
    fileio.write_json(work / "results.json", {"evals": evals, "done": done, "sessions": sessions}, overwrite=True)
    return plan.out


def _keep_lipsync_section(path: Path, doc: str) -> str:
    """The new report with the "Real speech: lip sync" section of the old file kept (its own command writes it)."""
    from benchmarks.real_speech_lipsync import SECTION, replace_section

    if not path.exists():
        return doc
    old = path.read_text().splitlines(keepends=True)
    starts = [i for i, line in enumerate(old) if line.rstrip("\n") == SECTION]
    if not starts:
        return doc
    end = next((k for k in range(starts[0] + 1, len(old)) if old[k].startswith("## ")), len(old))
    return replace_section(doc, "".join(old[starts[0]:end]).rstrip("\n") + "\n")
