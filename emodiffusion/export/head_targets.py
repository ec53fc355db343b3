"""The 51 ARKit morph targets of the built-in head, as vertex displacements (metres).

Each target moves one part of the face in the direction Apple's reference shapes do. All
masks have compact support (they are exactly 0 away from their feature), so every target
leaves the rest of the head exactly where it is. Left is the character's left (+x).
"""

from __future__ import annotations

import numpy as np

from emodiffusion.export.head_shapes import (
    LOWER_LID_EDGE_DEG, LOWER_LID_FAR_DEG, MOUTH_HALF_WIDTH, PART, UPPER_LID_EDGE_DEG,
    UPPER_LID_FAR_DEG, bump2, face_front, lid_point, rotate, smoothstep,
)

SIDES = (("Left", 1.0), ("Right", -1.0))
JAW_OPEN_ANGLE = 0.22        # radians of jaw rotation at jawOpen = 1
JAW_OPEN_SLIDE = (0.0, -0.004, 0.008)  # the jaw also slides down and forward as it opens
EYE_LOOK_UP_DOWN = 0.40      # radians of eyeball rotation at eyeLookUp/Down = 1
EYE_LOOK_IN_OUT = 0.50       # radians at eyeLookIn/Out = 1


def _lid_edge_to(az, el, center, edge_deg, far_deg, new_edge_deg):
    """Displacement that moves a lid's edge to ``new_edge_deg``; its far end stays (a stretch)."""
    edge, far, new = np.radians([edge_deg, far_deg, new_edge_deg])
    new_el = far + (el - far) * (new - far) / (edge - far)
    return lid_point(center, az, new_el) - lid_point(center, az, el)


def compute_targets(positions: np.ndarray, part: np.ndarray, extras: dict, landmarks: dict) -> dict:
    p = np.asarray(positions, dtype=np.float64)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    n = len(p)
    zero = lambda: np.zeros((n, 3))
    vec = lambda w, d: np.asarray(w)[:, None] * np.asarray(d, dtype=np.float64)[None, :]

    skin = (part == PART["skin"]).astype(np.float64)
    front = skin * face_front(z)
    mouth_y = float(landmarks["mouth_center"][1])
    corner_x = float(landmarks["mouth_corner_left"][0])
    lower = np.asarray(extras["lower_lip_side"], dtype=bool)
    v = y - mouth_y

    # Lip masks: the upper lip sits just above the mouth line, the lower lip just below
    # (the slit's lower twins belong to it); both thin out toward the corners.
    taper = smoothstep(1.25 * corner_x, 0.5 * corner_x, np.abs(x))
    upper_lip = front * taper * ~lower * smoothstep(0.012, 0.004, v)
    lower_lip = front * taper * lower * smoothstep(-0.013, -0.005, v)
    lips = upper_lip + lower_lip
    mouth_area = front * bump2(x, y, (0.0, mouth_y), (0.045, 0.030))
    chin = front * bump2(x, y, (0.0, landmarks["chin"][1]), (0.030, 0.025))

    # Jaw: everything below the mouth line, with a sharp edge at the slit and a wider blend
    # at the cheeks beyond the corners; the back of the head stays.
    half_band = 0.0012 + 0.02 * smoothstep(0.6 * MOUTH_HALF_WIDTH, 1.5 * MOUTH_HALF_WIDTH, np.abs(x))
    jaw = smoothstep(mouth_y, mouth_y - 2 * half_band, y)
    jaw = np.where(lower & (np.abs(v) < 1e-9), 1.0, jaw) * skin * smoothstep(-0.2, 0.4, z / 0.09)
    cavity = part == PART["mouth_interior"]
    jaw[cavity] = smoothstep(landmarks["mouth_interior"][1], landmarks["mouth_interior"][1] - 0.012, y[cavity])

    t: dict[str, np.ndarray] = {}
    hinge = landmarks["jaw_hinge"]
    # Rotation about +x by a positive angle turns the front down.
    jaw_motion = rotate(p, hinge, (1.0, 0.0, 0.0), JAW_OPEN_ANGLE) - p + np.asarray(JAW_OPEN_SLIDE)
    t["jawOpen"] = jaw[:, None] * jaw_motion
    t["jawForward"] = vec(jaw, (0.0, 0.0, 0.010))
    t["mouthClose"] = -lower_lip[:, None] * jaw_motion      # lips back together over an open jaw
    t["mouthFunnel"] = (vec(upper_lip, (0.0, 0.003, 0.007)) + vec(lower_lip, (0.0, -0.004, 0.007))
                        + vec(lips * x, (-0.25, 0.0, 0.0)))
    t["mouthPucker"] = vec(lips * x, (-0.40, 0.0, 0.0)) + vec(lips, (0.0, 0.0, 0.010))
    t["mouthRollLower"] = vec(lower_lip, (0.0, 0.002, -0.006))
    t["mouthRollUpper"] = vec(upper_lip, (0.0, -0.002, -0.006))
    t["mouthShrugLower"] = vec(np.maximum(lower_lip, chin), (0.0, 0.005, 0.003))
    t["mouthShrugUpper"] = vec(upper_lip, (0.0, 0.005, 0.002))
    t["cheekPuff"] = zero()

    for side, sign in SIDES:
        sx = lambda d: (sign * d[0], d[1], d[2])       # mirror a left-side direction
        corner = front * bump2(x, y, (sign * corner_x, mouth_y), (0.016, 0.016))
        wide_corner = front * bump2(x, y, (sign * corner_x, mouth_y), (0.022, 0.020))
        half = smoothstep(-0.004 * sign, 0.010 * sign, x)
        t[f"jaw{side}"] = vec(jaw, sx((0.008, 0.0, 0.0)))
        t[f"mouth{side}"] = vec(mouth_area, sx((0.009, 0.0, 0.0)))
        t[f"mouthSmile{side}"] = vec(corner, sx((0.004, 0.007, -0.002)))
        t[f"mouthFrown{side}"] = vec(corner, sx((0.001, -0.007, 0.0)))
        t[f"mouthDimple{side}"] = vec(corner, sx((0.003, 0.0, -0.006)))
        t[f"mouthStretch{side}"] = vec(wide_corner, sx((0.007, -0.003, -0.002)))
        t[f"mouthPress{side}"] = vec(half * upper_lip, (0.0, -0.002, -0.001)) + vec(half * lower_lip, (0.0, 0.003, -0.001))
        t[f"mouthLowerDown{side}"] = vec(half * lower_lip, (0.0, -0.007, 0.001))
        t[f"mouthUpperUp{side}"] = vec(half * upper_lip, (0.0, 0.006, 0.001))
        t[f"noseSneer{side}"] = vec(front * bump2(x, y, (sign * 0.011, -0.022), (0.013, 0.018)), sx((0.001, 0.005, 0.001)))
        t[f"cheekSquint{side}"] = vec(front * bump2(x, y, (sign * 0.040, -0.005), (0.022, 0.016)), sx((0.001, 0.005, 0.001)))
        t["cheekPuff"] += vec(skin * smoothstep(0.0, 0.4, z / 0.09) * bump2(x, y, (sign * 0.042, -0.038), (0.026, 0.026)),
                              sx((0.008, 0.0, 0.004)))
        t.update(_eye_targets(p, part, extras, landmarks, side, sign, skin))
        t.update(_brow_targets(p, part, extras, side, sign, front))

    # browInnerUp moves both inner brows (and the forehead between them) up.
    inner = np.zeros(n)
    for side in ("left", "right"):
        brow = part == PART[f"brow_{side}"]
        inner[brow] = smoothstep(0.75, 0.0, extras["brow_s"][brow])
    inner_skin = front * bump2(x, y, (0.0, 0.048), (0.032, 0.025))
    t["browInnerUp"] = vec(inner, (0.0, 0.008, 0.0)) + vec(inner_skin, (0.0, 0.006, 0.0))
    return t


def _eye_targets(p, part, extras, landmarks, side, sign, skin):
    low = side.lower()
    n = len(p)
    center = landmarks[f"eye_{low}"]
    eyeball = part == PART[f"eyeball_{low}"]
    up_lid, low_lid = part == PART[f"upper_lid_{low}"], part == PART[f"lower_lid_{low}"]
    az, el = extras["lid_az"], extras["lid_el"]

    def lids(upper_to, lower_to):
        d = np.zeros((n, 3))
        d[up_lid] = _lid_edge_to(az[up_lid], el[up_lid], center, UPPER_LID_EDGE_DEG, UPPER_LID_FAR_DEG, upper_to)
        d[low_lid] = _lid_edge_to(az[low_lid], el[low_lid], center, LOWER_LID_EDGE_DEG, LOWER_LID_FAR_DEG, lower_to)
        return d

    def look(axis, angle):
        d = np.zeros((n, 3))
        d[eyeball] = rotate(p[eyeball], center, axis, angle) - p[eyeball]
        return d

    # Rotation about +x by a positive angle turns the front down; about +y it turns it to +x.
    out_angle = sign * EYE_LOOK_IN_OUT                 # "out" is away from the nose
    under_eye = skin * face_front(p[:, 2]) * bump2(p[:, 0], p[:, 1], (center[0], center[1] - 0.020), (0.020, 0.012))
    squint = lids(22.0, -8.0) + under_eye[:, None] * np.array([0.0, 0.003, 0.0])
    return {
        f"eyeBlink{side}": lids(-6.0, -10.0),
        f"eyeSquint{side}": squint,
        f"eyeWide{side}": lids(50.0, -33.0),
        f"eyeLookUp{side}": look((1.0, 0.0, 0.0), -EYE_LOOK_UP_DOWN),
        f"eyeLookDown{side}": look((1.0, 0.0, 0.0), EYE_LOOK_UP_DOWN),
        f"eyeLookOut{side}": look((0.0, 1.0, 0.0), out_angle),
        f"eyeLookIn{side}": look((0.0, 1.0, 0.0), -out_angle),
    }


def _brow_targets(p, part, extras, side, sign, front):
    low = side.lower()
    x, y = p[:, 0], p[:, 1]
    brow = (part == PART[f"brow_{low}"]).astype(np.float64)
    s = np.nan_to_num(extras["brow_s"], nan=0.0)
    near_brow = front * bump2(x, y, (sign * 0.033, 0.043), (0.030, 0.018))
    outer_skin = front * bump2(x, y, (sign * 0.050, 0.045), (0.020, 0.020))
    down = brow + 0.7 * near_brow
    return {
        f"browDown{side}": down[:, None] * np.array([-sign * 0.0015, -0.006, -0.001]),
        f"browOuterUp{side}": (brow * smoothstep(0.3, 1.0, s) + outer_skin)[:, None] * np.array([0.0, 0.007, 0.0]),
    }
