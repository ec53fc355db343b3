// The viewer's controls: buttons, the time slider, file pickers, keys and drag and drop. They act
// on the viewer through ``v`` (its state, clock and loaders: viewer.js builds it).

const $ = (selector) => document.querySelector(selector);

function togglePlay(v) {
  const { clock, report } = v;
  if (clock.playing) clock.pause();
  else clock.play().catch((err) => report("error", `cannot play: ${err.message}`));
}

function stepFrames(v, count) {
  const { clock, state } = v;
  const fps = state.slots[0].animation?.fps ?? 25;
  clock.pause();
  clock.seek(clock.now() + count / fps + 1e-6);
}

export function wireControls(v) {
  const { state, clock, update, loadAudio, loadHead, loadAnimation, animationsChanged, refreshHead, setEnabled } = v;
  $("#play").addEventListener("click", () => togglePlay(v));
  $("#audio").addEventListener("clockchange", () => {
    $("#play").textContent = clock.playing ? "Pause" : "Play";
  });
  for (const event of ["play", "pause", "ended"]) {
    $("#audio").addEventListener(event, () => ($("#play").textContent = clock.playing ? "Pause" : "Play"));
  }
  const slider = $("#time-slider");
  slider.addEventListener("pointerdown", () => v.setScrubbing(true));
  slider.addEventListener("pointerup", () => v.setScrubbing(false));
  slider.addEventListener("input", () => {
    clock.seek(Number(slider.value));
    update();
  });
  slider.addEventListener("change", () => v.setScrubbing(false));
  $("#file-a").addEventListener("change", (e) => pickAnimation(v, 0, e.target));
  $("#file-b").addEventListener("change", (e) => pickAnimation(v, 1, e.target));
  $("#file-audio").addEventListener("change", (e) => {
    const file = e.target.files[0];
    if (file) loadAudio(URL.createObjectURL(file), file.name);
  });
  $("#file-head").addEventListener("change", async (e) => {
    const file = e.target.files[0];
    if (file) await loadHead(await file.arrayBuffer(), file.name);
  });
  $("#compare").addEventListener("change", (e) => {
    state.compare = e.target.checked;
    animationsChanged();
  });
  $("#blind").addEventListener("change", (e) => {
    state.blind = e.target.checked;
    state.swapped = state.blind && Math.random() < 0.5; // a fresh coin toss each time
    state.revealed = false;
    $("#reveal").disabled = !state.blind;
    animationsChanged();
  });
  $("#reveal").addEventListener("click", () => {
    state.revealed = true;
    animationsChanged();
  });
  $("#head-mode").addEventListener("change", async (e) => {
    state.headMode = e.target.value;
    await Promise.all([refreshHead(0), refreshHead(1)]);
  });
  const names = state.book.names;
  const upper = new Set(state.session.blendshapes.upper);
  $("#all-on").addEventListener("click", () => setEnabled(names, true));
  $("#all-off").addEventListener("click", () => setEnabled(names, false));
  $("#upper-only").addEventListener("click", () => {
    setEnabled(names, false);
    setEnabled(names.filter((n) => upper.has(n)), true);
  });
  $("#mouth-only").addEventListener("click", () => {
    setEnabled(names, false);
    setEnabled(names.filter((n) => !upper.has(n)), true);
  });
  $("#clear-plot").addEventListener("click", () => {
    state.plotted = [];
    animationsChanged();
  });
  document.addEventListener("keydown", (event) => {
    if (event.target.closest("input, select, button, textarea")) return;
    if (event.code === "Space") togglePlay(v);
    else if (event.code === "ArrowRight") stepFrames(v, 1);
    else if (event.code === "ArrowLeft") stepFrames(v, -1);
    else return;
    event.preventDefault();
  });
  document.addEventListener("dragover", (event) => event.preventDefault());
  document.addEventListener("drop", (event) => {
    event.preventDefault();
    for (const file of event.dataTransfer.files) {
      if (file.type.startsWith("audio/") || file.type.startsWith("video/")) loadAudio(URL.createObjectURL(file), file.name);
      else file.arrayBuffer().then((buffer) => loadAnimation(state.slots[0].animation ? 1 : 0, buffer, file.name));
    }
  });
}

async function pickAnimation(v, index, input) {
  const file = input.files[0];
  if (file) await v.loadAnimation(index, await file.arrayBuffer(), file.name);
}
