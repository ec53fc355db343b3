"""benchmarks/speed_table.py's table: ratios to the reference's fastest run (or, in results written
before that rule, its median), and the issue-14 targets read from those ratios."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import speed_table as st  # noqa: E402

REF = "wav2vec2-large-xlsr-53 forward (reference)"


def result(**extra):
    rows = {"default": 0.1, st.DDIM50_ROW: 1.0, st.PAPER_ROW: 3.0, REF: 4.0}
    return {"rows": {k: {"seconds_median": v} for k, v in rows.items()}, "reference": REF, "rounds": 5,
            "audio_seconds": 10.0, "machine": "test", "load_average_start": [0.1], "load_average_end": [0.1],
            "date": "today", "targets": st.targets([0.1 / 2.0, 1.0 / 2.0, 3.0 / 2.0]), **extra}


def test_ratios_are_to_the_fastest_run_when_it_is_recorded():
    text = st.render(result(reference_seconds=2.0))
    assert "| default | 0.100 | 0.0500 (1/20) |" in text
    assert f"| {REF} | 2.000 (fastest run) | 1.0000 (1/1) |" in text
    assert "fastest run, in the rounds or 5 more back to back (2.000 s; its median in the rounds 4.000 s)" in text
    assert "paper-size denoisers at DDIM 50 < the reference: NOT met" in text


def test_results_from_before_the_rule_are_rendered_against_the_median():
    text = st.render(result())
    assert "| default | 0.100 | 0.0250 (1/40) |" in text
    assert "ratios to the reference's median" in text and "fastest run" not in text


def test_only_the_start_load_marks_a_busy_machine_and_the_spread_is_shown():
    # the end's load counts the benchmark's own threads: a quiet start is a quiet machine
    quiet = st.render(result(load_average_end=[1.9], threads=2))
    assert "busy machine" not in quiet and "(this run's own 2 thread(s) included)" in quiet
    assert "busy machine" in st.render(result(load_average_start=[1.5]))
    assert "busy machine" in st.render(result(load_average_end=[3.5], threads=2))  # others came during the run
    spread = result(reference_seconds=2.0, reference_back_to_back=[2.0, 2.5])
    spread["rows"]["default"]["seconds_all"] = [0.09, 0.1, 0.12]
    spread["rows"][REF]["seconds_all"] = [4.0, 4.5]
    assert "the default row took 0.090 to 0.120 s over the rounds, the reference 2.000 to 4.500 s" in st.render(spread)
