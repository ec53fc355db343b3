"""The built-in head: its mesh, and each of its 51 morph targets moving the right part the right way.

Coordinates: metres, +y up, the face looks toward +z, the character's LEFT is +x.
"""

from __future__ import annotations

import numpy as np
import pytest

from emodiffusion.blendshapes import MODEL_51
from emodiffusion.export.head import EYE_RADIUS, PART_NAMES, build_head


@pytest.fixture(scope="module")
def head():
    return build_head()


# --- regions (tests' own geometry, from the head's landmarks) -----------------------------------

def _eye_area(side, radius=0.02):
    return lambda P, L, part: np.linalg.norm(P - L[f"eye_{side}"], axis=1) < radius


def _eyeball(side):
    return lambda P, L, part: part(f"eyeball_{side}")


def _eyeball_front(side):
    return lambda P, L, part: part(f"eyeball_{side}") & (P[:, 2] > L[f"eye_{side}"][2] + 0.6 * EYE_RADIUS)


def _box(xmin=-1.0, xmax=1.0, ymin=-1.0, ymax=1.0, zmin=-1.0, rel_mouth=False):
    def region(P, L, part):
        y0 = L["mouth_center"][1] if rel_mouth else 0.0
        return ((P[:, 0] >= xmin) & (P[:, 0] <= xmax) & (P[:, 1] >= y0 + ymin) & (P[:, 1] <= y0 + ymax)
                & (P[:, 2] >= zmin))
    return region


E = 1e-6
ALL = _box()
BELOW_MOUTH = _box(ymax=E, rel_mouth=True)
LIPS = _box(-0.036, 0.036, -0.02, 0.02, 0.0, rel_mouth=True)
UPPER_LIP = _box(-0.036, 0.036, -E, 0.02, 0.0, rel_mouth=True)
LOWER_LIP = _box(-0.036, 0.036, -0.02, E, 0.0, rel_mouth=True)
UPPER_ONLY = _box(ymin=0.001, rel_mouth=True)
LOWER_ONLY = _box(ymax=-0.001, rel_mouth=True)
MOUTH_AREA = _box(-0.07, 0.07, -0.045, 0.035, 0.0, rel_mouth=True)
LEFT_MOUTH = _box(-0.002, 0.07, -0.03, 0.03, 0.0, rel_mouth=True)
LEFT_LIPS = _box(-0.005, 0.036, -0.02, 0.02, 0.0, rel_mouth=True)
LEFT_UPPER_LIP = _box(-0.005, 0.036, -E, 0.02, 0.0, rel_mouth=True)
LEFT_LOWER_LIP = _box(-0.005, 0.036, -0.02, E, 0.0, rel_mouth=True)
LEFT_BROW = _box(0.0, 0.08, 0.02, 0.075, 0.0)
INNER_BROWS = _box(-0.045, 0.045, 0.025, 0.08, 0.0)
LEFT_OUTER_BROW = _box(0.02, 0.08, 0.02, 0.075, 0.0)
CHEEKS = lambda P, L, part: (np.abs(P[:, 0]) > 0.012) & (P[:, 1] > -0.075) & (P[:, 1] < 0.0)
LEFT_CHEEK_UPPER = _box(0.01, 0.08, -0.03, 0.016, 0.0)
LEFT_NOSE = _box(-0.003, 0.03, -0.045, 0.0, 0.0)
FRONT = _box(zmin=0.05)
LEFT_HALF, RIGHT_HALF = _box(xmin=0.0005), _box(xmax=-0.0005)


def _and(a, b):
    return lambda P, L, part: a(P, L, part) & b(P, L, part)


def _below_eye(side):
    return lambda P, L, part: P[:, 1] < L[f"eye_{side}"][1]


def _above_eye(side):
    return lambda P, L, part: P[:, 1] > L[f"eye_{side}"][1]


def _eye_squint_area(side):
    return lambda P, L, part: (np.linalg.norm(P - L[f"eye_{side}"], axis=1) < 0.04) & (P[:, 1] > L[f"eye_{side}"][1] - 0.04)


# name -> (region every moved vertex must lie in, [(probe, expected direction of the biggest movers)])
# Written for the LEFT targets; the RIGHT ones are their mirror images (x -> -x).
LEFT_TABLE = {
    "eyeBlinkLeft": (_eye_area("left"), [(ALL, (0, -1, 0))]),
    "eyeLookDownLeft": (_eyeball("left"), [(_eyeball_front("left"), (0, -1, 0))]),
    "eyeLookInLeft": (_eyeball("left"), [(_eyeball_front("left"), (-1, 0, 0))]),   # toward the nose
    "eyeLookOutLeft": (_eyeball("left"), [(_eyeball_front("left"), (1, 0, 0))]),
    "eyeLookUpLeft": (_eyeball("left"), [(_eyeball_front("left"), (0, 1, 0))]),
    "eyeSquintLeft": (_eye_squint_area("left"), [(_and(_eye_area("left"), _below_eye("left")), (0, 1, 0))]),
    # The upper lid rolls up and back around the eyeball.
    "eyeWideLeft": (_eye_area("left"), [(_above_eye("left"), (0, 1, -0.8))]),
    "jawLeft": (BELOW_MOUTH, [(ALL, (1, 0, 0))]),
    "mouthLeft": (MOUTH_AREA, [(ALL, (1, 0, 0))]),
    "mouthSmileLeft": (LEFT_MOUTH, [(ALL, (1, 2, 0))]),          # corner up and out
    "mouthFrownLeft": (LEFT_MOUTH, [(ALL, (0, -1, 0))]),
    "mouthDimpleLeft": (LEFT_MOUTH, [(ALL, (0.3, 0, -1))]),      # corner back
    "mouthStretchLeft": (LEFT_MOUTH, [(ALL, (1, -0.4, 0))]),     # corner out (and a little down)
    "mouthPressLeft": (LEFT_LIPS, [(UPPER_ONLY, (0, -1, 0)), (LOWER_ONLY, (0, 1, 0))]),
    "mouthLowerDownLeft": (LEFT_LOWER_LIP, [(ALL, (0, -1, 0))]),
    "mouthUpperUpLeft": (LEFT_UPPER_LIP, [(ALL, (0, 1, 0))]),
    "browDownLeft": (LEFT_BROW, [(ALL, (0, -1, 0))]),
    "browOuterUpLeft": (LEFT_OUTER_BROW, [(ALL, (0, 1, 0))]),
    "cheekSquintLeft": (LEFT_CHEEK_UPPER, [(ALL, (0, 1, 0))]),
    "noseSneerLeft": (LEFT_NOSE, [(ALL, (0, 1, 0))]),
}
CENTRAL_TABLE = {
    "jawForward": (BELOW_MOUTH, [(ALL, (0, 0, 1))]),
    "jawOpen": (BELOW_MOUTH, [(FRONT, (0, -1, 0))]),
    "mouthClose": (LOWER_LIP, [(ALL, (0, 1, 0))]),               # lower lip back up to the upper
    "mouthFunnel": (LIPS, [(ALL, (0, 0, 1))]),
    "mouthPucker": (LIPS, [(ALL, (0, 0, 1)), (LEFT_HALF, (-1, 0, 1)), (RIGHT_HALF, (1, 0, 1))]),
    "mouthRollLower": (LOWER_LIP, [(ALL, (0, 0, -1))]),
    "mouthRollUpper": (UPPER_LIP, [(ALL, (0, 0, -1))]),
    "mouthShrugLower": (_box(-0.04, 0.04, ymax=E, rel_mouth=True), [(ALL, (0, 1, 0))]),
    "mouthShrugUpper": (UPPER_LIP, [(ALL, (0, 1, 0))]),
    "browInnerUp": (INNER_BROWS, [(LEFT_HALF, (0, 1, 0)), (RIGHT_HALF, (0, 1, 0))]),
    "cheekPuff": (CHEEKS, [(LEFT_HALF, (1, 0, 0.5)), (RIGHT_HALF, (-1, 0, 0.5))]),
}


def _swap_sides(text):
    return text.replace("left", "@").replace("right", "left").replace("@", "right")


def _mirror_region(region):
    """The region seen in a mirror: x -> -x, left and right landmarks and parts swapped."""
    flip = np.array([-1.0, 1.0, 1.0])

    def mirrored(P, L, part):
        return region(P * flip, {_swap_sides(k): v * flip for k, v in L.items()}, lambda n: part(_swap_sides(n)))
    return mirrored


def _table():
    table = dict(CENTRAL_TABLE)
    for name, (region, probes) in LEFT_TABLE.items():
        table[name] = (region, probes)
        table[name.replace("Left", "Right")] = (
            _mirror_region(region),
            [(_mirror_region(p), (-d[0], d[1], d[2])) for p, d in probes],
        )
    return table


TABLE = _table()


def test_table_covers_all_51():
    assert sorted(TABLE) == sorted(MODEL_51)


def test_mesh_basics(head):
    n = len(head.positions)
    assert 2000 < n < 10000, n
    assert head.positions.dtype == np.float32 and np.isfinite(head.positions).all()
    assert head.indices.max() < n and head.indices.shape[1] == 3
    assert head.target_names == MODEL_51
    for name, d in head.targets.items():
        assert d.shape == (n, 3) and np.isfinite(d).all(), name
    assert set(np.unique(head.part)) == set(range(len(PART_NAMES)))
    # A stylised adult head: about 15 cm wide, 21 cm tall.
    extent = head.positions.max(axis=0) - head.positions.min(axis=0)
    assert 0.12 < extent[0] < 0.18 and 0.18 < extent[1] < 0.24


def test_skin_faces_outward_and_is_symmetric(head):
    skin = head.part_mask("skin")
    tri = head.indices[np.all(skin[head.indices], axis=1)]
    p = head.positions.astype(np.float64)[tri]
    normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    outward = np.einsum("ij,ij->i", normal, p.mean(axis=1))
    assert np.all(outward > 0)
    # Mirror symmetry: every vertex has a twin at (-x, y, z).
    pos = head.positions.astype(np.float64)
    mirrored = pos * np.array([-1.0, 1.0, 1.0])
    keys = {tuple(v) for v in np.round(pos, 6)}
    assert all(tuple(v) in keys for v in np.round(mirrored, 6))


@pytest.mark.parametrize("part,center", [
    ("eyeball_left", "eye_left"), ("eyeball_right", "eye_right"), ("upper_lid_left", "eye_left"),
    ("lower_lid_right", "eye_right"), ("mouth_interior", "mouth_interior"),
])
def test_closed_parts_face_outward(head, part, center):
    """Every triangle of the eyes, lids and mouth cavity faces away from its centre (lit, not culled)."""
    mask = head.part_mask(part)
    tri = head.indices[np.all(mask[head.indices], axis=1)]
    p = head.positions.astype(np.float64)[tri]
    normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    assert len(tri) and np.all(np.einsum("ij,ij->i", normal, p.mean(axis=1) - head.landmarks[center]) > 0)


def test_eyes_sit_left_and_right(head):
    left, right = head.landmarks["eye_left"], head.landmarks["eye_right"]
    assert left[0] > 0.02 and right[0] < -0.02
    assert head.positions[head.part_mask("eyeball_left")][:, 0].min() > 0.0
    assert head.landmarks["mouth_center"][1] < head.landmarks["nose_tip"][1] < left[1] < head.landmarks["brow_inner_left"][1]


@pytest.mark.parametrize("name", MODEL_51)
def test_target_moves_right_region_in_right_direction(head, name):
    region, probes = TABLE[name]
    P = head.positions.astype(np.float64)
    L = head.landmarks
    d = head.targets[name].astype(np.float64)
    mag = np.linalg.norm(d, axis=1)
    assert 0.002 < mag.max() < 0.04, f"{name}: largest displacement {mag.max():.4f} m"
    moved = mag > 0.05 * mag.max()
    inside = region(P, L, head.part_mask)
    outside = moved & ~inside
    assert not outside.any(), f"{name}: {outside.sum()} vertices move outside the expected region, e.g. {P[outside][:3]}"
    for probe, direction in probes:
        sel = np.flatnonzero(moved & probe(P, L, head.part_mask))
        assert len(sel), f"{name}: nothing moves in the probed part"
        top = sel[mag[sel] >= np.quantile(mag[sel], 0.9)]
        mean = d[top].mean(axis=0)
        want = np.asarray(direction, dtype=np.float64)
        cos = mean @ want / (np.linalg.norm(mean) * np.linalg.norm(want))
        assert cos > 0.7, f"{name}: moves along {mean / np.linalg.norm(mean)}, expected {want / np.linalg.norm(want)}"


def test_left_targets_leave_the_right_side_alone(head):
    P = head.positions
    for name in MODEL_51:
        if not name.endswith("Left") or name in ("jawLeft", "mouthLeft"):  # these move the whole jaw/mouth
            continue
        for side_name, other_side in ((name, P[:, 0] < -0.004), (name.replace("Left", "Right"), P[:, 0] > 0.004)):
            assert np.abs(head.targets[side_name][other_side]).max() == 0.0, side_name


def test_deformed_blends_linearly(head):
    w = np.zeros(51, np.float32)
    w[MODEL_51.index("jawOpen")] = 0.5
    w[MODEL_51.index("eyeBlinkLeft")] = 1.0
    expected = head.positions + 0.5 * head.targets["jawOpen"] + head.targets["eyeBlinkLeft"]
    np.testing.assert_allclose(head.deformed(w), expected, atol=1e-7)
    with pytest.raises(ValueError):
        head.deformed(np.zeros(52))
