// The viewer page: load an animation (and a second one to compare) and an audio file, play,
// pause and scrub in sync with the audio, switch channels on and off, plot their curves.
// window.viewerState tells what the page shows now (tests and the console read it).

import { NameBook, parseAnimationBytes } from "./animation.js";
import { ChannelTable } from "./channels.js";
import { PlaybackClock } from "./clock.js";
import { MorphHead, ProceduralHead } from "./heads.js";
import { Pane } from "./pane.js";
import { CurvePlot } from "./plot.js";
import { EmotionStrip } from "./emotion_strip.js";
import { wireControls } from "./controls.js";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";

const $ = (selector) => document.querySelector(selector);
const DEFAULT_PLOT = ["jawOpen", "browInnerUp"];
const SLOT_LETTERS = ["A", "B"];

const state = {
  book: null,
  session: null,
  slots: [{ animation: null, scene: null }, { animation: null, scene: null }],
  enabled: new Map(),
  plotted: [],
  headGlb: null, // ArrayBuffer of the built-in head (or the user's head GLB), when there is one
  headName: null, // the user's head file, null for the built-in head
  headMode: "auto",
  compare: true,
  blind: false,
  swapped: false,
  revealed: false,
  audioName: null,
  errors: [],
  warnings: [],
  loads: 0,
  ready: false,
  version: 0, // bumped whenever what the faces show changes other than by time
};

const clock = new PlaybackClock($("#audio"));
const panes = [new Pane($("#pane-a")), new Pane($("#pane-b"))];
const plot = new CurvePlot($("#plot"), (t) => clock.seek(t));
const emotionStrip = new EmotionStrip($("#emotion-strip"), (t) => clock.seek(t));
let channelTable = null; // built once the names arrive from the server

function report(kind, message) {
  const list = kind === "error" ? state.errors : state.warnings;
  list.push(message);
  const item = document.createElement("li");
  item.className = kind;
  item.textContent = message;
  $("#messages").append(item);
  if (kind === "error") console.error(message);
}

// --- heads ------------------------------------------------------------------------------

// The server's built-in head, or a head GLB the user gave (--head or the page's head input).
async function headFromGlb(buffer, kind, label) {
  let gltf;
  try {
    gltf = await new GLTFLoader().parseAsync(buffer, "");
  } catch (err) {
    throw new Error(`${label}: not a readable glTF binary (${err.message ?? err})`);
  }
  const head = new MorphHead(gltf.scene, state.book, kind);
  if (head.names.length === 0) throw new Error(`${label}: no morph targets with ARKit names`);
  return head;
}

async function builtinHead() {
  if (state.headGlb === null) return null;
  return headFromGlb(state.headGlb, state.headName ? "custom" : "builtin", state.headName ?? "built-in head");
}

// What a picker shows: the file loaded into its slot, from the page or from the command line.
function showChosen(slot, name) {
  $(`#chosen-${slot}`).textContent = name;
}

async function loadHead(buffer, name) {
  try {
    await headFromGlb(buffer, "custom", name); // check before replacing the current head
    state.headGlb = buffer;
    state.headName = name;
    showChosen("head", name);
    if (state.headMode === "simple") $("#head-mode").value = state.headMode = "builtin";
    await Promise.all([refreshHead(0), refreshHead(1)]);
    state.version += 1;
    state.loads += 1;
  } catch (err) {
    report("error", err.message);
  }
}

async function refreshHead(index) {
  const slot = state.slots[index];
  let head = null;
  if (state.headMode === "auto" && slot.scene) {
    head = new MorphHead(slot.scene, state.book, "file");
  }
  if (head === null && state.headMode !== "simple") {
    try {
      head = await builtinHead();
    } catch (err) {
      report("warning", `${err.message}; showing the simple face`);
      state.headGlb = null;
    }
  }
  panes[index].setHead(head ?? new ProceduralHead());
}

// --- loading ----------------------------------------------------------------------------

async function loadAnimation(index, buffer, label, note = "") {
  try {
    const { animation, scene } = await parseAnimationBytes(buffer, label, state.book);
    if (note) animation.note = note;
    state.slots[index] = { animation, scene };
    showChosen(index === 0 ? "a" : "b", label);
    await refreshHead(index);
    animationsChanged();
    state.loads += 1;
  } catch (err) {
    report("error", err.message);
  }
}

async function loadAudio(url, name) {
  try {
    await clock.setAudio(url);
    state.audioName = name;
    showChosen("audio", name);
    animationsChanged();
    state.loads += 1;
  } catch (err) {
    report("error", `${name}: ${err.message}`);
  }
}

async function fetchBytes(url) {
  const response = await fetch(url);
  if (!response.ok) throw new Error(`${url}: ${response.status} ${await response.text()}`);
  return response.arrayBuffer();
}

function loadedSlots() {
  return state.slots.map((slot, index) => ({ ...slot, index })).filter((slot) => slot.animation);
}

function slotLabel(index) {
  if (state.blind && !state.revealed) return shortLabel(index);
  const animation = state.slots[index].animation;
  return animation ? `${SLOT_LETTERS[index]}: ${animation.label}` : SLOT_LETTERS[index];
}

// "A"/"B", or "Left"/"Right" while blind A/B hides which file is which.
function shortLabel(index) {
  if (state.blind && !state.revealed) return (index === 0) !== state.swapped ? "Left" : "Right";
  return SLOT_LETTERS[index];
}

function animationsChanged() {
  state.version += 1;
  const loaded = loadedSlots();
  clock.animationDuration = Math.max(0, ...loaded.map((slot) => slot.animation.duration));
  const showB = Boolean(state.slots[1].animation) && state.compare;
  $("#pane-b").hidden = !showB;
  $("#panes").classList.toggle("compare", showB);
  panes.forEach((pane, index) => {
    pane.setLabel(slotLabel(index));
    pane.container.style.order = state.blind && state.swapped ? String(2 - index) : String(index + 1);
    pane.resize();
  });
  const series = loaded.filter((slot) => slot.index === 0 || showB)
    .map((slot) => ({ animation: slot.animation, dashed: slot.index === 1, label: shortLabel(slot.index) }));
  plot.setData(series, state.plotted, clock.duration);
  emotionStrip.setTrack(state.slots[0].animation?.emotion ?? null, clock.duration); // A's track
  updateChannelTable();
  describeFiles(loaded);
}

function describeFiles(loaded) {
  const parts = loaded.map(({ animation, index }) => {
    const what = `${animation.frameCount} frames at ${animation.fps} fps, ${animation.duration.toFixed(2)} s`;
    const hidden = state.blind && !state.revealed;
    const name = hidden ? shortLabel(index) : `${SLOT_LETTERS[index]} ${animation.label}`;
    return `${name}: ${what}${!hidden && animation.note ? ` (${animation.note})` : ""}`;
  });
  if (clock.hasAudio) parts.push(`audio ${state.audioName}: ${clock.audioDuration.toFixed(2)} s`);
  $("#file-info").textContent = parts.join(" · ") || "No animation loaded.";
  const longest = Math.max(0, ...loaded.map((slot) => slot.animation.duration));
  const gap = Math.abs(clock.audioDuration - longest);
  $("#length-warning").textContent = clock.hasAudio && loaded.length && gap > 0.5
    ? `The audio and the animation differ in length by ${gap.toFixed(2)} s: is this the right pair?` : "";
}

// --- channels ---------------------------------------------------------------------------

function setEnabled(names, on) {
  state.version += 1;
  for (const name of names) {
    state.enabled.set(name, on);
    channelTable.setOn(name, on);
  }
}

function setPlotted(name, on) {
  state.plotted = state.plotted.filter((n) => n !== name);
  if (on) state.plotted.push(name);
  animationsChanged();
}

function updateChannelTable() {
  const present = new Set(loadedSlots().flatMap((slot) => slot.animation.names));
  const hidden = state.blind && !state.revealed;
  const headers = hidden ? (state.swapped ? ["R", "L"] : ["L", "R"]) : ["A", "B"];
  channelTable.refresh(present, state.plotted, (name) => plot.colorOf(name), headers);
}

// --- the frame loop -----------------------------------------------------------------------

function influencesAt(animation, frame) {
  const out = new Map();
  for (const name of state.book.names) {
    const value = animation && animation.has(name) ? animation.value(name, frame) : 0;
    out.set(name, state.enabled.get(name) ? value : 0);
  }
  return out;
}

let lastTableKey = null;
let lastPlotTime = null;
let scrubbing = false;

function update() {
  if (!state.ready) return;
  const time = clock.now();
  const paneStates = state.slots.map((slot, index) => {
    const pane = panes[index];
    const visible = !pane.container.hidden;
    const frame = slot.animation ? slot.animation.frameAt(time) : 0;
    pane.frame = frame;
    // Render only when what the face shows changed: software WebGL is slow on small machines.
    const key = `${frame}|${state.version}`;
    if (visible && (key !== pane.renderedKey || pane.needsRender)) {
      pane.head.apply(influencesAt(slot.animation, frame));
      pane.render();
      pane.renderedKey = key;
    }
    return {
      label: slot.animation?.label ?? null,
      kind: slot.animation?.kind ?? null,
      fps: slot.animation?.fps ?? null,
      frameCount: slot.animation?.frameCount ?? 0,
      frame,
      visible,
      side: state.blind && state.swapped ? ["right", "left"][index] : ["left", "right"][index],
      head: pane.head.kind,
      influences: pane.head.read(),
    };
  });
  const duration = clock.duration;
  if (!scrubbing) {
    $("#time-slider").max = String(duration);
    $("#time-slider").value = String(time);
  }
  const first = state.slots[0].animation;
  $("#time-label").textContent = `${time.toFixed(2)} / ${duration.toFixed(2)} s` +
    (first ? ` · frame ${paneStates[0].frame + 1}/${first.frameCount}` : "");
  if (time !== lastPlotTime || plot.dirty) {
    plot.draw(time);
    lastPlotTime = time;
  }
  const emotion = emotionStrip.draw(time);
  const tableKey = `${paneStates[0].frame}|${paneStates[1].frame}|${state.version}`;
  if (tableKey !== lastTableKey) {
    lastTableKey = tableKey;
    channelTable.showValues(paneStates.map((pane, index) => (name) =>
      state.slots[index].animation?.has(name) ? pane.influences[name] : undefined));
  }
  window.viewerState = {
    ready: true,
    time,
    duration,
    playing: clock.playing,
    hasAudio: clock.hasAudio,
    frame: paneStates[0].frame,
    influences: paneStates[0].influences,
    panes: paneStates,
    compare: paneStates[1].visible,
    blind: state.blind,
    enabled: Object.fromEntries(state.enabled),
    plotted: [...state.plotted],
    emotion, // A's emotion at this time, null without a track
    errors: [...state.errors],
    warnings: [...state.warnings],
    loads: state.loads,
  };
}

function loop() {
  update();
  requestAnimationFrame(loop);
}

// --- controls (controls.js) ----------------------------------------------------------------

const controlsView = {
  state, clock, update, loadAudio, loadHead, loadAnimation, animationsChanged, refreshHead, setEnabled, report,
  setScrubbing: (on) => (scrubbing = on),
};

// --- start --------------------------------------------------------------------------------

async function start() {
  try {
    const response = await fetch("/api/session");
    state.session = await response.json();
  } catch (err) {
    report("error", `cannot reach the viewer server (${err.message}); is \`emodiffusion view\` running?`);
    return;
  }
  const session = state.session;
  state.book = new NameBook(session.blendshapes.apple52);
  for (const name of state.book.names) state.enabled.set(name, true);
  state.plotted = DEFAULT_PLOT.map((n) => state.book.canonical(n)).filter(Boolean);
  channelTable = new ChannelTable($("#channels"), state.book.names, new Set(session.blendshapes.upper),
    { onToggle: setEnabled, onPlot: setPlotted });
  wireControls(controlsView);
  if (session.head) {
    try {
      state.headGlb = await fetchBytes(session.head.url);
      state.headName = session.head.name;
      showChosen("head", session.head.name || "built-in");
    } catch (err) {
      report("warning", `built-in head: ${err.message}; showing the simple face`);
    }
  }
  await Promise.all([refreshHead(0), refreshHead(1)]);
  for (const [index, role] of [[0, "animation"], [1, "compare"]]) {
    const entry = session[role];
    if (entry) {
      try {
        await loadAnimation(index, await fetchBytes(entry.url), entry.name, entry.note);
      } catch (err) {
        report("error", `${entry.name}: ${err.message}`);
      }
    }
  }
  if (session.audio) {
    try {
      const blob = new Blob([await fetchBytes(session.audio.url)]);
      await loadAudio(URL.createObjectURL(blob), session.audio.name);
    } catch (err) {
      report("error", `${session.audio.name}: ${err.message}`);
    }
  }
  animationsChanged();
  state.ready = true;
  loop();
}

window.viewer = { seek: (t) => clock.seek(t), play: () => clock.play(), pause: () => clock.pause(), state };
start();
