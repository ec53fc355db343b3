"""Put the animation onto the user's own glTF / GLB head, matching morph targets by name.

Target names come from ``mesh.extras.targetNames`` (or a primitive's ``extras.targetNames``);
each that is an ARKit name in any casing (``jawOpen``, ``JawOpen``, ``JAWOPEN``) is driven by
that channel, through ``blendshapes.canonical``. The report lists the names that did not match,
both ways: targets of the file that no channel drives, and channels with no target in the file.

The result is always a self-contained GLB: external buffers and images of a .gltf are embedded.
Existing animations are kept; ours is added as "emodiffusion".
"""

from __future__ import annotations

import base64
import json
import urllib.parse
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from emodiffusion.blendshapes import MODEL_51, canonical, is_blendshape
from emodiffusion.export.glb import GlbBuilder, GltfError, read_glb

IMAGE_TYPES = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".webp": "image/webp",
               ".ktx2": "image/ktx2"}


@dataclass
class RetargetReport:
    matched: dict[str, dict[str, str]] = field(default_factory=dict)   # mesh -> {target name: channel}
    unmatched_targets: dict[str, list[str]] = field(default_factory=dict)  # mesh -> names no channel drives
    missing_channels: list[str] = field(default_factory=list)          # channels with no target anywhere
    skipped_meshes: list[str] = field(default_factory=list)            # meshes with targets but no names / nodes

    def notes(self) -> list[str]:
        out = []
        for mesh, names in self.matched.items():
            out.append(f"mesh {mesh!r}: {len(names)} morph target(s) driven by ARKit channels")
        for mesh, names in self.unmatched_targets.items():
            if names:
                out.append(f"mesh {mesh!r}: target(s) with no matching channel (weight 0): {', '.join(names)}")
        if self.missing_channels:
            out.append(f"channel(s) with no morph target in the head: {', '.join(self.missing_channels)}")
        out += self.skipped_meshes
        return out


def _read_uri(uri: str, base: Path, where: str) -> tuple[bytes, str | None]:
    """Bytes of a data: URI or of a file relative to ``base``; also the data URI's MIME type."""
    if uri.startswith("data:"):
        header, _, payload = uri.partition(",")
        if not header.endswith(";base64"):
            raise GltfError(f"{where}: only base64 data URIs are supported")
        return base64.b64decode(payload), header[5:].split(";")[0] or None
    target = base / urllib.parse.unquote(uri)
    if not target.is_file():
        raise GltfError(f"{where}: external file {uri!r} not found beside the glTF ({target})")
    return target.read_bytes(), None


def load_as_single_buffer(path: Path) -> GlbBuilder:
    """Read a .glb or .gltf into one document with one binary buffer (everything embedded)."""
    data = path.read_bytes()
    if path.suffix.lower() == ".glb" or data[:4] == b"glTF":
        doc, glb_bin = read_glb(data, str(path))
    else:
        try:
            doc, glb_bin = json.loads(data.decode("utf-8")), None
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise GltfError(f"{path}: neither a GLB nor glTF JSON ({e})") from None
    if not str(doc.get("asset", {}).get("version", "")).startswith("2."):
        raise GltfError(f"{path}: asset.version is {doc.get('asset', {}).get('version')!r}; only glTF 2.0 is supported")

    builder = GlbBuilder(doc, b"")
    starts = []
    for i, buf in enumerate(doc.get("buffers", [])):
        where = f"{path}: buffers[{i}]"
        if "uri" in buf:
            blob, _ = _read_uri(buf["uri"], path.parent, where)
        elif i == 0 and glb_bin is not None:
            blob = glb_bin
        else:
            raise GltfError(f"{where}: has no uri and is not the GLB's BIN chunk")
        if len(blob) < buf.get("byteLength", 0):
            raise GltfError(f"{where}: {len(blob)} bytes but byteLength says {buf['byteLength']}")
        while len(builder.bin) % 8:
            builder.bin.append(0)
        starts.append(len(builder.bin))
        builder.bin += blob
    for view in doc.get("bufferViews", []):
        view["byteOffset"] = view.get("byteOffset", 0) + starts[view["buffer"]]
        view["buffer"] = 0
    doc["buffers"] = [{"byteLength": len(builder.bin)}] if starts else []
    for i, image in enumerate(doc.get("images", [])):
        if "uri" in image:
            uri = image.pop("uri")
            blob, mime = _read_uri(uri, path.parent, f"{path}: images[{i}]")
            mime = mime or image.get("mimeType") or IMAGE_TYPES.get(Path(urllib.parse.unquote(uri)).suffix.lower())
            if mime is None:
                raise GltfError(f"{path}: images[{i}]: cannot tell the image type of {uri!r}")
            image["bufferView"] = builder.add_view(blob)
            image["mimeType"] = mime
    return builder


def _target_names(mesh: dict) -> list[str] | None:
    names = (mesh.get("extras") or {}).get("targetNames")
    if names is None:
        for prim in mesh.get("primitives", []):
            names = (prim.get("extras") or {}).get("targetNames")
            if names is not None:
                break
    return [str(n) for n in names] if isinstance(names, list) else None


def retarget_onto(head_path: Path, values51: np.ndarray, fps: float) -> tuple[bytes, RetargetReport]:
    """GLB bytes of the user's head with the animation added, and the name-matching report."""
    if not head_path.is_file():
        raise GltfError(f"{head_path}: no such file")
    builder = load_as_single_buffer(head_path)
    doc = builder.doc
    report = RetargetReport()
    driven: set[str] = set()
    tracks = []
    nodes_of_mesh: dict[int, list[int]] = {}
    for n, node in enumerate(doc.get("nodes", [])):
        if "mesh" in node:
            nodes_of_mesh.setdefault(node["mesh"], []).append(n)
    for m, mesh in enumerate(doc.get("meshes", [])):
        label = mesh.get("name") or f"mesh {m}"
        counts = {len(p.get("targets", [])) for p in mesh.get("primitives", [])}
        k = max(counts) if counts else 0
        if k == 0:
            continue
        if len(counts) != 1:
            report.skipped_meshes.append(f"mesh {label!r} skipped: its primitives have different target counts")
            continue
        names = _target_names(mesh)
        if names is None or len(names) != k:
            got = "no targetNames" if names is None else f"{len(names)} targetNames"
            report.skipped_meshes.append(f"mesh {label!r} skipped: {k} morph targets but {got}")
            continue
        columns, matched, unmatched = [], {}, []
        for name in names:
            channel = canonical(name) if is_blendshape(name) else None
            if channel in MODEL_51:
                columns.append(MODEL_51.index(channel))
                matched[name] = channel
            else:
                columns.append(-1)
                unmatched.append(name)
        if not matched:
            report.unmatched_targets[label] = unmatched
            continue
        if m not in nodes_of_mesh:
            report.skipped_meshes.append(f"mesh {label!r} skipped: no node uses it")
            continue
        weights = np.zeros((len(values51), k), dtype=np.float32)
        for j, col in enumerate(columns):
            if col >= 0:
                weights[:, j] = values51[:, col]
        tracks.append((nodes_of_mesh[m], weights))
        report.matched[label] = matched
        report.unmatched_targets[label] = unmatched
        driven.update(matched.values())
    if not tracks:
        found = {mesh: names for mesh, names in report.unmatched_targets.items()}
        detail = "; ".join(f"{mesh}: {', '.join(names[:12])}{' ...' if len(names) > 12 else ''}"
                           for mesh, names in found.items()) or "no named morph targets at all"
        extra = f" ({'; '.join(report.skipped_meshes)})" if report.skipped_meshes else ""
        raise GltfError(f"{head_path}: no morph target is named after an ARKit blendshape{extra}; found {detail}")
    report.missing_channels = [c for c in MODEL_51 if c not in driven]
    builder.add_weights_animation("emodiffusion", fps, tracks)
    asset = doc.setdefault("asset", {"version": "2.0"})
    asset["generator"] = f"{asset.get('generator', 'unknown')} + emodiffusion"
    return builder.to_glb(), report
