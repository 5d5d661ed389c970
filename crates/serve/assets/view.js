// Shared by every page: drawing a top view from the server's display list
// (crates/serve/src/frame.rs) and talking to the JSON API.
"use strict";

const NM = {};

// Fills one shape: ["q", colour, x0, y0, … x3, y3], ["c", colour, cx, cy, r] or
// ["r", colour, cx, cy, inner, outer], in the scene's pixels.
NM.fillShape = function (ctx, s) {
  ctx.fillStyle = s[1];
  ctx.beginPath();
  if (s[0] === "q") {
    ctx.moveTo(s[2], s[3]);
    for (let k = 4; k < 10; k += 2) ctx.lineTo(s[k], s[k + 1]);
    ctx.closePath();
    ctx.fill();
  } else if (s[0] === "c") {
    ctx.arc(s[2], s[3], s[4], 0, 2 * Math.PI);
    ctx.fill();
  } else if (s[0] === "r") {
    ctx.arc(s[2], s[3], s[5], 0, 2 * Math.PI);
    ctx.arc(s[2], s[3], s[4], 0, 2 * Math.PI, true);
    ctx.fill("evenodd");
  }
};

// A top view on `canvas`: the still scene is drawn once to an offscreen canvas, then each
// frame is that picture plus the movers. A world much taller than wide (Merge's road) is
// turned a quarter to the right so that it fits a screen: up in the world points right.
NM.TopView = class {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.still = null;
  }
  setScene(scene) {
    this.scene = scene;
    this.turned = scene.height > 1.6 * scene.width;
    this.canvas.width = this.turned ? scene.height : scene.width;
    this.canvas.height = this.turned ? scene.width : scene.height;
    this.canvas.classList.toggle("turned", this.turned);
    const off = document.createElement("canvas");
    off.width = this.canvas.width;
    off.height = this.canvas.height;
    const c = off.getContext("2d");
    this.orient(c);
    c.fillStyle = scene.background;
    c.fillRect(0, 0, scene.width, scene.height);
    for (const s of scene.items) NM.fillShape(c, s);
    this.still = off;
  }
  // Scene pixels (x right, y down) to canvas pixels: as they are, or turned so that the
  // scene's top is the canvas's right.
  orient(ctx) {
    if (this.turned) ctx.setTransform(0, 1, -1, 0, this.scene.height, 0);
    else ctx.setTransform(1, 0, 0, 1, 0, 0);
  }
  draw(movers, marks) {
    if (!this.still) return;
    const ctx = this.ctx;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.drawImage(this.still, 0, 0);
    this.orient(ctx);
    for (const s of movers) NM.fillShape(ctx, s);
    if (marks && marks.collisionAt) {
      const [x, y] = marks.collisionAt;
      ctx.strokeStyle = "#000";
      ctx.lineWidth = 3;
      ctx.beginPath();
      ctx.moveTo(x - 10, y - 10); ctx.lineTo(x + 10, y + 10);
      ctx.moveTo(x + 10, y - 10); ctx.lineTo(x - 10, y + 10);
      ctx.stroke();
    }
    ctx.setTransform(1, 0, 0, 1, 0, 0);
  }
  // The scene pixel of a world point (metres).
  px(x, y) {
    return [x * this.scene.ppm, this.scene.height - y * this.scene.ppm];
  }
};

// A camera image message (6-byte header, then pixels) drawn on `canvas`.
NM.drawImageMessage = function (canvas, buffer) {
  const b = new Uint8Array(buffer);
  const rgb = b[1] === 1;
  const w = b[2] | (b[3] << 8), h = b[4] | (b[5] << 8);
  canvas.width = w;
  canvas.height = h;
  const ctx = canvas.getContext("2d");
  const img = ctx.createImageData(w, h);
  const px = b.subarray(6);
  for (let i = 0, j = 0; i < w * h; i++) {
    if (rgb) {
      img.data[4 * i] = px[j++]; img.data[4 * i + 1] = px[j++]; img.data[4 * i + 2] = px[j++];
    } else {
      img.data[4 * i] = img.data[4 * i + 1] = img.data[4 * i + 2] = px[j++];
    }
    img.data[4 * i + 3] = 255;
  }
  ctx.putImageData(img, 0, 0);
  return b[0];
};

// JSON over HTTP; a failure throws an Error with the server's message.
NM.api = async function (method, url, body) {
  const init = { method, headers: {} };
  if (body !== undefined) {
    init.headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(body);
  }
  const r = await fetch(url, init);
  const text = await r.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch (e) { data = null; }
  if (!r.ok) {
    const err = new Error((data && data.error) || `${r.status} ${r.statusText}`);
    err.status = r.status;
    throw err;
  }
  return data;
};

NM.el = function (tag, attrs, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === "class") e.className = v; else if (k.startsWith("on")) e[k] = v; else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c);
  return e;
};

// Colours of the modes (index order), for timelines and labels.
NM.MODE_COLOURS = ["#d9480f", "#2b8a3e", "#1971c2", "#ae3ec9", "#f08c00"];
