"""glTF 2.0 binary (.glb) with the animation as morph-target weights.

Written with numpy + struct + json. The animation is one sampler per animated mesh:
input = frame times in seconds (float, strictly increasing, min/max set), output = the weights
frame after frame (``frames x targets`` floats), LINEAR; its channel drives the node's
``weights``. Target names are in ``mesh.extras.targetNames``, which three.js, Babylon.js and
Blender read.

``write_glb`` puts the animation on the built-in head (``head.py``), or onto the user's own
glTF/GLB (``gltf_retarget.py``) when ``head`` names one.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from emodiffusion import fileio
from emodiffusion.blendshapes import MODEL_51
from emodiffusion.export.glb import (  # noqa: F401 (re-exported: the GLB primitives' old home)
    ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GlbBuilder, GltfError, read_glb,
)
from emodiffusion.export.gltf_retarget import retarget_onto
from emodiffusion.export.head import build_head

def head_glb(values51: np.ndarray, fps: float) -> bytes:
    """The built-in head with the animation, as GLB bytes."""
    head = build_head()
    b = GlbBuilder()
    indices = head.indices.astype(np.uint16 if len(head.positions) < 65535 else np.uint32)
    primitive = {
        "attributes": {
            "POSITION": b.add_accessor(head.positions, "VEC3", target=ARRAY_BUFFER, min_max=True),
            "NORMAL": b.add_accessor(head.normals, "VEC3", target=ARRAY_BUFFER),
            "COLOR_0": b.add_accessor(head.colors, "VEC3", target=ARRAY_BUFFER),
        },
        "indices": b.add_accessor(indices.reshape(-1), "SCALAR", target=ELEMENT_ARRAY_BUFFER),
        "material": 0,
        "mode": 4,
        "targets": [{"POSITION": b.add_sparse_vec3(head.targets[name])} for name in MODEL_51],
    }
    b.doc.update({
        "scene": 0,
        "scenes": [{"name": "EmoDiffusion", "nodes": [0]}],
        "nodes": [{"name": "EmoDiffusionHead", "mesh": 0}],
        "meshes": [{"name": "EmoDiffusionHead", "primitives": [primitive], "weights": [0.0] * len(MODEL_51),
                    "extras": {"targetNames": list(MODEL_51)}}],
        "materials": [{"name": "head", "doubleSided": True,
                       "pbrMetallicRoughness": {"baseColorFactor": [1, 1, 1, 1], "metallicFactor": 0.0,
                                                "roughnessFactor": 0.7}}],
    })
    b.add_weights_animation("emodiffusion", fps, [([0], values51)])
    return b.to_glb()


def write_glb(path, values, fps, *, rotations=None, overwrite=False, head=None) -> list[str]:
    """Write the GLB (called by ``files.export_animation`` with validated values)."""
    notes = []
    if head is None:
        data = head_glb(values, fps)
    else:
        data, report = retarget_onto(Path(head), values, fps)
        notes += report.notes()
    if rotations is not None:
        notes.append("head/eye rotations not stored in the GLB (morph-target weights only)")
    fileio.write_bytes(path, data, overwrite=overwrite)
    return notes
