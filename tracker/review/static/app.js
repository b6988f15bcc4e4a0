// cine3d review: the page. Plain JavaScript, no build step, no network beyond this server.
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

function flagged(cameraName, target, n, time) {
  // merged or otherwise doubtful here: a WARNING naming this target (and camera) at this frame or time
  return state.trial.warnings.some((w) => w.target === target && (
    (w.camera === cameraName && w.frames.includes(n)) ||
    (w.times && time !== null && time >= w.times[0] - 1e-6 && time <= w.times[1] + 1e-6)));
}

// ---- views -----------------------------------------------------------------------
class View {
  constructor(index) {
    this.index = index;
    this.camera = state.trial.cameras[index];
    this.element = document.createElement("div");
    this.element.className = "view";
    this.element.innerHTML = `<div class="title"><span class="name">${this.camera.name}</span>` +
      `<span class="where"></span></div><canvas></canvas>`;
    this.canvas = this.element.querySelector("canvas");
    this.where = this.element.querySelector(".where");
    this.element.querySelector(".title").addEventListener("click", () => setLead(this.index));
    this.image = null; this.frame = null; this.overlay = null; this.lines = {};
    this.scale = 1; this.ox = 0; this.oy = 0; this.fitted = false;
    this.listen();
  }

  fit() {
    const w = this.canvas.clientWidth, h = this.canvas.clientHeight;
    this.canvas.width = w; this.canvas.height = h;
    this.scale = Math.min(w / this.camera.width, h / this.camera.height);
    this.ox = (w - this.camera.width * this.scale) / 2;
    this.oy = (h - this.camera.height * this.scale) / 2;
    this.fitted = true;
  }

  toImage(x, y) { return [(x - this.ox) / this.scale - 0.5, (y - this.oy) / this.scale - 0.5]; }
  toCanvas(u, v) { return [this.ox + (u + 0.5) * this.scale, this.oy + (v + 0.5) * this.scale]; }

  show(n) {
    if (n === this.frame && this.image) { this.draw(); return; }
    this.frame = n;
    if (n === null) { this.image = null; this.overlay = null; this.draw(); return; }
    fetch(`/api/frame?camera=${encodeURIComponent(this.camera.name)}&n=${n}`, { headers: { "X-Review-Token": TOKEN } })
      .then((response) => { if (!response.ok) throw new Error(response.statusText); return response.arrayBuffer(); })
      .then((buffer) => { if (this.frame === n) { this.image = greyCanvas(buffer, this.camera, n); this.draw(); } })
      .catch((error) => say(`frame ${n} of ${this.camera.name}: ${error.message}`, true));
    api(`/api/overlay?camera=${encodeURIComponent(this.camera.name)}&n=${n}`).then((o) => {
      if (this.frame === n) { this.overlay = o; this.draw(); }
    });
  }

  draw() {
    if (!this.fitted) this.fit();
    const g = this.canvas.getContext("2d");
    g.fillStyle = "#000"; g.fillRect(0, 0, this.canvas.width, this.canvas.height);
    const n = this.frame;
    const time = n === null ? null : this.camera.times[n];
    this.where.textContent = n === null ? "no frame at this time" :
      `frame ${n}  t = ${time === null ? "unread" : time.toFixed(4) + " s"}`;
    if (this.image) {
      g.imageSmoothingEnabled = this.scale < 2;
      g.drawImage(this.image, this.ox, this.oy, this.camera.width * this.scale, this.camera.height * this.scale);
    }
    if (n === null) return;
    this.drawBlobs(g);
    this.drawEpipolar(g);
    this.drawControlPoints(g, n);
    this.drawTargets(g, n, time);
    this.drawCorrections(g, n);
  }

  drawBlobs(g) {
    if (!this.overlay) return;
    g.strokeStyle = "rgba(200,200,200,.45)"; g.lineWidth = 1; g.setLineDash([]);
    for (const [u, v, d] of this.overlay.blobs) {
      const [x, y] = this.toCanvas(u, v);
      g.beginPath(); g.arc(x, y, Math.max(3, d * this.scale * 0.5 + 3), 0, 2 * Math.PI); g.stroke();
    }
  }

  drawEpipolar(g) {
    g.lineWidth = 1.5; g.setLineDash([8, 4]);
    for (const [from, line] of Object.entries(this.lines)) {
      if (!line || line[0] === null) continue;
      const [a, b, c] = line, w = this.camera.width, h = this.camera.height;
      const ends = Math.abs(b) > Math.abs(a)
        ? [[-0.5, -(a * -0.5 + c) / b], [w - 0.5, -(a * (w - 0.5) + c) / b]]
        : [[-(b * -0.5 + c) / a, -0.5], [-(b * (h - 0.5) + c) / a, h - 0.5]];
      const [x0, y0] = this.toCanvas(...ends[0]), [x1, y1] = this.toCanvas(...ends[1]);
      g.strokeStyle = "rgba(88,166,255,.8)";
      g.beginPath(); g.moveTo(x0, y0); g.lineTo(x1, y1); g.stroke();
      g.fillStyle = "rgba(88,166,255,.9)"; g.font = "11px system-ui";
      g.fillText(`epipolar from ${from}`, Math.min(x0, x1) + 6, (y0 + y1) / 2 - 6);
    }
    g.setLineDash([]);
  }

  drawControlPoints(g, n) {
    for (const [name, cp] of Object.entries(this.camera.control_points)) {
      const p = position(this.camera, name, n);
      if (!p || p.u === null) continue;
      const [x, y] = this.toCanvas(p.u, p.v);
      g.strokeStyle = name === state.selected ? "#fff" : "#a371f7"; g.lineWidth = 1.5;
      g.beginPath(); g.rect(x - 5, y - 5, 10, 10); g.stroke();
      if (cp.reprojected[0] !== null) {
        const [rx, ry] = this.toCanvas(...cp.reprojected);
        g.strokeStyle = COLOURS.reproj; g.beginPath(); g.moveTo(rx - 4, ry); g.lineTo(rx + 4, ry);
        g.moveTo(rx, ry - 4); g.lineTo(rx, ry + 4); g.stroke();
      }
      g.fillStyle = "#d2a8ff"; g.font = "11px system-ui";
      const residual = cp.residual_px === null ? "unused" : `${cp.residual_px.toFixed(2)} px`;
      g.fillText(`${name} ${residual}`, x + 8, y - 6);
    }
  }

  drawTargets(g, n, time) {
    const reprojected = this.overlay ? this.overlay.reprojected : {};
    for (const target of state.trial.targets) {
      const p = position(this.camera, target, n);
      const selected = target === state.selected;
      const r = reprojected[target];
      if (r && (selected || !p)) {
        const [rx, ry] = this.toCanvas(r.u, r.v);
        g.strokeStyle = COLOURS.reproj; g.lineWidth = selected ? 2 : 1;
        g.beginPath(); g.moveTo(rx - 6, ry - 6); g.lineTo(rx + 6, ry + 6); g.moveTo(rx + 6, ry - 6);
        g.lineTo(rx - 6, ry + 6); g.stroke();
      }
      if (!p || p.u === null) continue;
      const [x, y] = this.toCanvas(p.u, p.v);
      const colour = COLOURS[p.source] || "#fff";
      g.lineWidth = selected ? 3 : 2; g.strokeStyle = colour;
      g.setLineDash(p.source === "predicted" ? [4, 3] : []);
      g.beginPath();
      if (p.source === "manual") { g.moveTo(x, y - 9); g.lineTo(x + 9, y); g.lineTo(x, y + 9); g.lineTo(x - 9, y); g.closePath(); }
      else g.arc(x, y, 8, 0, 2 * Math.PI);
      g.stroke(); g.setLineDash([]);
      if (selected) { g.strokeStyle = "#fff"; g.lineWidth = 1; g.beginPath(); g.arc(x, y, 13, 0, 2 * Math.PI); g.stroke(); }
      g.font = selected ? "bold 13px system-ui" : "12px system-ui"; g.fillStyle = colour;
      g.fillText(target, x + 11, y - 9);
      if (flagged(this.camera.name, target, n, time)) {
        g.fillStyle = COLOURS.warn; g.font = "bold 13px system-ui"; g.fillText("⚠", x - 20, y - 9);
      }
    }
  }

  drawCorrections(g, n) {
    for (const row of state.corrections) {
      if (row.camera !== this.camera.name || row.frame !== n) continue;
      g.font = "11px system-ui"; g.fillStyle = COLOURS.manual; g.strokeStyle = COLOURS.manual; g.lineWidth = 1.5;
      if (row.u === null) {
        g.fillText(`${row.target}: not visible (correction)`, 8, this.canvas.height - 10 - 14 * state.corrections.indexOf(row) % 60);
        continue;
      }
      const [x, y] = this.toCanvas(row.u, row.v);
      g.beginPath(); g.moveTo(x - 12, y); g.lineTo(x - 4, y); g.moveTo(x + 4, y); g.lineTo(x + 12, y);
      g.moveTo(x, y - 12); g.lineTo(x, y - 4); g.moveTo(x, y + 4); g.lineTo(x, y + 12); g.stroke();
      g.fillText(`${row.target} ✎`, x + 11, y + 16);
    }
  }

  listen() {
    let drag = null;
    this.canvas.addEventListener("mousedown", (e) => { drag = { x: e.offsetX, y: e.offsetY, ox: this.ox, oy: this.oy, moved: false }; });
    this.canvas.addEventListener("mousemove", (e) => {
      if (drag && (Math.abs(e.offsetX - drag.x) + Math.abs(e.offsetY - drag.y) > 3)) {
        drag.moved = true; this.ox = drag.ox + e.offsetX - drag.x; this.oy = drag.oy + e.offsetY - drag.y; this.draw();
      }
      loupe(this, e.offsetX, e.offsetY);
    });
    this.canvas.addEventListener("mouseleave", () => { $("loupe").hidden = true; });
    this.canvas.addEventListener("mouseup", (e) => {
      const click = drag && !drag.moved; drag = null;
      if (!click) return;
      setLead(this.index);
      if (state.selected && this.frame !== null) {
        const [u, v] = this.toImage(e.offsetX, e.offsetY);
        edit({ op: "place", camera: this.camera.name, frame: this.frame, target: state.selected, u, v, snap: !e.shiftKey });
      }
    });
    this.canvas.addEventListener("wheel", (e) => {
      e.preventDefault();
      const k = e.deltaY < 0 ? 1.25 : 0.8;
      this.ox = e.offsetX - (e.offsetX - this.ox) * k; this.oy = e.offsetY - (e.offsetY - this.oy) * k;
      this.scale *= k; this.draw();
    }, { passive: false });
  }
}

function greyCanvas(buffer, camera, n) {
  // the server sends the frame's grey levels as they are (H x W bytes): lossless, no image codec
  const grey = new Uint8Array(buffer), w = camera.width, h = camera.height;
  if (grey.length !== w * h) throw new Error(`got ${grey.length} bytes for a ${w}x${h} frame`);
  const canvas = document.createElement("canvas");
  canvas.width = w; canvas.height = h; canvas.dataset.frame = n;
  const g = canvas.getContext("2d"), image = g.createImageData(w, h);
  const rgba = new Uint32Array(image.data.buffer);  // little-endian: 0xAABBGGRR
  for (let i = 0; i < grey.length; i++) rgba[i] = 0xff000000 | grey[i] * 0x010101;
  g.putImageData(image, 0, 0);
  return canvas;
}

function loupe(view, x, y) {
  const canvas = $("loupe");
  if (!view.image) { canvas.hidden = true; return; }
  canvas.hidden = false;
  const g = canvas.getContext("2d"), zoom = 8, size = canvas.width / zoom;
  const [u, v] = view.toImage(x, y);
  g.imageSmoothingEnabled = false;
  g.fillStyle = "#000"; g.fillRect(0, 0, canvas.width, canvas.height);
  // source rectangle in image pixels, centred on (u, v): pixel i spans [i - 0.5, i + 0.5]
  g.drawImage(view.image, u + 0.5 - size / 2, v + 0.5 - size / 2, size, size, 0, 0, canvas.width, canvas.height);
  g.strokeStyle = COLOURS.reproj; g.lineWidth = 1;
  const c = canvas.width / 2;
  g.beginPath(); g.moveTo(c, 0); g.lineTo(c, c - 6); g.moveTo(c, c + 6); g.lineTo(c, canvas.height);
  g.moveTo(0, c); g.lineTo(c - 6, c); g.moveTo(c + 6, c); g.lineTo(canvas.width, c); g.stroke();
  g.fillStyle = "#fff"; g.font = "11px system-ui";
  g.fillText(`${view.camera.name}  u ${u.toFixed(2)}  v ${v.toFixed(2)}`, 4, canvas.height - 5);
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
      if (p && flagged(camera.name, target, n, camera.times[n])) {
        g.fillStyle = COLOURS.warn; g.fillRect(label + n * w, y + row - 5, Math.max(w, 1), 2);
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
  const finite = r.filter((x) => x !== null), top = Math.max(2.5, ...finite) * 1.1;
  const t0 = t[0], t1 = t[t.length - 1] || t0 + 1;
  const X = (x) => 4 + (x - t0) / (t1 - t0 || 1) * (canvas.width - 8), Y = (y) => canvas.height - 12 - y / top * (canvas.height - 16);
  g.strokeStyle = "rgba(248,81,73,.6)"; g.setLineDash([3, 3]); g.beginPath(); g.moveTo(0, Y(2)); g.lineTo(canvas.width, Y(2)); g.stroke();
  g.setLineDash([]); g.strokeStyle = COLOURS.detected; g.lineWidth = 1.5; g.beginPath();
  let pen = false;
  r.forEach((y, i) => { if (y === null) { pen = false; return; } pen ? g.lineTo(X(t[i]), Y(y)) : g.moveTo(X(t[i]), Y(y)); pen = true; });
  g.stroke();
  const now = currentTime();
  if (now !== null) { g.strokeStyle = "#fff"; g.beginPath(); g.moveTo(X(now), 0); g.lineTo(X(now), canvas.height); g.stroke(); }
  g.fillStyle = "#8b949e"; g.font = "10px system-ui";
  g.fillText(`px (2 px dashed), ${t0.toFixed(2)}–${t1.toFixed(2)} s`, 4, canvas.height - 2);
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
