"""glTF 2.0 export: the animated built-in head, retargeting onto a user's head, and the Khronos validator."""

from __future__ import annotations

import json
import shutil
import struct
import subprocess
import zlib
from pathlib import Path

import numpy as np
import pytest

from emodiffusion.blendshapes import MODEL_51
from emodiffusion.export import export_animation
from emodiffusion.export.gltf import ARRAY_BUFFER, GlbBuilder, GltfError, read_glb
from emodiffusion.export.gltf_retarget import retarget_onto

REPO = Path(__file__).resolve().parents[1]
NODE_CACHE = REPO / ".cache" / "node"          # ignored by git
VALIDATOR_SCRIPT = REPO / "tests" / "gltf_validator.mjs"


@pytest.fixture(scope="session")
def gltf_validator():
    """A function validating files with the npm package gltf-validator (installed on first use)."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if not node or not npm:
        pytest.skip("node/npm not installed: cannot run the Khronos glTF validator")
    module = NODE_CACHE / "node_modules" / "gltf-validator"
    if not (module / "package.json").is_file():
        NODE_CACHE.mkdir(parents=True, exist_ok=True)
        proc = subprocess.run([npm, "install", "--prefix", str(NODE_CACHE), "--no-audit", "--no-fund",
                               "gltf-validator@2.0.0-dev.3.10"], capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, f"npm install gltf-validator failed:\n{proc.stdout}\n{proc.stderr}"

    def validate(*paths):
        proc = subprocess.run([node, str(VALIDATOR_SCRIPT), *map(str, paths)], capture_output=True, text=True,
                              timeout=120, env={"GLTF_VALIDATOR_MODULE": str(module), "PATH": ""})
        reports = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
        assert len(reports) == len(paths), proc.stderr
        return reports
    return validate


def _animation(frames=30):
    t = np.arange(frames)[:, None] / 25.0
    return (0.5 + 0.5 * np.sin(2 * np.pi * t + np.arange(51)[None, :])).astype(np.float32)


def _accessor(doc, binary, index):
    acc = doc["accessors"][index]
    dtype = {5126: np.float32, 5125: np.uint32, 5123: np.uint16}[acc["componentType"]]
    width = {"SCALAR": 1, "VEC3": 3}[acc["type"]]
    view = doc["bufferViews"][acc["bufferView"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    data = np.frombuffer(binary, dtype=dtype, count=acc["count"] * width, offset=start)
    return data.reshape(acc["count"], width) if width > 1 else data


def test_head_glb_structure(tmp_path):
    values = _animation(30)
    out = tmp_path / "head.glb"
    export_animation(values, 25, out)
    data = out.read_bytes()
    magic, version, length = struct.unpack_from("<III", data)
    assert (magic, version, length) == (0x46546C67, 2, len(data)) and length % 4 == 0
    doc, binary = read_glb(data)
    mesh = doc["meshes"][0]
    assert mesh["extras"]["targetNames"] == list(MODEL_51)
    assert len(mesh["primitives"][0]["targets"]) == 51 == len(mesh["weights"])
    (anim,) = doc["animations"]
    (sampler,) = anim["samplers"]
    (channel,) = anim["channels"]
    assert channel["target"] == {"node": 0, "path": "weights"} and doc["nodes"][0]["mesh"] == 0
    assert sampler["interpolation"] == "LINEAR"
    times_acc = doc["accessors"][sampler["input"]]
    times = _accessor(doc, binary, sampler["input"])
    assert times_acc["componentType"] == 5126 and len(times) == 30
    assert times[0] == 0.0 and np.all(np.diff(times) > 0)
    np.testing.assert_allclose(times, np.arange(30) / 25.0, atol=1e-6)
    assert times_acc["min"] == [float(times.min())] and times_acc["max"] == [float(times.max())]
    weights = _accessor(doc, binary, sampler["output"])
    assert len(weights) == 30 * 51
    np.testing.assert_array_equal(weights.reshape(30, 51), values)       # frame after frame


def test_head_glb_targets_match_the_head(tmp_path):
    """The morph targets stored in the GLB (sparse) are the head's own displacements."""
    from emodiffusion.export.head import build_head

    out = tmp_path / "head.glb"
    export_animation(_animation(3), 25, out)
    doc, binary = read_glb(out.read_bytes())
    prim = doc["meshes"][0]["primitives"][0]
    head = build_head()
    for k, name in enumerate(MODEL_51):
        acc = doc["accessors"][prim["targets"][k]["POSITION"]]
        dense = np.zeros((acc["count"], 3), np.float32)
        sp = acc["sparse"]
        idx_view, val_view = doc["bufferViews"][sp["indices"]["bufferView"]], doc["bufferViews"][sp["values"]["bufferView"]]
        idx = np.frombuffer(binary, np.uint32, sp["count"], idx_view["byteOffset"])
        dense[idx] = np.frombuffer(binary, np.float32, sp["count"] * 3, val_view["byteOffset"]).reshape(-1, 3)
        np.testing.assert_array_equal(dense, head.targets[name], err_msg=name)


def test_head_glb_passes_the_khronos_validator(tmp_path, gltf_validator):
    out = tmp_path / "head.glb"
    export_animation(_animation(50), 25, out)
    single = tmp_path / "one_frame.glb"
    export_animation(_animation(1), 25, single)
    for report in gltf_validator(out, single):
        assert report["errors"] == 0, report["issues"]
        assert report["warnings"] == 0, report["issues"]


def _user_head(tmp_path, target_names, *, gltf=False, with_image=False) -> Path:
    """A tiny avatar: a triangle whose morph targets carry ``target_names``; two nodes use it."""
    b = GlbBuilder()
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    targets = []
    for k in range(len(target_names)):
        delta = np.zeros((3, 3), np.float32)
        delta[k % 3, 2] = 0.1 * (k + 1)
        targets.append({"POSITION": b.add_accessor(delta, "VEC3", target=ARRAY_BUFFER, min_max=True)})
    prim = {"attributes": {"POSITION": b.add_accessor(pos, "VEC3", target=ARRAY_BUFFER, min_max=True)}, "targets": targets}
    b.doc.update({"scene": 0, "scenes": [{"nodes": [0, 1]}],
                  "nodes": [{"name": "face", "mesh": 0}, {"name": "face_copy", "mesh": 0, "translation": [2, 0, 0]}],
                  "meshes": [{"name": "Avatar", "primitives": [prim], "extras": {"targetNames": list(target_names)}}]})
    if with_image:
        (tmp_path / "skin.png").write_bytes(_png_1x1())
        prim["attributes"]["TEXCOORD_0"] = b.add_accessor(np.array([[0, 0], [1, 0], [0, 1]], np.float32), "VEC2",
                                                          target=ARRAY_BUFFER)
        prim["material"] = 0
        b.doc.update({"images": [{"uri": "skin.png"}], "textures": [{"source": 0}],
                      "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]})
    if not gltf:
        path = tmp_path / "avatar.glb"
        path.write_bytes(b.to_glb())
        return path
    (tmp_path / "avatar.bin").write_bytes(bytes(b.bin))
    b.doc["buffers"] = [{"uri": "avatar.bin", "byteLength": len(b.bin)}]
    path = tmp_path / "avatar.gltf"
    path.write_text(json.dumps(b.doc))
    return path


def _png_1x1() -> bytes:
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 1, 1, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(b"\x00\xc0\x90\x80")) + chunk(b"IEND", b""))


def test_retarget_by_name_in_any_casing_and_report_both_ways(tmp_path):
    names = ["JawOpen", "EYEBLINKLEFT", "mouthSmile_L", "tongueOut", "browinnerup"]
    path = _user_head(tmp_path, names)
    values = _animation(20)
    data, report = retarget_onto(path, values, 25)
    assert report.matched == {"Avatar": {"JawOpen": "jawOpen", "EYEBLINKLEFT": "eyeBlinkLeft",
                                         "browinnerup": "browInnerUp"}}
    assert report.unmatched_targets == {"Avatar": ["mouthSmile_L", "tongueOut"]}
    assert set(report.missing_channels) == set(MODEL_51) - {"jawOpen", "eyeBlinkLeft", "browInnerUp"}
    assert any("mouthSmile_L" in n for n in report.notes()) and any("mouthClose" in n for n in report.notes())
    doc, binary = read_glb(data)
    (anim,) = doc["animations"]
    assert [c["target"] for c in anim["channels"]] == [{"node": 0, "path": "weights"}, {"node": 1, "path": "weights"}]
    w = _accessor(doc, binary, anim["samplers"][0]["output"]).reshape(20, 5)
    np.testing.assert_array_equal(w[:, 0], values[:, MODEL_51.index("jawOpen")])
    np.testing.assert_array_equal(w[:, 1], values[:, MODEL_51.index("eyeBlinkLeft")])
    np.testing.assert_array_equal(w[:, 4], values[:, MODEL_51.index("browInnerUp")])
    assert np.all(w[:, 2:4] == 0)
    # The user's geometry is kept byte for byte.
    src_doc, src_bin = read_glb(path.read_bytes())
    np.testing.assert_array_equal(_accessor(doc, binary, 0), _accessor(src_doc, src_bin, 0))


def test_retarget_output_validates(tmp_path, gltf_validator):
    glb = tmp_path / "glb"
    glb.mkdir()
    gltf_dir = tmp_path / "gltf"
    gltf_dir.mkdir()
    out1, out2 = tmp_path / "from_glb.glb", tmp_path / "from_gltf.glb"
    r1 = export_animation(_animation(10), 25, out1, head=_user_head(glb, ["jawOpen", "eyeBlinkRight", "custom"]))
    r2 = export_animation(_animation(10), 25, out2,
                          head=_user_head(gltf_dir, ["JawOpen", "MouthClose"], gltf=True, with_image=True))
    assert any("custom" in n for n in r1.notes)
    doc, _ = read_glb(out2.read_bytes())                 # everything embedded: no external files
    assert "uri" not in doc["buffers"][0] and "uri" not in doc["images"][0]
    assert doc["images"][0]["mimeType"] == "image/png"
    for report in gltf_validator(out1, out2):
        assert report["errors"] == 0, report["issues"]


def test_retarget_onto_the_built_in_head_matches_everything(tmp_path):
    own = tmp_path / "own.glb"
    export_animation(_animation(5), 25, own)
    _, report = retarget_onto(own, _animation(8), 25)
    assert report.missing_channels == [] and report.unmatched_targets == {"EmoDiffusionHead": []}


def test_retarget_errors(tmp_path):
    with pytest.raises(GltfError, match="no morph target is named after an ARKit blendshape.*Smile_L"):
        retarget_onto(_user_head(tmp_path, ["Smile_L", "Blink_R"]), _animation(5), 25)
    with pytest.raises(GltfError, match="no such file"):
        retarget_onto(tmp_path / "missing.glb", _animation(5), 25)
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"not a glb at all, just some bytes")
    with pytest.raises(GltfError):
        retarget_onto(bad, _animation(5), 25)
    path = _user_head(tmp_path, ["jawOpen"])
    doc, binary = read_glb(path.read_bytes())
    del doc["meshes"][0]["extras"]
    nameless = tmp_path / "nameless.glb"
    nameless.write_bytes(GlbBuilder(doc, binary).to_glb())
    with pytest.raises(GltfError, match="1 morph targets but no targetNames"):
        retarget_onto(nameless, _animation(5), 25)
    assert not (tmp_path / "out.glb").exists()
