// The playground: a viewer of the scene in the editor, rendered by POST /render as it changes,
// and a color converter (POST /convert). Plain JS: the page is served as is, nothing is built.
"use strict";

const $ = (id) => document.getElementById(id);
const SOURCES = ["rgb", "srgb", "xyz", "xyy", "yiq", "cmy", "cmyk", "hsv", "hls", "lab", "wavelength"];
const TARGETS = ["rgb", "srgb", "xyz", "xyy", "yiq", "cmy", "cmyk", "hsv", "hls", "lab", "dominant"];
const COMPONENTS = {rgb: "R G B", srgb: "R′ G′ B′", xyz: "X Y Z", xyy: "x y Y", yiq: "Y I Q", cmy: "C M Y",
                    cmyk: "C M Y K", hsv: "H S V", hls: "H L S", lab: "L* a* b*", wavelength: "λ (nm)",
                    dominant: "λd (nm) purity Y"};
const RENDER_DEFAULTS = {shading: "phong", specular: "blinn", cull: "back", samples: 1, encoding: "linear", depth: "plane"};
const CAMERA_DEFAULTS = {eye: [0, 0, 5], target: [0, 0, 0], up: [0, 1, 0]};
const EXTENSIONS = {png: "png", exr: "exr", tiff: "tif"};
const AOV_NOTES = {
  color: "",
  depth: "Depth: black at the nearest surface, light grey at the farthest, white where nothing was drawn "
       + "(stretched to be seen; Download saves the 16-bit PNG, 0 at near and 65535 at far, or float EXR).",
  faces: "Faces: green where the cull mode keeps a face, red where it culls it.",
};

// ---- JSON text: where a path is, and writing values compactly ------------------------------

// The tokens of a JSON path as the service writes it: objects[0].material.ka -> objects, 0, material, ka.
function pathTokens(path) {
  return [...path.matchAll(/([^.[\]]+)|\[(\d+)\]/g)].map((m) => (m[2] === undefined ? m[1] : Number(m[2])));
}

// The span of the deepest part of a path found in a JSON text: {start, end} covers `"key": value` for a
// member, the value for an element; valueStart is where the value begins; matched counts the tokens found.
function locate(text, tokens) {
  let i = 0;
  const ws = () => { while (i < text.length && " \t\r\n".includes(text[i])) i++; };
  const skipString = () => { for (i++; i < text.length && text[i] !== '"'; i++) if (text[i] === "\\") i++; i++; };
  const skipValue = () => {
    if (text[i] === '"') return skipString();
    if (text[i] !== "{" && text[i] !== "[") { while (i < text.length && !",]} \t\r\n".includes(text[i])) i++; return; }
    let depth = 0;
    do {
      if (text[i] === '"') { skipString(); continue; }
      if (text[i] === "{" || text[i] === "[") depth++;
      else if (text[i] === "}" || text[i] === "]") depth--;
      i++;
    } while (depth > 0 && i < text.length);
  };
  ws();
  let found = {start: i, valueStart: i, end: text.length, matched: 0};
  for (const token of tokens) {
    const opener = typeof token === "number" ? "[" : "{";
    if (text[i] !== opener) break;
    i++;
    let hit = null;
    for (let index = 0; ; index++) {
      ws();
      if (text[i] === "]" || text[i] === "}" || i >= text.length) break;
      const start = i;
      let key = index;
      if (opener === "{") {
        skipString();
        try { key = JSON.parse(text.slice(start, i)); } catch { return found; }
        ws(); i++; ws();  // the colon
      }
      const valueStart = i;
      if (key === token) { hit = {start, valueStart}; break; }
      skipValue(); ws();
      if (text[i] === ",") i++;
    }
    if (!hit) break;
    i = hit.valueStart;
    skipValue();
    found = {start: hit.start, valueStart: hit.valueStart, end: i, matched: found.matched + 1};
    i = hit.valueStart;
  }
  return found;
}

// A number written short: what the editor shows of a value the page computed.
const short = (x) => (Number.isInteger(x) ? String(x) : String(+x.toFixed(4)));

function compact(value) {
  if (Array.isArray(value)) return `[${value.map(compact).join(", ")}]`;
  if (value && typeof value === "object") {
    return `{${Object.entries(value).map(([k, v]) => `${JSON.stringify(k)}: ${compact(v)}`).join(", ")}}`;
  }
  return typeof value === "number" ? short(value) : JSON.stringify(value);
}

// Indented JSON whose short parts (number lists, small objects) stay on one line of the editor;
// lead is what precedes the value on its line after the indent (a member's key).
function pretty(value, indent = "", lead = 0) {
  const one = compact(value);
  if (one.length + indent.length + lead <= 64 || !value || typeof value !== "object") return one;
  const inner = indent + "  ";
  if (Array.isArray(value)) return `[\n${value.map((v) => inner + pretty(v, inner)).join(",\n")}\n${indent}]`;
  const members = Object.entries(value).map(([k, v]) => {
    const key = `${JSON.stringify(k)}: `;
    return `${inner}${key}${pretty(v, inner, key.length)}`;
  });
  return `{\n${members.join(",\n")}\n${indent}}`;
}

// The text with a top-level member's value replaced (or the member added first).
function withMember(text, key, value) {
  const at = locate(text, [key]);
  if (at.matched === 1) return text.slice(0, at.valueStart) + pretty(value, "  ", key.length + 4) + text.slice(at.end);
  const open = text.indexOf("{") + 1;
  const empty = /^\s*}/.test(text.slice(open));
  return `${text.slice(0, open)}\n  ${JSON.stringify(key)}: ${pretty(value, "  ", key.length + 4)}${empty ? "\n" : ","}${text.slice(open)}`;
}

// ---- the editor and its error mark ----------------------------------------------------------

const editor = $("scene");
const escapeHtml = (s) => s.replace(/[&<>]/g, (c) => ({"&": "&amp;", "<": "&lt;", ">": "&gt;"}[c]));

function markSpan(start, end) {
  const text = editor.value;
  $("scene-highlight").innerHTML = escapeHtml(text.slice(0, start)) + "<mark>" + escapeHtml(text.slice(start, end))
    + "</mark>" + escapeHtml(text.slice(end)) + "\n";
  const mark = $("scene-highlight").querySelector("mark");
  editor.scrollTop = Math.max(0, mark.offsetTop - editor.clientHeight / 3);
  editor.scrollLeft = Math.max(0, mark.offsetLeft - 40);
  followScroll();
}

function clearMark() { $("scene-highlight").textContent = ""; }
function followScroll() {
  $("scene-highlight").scrollTop = editor.scrollTop;
  $("scene-highlight").scrollLeft = editor.scrollLeft;
}

// Marks where an error is: its JSON path, or the line and column of a JSON syntax error.
function markError(problem) {
  const text = editor.value;
  if (problem.field && !problem.field.startsWith("query.") && problem.field !== "scene") {
    const at = locate(text, pathTokens(problem.field));
    if (at.matched > 0) return markSpan(at.start, at.end);
  }
  const where = /line (\d+) column (\d+)/.exec(problem.message || "");
  if (where) {
    const lines = text.split("\n").slice(0, Number(where[1]) - 1);
    const start = lines.reduce((n, line) => n + line.length + 1, 0) + Number(where[2]) - 1;
    markSpan(start, Math.min(text.length, start + 1));
  }
}

function sceneDoc() {
  try { return JSON.parse(editor.value); } catch (e) { showError(`the scene is not JSON: ${e.message}`); return null; }
}

function setScene(text) {
  editor.value = text;
  clearMark();
  syncControls();
}

// ---- rendering: one request in flight, the newest scene next --------------------------------

const view = {inFlight: false, dirty: false, frames: 0, url: null, blob: null, shownAt: [], showing: Promise.resolve()};
const files = new Map();  // mesh file name -> File, sent as multipart parts
let exampleText = "";  // the example as loaded, to tell whether it was edited

function requestRender() {
  view.dirty = true;
  if (!view.inFlight) pump();
}

async function pump() {
  view.inFlight = true;
  $("viewer").dataset.busy = "1";
  try {
    while (view.dirty) {
      view.dirty = false;
      await renderOnce();
    }
  } finally {
    view.inFlight = false;
    await view.showing;
    if (!view.inFlight) $("viewer").dataset.busy = "0";
  }
}

function renderRequest(text, query) {
  let body = text, headers = {"Content-Type": "application/json"};
  if (files.size) {
    body = new FormData();
    body.append("scene", text);
    for (const [name, file] of files) body.append(name, file, name);
    headers = {};
  }
  return fetch(`/render?${new URLSearchParams(query)}`, {method: "POST", headers, body});
}

// The next request leaves as soon as an image has arrived; images are decoded and shown in order meanwhile.
async function renderOnce() {
  const text = editor.value, aov = $("aov").value;
  const sent = performance.now();
  let response;
  try {
    response = await renderRequest(text, {aov});
  } catch (e) {
    view.showing = view.showing.then(() => showError(`the server did not answer: ${e.message}`));
    return;
  }
  if (!response.ok) {
    view.showing = view.showing.then(() => showProblem(response, text));
    return;
  }
  const blob = await response.blob();
  const roundTrip = performance.now() - sent;
  const shown = aov === "depth" ? depthForDisplay(blob) : blob;
  view.showing = view.showing.then(async () => show(blob, await shown, text)).then(() => showStats(response, blob, roundTrip))
    .catch((e) => showError(`the image could not be shown: ${e.message}`));
}

// blob: the image as the server sent it (what Download saves); shown: what the page displays of it.
async function show(blob, shown, text) {
  const url = URL.createObjectURL(shown);
  const next = new Image();
  next.src = url;
  try { await next.decode(); } catch { URL.revokeObjectURL(url); return; }
  const image = $("image");
  image.src = url;
  if (view.url) URL.revokeObjectURL(view.url);
  Object.assign(view, {url, blob, text});
  view.frames++;
  image.dataset.frames = view.frames;
  for (const element of [image, $("viewer"), $("stats")]) element.classList.remove("stale");
  $("placeholder").hidden = true;
  $("render-error").textContent = "";
  if (editor.value === text) clearMark();
  view.shownAt = [...view.shownAt.slice(-9), performance.now()];
}

async function showProblem(response, text) {
  let problem;
  try { problem = await response.json(); } catch { problem = {message: response.statusText}; }
  showError(`${response.status}: ${problem.message}`);
  if (editor.value === text) markError(problem);  // in a text edited since, the place would be wrong
}

function showError(message) {
  $("render-error").textContent = message;
  for (const id of ["image", "viewer", "stats"]) $(id).classList.add("stale");
}

// ---- the depth buffer, stretched for the eye ---------------------------------------------------

// The 16-bit gray PNG of ?aov=depth as numbers: 0 at near, 65535 at far and where nothing was drawn.
async function depthValues(blob) {
  const bytes = new Uint8Array(await blob.arrayBuffer()), data = new DataView(bytes.buffer);
  const chunks = [];
  let width = 0, height = 0;
  for (let at = 8; at < bytes.length; at += 12 + data.getUint32(at)) {
    const type = String.fromCharCode(...bytes.subarray(at + 4, at + 8)), body = bytes.subarray(at + 8, at + 8 + data.getUint32(at));
    if (type === "IHDR") {
      [width, height] = [data.getUint32(at + 8), data.getUint32(at + 12)];
      if (body[8] !== 16 || body[9] !== 0 || body[12] !== 0) throw new Error("not a 16-bit gray PNG");
    } else if (type === "IDAT") chunks.push(body);
  }
  const inflated = new Blob(chunks).stream().pipeThrough(new DecompressionStream("deflate"));
  const rows = new Uint8Array(await new Response(inflated).arrayBuffer());
  const stride = 2 * width, out = new Uint8Array(stride * height);
  for (let y = 0; y < height; y++) unfilter(rows, y * (stride + 1), out, y * stride, stride, y > 0);
  const depth = new Uint16Array(width * height);
  for (let i = 0; i < depth.length; i++) depth[i] = (out[2 * i] << 8) | out[2 * i + 1];
  return {width, height, depth};
}

// One row of a PNG undone of its filter (2 bytes a pixel), after the row above it.
function unfilter(rows, from, out, to, stride, above) {
  const filter = rows[from];
  for (let x = 0; x < stride; x++) {
    const a = x >= 2 ? out[to + x - 2] : 0, b = above ? out[to + x - stride] : 0;
    const c = x >= 2 && above ? out[to + x - stride - 2] : 0;
    let predicted = 0;
    if (filter === 1) predicted = a;
    else if (filter === 2) predicted = b;
    else if (filter === 3) predicted = (a + b) >> 1;
    else if (filter === 4) {
      const p = a + b - c, pa = Math.abs(p - a), pb = Math.abs(p - b), pc = Math.abs(p - c);
      predicted = pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
    }
    out[to + x] = (rows[from + 1 + x] + predicted) & 255;
  }
}

// Depth as the eye can read it: black at the nearest surface drawn, light grey (224) at the farthest,
// white where nothing was drawn; the 16-bit buffer itself would look black for a far plane far away.
async function depthForDisplay(blob) {
  const {width, height, depth} = await depthValues(blob);
  let near = 65535, far = 0;
  for (const d of depth) if (d < 65535) { near = Math.min(near, d); far = Math.max(far, d); }
  const pixels = new ImageData(width, height);
  for (let i = 0; i < depth.length; i++) {
    const d = depth[i];
    const gray = d === 65535 ? 255 : far > near ? Math.floor(((d - near) * 224) / (far - near) + 0.5) : 0;
    pixels.data.set([gray, gray, gray, 255], 4 * i);
  }
  const canvas = new OffscreenCanvas(width, height);
  canvas.getContext("2d").putImageData(pixels, 0, 0);
  return canvas.convertToBlob({type: "image/png"});
}

// ---- statistics in words and a bar of the stages' times -------------------------------------

const count = (n) => Number(n).toLocaleString("en-US");
const STAGES = [["parse", "parse"], ["setup", "setup"], ["cull_clip", "cull"], ["raster", "raster"],
                ["shade", "shade"], ["resolve", "resolve"], ["encode", "encode"]];

function statsWords(s, doc) {
  const render = {...RENDER_DEFAULTS, ...(doc && doc.render)};
  const parts = [`${count(s.triangles_rasterized)} of ${count(s.triangles_in)} triangles drawn`];
  if (render.cull !== "none") parts.push(`${count(s.triangles_culled)} ${render.cull} faces culled`);
  if (s.triangles_outside) parts.push(`${count(s.triangles_outside)} outside the view`);
  if (s.objects_outside) parts.push(`${count(s.objects_outside)} whole objects outside`);
  if (s.triangles_clipped) parts.push(`${count(s.triangles_clipped)} clipped at the near plane`);
  if (s.triangles_edge_on) parts.push(`${count(s.triangles_edge_on)} edge-on`);
  const depth = `${count(s.fragments_tested)} fragments depth-tested, ${count(s.fragments_passed)} passed`;
  const shaded = `${count(s.samples_shaded)} samples shaded by ${count(s.lights_expanded)} light`
    + `${s.lights_expanded === 1 ? "" : "s"} (${s.simd})`;
  return `${parts.join(", ")}. ${depth}; ${shaded}.`;
}

function stageTimes(header) {
  const ms = Object.fromEntries((header || "").split(",").map((part) => {
    const [name, ...params] = part.trim().split(";");
    const dur = params.find((p) => p.startsWith("dur="));
    return [name, dur ? Number(dur.slice(4)) : 0];
  }));
  return STAGES.map(([key, label]) => ({label, ms: ms[key] || 0}));
}

function showStats(response, blob, roundTripMs) {
  const stats = JSON.parse(response.headers.get("X-Zraster-Stats"));
  const doc = (() => { try { return JSON.parse(view.text); } catch { return null; } })();
  const samples = (doc && doc.render && doc.render.samples) || 1;
  const size = doc ? `${doc.width ?? 512}×${doc.height ?? 512}, ${samples} sample${samples === 1 ? "" : "s"} a pixel, ` : "";
  $("stats-words").textContent = `${statsWords(stats, doc)} ${size}${(blob.size / 1024).toFixed(0)} KiB of PNG.`;
  const stages = stageTimes(response.headers.get("Server-Timing"));
  const total = stages.reduce((t, s) => t + s.ms, 0) || 1;
  $("stage-bar").replaceChildren(...stages.map((s) => {
    const bar = document.createElement("span");
    bar.className = `stage-${s.label}`;
    bar.style.width = `${(100 * s.ms) / total}%`;
    bar.title = `${s.label} ${s.ms.toFixed(2)} ms`;
    return bar;
  }));
  $("stage-legend").replaceChildren(...stages.map((s) => {
    const item = document.createElement("li");
    item.innerHTML = `<i class="stage-${s.label}"></i>${s.label} ${s.ms.toFixed(s.ms < 10 ? 2 : 1)} ms`;
    return item;
  }), Object.assign(document.createElement("li"), {textContent: `server ${total.toFixed(1)} ms, round trip ${roundTripMs.toFixed(0)} ms`}));
  $("aov-note").textContent = AOV_NOTES[$("aov").value];
  const times = view.shownAt;
  if (times.length >= 5 && times.at(-1) - times[0] < 3000) {
    $("rate").textContent = `${((1000 * (times.length - 1)) / (times.at(-1) - times[0])).toFixed(0)} frames/s.`;
  }
}

// ---- orbit and zoom --------------------------------------------------------------------------

const sub = (a, b) => a.map((x, i) => x - b[i]);
const add = (a, b) => a.map((x, i) => x + b[i]);
const scale = (a, k) => a.map((x) => x * k);
const dot = (a, b) => a.reduce((t, x, i) => t + x * b[i], 0);
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const unit = (a) => scale(a, 1 / Math.hypot(...a));

// The eye turned about the camera's up through its target (yaw), and up or down toward it (pitch),
// never onto the up axis, where the look-at would be undefined.
function orbitEye(eye, target, up, yaw, pitch) {
  const u = unit(up), offset = sub(eye, target), r = Math.hypot(...offset);
  const along = dot(offset, u);
  let flat = sub(offset, scale(u, along));
  if (Math.hypot(...flat) < 1e-12 * r) flat = cross(u, Math.abs(u[0]) < 0.9 ? [1, 0, 0] : [0, 0, 1]);
  flat = unit(flat);
  const side = cross(u, flat);
  const turned = add(scale(flat, Math.cos(yaw)), scale(side, Math.sin(yaw)));
  const polar = Math.min(Math.PI - 0.01, Math.max(0.01, Math.acos(Math.max(-1, Math.min(1, along / r))) - pitch));
  return add(target, add(scale(u, r * Math.cos(polar)), scale(turned, r * Math.sin(polar))));
}

const drag = {doc: null, camera: null, x: 0, y: 0};

function cameraOf(doc) {
  const camera = {...(doc.camera || {})};
  for (const [k, v] of Object.entries(CAMERA_DEFAULTS)) if (camera[k] === undefined) camera[k] = v;
  return camera;
}

function writeCamera(doc, camera) {
  doc.camera = camera;
  const shown = {...camera, eye: camera.eye.map((x) => +x.toFixed(4))};
  editor.value = withMember(editor.value, "camera", shown);
  clearMark();
  requestRender();
}

function startDrag(event) {
  if (event.button !== 0) return;
  const doc = sceneDoc();
  if (!doc) return;
  Object.assign(drag, {doc, camera: cameraOf(doc), x: event.clientX, y: event.clientY});
  $("viewer").setPointerCapture(event.pointerId);
  $("viewer").classList.add("dragging");
}

function moveDrag(event) {
  if (!drag.doc) return;
  const dx = event.clientX - drag.x, dy = event.clientY - drag.y;
  if (!dx && !dy) return;
  Object.assign(drag, {x: event.clientX, y: event.clientY});
  const c = drag.camera;
  c.eye = orbitEye(c.eye, c.target, c.up, -dx * 0.01, dy * 0.01);
  writeCamera(drag.doc, c);
}

// The keyboard orbits too: arrows turn the camera, + and - zoom.
const KEYS = {ArrowLeft: [0.1, 0], ArrowRight: [-0.1, 0], ArrowUp: [0, -0.1], ArrowDown: [0, 0.1]};
function orbitByKey(event) {
  if (event.key === "+" || event.key === "-") return zoomBy(event.key === "+" ? 0.9 : 1 / 0.9);
  const turn = KEYS[event.key];
  const doc = turn && sceneDoc();
  if (!doc) return;
  event.preventDefault();
  const camera = cameraOf(doc);
  camera.eye = orbitEye(camera.eye, camera.target, camera.up, ...turn);
  writeCamera(doc, camera);
}

function endDrag() {
  drag.doc = null;
  $("viewer").classList.remove("dragging");
}

function zoom(event) {
  event.preventDefault();
  zoomBy(Math.exp(Math.max(-3, Math.min(3, event.deltaY * 0.0015))));
}

function zoomBy(factor) {
  const doc = sceneDoc();
  if (!doc) return;
  const camera = cameraOf(doc);
  if (camera.projection === "orthographic") {
    camera.ortho_height = (camera.ortho_height ?? 2) * factor;
  } else {
    const offset = scale(sub(camera.eye, camera.target), factor);
    if (Math.hypot(...offset) > 1e-3) camera.eye = add(camera.target, offset);
  }
  writeCamera(doc, camera);
}

// ---- controls: the scene's render options, what to show, what to download -------------------

function syncControls() {
  let doc;
  try { doc = JSON.parse(editor.value); } catch { return; }
  const render = {...RENDER_DEFAULTS, ...(doc && doc.render)};
  for (const select of document.querySelectorAll("#controls select[data-field]")) {
    select.value = String(render[select.dataset.field]);
  }
}

function setRenderOption(event) {
  const doc = sceneDoc();
  if (!doc) return;
  const field = event.target.dataset.field;
  const value = field === "samples" ? Number(event.target.value) : event.target.value;
  editor.value = withMember(editor.value, "render", {...(doc.render || {}), [field]: value});
  clearMark();
  requestRender();
}

async function download() {
  const format = $("format").value, aov = $("aov").value, text = editor.value;
  let blob = view.blob;
  if (format !== "png" || view.text !== text || !blob) {
    const response = await renderRequest(text, {aov, format});
    if (!response.ok) return showProblem(response, text);
    blob = await response.blob();
  }
  const link = $("download-link");
  if (link.href) URL.revokeObjectURL(link.href);
  link.href = URL.createObjectURL(blob);
  link.download = `${$("example").value || "scene"}${aov === "color" ? "" : "-" + aov}.${EXTENSIONS[format]}`;
  link.click();
}

// ---- mesh files -------------------------------------------------------------------------------

// A mesh file joins the scene as an object; in an example not edited yet it takes the example's objects'
// place, keeping the camera and lights, so it is seen alone.
function addMeshFiles(event) {
  const doc = sceneDoc();
  if (doc && editor.value === exampleText) doc.objects = [];
  for (const file of event.target.files) {
    files.set(file.name, file);
    const named = JSON.stringify(file.name);
    if (doc && !editor.value.includes(`"file": ${named}`)) {
      doc.objects = [...(doc.objects || []), {mesh: {file: file.name}, material: {color: [0.8, 0.8, 0.8]}}];
    }
  }
  event.target.value = "";
  if (doc) setScene(pretty(doc));
  showFiles();
  requestRender();
}

function showFiles() {
  $("files").replaceChildren(...[...files.keys()].map((name) => {
    const item = document.createElement("li");
    const remove = Object.assign(document.createElement("button"), {textContent: "×", title: `do not send ${name}`});
    remove.addEventListener("click", () => { files.delete(name); showFiles(); requestRender(); });
    item.append(`${name} (${Math.ceil(files.get(name).size / 1024)} KiB)`, remove);
    return item;
  }));
}

// ---- the color converter ----------------------------------------------------------------------

function components() {
  const words = $("values").value.trim().split(/[\s,]+/).filter(Boolean);
  if (!words.length) throw new Error(`values: give the components (${COMPONENTS[$("from").value]}), e.g. 1 0 0`);
  return words.map((word) => {
    const x = Number(word);
    if (!Number.isFinite(x)) throw new Error(`values: ${JSON.stringify(word)} is not a number`);
    return x;
  });
}

async function convertTo(to, values) {
  const response = await fetch("/convert", {method: "POST", headers: {"Content-Type": "application/json"},
                                            body: JSON.stringify({from: $("from").value, to, values: [values]})});
  const answer = await response.json();
  if (!response.ok) throw new Error(answer.message);
  return answer.values[0];
}

async function convert() {
  $("convert-error").textContent = "";
  try {
    const values = components();
    const out = await convertTo($("to").value, values);
    const names = COMPONENTS[$("to").value].split(" ");
    $("converted").textContent = out.map((x) => +x.toFixed(6)).join(" ");
    $("converted-names").textContent = names.join(", ");
    showSwatch($("from").value === "srgb" ? values : await convertTo("srgb", values));
    await showDiagram(values);
  } catch (e) {
    $("convert-error").textContent = e.message;
    $("converted").textContent = "";
    $("converted-names").textContent = "";
    $("swatch").style.background = "transparent";
    $("gamut").textContent = "";
    $("diagram").removeAttribute("src");
  }
}

// The color on the CIE 1931 xy diagram, inside or outside the sRGB triangle (POST /convert/diagram).
async function showDiagram(values) {
  const response = await fetch("/convert/diagram", {method: "POST", headers: {"Content-Type": "application/json"},
                                                    body: JSON.stringify({from: $("from").value, values: [values]})});
  if (!response.ok) throw new Error((await response.json()).message);
  const diagram = $("diagram");
  if (diagram.src) URL.revokeObjectURL(diagram.src);
  diagram.src = URL.createObjectURL(await response.blob());
}

function showSwatch(srgb) {
  const tolerance = 1e-9;
  const outside = srgb.some((x) => x < -tolerance || x > 1 + tolerance);
  const bytes = srgb.map((x) => Math.round(255 * Math.min(1, Math.max(0, x))));
  $("swatch").style.background = `rgb(${bytes.join(", ")})`;
  $("gamut").className = outside ? "outside" : "";
  $("gamut").textContent = outside
    ? `Outside the sRGB gamut (sRGB ${srgb.map((x) => +x.toFixed(3)).join(", ")}): the swatch shows it clipped.`
    : `sRGB ${bytes.join(", ")} (#${bytes.map((b) => b.toString(16).padStart(2, "0")).join("")})`;
}

function options(select, names, chosen) {
  for (const name of names) select.add(new Option(name, name, false, name === chosen));
}

// ---- start --------------------------------------------------------------------------------------

async function loadExamples() {
  const examples = await (await fetch("/examples")).json();
  options($("example"), Object.keys(examples), "spheres_colored_lights");
  const show = () => {
    exampleText = pretty(examples[$("example").value]);
    setScene(exampleText);
    requestRender();
  };
  $("example").addEventListener("change", show);
  show();
}

let typing = 0;
editor.addEventListener("input", () => {
  clearMark();
  clearTimeout(typing);
  typing = setTimeout(() => { syncControls(); requestRender(); }, 350);
});
editor.addEventListener("scroll", followScroll);
editor.addEventListener("keydown", (e) => { if (e.key === "Enter" && (e.ctrlKey || e.metaKey)) { e.preventDefault(); requestRender(); } });
$("render").addEventListener("click", requestRender);
for (const select of document.querySelectorAll("#controls select[data-field]")) select.addEventListener("change", setRenderOption);
$("aov").addEventListener("change", requestRender);
$("download").addEventListener("click", download);
$("mesh-file").addEventListener("change", addMeshFiles);
$("viewer").addEventListener("pointerdown", startDrag);
$("viewer").addEventListener("pointermove", moveDrag);
$("viewer").addEventListener("pointerup", endDrag);
$("viewer").addEventListener("pointercancel", endDrag);
$("viewer").addEventListener("wheel", zoom, {passive: false});
$("viewer").addEventListener("keydown", orbitByKey);
options($("from"), SOURCES, "rgb");
options($("to"), TARGETS, "yiq");
$("convert").addEventListener("click", convert);
$("values").addEventListener("keydown", (e) => { if (e.key === "Enter") convert(); });
$("from").addEventListener("change", convert);
$("to").addEventListener("change", convert);
fetch("/version").then((r) => r.json()).then((v) => { $("version").textContent = `zraster ${v.package}, core ${v.core}`; });
loadExamples();
convert();
