"""A preview video of the built-in head: a numpy software rasteriser plus H.264/AAC through PyAV.

No GPU, no display, no system package: every frame is rasterised with numpy (all triangles at
once: each triangle's bounding-box pixels become candidates, a depth sort keeps the nearest per
pixel, colours are interpolated per vertex and lit per frame), then encoded with PyAV's libx264
and the speech muxed in as AAC. ``emodiffusion render`` is the command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from emodiffusion import fileio
from emodiffusion.export.head import build_head, vertex_normals

AUDIO_RATE = 48000                    # AAC at the rate every player expects
BACKGROUND = (0.16, 0.17, 0.20)       # linear RGB
LIGHT = (0.35, 0.45, 1.0)             # from the front, a little above and to the left
INSIDE_COLOR = (0.10, 0.02, 0.03)     # the inside of the head, seen through the open mouth


@dataclass(frozen=True)
class View:
    size: int = 512                   # output is size x size pixels (even: H.264 wants it)
    yaw_deg: float = 18.0             # turn the head a little toward its left
    pitch_deg: float = 4.0
    supersample: int = 2              # rasterise at this multiple, then average down
    field_of_view_m: float = 0.27     # metres shown across the picture


def _view_matrix(view: View) -> np.ndarray:
    yaw, pitch = math.radians(view.yaw_deg), math.radians(view.pitch_deg)
    ry = np.array([[math.cos(yaw), 0, math.sin(yaw)], [0, 1, 0], [-math.sin(yaw), 0, math.cos(yaw)]])
    rx = np.array([[1, 0, 0], [0, math.cos(pitch), -math.sin(pitch)], [0, math.sin(pitch), math.cos(pitch)]])
    return rx @ ry


def rasterize(points: np.ndarray, colors: np.ndarray, triangles: np.ndarray, size: int, scale: float,
              background=BACKGROUND, back_color=None) -> np.ndarray:
    """Orthographic z-buffered rendering of coloured triangles (camera on +z looking at -z).

    points [N, 3] in view space (metres, origin at the picture centre); colors [N, 3] linear RGB.
    Back faces are culled, or drawn flat in ``back_color`` when one is given (what shows of the
    inside of a surface through an opening). Returns float32 [size, size, 3].
    """
    sx = (points[:, 0] * scale + size / 2.0).astype(np.float32)
    sy = (size / 2.0 - points[:, 1] * scale).astype(np.float32)
    x, y, z = sx[triangles], sy[triangles], points[:, 2].astype(np.float32)[triangles]   # [T, 3]
    area = (x[:, 1] - x[:, 0]) * (y[:, 2] - y[:, 0]) - (x[:, 2] - x[:, 0]) * (y[:, 1] - y[:, 0])
    facing = area < 0                        # counter-clockwise in the world is clockwise with y down
    keep = facing | (back_color is not None)
    keep &= np.abs(area) > 1e-6
    x0 = np.clip(np.floor(x.min(axis=1)), 0, size - 1).astype(np.int64)
    x1 = np.clip(np.ceil(x.max(axis=1)), 0, size - 1).astype(np.int64)
    y0 = np.clip(np.floor(y.min(axis=1)), 0, size - 1).astype(np.int64)
    y1 = np.clip(np.ceil(y.max(axis=1)), 0, size - 1).astype(np.int64)
    tri = np.flatnonzero(keep & (x1 >= x0) & (y1 >= y0))
    w = (x1 - x0 + 1)[tri]
    counts = w * (y1 - y0 + 1)[tri]
    owner = np.repeat(np.arange(len(tri)), counts)                             # candidate -> triangle
    offset = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    px = x0[tri][owner] + offset % w[owner]
    py = y0[tri][owner] + offset // w[owner]
    t = tri[owner]
    cx, cy = px.astype(np.float32) + 0.5, py.astype(np.float32) + 0.5
    xa, ya = x[t], y[t]
    inv = 1.0 / area[t]
    b1 = ((cx - xa[:, 0]) * (ya[:, 2] - ya[:, 0]) - (xa[:, 2] - xa[:, 0]) * (cy - ya[:, 0])) * inv
    b2 = ((xa[:, 1] - xa[:, 0]) * (cy - ya[:, 0]) - (cx - xa[:, 0]) * (ya[:, 1] - ya[:, 0])) * inv
    b0 = 1.0 - b1 - b2
    inside = np.flatnonzero((b0 >= 0) & (b1 >= 0) & (b2 >= 0))
    t, b0, b1, b2 = t[inside], b0[inside], b1[inside], b2[inside]
    pixel = py[inside] * size + px[inside]
    zt = z[t]
    depth = b0 * zt[:, 0] + b1 * zt[:, 1] + b2 * zt[:, 2]
    zbuffer = np.full(size * size, -np.inf, dtype=np.float32)
    np.maximum.at(zbuffer, pixel, depth)                # the nearest surface has the largest z
    win = np.flatnonzero(depth == zbuffer[pixel])
    t, pixel = t[win], pixel[win]
    corner = colors.astype(np.float32)[triangles[t]]    # [K, 3 vertices, 3 channels]
    shaded = b0[win, None] * corner[:, 0] + b1[win, None] * corner[:, 1] + b2[win, None] * corner[:, 2]
    if back_color is not None:
        shaded[~facing[t]] = back_color
    image = np.empty((size * size, 3), dtype=np.float32)
    image[:] = background
    image[pixel] = shaded
    return image.reshape(size, size, 3)


class RenderError(RuntimeError):
    """A render worker process died (killed, out of memory) before returning its frames."""


def check_view(view: View) -> None:
    if view.size % 2 or view.size < 16:
        raise ValueError(f"view size must be an even number >= 16, got {view.size} (--size)")
    if view.supersample < 1:
        raise ValueError(f"supersample must be >= 1, got {view.supersample} (--supersample)")


class HeadRenderer:
    """Renders the built-in head for one set of 51 weights at a time."""

    def __init__(self, view: View = View()):
        check_view(view)
        self.view = view
        self.head = build_head()
        self.rotation = _view_matrix(view)
        self.indices = self.head.indices.astype(np.int64)
        self.targets = np.stack([self.head.targets[n] for n in self.head.target_names]).astype(np.float64)
        self.light = np.asarray(LIGHT) / np.linalg.norm(LIGHT)

    def frame(self, weights51: np.ndarray) -> np.ndarray:
        """uint8 [size, size, 3] sRGB picture of the head with these weights."""
        pos = self.head.positions + np.tensordot(np.asarray(weights51, dtype=np.float64), self.targets, axes=1)
        pos = pos @ self.rotation.T
        normals = vertex_normals(pos, self.indices)
        lambert = np.clip(normals @ self.light, 0.0, 1.0)
        shade = 0.25 + 0.75 * lambert
        colors = self.head.colors * shade[:, None]
        ss = self.view.supersample
        size = self.view.size * ss
        image = rasterize(pos, colors, self.indices, size, size / self.view.field_of_view_m,
                          back_color=INSIDE_COLOR)
        if ss > 1:
            image = image.reshape(self.view.size, ss, self.view.size, ss, 3).mean(axis=(1, 3))
        return (np.clip(image, 0.0, 1.0) ** (1 / 2.2) * 255 + 0.5).astype(np.uint8)


_WORKER_RENDERER: "HeadRenderer | None" = None


def _init_worker(view: View) -> None:
    global _WORKER_RENDERER
    _WORKER_RENDERER = HeadRenderer(view)


def _render_in_worker(weights: np.ndarray) -> np.ndarray:
    return _WORKER_RENDERER.frame(weights)


def frames(values: np.ndarray, view: View = View(), workers: int = 1):
    """The pictures of ``values`` [T, 51], in order; ``workers`` > 1 rasterises in parallel.

    A worker's exception ends the render with that exception; a worker that dies raises
    RenderError (concurrent.futures notices a dead worker, where multiprocessing.Pool would
    start another and wait for ever)."""
    check_view(view)               # here, not in the workers: a bad view is one message
    if workers <= 1 or len(values) < 2 * workers:
        renderer = HeadRenderer(view)
        for weights in values:
            yield renderer.frame(weights)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_init_worker,
                             initargs=(view,)) as pool:
        try:
            yield from pool.map(_render_in_worker, list(values), chunksize=4)
        except BrokenProcessPool:
            # The pool's own clean-up of a broken pool can fail (a cancelled future given an
            # exception) and leave the surviving workers waiting for ever: end them here.
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.terminate()
            raise RenderError(f"a render worker process died (killed or out of memory?) with {workers} "
                              "workers; try --workers 1") from None


def render_video(values51: np.ndarray, fps: float, path, *, audio=None, overwrite: bool = False,
                 view: View = View(), progress=None, workers: int = 2) -> list[str]:
    """Encode the animation on the built-in head as H.264 MP4, with ``audio`` muxed in as AAC.

    Frames are rasterised by ``workers`` processes (the rasteriser is the slow part) and encoded
    in order by this one."""
    import av
    from fractions import Fraction

    from emodiffusion.audio.loading import load_audio
    from emodiffusion.export.files import validate_animation

    values, _ = validate_animation(values51, fps)
    notes = []
    samples = None
    if audio is not None:
        samples = load_audio(audio, AUDIO_RATE)
        audio_s, anim_s = len(samples) / AUDIO_RATE, len(values) / fps
        if abs(audio_s - anim_s) > 1.0 / fps:
            notes.append(f"audio lasts {audio_s:.2f} s, the animation {anim_s:.2f} s; both are kept whole")
    rate = Fraction(fps).limit_denominator(1001)
    fileio.check_writable(path, overwrite)
    with fileio.atomic_path(path, overwrite=overwrite) as tmp:
        with av.open(str(tmp), "w", format="mp4") as container:
            video = container.add_stream("libx264", rate=rate)
            video.width = video.height = view.size
            video.pix_fmt = "yuv420p"
            video.options = {"crf": "20", "preset": "veryfast"}
            sound = None
            if samples is not None:
                sound = container.add_stream("aac", rate=AUDIO_RATE)
                sound.layout = "mono"
            for k, picture in enumerate(frames(values, view, workers)):
                frame = av.VideoFrame.from_ndarray(picture, format="rgb24")
                frame.pts = k
                frame.time_base = 1 / rate
                for packet in video.encode(frame):
                    container.mux(packet)
                if progress is not None:
                    progress(k + 1, len(values))
            for packet in video.encode():
                container.mux(packet)
            if sound is not None:
                _encode_audio(container, sound, samples)
    return notes


def _encode_audio(container, stream, samples: np.ndarray) -> None:
    import av

    block = 1024                               # AAC frame size
    for start in range(0, len(samples), block):
        chunk = np.ascontiguousarray(samples[start:start + block], dtype=np.float32)[None, :]
        frame = av.AudioFrame.from_ndarray(chunk, format="fltp", layout="mono")
        frame.sample_rate = AUDIO_RATE
        frame.pts = start
        for packet in stream.encode(frame):
            container.mux(packet)
    for packet in stream.encode():
        container.mux(packet)
