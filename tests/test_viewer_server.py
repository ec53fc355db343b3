"""The viewer's server and its input checks, without a browser: routes, conversions, errors, CLI."""

from __future__ import annotations

import json
import os
import re
import struct
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from emodiffusion.blendshapes import APPLE_52, MODEL_51, UPPER_FACE_NAMES
from emodiffusion.cli import app
from emodiffusion.serve import ViewerHTTPServer, ViewerInputError, ViewerSession, load_animation, load_audio
from emodiffusion.serve import viewer as viewer_module
from tests.browser import support
from tests.browser.support import curves_a

STATIC = Path(viewer_module.__file__).parent / "static"


@pytest.fixture()
def vendor():
    reason = support.ensure_vendor()
    if reason:
        pytest.skip(reason)


@pytest.fixture()
def served(tmp_path, vendor):
    anim = support.write_arkit_json(tmp_path / "a.json", curves_a())
    audio = support.write_tone(tmp_path / "a.wav", seconds=0.5)
    server = ViewerHTTPServer(ViewerSession.from_paths(anim, audio=audio), port=0).start_background()
    yield server, anim, audio
    server.close()


def get(server, path):
    with urllib.request.urlopen(server.url.rstrip("/") + path, timeout=10) as response:
        return response.status, response.headers.get("Content-Type"), response.read()


def get_error(server, path) -> int:
    with pytest.raises(urllib.error.HTTPError) as info:
        get(server, path)
    return info.value.code


def glb_json(data: bytes) -> dict:
    assert data[:4] == b"glTF"
    length, kind = struct.unpack_from("<II", data, 12)
    assert kind == 0x4E4F534A  # "JSON"
    return json.loads(data[20:20 + length])


# --- routes -----------------------------------------------------------------------------------

def test_page_and_session_description(served):
    server, anim, audio = served
    assert server.url.startswith("http://127.0.0.1:")
    status, kind, body = get(server, "/")
    assert status == 200 and kind.startswith("text/html") and b'type="importmap"' in body
    status, kind, body = get(server, "/static/viewer.js")
    assert kind.startswith("text/javascript")  # module scripts need a JavaScript type
    status, _, body = get(server, "/api/session")
    session = json.loads(body)
    assert session["blendshapes"]["apple52"] == list(APPLE_52)
    assert session["blendshapes"]["upper"] == list(UPPER_FACE_NAMES)
    assert session["animation"] == {"url": "/files/animation", "name": "a.json", "kind": "arkit-json", "note": ""}
    assert session["audio"]["url"] == "/files/audio" and session["compare"] is None


def test_files_are_served_as_given(served):
    server, anim, audio = served
    assert get(server, "/files/animation")[2] == anim.read_bytes()
    status, kind, body = get(server, "/files/audio")
    assert kind == "audio/wav" and body == audio.read_bytes()
    assert get_error(server, "/files/compare") == 404      # not in this session
    assert get_error(server, "/files/../a.json") == 404
    assert get_error(server, "/nothing") == 404


def test_only_files_inside_static_are_served(served):
    server, _, _ = served
    assert get(server, "/static/style.css")[0] == 200
    for path in ("/static/../viewer.py", "/static/%2e%2e/viewer.py", "/static/../../blendshapes.py", "/static/"):
        assert get_error(server, path) == 404, path


def test_builtin_head_glb_carries_the_51_targets(served):
    pytest.importorskip("emodiffusion.export.gltf", reason="the export package's GLB writer is absent")
    server, _, _ = served
    status, kind, body = get(server, "/head.glb")
    assert kind == "model/gltf-binary"
    doc = glb_json(body)
    assert doc["meshes"][0]["extras"]["targetNames"] == list(MODEL_51)
    assert json.loads(get(server, "/api/session")[2])["head"] == {"url": "/head.glb", "name": None}


def test_a_head_given_replaces_the_builtin_one(tmp_path, vendor):
    head = tmp_path / "me.glb"
    head.write_bytes(b"glTF" + struct.pack("<II", 2, 12))  # an empty but well-formed container
    server = ViewerHTTPServer(ViewerSession.from_paths(head=head), port=0).start_background()
    try:
        assert get(server, "/head.glb")[2] == head.read_bytes()
        assert json.loads(get(server, "/api/session")[2])["head"] == {"url": "/head.glb", "name": "me.glb"}
    finally:
        server.close()
    with pytest.raises(ViewerInputError, match=r"me.json: a head must be a glTF binary"):
        ViewerSession.from_paths(head=support.write_arkit_json(tmp_path / "me.json", curves_a()))


def test_static_files_reference_nothing_outside_localhost():
    # The page must load nothing from elsewhere: no absolute URL in our own page files.
    for path in STATIC.glob("*.*"):
        text = path.read_text(encoding="utf-8")
        assert not re.search(r"(https?:)?//[a-z0-9.-]+\.[a-z]{2,}", text, re.I), path


def test_missing_vendor_folder_is_explained(tmp_path, monkeypatch):
    monkeypatch.setattr(viewer_module, "VENDOR_ENTRY", tmp_path / "absent" / "three.module.js")
    with pytest.raises(viewer_module.ViewerSetupError, match="make web"):
        ViewerHTTPServer(ViewerSession(), port=0)


def test_port_in_use_is_a_clear_error(served):
    server, _, _ = served
    port = server.server_address[1]
    with pytest.raises(viewer_module.ViewerSetupError, match=f"{port}.*--port"):
        ViewerHTTPServer(ViewerSession(), port=port)


# --- animation inputs -------------------------------------------------------------------------

def test_arkit_json_with_any_casing_and_a_subset_of_names(tmp_path):
    names = ["JAWOPEN", "browinnerup"]
    path = support.write_arkit_json(tmp_path / "two.json", curves_a()[:, [MODEL_51.index("jawOpen"),
                                                                            MODEL_51.index("browInnerUp")]], names=names)
    served = load_animation(path)
    assert served.kind == "arkit-json" and served.data == path.read_bytes()


@pytest.mark.parametrize("change, message", [
    (lambda d: d["names"].__setitem__(3, "eyeLookOutLeftt"), r"names.*eyeLookOutLeftt.*did you mean eyeLookOutLeft"),
    (lambda d: d["names"].__setitem__(4, d["names"][0]), r"eyeBlinkLeft' appears twice"),
    (lambda d: d["frames"][7].pop(), r"frames\[7\] has 50 values; expected a list of 51"),
    (lambda d: d["frames"][2].__setitem__(17, "x"), r"frames\[2\]\[17\] \(jawOpen\) is 'x'"),
    (lambda d: d["frames"][2].__setitem__(17, float("nan")), r"frames\[2\]\[17\] \(jawOpen\) is nan"),
    (lambda d: d.pop("fps"), r"no field 'fps'"),
    (lambda d: d.__setitem__("fps", 0), r"field 'fps' is 0"),
    (lambda d: d.__setitem__("frames", []), r"'frames' must be a non-empty list"),
])
def test_bad_arkit_json_names_the_file_and_field(tmp_path, change, message):
    doc = {"names": list(MODEL_51), "fps": 25, "frames": curves_a()[:10].tolist()}
    change(doc)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ViewerInputError, match=message) as info:
        load_animation(path)
    assert str(path) in str(info.value)


def test_unreadable_inputs(tmp_path):
    (tmp_path / "broken.json").write_text('{"names": [')
    with pytest.raises(ViewerInputError, match=r"broken.json:1:\d+: not valid JSON"):
        load_animation(tmp_path / "broken.json")
    (tmp_path / "clip.txt").write_text("1 2 3")
    with pytest.raises(ViewerInputError, match=r"clip.txt: unknown animation type '.txt'"):
        load_animation(tmp_path / "clip.txt")
    with pytest.raises(ViewerInputError, match="no such animation file"):
        load_animation(tmp_path / "absent.json")
    (tmp_path / "fake.glb").write_bytes(b"PK\x03\x04" + bytes(20))
    with pytest.raises(ViewerInputError, match=r"fake.glb: not a glTF binary"):
        load_animation(tmp_path / "fake.glb")
    (tmp_path / "short.glb").write_bytes(b"glTF" + struct.pack("<II", 2, 400) + bytes(20))
    with pytest.raises(ViewerInputError, match=r"header says 400 bytes but the file has 32"):
        load_animation(tmp_path / "short.glb")


def test_npy_and_livelinkface_csv_are_converted_to_arkit_json(tmp_path):
    export = pytest.importorskip("emodiffusion.export", reason="the export package is absent")
    values = curves_a().astype(np.float32)
    np.save(tmp_path / "clip.npy", values, allow_pickle=False)
    served = load_animation(tmp_path / "clip.npy", npy_fps=30)
    doc = json.loads(served.data)
    assert doc["names"] == list(MODEL_51) and doc["fps"] == 30
    np.testing.assert_allclose(doc["frames"], values, atol=1e-6)
    assert served.note == "converted from .npy (30 fps)"

    export.export_animation(values, 25, tmp_path / "take.csv")  # Live Link Face CSV at 60 fps
    doc = json.loads(load_animation(tmp_path / "take.csv").data)
    assert doc["fps"] == 60 and len(doc["frames"]) == 239   # at the CSV's own rate, not squeezed to 25
    smooth = [MODEL_51.index("jawOpen"), MODEL_51.index("browInnerUp")]
    at25 = np.asarray(doc["frames"])[::12][:, smooth]        # every 12th 60 fps frame falls on a 25 fps one
    np.testing.assert_allclose(at25, values[::5][:len(at25), smooth], atol=2e-3)

    np.save(tmp_path / "wrong.npy", values[:, :40], allow_pickle=False)
    with pytest.raises(ViewerInputError, match=r"wrong.npy.*\(100, 40\)"):
        load_animation(tmp_path / "wrong.npy")


def test_beat_and_audio2face_json_are_converted(tmp_path):
    export = pytest.importorskip("emodiffusion.export", reason="the export package is absent")
    jaw = MODEL_51.index("jawOpen")
    t = np.arange(121) / 60.0  # 2 s at 60 fps, as BEAT captures
    weights = np.zeros((len(t), len(MODEL_51)))
    weights[:, jaw] = t / 2.0
    beat = {"names": list(MODEL_51), "frames": [{"time": float(x), "weights": w.tolist()} for x, w in zip(t, weights)]}
    (tmp_path / "beat.json").write_text(json.dumps(beat))
    served = load_animation(tmp_path / "beat.json")
    doc = json.loads(served.data)
    assert doc["fps"] == 60 and len(doc["frames"]) == 121 and "BEAT JSON (60 fps)" in served.note
    np.testing.assert_allclose(np.asarray(doc["frames"])[:, jaw], t / 2.0, atol=1e-5)

    export.export_animation(curves_a().astype(np.float32), 25, tmp_path / "a2f.json", format="audio2face-json")
    served = load_animation(tmp_path / "a2f.json")
    assert "Audio2Face JSON" in served.note
    np.testing.assert_allclose(json.loads(served.data)["frames"], curves_a(), atol=1e-5)


def test_audio_the_browser_cannot_play_is_decoded_to_wav(tmp_path):
    import soundfile as sf

    t = np.arange(8000) / 8000
    sf.write(tmp_path / "tone.aiff", (0.1 * np.sin(2 * np.pi * 300 * t)).astype(np.float32), 8000)
    served = load_audio(tmp_path / "tone.aiff")
    assert served.content_type == "audio/wav" and served.data[:4] == b"RIFF"
    assert "16000 Hz" in served.note
    (tmp_path / "noise.mov").write_bytes(b"not a movie")
    with pytest.raises(ViewerInputError, match="noise.mov"):
        load_audio(tmp_path / "noise.mov")


def test_compare_needs_a_first_animation(tmp_path):
    path = support.write_arkit_json(tmp_path / "b.json", curves_a())
    with pytest.raises(ValueError, match="--compare needs a first animation"):
        ViewerSession.from_paths(None, compare=path)


# --- the command ------------------------------------------------------------------------------

def test_view_command_reports_bad_input(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"names": ["jawOpen"], "fps": 25, "frames": [[0.1, 0.2]]}))
    result = CliRunner().invoke(app, ["view", str(bad), "--no-browser", "--port", "0"])
    assert result.exit_code == 2
    assert "frames[0] has 2 values" in result.output and str(bad) in result.output


def test_view_command_serves_the_files(tmp_path, vendor):
    anim = support.write_arkit_json(tmp_path / "a.json", curves_a())
    command = [sys.executable, "-c", "from emodiffusion.cli import main; main()",
               "view", str(anim), "--port", "0", "--no-browser"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline()
        url = re.search(r"http://127\.0\.0\.1:\d+/", line)
        assert url, (line, proc.stderr.read() if proc.poll() is not None else "")
        with urllib.request.urlopen(url.group(0) + "api/session", timeout=10) as response:
            session = json.loads(response.read())
        assert session["animation"]["name"] == "a.json"
        with urllib.request.urlopen(url.group(0) + "files/animation", timeout=10) as response:
            assert response.read() == anim.read_bytes()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
