"""Atomic writes: a write that fails midway (an exception, or the writer killed) leaves the old
file as it was and no partial file in its place."""

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from emodiffusion import fileio

ROOT = Path(__file__).resolve().parents[1]
OLD = b"the old contents\n" * 100


def test_an_exception_midway_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "take.csv"
    target.write_bytes(OLD)
    with pytest.raises(RuntimeError, match="midway"):
        with fileio.atomic_path(target, overwrite=True) as tmp:
            with open(tmp, "wb") as f:
                f.write(b"new, half written")
                f.flush()
                raise RuntimeError("failed midway")
    assert target.read_bytes() == OLD
    assert sorted(os.listdir(tmp_path)) == ["take.csv"]


CHILD = """
import sys, time
from emodiffusion import fileio
with fileio.atomic_path(sys.argv[1], overwrite=True) as tmp:
    with open(tmp, "wb") as f:
        f.write(b"new " * 100000)
        f.flush()
        print("half written", flush=True)
        time.sleep(60)
        f.write(b"the rest")
"""


def test_a_killed_writer_leaves_the_old_file_and_the_next_write_clears_its_temporary(tmp_path):
    target = tmp_path / "take.csv"
    target.write_bytes(OLD)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(target)], stdout=subprocess.PIPE, env=env)
    try:
        assert child.stdout.readline() == b"half written\n"
        assert fileio.temporaries_of(target)  # the half-written data is in the temporary file, not the target
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == -signal.SIGKILL
    assert target.read_bytes() == OLD
    # a killed process runs no cleanup; its temporary (named with its pid) goes with the next write
    fileio.write_bytes(target, b"next", overwrite=True)
    assert target.read_bytes() == b"next"
    assert sorted(os.listdir(tmp_path)) == ["take.csv"]


def test_a_live_writers_temporary_is_left_alone(tmp_path):
    target = tmp_path / "x.txt"
    with fileio.atomic_path(target) as tmp:
        tmp.write_text("mine")
        fileio.write_text(target, "another writer's", overwrite=True)  # sweeps only dead writers' files
        assert tmp.exists()


def test_a_benchmarks_results_are_written_as_json_and_markdown_beside_each_other(tmp_path):
    import json

    stem = tmp_path / "bench"
    fileio.write_result_files(stem, {"x": 1.5}, "| x |\n")
    fileio.write_result_files(stem, {"x": 2.5}, "| y |\n")   # a rerun replaces both
    assert json.loads((tmp_path / "bench.json").read_text()) == {"x": 2.5}
    assert (tmp_path / "bench.md").read_text() == "| y |\n"
