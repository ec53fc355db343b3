"""The built-in head's dimensions, landmarks and shape functions, shared by the mesh (``head``)
and its morph targets (``head_targets``).

Conventions (glTF's): metres, +y up, the face looks toward +z, and the character's LEFT is +x.
"""

from __future__ import annotations

import numpy as np

# ---------------------------------------------------------------------------------------------
# Dimensions and landmarks (metres). Left features are at +x; right ones are their mirror image.
# ---------------------------------------------------------------------------------------------
HEAD_RADII = (0.075, 0.105, 0.090)   # half-width, half-height, half-depth of the skull ellipsoid
EYE_X, EYE_Y = 0.031, 0.022           # left eye centre (x, y); z follows from the socket surface
EYE_RADIUS = 0.012
LID_RADIUS = EYE_RADIUS * 1.1         # eyelid shells sit just outside the eyeball
UPPER_LID_EDGE_DEG, UPPER_LID_FAR_DEG = 30.0, 150.0    # elevation of the lid edge / its far end
LOWER_LID_EDGE_DEG, LOWER_LID_FAR_DEG = -28.0, -150.0
MOUTH_Y_TARGET = -0.050               # the mouth line is snapped onto the nearest ring of the grid
MOUTH_HALF_WIDTH = 0.024              # centre to corner
NOSE_TIP_Y = -0.016
BROW_Y = 0.043
BROW_INNER_X, BROW_OUTER_X = 0.011, 0.054
CHIN_Y = -0.088
JAW_HINGE = (0.0, 0.0, -0.030)        # jawOpen rotates the jaw about the x axis through this point

GRID_RINGS = 60                       # rings of the skull grid from the top pole to the bottom pole
GRID_AROUND = 72                      # vertices around each ring

PART_NAMES: tuple[str, ...] = (
    "skin", "eyeball_left", "eyeball_right", "upper_lid_left", "lower_lid_left",
    "upper_lid_right", "lower_lid_right", "brow_left", "brow_right", "mouth_interior",
)
PART = {name: i for i, name in enumerate(PART_NAMES)}

COLORS = {  # linear RGB, per part (the skin also gets lip colour near the mouth)
    "skin": (0.80, 0.55, 0.43), "lips": (0.62, 0.22, 0.22), "eye_white": (0.92, 0.92, 0.90),
    "iris": (0.18, 0.32, 0.50), "pupil": (0.02, 0.02, 0.02), "lid": (0.76, 0.51, 0.40),
    "brow": (0.18, 0.11, 0.07), "mouth_interior": (0.25, 0.04, 0.05),
}


def smoothstep(edge0, edge1, x):
    """0 at edge0, 1 at edge1, smooth in between (edge0 > edge1 gives a falling step)."""
    t = np.clip((np.asarray(x, dtype=np.float64) - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def bump2(x, y, center, radii):
    """A smooth bump in the (x, y) plane: 1 at ``center``, exactly 0 beyond the ellipse ``radii``."""
    r = np.sqrt(((x - center[0]) / radii[0]) ** 2 + ((y - center[1]) / radii[1]) ** 2)
    return smoothstep(1.0, 0.0, r)


def face_front(z):
    """1 on the face, 0 at the sides and the back (keeps front features off the back of the head)."""
    return smoothstep(0.25, 0.75, z / HEAD_RADII[2])


def shape_skull(points: np.ndarray) -> np.ndarray:
    """Turn points of the skull ellipsoid into the head's rest shape (y is never changed)."""
    p = np.array(points, dtype=np.float64)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    x = x * (1.0 - 0.2 * smoothstep(-0.01, -0.09, y))      # narrower jaw and chin
    front = face_front(z)
    relief = (
        0.012 * bump2(x, y, (0.0, 0.002), (0.008, 0.022))     # nose bridge
        + 0.020 * bump2(x, y, (0.0, NOSE_TIP_Y), (0.013, 0.014))  # nose tip and wings
        - 0.011 * bump2(np.abs(x), y, (EYE_X, EYE_Y), (0.017, 0.013))  # eye sockets
        + 0.006 * bump2(x, y, (0.0, BROW_Y + 0.002), (0.060, 0.012))   # brow ridge
        + 0.005 * bump2(x, y, (0.0, MOUTH_Y_TARGET), (0.030, 0.014))   # lips
        + 0.008 * bump2(x, y, (0.0, CHIN_Y), (0.025, 0.014))           # chin
    )
    return np.stack([x, y, z + front * relief], axis=1)


def surface_z(x: float, y: float) -> float:
    """z of the face surface in front of (x, y), for placing eyes and brows (y >= 0 region)."""
    rx, ry, rz = HEAD_RADII
    z0 = rz * np.sqrt(max(0.0, 1.0 - (x / rx) ** 2 - (y / ry) ** 2))
    return float(shape_skull(np.array([[x, y, z0]]))[0, 2])


def rotate(points: np.ndarray, center, axis, angle: float) -> np.ndarray:
    """Rotate points about the line through ``center`` along ``axis`` (right-hand rule)."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    v = np.asarray(points, dtype=np.float64) - center
    cos, sin = np.cos(angle), np.sin(angle)
    return center + v * cos + np.cross(k, v) * sin + np.outer(v @ k, k) * (1.0 - cos)




def lid_point(center, az, el):
    """Point of an eyelid shell at azimuth ``az`` (about y) and elevation ``el`` (about x), radians."""
    az, el = np.asarray(az), np.asarray(el)
    local = np.stack([np.sin(az), np.cos(az) * np.sin(el), np.cos(az) * np.cos(el)], -1)
    return np.asarray(center) + LID_RADIUS * local
