"""End-to-end tests of the viewer page in headless Chromium (Debian's), driven by Selenium.

The tests write animations with known curves (jawOpen a ramp, browInnerUp a sine) and a WAV,
serve them, press play and check that the morph influences the page applies follow the file at
the audio's clock, then scrub, switch a channel off, compare two files and load files by hand.
"""

from __future__ import annotations

import io
import math
import time

import numpy as np
import pytest

from emodiffusion.blendshapes import MODEL_51, UPPER_FACE_NAMES, to_pascal
from emodiffusion.serve import ViewerHTTPServer, ViewerSession
from tests.browser import support
from tests.browser.support import FPS, curves_a, curves_b, state, wait_for

JAW, BROW = MODEL_51.index("jawOpen"), MODEL_51.index("browInnerUp")
TOL = 1e-4  # float32 influences against the file's 6-decimal values


driver = support.driver_fixture()


@pytest.fixture()
def files(tmp_path):
    paths = {
        "a": support.write_arkit_json(tmp_path / "a.json", curves_a()),
        # B spells its names in upper case: the page must match them by name, not by position.
        "b": support.write_arkit_json(tmp_path / "b.json", curves_b(), names=[n.upper() for n in MODEL_51]),
        "audio": support.write_tone(tmp_path / "tone.wav"),
    }
    return paths


@pytest.fixture()
def open_page(driver):
    servers = []

    def open_(**session_files):
        server = ViewerHTTPServer(ViewerSession.from_paths(**session_files), port=0).start_background()
        servers.append(server)
        driver.get(server.url)
        expected = sum(1 for v in session_files.values() if v is not None)
        return wait_for(driver, lambda s: s["ready"] and s["loads"] >= expected, f"{expected} files to load")

    yield open_
    for server in servers:
        server.close()


def check_follows(s: dict, values: np.ndarray, pane: int = 0) -> None:
    """The influences a pane shows are the file's values at the frame of the clock's time."""
    p = s["panes"][pane]
    position = s["time"] * FPS
    expected_frame = min(int(math.floor(position + 1e-6)), len(values) - 1)
    # Exactly the frame of the time, except within 0.1 ms of a frame boundary (float rounding).
    on_boundary = abs(position - round(position)) < 1e-4 * FPS
    assert p["frame"] == expected_frame or (on_boundary and abs(p["frame"] - expected_frame) == 1), \
        (s["time"], p["frame"])
    assert p["influences"]["jawOpen"] == pytest.approx(values[p["frame"], JAW], abs=TOL)
    assert p["influences"]["browInnerUp"] == pytest.approx(values[p["frame"], BROW], abs=TOL)


def non_blank_png(png: bytes) -> np.ndarray:
    from PIL import Image

    image = Image.open(io.BytesIO(png))
    assert image.format == "PNG"
    pixels = np.asarray(image.convert("RGB")).astype(np.int16)
    assert pixels.shape[0] > 100 and pixels.shape[1] > 100
    assert pixels.std() > 10, "screenshot is (nearly) one colour"
    return pixels


def set_slider(driver, seconds: float) -> None:
    driver.execute_script(
        "const s = document.querySelector('#time-slider'); s.value = arguments[0];"
        "s.dispatchEvent(new Event('input', {bubbles: true}));", seconds)


def test_playback_follows_the_file_at_the_audio_clock(driver, open_page, files, tmp_path):
    s = open_page(animation=files["a"], audio=files["audio"])
    assert s["hasAudio"] and not s["playing"] and s["frame"] == 0
    assert s["duration"] == pytest.approx(4.0, abs=0.01)
    assert s["panes"][0]["head"] in ("builtin", "procedural")
    values = curves_a()
    driver.find_element("id", "play").click()
    wait_for(driver, lambda s: s["playing"] and s["time"] > 0.3, "playback to start")
    samples = []
    for _ in range(8):
        time.sleep(0.2)
        samples.append(state(driver))
    for s in samples:
        check_follows(s, values)
    times = [s["time"] for s in samples]
    frames = [s["frame"] for s in samples]
    assert all(b >= a for a, b in zip(times, times[1:])) and times[-1] > times[0] + 0.5
    assert len(set(frames)) >= 4, frames
    assert len({round(s["influences"]["jawOpen"], 4) for s in samples}) >= 4  # the ramp moves

    png_path = tmp_path / "viewer.png"
    assert driver.save_screenshot(str(png_path))
    pixels = non_blank_png(png_path.read_bytes())
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 100
    # The 3D view itself rendered a face: its centre is not the background colour (238, 240, 243).
    canvas = non_blank_png(driver.find_element("css selector", "#pane-a canvas").screenshot_as_png)
    h, w, _ = canvas.shape
    centre = canvas[h // 3: 2 * h // 3, w // 3: 2 * w // 3]
    assert np.mean(np.abs(centre - np.array([238, 240, 243])).sum(axis=-1) > 30) > 0.5

    wait_for(driver, lambda s: not s["playing"], "the end of the audio", timeout=15)
    assert state(driver)["frame"] >= 95


def test_scrub_to_a_time(driver, open_page, files):
    open_page(animation=files["a"], audio=files["audio"])
    values = curves_a()
    set_slider(driver, 2.5)
    s = wait_for(driver, lambda s: abs(s["time"] - 2.5) < 0.01, "the slider's seek to 2.5 s")
    assert s["frame"] == 62 and not s["playing"]
    check_follows(s, values)
    set_slider(driver, 0.9)
    s = wait_for(driver, lambda s: abs(s["time"] - 0.9) < 0.01, "the slider's seek to 0.9 s")
    assert s["frame"] == 22
    check_follows(s, values)
    # A click on the curve plot seeks too: three quarters across its plotting area is about 3 s.
    plot = driver.find_element("id", "plot")
    width = plot.size["width"]
    from selenium.webdriver.common.action_chains import ActionChains

    left, right = 34, 8  # the plot's margins (plot.js)
    x = left + 0.75 * (width - left - right)
    ActionChains(driver).move_to_element_with_offset(plot, int(x - width / 2), 0).click().perform()
    s = wait_for(driver, lambda s: abs(s["time"] - 3.0) < 0.1, "the plot click's seek to about 3 s")
    check_follows(s, values)


def test_toggling_channels_off_and_on(driver, open_page, files):
    open_page(animation=files["a"], audio=files["audio"])
    values = curves_a()
    set_slider(driver, 3.0)
    s = wait_for(driver, lambda s: abs(s["time"] - 3.0) < 0.01, "seek to 3 s")
    assert s["influences"]["jawOpen"] == pytest.approx(values[75, JAW], abs=TOL) and values[75, JAW] > 0.5
    jaw_box = driver.find_element("css selector", 'input.channel-on[data-name="jawOpen"]')
    jaw_box.click()
    s = wait_for(driver, lambda s: not s["enabled"]["jawOpen"] and s["influences"]["jawOpen"] == 0, "jawOpen off")
    assert s["influences"]["browInnerUp"] == pytest.approx(values[75, BROW], abs=TOL)  # the others stay
    jaw_box.click()
    wait_for(driver, lambda s: abs(s["influences"]["jawOpen"] - values[75, JAW]) < TOL, "jawOpen back on")
    # "Upper face" keeps only the brows, lids and eyes.
    driver.find_element("id", "upper-only").click()
    s = wait_for(driver, lambda s: not s["enabled"]["jawOpen"], "the upper-face preset")
    assert all(s["enabled"][n] for n in UPPER_FACE_NAMES)
    assert s["influences"]["jawOpen"] == 0
    assert s["influences"]["browInnerUp"] == pytest.approx(values[75, BROW], abs=TOL)
    driver.find_element("id", "all-on").click()
    wait_for(driver, lambda s: all(s["enabled"].values()), "all channels on")


def test_side_by_side_compare_of_two_files(driver, open_page, files):
    s = open_page(animation=files["a"], compare=files["b"], audio=files["audio"])
    assert s["compare"] and s["panes"][1]["visible"]
    assert driver.find_element("id", "pane-b").is_displayed()
    a, b = curves_a(), curves_b()
    set_slider(driver, 1.0)
    s = wait_for(driver, lambda s: abs(s["time"] - 1.0) < 0.01, "seek to 1 s")
    check_follows(s, a, pane=0)
    check_follows(s, b, pane=1)  # B's upper-case names were matched by name
    assert s["panes"][0]["influences"]["jawOpen"] != pytest.approx(s["panes"][1]["influences"]["jawOpen"], abs=0.1)
    driver.find_element("id", "play").click()
    time.sleep(0.6)
    s = state(driver)
    check_follows(s, a, pane=0)
    check_follows(s, b, pane=1)
    assert s["panes"][0]["frame"] == s["panes"][1]["frame"]  # one clock drives both
    driver.find_element("id", "play").click()
    # Blind A/B: the labels hide the file names until revealed.
    driver.find_element("id", "blind").click()
    labels = {driver.find_element("css selector", f"#pane-{x} .pane-label").text for x in "ab"}
    assert labels == {"Left", "Right"}
    driver.find_element("id", "reveal").click()
    assert driver.find_element("css selector", "#pane-b .pane-label").text == "B: b.json"
    # Switching side by side off leaves one face.
    driver.find_element("id", "compare").click()
    s = wait_for(driver, lambda s: not s["compare"], "compare off")
    assert not driver.find_element("id", "pane-b").is_displayed()


def test_files_opened_in_the_page_json_glb_and_audio(driver, open_page, files, tmp_path):
    gltf = pytest.importorskip("emodiffusion.export.gltf", reason="the export package's GLB writer is absent")
    glb_values = curves_b()
    glb = tmp_path / "b_head.glb"
    glb.write_bytes(gltf.head_glb(glb_values.astype(np.float32), FPS))
    s = open_page()
    assert s["loads"] == 0 and s["panes"][0]["label"] is None
    driver.find_element("id", "file-a").send_keys(str(files["a"]))
    wait_for(driver, lambda s: s["loads"] == 1 and s["panes"][0]["label"] == "a.json", "a.json from the file input")
    driver.find_element("id", "file-b").send_keys(str(glb))
    wait_for(driver, lambda s: s["loads"] == 2 and s["panes"][1]["label"] == "b_head.glb", "the GLB")
    driver.find_element("id", "file-audio").send_keys(str(files["audio"]))
    s = wait_for(driver, lambda s: s["loads"] == 3 and s["hasAudio"], "the audio from the file input")
    assert s["panes"][1]["head"] == "file" and s["panes"][1]["kind"] == "glb"  # the GLB's own mesh
    assert s["panes"][1]["frameCount"] == len(glb_values)
    set_slider(driver, 2.0)
    s = wait_for(driver, lambda s: abs(s["time"] - 2.0) < 0.01, "seek to 2 s")
    check_follows(s, curves_a(), pane=0)
    check_follows(s, glb_values, pane=1)

    # A head of one's own whose targets are named in PascalCase (VRM perfect sync style).
    head = tmp_path / "pascal_head.glb"
    head.write_bytes(support.rename_glb_targets(gltf.head_glb(curves_a()[:1].astype(np.float32), FPS), to_pascal))
    driver.find_element("id", "file-head").send_keys(str(head))
    s = wait_for(driver, lambda s: s["loads"] == 4 and s["panes"][0]["head"] == "custom", "the head GLB")
    assert s["panes"][1]["head"] == "file"  # B keeps the mesh of its own GLB
    check_follows(s, curves_a(), pane=0)
    assert set(s["panes"][0]["influences"]) == set(MODEL_51)  # matched whatever the casing
    # A GLB whose targets carry no ARKit names is refused as a head, with its name.
    nameless = tmp_path / "nameless.glb"
    nameless.write_bytes(support.rename_glb_targets(head.read_bytes(), lambda n: f"shape_{len(n)}_{n[::-1]}"))
    driver.find_element("id", "file-head").send_keys(str(nameless))
    s = wait_for(driver, lambda s: s["errors"], "the nameless head's error")
    assert "nameless.glb: no morph targets with ARKit names" in s["errors"][0]
    assert s["panes"][0]["head"] == "custom" and s["loads"] == 4  # the previous head stays


def test_a_bad_file_is_reported_with_its_field(driver, open_page, tmp_path):
    bad = tmp_path / "bad.json"
    names = list(MODEL_51)
    names[3] = "eyeLookOutLeftt"
    support.write_arkit_json(bad, curves_a(), names=names)
    open_page()
    driver.find_element("id", "file-a").send_keys(str(bad))
    s = wait_for(driver, lambda s: s["errors"], "an error message")
    assert "bad.json" in s["errors"][0] and "names[3]" in s["errors"][0] and "eyeLookOutLeftt" in s["errors"][0]
    assert "eyeLookOutLeftt" in driver.find_element("id", "messages").text
    assert s["loads"] == 0


def test_the_page_loads_nothing_from_outside_the_server(driver, open_page, files):
    open_page(animation=files["a"], audio=files["audio"])
    origin = driver.execute_script("return location.origin")
    urls = driver.execute_script("return performance.getEntriesByType('resource').map(e => e.name)")
    assert any("/static/vendor/three/build/three.module.js" in u for u in urls)
    outside = [u for u in urls if not (u.startswith(origin + "/") or u.startswith("blob:"))]
    assert outside == []


def test_pickers_name_the_files_given_on_the_command_line(driver, open_page, files):
    """Before: each file input said "No file chosen" although the page showed the files."""
    open_page(animation=files["a"], compare=files["b"], audio=files["audio"])
    chosen = {x: driver.find_element("id", f"chosen-{x}").text for x in ("a", "b", "audio", "head")}
    assert chosen == {"a": "a.json", "b": "b.json", "audio": "tone.wav", "head": "built-in"}
    colour = driver.execute_script("return getComputedStyle(document.querySelector('#file-a')).color")
    assert colour in ("rgba(0, 0, 0, 0)", "transparent")     # the browser's own caption is hidden
