"""The service's page in headless Chromium: upload speech, the animation and audio land in the viewer."""

from __future__ import annotations

import time

import pytest

pytest.importorskip("fastapi")
from tests.browser import support  # noqa: E402
from tests.browser.support import wait_for  # noqa: E402


# Chromium's fake microphone (a beep) stands in for a real one, and no permission prompt shows.
FAKE_MICROPHONE = ("--use-fake-device-for-media-stream", "--use-fake-ui-for-media-stream")


driver = support.driver_fixture(FAKE_MICROPHONE)


@pytest.fixture(scope="module")
def server():
    from emodiffusion.pipeline import DEFAULT_CHECKPOINT
    from emodiffusion.pipeline import EmoDiffusionPipeline
    from emodiffusion.service import ServiceConfig, create_app
    from tests.test_service import Server

    pipe = EmoDiffusionPipeline.from_pretrained(DEFAULT_CHECKPOINT)
    pipe.settings.steps = 2   # the page asks for the checkpoint's steps; few keep the test quick
    with Server(create_app(pipe, ServiceConfig())) as s:
        yield s


def live_state(driver) -> dict:
    return driver.execute_script("return window.liveState ? JSON.parse(JSON.stringify(window.liveState)) : null")


def wait_live(driver, status: str, timeout: float = 120.0) -> dict:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        s = live_state(driver)
        if s and s["status"] in (status, "error"):
            return s
        time.sleep(0.1)
    raise AssertionError(f"the page never reached {status!r}: {live_state(driver)}")


def test_upload_in_the_page_animates_and_plays(driver, server, tmp_path):
    speech = support.write_tone(tmp_path / "speech.wav", seconds=2.0)
    driver.get(server.url + "/")
    wait_for(driver, lambda s: s["ready"], "the viewer to start")
    driver.find_element("id", "live-file").send_keys(str(speech))
    s = wait_live(driver, "done")
    assert s["status"] == "done" and s["error"] is None and s["frames"] == 50, s
    v = wait_for(driver, lambda v: v["loads"] >= 2 and v["hasAudio"], "the animation and its audio")
    assert v["panes"][0]["label"] == "speech.json" and v["panes"][0]["frameCount"] == 50
    assert "50 frames" in driver.find_element("id", "live-status").text
    # a file that is not audio: the page shows the service's reason
    bad = tmp_path / "notes.txt"
    bad.write_text("hello")
    driver.find_element("id", "live-file").send_keys(str(bad))
    end = time.monotonic() + 30
    while live_state(driver)["requests"] < 2 or live_state(driver)["status"] == "working":
        assert time.monotonic() < end
        time.sleep(0.1)
    s = live_state(driver)
    assert s["status"] == "error" and "415" in s["error"] and "unsupported media type" in s["error"], s


def test_recording_from_the_microphone(driver, server):
    driver.get(server.url + "/")
    wait_for(driver, lambda s: s["ready"], "the viewer to start")
    driver.find_element("id", "live-record").click()
    wait_live(driver, "recording", timeout=20)
    time.sleep(1.5)
    driver.find_element("id", "live-record").click()   # Stop: the recording is sent to /v1/animate
    s = wait_live(driver, "done")
    assert s["status"] == "done" and s["error"] is None and s["frames"] >= 25, s
    v = wait_for(driver, lambda v: v["loads"] >= 2 and v["hasAudio"], "the recording's animation and audio")
    assert v["panes"][0]["label"] in ("recording.json",) and v["panes"][0]["frameCount"] == s["frames"]
