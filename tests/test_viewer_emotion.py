"""The viewer's emotion strip (issue 13), in headless Chromium: an animation whose file carries an
emotion track shows, under the curve plot, the most probable emotion at the clock's time and its
intensity; a file without a track shows no strip. The .npz case checks the track survives the
server's re-encoding as ARKit JSON (serve/inputs.py)."""

from __future__ import annotations

import numpy as np
import pytest

from emodiffusion.animation import EmotionTrack
from emodiffusion.emotions import EMOTIONS
from emodiffusion.export.files import export_animation
from emodiffusion.serve import ViewerHTTPServer, ViewerSession
from tests.browser import support
from tests.browser.support import FPS, curves_a, wait_for


def track() -> EmotionTrack:
    """Windows at 0.5, 1.5, 2.5, 3.5 s: happy twice (intensity 0.8), then sad twice (0.3)."""
    probs = np.full((4, len(EMOTIONS)), 0.02, np.float32)
    probs[:2, EMOTIONS.index("happy")] = 0.84
    probs[2:, EMOTIONS.index("sad")] = 0.84
    return EmotionTrack(times=np.array([0.5, 1.5, 2.5, 3.5], np.float32), probabilities=probs,
                        intensity=np.array([0.8, 0.8, 0.3, 0.3], np.float32))


driver = support.driver_fixture()


@pytest.fixture()
def open_page(driver):
    servers = []

    def open_(path):
        server = ViewerHTTPServer(ViewerSession.from_paths(animation=path), port=0).start_background()
        servers.append(server)
        driver.get(server.url)
        return wait_for(driver, lambda s: s["ready"] and s["loads"] >= 1, "the animation to load")

    yield open_
    for server in servers:
        server.close()


def strip_at(driver, seconds: float) -> dict:
    driver.execute_script("window.viewer.seek(arguments[0])", seconds)
    s = wait_for(driver, lambda s: abs(s["time"] - seconds) < 1e-3, f"the clock at {seconds} s")
    return {"state": s["emotion"],
            "shown": driver.execute_script("return document.querySelector('#emotion-strip').dataset.emotion"),
            "text": driver.find_element("css selector", "#emotion-strip .emotion-now").text,
            "visible": driver.find_element("id", "emotion-strip").is_displayed()}


@pytest.mark.parametrize("suffix", [".json", ".npz"])
def test_strip_shows_the_leading_emotion_at_the_clock(driver, open_page, tmp_path, suffix):
    path = tmp_path / f"take{suffix}"
    export_animation(curves_a(), FPS, path, emotion=track())
    s = open_page(path)
    assert s["errors"] == [], s["errors"]
    early, late = strip_at(driver, 1.0), strip_at(driver, 3.0)
    assert early["visible"] and late["visible"]
    assert early["shown"] == "happy" and early["text"].startswith("happy 0.84")
    assert "intensity 0.80" in early["text"]
    assert late["shown"] == "sad" and late["text"].startswith("sad 0.84") and "intensity 0.30" in late["text"]
    assert early["state"]["name"] == "happy" and late["state"]["intensity"] == pytest.approx(0.3, abs=1e-4)
    legend = driver.find_element("css selector", "#emotion-strip .emotion-legend").text.split()
    assert legend == ["happy", "sad"]


def test_no_track_no_strip(driver, open_page, tmp_path):
    path = tmp_path / "plain.json"
    export_animation(curves_a(), FPS, path)
    s = open_page(path)
    assert s["errors"] == [] and s["emotion"] is None
    assert not driver.find_element("id", "emotion-strip").is_displayed()
