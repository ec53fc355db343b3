"""How many CPU threads inference should use: the cores free to this process.

On a busy machine more threads than free cores make every process slower than sharing alone
explains (OpenMP workers spin waiting for descheduled peers), so the default counts the cores
this process may run on (its affinity mask) minus the load already on them, never more threads
than cores and at least one.
"""

from __future__ import annotations

import os


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity; all cores where that is unknown)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not Linux
        return max(1, os.cpu_count() or 1)


def default_threads(cores: int | None = None, load: float | None = None) -> int:
    """round(cores - load average of the last minute), clamped to 1 .. cores."""
    cores = available_cores() if cores is None else cores
    if load is None:
        try:
            load = os.getloadavg()[0]
        except (AttributeError, OSError):
            load = 0.0
    return max(1, min(cores, int(round(cores - load))))


def check_threads(threads: int, cores: int | None = None) -> int:
    """A requested thread count, refused when below 1 or above the cores this process may use."""
    cores = available_cores() if cores is None else cores
    if not isinstance(threads, int) or not 1 <= threads <= cores:
        raise ValueError(f"--threads must be an integer in 1..{cores} (the cores this process may use), got {threads!r}")
    return threads


def use_threads(threads: int | None = None) -> int:
    """Set torch's intra-op thread count (``None``: default_threads()) and return it."""
    import torch

    n = default_threads() if threads is None else check_threads(threads)
    torch.set_num_threads(n)
    return n
