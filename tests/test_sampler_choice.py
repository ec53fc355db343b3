"""benchmarks/sampler_quality.py's rule for the default sampler: its settings parser, the seed
spread, and that a setting collapsing every seed onto one face does not count as holding quality."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import sampler_quality as sq  # noqa: E402


def test_settings_parse_and_always_include_the_reference():
    assert sq.parse_settings("dpmpp:5, ddim:2") == [("ddim", 50), ("dpmpp", 5), ("ddim", 2)]
    assert sq.parse_settings("ddim:1,ddim:50") == [("ddim", 1), ("ddim", 50)]
    assert sq.parse_settings("dpmpp:5", with_reference=False) == [("dpmpp", 5)]


@pytest.mark.parametrize("text, named", [("euler:5", "'euler:5'"), ("ddim:0", "'ddim:0'"), ("ddim", "'ddim'"),
                                         ("ddim:2,ddim:2", "given twice")])
def test_bad_settings_are_refused_by_name(text, named):
    with pytest.raises(ValueError, match=named):
        sq.parse_settings(text)


def test_seed_spread_is_the_rms_difference_between_seeds():
    a = [np.zeros((4, 51)), np.zeros((2, 51))]
    b = [np.full((4, 51), 0.3), np.full((2, 51), 0.1)]
    assert sq.seed_spread([a, b]) == pytest.approx(0.2)          # mean over clips of 0.3 and 0.1
    assert sq.seed_spread([a, a, b]) == pytest.approx((0.0 + 0.3 + 0.3 + 0.0 + 0.1 + 0.1) / 6)


def row(fbe, spread):
    cell = {"mean": fbe, "ci95": 0.01}
    return {"mouth_FBE": cell, "upper_FBE": cell, "EBE": cell, "FDD": cell, "seed_spread": spread}


def test_a_setting_holds_only_with_its_quality_and_its_spread():
    ref = row(0.20, 0.10)
    assert sq.holds(row(0.205, 0.08), ref)
    assert not sq.holds(row(0.22, 0.08), ref)      # FBE outside the reference's interval
    assert not sq.holds(row(0.18, 0.01), ref)      # better FBE, but every seed gives the same face
    smooth = row(0.19, 0.08)
    smooth["FDD"] = {"mean": 0.25, "ci95": 0.0}
    assert not sq.holds(smooth, ref)               # the upper face's motion smoothed away


def test_the_choice_is_the_fewest_steps_that_hold_then_the_first_listed():
    settings = [("ddim", 50), ("ddim", 2), ("dpmpp", 2), ("ddim", 1), ("dpmpp", 5)]
    rows = {f"{s} {n}": {"holds_quality": True} for s, n in settings}
    rows["ddim 1"]["holds_quality"] = False
    assert sq.choose(rows, settings) == "ddim 2"
    assert sq.choose(rows, [settings[0], settings[2], settings[1], settings[3], settings[4]]) == "dpmpp 2"
    rows["ddim 2"]["holds_quality"] = rows["dpmpp 2"]["holds_quality"] = False
    assert sq.choose(rows, settings) == "dpmpp 5"
