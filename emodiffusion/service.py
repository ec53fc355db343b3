"""The HTTP service behind ``emodiffusion serve``: FastAPI + uvicorn, one model for all requests.

    POST /v1/animate   multipart audio -> ARKit JSON, Live Link Face CSV, GLB, npy (or npz, A2F JSON)
    WS   /v1/stream    PCM chunks in, frames out as they are final (emodiffusion.stream)
    GET  /healthz      model and queue state
    GET  /             the web viewer, with upload and microphone recording (static/live.js)

Requests run in a bounded worker pool. ``queue`` bounds the requests admitted at once (running
plus waiting); one more is answered 503 with Retry-After at once, never queued without bound.
Limits answer with the reason: upload size and audio duration 413, a type that is not audio 415,
audio that does not decode 422, past the per-request timeout 504. Uploads are decoded from a
temporary file the service names itself; no request names a path on the server.
"""

from __future__ import annotations

import asyncio
import tempfile
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from fastapi import FastAPI, File, Form, Request, UploadFile   # the live extra; FastAPI reads these annotations
from fastapi.responses import HTMLResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles

from emodiffusion.audio.loading import SAMPLE_RATE, AudioError, read_audio_raw, resample, to_mono
from emodiffusion.blendshapes import MODEL_51

AUDIO_SUFFIXES = {".wav", ".flac", ".ogg", ".oga", ".opus", ".mp3", ".m4a", ".aac", ".webm", ".mp4", ".mov", ".aiff"}
AUDIO_TYPES = ("audio/", "video/", "application/octet-stream", "application/ogg")
OUTPUTS = {  # format -> (media type, suffix); writers come from emodiffusion.export.files.FORMATS
    "arkit-json": ("application/json", ".json"), "livelinkface-csv": ("text/csv", ".csv"),
    "glb": ("model/gltf-binary", ".glb"), "npy": ("application/octet-stream", ".npy"),
    "npz": ("application/octet-stream", ".npz"), "audio2face-json": ("application/json", ".json"),
}
FPS_CHOICES = (25.0, 30.0, 60.0)


@dataclass
class ServiceConfig:
    workers: int = 1                  # requests computed at once (each on one torch thread)
    queue: int = 8                    # requests admitted at once, running + waiting; more -> 503
    max_upload_mb: float = 10.0       # 413 above
    max_duration_s: float = 60.0      # 413 above (POST); a WebSocket stream may last max_stream_s
    max_stream_s: float = 600.0
    max_steps: int = 50
    timeout_s: float = 120.0          # 504 after
    retry_after_s: int = 5
    torch_threads: int = 1


class Admission:
    """Counts admitted requests; refuses past the bound instead of waiting."""

    def __init__(self, limit: int):
        self.limit, self.active, self._lock = int(limit), 0, threading.Lock()

    def try_acquire(self) -> bool:
        with self._lock:
            if self.active >= self.limit:
                return False
            self.active += 1
            return True

    def release(self) -> None:
        with self._lock:
            self.active -= 1


class ServiceError(Exception):
    def __init__(self, status: int, detail: str, headers: dict | None = None):
        super().__init__(detail)
        self.status, self.detail, self.headers = status, detail, headers or {}


def decode_upload(data: bytes, filename: str | None, content_type: str | None, *, max_duration_s: float) -> np.ndarray:
    """Uploaded bytes -> 16 kHz mono float32, or a ServiceError (415, 422, 413) with the reason."""
    name = Path(filename or "upload").name or "upload"
    suffix = Path(name).suffix.lower()
    ctype = (content_type or "").split(";")[0].strip().lower()
    if suffix not in AUDIO_SUFFIXES and not ctype.startswith(AUDIO_TYPES):
        raise ServiceError(415, f"{name}: unsupported media type {ctype or 'none'!r}; send audio "
                                f"({', '.join(sorted(AUDIO_SUFFIXES))})")
    if not data:
        raise ServiceError(422, f"{name}: the upload is empty")
    with tempfile.TemporaryDirectory(prefix="emodiffusion-upload-") as tmp:
        path = Path(tmp) / ("upload" + (suffix if suffix in AUDIO_SUFFIXES else ""))   # our name, not the client's
        path.write_bytes(data)
        try:
            samples, sr = read_audio_raw(path)
        except AudioError as exc:
            raise ServiceError(422, str(exc).replace(str(path), name)) from None
    mono = to_mono(samples)
    if mono.size == 0:
        raise ServiceError(422, f"{name}: the audio has no samples")
    if not np.isfinite(mono).all():
        raise ServiceError(422, f"{name}: the audio has NaN or infinite samples")
    seconds = mono.shape[0] / sr
    if seconds > max_duration_s:
        raise ServiceError(413, f"{name}: {seconds:.1f} s of audio, over this service's limit of {max_duration_s:g} s")
    return resample(mono, sr, SAMPLE_RATE)


def render_output(anim, fmt: str, fps: float | None) -> bytes:
    """The animation in one of OUTPUTS via the project's exporters, through a temporary file."""
    from emodiffusion.export.files import export_animation

    suffix = OUTPUTS[fmt][1]
    with tempfile.TemporaryDirectory(prefix="emodiffusion-out-") as tmp:
        path = Path(tmp) / f"animation{suffix}"
        export_animation(anim.values, anim.fps, path, fmt, out_fps=fps)
        return path.read_bytes()


def create_app(pipeline=None, config: ServiceConfig | None = None, *, checkpoint: Path | None = None):
    """The FastAPI app; ``pipeline`` (an EmoDiffusionPipeline) is loaded from ``checkpoint`` if None."""
    import torch

    from emodiffusion.export.files import ExportError
    from emodiffusion.serve.viewer import STATIC_DIR, ViewerSession

    cfg = config or ServiceConfig()
    if pipeline is None:
        from emodiffusion.pipeline import DEFAULT_CHECKPOINT
        from emodiffusion.pipeline import EmoDiffusionPipeline

        pipeline = EmoDiffusionPipeline.from_pretrained(checkpoint or DEFAULT_CHECKPOINT)
    torch.set_num_threads(cfg.torch_threads)
    pool = ThreadPoolExecutor(max_workers=cfg.workers, thread_name_prefix="emodiffusion-worker")
    admission = Admission(cfg.queue)
    viewer = ViewerSession()
    app = FastAPI(title="EmoDiffusion", version="1", summary="Speech to ARKit blendshapes, offline and streamed.")
    app.state.admission, app.state.pool, app.state.pipeline, app.state.config = admission, pool, pipeline, cfg
    app.router.on_shutdown.append(lambda: pool.shutdown(wait=False, cancel_futures=True))

    @app.exception_handler(ServiceError)
    async def _service_error(request, exc: ServiceError):
        return JSONResponse({"detail": exc.detail}, status_code=exc.status, headers=exc.headers)

    def busy() -> ServiceError:
        return ServiceError(503, f"the service is busy ({admission.limit} requests admitted); retry later",
                            {"Retry-After": str(cfg.retry_after_s)})

    async def run(job, *, admitted: bool = False):
        """``job`` on the pool within the timeout; the slot frees when the job really ends."""
        if not admitted and not admission.try_acquire():
            raise busy()
        try:
            fut = pool.submit(job)
        except BaseException:
            if not admitted:
                admission.release()
            raise
        if not admitted:
            fut.add_done_callback(lambda _: admission.release())
        try:
            return await asyncio.wait_for(asyncio.wrap_future(fut), cfg.timeout_s)
        except asyncio.TimeoutError:
            raise ServiceError(504, f"the request took longer than this service's limit of {cfg.timeout_s:g} s") from None

    @app.middleware("http")
    async def _upload_cap(request: Request, call_next):
        if request.url.path == "/v1/animate" and request.method == "POST":
            length = request.headers.get("content-length")
            if length is None:
                return JSONResponse({"detail": "send the upload with a Content-Length"}, status_code=411)
            if not length.isdigit() or int(length) > cfg.max_upload_mb * 1e6 + 65536:
                return JSONResponse({"detail": f"the upload is {length} bytes, over this service's limit of "
                                               f"{cfg.max_upload_mb:g} MB"}, status_code=413)
        return await call_next(request)

    @app.get("/healthz")
    def healthz():
        return {"status": "ok", "model": "emodiffusion", "fps": 25.0, "channels": list(MODEL_51),
                "admitted": admission.active, "queue": admission.limit, "workers": cfg.workers}

    @app.post("/v1/animate", responses={200: {"content": {t: {} for t, _ in OUTPUTS.values()}}})
    async def animate(audio: UploadFile = File(..., description="speech: WAV, FLAC, MP3, OGG/Opus, WebM, M4A"),
                      format: str = Form("arkit-json", description=f"one of {', '.join(OUTPUTS)}"),
                      fps: float | None = Form(None, description="25, 30 or 60 (default 25; Live Link Face CSV 60)"),
                      seed: int = Form(0, ge=0, le=2**31 - 1),
                      steps: int | None = Form(None, ge=1, description="DDIM steps (default: the checkpoint's)"),
                      emotion: str | None = Form(None), intensity: float | None = Form(None, ge=0.0, le=1.0)):
        if format not in OUTPUTS:
            raise ServiceError(422, f"format {format!r} is not one of {', '.join(OUTPUTS)}")
        if fps is not None and fps not in FPS_CHOICES:
            raise ServiceError(422, f"fps must be 25, 30 or 60, got {fps:g}")
        if steps is not None and steps > cfg.max_steps:
            raise ServiceError(422, f"steps {steps} is over this service's limit of {cfg.max_steps}")
        data = await audio.read(int(cfg.max_upload_mb * 1e6) + 1)
        if len(data) > cfg.max_upload_mb * 1e6:
            raise ServiceError(413, f"the upload is over this service's limit of {cfg.max_upload_mb:g} MB")

        def job():
            samples = decode_upload(data, audio.filename, audio.content_type, max_duration_s=cfg.max_duration_s)
            try:
                anim = pipeline(samples, SAMPLE_RATE, steps=steps, seed=seed, emotion=emotion, intensity=intensity)
                return anim, render_output(anim, format, fps)
            except (ValueError, ExportError) as exc:   # an unknown emotion, a CSV at 25 fps...
                raise ServiceError(422, str(exc)) from None

        anim, body = await run(job)
        media, suffix = OUTPUTS[format]
        return Response(body, media_type=media, headers={
            "Content-Disposition": f'attachment; filename="animation{suffix}"',
            "X-EmoDiffusion-Frames": str(anim.frames), "X-EmoDiffusion-Clamped": str(anim.clamped)})

    from emodiffusion.service_stream import add_stream_route

    add_stream_route(app, pipeline, admission, run, cfg, busy_detail=lambda: busy().detail)

    @app.get("/", response_class=HTMLResponse)
    def page():
        html = (STATIC_DIR / "index.html").read_text(encoding="utf-8")
        live = ('<div class="live"><label>Speech to animate <input type="file" id="live-file" '
                'accept="audio/*,.wav,.mp3,.ogg,.flac,.m4a,.webm"></label> <button id="live-record" type="button">'
                'Record</button> <span id="live-status">Upload speech or record from the microphone.</span></div>')
        html = html.replace("<title>EmoDiffusion viewer</title>", "<title>EmoDiffusion</title>")
        html = html.replace('<div class="files">', live + '\n    <div class="files">', 1)
        html = html.replace('<script type="module" src="/static/viewer.js"></script>',
                            '<script type="module" src="/static/viewer.js"></script>\n'
                            '  <script type="module" src="/static/live.js"></script>', 1)
        return html

    @app.get("/api/session")
    def session():
        return viewer.describe()

    @app.get("/head.glb")
    def head():
        glb = viewer.head_glb()
        if glb is None:
            raise ServiceError(404, "no built-in head GLB")
        return Response(glb, media_type="model/gltf-binary")

    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    return app
