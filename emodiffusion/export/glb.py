"""glTF 2.0 binary containers: ``GlbBuilder`` (accessors, sparse targets, weight animations ->
GLB bytes) and ``read_glb``. Written with numpy + struct + json; used by the built-in head's
writer (``gltf``) and by retargeting onto a user's model (``gltf_retarget``).
"""

from __future__ import annotations

import json
import struct

import numpy as np

GLB_MAGIC = 0x46546C67          # "glTF"
CHUNK_JSON = 0x4E4F534A         # "JSON"
CHUNK_BIN = 0x004E4942          # "BIN\0"
FLOAT, UNSIGNED_SHORT, UNSIGNED_INT = 5126, 5123, 5125
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
GENERATOR = "emodiffusion"


class GltfError(ValueError):
    pass


class GlbBuilder:
    """A glTF JSON document plus its single binary buffer, grown by appending."""

    def __init__(self, doc: dict | None = None, binary: bytes = b""):
        self.doc = doc if doc is not None else {"asset": {"version": "2.0", "generator": GENERATOR}}
        self.bin = bytearray(binary)

    def _list(self, key: str) -> list:
        return self.doc.setdefault(key, [])

    def add_view(self, data: bytes, target: int | None = None) -> int:
        while len(self.bin) % 4:          # every view starts 4-byte aligned
            self.bin.append(0)
        view = {"buffer": 0, "byteOffset": len(self.bin), "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        self.bin += data
        views = self._list("bufferViews")
        views.append(view)
        return len(views) - 1

    def add_accessor(self, array: np.ndarray, type_: str, *, target: int | None = None, min_max: bool = False) -> int:
        array = np.ascontiguousarray(array)
        component = {np.dtype(np.float32): FLOAT, np.dtype(np.uint16): UNSIGNED_SHORT,
                     np.dtype(np.uint32): UNSIGNED_INT}[array.dtype]
        width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[type_]
        rows = array.reshape(-1, width)
        acc = {"bufferView": self.add_view(array.tobytes(), target), "componentType": component,
               "count": len(rows), "type": type_}
        if min_max:
            acc["min"], acc["max"] = _min_max(rows)
        accessors = self._list("accessors")
        accessors.append(acc)
        return len(accessors) - 1

    def add_sparse_vec3(self, deltas: np.ndarray) -> int:
        """A VEC3 float accessor stored sparsely: only rows that are not all zero (morph targets)."""
        deltas = np.ascontiguousarray(deltas, dtype=np.float32)
        rows = np.flatnonzero(np.any(deltas != 0, axis=1)).astype(np.uint32)
        acc = {"componentType": FLOAT, "count": len(deltas), "type": "VEC3"}
        acc["min"], acc["max"] = _min_max(deltas)
        if len(rows):
            acc["sparse"] = {
                "count": int(len(rows)),
                "indices": {"bufferView": self.add_view(rows.tobytes()), "componentType": UNSIGNED_INT},
                "values": {"bufferView": self.add_view(deltas[rows].tobytes())},
            }
        accessors = self._list("accessors")
        accessors.append(acc)
        return len(accessors) - 1

    def add_weights_animation(self, name: str, fps: float, tracks: list[tuple[list[int], np.ndarray]]) -> int:
        """One animation; each track is (node indices, weights [T, K]) for the nodes of one mesh."""
        frames = len(tracks[0][1])
        times = (np.arange(frames, dtype=np.float64) / fps).astype(np.float32)
        if frames > 1 and not np.all(np.diff(times) > 0):
            raise GltfError(f"{frames} frames at {fps:g} fps give times that float32 cannot keep increasing")
        time_acc = self.add_accessor(times, "SCALAR", min_max=True)
        samplers, channels = [], []
        for nodes, weights in tracks:
            out_acc = self.add_accessor(np.asarray(weights, dtype=np.float32).reshape(-1), "SCALAR")
            samplers.append({"input": time_acc, "output": out_acc, "interpolation": "LINEAR"})
            for node in nodes:
                channels.append({"sampler": len(samplers) - 1, "target": {"node": node, "path": "weights"}})
        animations = self._list("animations")
        animations.append({"name": name, "samplers": samplers, "channels": channels})
        return len(animations) - 1

    def to_glb(self) -> bytes:
        buffers = self._list("buffers")
        if buffers:
            buffers[0] = {k: v for k, v in buffers[0].items() if k != "uri"}
            buffers[0]["byteLength"] = len(self.bin)
        else:
            buffers.append({"byteLength": len(self.bin)})
        json_bytes = json.dumps(self.doc, separators=(",", ":"), ensure_ascii=False).encode("utf-8")
        json_bytes += b" " * (-len(json_bytes) % 4)
        binary = bytes(self.bin) + b"\0" * (-len(self.bin) % 4)
        total = 12 + 8 + len(json_bytes) + (8 + len(binary) if binary else 0)
        out = [struct.pack("<III", GLB_MAGIC, 2, total), struct.pack("<II", len(json_bytes), CHUNK_JSON), json_bytes]
        if binary:
            out += [struct.pack("<II", len(binary), CHUNK_BIN), binary]
        return b"".join(out)


def _min_max(rows: np.ndarray) -> tuple[list, list]:
    rows = np.asarray(rows).reshape(len(rows), -1)
    cast = float if rows.dtype.kind == "f" else int
    return [cast(v) for v in rows.min(axis=0)], [cast(v) for v in rows.max(axis=0)]


def read_glb(data: bytes, where: str = "GLB") -> tuple[dict, bytes]:
    """Split a .glb into its JSON document and its BIN chunk (b"" if none)."""
    if len(data) < 20:
        raise GltfError(f"{where}: too short for a GLB file")
    magic, version, length = struct.unpack_from("<III", data, 0)
    if magic != GLB_MAGIC:
        raise GltfError(f"{where}: not a GLB file (bad magic)")
    if version != 2:
        raise GltfError(f"{where}: GLB version {version}; only glTF 2.0 is supported")
    if length > len(data):
        raise GltfError(f"{where}: header says {length} bytes but the file has {len(data)}")
    offset, doc, binary = 12, None, b""
    while offset + 8 <= length:
        chunk_len, chunk_type = struct.unpack_from("<II", data, offset)
        chunk = data[offset + 8: offset + 8 + chunk_len]
        if len(chunk) != chunk_len:
            raise GltfError(f"{where}: truncated chunk at byte {offset}")
        if chunk_type == CHUNK_JSON and doc is None:
            doc = json.loads(chunk.decode("utf-8"))
        elif chunk_type == CHUNK_BIN and not binary:
            binary = bytes(chunk)
        offset += 8 + chunk_len
    if doc is None:
        raise GltfError(f"{where}: no JSON chunk")
    return doc, binary
