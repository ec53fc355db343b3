"""Timing several variants in interleaved rounds: the benchmarks' one timing loop, and what every
results file records of its run (``speed_meta``, ``repo_path``).

Each round runs every variant once, in order, so a slow stretch of a shared machine hits all of
them alike; the medians and their ratios, not the raw seconds, are what the benchmarks report.
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]


def interleaved_times(variants: dict[str, Callable[[], object]], rounds: int, *,
                      warm_up: bool = True) -> tuple[dict[str, list[float]], dict[str, float]]:
    """(seconds per round, median) for each variant; ``warm_up`` runs each once, untimed, first."""
    if rounds < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    if warm_up:
        for fn in variants.values():
            fn()
    times: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(rounds):
        for name, fn in variants.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return times, {k: statistics.median(v) for k, v in times.items()}


def speed_meta(threads: int, load_before: float, **fields) -> dict:
    """The date, machine, threads and load (1-minute average before and now) of a timing run, with ``fields``."""
    import torch

    return {"date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}",
            "threads": threads, **fields, "load_average_1min": {"before": load_before, "after": os.getloadavg()[0]}}


def repo_path(path) -> str:
    """A path as the docs name it: relative to the repository where it lies inside, else as given."""
    full = Path(path).resolve()
    return str(full.relative_to(ROOT)) if full.is_relative_to(ROOT) else str(path)
