"""emodiffusion serve: the real app over HTTP and WebSocket (TestClient, and uvicorn on a loopback socket)."""

from __future__ import annotations

import asyncio
import io
import json
import socket
import threading
import time

import numpy as np
import pytest

pytest.importorskip("fastapi")
import httpx  # noqa: E402
from fastapi.testclient import TestClient  # noqa: E402

from emodiffusion.pipeline import DEFAULT_CHECKPOINT  # noqa: E402
from emodiffusion.export.files import resample_linear  # noqa: E402
from emodiffusion.pipeline import EmoDiffusionPipeline  # noqa: E402
from emodiffusion.service import ServiceConfig, create_app  # noqa: E402
from emodiffusion.stream import stream_frames  # noqa: E402
from tests.test_stream import speechlike  # noqa: E402

STEPS = 2


@pytest.fixture(scope="module")
def pipe():
    return EmoDiffusionPipeline.from_pretrained(DEFAULT_CHECKPOINT)


def wav_bytes(seconds: float = 1.0, seed: int = 0, rate: int = 16000) -> bytes:
    import soundfile as sf

    buf = io.BytesIO()
    x = speechlike(seconds, seed)
    if rate != 16000:
        x = np.interp(np.arange(int(seconds * rate)) / rate, np.arange(len(x)) / 16000, x).astype(np.float32)
    sf.write(buf, x, rate, format="WAV", subtype="PCM_16")
    return buf.getvalue()


@pytest.fixture(scope="module")
def client(pipe):
    with TestClient(create_app(pipe, ServiceConfig(workers=1, queue=4, max_upload_mb=1.0, max_duration_s=5.0))) as c:
        yield c


def post(client, data: bytes, name="speech.wav", ctype="audio/wav", **fields):
    form = {"steps": str(STEPS), **{k: str(v) for k, v in fields.items()}}
    return client.post("/v1/animate", files={"audio": (name, data, ctype)}, data=form)


def test_every_output_format(client, pipe):
    import soundfile as sf

    audio = wav_bytes(1.2, seed=1)
    want = pipe(sf.read(io.BytesIO(audio), dtype="float32")[0], 16000, steps=STEPS, seed=3).values
    r = post(client, audio, format="npy", seed=3)
    assert r.status_code == 200 and r.headers["content-type"] == "application/octet-stream"
    np.testing.assert_array_equal(np.load(io.BytesIO(r.content)), want)
    assert r.headers["x-emodiffusion-frames"] == str(len(want))
    r = post(client, audio, format="arkit-json", seed=3)
    doc = r.json()
    assert r.status_code == 200 and doc["fps"] == 25.0 and len(doc["names"]) == 51
    np.testing.assert_allclose(np.array(doc["frames"]), want, atol=1e-6)
    r = post(client, audio, format="livelinkface-csv", seed=3)
    lines = r.text.strip().splitlines()
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    at60 = len(resample_linear(want, 25.0, 60.0))   # the exporters' own resampling
    assert lines[0].startswith("Timecode,BlendshapeCount,EyeBlinkLeft") and len(lines) - 1 == at60
    r = post(client, audio, format="glb", fps=30)
    assert r.status_code == 200 and r.content[:4] == b"glTF" and r.headers["content-type"] == "model/gltf-binary"
    r = post(client, audio, format="npz")
    with np.load(io.BytesIO(r.content)) as z:
        assert z["values"].shape == want.shape
    r = post(client, audio, format="audio2face-json", fps=60)
    assert r.status_code == 200 and r.json()["exportFps"] == 60 and r.json()["numFrames"] == at60


def test_emotion_and_resampled_input(client):
    r = post(client, wav_bytes(1.0, rate=44100), format="npy", emotion="happy", intensity=0.7)
    assert r.status_code == 200 and np.load(io.BytesIO(r.content)).shape == (25, 51)


@pytest.mark.parametrize("kwargs, status, message", [
    (dict(data=b"x" * 1_100_000), 413, "limit of 1 MB"),
    (dict(data=None, seconds=6.0), 413, "limit of 5 s"),
    (dict(data=b"hello", name="notes.txt", ctype="text/plain"), 415, "unsupported media type"),
    (dict(data=b"RIFF\x00\x00garbage" * 50), 422, "speech.wav: cannot read audio"),
    (dict(data=b""), 422, "empty"),
    (dict(format="fbx"), 422, "format 'fbx' is not one of"),
    (dict(fps=24), 422, "fps must be 25, 30 or 60"),
    (dict(steps=51), 422, "limit of 50"),
    (dict(emotion="bored"), 422, "bored"),
    (dict(intensity=0.5), 422, "--intensity needs --emotion"),
])
def test_errors_say_why(client, kwargs, status, message):
    data = kwargs.pop("data", None)
    seconds = kwargs.pop("seconds", 0.5)
    data = wav_bytes(seconds) if data is None else data
    r = post(client, data, kwargs.pop("name", "speech.wav"), kwargs.pop("ctype", "audio/wav"), **kwargs)
    assert r.status_code == status and message in r.text, (r.status_code, r.text)


def test_no_request_names_a_server_path(client):
    r = post(client, wav_bytes(0.5), name="../../../../tmp/evil.wav", format="npy")
    assert r.status_code == 200
    r = post(client, b"not audio", name="/etc/passwd.wav")
    assert r.status_code == 422 and "/etc" not in r.text and "emodiffusion-upload" not in r.text
    for path in ("/static/../service.py", "/static/%2e%2e/viewer.py", "/files/animation", "/etc/passwd"):
        assert client.get(path).status_code == 404, path


def test_timeout_answers_504(pipe):
    with TestClient(create_app(pipe, ServiceConfig(timeout_s=1e-4))) as c:
        r = post(c, wav_bytes(1.0))
        assert r.status_code == 504 and "limit of 0.0001 s" in r.text
        time.sleep(1.0)   # the computation still finishes and frees its slot
        assert c.get("/healthz").json()["admitted"] == 0


def test_healthz_page_and_schema(client):
    h = client.get("/healthz").json()
    assert h["status"] == "ok" and h["queue"] == 4 and len(h["channels"]) == 51
    page = client.get("/")
    assert page.status_code == 200 and "/static/live.js" in page.text and 'id="live-record"' in page.text
    assert "viewer.js" in page.text and client.get("/static/live.js").status_code == 200
    assert "apple52" in client.get("/api/session").json()["blendshapes"]
    paths = client.get("/openapi.json").json()["paths"]
    assert "/v1/animate" in paths and "/healthz" in paths


# --- WebSocket -----------------------------------------------------------------------------

def ws_frames(client, pcm: np.ndarray, chunk: int, query="seed=3&steps=2") -> tuple[np.ndarray, dict]:
    with client.websocket_connect(f"/v1/stream?{query}") as ws:
        start = ws.receive_json()
        assert start["type"] == "start" and start["fps"] == 25.0 and len(start["names"]) == 51
        raw = pcm.astype("<i2").tobytes()
        for i in range(0, len(raw), chunk * 2):
            ws.send_bytes(raw[i:i + chunk * 2])
        ws.send_text("end")
        rows, msg = [], ws.receive_json()
        while msg["type"] == "frames":
            assert msg["start"] == len(rows)
            rows += msg["values"]
            msg = ws.receive_json()
    return np.array(rows, np.float32), msg


def test_websocket_equals_emodiffusion_stream(client, pipe):
    pcm = (speechlike(2.0, 2) * 32767).astype(np.int16)
    want = stream_frames(pipe, pcm.astype(np.float32) / 32768.0, 160, steps=STEPS, seed=3)
    for chunk in (160, 7919):
        got, end = ws_frames(client, pcm, chunk)
        assert end == {"type": "end", "frames": len(want), "clamped": end["clamped"]}
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("query, detail", [("encoding=u8", "encoding 'u8'"), ("steps=0", "steps must be in"),
                                           ("lookahead_ms=40", "too short"), ("emotion=bored", "bored")])
def test_websocket_errors(client, query, detail):
    with client.websocket_connect(f"/v1/stream?{query}") as ws:
        msg = ws.receive_json()
        assert msg["type"] == "error" and msg["status"] == 422 and detail in msg["detail"]


def test_websocket_text_other_than_end(client):
    with client.websocket_connect("/v1/stream") as ws:
        ws.receive_json()
        ws.send_text("hello")
        assert ws.receive_json()["status"] == 422


# --- a real socket: concurrency and the queue bound ------------------------------------------

class Server:
    def __init__(self, app):
        import uvicorn

        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}"
        self.server = uvicorn.Server(uvicorn.Config(app, log_level="warning"))
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [self.sock]}, daemon=True)

    def __enter__(self):
        self.thread.start()
        end = time.monotonic() + 20
        while not self.server.started and time.monotonic() < end:
            time.sleep(0.05)
        return self

    def __exit__(self, *exc):
        self.server.should_exit = True
        self.thread.join(20)
        self.sock.close()


async def burst(url: str, n: int, audio: bytes) -> list[httpx.Response]:
    async with httpx.AsyncClient(base_url=url, timeout=120) as c:
        return await asyncio.gather(*[c.post("/v1/animate", files={"audio": ("s.wav", audio, "audio/wav")},
                                             data={"steps": "1", "format": "npy", "seed": "1"}) for _ in range(n)])


def test_twenty_concurrent_requests_all_answered(pipe):
    audio = wav_bytes(0.5)
    import soundfile as sf

    want = pipe(sf.read(io.BytesIO(audio), dtype="float32")[0], 16000, steps=1, seed=1).values
    with Server(create_app(pipe, ServiceConfig(workers=2, queue=20))) as s:
        rs = asyncio.run(burst(s.url, 20, audio))
    assert [r.status_code for r in rs] == [200] * 20
    for r in rs:
        np.testing.assert_array_equal(np.load(io.BytesIO(r.content)), want)


def test_full_queue_answers_503_with_retry_after(pipe):
    with Server(create_app(pipe, ServiceConfig(workers=1, queue=3, retry_after_s=7))) as s:
        rs = asyncio.run(burst(s.url, 20, wav_bytes(1.0)))
        codes = [r.status_code for r in rs]
        assert set(codes) <= {200, 503} and codes.count(200) >= 3 and codes.count(503) >= 1, codes
        assert all(r.headers["retry-after"] == "7" and "busy" in r.json()["detail"] for r in rs if r.status_code == 503)
        assert httpx.get(s.url + "/healthz").json()["admitted"] == 0


def test_fuzzed_form_never_500(client):
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    tiny = wav_bytes(0.2)
    text = st.text(max_size=12)
    header_text = st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=12)   # what a client can send
    field = lambda s: st.one_of(st.none(), s)

    @settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
    @given(audio=st.one_of(st.just(tiny), st.binary(max_size=200)), name=field(header_text), ctype=field(header_text),
           fmt=field(st.one_of(text, st.sampled_from(["npy", "glb", "livelinkface-csv", "arkit-json"]))),
           fps=field(st.one_of(text, st.sampled_from(["25", "30", "60", "nan", "-1"]))),
           seed=field(st.one_of(text, st.integers(-2**40, 2**40).map(str))),
           steps=field(st.integers(-3, 2).map(str)), emotion=field(st.one_of(text, st.sampled_from(["happy", "sad"]))),
           intensity=field(st.one_of(text, st.floats(allow_nan=True).map(str))))
    def check(audio, name, ctype, fmt, fps, seed, steps, emotion, intensity):
        data = {k: v for k, v in dict(format=fmt, fps=fps, seed=seed, steps=steps or "1", emotion=emotion,
                                      intensity=intensity).items() if v is not None}
        r = client.post("/v1/animate", files={"audio": (name or "a.wav", audio, ctype or "audio/wav")}, data=data)
        assert r.status_code in (200, 413, 415, 422), (r.status_code, r.text)
        if r.status_code != 200:
            assert "detail" in r.json()

    check()


@pytest.mark.parametrize("args, message", [(["--queue", "0"], "must be >= 1"),
                                           (["--workers", "3", "--queue", "2"], "at least --workers"),
                                           (["--port", "70000"], "1..65535")])
def test_serve_options_are_checked_before_starting(args, message):
    from typer.testing import CliRunner

    from emodiffusion.cli import app

    res = CliRunner().invoke(app, ["serve", *args])
    assert res.exit_code == 2 and message in res.output, res.output
