// cine3d review: the page's state, navigation, lists, timeline, edits and re-runs (views: view.js).
// Plain JavaScript, no build step, nothing fetched but from this server.
// Pixel convention (SPEC §2): (u, v) with the centre of the top-left pixel at (0, 0).
"use strict";

const TOKEN = document.body.dataset.token;
const CLIENT = sessionStorage.getItem("cine3d-client") || Math.random().toString(36).slice(2);
sessionStorage.setItem("cine3d-client", CLIENT);
const COLOURS = { detected: "#3fb950", predicted: "#d29922", manual: "#58a6ff", warn: "#f85149", reproj: "#e3b341" };
const $ = (id) => document.getElementById(id);

const state = {
  trial: null, lead: 0, frame: 0, selected: null, views: [], corrections: [],
  warnAnchors: [], busy: false,
};

// ---- server ----------------------------------------------------------------
function api(path, body) {
  const options = { headers: { "X-Review-Token": TOKEN } };
  if (body !== undefined) {
    options.method = "POST";
    options.headers["Content-Type"] = "application/json";
    options.body = JSON.stringify(body);
  }
  return fetch(path, options).then(async (response) => {
    const value = await response.json();
    if (!response.ok) throw new Error(value.error || response.statusText);
    return value;
  });
}

function say(text, error) {
  $("status").textContent = text;
  $("status").className = error ? "error" : "";
}

// ---- time and frames ---------------------------------------------------------
function nearestFrame(camera, time) {
  let best = null, distance = Infinity;
  camera.times.forEach((t, n) => {
    if (t !== null && Math.abs(t - time) < distance) { distance = Math.abs(t - time); best = n; }
  });
  return best;
}

function currentTime() { return state.trial.cameras[state.lead].times[state.frame]; }

function frameOf(index) {
  if (index === state.lead) return state.frame;
  const t = currentTime();
  const camera = state.trial.cameras[index];
  if (t === null) return null;
  const n = nearestFrame(camera, t);
  // a frame more than an interval away is not "the same time"
  const step = medianStep(camera);
  return n !== null && Math.abs(camera.times[n] - t) <= 0.75 * step ? n : null;
}

function medianStep(camera) {
  if (camera._step) return camera._step;
  const d = [];
  for (let i = 1; i < camera.times.length; i++) {
    if (camera.times[i] !== null && camera.times[i - 1] !== null) d.push(camera.times[i] - camera.times[i - 1]);
  }
  d.sort((a, b) => a - b);
  camera._step = d.length ? d[Math.floor(d.length / 2)] : 0.01;
  return camera._step;
}

function position(camera, target, n) {
  const track = camera.dense[target];
  return track && track[n] ? track[n] : null;
}

function prepare(trial) {
  for (const camera of trial.cameras) {
    camera.dense = {};
    for (const [target, t] of Object.entries(camera.tracks)) {
      const dense = new Array(camera.n_frames).fill(null);
      t.frame.forEach((n, i) => { dense[n] = { u: t.u[i], v: t.v[i], source: t.source[i] }; });
      camera.dense[target] = dense;
    }
    camera.doubtful = {};
    for (const target of trial.targets) camera.doubtful[target] = doubtfulFrames(trial, camera, target);
  }
  state.warnAnchors = trial.warnings.map((w, i) => ({ index: i, time: warningTime(trial, w) }))
    .filter((a) => a.time !== null).sort((a, b) => a.time - b.time);
}

function warningTime(trial, w) {
  if (w.times) return w.times[0];
  if (w.camera && w.frames.length) {
    const camera = trial.cameras.find((c) => c.name === w.camera);
    return camera ? camera.times[w.frames[0]] : null;
  }
  return null;
}

function nearestSample(times, time) {
  // index of the sample of sorted `times` nearest to `time` (binary search)
  let lo = 0, hi = times.length - 1;
  while (hi - lo > 1) { const mid = (lo + hi) >> 1; if (times[mid] <= time) lo = mid; else hi = mid; }
  return Math.abs(times[hi] - time) < Math.abs(times[lo] - time) ? hi : lo;
}

function doubtfulFrames(trial, camera, target) {
  // per frame: 1 where a WARNING names this target (and camera) at that frame or time,
  // or where its 3D rays miss each other by more than the report's limit
  const flags = new Uint8Array(camera.n_frames), points = trial.points3d;
  const residual = points && points.targets[target] ? points.targets[target].residual : null;
  const warnings = trial.warnings.filter((w) => w.target === target);
  for (let n = 0; n < camera.n_frames; n++) {
    const time = camera.times[n];
    if (residual && time !== null && points.time.length) {
      const i = nearestSample(points.time, time);
      if (Math.abs(points.time[i] - time) <= 0.02 && residual[i] !== null && residual[i] > trial.max_residual_px) flags[n] = 1;
    }
    for (const w of warnings) {
      if ((w.camera === camera.name && w.frames.includes(n)) ||
          (w.times && time !== null && time >= w.times[0] - 1e-6 && time <= w.times[1] + 1e-6)) flags[n] = 1;
    }
  }
  return flags;
}

function flagged(cameraName, target, n) {
  const camera = state.trial.cameras.find((c) => c.name === cameraName);
  return !!(camera.doubtful[target] && camera.doubtful[target][n]);
}

// ---- the rest of the page ----------------------------------------------------------
function setLead(index) {
  if (index === state.lead) return;
  const t = currentTime();
  state.lead = index;
  const n = t === null ? state.frame : nearestFrame(state.trial.cameras[index], t);
  state.frame = n === null ? 0 : n;
  render();
}

function go(n) {
  const camera = state.trial.cameras[state.lead];
  state.frame = Math.max(0, Math.min(camera.n_frames - 1, n));
  render();
}

function render() {
  const t = currentTime();
  $("clock").textContent = t === null ? "t = unread" : `t = ${t.toFixed(4)} s`;
  state.views.forEach((view, i) => {
    view.element.classList.toggle("lead", i === state.lead);
    view.show(frameOf(i));
  });
  updateEpipolar();
  drawTimeline();
  drawResidual();
}

function updateEpipolar() {
  for (const view of state.views) view.lines = {};
  if (!state.selected) return;
  state.views.forEach((view, i) => {
    const n = frameOf(i);
    const p = n === null ? null : position(view.camera, state.selected, n);
    if (!p || p.u === null) return;
    api(`/api/epipolar?camera=${encodeURIComponent(view.camera.name)}&u=${p.u}&v=${p.v}`).then((lines) => {
      for (const other of state.views) {
        if (other !== view && lines[other.camera.name]) { other.lines[view.camera.name] = lines[other.camera.name]; other.draw(); }
      }
    });
  });
}

function select(target) {
  state.selected = state.selected === target ? null : target;
  for (const li of document.querySelectorAll("#targets li, #controls li")) li.classList.toggle("selected", li.dataset.name === state.selected);
  render();
}

function listTargets() {
  const fill = (id, names) => {
    $(id).innerHTML = "";
    names.forEach((name, i) => {
      const li = document.createElement("li");
      li.textContent = id === "targets" && i < 9 ? `${name}` : name;
      li.title = id === "targets" && i < 9 ? `select (${i + 1})` : "select";
      li.dataset.name = name; li.classList.toggle("selected", name === state.selected);
      li.addEventListener("click", () => select(name));
      $(id).appendChild(li);
    });
  };
  fill("targets", state.trial.targets);
  fill("controls", state.trial.control_point_names);
  $("warnings").innerHTML = "";
  state.trial.warnings.forEach((w) => {
    const li = document.createElement("li");
    li.textContent = w.text;
    li.addEventListener("click", () => {
      const t = warningTime(state.trial, w);
      if (w.target && state.trial.targets.includes(w.target)) { state.selected = null; select(w.target); }
      if (t !== null) jumpToTime(t);
    });
    $("warnings").appendChild(li);
  });
  if (!state.trial.warnings.length) $("warnings").innerHTML = "<li>none</li>";
}

function listCorrections() {
  $("correctionsCount").textContent = `(${state.corrections.length} rows)`;
}

function jumpToTime(t) {
  const n = nearestFrame(state.trial.cameras[state.lead], t);
  if (n !== null) go(n);
}

function jumpWarning(direction) {
  const t = currentTime();
  const anchors = direction > 0 ? state.warnAnchors.filter((a) => a.time > t + 1e-6)
    : state.warnAnchors.filter((a) => a.time < t - 1e-6).reverse();
  if (!anchors.length) { say("no further WARNING that way"); return; }
  const w = state.trial.warnings[anchors[0].index];
  say(`WARNING ${w.text}`);
  jumpToTime(anchors[0].time);
}

function gapStarts(camera, target) {
  // frames where the target stops being detected: a prediction or a gap after a detection
  const dense = camera.dense[target] || [];
  const starts = [];
  let seen = false, ok = true;
  for (let n = 0; n < camera.n_frames; n++) {
    const p = dense[n];
    const good = !!p && p.u !== null && p.source !== "predicted";
    if (good) seen = true;
    if (seen && ok && !good) starts.push(n);
    ok = good;
  }
  return starts;
}

function jumpGap(direction) {
  const camera = state.trial.cameras[state.lead];
  const targets = state.selected ? [state.selected] : state.trial.targets;
  const starts = targets.flatMap((t) => gapStarts(camera, t)).sort((a, b) => a - b);
  const found = direction > 0 ? starts.find((n) => n > state.frame) : starts.reverse().find((n) => n < state.frame);
  if (found === undefined) { say("no further gap or prediction that way"); return; }
  go(found);
}

function drawTimeline() {
  const canvas = $("timeline"), camera = state.trial.cameras[state.lead];
  const names = state.trial.targets, row = 16, label = 40;
  canvas.width = canvas.clientWidth; canvas.height = names.length * row + 14;
  const g = canvas.getContext("2d"), w = (canvas.width - label) / camera.n_frames;
  $("timelineCamera").textContent = `${camera.name}: detected, predicted (dashed in the view), manual, gap; red: WARNING`;
  g.fillStyle = "#161b22"; g.fillRect(0, 0, canvas.width, canvas.height);
  names.forEach((target, r) => {
    const y = r * row + 2, dense = camera.dense[target] || [];
    g.fillStyle = target === state.selected ? "#fff" : "#8b949e"; g.font = "11px system-ui";
    g.fillText(target, 4, y + 11);
    for (let n = 0; n < camera.n_frames; n++) {
      const p = dense[n];
      g.fillStyle = !p ? "#0d1117" : p.u === null ? "#30363d" : COLOURS[p.source];
      g.fillRect(label + n * w, y, Math.max(w - (w > 3 ? 1 : 0), 1), row - 5);
      if (p && flagged(camera.name, target, n)) {
        g.fillStyle = COLOURS.warn; g.fillRect(label + n * w, y + row - 8, Math.max(w, 1), 3);
      }
    }
  });
  const x = label + (state.frame + 0.5) * w;
  g.strokeStyle = "#fff"; g.lineWidth = 1; g.beginPath(); g.moveTo(x, 0); g.lineTo(x, canvas.height); g.stroke();
  g.fillStyle = "#8b949e"; g.fillText(`frame ${state.frame} of ${camera.n_frames}`, label, canvas.height - 2);
  canvas.onclick = (e) => go(Math.floor((e.offsetX - label) / w));
}

function drawResidual() {
  const canvas = $("residual"), g = canvas.getContext("2d");
  g.fillStyle = "#0d1117"; g.fillRect(0, 0, canvas.width, canvas.height);
  const points = state.trial.points3d, target = state.selected;
  $("residualName").textContent = target || "(select a target)";
  if (!points || !target || !points.targets[target]) return;
  const r = points.targets[target].residual, t = points.time;
  const finite = r.filter((x) => x !== null), top = Math.max(1.25 * state.trial.max_residual_px, ...finite) * 1.1;
  const t0 = t[0], t1 = t[t.length - 1] || t0 + 1;
  const X = (x) => 4 + (x - t0) / (t1 - t0 || 1) * (canvas.width - 8), Y = (y) => canvas.height - 12 - y / top * (canvas.height - 16);
  const limit = state.trial.max_residual_px;
  g.strokeStyle = "rgba(248,81,73,.6)"; g.setLineDash([3, 3]); g.beginPath(); g.moveTo(0, Y(limit)); g.lineTo(canvas.width, Y(limit)); g.stroke();
  g.setLineDash([]); g.strokeStyle = COLOURS.detected; g.lineWidth = 1.5; g.beginPath();
  let pen = false;
  r.forEach((y, i) => { if (y === null) { pen = false; return; } pen ? g.lineTo(X(t[i]), Y(y)) : g.moveTo(X(t[i]), Y(y)); pen = true; });
  g.stroke();
  const now = currentTime();
  if (now !== null) { g.strokeStyle = "#fff"; g.beginPath(); g.moveTo(X(now), 0); g.lineTo(X(now), canvas.height); g.stroke(); }
  g.fillStyle = "#8b949e"; g.font = "10px system-ui";
  g.fillText(`px (${state.trial.max_residual_px} px dashed), ${t0.toFixed(2)}–${t1.toFixed(2)} s`, 4, canvas.height - 2);
}

// ---- edits and re-runs ----------------------------------------------------------------
function edit(body) {
  return api("/api/edit", { client: CLIENT, ...body }).then((result) => {
    state.corrections = result.corrections;
    listCorrections();
    const row = result.row;
    say(body.op === "place" ? `${row.camera} frame ${row.frame}: ${row.target} at (${row.u.toFixed(2)}, ${row.v.toFixed(2)})` +
      (result.snapped ? " — snapped to a blob" : "") :
      body.op === "hide" ? `${body.camera} frame ${body.frame}: ${body.target} not visible` :
      `${body.camera} frame ${body.frame}: correction of ${body.target} removed`);
    render();
  }).catch((error) => say(error.message, true));
}

function selectedHere(op) {
  if (!state.selected) { say("select a target first", true); return; }
  const camera = state.trial.cameras[state.lead];
  edit({ op, camera: camera.name, frame: state.frame, target: state.selected });
}

function undo() {
  api("/api/undo", { client: CLIENT }).then((result) => {
    state.corrections = result.corrections; listCorrections();
    say(result.undone ? `undone: ${result.undone.camera} frame ${result.undone.frame} ${result.undone.target}` : "nothing to undo");
    render();
  }).catch((error) => say(error.message, true));
}

function rerun() {
  if (state.busy) return;
  state.busy = true; $("rerun").disabled = true; say("re-running cine3d process with the corrections …");
  api("/api/rerun", {}).then((result) => load().then(() => say(describeChanges(result))))
    .catch((error) => say(`re-run failed: ${error.message}`, true))
    .finally(() => { state.busy = false; $("rerun").disabled = false; });
}

function describeChanges(c) {
  const parts = [`re-run in ${c.seconds.toFixed(2)} s`];
  parts.push(`${c.warnings_gone.length} warning(s) gone, ${c.warnings_new.length} new`);
  if (c.renamed.length) parts.push("renamed " + c.renamed.map((r) => `${r.camera} ${r.from}→${r.to}`).join(", "));
  const moved = Object.entries(c.points).filter(([, p]) => p.changed).map(([n, p]) => `${n} ${p.changed}`);
  parts.push(moved.length ? `3D samples changed: ${moved.join(", ")}` : "3D unchanged");
  return parts.join("; ");
}

function load() {
  return api("/api/trial").then((trial) => {
    prepare(trial);
    state.trial = trial;
    state.corrections = trial.corrections;
    $("correctionsFile").textContent = trial.corrections_file;
    listTargets(); listCorrections();
    if (!state.views.length) {
      state.views = trial.cameras.map((_, i) => new View(i));
      state.views.forEach((v) => $("views").appendChild(v.element));
      const tracked = trial.targets.map((t) => trial.cameras[0].dense[t]).filter(Boolean);
      const first = trial.cameras[0].times.findIndex((t, n) => t !== null && tracked.some((d) => d[n]));
      state.frame = Math.max(first, 0);
    } else {
      state.views.forEach((v, i) => { v.camera = trial.cameras[i]; });
    }
    render();
  });
}

document.addEventListener("keydown", (e) => {
  if (!state.trial || e.target.tagName === "INPUT") return;
  const step = e.shiftKey ? 10 : 1;
  const keys = {
    ArrowRight: () => go(state.frame + step), ArrowLeft: () => go(state.frame - step),
    ".": () => go(state.frame + 1), ",": () => go(state.frame - 1),
    Home: () => go(0), End: () => go(Infinity),
    w: () => jumpWarning(1), W: () => jumpWarning(-1), g: () => jumpGap(1), G: () => jumpGap(-1),
    h: () => selectedHere("hide"), Delete: () => selectedHere("remove"), Backspace: () => selectedHere("remove"),
    r: () => rerun(), f: () => { state.views.forEach((v) => { v.fitted = false; v.draw(); }); },
    Escape: () => select(state.selected),
  };
  if ((e.ctrlKey || e.metaKey) && e.key.toLowerCase() === "z") { e.preventDefault(); undo(); return; }
  if (e.ctrlKey || e.metaKey || e.altKey) return;
  if (/^[1-9]$/.test(e.key) && state.trial.targets[Number(e.key) - 1]) { select(state.trial.targets[Number(e.key) - 1]); return; }
  if (keys[e.key]) { e.preventDefault(); keys[e.key](); }
});

for (const [id, action] of Object.entries({
  back10: () => go(state.frame - 10), back1: () => go(state.frame - 1), next1: () => go(state.frame + 1),
  next10: () => go(state.frame + 10), prevWarning: () => jumpWarning(-1), nextWarning: () => jumpWarning(1),
  prevGap: () => jumpGap(-1), nextGap: () => jumpGap(1), hide: () => selectedHere("hide"),
  remove: () => selectedHere("remove"), undo, rerun,
})) $(id).addEventListener("click", action);
window.addEventListener("resize", () => { state.views.forEach((v) => { v.fitted = false; v.draw(); }); drawTimeline(); });

window.review = state;  // for the browser tests and a curious person's console
load().catch((error) => say(`cannot load the trial: ${error.message}`, true));
