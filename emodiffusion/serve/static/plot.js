// A canvas plot of chosen channels over the whole clip, with a playhead; click or drag to seek.
// The curves are drawn once into an offscreen canvas when the data or the channels change; each
// frame only copies it and draws the playhead.

const PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22"];
// Shared with the emotion strip, which draws on the same time axis.
export const MARGIN = { left: 34, right: 8, top: 8, bottom: 18 };

export class CurvePlot {
  constructor(canvas, onSeek) {
    this.canvas = canvas;
    this.onSeek = onSeek;
    this.series = []; // [{animation, dashed, label}]
    this.channels = [];
    this.duration = 1;
    this.time = 0;
    this.layer = document.createElement("canvas");
    this.dirty = true;
    let dragging = false;
    const seekAt = (event) => {
      const rect = canvas.getBoundingClientRect();
      const x = event.clientX - rect.left - MARGIN.left;
      const width = rect.width - MARGIN.left - MARGIN.right;
      this.onSeek(Math.max(0, Math.min(1, x / width)) * this.duration);
    };
    canvas.addEventListener("pointerdown", (event) => {
      dragging = true;
      canvas.setPointerCapture(event.pointerId);
      seekAt(event);
    });
    canvas.addEventListener("pointermove", (event) => dragging && seekAt(event));
    canvas.addEventListener("pointerup", () => (dragging = false));
    new ResizeObserver(() => (this.dirty = true)).observe(canvas);
  }

  colorOf(name) {
    const i = this.channels.indexOf(name);
    return i < 0 ? null : PALETTE[i % PALETTE.length];
  }

  // series: the loaded animations (the second drawn dashed); channels: names to draw.
  setData(series, channels, duration) {
    this.series = series;
    this.channels = channels;
    this.duration = Math.max(duration, 1e-3);
    this.dirty = true;
  }

  _range() {
    // 0..1 unless a curve leaves it (real captures overshoot a little).
    let lo = 0;
    let hi = 1;
    for (const { animation } of this.series) {
      for (const name of this.channels) {
        if (!animation.has(name)) continue;
        for (const v of animation.columns.get(name)) {
          if (v < lo) lo = v;
          if (v > hi) hi = v;
        }
      }
    }
    return [lo, hi];
  }

  _redrawLayer() {
    const dpr = window.devicePixelRatio || 1;
    const { width, height } = this.canvas.getBoundingClientRect();
    this.layer.width = this.canvas.width = Math.max(1, Math.round(width * dpr));
    this.layer.height = this.canvas.height = Math.max(1, Math.round(height * dpr));
    const ctx = this.layer.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, width, height);
    const plotW = width - MARGIN.left - MARGIN.right;
    const plotH = height - MARGIN.top - MARGIN.bottom;
    const [lo, hi] = this._range();
    const x = (t) => MARGIN.left + (t / this.duration) * plotW;
    const y = (v) => MARGIN.top + (1 - (v - lo) / (hi - lo)) * plotH;
    // Axes: value gridlines at 0, 0.5, 1 and a time tick each second (or each 10 s when long).
    ctx.strokeStyle = "#ddd";
    ctx.fillStyle = "#666";
    ctx.font = "10px sans-serif";
    ctx.lineWidth = 1;
    for (const v of [0, 0.5, 1]) {
      ctx.beginPath();
      ctx.moveTo(MARGIN.left, y(v));
      ctx.lineTo(MARGIN.left + plotW, y(v));
      ctx.stroke();
      ctx.fillText(v.toFixed(1), 4, y(v) + 3);
    }
    const step = this.duration > 30 ? 10 : 1;
    for (let t = 0; t <= this.duration; t += step) {
      ctx.fillText(`${t}s`, x(t) - 6, height - 4);
    }
    for (const { animation, dashed } of this.series) {
      ctx.setLineDash(dashed ? [5, 4] : []);
      ctx.lineWidth = 1.5;
      for (const name of this.channels) {
        if (!animation.has(name)) continue;
        const values = animation.columns.get(name);
        const times = animation.times;
        ctx.strokeStyle = this.colorOf(name);
        ctx.beginPath();
        for (let i = 0; i < values.length; i++) {
          if (i === 0) ctx.moveTo(x(times[i]), y(values[i]));
          else ctx.lineTo(x(times[i]), y(values[i]));
        }
        ctx.stroke();
      }
    }
    ctx.setLineDash([]);
    if (this.series.length > 1) this._legend(ctx, width);
    this.dirty = false;
  }

  // Which line style is which animation (solid, dashed), at the top right.
  _legend(ctx, width) {
    let x = width - MARGIN.right - 8;
    ctx.strokeStyle = "#333";
    ctx.fillStyle = "#333";
    ctx.textAlign = "right";
    for (const { dashed, label } of [...this.series].reverse()) {
      ctx.fillText(label, x, MARGIN.top + 10);
      x -= ctx.measureText(label).width + 4;
      ctx.setLineDash(dashed ? [5, 4] : []);
      ctx.beginPath();
      ctx.moveTo(x - 24, MARGIN.top + 6);
      ctx.lineTo(x, MARGIN.top + 6);
      ctx.stroke();
      x -= 36;
    }
    ctx.setLineDash([]);
    ctx.textAlign = "left";
  }

  draw(time) {
    if (this.dirty) this._redrawLayer();
    const ctx = this.canvas.getContext("2d");
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.clearRect(0, 0, this.canvas.width, this.canvas.height);
    ctx.drawImage(this.layer, 0, 0);
    const dpr = window.devicePixelRatio || 1;
    const width = this.canvas.width / dpr;
    const plotW = width - MARGIN.left - MARGIN.right;
    const px = (MARGIN.left + (Math.min(time, this.duration) / this.duration) * plotW) * dpr;
    ctx.strokeStyle = "#000";
    ctx.lineWidth = dpr;
    ctx.beginPath();
    ctx.moveTo(px, MARGIN.top * dpr);
    ctx.lineTo(px, this.canvas.height - MARGIN.bottom * dpr);
    ctx.stroke();
  }
}
