// The emotion track of an ARKit JSON ("emotion": {names, times, probabilities, intensity};
// docs/exports.md) and the strip under the curve plot that shows it: a band per stretch coloured
// by the most probable emotion, as tall as the intensity, on the plot's time axis with its cursor.

import { MARGIN } from "./plot.js";

// One colour per emotion name (the file names its nine emotions; unknown names get grey).
const COLORS = {
  neutral: "#9e9e9e", angry: "#d62728", doubtful: "#8c564b", surprised: "#ff7f0e", happy: "#f2c12e",
  sad: "#1f77b4", scared: "#9467bd", serious: "#2f4f4f", proud: "#2ca02c",
};

export class EmotionTrack {
  constructor({ names, times, probabilities, intensity }) {
    this.names = names;
    this.times = times;
    this.intensity = intensity;
    // The most probable emotion of each window (ties: the first in the file's order).
    this.leading = probabilities.map((row) => row.indexOf(Math.max(...row)));
    this.probabilities = probabilities;
  }

  // The window whose centre is nearest to t.
  windowAt(t) {
    const times = this.times;
    let lo = 0;
    let hi = times.length - 1;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (t > (times[mid] + times[mid + 1]) / 2) lo = mid + 1;
      else hi = mid;
    }
    return lo;
  }

  at(t) {
    const i = this.windowAt(t);
    const lead = this.leading[i];
    return { name: this.names[lead], probability: this.probabilities[i][lead], intensity: this.intensity[i] };
  }
}

// doc.emotion of an ARKit JSON -> EmotionTrack; a malformed track fails naming the field.
export function parseEmotionTrack(raw, fail) {
  const where = (field) => `field "emotion.${field}"`;
  if (raw === null || typeof raw !== "object" || Array.isArray(raw)) {
    fail('field "emotion" must be an object {"names", "times", "probabilities", "intensity"}');
  }
  for (const key of ["names", "times", "probabilities", "intensity"]) {
    if (!Array.isArray(raw[key])) fail(`${where(key)} is missing or not a list`);
  }
  const { names, times, probabilities, intensity } = raw;
  if (names.length === 0 || names.some((n) => typeof n !== "string")) fail(`${where("names")} must list emotion names`);
  const n = times.length;
  if (n === 0) fail(`${where("times")} is empty; expected one time per window`);
  if (probabilities.length !== n || intensity.length !== n) {
    fail(`emotion track lengths differ: times ${n}, probabilities ${probabilities.length}, intensity ${intensity.length}`);
  }
  const isNum = (v) => typeof v === "number" && Number.isFinite(v);
  times.forEach((t, i) => {
    if (!isNum(t) || (i > 0 && t <= times[i - 1])) fail(`${where(`times[${i}]`)} is ${JSON.stringify(t)}; expected increasing seconds`);
  });
  probabilities.forEach((row, i) => {
    if (!Array.isArray(row) || row.length !== names.length || !row.every(isNum)) {
      fail(`${where(`probabilities[${i}]`)} must be ${names.length} numbers (one per name)`);
    }
  });
  intensity.forEach((v, i) => isNum(v) || fail(`${where(`intensity[${i}]`)} is ${JSON.stringify(v)}; expected a number`));
  return new EmotionTrack({ names: names.map((s) => s.toLowerCase()), times, probabilities, intensity });
}

export class EmotionStrip {
  // container: the strip's element (a canvas, a legend and a line of text inside); onSeek(t).
  constructor(container, onSeek) {
    this.container = container;
    this.canvas = container.querySelector("canvas");
    this.legend = container.querySelector(".emotion-legend");
    this.now = container.querySelector(".emotion-now");
    this.track = null;
    this.duration = 1;
    this.lastKey = null;
    this.canvas.addEventListener("pointerdown", (event) => {
      const rect = this.canvas.getBoundingClientRect();
      const width = rect.width - MARGIN.left - MARGIN.right;
      onSeek(Math.max(0, Math.min(1, (event.clientX - rect.left - MARGIN.left) / width)) * this.duration);
    });
    new ResizeObserver(() => (this.lastKey = null)).observe(this.canvas);
  }

  // track: an EmotionTrack or null (then the strip is hidden); duration: the plot's.
  setTrack(track, duration) {
    this.track = track;
    this.duration = Math.max(duration, 1e-3);
    this.container.hidden = !track;
    this.lastKey = null;
    this.legend.replaceChildren();
    if (!track) return;
    for (const index of new Set(track.leading)) {
      const item = document.createElement("span");
      const swatch = document.createElement("span");
      swatch.className = "swatch";
      swatch.style.background = COLORS[track.names[index]] ?? "#bbb";
      item.append(swatch, track.names[index]);
      this.legend.append(item);
    }
  }

  // The stretch of window i: from the midpoint with the window before to that with the next.
  _span(i) {
    const times = this.track.times;
    const start = i === 0 ? 0 : (times[i - 1] + times[i]) / 2;
    const end = i === times.length - 1 ? this.duration : (times[i] + times[i + 1]) / 2;
    return [start, Math.min(end, this.duration)];
  }

  draw(time) {
    if (!this.track) return null;
    const current = this.track.at(time);
    const { width, height } = this.canvas.getBoundingClientRect();
    const key = `${time}|${width}|${height}`;
    if (key !== this.lastKey) {
      this.lastKey = key;
      this._paint(time, width, height);
      this.container.dataset.emotion = current.name;
      this.now.textContent = `${current.name} ${current.probability.toFixed(2)} · intensity ${current.intensity.toFixed(2)}`;
    }
    return { name: current.name, probability: current.probability, intensity: current.intensity };
  }

  _paint(time, width, height) {
    const dpr = window.devicePixelRatio || 1;
    this.canvas.width = Math.max(1, Math.round(width * dpr));
    this.canvas.height = Math.max(1, Math.round(height * dpr));
    const ctx = this.canvas.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, width, height);
    const plotW = width - MARGIN.left - MARGIN.right;
    const x = (t) => MARGIN.left + (t / this.duration) * plotW;
    const top = 2;
    const bandH = height - 4;
    ctx.font = "10px sans-serif";
    ctx.textBaseline = "middle";
    const { names, leading, intensity } = this.track;
    for (let i = 0; i < leading.length; i++) {
      const [start, end] = this._span(i);
      if (end <= start) continue;
      const name = names[leading[i]];
      const h = bandH * Math.max(0, Math.min(1, intensity[i]));
      ctx.fillStyle = COLORS[name] ?? "#bbb";
      ctx.globalAlpha = 0.25; // the full height is faint, the intensity's share solid
      ctx.fillRect(x(start), top, x(end) - x(start), bandH);
      ctx.globalAlpha = 1;
      ctx.fillRect(x(start), top + bandH - h, x(end) - x(start), h);
      // The name at the start of each run of windows led by one emotion, where the run fits it.
      let last = i;
      while (last + 1 < leading.length && leading[last + 1] === leading[i]) last += 1;
      const runEnd = this._span(last)[1];
      if ((i === 0 || leading[i - 1] !== leading[i]) && ctx.measureText(name).width + 4 < x(runEnd) - x(start)) {
        ctx.fillStyle = "#111";
        ctx.fillText(name, x(start) + 2, top + bandH / 2);
      }
    }
    ctx.strokeStyle = "#000";
    ctx.beginPath();
    ctx.moveTo(x(time), 0);
    ctx.lineTo(x(time), height);
    ctx.stroke();
  }
}
