"""Train every baseline and ablation on one corpus, evaluate them all, write docs/results.md.

    .venv/bin/python benchmarks/reproduce_results.py [--preset configs/experiments/cpu.json]
        [--corpus DIR] [--work runs/results] [--out docs/results.md] [--workers N] [--dry-run]

One command regenerates the paper's Tables 2-4 for this project: the preset (a JSON file in
configs/experiments/) names the base run config, the overrides of each ablation, the baselines,
the evaluation budget and the paper's own figures for the ordering comparison. Without
``--corpus`` the synthetic corpus the preset describes is generated into the work folder first.

Work is split into tasks (a VAE, the adapter, one denoiser, one baseline, one evaluation, ...)
that run as child processes, ``--workers`` at a time, each with one torch thread on the CPU
preset. A task that finished leaves ``<work>/done/<task>.json`` (its wall time); a training task
that was interrupted continues from its last checkpoint (``--resume`` semantics). So the same
command, run again after an interruption, picks up where it stopped. Ablations whose VAE (or
adapter) settings equal another run's share that trained VAE instead of training it again.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emodiffusion import fileio  # noqa: E402

SHARED = ROOT.parent / "shared"
REAL_CAPTURE = SHARED / "data" / "real" / "livelinkface-speech"
REAL_SPEECH = SHARED / "data" / "real" / "speech"
NOT_SPEECH = {"Noise.wav"}  # alsa-utils' noise file: no voice in it


# ------------------------------------------------------------------------------------------
# The plan: presets -> resolved run configs -> tasks
# ------------------------------------------------------------------------------------------

@dataclass
class Task:
    name: str
    deps: list[str] = field(default_factory=list)
    weight: float = 1.0  # rough cost, to start long tasks first


@dataclass
class Plan:
    preset: dict
    work: Path
    corpus: Path
    out: Path
    runs: dict = field(default_factory=dict)        # variant -> resolved run config (dict)
    vae_key: dict = field(default_factory=dict)     # variant -> key of the VAE it uses
    adapter_key: dict = field(default_factory=dict)
    tasks: dict = field(default_factory=dict)

    def add(self, task: Task) -> None:
        self.tasks.setdefault(task.name, task)

    @property
    def models(self) -> list[str]:
        return list(self.preset["variants"]) + list(self.preset["baselines"]) + ["mean-face"]


def load_preset(path: Path) -> dict:
    try:
        preset = json.loads(path.read_text())
    except FileNotFoundError:
        raise SystemExit(f"{path}: no such preset") from None
    except json.JSONDecodeError as exc:
        raise SystemExit(f"{path}: not valid JSON ({exc})") from None
    for key in ("base_config", "variants", "baselines", "eval", "tables"):
        if key not in preset:
            raise SystemExit(f"{path}: missing key {key!r}")
    preset["_path"] = str(path.resolve())
    for t in preset["tables"]:
        for row in t["rows"]:
            if row not in preset["variants"] and row not in preset["baselines"] and row != "mean-face":
                raise SystemExit(f"{path}: table {t['title']!r} lists {row!r}, which is neither a variant nor a baseline")
    return preset


def _key(*parts) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:10]


def resolve_run(plan: Plan, overrides: list[str], out_dir: Path) -> dict:
    from emodiffusion.train.config import load_run_config

    base = ROOT / plan.preset["base_config"]
    run = load_run_config(base, [*plan.preset.get("overrides", []), *overrides,
                                 f"data.corpus={plan.corpus}", f"train.out_dir={out_dir}"])
    return run.to_json()


def make_plan(preset: dict, work: Path, corpus: Path, out: Path) -> Plan:
    plan = Plan(preset, work, corpus, out)
    corpus_dep = [] if (corpus / "corpus.json").exists() and not _is_generated(plan) else ["corpus"]
    if corpus_dep:
        plan.add(Task("corpus", weight=5))
    for name, v in preset["variants"].items():
        run = resolve_run(plan, v.get("overrides", []), work / "runs" / name)
        plan.runs[name] = run
        m, d, t = run["model"], run["data"], run["train"]
        common = [d["max_frames"], d["train_split"], d["val_split"], t["seed"], t["ema_decay"]]
        vk = _key(m["vae"], t["vae"], *common)
        plan.vae_key[name] = vk
        plan.add(Task(f"vae-{vk}", corpus_dep, weight=3 * t["vae"]["epochs"]))
        deps = [*corpus_dep, f"vae-{vk}"]
        if t["denoiser"]["lambda_apt"] > 0:
            ak = _key(m["adapter"], m["vae"]["upper_names"], t["adapter"], *common)
            plan.adapter_key[name] = ak
            plan.add(Task(f"adapter-{ak}", corpus_dep, weight=t["adapter"]["epochs"]))
            deps.append(f"adapter-{ak}")
        plan.add(Task(f"denoiser-{name}", deps, weight=4 * t["denoiser"]["epochs"]))
    for name, b in preset["baselines"].items():
        run = resolve_run(plan, b.get("overrides", []), work / "runs" / f"baseline-{name}")
        plan.runs[f"baseline-{name}"] = run
        plan.add(Task(f"baseline-{name}", corpus_dep, weight=3 * run["train"]["denoiser"]["epochs"]))
    plan.add(Task("evaluator", corpus_dep, weight=2))
    real = ["real-import"] if REAL_CAPTURE.exists() else []
    if real:
        plan.add(Task("real-import", weight=1))
    for name in plan.models:
        train = (f"denoiser-{name}" if name in preset["variants"] else
                 f"baseline-{name}" if name in preset["baselines"] else None)
        plan.add(Task(f"eval-{name}", [*corpus_dep, "evaluator", *real, *([train] if train else [])], weight=2))
    plan.add(Task("eval-ground-truth", [*corpus_dep, *real], weight=1))
    return plan


def _is_generated(plan: Plan) -> bool:
    return plan.corpus == plan.work / "corpus"


# ------------------------------------------------------------------------------------------
# Task bodies (run in a child process: ``--task NAME``)
# ------------------------------------------------------------------------------------------

def run_task(plan: Plan, name: str) -> dict:
    """Run one task in this process; returns facts to keep in its done-marker."""
    import torch

    threads = plan.preset.get("threads")
    if threads:
        torch.set_num_threads(int(threads))
    if name == "corpus":
        from emodiffusion.data.synth.generate import SynthConfig, generate_corpus

        c = plan.preset.get("corpus", {})
        cfg = SynthConfig(clips=int(c.get("clips", 2000)), seed=int(c.get("seed", 0)))
        return {"summary": generate_corpus(plan.corpus, cfg, workers=int(c.get("workers", 2)), overwrite=True)}
    if name.startswith("vae-") or name.startswith("adapter-"):
        return train_shared_stage(plan, name)
    if name.startswith("denoiser-"):
        return train_denoiser(plan, name[len("denoiser-"):])
    if name.startswith("baseline-"):
        from emodiffusion.train.baselines import baseline_config, train_baseline

        bname = name[len("baseline-"):]
        run = _run_config(plan, name)
        cfg = baseline_config(bname, run, plan.preset["baselines"][bname].get("config"))
        train_baseline(bname, run, cfg, resume=True)
        return {}
    if name == "evaluator":
        from emodiffusion.data.corpus import Corpus
        from emodiffusion.models.evaluator import accuracy_on, train_evaluator

        corpus = Corpus(plan.corpus)
        judge = train_evaluator(corpus)
        judge.save(plan.work / "evaluator", overwrite=True)
        return {"test_accuracy_on_ground_truth": accuracy_on(judge, corpus, plan.preset["eval"].get("split", "test"))}
    if name == "real-import":
        from emodiffusion.data.importers import ImportOptions, import_captures

        import_captures("livelinkface", [REAL_CAPTURE], plan.work / "real" / "livelinkface-speech",
                        ImportOptions(split="test", language="en"), force=True)
        return {}
    if name.startswith("eval-"):
        from benchmarks.results_eval import evaluate_model

        result = evaluate_model(plan, name[len("eval-"):])
        fileio.write_json(plan.work / "eval" / f"{name[len('eval-'):]}.json", result, overwrite=True)
        return {"seconds_eval": result["seconds"]}
    raise SystemExit(f"unknown task {name!r}")


def _run_config(plan: Plan, run_name: str):
    from emodiffusion.models.config import from_dict
    from emodiffusion.train.config import RunConfig

    return from_dict(RunConfig, plan.runs[run_name], run_name).validate()


def train_shared_stage(plan: Plan, name: str) -> dict:
    """A VAE or adapter that several variants share: trained in <work>/shared/<name>."""
    from emodiffusion.train import run_stage

    stage, key = name.split("-", 1)
    keys = plan.vae_key if stage == "vae" else plan.adapter_key
    variant = next(v for v, k in keys.items() if k == key)
    run = _run_config(plan, variant)
    run.train.out_dir = str(plan.work / "shared" / name)
    run_stage(stage, run, resume=True)
    return {"variant": variant}


def train_denoiser(plan: Plan, variant: str) -> dict:
    from emodiffusion.train import run_stage

    run = _run_config(plan, variant)
    out = Path(run.train.out_dir)
    links = [("vae", plan.vae_key[variant])]
    if variant in plan.adapter_key:
        links.append(("adapter", plan.adapter_key[variant]))
    for stage, key in links:  # the frozen stages this denoiser trains on
        src = plan.work / "shared" / f"{stage}-{key}" / stage
        (out / stage).mkdir(parents=True, exist_ok=True)
        for suffix in (".json", ".safetensors"):
            shutil.copyfile(src / f"model{suffix}", out / stage / f"model{suffix}")
    run_stage("denoiser", run, resume=True)
    return {"vae": links[0][1]}


# ------------------------------------------------------------------------------------------
# The scheduler
# ------------------------------------------------------------------------------------------

def done_path(plan: Plan, task: str) -> Path:
    return plan.work / "done" / f"{task}.json"


def priorities(plan: Plan) -> dict[str, float]:
    """A task's own cost plus the cost of everything waiting on it: start what unblocks most first."""
    after: dict[str, list[str]] = {n: [] for n in plan.tasks}
    for n, t in plan.tasks.items():
        for d in t.deps:
            after[d].append(n)
    memo: dict[str, set[str]] = {}

    def downstream(n: str) -> set[str]:
        if n not in memo:
            memo[n] = set(after[n]).union(*(downstream(m) for m in after[n])) if after[n] else set()
        return memo[n]

    return {n: t.weight + sum(plan.tasks[m].weight for m in downstream(n)) for n, t in plan.tasks.items()}


def schedule(plan: Plan, args) -> int:
    pending = {n: t for n, t in plan.tasks.items() if not done_path(plan, n).exists()}
    rank = priorities(plan)
    if args.dry_run:
        for n, t in sorted(plan.tasks.items(), key=lambda kv: -rank[kv[0]]):
            print(f"{'todo' if n in pending else 'done'}  {n}  (after: {', '.join(t.deps) or '-'})")
        return 0
    (plan.work / "logs").mkdir(parents=True, exist_ok=True)
    env = {**os.environ, **{k: str(v) for k, v in plan.preset.get("env", {}).items()},
           "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    running: dict[str, tuple[subprocess.Popen, float]] = {}
    failed: list[str] = []
    workers = args.workers or int(plan.preset.get("workers", 1))
    while pending or running:
        blocked = [n for n, t in pending.items() if any(d in failed for d in t.deps)]
        for n in blocked:
            failed.append(n)
            print(f"skipped {n}: a task it needs failed", flush=True)
            del pending[n]
        ready = sorted((n for n, t in pending.items() if all(d not in pending and d not in running for d in t.deps)),
                       key=lambda n: -rank[n])
        while ready and len(running) < workers:
            n = ready.pop(0)
            del pending[n]
            cmd = [sys.executable, str(Path(__file__).resolve()), "--preset", str(args.preset), "--work", str(plan.work),
                   "--corpus", str(plan.corpus), "--out", str(plan.out), "--task", n]
            log = open(plan.work / "logs" / f"{n}.log", "w")
            running[n] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=ROOT), time.time())
            print(f"started {n}", flush=True)
        time.sleep(1.0)
        for n, (proc, t0) in list(running.items()):
            if proc.poll() is None:
                continue
            del running[n]
            if proc.returncode == 0:
                print(f"finished {n} in {time.time() - t0:.0f} s", flush=True)
            else:
                failed.append(n)
                print(f"FAILED {n} (exit {proc.returncode}); see {plan.work / 'logs' / (n + '.log')}", flush=True)
        if not running and pending and not any(all(d not in pending for d in t.deps) for t in pending.values()):
            raise RuntimeError(f"no task can start: {sorted(pending)}")  # a cycle: a bug in make_plan
    return 1 if failed else 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", type=Path, default=ROOT / "configs" / "experiments" / "cpu.json")
    p.add_argument("--corpus", type=Path, default=None, help="corpus folder (default: generate the preset's into WORK/corpus)")
    p.add_argument("--work", type=Path, default=ROOT / "runs" / "results")
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "results.md")
    p.add_argument("--workers", type=int, default=None, help="tasks at a time (default: the preset's)")
    p.add_argument("--dry-run", action="store_true", help="list the tasks and what is done")
    p.add_argument("--task", default=None, help=argparse.SUPPRESS)  # internal: run one task
    a = p.parse_args(argv)
    preset = load_preset(a.preset)
    work = a.work.resolve()
    corpus = (a.corpus or work / "corpus").resolve()
    if a.corpus is not None and not (corpus / "corpus.json").exists():
        raise SystemExit(f"{corpus}: not a corpus folder (no corpus.json)")
    plan = make_plan(preset, work, corpus, a.out.resolve())
    if a.task is not None:
        t0 = time.perf_counter()
        facts = run_task(plan, a.task)
        fileio.write_json(done_path(plan, a.task), {"task": a.task, "seconds": time.perf_counter() - t0,
                                                    "finished": time.strftime("%Y-%m-%d %H:%M:%S"), **facts},
                          overwrite=True)
        return 0
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    rc = schedule(plan, a)
    if not a.dry_run:
        sessions_path = work / "sessions.json"
        sessions = json.loads(sessions_path.read_text()) if sessions_path.exists() else []
        sessions.append({"started": time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(t0)), "seconds": time.time() - t0,
                         "workers": a.workers or preset.get("workers", 1), "exit": rc, "machine": platform.platform()})
        fileio.write_json(sessions_path, sessions, overwrite=True)
        from benchmarks.results_report import write_report

        write_report(plan)  # also after a failure: the rows that exist, and the failed tasks' logs say why
        print(f"wrote {plan.out}" + ("" if rc == 0 else " (incomplete: some tasks failed)"))
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
