"""Support for the viewer tests: test files with known curves, the vendored three.js build,
and a headless Chromium (Debian's) driven by Selenium through Debian's chromedriver.

Everything missing is installed when it can be: the npm packages into web/node_modules/
(git-ignored) by ``npm ci``, Chromium by tools/install_browser_test_deps.sh (apt, as root).
Where that cannot work (no npm, no apt, not root) the caller skips with the reason returned.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from emodiffusion.blendshapes import MODEL_51
from emodiffusion.fileio import write_json, write_wav

REPO = Path(__file__).resolve().parents[2]
WEB = REPO / "web"
VENDOR_ENTRY = REPO / "emodiffusion" / "serve" / "static" / "vendor" / "three" / "build" / "three.module.js"
INSTALL_SCRIPT = REPO / "tools" / "install_browser_test_deps.sh"
CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")

# The flags measured to work here (docs/toolchain.md), plus autoplay without a gesture and an
# explicit opt-in to software WebGL (Chromium warns that the silent fallback is going away).
CHROMIUM_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic",
    "--autoplay-policy=no-user-gesture-required", "--enable-unsafe-swiftshader", "--window-size=1400,900",
)

FPS = 25
FRAMES = 100  # 4 s


# ---------------------------------------------------------------------------------------------
# Test files with known, distinct curves
# ---------------------------------------------------------------------------------------------

def curves_a() -> np.ndarray:
    """[100, 51]: jawOpen a ramp 0 -> 1, browInnerUp a sine (period 2 s), a blink every second."""
    t = np.arange(FRAMES) / FPS
    values = np.zeros((FRAMES, len(MODEL_51)), dtype=np.float64)
    values[:, MODEL_51.index("jawOpen")] = np.linspace(0.0, 1.0, FRAMES)
    values[:, MODEL_51.index("browInnerUp")] = 0.5 + 0.5 * np.sin(2 * np.pi * t / 2.0)
    values[:, MODEL_51.index("eyeBlinkLeft")] = (np.arange(FRAMES) % FPS < 4).astype(float)
    values[:, MODEL_51.index("mouthSmileLeft")] = 0.6
    return np.round(values, 6)


def curves_b() -> np.ndarray:
    """[100, 51]: like A but jawOpen ramps down and browInnerUp is a slower cosine."""
    values = curves_a()
    t = np.arange(FRAMES) / FPS
    values[:, MODEL_51.index("jawOpen")] = np.linspace(1.0, 0.0, FRAMES)
    values[:, MODEL_51.index("browInnerUp")] = np.round(0.5 + 0.4 * np.cos(2 * np.pi * t / 4.0), 6)
    return values


def write_arkit_json(path: Path, values: np.ndarray, names=MODEL_51, fps: float = FPS) -> Path:
    return write_json(path, {"names": list(names), "fps": fps, "frames": values.tolist()}, indent=None)


def write_tone(path: Path, seconds: float = FRAMES / FPS, sample_rate: int = 16000) -> Path:
    """A few seconds of a quiet 220 Hz tone with a 3 Hz tremolo (so it is not silence)."""
    t = np.arange(int(seconds * sample_rate)) / sample_rate
    samples = 0.2 * np.sin(2 * np.pi * 220 * t) * (0.6 + 0.4 * np.sin(2 * np.pi * 3 * t))
    return write_wav(path, samples.astype(np.float32), sample_rate)


def rename_glb_targets(data: bytes, rename) -> bytes:
    """The GLB with every mesh's ``extras.targetNames`` passed through ``rename`` (binary chunk kept)."""
    json_length = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + json_length])
    binary = data[20 + json_length:]  # the BIN chunk with its own header, unchanged
    for mesh in doc["meshes"]:
        mesh["extras"]["targetNames"] = [rename(n) for n in mesh["extras"]["targetNames"]]
    text = json.dumps(doc).encode("utf-8")
    text += b" " * (-len(text) % 4)  # chunks are 4-byte aligned; JSON pads with spaces
    body = struct.pack("<II", len(text), 0x4E4F534A) + text + binary
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


# ---------------------------------------------------------------------------------------------
# Installation of what the browser tests need
# ---------------------------------------------------------------------------------------------

def _tail(text: str, lines: int = 15) -> str:
    return "\n".join(text.strip().splitlines()[-lines:])


def ensure_vendor() -> str | None:
    """Build emodiffusion/serve/static/vendor/ when missing; returns a skip reason or None."""
    if VENDOR_ENTRY.is_file():
        return None
    npm, node = shutil.which("npm"), shutil.which("node")
    if npm is None or node is None:
        return "npm/node not found: cannot build the viewer's vendored three.js (make web)"
    for command in ([npm, "ci", "--no-audit", "--no-fund"], [node, "build.mjs"]):
        done = subprocess.run(command, cwd=WEB, capture_output=True, text=True, timeout=600)
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(command)} in {WEB} failed:\n{_tail(done.stdout + done.stderr)}")
    if not VENDOR_ENTRY.is_file():
        raise RuntimeError(f"web/build.mjs ran but {VENDOR_ENTRY} is still missing")
    return None


def ensure_chromium() -> str | None:
    """Install Debian's chromium and chromedriver when missing; returns a skip reason or None."""
    if CHROMIUM.is_file() and CHROMEDRIVER.is_file():
        return None
    if shutil.which("apt-get") is None:
        return f"{CHROMIUM} or {CHROMEDRIVER} missing and no apt-get to install them"
    if os.geteuid() != 0:
        return f"{CHROMIUM} or {CHROMEDRIVER} missing; run `sudo {INSTALL_SCRIPT}` (tests are not root)"
    done = subprocess.run(["bash", str(INSTALL_SCRIPT)], capture_output=True, text=True, timeout=900)
    if done.returncode != 0:
        return f"{INSTALL_SCRIPT} failed (exit {done.returncode}):\n{_tail(done.stdout + done.stderr)}"
    return None


def browser_or_skip(extra_flags: tuple[str, ...] = ()):
    """For a module-scoped fixture: a started driver, or the test skipped with the reason (no
    selenium, no three.js build, no chromium)."""
    import pytest

    pytest.importorskip("selenium", reason="selenium is not installed (pip install -e '.[dev]')")
    for reason in (ensure_vendor(), ensure_chromium()):
        if reason:
            pytest.skip(reason)
    return start_chromium(extra_flags)


def driver_fixture(extra_flags: tuple[str, ...] = ()):
    """A module-scoped pytest fixture ``driver``: a started Chromium for the module's tests, quit after
    them (skipped with the reason when a piece is missing). Use: ``driver = support.driver_fixture()``."""
    import pytest

    @pytest.fixture(scope="module")
    def driver():
        drv = browser_or_skip(extra_flags)
        yield drv
        stop_chromium(drv)

    return driver


def start_chromium(extra_flags: tuple[str, ...] = ()):
    """A Selenium driver on a fresh headless Chromium profile (the caller quits it)."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    # Selenium must not try to download a driver or a browser: both are Debian's.
    os.environ["SE_OFFLINE"] = "true"
    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for flag in CHROMIUM_FLAGS + tuple(extra_flags):
        options.add_argument(flag)
    profile = tempfile.mkdtemp(prefix="emodiffusion-chromium-")
    options.add_argument(f"--user-data-dir={profile}")
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=options)
    driver.set_script_timeout(30)
    driver.profile_dir = profile
    return driver


def stop_chromium(driver) -> None:
    try:
        driver.quit()
    finally:
        shutil.rmtree(driver.profile_dir, ignore_errors=True)


# ---------------------------------------------------------------------------------------------
# Reading the page
# ---------------------------------------------------------------------------------------------

def state(driver) -> dict:
    return driver.execute_script("return window.viewerState ? JSON.parse(JSON.stringify(window.viewerState)) : null")


def wait_for(driver, predicate, what: str, timeout: float = 30.0) -> dict:
    """Poll window.viewerState until ``predicate(state)``; fail with the page's last state and log."""
    deadline = time.monotonic() + timeout
    last = None
    while time.monotonic() < deadline:
        last = state(driver)
        if last is not None and predicate(last):
            return last
        time.sleep(0.05)
    logs = "\n".join(str(entry.get("message")) for entry in driver.get_log("browser"))
    summary = json.dumps({k: v for k, v in (last or {}).items() if k not in ("panes", "influences", "enabled")})
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}; state: {summary}\nbrowser log:\n{logs}")
