// facedetail studio: drag the control points, the face follows.
//
// The request loop keeps at most one render request in flight.  While it is out, moves only
// mark the points dirty; when it returns, the newest points are sent (if they changed).  So
// the image shown is never more than one request behind the mouse, and no queue builds up.
// window.studio exposes the state and the latency log for the tests.
"use strict";

const $ = (id) => document.getElementById(id);
const S = {
  info: null,
  neutral: null, // model neutral points (n x 2)
  base: null, // the edited points before intensity
  intensity: 1.0,
  mode: "auto",
  compare: false,
  compareMode: "blend",
  flip: false,
  flipShowB: false,
  client: "page-" + Math.random().toString(36).slice(2, 10),
  seq: 0,
  inFlight: null, // {seq, moveT, sendT, key}
  dirty: false,
  firstMoveT: null,
  sentKey: "",
  drawnSeq: -1,
  lastMeta: null,
  bitmaps: [null, null],
  history: [],
  future: [],
  keyframes: [],
  selected: new Set(), // point indices picked with ctrl-click, dragged together
  scale: 1,
  stats: [], // {seq, latency, roundTrip, behind}
  errors: [],
  renders: 0,
  idleResolvers: [],
  decoding: 0, // responses received, not drawn yet
  // The region overlay: labels (region + 1 per frame pixel) warped like the face shown.
  regions: { labels: null, key: "", inFlight: false, dirty: false, fetched: 0 },
};
window.studio = S;

const clone = (pts) => pts.map((p) => [p[0], p[1]]);

function shownPoints() {
  const s = S.intensity;
  return S.base.map((p, i) => [
    S.neutral[i][0] + s * (p[0] - S.neutral[i][0]),
    S.neutral[i][1] + s * (p[1] - S.neutral[i][1]),
  ]);
}

function setStatus(text, isError) {
  const el = $("status");
  el.textContent = text;
  el.style.color = isError ? "var(--warn)" : "";
}

// ------------------------------------------------------------------ history
function snapshot() {
  return { base: clone(S.base), intensity: S.intensity };
}
function pushHistory() {
  S.history.push(snapshot());
  if (S.history.length > 200) S.history.shift();
  S.future = [];
  updateButtons();
}
function restore(snap) {
  S.base = clone(snap.base);
  S.intensity = snap.intensity;
  $("intensity").value = Math.round(S.intensity * 100);
  $("intensity-out").textContent = Math.round(S.intensity * 100) + " %";
  drawPoints();
  requestRender();
}
function undo() {
  if (!S.history.length) return;
  S.future.push(snapshot());
  restore(S.history.pop());
  updateButtons();
}
function redo() {
  if (!S.future.length) return;
  S.history.push(snapshot());
  restore(S.future.pop());
  updateButtons();
}
function updateButtons() {
  $("undo").disabled = !S.history.length;
  $("redo").disabled = !S.future.length;
}

// ------------------------------------------------------------ request loop
function requestRender(moveT) {
  if (S.firstMoveT === null) S.firstMoveT = moveT ?? performance.now();
  if (S.inFlight) {
    S.dirty = true;
    return;
  }
  send();
}

async function send() {
  const points = shownPoints();
  const compare = S.compare ? S.compareMode : null;
  const key = JSON.stringify([points, S.mode, compare]);
  if (key === S.sentKey && S.drawnSeq >= 0) {
    S.firstMoveT = null;
    S.dirty = false;
    settleIdle();
    return;
  }
  const body = { points, mode: S.mode, compare, client: S.client, seq: ++S.seq, crop: true };
  const req = { seq: body.seq, moveT: S.firstMoveT ?? performance.now(), sendT: performance.now(), key };
  S.firstMoveT = null;
  S.dirty = false;
  S.inFlight = req;
  try {
    const res = await fetch("/api/render", {
      method: "POST",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify(body),
    });
    if (res.status === 409) {
      S.errors.push("stale " + req.seq);
    } else if (!res.ok) {
      let msg = res.status + "";
      try {
        msg = (await res.json()).error;
      } catch (_e) {
        /* keep the status */
      }
      S.errors.push(msg);
      setStatus("error: " + msg, true);
    } else {
      const meta = JSON.parse(res.headers.get("X-Studio") || "{}");
      const blob = await res.blob();
      // The server is free again: send the newest points now, decode and draw meanwhile.
      S.inFlight = null;
      S.decoding += 1; // idle() waits for this image too, not only for the server
      if (S.dirty) send();
      let bitmap;
      try {
        bitmap = await createImageBitmap(blob);
      } finally {
        S.decoding -= 1;
      }
      if (req.seq > S.drawnSeq) {
        draw(bitmap, meta);
        const drawT = performance.now();
        S.sentKey = key;
        S.drawnSeq = req.seq;
        S.renders += 1;
        S.stats.push({
          seq: req.seq,
          latency: drawT - req.moveT,
          roundTrip: drawT - req.sendT,
          server: meta.ms,
          behind: S.seq - req.seq, // requests sent after this one when it is drawn
          waiting: S.dirty, // newer points not sent yet
        });
        if (S.stats.length > 5000) S.stats.shift();
        setStatus(`${meta.mode}${meta.compare ? " | " + meta.compare : ""}: ${meta.ms} ms server, ` +
          `${Math.round(drawT - req.sendT)} ms round trip`);
      }
      bitmap.close();
      settleIdle();
      return;
    }
  } catch (err) {
    S.errors.push(String(err));
    setStatus("network error: " + err, true);
  } finally {
    if (S.inFlight === req) S.inFlight = null;
  }
  if (S.dirty) send();
  else settleIdle();
}

function settleIdle() {
  if (S.inFlight || S.dirty || S.decoding || S.regions.inFlight) return;
  const r = S.idleResolvers;
  S.idleResolvers = [];
  r.forEach((f) => f());
}
// For tests: resolves once no request is in flight and nothing is pending.
S.idle = () =>
  new Promise((resolve) => {
    S.idleResolvers.push(resolve);
    settleIdle();
  });

// --------------------------------------------------------------- drawing
// The server sends only the face box (meta.box); outside it every image is the neutral frame,
// fetched once.  Two frame-size canvases, made once, hold the current and the compare image.
const frames = { a: null, b: null };
function frameCanvas(key) {
  if (!frames[key]) {
    const c = document.createElement("canvas");
    c.width = S.info.frame.width;
    c.height = S.info.frame.height;
    frames[key] = c;
  }
  return frames[key];
}
function draw(bitmap, meta) {
  const W = S.info.frame.width;
  const H = S.info.frame.height;
  const [x0, y0, w, h] = meta.box || [0, 0, W, H];
  const paint = (key, sx) => {
    const c = frameCanvas(key);
    const ctx = c.getContext("2d");
    if (meta.box) ctx.drawImage(S.background, 0, 0);
    ctx.drawImage(bitmap, sx, 0, w, h, x0, y0, w, h);
    return c;
  };
  const a = paint("a", 0);
  const b = meta.compare && bitmap.width >= 2 * w ? paint("b", w) : null;
  S.bitmaps = [a, b];
  S.lastMeta = meta;
  paintViews();
  showClamp(meta);
  if (!drag) updateRegions();
}

function paintViews() {
  const [a, b] = S.bitmaps;
  if (!a) return;
  const showB = S.compare && S.flip && S.flipShowB && b;
  $("face").getContext("2d").drawImage(showB ? b : a, 0, 0);
  $("label-main").textContent = showB ? S.compareMode : S.mode;
  const cmp = $("view-compare");
  cmp.hidden = !(S.compare && !S.flip && b);
  if (!cmp.hidden) $("face-compare").getContext("2d").drawImage(b, 0, 0);
  $("label-compare").textContent = S.compareMode;
  paintZoom();
}

function bbox(indices, pad) {
  const pts = shownPoints();
  let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
  for (const i of indices) {
    const [x, y] = pts[i];
    x0 = Math.min(x0, x); y0 = Math.min(y0, y); x1 = Math.max(x1, x); y1 = Math.max(y1, y);
  }
  const w = x1 - x0;
  const h = Math.max(y1 - y0, 0.45 * w); // eyes are wide and flat: show the lids and brows
  const cy = (y0 + y1) / 2;
  return [x0 - pad * w, cy - (0.5 + pad) * h, w * (1 + 2 * pad), h * (1 + 2 * pad)];
}

function paintZoom() {
  const zoom = $("zoom");
  const g = S.info.groups;
  zoom.hidden = !$("zoom-on").checked || !(g.mouth && g.eyes);
  if (zoom.hidden) return;
  const [a, b] = S.bitmaps;
  const boxes = { mouth: bbox(g.mouth, 0.35), eyes: bbox(g.eyes, 0.25) };
  for (const part of ["mouth", "eyes"]) {
    const [x, y, w, h] = boxes[part];
    const z = Math.min(220 / w, 160 / h);
    for (const [tag, src] of [["a", a], ["b", S.compare ? b : null]]) {
      const c = $(`zoom-${part}-${tag}`);
      c.parentElement.hidden = !src;
      if (!src) continue;
      c.width = Math.round(w * z);
      c.height = Math.round(h * z);
      const ctx = c.getContext("2d");
      ctx.imageSmoothingEnabled = false;
      ctx.drawImage(src, x, y, w, h, 0, 0, c.width, c.height);
    }
  }
  document.querySelectorAll(".zl-a").forEach((e) => (e.textContent = S.mode));
  document.querySelectorAll(".zl-b").forEach((e) => (e.textContent = S.compareMode));
}

function showClamp(meta) {
  const el = $("clamp");
  if (meta.clamped && meta.clamped.length) {
    el.hidden = false;
    el.textContent =
      "Points outside what the prototypes span: the weights were clamped in " +
      meta.clamped.map((c) => c.name).join(", ") + ".";
  } else {
    el.hidden = true;
    el.textContent = "";
  }
}

// ----------------------------------------------------------------- points
let circles = [];
function buildPoints() {
  const svg = $("points");
  svg.innerHTML = "";
  const irises = S.info.groups.irises || [];
  circles = S.base.map((_, i) => {
    const c = document.createElementNS("http://www.w3.org/2000/svg", "circle");
    const iris = irises.includes(i);
    c.setAttribute("r", iris ? 4.6 : 3.2);
    c.classList.toggle("iris", iris);
    c.dataset.index = i;
    svg.appendChild(c);
    return c;
  });
  drawPoints();
}
function drawPoints() {
  const pts = shownPoints();
  pts.forEach((p, i) => {
    circles[i].setAttribute("cx", p[0].toFixed(2));
    circles[i].setAttribute("cy", p[1].toFixed(2));
  });
}

function groupOf(i) {
  for (const [name, idx] of Object.entries(S.info.groups)) if (idx.includes(i)) return idx;
  return [i];
}

function framePos(ev) {
  const r = $("points").getBoundingClientRect();
  return [(ev.clientX - r.left) / S.scale, (ev.clientY - r.top) / S.scale];
}

// Ctrl-click (Cmd-click) picks points into a selection; dragging one of them moves them all
// (a mouth corner with its inner corner, the inner ends of the brows).  Escape clears it.
function toggleSelected(i) {
  if (S.selected.has(i)) S.selected.delete(i);
  else S.selected.add(i);
  circles.forEach((c, k) => c.classList.toggle("selected", S.selected.has(k)));
}
function clearSelected() {
  S.selected.clear();
  circles.forEach((c) => c.classList.remove("selected"));
}

// The point under the pointer: the nearest centre within a circle's reach (not the topmost
// circle, which hides a close neighbour: a mouth corner under its inner corner).
function pointAt(ev) {
  const [x, y] = framePos(ev);
  const pts = shownPoints();
  const reach = 4.5;
  let best = -1, bestD = reach * reach;
  pts.forEach((p, i) => {
    const d = (p[0] - x) ** 2 + (p[1] - y) ** 2;
    if (d <= bestD) {
      best = i;
      bestD = d;
    }
  });
  return best;
}

let drag = null;
function onDown(ev) {
  const hit = pointAt(ev);
  const sel = $("group").value;
  let moving = null;
  if (hit >= 0 && (ev.ctrlKey || ev.metaKey)) {
    ev.preventDefault();
    toggleSelected(hit);
    return;
  }
  if (sel !== "point" && sel !== "its-group" && S.info.groups[sel]) moving = S.info.groups[sel];
  else if (hit >= 0) {
    const i = hit;
    if (ev.shiftKey || sel === "its-group") moving = groupOf(i);
    else if (S.selected.has(i)) moving = [...S.selected];
    else moving = [i];
  }
  if (!moving) return;
  if (S.intensity < 0.05) {
    setStatus("intensity is 0 %: raise it to drag", true);
    return;
  }
  ev.preventDefault();
  $("points").setPointerCapture(ev.pointerId);
  drag = { start: framePos(ev), from: clone(S.base), moving, before: snapshot() };
  moving.forEach((i) => circles[i].classList.add(moving.length > 1 ? "group" : "active"));
}
function onMove(ev) {
  if (!drag) {
    hoverRegion(ev);
    return;
  }
  const t = performance.now();
  const [x, y] = framePos(ev);
  const dx = (x - drag.start[0]) / S.intensity;
  const dy = (y - drag.start[1]) / S.intensity;
  for (const i of drag.moving) S.base[i] = [drag.from[i][0] + dx, drag.from[i][1] + dy];
  drawPoints();
  requestRender(t);
}
function onUp() {
  if (!drag) return;
  drag.moving.forEach((i) => circles[i].classList.remove("group", "active"));
  const moved = JSON.stringify(drag.from) !== JSON.stringify(S.base);
  if (moved) {
    S.history.push(drag.before);
    S.future = [];
    updateButtons();
  }
  drag = null;
  updateRegions();
}

// ---------------------------------------------------------------- regions
// The region map lives in the reference geometry; the server warps it onto the shown points
// (as the face is warped) and answers a PNG of region + 1 per pixel.  Fetched when the overlay
// is on and the points changed, one request at a time, not while dragging.
const regionColours = []; // [r, g, b] per region
function hslColour(h, s, l) {
  const k = (n) => (n + h / 30) % 12;
  const a = s * Math.min(l, 1 - l);
  const f = (n) => l - a * Math.max(-1, Math.min(k(n) - 3, 9 - k(n), 1));
  return [Math.round(255 * f(0)), Math.round(255 * f(8)), Math.round(255 * f(4))];
}
async function updateRegions() {
  const R = S.regions;
  if (!$("show-regions").checked) return;
  const points = shownPoints();
  const key = JSON.stringify(points);
  if (key === R.key) return;
  if (R.inFlight) {
    R.dirty = true;
    return;
  }
  R.inFlight = true;
  R.dirty = false;
  try {
    const res = await fetch("/api/regions", {
      method: "POST",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ points }),
    });
    if (res.ok) {
      const opts = { colorSpaceConversion: "none", premultiplyAlpha: "none" };
      const bitmap = await createImageBitmap(await res.blob(), opts);
      const W = S.info.frame.width, H = S.info.frame.height;
      const c = document.createElement("canvas");
      c.width = W;
      c.height = H;
      const ctx = c.getContext("2d", { willReadFrequently: true });
      ctx.drawImage(bitmap, 0, 0);
      bitmap.close();
      const rgba = ctx.getImageData(0, 0, W, H).data;
      const labels = new Uint8Array(W * H);
      for (let i = 0; i < labels.length; i++) labels[i] = rgba[4 * i];
      R.labels = labels;
      R.key = key;
      R.fetched += 1;
      paintRegions();
    } else {
      S.errors.push("regions " + res.status);
    }
  } catch (err) {
    S.errors.push(String(err));
  } finally {
    R.inFlight = false;
  }
  if (R.dirty && !drag) updateRegions();
  else settleIdle();
}
function paintRegions() {
  const layer = $("regions-layer");
  const ctx = layer.getContext("2d");
  ctx.clearRect(0, 0, layer.width, layer.height);
  const labels = S.regions.labels;
  if (!$("show-regions").checked || !labels) return;
  const img = ctx.createImageData(layer.width, layer.height);
  const d = img.data;
  for (let i = 0; i < labels.length; i++) {
    const r = labels[i];
    if (!r) continue;
    const c = regionColours[r - 1];
    d[4 * i] = c[0];
    d[4 * i + 1] = c[1];
    d[4 * i + 2] = c[2];
    d[4 * i + 3] = 90;
  }
  ctx.putImageData(img, 0, 0);
}
function regionAt(x, y) {
  const labels = S.regions.labels;
  const W = S.info.frame.width, H = S.info.frame.height;
  const i = Math.floor(y), j = Math.floor(x);
  if (!labels || i < 0 || j < 0 || i >= H || j >= W) return -1;
  return labels[i * W + j] - 1;
}
function hoverRegion(ev) {
  const tip = $("tooltip");
  if (!$("show-regions").checked || !S.lastMeta) {
    tip.hidden = true;
    return;
  }
  const [x, y] = framePos(ev);
  const r = regionAt(x, y);
  if (r < 0) {
    tip.hidden = true;
    return;
  }
  const names = S.info.prototypes.map((p) => p.name);
  const top = (S.lastMeta.top[r] || []).map(([k, w]) => `  ${names[k]}: ${w.toFixed(2)}`);
  const mode = S.lastMeta.region_modes && S.lastMeta.region_modes[r];
  tip.textContent = `${S.info.region_names[r]}${mode ? ", " + mode : ""}\n${top.join("\n")}`;
  tip.hidden = false;
  const wrap = $("stage-wrap").getBoundingClientRect();
  tip.style.left = ev.clientX - wrap.left + 14 + "px";
  tip.style.top = ev.clientY - wrap.top + 14 + "px";
}

// -------------------------------------------------------------- prototypes
function loadPrototype(k) {
  pushHistory();
  S.base = clone(S.info.prototypes[k].points);
  $("mix-a").value = k;
  $("mix").value = 0;
  markThumbs();
  drawPoints();
  requestRender();
}
function mix() {
  const a = S.info.prototypes[+$("mix-a").value].points;
  const b = S.info.prototypes[+$("mix-b").value].points;
  const t = +$("mix").value / 100;
  S.base = a.map((p, i) => [(1 - t) * p[0] + t * b[i][0], (1 - t) * p[1] + t * b[i][1]]);
  markThumbs();
  drawPoints();
  requestRender();
}
function markThumbs() {
  document.querySelectorAll("#thumbs img").forEach((img, k) => {
    img.classList.toggle("a", k === +$("mix-a").value);
    img.classList.toggle("b", k === +$("mix-b").value);
  });
}

// ----------------------------------------------------------------- export
function download(blob, name) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = name;
  document.body.appendChild(a);
  a.click();
  setTimeout(() => {
    URL.revokeObjectURL(a.href);
    a.remove();
  }, 1000);
}
function pointsDocument(points) {
  return { frames: [0], fps: 30, points: [points] };
}
async function exportPng() {
  const res = await fetch("/api/render", {
    method: "POST",
    headers: { "Content-Type": "application/json" },
    body: JSON.stringify({ points: shownPoints(), mode: S.mode, format: "png", client: "export", drop_stale: false }),
  });
  if (!res.ok) {
    setStatus("export failed: " + (await res.json()).error, true);
    return;
  }
  download(await res.blob(), `facedetail-studio-${S.mode}.png`);
}
function exportJson() {
  const doc = pointsDocument(shownPoints());
  download(new Blob([JSON.stringify(doc)], { type: "application/json" }), "facedetail-studio-points.json");
  // The studio keeps the head where the neutral's is; the CLI fits a pose on the stable points
  // (nose, eye corners), which moves the face when those were dragged.  Say by how much.
  const shift = S.lastMeta ? S.lastMeta.pose_shift : 0;
  const el = $("pose-note");
  el.hidden = !(shift > 0.5);
  el.textContent = el.hidden
    ? ""
    : `The nose or eye-corner points were moved: facedetail synthesize --points fits the ` +
      `head pose on them, so its image shows this face moved by up to ${shift.toFixed(1)} px.`;
}

// -------------------------------------------------------------- keyframes
function listKeyframes() {
  const ol = $("keyframes");
  ol.innerHTML = "";
  S.keyframes.forEach((k, i) => {
    const li = document.createElement("li");
    li.textContent = `${k.duration.toFixed(1)} s`;
    const rm = document.createElement("button");
    rm.textContent = "×";
    rm.title = "remove";
    rm.onclick = () => {
      S.keyframes.splice(i, 1);
      listKeyframes();
    };
    li.appendChild(rm);
    ol.appendChild(li);
  });
  const total = S.keyframes.reduce((s, k) => s + k.duration, 0);
  $("kf-status").textContent = S.keyframes.length
    ? `${S.keyframes.length} keyframes, ${total.toFixed(1)} s (limit ${S.info.limits.max_keyframes}, ${S.info.limits.max_total} s)`
    : "";
  $("kf-render").disabled = !S.keyframes.length;
}
function addKeyframe() {
  const d = +$("kf-duration").value;
  const L = S.info.limits;
  if (!(d > 0 && d <= L.max_duration)) {
    setStatus(`a keyframe lasts between 0 and ${L.max_duration} s`, true);
    return;
  }
  if (S.keyframes.length >= L.max_keyframes) {
    setStatus(`at most ${L.max_keyframes} keyframes`, true);
    return;
  }
  S.keyframes.push({ points: shownPoints(), duration: d, mode: S.mode });
  listKeyframes();
}
async function renderVideo() {
  const res = await fetch("/api/video", {
    method: "POST",
    headers: { "Content-Type": "application/json" },
    body: JSON.stringify({
      mode: S.mode,
      keyframes: S.keyframes.map((k) => ({ points: k.points, duration: k.duration })),
    }),
  });
  const job = await res.json();
  if (!res.ok) {
    $("kf-status").textContent = "render refused: " + job.error;
    return;
  }
  const bar = $("kf-progress");
  const link = $("kf-download");
  bar.hidden = false;
  link.hidden = true;
  $("kf-render").disabled = true;
  for (;;) {
    const st = await (await fetch(`/api/video/${job.id}`)).json();
    bar.max = st.total;
    bar.value = st.done;
    $("kf-status").textContent = `${st.state}: ${st.done}/${st.total} frames`;
    if (st.state === "done") {
      link.href = `/api/video/${job.id}/mp4`;
      link.hidden = false;
      break;
    }
    if (st.state === "failed" || st.state === "cancelled" || st.error) {
      $("kf-status").textContent = `render ${st.state}: ${st.error}`;
      break;
    }
    await new Promise((r) => setTimeout(r, 300));
  }
  $("kf-render").disabled = false;
}

// ------------------------------------------------------------------- init
async function init() {
  const res = await fetch("/api/model");
  S.info = await res.json();
  S.background = await createImageBitmap(await (await fetch("/api/background")).blob());
  const W = S.info.frame.width, H = S.info.frame.height;
  S.scale = Math.min(1, 640 / Math.max(W, H));
  for (const id of ["face", "face-compare", "regions-layer"]) {
    const c = $(id);
    c.width = W;
    c.height = H;
    c.style.width = W * S.scale + "px";
    c.style.height = H * S.scale + "px";
  }
  const svg = $("points");
  svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
  svg.setAttribute("width", W * S.scale);
  svg.setAttribute("height", H * S.scale);
  S.neutral = clone(S.info.neutral);
  S.base = clone(S.info.neutral);
  const nr = S.info.region_names.length;
  for (let r = 0; r < nr; r++) regionColours.push(hslColour((r * 137.5) % 360, 0.8, 0.55));

  const group = $("group");
  const its = document.createElement("option");
  its.value = "its-group";
  its.textContent = "the point's group";
  group.appendChild(its);
  for (const name of Object.keys(S.info.groups)) {
    const o = document.createElement("option");
    o.value = name;
    o.textContent = `the ${name} (drag anywhere)`;
    group.appendChild(o);
  }
  for (const id of ["mode", "compare-mode"]) {
    for (const m of S.info.modes) {
      const o = document.createElement("option");
      o.value = o.textContent = m;
      $(id).appendChild(o);
    }
  }
  $("mode").value = S.mode;
  $("compare-mode").value = S.compareMode;
  const thumbs = $("thumbs");
  S.info.prototypes.forEach((p, k) => {
    const img = document.createElement("img");
    img.src = `/api/thumb/${k}`;
    img.alt = img.title = p.name;
    img.onclick = () => loadPrototype(k);
    thumbs.appendChild(img);
    for (const id of ["mix-a", "mix-b"]) {
      const o = document.createElement("option");
      o.value = k;
      o.textContent = p.name;
      $(id).appendChild(o);
    }
  });
  $("mix-b").value = Math.min(1, S.info.prototypes.length - 1);
  markThumbs();

  svg.addEventListener("pointerdown", onDown);
  svg.addEventListener("pointermove", onMove);
  svg.addEventListener("pointerup", onUp);
  svg.addEventListener("pointercancel", onUp);
  svg.addEventListener("pointerleave", () => ($("tooltip").hidden = true));
  $("intensity").addEventListener("pointerdown", () => pushHistory());
  $("intensity").addEventListener("keydown", () => pushHistory());
  $("intensity").addEventListener("input", (e) => {
    S.intensity = +e.target.value / 100;
    $("intensity-out").textContent = e.target.value + " %";
    drawPoints();
    requestRender();
  });
  $("mode").addEventListener("change", (e) => {
    S.mode = e.target.value;
    requestRender();
  });
  $("compare").addEventListener("change", (e) => {
    S.compare = e.target.checked;
    requestRender();
  });
  $("compare-mode").addEventListener("change", (e) => {
    S.compareMode = e.target.value;
    if (S.compare) requestRender();
  });
  $("flip").addEventListener("change", (e) => {
    S.flip = e.target.checked;
    paintViews();
  });
  setInterval(() => {
    if (S.compare && S.flip) {
      S.flipShowB = !S.flipShowB;
      paintViews();
    }
  }, 900);
  $("zoom-on").addEventListener("change", paintZoom);
  $("show-regions").addEventListener("change", () => {
    paintRegions();
    updateRegions();
  });
  $("show-points").addEventListener("change", (e) => svg.classList.toggle("hidden", !e.target.checked));
  $("mix").addEventListener("pointerdown", () => pushHistory());
  $("mix").addEventListener("input", mix);
  $("mix-a").addEventListener("change", mix);
  $("mix-b").addEventListener("change", mix);
  $("undo").onclick = undo;
  $("redo").onclick = redo;
  $("reset").onclick = () => {
    pushHistory();
    restore({ base: S.neutral, intensity: 1 });
  };
  $("export-png").onclick = exportPng;
  $("export-json").onclick = exportJson;
  $("kf-add").onclick = addKeyframe;
  $("kf-render").onclick = renderVideo;
  document.addEventListener("keydown", (e) => {
    if (e.key === "Escape") clearSelected();
    if ((e.ctrlKey || e.metaKey) && e.key.toLowerCase() === "z") {
      e.preventDefault();
      if (e.shiftKey) redo();
      else undo();
    }
  });
  buildPoints();
  updateButtons();
  listKeyframes();
  paintRegions();
  requestRender();
  await S.idle();
  document.body.dataset.ready = "1";
}

init().catch((err) => setStatus("could not start: " + err, true));
