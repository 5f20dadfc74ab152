// The live page: one WebSocket to the server, binary frames in (limbctl.serve.protocol), JSON commands out.
import { buildScene } from "/scene.js";

const $ = (id) => document.getElementById(id);
const HISTORY = 600; // plot samples kept (10 s at 60 frames/s)
// the page's state, for tests and measurements to wait on: frames received, the last one; drawn: pictures
// rendered, drawnT the simulated time [s] of the last, at resolution scale (1 full; lower while drawing is slow)
const stats = { frames: 0, bytes: 0, lastFrame: null, fps: 0, events: [], pushLatencyMs: [], ack: 0,
                playing: false, drawn: 0, drawnT: null, scale: 1 };
window.limbctl = stats;

let view = null, desc = null, playing = false, seq = 0;
const sent = new Map(); // seq of a push -> performance.now() when sent
const errHist = [], excHist = [];
let fpsCount = 0, fpsT0 = performance.now();

const ws = new WebSocket(`ws://${location.host}/ws`);
ws.binaryType = "arraybuffer";
function send(msg) {
  // a sequence number later than any this or another page sent (echoed back as the frames' ack)
  seq = Math.max(seq + 1, Date.now() % 4294967296);
  msg.seq = seq;
  if (ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(msg));
  return seq;
}
stats.send = send;
stats.sendRaw = (text) => ws.send(text);

function log(text, level = "info") {
  stats.events.push({ text, level });
  const d = document.createElement("div");
  d.textContent = text; d.className = level;
  const box = $("log");
  box.appendChild(d);
  while (box.children.length > 5) box.removeChild(box.firstChild);
}

ws.onopen = () => log("connected");
ws.onclose = () => log("disconnected from the server", "reset");
ws.onmessage = (ev) => {
  if (typeof ev.data === "string") return onJson(JSON.parse(ev.data));
  onFrame(ev.data);
};

function onJson(m) {
  if (m.type === "scene") setup(m);
  else if (m.type === "state") {
    playing = stats.playing = m.playing;
    $("play").textContent = playing ? "Pause" : "Play";
    $("speed").value = m.speed; $("speed-val").textContent = m.speed.toFixed(1) + "x";
    $("motion").value = m.motion; $("lin").value = m.linearization;
    if (desc && desc.kind === "model") { stats.stiffness = m.stiffness; showStiffness(); }
  } else if (m.type === "event") log(m.text, m.level);
}

function setup(m) {
  desc = m;
  view = buildScene($("canvas"), m);
  const fill = (sel, items, labels) => {
    sel.innerHTML = "";
    items.forEach((v, i) => { const o = document.createElement("option"); o.value = v;
      o.textContent = labels ? labels[i] : v; sel.appendChild(o); });
  };
  fill($("motion"), m.motions, m.motion_labels); // a clip shows as "clip: FILE.bvh"
  fill($("push-body"), m.push_bodies || m.bodies);
  fill($("plot-joint"), m.joints.map((_, i) => i), m.joints);
  $("push-body").value = m.bodies.includes("hand_r") ? "hand_r" : m.bodies[0];
  $("plot-joint").value = Math.max(0, m.joints.indexOf("elbow_flex_r"));
  if (m.kind === "model") setupModel(m);
  $("canvas").addEventListener("click", (e) => {
    const b = view.pick(e);
    if (b >= 0 && (!desc.push_bodies || desc.push_bodies.includes(desc.bodies[b]))) {
      $("push-body").value = desc.bodies[b]; log(`push target: ${desc.bodies[b]}`);
    }
  });
  requestAnimationFrame(draw);
}

function onFrame(buf) {
  if (!view) return;
  const dv = new DataView(buf);
  const magic = String.fromCharCode(dv.getUint8(0), dv.getUint8(1), dv.getUint8(2), dv.getUint8(3));
  if (magic === "LM01") return onModelFrame(buf);
  if (magic !== "LF01") { log("bad frame from the server", "refused"); return; }
  const f = { number: dv.getUint32(4, true), ack: dv.getUint32(8, true), t: dv.getFloat32(12, true),
              rtf: dv.getFloat32(16, true), err: dv.getFloat32(20, true), flags: dv.getUint8(24),
              nb: dv.getUint8(25), nj: dv.getUint8(26) };
  let o = 28;
  view.setPose(new Float32Array(buf, o, 7 * f.nb)); o += 28 * f.nb;
  if (f.flags & 1) { view.setGhost(new Float32Array(buf, o, 7 * f.nb)); o += 28 * f.nb; }
  const act = new Uint8Array(buf, o, 2 * f.nj); o += 2 * f.nj;
  const exc = new Uint8Array(buf, o, 2 * f.nj); o += 2 * f.nj;
  const satBytes = new Uint8Array(buf, o, (f.nj + 7) >> 3);
  const sat = []; for (let j = 0; j < f.nj; j++) sat.push((satBytes[j >> 3] >> (j & 7)) & 1);
  view.setActivation(Array.from(act, (v) => v / 255), sat);
  const now = performance.now();
  for (const [s, t0] of sent) {
    if (f.ack >= s) { stats.pushLatencyMs.push(now - t0); sent.delete(s); }
  }
  stats.frames++; stats.bytes += buf.byteLength; stats.lastFrame = f; stats.ack = f.ack; fpsCount++;
  if (now - fpsT0 >= 1000) { stats.fps = fpsCount * 1000 / (now - fpsT0); fpsCount = 0; fpsT0 = now; }
  const j = +$("plot-joint").value;
  errHist.push(f.err); excHist.push([exc[2 * j] / 255, exc[2 * j + 1] / 255, sat[j]]);
  if (errHist.length > HISTORY) { errHist.shift(); excHist.shift(); }
  const satNames = desc.joints.filter((_, i) => sat[i]);
  $("sat").textContent = satNames.length ? "saturated: " + satNames.join(", ") : "";
  $("readout").textContent = `t ${f.t.toFixed(2)} s | real-time factor ${f.rtf.toFixed(2)} | ` +
    `${stats.fps.toFixed(0)} frames/s | ${buf.byteLength} B/frame | error ${f.err.toFixed(2)} deg`;
  plotsDirty = true;
}

let plotsDirty = true;
function plot(canvas, series, ymax, colours, bands) {
  const c = canvas.getContext("2d"), w = canvas.width, h = canvas.height;
  c.clearRect(0, 0, w, h);
  const n = series[0].length; if (!n) return;
  const x = (i) => (i / (HISTORY - 1)) * w;
  if (bands) { c.fillStyle = "#ffe680"; bands.forEach((b, i) => { if (b) c.fillRect(x(i), 0, w / HISTORY + 1, h); }); }
  c.fillStyle = "#667"; c.font = "10px sans-serif"; c.fillText(ymax.toPrecision(2), 2, 10);
  series.forEach((s, k) => {
    c.strokeStyle = colours[k]; c.beginPath();
    s.forEach((v, i) => { const y = h - (Math.min(v, ymax) / ymax) * (h - 2) - 1; i ? c.lineTo(x(i), y) : c.moveTo(x(i), y); });
    c.stroke();
  });
}
function draw() {
  if (view.render()) { stats.drawn++; stats.drawnT = stats.lastFrame ? stats.lastFrame.t : null; }
  stats.scale = view.scale;
  if (plotsDirty && desc.kind === "model") { drawModelPlots(); plotsDirty = false; }
  if (plotsDirty) {
    const emax = Math.max(1, ...errHist);
    plot($("plot-err"), [errHist], emax, ["#333"]);
    plot($("plot-exc"), [excHist.map((e) => e[0]), excHist.map((e) => e[1])], 1, ["#d22", "#26d"],
         excHist.map((e) => e[2]));
    plotsDirty = false;
  }
  requestAnimationFrame(draw);
}

// controls
$("play").onclick = () => send({ type: playing ? "pause" : "play" });
$("step").onclick = () => send({ type: "step", n: 10 });
$("reset").onclick = () => send({ type: "reset" });
$("ghost").onchange = (e) => view && view.showGhost(e.target.checked);
$("speed").oninput = (e) => { $("speed-val").textContent = (+e.target.value).toFixed(1) + "x"; };
$("speed").onchange = (e) => send({ type: "speed", value: +e.target.value });
$("motion").onchange = (e) => send({ type: "motion", name: e.target.value });
$("cc").oninput = (e) => { $("cc-val").textContent = (+e.target.value).toFixed(2); };
$("cc").onchange = (e) => send({ type: "cocontraction", group: $("group").value, level: +e.target.value });
$("stiff").oninput = (e) => { $("stiff-val").textContent = `${e.target.value} N m/rad`; };
$("stiff").onchange = (e) => send({ type: "stiffness", group: $("group").value, value: +e.target.value });
$("lin").onchange = (e) => send({ type: "linearization", mode: e.target.value });
$("group").onchange = () => { if (desc && desc.kind === "model") showStiffness(); };
$("push").onclick = () => {
  const s = send({ type: "push", body: $("push-body").value, duration: +$("push-dur").value,
                   force: [+$("fx").value, +$("fy").value, +$("fz").value] });
  sent.set(s, performance.now());
};
$("plot-joint").onchange = () => { errHist.length = 0; excHist.length = 0; };

// --- a MuJoCo muscle model (serve --model; limbctl.serve.protocol.encode_model_frame) ----------------------
const palette = (n) => Array.from({ length: n }, (_, i) => `hsl(${Math.round((360 * i) / Math.max(n, 1))}, 75%, 42%)`);
function setupModel(m) {
  document.title = "limbctl serve: live model";
  // the model takes a target stiffness per group ("all", or one controlled DOF by name); co-contraction and
  // linearization are hidden (the law has no co-contraction term for MuJoCo's muscles; linearization is the
  // Hill pairs')
  const group = $("group");
  group.innerHTML = "";
  (m.group_choices || ["all"]).forEach((g) => { const o = document.createElement("option"); o.value = g;
    o.textContent = g === "all" ? "all joints" : g; group.appendChild(o); });
  for (const id of ["cc", "lin"]) {
    const label = $(id).closest("label");
    label.style.display = "none";
    if (label.nextElementSibling && label.nextElementSibling.tagName === "BR") label.nextElementSibling.style.display = "none";
  }
  const note = document.createElement("div");
  note.textContent = "stiffness: a target joint stiffness, reached by co-activating the muscles " +
                     "(co-contraction and linearization: Hill pairs only)";
  note.style.color = "#667";
  $("cc").closest("fieldset").appendChild(note);
  const elbow = m.joints.findIndex((j) => j.includes("elbow"));
  $("plot-joint").value = Math.max(0, elbow);
  if (m.push_default) $("push-body").value = m.push_default;
  $("fy").value = Math.round(Math.min(150, 0.1 * (m.force_max || 1500)));
  $("err-legend").textContent = "tracking error [deg]: largest (black), the joint below (red)";
  $("exc-legend").textContent = "(each muscle crossing it; yellow: one at its upper bound)";
}

function onModelFrame(buf) {
  const dv = new DataView(buf);
  const f = { number: dv.getUint32(4, true), ack: dv.getUint32(8, true), t: dv.getFloat32(12, true),
              rtf: dv.getFloat32(16, true), err: dv.getFloat32(20, true), flags: dv.getUint8(24),
              nb: dv.getUint16(26, true), nc: dv.getUint16(28, true), nu: dv.getUint16(30, true),
              ns: dv.getUint16(32, true), np: dv.getUint16(34, true) };
  let o = 36;
  view.setPose(new Float32Array(buf, o, 7 * f.nb)); o += 28 * f.nb;
  if (f.flags & 1) { view.setGhost(new Float32Array(buf, o, 7 * f.nb)); o += 28 * f.nb; }
  const errs = new Float32Array(buf, o, f.nc); o += 4 * f.nc;
  const pts = new Int16Array(buf, o, 3 * f.np); o += 6 * f.np;
  const counts = new Uint8Array(buf, o, f.ns); o += f.ns;
  const act = new Uint8Array(buf, o, f.nu); o += f.nu;
  const exc = new Uint8Array(buf, o, f.nu); o += f.nu;
  const satBytes = new Uint8Array(buf, o, (f.nu + 7) >> 3); o += (f.nu + 7) >> 3;
  const sat = []; for (let i = 0; i < f.nu; i++) sat.push((satBytes[i >> 3] >> (i & 7)) & 1);
  const unBytes = new Uint8Array(buf, o, (f.nc + 7) >> 3);
  const unreach = desc.joints.filter((_, c) => (unBytes[c >> 3] >> (c & 7)) & 1);
  noteUnreachable(unreach, f.t);
  view.setTendons(pts, counts, Array.from(act, (v) => v / 255), sat);
  const now = performance.now();
  for (const [s, t0] of sent) {
    if (f.ack >= s) { stats.pushLatencyMs.push(now - t0); sent.delete(s); }
  }
  stats.frames++; stats.bytes += buf.byteLength; stats.lastFrame = f; stats.ack = f.ack; fpsCount++;
  if (now - fpsT0 >= 1000) { stats.fps = fpsCount * 1000 / (now - fpsT0); fpsCount = 0; fpsT0 = now; }
  const j = +$("plot-joint").value, mus = desc.crossing[j] || [];
  errHist.push([f.err, Math.abs(errs[j])]);
  excHist.push([mus.map((i) => exc[i] / 255), mus.some((i) => sat[i])]);
  if (errHist.length > HISTORY) { errHist.shift(); excHist.shift(); }
  const satNames = desc.muscles.filter((_, i) => sat[i]);
  $("sat").textContent = (satNames.length ? "at upper bound: " + satNames.slice(0, 6).join(", ") +
    (satNames.length > 6 ? ` and ${satNames.length - 6} more` : "") : "") +
    (f.flags & 8 ? " | torque not met (infeasible)" : "") +
    (unreach.length ? ` | stiffness target out of reach: ${unreach.join(", ")}` : "");
  $("readout").textContent = `t ${f.t.toFixed(2)} s | real-time factor ${f.rtf.toFixed(2)} | ` +
    `${stats.fps.toFixed(0)} frames/s | ${buf.byteLength} B/frame | error ${f.err.toFixed(2)} deg`;
  plotsDirty = true;
}

function drawModelPlots() {
  const emax = Math.max(1, ...errHist.map((e) => e[0]));
  plot($("plot-err"), [errHist.map((e) => e[0]), errHist.map((e) => e[1])], emax, ["#333", "#d22"]);
  const n = excHist.length ? excHist[excHist.length - 1][0].length : 0;
  const series = Array.from({ length: n }, (_, k) => excHist.map((e) => e[0][k] || 0));
  if (n) plot($("plot-exc"), series, 1, palette(n), excHist.map((e) => e[1]));
}

// the slider shows the chosen group's target (the server's state message: one per controlled DOF)
function showStiffness() {
  const k = stats.stiffness; if (!k) return;
  const g = $("group").value, c = g === "all" ? 0 : desc.joints.indexOf(g);
  if (c < 0 || c >= k.length) return;
  $("stiff").value = k[c]; $("stiff-val").textContent = `${Math.round(k[c])} N m/rad`;
}

// a target out of reach for UNREACH_LOG_S of simulated time is logged once (a target just set is flagged
// for the few periods the activations take to get there; the readout line shows every frame's flags)
const UNREACH_LOG_S = 0.3;
let unreachSince = null, unreachLogged = "";
function noteUnreachable(names, t) {
  stats.unreachable = names;
  const key = names.join(", ");
  if (!key) { unreachSince = null; unreachLogged = ""; return; }
  if (unreachSince === null || unreachSince.key !== key || t < unreachSince.t) unreachSince = { key, t };
  if (t - unreachSince.t >= UNREACH_LOG_S && unreachLogged !== key) {
    unreachLogged = key;
    log(`stiffness target out of reach at ${key}: the muscles get as near as they can with the torque met`);
  }
}
