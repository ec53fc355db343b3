// The service's page (GET / of `emodiffusion serve`): send speech from a file or the microphone
// to POST /v1/animate and load the answer into the viewer, as if its file inputs were used.
// window.liveState tells what happened (the browser test reads it).

const $ = (selector) => document.querySelector(selector);
const liveState = { status: "idle", frames: 0, error: null, requests: 0 };
window.liveState = liveState;

function say(text, status) {
  $("#live-status").textContent = text;
  if (status) liveState.status = status;
}

// Hand a file to one of the viewer's inputs: the viewer loads it through its own change handler.
function giveToInput(selector, file) {
  const transfer = new DataTransfer();
  transfer.items.add(file);
  const input = $(selector);
  input.files = transfer.files;
  input.dispatchEvent(new Event("change"));
}

async function animate(blob, name) {
  liveState.requests += 1;
  say(`animating ${name}...`, "working");
  const form = new FormData();
  form.append("audio", blob, name);
  form.append("format", "arkit-json");
  try {
    const response = await fetch("/v1/animate", { method: "POST", body: form });
    if (!response.ok) {
      const detail = (await response.json().catch(() => ({}))).detail || response.statusText;
      throw new Error(`${response.status}: ${typeof detail === "string" ? detail : JSON.stringify(detail)}`);
    }
    const text = await response.text();
    liveState.frames = JSON.parse(text).frames.length;
    giveToInput("#file-a", new File([text], name.replace(/\.[^.]*$/, "") + ".json", { type: "application/json" }));
    giveToInput("#file-audio", new File([blob], name, { type: blob.type || "audio/wav" }));
    say(`${name}: ${liveState.frames} frames; press Play`, "done");
  } catch (err) {
    liveState.error = err.message;
    say(`${name}: ${err.message}`, "error");
  }
}

$("#live-file").addEventListener("change", (e) => {
  const file = e.target.files[0];
  if (file) animate(file, file.name);
});

let recorder = null;
$("#live-record").addEventListener("click", async () => {
  if (recorder) {
    recorder.stop();
    return;
  }
  try {
    const stream = await navigator.mediaDevices.getUserMedia({ audio: true });
    const chunks = [];
    recorder = new MediaRecorder(stream);
    recorder.ondataavailable = (e) => chunks.push(e.data);
    recorder.onstop = () => {
      stream.getTracks().forEach((t) => t.stop());
      recorder = null;
      $("#live-record").textContent = "Record";
      const type = chunks[0]?.type || "audio/webm";
      animate(new Blob(chunks, { type }), type.includes("ogg") ? "recording.ogg" : "recording.webm");
    };
    recorder.start();
    $("#live-record").textContent = "Stop";
    say("recording... press Stop when done", "recording");
  } catch (err) {
    liveState.error = err.message;
    say(`microphone: ${err.message}`, "error");
  }
});
