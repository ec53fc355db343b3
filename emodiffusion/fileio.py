"""Atomic, no-clobber file writing: every file the project writes goes through here."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Iterator

import numpy as np


class OutputExistsError(FileExistsError):
    pass


def check_writable(path: str | os.PathLike, overwrite: bool) -> Path:
    path = Path(path)
    if path.exists() and not overwrite:
        raise OutputExistsError(f"{path}: already exists; pass --force to replace it")
    return path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed onto ``path``.

    A crash or exception leaves no half-written file; an existing file is refused unless
    ``overwrite``. An exception removes the temporary file; a killed process cannot, so the
    temporary's name carries the writer's pid and the next write to ``path`` removes those whose
    writer is gone.
    """
    path = check_writable(path, overwrite)
    path.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale_temporaries(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp" + path.suffix, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; give the mode a plain open() would
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def temporaries_of(path: Path) -> list[Path]:
    """The temporary files ``atomic_path`` made for ``path`` that are still there."""
    head, tail = f".{path.name}.", ".tmp" + path.suffix
    return [path.parent / n for n in os.listdir(path.parent) if n.startswith(head) and n.endswith(tail)]


def _remove_stale_temporaries(path: Path) -> None:
    for tmp in temporaries_of(path):
        pid = tmp.name[len(path.name) + 2:].split(".", 1)[0]
        if pid.isdigit() and not _alive(int(pid)):
            tmp.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_bytes(path, data: bytes, *, overwrite: bool = False) -> Path:
    with atomic_path(path, overwrite=overwrite) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text(path, text: str, *, overwrite: bool = False) -> Path:
    return write_bytes(path, text.encode("utf-8"), overwrite=overwrite)


def write_json(path, obj, *, overwrite: bool = False, indent: int | None = 2) -> Path:
    return write_text(path, json.dumps(obj, indent=indent, ensure_ascii=False) + "\n", overwrite=overwrite)


def write_npy(path, array: np.ndarray, *, overwrite: bool = False) -> Path:
    with atomic_path(path, overwrite=overwrite) as tmp:
        with open(tmp, "wb") as f:
            np.save(f, np.asarray(array), allow_pickle=False)
    return Path(path)


def write_wav(path, samples: np.ndarray, sample_rate: int, *, overwrite: bool = False, subtype: str = "PCM_16") -> Path:
    import soundfile as sf

    with atomic_path(path, overwrite=overwrite) as tmp:
        with open(tmp, "wb") as f:
            sf.write(f, np.asarray(samples), sample_rate, format="WAV", subtype=subtype)
    return Path(path)


def read_npy(path) -> np.ndarray:
    """np.load that never unpickles."""
    return np.load(path, allow_pickle=False)


def write_result_files(stem: str | os.PathLike, result: dict, markdown: str) -> None:
    """A benchmark's results: STEM.json (every figure) and STEM.md (its table), each replaced atomically."""
    stem = Path(stem)
    write_json(stem.with_suffix(".json"), result, overwrite=True)
    write_text(stem.with_suffix(".md"), markdown, overwrite=True)
