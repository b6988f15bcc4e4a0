// cine3d review: one camera's view (image, marks, zoom and pan, clicks) and the loupe.
// Loaded before app.js, whose state and helpers (state, position, flagged, edit, setLead, say, TOKEN) it uses.
"use strict";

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
    // with a separate calibration video, the control points' frames are that file's, not this one's
    if (!this.camera.calibration_in_video) return;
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
      if (flagged(this.camera.name, target, n)) {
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

// grey level -> opaque RGBA pixel (a table lookup is several times faster than the arithmetic)
const GREY_RGBA = Uint32Array.from({ length: 256 }, (_, level) => (0xff000000 | level * 0x010101) >>> 0);

function greyCanvas(buffer, camera, n) {
  // the server sends the frame's grey levels as they are (H x W bytes): lossless, no image codec
  const grey = new Uint8Array(buffer), w = camera.width, h = camera.height;
  if (grey.length !== w * h) throw new Error(`got ${grey.length} bytes for a ${w}x${h} frame`);
  const canvas = document.createElement("canvas");
  canvas.width = w; canvas.height = h; canvas.dataset.frame = n;
  const g = canvas.getContext("2d"), image = g.createImageData(w, h);
  const rgba = new Uint32Array(image.data.buffer);  // little-endian: 0xAABBGGRR
  for (let i = 0; i < grey.length; i++) rgba[i] = GREY_RGBA[grey[i]];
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

