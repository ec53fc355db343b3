// Animations as the page holds them: per-channel curves by ARKit NAME, sampled at key times.
//
// Two file formats are read here: the project's ARKit JSON ({"names", "fps", "frames"}) and
// glTF binary (.glb) with a morph-target weights animation. The ARKit names come from the
// server (/api/session, built from emodiffusion/blendshapes.py); nothing here spells them.

import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { parseEmotionTrack } from "./emotion_strip.js";

export class AnimationError extends Error {}

// Case-insensitive lookup of ARKit names (Apple's camelCase spelling is the canonical one).
export class NameBook {
  constructor(canonicalNames) {
    this.names = [...canonicalNames];
    this.byLower = new Map(this.names.map((n) => [n.toLowerCase(), n]));
  }

  canonical(name) {
    return typeof name === "string" ? this.byLower.get(name.trim().toLowerCase()) ?? null : null;
  }
}

export class Animation {
  // names: canonical names; columns: one Float32Array of values per name; times: seconds of each key.
  // emotion: the file's EmotionTrack (emotion_strip.js) or null.
  constructor({ label, names, columns, times, fps, kind, note = "", emotion = null }) {
    this.label = label;
    this.names = names;
    this.columns = new Map(names.map((n, i) => [n, columns[i]]));
    this.times = times;
    this.fps = fps;
    this.kind = kind;
    this.note = note;
    this.emotion = emotion;
  }

  get frameCount() {
    return this.times.length;
  }

  // The end of the last frame: its time plus one frame.
  get duration() {
    const n = this.times.length;
    return n === 0 ? 0 : this.times[n - 1] + 1 / this.fps;
  }

  has(name) {
    return this.columns.has(name);
  }

  // The frame shown at time t: the last key at or before t (a frame lasts until the next one).
  // Keys within 0.1 ms after t count as reached: GLB times are float32 (1.2 is 1.2000000477).
  frameAt(t) {
    const times = this.times;
    if (t <= times[0]) return 0;
    let lo = 0;
    let hi = times.length - 1;
    while (lo < hi) {
      const mid = (lo + hi + 1) >> 1;
      if (times[mid] <= t + 1e-4) lo = mid;
      else hi = mid - 1;
    }
    return lo;
  }

  value(name, frame) {
    const column = this.columns.get(name);
    return column === undefined ? 0 : column[frame];
  }
}

function fail(label, message) {
  throw new AnimationError(`${label}: ${message}`);
}

// Names as given -> canonical names, refusing unknown and duplicated ones.
function canonicalNames(rawNames, book, label, field) {
  const seen = new Map();
  return rawNames.map((raw, i) => {
    if (typeof raw !== "string") fail(label, `${field}[${i}] is ${JSON.stringify(raw)}; expected a blendshape name`);
    const name = book.canonical(raw);
    if (name === null) fail(label, `${field}[${i}] ${JSON.stringify(raw)} is not an ARKit blendshape name`);
    if (seen.has(name)) fail(label, `blendshape ${name} appears twice (${field}[${seen.get(name)}] and [${i}])`);
    seen.set(name, i);
    return name;
  });
}

// The project's ARKit JSON: {"names": [...], "fps": 25, "frames": [[one value per name], ...]}.
export function parseArkitJson(text, label, book) {
  let doc;
  try {
    doc = JSON.parse(text);
  } catch (err) {
    fail(label, `not valid JSON (${err.message})`);
  }
  if (doc === null || typeof doc !== "object" || Array.isArray(doc)) {
    fail(label, 'expected an ARKit JSON object {"names": [...], "fps": 25, "frames": [[...], ...]}');
  }
  for (const key of ["names", "fps", "frames"]) {
    if (!(key in doc)) fail(label, `no field "${key}"; expected {"names": [...], "fps": 25, "frames": [[...], ...]}`);
  }
  if (!Array.isArray(doc.names) || doc.names.length === 0) fail(label, 'field "names" must be a non-empty list');
  const names = canonicalNames(doc.names, book, label, "names");
  const fps = doc.fps;
  if (typeof fps !== "number" || !Number.isFinite(fps) || fps <= 0) {
    fail(label, `field "fps" is ${JSON.stringify(fps)}; expected a positive number`);
  }
  if (!Array.isArray(doc.frames) || doc.frames.length === 0) fail(label, 'field "frames" must be a non-empty list');
  const count = doc.frames.length;
  const columns = names.map(() => new Float32Array(count));
  doc.frames.forEach((row, i) => {
    if (!Array.isArray(row) || row.length !== names.length) {
      const got = Array.isArray(row) ? `${row.length} values` : JSON.stringify(row);
      fail(label, `frames[${i}] has ${got}; expected ${names.length} numbers (one per name)`);
    }
    row.forEach((v, j) => {
      if (typeof v !== "number" || !Number.isFinite(v)) {
        fail(label, `frames[${i}][${j}] (${names[j]}) is ${JSON.stringify(v)}; expected a number`);
      }
      columns[j][i] = v;
    });
  });
  const times = Float64Array.from({ length: count }, (_, i) => i / fps);
  const emotion = "emotion" in doc ? parseEmotionTrack(doc.emotion, (message) => fail(label, message)) : null;
  return new Animation({ label, names, columns, times, fps, kind: "arkit-json", emotion });
}

const INFLUENCES = ".morphTargetInfluences";

// A GLB: its first animation's morph-weight track on a mesh whose targets carry ARKit names.
// Returns { animation, scene } (the scene can serve as the head).
export async function parseGlb(buffer, label, book) {
  let gltf;
  try {
    gltf = await new GLTFLoader().parseAsync(buffer, "");
  } catch (err) {
    fail(label, `not a readable glTF binary (${err.message ?? err})`);
  }
  const candidates = [];
  for (const clip of gltf.animations) {
    for (const track of clip.tracks) {
      if (!track.name.endsWith(INFLUENCES)) continue;
      const objectName = track.name.slice(0, -INFLUENCES.length);
      const mesh = gltf.scene.getObjectByName(objectName) ?? gltf.scene.getObjectByProperty("uuid", objectName);
      if (mesh?.morphTargetDictionary) candidates.push({ clip, track, mesh });
    }
  }
  if (candidates.length === 0) {
    fail(label, "has no morph-target weights animation (an animation channel with path \"weights\")");
  }
  // The track whose mesh carries the most ARKit-named targets (heads often add teeth or eyes).
  const arkitTargets = (mesh) => Object.keys(mesh.morphTargetDictionary).filter((n) => book.canonical(n));
  candidates.sort((a, b) => arkitTargets(b.mesh).length - arkitTargets(a.mesh).length);
  const { clip, track, mesh } = candidates[0];
  const matched = arkitTargets(mesh);
  if (matched.length === 0) {
    const some = Object.keys(mesh.morphTargetDictionary).slice(0, 5).join(", ");
    fail(label, `the animated mesh's morph targets carry no ARKit names (it has: ${some || "none"})`);
  }
  const names = canonicalNames(matched, book, label, "targetNames");
  // Evaluate the track at its own key times (any interpolation: LINEAR, STEP or CUBICSPLINE).
  const times = Float64Array.from(track.times);
  const interpolant = track.createInterpolant();
  const columns = names.map(() => new Float32Array(times.length));
  const slots = matched.map((raw) => mesh.morphTargetDictionary[raw]);
  times.forEach((t, i) => {
    const weights = interpolant.evaluate(t);
    slots.forEach((slot, j) => {
      columns[j][i] = weights[slot];
    });
  });
  const steps = [];
  for (let i = 1; i < times.length; i++) steps.push(times[i] - times[i - 1]);
  steps.sort((a, b) => a - b);
  const fps = steps.length > 0 ? Math.round(1000 / steps[steps.length >> 1]) / 1000 : 25;
  const unmatched = Object.keys(mesh.morphTargetDictionary).length - matched.length;
  const note = `${clip.name || "animation"}${unmatched ? `; ${unmatched} non-ARKit targets ignored` : ""}`;
  const animation = new Animation({ label, names, columns, times, fps, kind: "glb", note });
  return { animation, scene: gltf.scene };
}

// A file the user picked, or bytes fetched from the server, by its name's suffix.
export async function parseAnimationBytes(buffer, label, book) {
  const lower = label.toLowerCase();
  if (lower.endsWith(".glb")) return parseGlb(buffer, label, book);
  if (lower.endsWith(".json") || lower.endsWith(".npy") || lower.endsWith(".npz") || lower.endsWith(".csv")) {
    // The server converts .npy/.npz/.csv to ARKit JSON; a picked file must already be JSON.
    const isServerConverted = !lower.endsWith(".json");
    const text = new TextDecoder().decode(buffer);
    if (isServerConverted && !text.trimStart().startsWith("{")) {
      fail(label, "the page reads ARKit JSON and .glb; open other formats with `emodiffusion view FILE`");
    }
    return { animation: parseArkitJson(text, label, book), scene: null };
  }
  fail(label, "unknown file type; the page reads ARKit JSON (.json) and glTF binary (.glb)");
}
