"""The built-in head for the page, as GLB bytes, from the export package when it is there.

``emodiffusion.export.gltf.head_glb`` writes the built-in head (emodiffusion/export/head.py) with
its 51 ARKit morph targets. The viewer drives the morph influences itself, so the head is written
with one neutral frame. Without the export package (or if building the head fails) the page draws
its own simple face instead; the reason is logged.
"""

from __future__ import annotations

import logging

import numpy as np

from emodiffusion.blendshapes import NUM_CHANNELS

log = logging.getLogger(__name__)


def builtin_head_glb() -> bytes | None:
    try:
        from emodiffusion.export.gltf import head_glb
    except ImportError as exc:
        log.info("no built-in head GLB (%s); the page draws a simple face", exc)
        return None
    try:
        return head_glb(np.zeros((1, NUM_CHANNELS), dtype=np.float32), 25.0)
    except Exception as exc:  # a broken head must not take the viewer down: the page has a fallback
        log.warning("building the built-in head failed (%s: %s); the page draws a simple face",
                    type(exc).__name__, exc)
        return None
