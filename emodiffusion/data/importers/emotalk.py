"""EmoTalk / 3D-ETF blendshapes: a ``.npy`` array T x 52, the 52 ARKit names sorted
alphabetically, at 30 fps, from 16 kHz audio (T = ceil(samples / 16000 * 30)).

The file has no header, so its column order is an assumption: ``alphabetical52`` unless the
user names another order of ``blendshapes.ORDERS`` (``--order``). Never unpickled.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from emodiffusion.blendshapes import ORDERS, order
from emodiffusion.data.importers.common import (
    Capture, CaptureImportError, ImportOptions, check_value_range, raise_or_skip_bad_rows,
)

NOMINAL_FPS = 30.0
DEFAULT_ORDER = "alphabetical52"
SUFFIX = ".npy"


def _load(path: Path) -> np.ndarray:
    if zipfile.is_zipfile(path):
        raise CaptureImportError(f"{path}: an .npz archive; expected a single .npy array T x 52")
    try:
        arr = np.load(path, allow_pickle=False)
    except ValueError as exc:
        if "allow_pickle" in str(exc):
            raise CaptureImportError(f"{path}: holds Python objects, which would need unpickling (refused); "
                                     "expected a float array T x 52") from None
        raise CaptureImportError(f"{path}: not a readable .npy array ({exc})") from None
    except OSError as exc:
        raise CaptureImportError(f"{path}: cannot read ({exc})") from None
    return arr


def read_emotalk_npy(path: str | Path, fps: float | None = None, order_name: str | None = None,
                     skip_bad_rows: bool = False) -> Capture:
    """Read an EmoTalk-style .npy; row i sits at i / fps (30 by default)."""
    path = Path(path)
    order_name = order_name or DEFAULT_ORDER
    if order_name not in ORDERS:
        raise CaptureImportError(f"--order {order_name!r} is not a known order; known: {', '.join(ORDERS)}")
    names = order(order_name)
    arr = _load(path)
    if arr.ndim != 2 or arr.shape[0] == 0:
        raise CaptureImportError(f"{path}: array of shape {arr.shape}; expected frames x {len(names)}")
    if arr.dtype.kind not in "fiu":
        raise CaptureImportError(f"{path}: array of dtype {arr.dtype}; expected floats")
    if arr.shape[1] != len(names):
        raise CaptureImportError(f"{path}: {arr.shape[1]} columns, but order {order_name} has {len(names)} "
                                 "names; pass --order with the file's order")
    values = arr.astype(np.float64)
    finite = np.isfinite(values)
    bad = []
    for i in np.flatnonzero(~finite.all(axis=1)):
        j = int(np.flatnonzero(~finite[i])[0])
        bad.append((f"row {i}", f"{names[j]} is {values[i, j]}, expected a finite number"))
    dropped = raise_or_skip_bad_rows(path, bad, skip_bad_rows)
    kept = np.flatnonzero(finite.all(axis=1))
    if kept.size == 0:
        raise CaptureImportError(f"{path}: no usable rows ({len(bad)} bad)")
    values = values[kept].astype(np.float32)
    check_value_range(path, values, names, lambda i: f"row {kept[i]}")
    rate = float(fps or NOMINAL_FPS)
    t = kept / rate
    return Capture(path=path, format="emotalk", fps=rate, times=t - t[0], names=names, values=values,
                   start=float(t[0]), bad_rows=dropped)


def read_capture(path: Path, opts: ImportOptions) -> Capture:
    return read_emotalk_npy(path, opts.fps, opts.order, opts.skip_bad_rows)
