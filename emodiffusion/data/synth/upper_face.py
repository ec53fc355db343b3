"""The performer's upper face: emotion expressions, brow motion with the prosody, and the
motion the audio does not determine (blinks, gaze shifts, small drifts).

The constants marked "calibrated" come from the real Live Link Face takes (see
benchmarks/calibrate_performer.py and docs/performer.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from emodiffusion.blendshapes import BROW_NAMES, channel_index
from emodiffusion.data.synth.visemes import pose

# Upper-face (and cheek/mouth corner) pose of each emotion at intensity 1. Calibrated for angry,
# scared and sad against the means of the real takes; the others follow the description.
EXPRESSIONS: dict[str, np.ndarray] = {
    "neutral": pose(browInnerUp=0.03, eyeSquint=0.06, eyeLookUp=0.10),
    "angry": pose(browDown=0.14, eyeSquint=0.36, browInnerUp=0.08, browOuterUp=0.06, eyeLookUp=0.12, noseSneer=0.15,
                  mouthPress=0.12, mouthFrown=0.06, cheekSquint=0.15, mouthUpperUp=0.06),
    "doubtful": pose(browDownLeft=0.22, browOuterUpRight=0.32, browInnerUp=0.06, eyeSquintLeft=0.20,
                     eyeLookUp=0.06, mouthLeft=0.12, mouthSmileLeft=0.12, mouthPress=0.10),
    "surprised": pose(browInnerUp=0.50, browOuterUp=0.50, eyeWide=0.45, eyeLookUp=0.10, jawOpen=0.05),
    "happy": pose(eyeSquint=0.18, browOuterUp=0.06, cheekSquint=0.35, mouthSmile=0.40, mouthDimple=0.10,
                  eyeLookUp=0.06),
    "sad": pose(browInnerUp=0.22, browDown=0.15, eyeSquint=0.21, eyeWide=0.09,
                eyeLookUp=0.24, mouthFrown=0.25, mouthShrugLower=0.15, mouthRollLower=0.08),
    "scared": pose(eyeWide=0.30, browInnerUp=0.14, browOuterUp=0.08, browDown=0.12, eyeSquint=0.14,
                   eyeLookUp=0.28, eyeLookIn=0.05, mouthStretch=0.20, mouthFrown=0.08),
    "serious": pose(browDown=0.18, eyeSquint=0.14, eyeLookUp=0.06, mouthPress=0.22, mouthFrown=0.05),
    "proud": pose(browOuterUp=0.14, eyeBlink=0.14, eyeLookDown=0.10, eyeSquint=0.08, mouthShrugLower=0.22,
                  mouthPress=0.12, mouthSmile=0.12),
}


@dataclass(frozen=True)
class Motion:
    """The random and prosody-driven motion of one emotion (at intensity 1 where it scales)."""

    blink_rate: float       # blinks per minute (calibrated)
    blink_peak: float       # lid closure at the peak of a blink (calibrated)
    gaze_rate: float        # gaze shifts per minute (calibrated)
    gaze_spread: float      # standard deviation of gaze targets (eyeLook units)
    accent_gain: np.ndarray  # brow pose added on a pitch accent
    gaze_mean: tuple[float, float] = (0.0, 0.0)  # where the eyes rest (h > 0: subject's left)


_UP = pose(browInnerUp=0.6, browOuterUp=0.5)
MOTIONS: dict[str, Motion] = {
    "neutral": Motion(24, 0.85, 47, 0.10, 0.10 * _UP),
    "angry": Motion(27, 0.85, 52, 0.08, pose(browDown=0.08, eyeSquint=0.04)),
    "doubtful": Motion(26, 0.85, 57, 0.14, pose(browOuterUpRight=0.14, browDownLeft=0.05)),
    "surprised": Motion(16, 0.80, 52, 0.10, 0.22 * _UP),
    "happy": Motion(26, 0.85, 47, 0.10, 0.14 * _UP),
    "sad": Motion(36, 0.90, 62, 0.10, pose(browInnerUp=0.08)),
    # Scared eyes look away (the real takes look to the subject's right).
    "scared": Motion(8, 0.55, 60, 0.26, pose(browInnerUp=0.10, eyeWide=0.06), gaze_mean=(-0.11, 0.0)),
    "serious": Motion(21, 0.85, 39, 0.06, pose(browDown=0.06)),
    "proud": Motion(19, 0.85, 39, 0.08, 0.10 * _UP),
}

BROW_IDX = [channel_index(n) for n in BROW_NAMES]
_LOOK = {k: channel_index(k) for k in (
    "eyeLookUpLeft", "eyeLookUpRight", "eyeLookDownLeft", "eyeLookDownRight",
    "eyeLookInLeft", "eyeLookInRight", "eyeLookOutLeft", "eyeLookOutRight")}
_BLINK = [channel_index("eyeBlinkLeft"), channel_index("eyeBlinkRight")]
_SQUINT_WIDE = [channel_index(n) for n in ("eyeSquintLeft", "eyeSquintRight", "eyeWideLeft", "eyeWideRight")]
BROW_DRIFT = 0.010  # calibrated: size of the slow brow drift (keeps brow speed at the real level)


def smooth_noise(rng: np.random.Generator, n: int, fps: float, cutoff_s: float, size: int = 1) -> np.ndarray:
    """[n, size] zero-mean noise with unit std, low-passed with time constant ``cutoff_s``."""
    white = rng.standard_normal((n + 50, size))
    a = np.exp(-1.0 / (cutoff_s * fps))
    out = np.empty_like(white)
    acc = np.zeros(size)
    for i in range(len(white)):  # tiny loop (a few hundred frames)
        acc = a * acc + (1 - a) * white[i]
        out[i] = acc
    out = out[50:]
    return out / max(float(out.std()), 1e-9)


def pulse(times: np.ndarray, onset: float, rise: float, decay: float) -> np.ndarray:
    """A smooth bump starting at ``onset``: rises in ``rise`` s, decays with ``decay`` s."""
    x = times - onset
    up = np.clip(x / rise, 0.0, 1.0)
    shape = np.where(x < rise, 0.5 - 0.5 * np.cos(np.pi * up), np.exp(-(x - rise) / decay))
    return np.where(x < 0, 0.0, shape)


def pitch_accents(f0: np.ndarray, loudness: np.ndarray, fps: float) -> list[int]:
    """Frames of pitch accents: local F0 maxima at least 1.5 semitones over the clip's median."""
    voiced = f0 > 0
    if voiced.sum() < 5:
        return []
    st = np.zeros_like(f0, dtype=np.float64)
    st[voiced] = 12 * np.log2(f0[voiced] / np.median(f0[voiced]))
    loud_ref = np.median(loudness[voiced])
    accents, last = [], -10 ** 9
    for k in range(1, len(f0) - 1):
        if not voiced[k] or st[k] < 1.5 or loudness[k] < loud_ref - 6:
            continue
        if st[k] >= st[k - 1] and st[k] >= st[k + 1] and k - last > 0.35 * fps:
            accents.append(k)
            last = k
    return accents


def blink_track(rng: np.random.Generator, n: int, fps: float, rate: float, peak: float) -> np.ndarray:
    """Lid closure (0..1) of random blinks: a Poisson process with a 0.3 s refractory time."""
    times = np.arange(n) / fps
    track = np.zeros(n)
    t = rng.exponential(60.0 / rate)  # memoryless: a clip may start anywhere in the process
    end = times[-1] if n else -1.0
    while t < end:
        close, hold, reopen = rng.uniform(0.05, 0.08), rng.uniform(0.02, 0.06), rng.uniform(0.10, 0.16)
        amp = float(np.clip(peak + rng.normal(0, 0.06), 0.3, 1.0))
        x = times - t
        shape = np.where(x < 0, 0.0, np.where(x < close, x / close, np.where(
            x < close + hold, 1.0, np.clip(1 - (x - close - hold) / reopen, 0.0, 1.0))))
        track = np.maximum(track, amp * shape)
        t += 0.3 + rng.exponential(60.0 / rate)
    return track


def gaze_track(rng: np.random.Generator, n: int, fps: float, rate: float, spread: float,
               mean: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """[n, 2] gaze (horizontal, vertical) as fixations joined by fast saccades, plus tremor.

    Vertical shifts are half as wide as horizontal ones (as in the real takes)."""
    out = np.zeros((n, 2))
    scale = np.array([spread, spread / 2])
    target = np.asarray(mean) + rng.normal(0.0, 1.0, 2) * scale
    current = target.copy()
    next_shift = rng.exponential(60.0 / rate)
    for k in range(n):
        t = k / fps
        if t >= next_shift:
            target = np.asarray(mean) + rng.normal(0.0, 1.0, 2) * scale
            next_shift = t + 0.25 + rng.exponential(60.0 / rate)
        current = current + 0.7 * (target - current)  # a saccade takes one or two frames
        out[k] = current
    return out + 0.004 * rng.standard_normal((n, 2))


def apply_gaze(face: np.ndarray, gaze: np.ndarray) -> None:
    """Add gaze (h > 0: to the subject's left; v > 0: up) to the eyeLook channels in place.

    The expression's own look direction and the gaze add as one direction per eye, so an eye
    never looks up and down (or in and out) at once.
    """
    h, v = gaze[:, 0], gaze[:, 1]
    for side, sign in (("Left", 1.0), ("Right", -1.0)):  # looking left: left eye out, right eye in
        up, down = _LOOK["eyeLookUp" + side], _LOOK["eyeLookDown" + side]
        out_, in_ = _LOOK["eyeLookOut" + side], _LOOK["eyeLookIn" + side]
        net_v = face[:, up] - face[:, down] + v
        net_out = face[:, out_] - face[:, in_] + sign * h
        face[:, up], face[:, down] = np.maximum(net_v, 0), np.maximum(-net_v, 0)
        face[:, out_], face[:, in_] = np.maximum(net_out, 0), np.maximum(-net_out, 0)


def upper_face(
    *,
    strength: np.ndarray,           # [T, 9]: weight of each emotion per frame (schedule x intensity)
    emotions: tuple[str, ...],
    f0: np.ndarray,
    loudness: np.ndarray,
    fps: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """[T, 51] upper-face (and emotion mouth-shaping) channels."""
    n = len(f0)
    times = np.arange(n) / fps
    expr = np.stack([EXPRESSIONS[e] for e in emotions])              # [9, 51]
    face = strength @ expr                                           # the held expression
    dominant = np.argmax(strength, axis=1)
    # Brows rise (or knit) on pitch accents, as much as the emotion's accent gain says.
    for k in pitch_accents(f0, loudness, fps):
        e = emotions[dominant[k]]
        gain = MOTIONS[e].accent_gain * max(float(strength[k].sum()), 0.35)
        face += pulse(times, k / fps - 0.06, 0.10, 0.25)[:, None] * gain[None, :]
    # Slow drifts of brows and lids: the face is never still.
    drift = smooth_noise(rng, n, fps, 0.5, len(BROW_IDX))
    face[:, BROW_IDX] += BROW_DRIFT * drift
    face[:, _SQUINT_WIDE] += 0.015 * smooth_noise(rng, n, fps, 0.8, len(_SQUINT_WIDE))
    # Blinks and gaze follow the emotion that dominates the clip (motion the audio does not fix).
    main = emotions[int(np.bincount(dominant, minlength=len(emotions)).argmax())]
    m = MOTIONS[main]
    blink = blink_track(rng, n, fps, m.blink_rate, m.blink_peak)
    for j in _BLINK:
        face[:, j] = face[:, j] + (1.0 - face[:, j]) * blink
    apply_gaze(face, gaze_track(rng, n, fps, m.gaze_rate, m.gaze_spread, m.gaze_mean))
    return face
