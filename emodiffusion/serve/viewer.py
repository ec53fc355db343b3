"""A small local HTTP server for the web viewer page (standard library only).

It serves the page (static/), three.js copied into static/vendor/ at build time (``make web``),
the files given on the command line (checked and converted by ``inputs``), the ARKit names from
``emodiffusion.blendshapes`` (the page never spells them itself) and, when the export package
provides one, a GLB of the built-in head. It binds to the loopback address only and serves
nothing but these: no directory listing, no other file of the machine.

    GET /                 the page
    GET /static/...       its scripts, style and vendored three.js
    GET /api/session      JSON: the blendshape names and regions, and which files and head there are
    GET /files/<role>     the animation ("animation", "compare") or audio ("audio") given
    GET /head.glb         the head: the user's GLB or the built-in one (404 when there is none)
"""

from __future__ import annotations

import json
import logging
import threading
from dataclasses import dataclass, field
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import unquote, urlsplit

from emodiffusion.blendshapes import APPLE_52, BROW_NAMES, MODEL_51, MOUTH_NAMES, UPPER_FACE_NAMES
from emodiffusion.serve import head_source
from emodiffusion.serve.inputs import ServedFile, load_animation, load_audio, load_head

STATIC_DIR = Path(__file__).resolve().parent / "static"
VENDOR_ENTRY = STATIC_DIR / "vendor" / "three" / "build" / "three.module.js"
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765

_CONTENT_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                  ".css": "text/css; charset=utf-8", ".json": "application/json", ".txt": "text/plain",
                  ".png": "image/png", ".svg": "image/svg+xml", ".ico": "image/x-icon"}
_ROLES = ("animation", "compare", "audio")

log = logging.getLogger(__name__)


class ViewerSetupError(RuntimeError):
    """The viewer cannot start: its page or its vendored three.js is missing, or the port is taken."""


@dataclass
class ViewerSession:
    """What one viewer serves: up to two animations and one audio file, all read at start."""

    animation: ServedFile | None = None
    compare: ServedFile | None = None
    audio: ServedFile | None = None
    head: ServedFile | None = None  # the user's head GLB; None: the built-in head
    builtin_head: bool = True   # serve the export package's head when it exists (and no head is given)
    _head_cache: dict = field(default_factory=dict, repr=False)

    @classmethod
    def from_paths(cls, animation=None, *, compare=None, audio=None, head=None, npy_fps: float = 25.0,
                   builtin_head: bool = True) -> "ViewerSession":
        """Read and check every file now, so a bad one fails before the page opens."""
        if compare is not None and animation is None:
            raise ValueError("--compare needs a first animation to compare it with")
        return cls(
            animation=None if animation is None else load_animation(animation, npy_fps=npy_fps),
            compare=None if compare is None else load_animation(compare, npy_fps=npy_fps),
            audio=None if audio is None else load_audio(audio),
            head=None if head is None else load_head(head),
            builtin_head=builtin_head,
        )

    def file(self, role: str) -> ServedFile | None:
        return getattr(self, role) if role in _ROLES else None

    def head_glb(self) -> bytes | None:
        """The user's head or the built-in head as GLB bytes (built once); None when there is none."""
        if self.head is not None:
            return self.head.data
        if not self.builtin_head:
            return None
        if "glb" not in self._head_cache:
            self._head_cache["glb"] = head_source.builtin_head_glb()
        return self._head_cache["glb"]

    def describe(self) -> dict:
        """The JSON the page asks for first (``/api/session``)."""

        def entry(role):
            f = self.file(role)
            if f is None:
                return None
            return {"url": f"/files/{role}", "name": f.name, "kind": f.kind, "note": f.note}

        return {
            "blendshapes": {
                "apple52": list(APPLE_52),
                "model51": list(MODEL_51),
                "upper": list(UPPER_FACE_NAMES),
                "mouth": list(MOUTH_NAMES),
                "brows": list(BROW_NAMES),
            },
            "animation": entry("animation"),
            "compare": entry("compare"),
            "audio": entry("audio"),
            "head": None if self.head_glb() is None else
                    {"url": "/head.glb", "name": None if self.head is None else self.head.name},
        }


class _Handler(BaseHTTPRequestHandler):
    server: "ViewerHTTPServer"
    server_version = "EmoDiffusionViewer/1"

    def do_GET(self):  # noqa: N802 (the standard library's name)
        self._respond(send_body=True)

    def do_HEAD(self):  # noqa: N802
        self._respond(send_body=False)

    def _respond(self, send_body: bool) -> None:
        path = unquote(urlsplit(self.path).path)
        session = self.server.session
        try:
            if path in ("/", "/index.html"):
                self._send(STATIC_DIR / "index.html", send_body)
            elif path.startswith("/static/"):
                self._send_static(path[len("/static/"):], send_body)
            elif path == "/api/session":
                body = json.dumps(session.describe()).encode("utf-8")
                self._send_bytes(body, "application/json", send_body)
            elif path.startswith("/files/"):
                served = session.file(path[len("/files/"):])
                if served is None:
                    self._not_found(f"no file for {path} in this session")
                else:
                    self._send_bytes(served.data, served.content_type, send_body)
            elif path == "/head.glb":
                glb = session.head_glb()
                if glb is None:
                    self._not_found("no built-in head GLB (emodiffusion.export.head / gltf not available)")
                else:
                    self._send_bytes(glb, "model/gltf-binary", send_body)
            elif path == "/favicon.ico":
                self.send_response(HTTPStatus.NO_CONTENT)
                self.end_headers()
            else:
                self._not_found(f"{path} is not served here")
        except (BrokenPipeError, ConnectionResetError):
            pass  # the browser went away mid-reply (a reload): nothing to answer

    def _send_static(self, relative: str, send_body: bool) -> None:
        target = (STATIC_DIR / relative).resolve()
        # Only files inside static/ ("../" or symlinks out of it are refused).
        if not target.is_relative_to(STATIC_DIR) or not target.is_file():
            hint = " (run `make web` to build the vendor folder)" if relative.startswith("vendor/") else ""
            self._not_found(f"/static/{relative} not found{hint}")
            return
        self._send(target, send_body)

    def _send(self, file: Path, send_body: bool) -> None:
        content_type = _CONTENT_TYPES.get(file.suffix.lower(), "application/octet-stream")
        self._send_bytes(file.read_bytes(), content_type, send_body)

    def _send_bytes(self, body: bytes, content_type: str, send_body: bool) -> None:
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        if send_body:
            self.wfile.write(body)

    def _not_found(self, message: str) -> None:
        body = (message + "\n").encode("utf-8")
        self.send_response(HTTPStatus.NOT_FOUND)
        self.send_header("Content-Type", "text/plain; charset=utf-8")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def log_message(self, format, *args):  # noqa: A002 (the standard library's name)
        log.debug("%s - %s", self.address_string(), format % args)


class ViewerHTTPServer(ThreadingHTTPServer):
    daemon_threads = True

    def __init__(self, session: ViewerSession, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT):
        check_static_files()
        self.session = session
        try:
            super().__init__((host, port), _Handler)
        except OSError as exc:
            raise ViewerSetupError(f"cannot listen on {host}:{port} ({exc.strerror or exc}); "
                                   "choose another --port (0 picks a free one)") from None
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://{host}:{port}/"

    def start_background(self) -> "ViewerHTTPServer":
        """Serve from a daemon thread (tests, notebooks); ``close()`` stops it."""
        self._thread = threading.Thread(target=self.serve_forever, name="emodiffusion-viewer", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        if self._thread is not None:
            self.shutdown()
            self._thread.join(timeout=5)
            self._thread = None
        self.server_close()


def check_static_files() -> None:
    """The page and its vendored three.js must be present (the vendor folder is built, not committed)."""
    if not (STATIC_DIR / "index.html").is_file():
        raise ViewerSetupError(f"{STATIC_DIR / 'index.html'} is missing: the package is incomplete")
    if not VENDOR_ENTRY.is_file():
        raise ViewerSetupError(
            f"{VENDOR_ENTRY} is missing: build the vendored three.js with `make web` "
            "(needs npm; it runs `npm ci` in web/ and copies three into emodiffusion/serve/static/vendor/)")
