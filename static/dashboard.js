// The LEM soccer dashboard: status (server-sent events), controls, settings form,
// camera frame (polled PNG), learning curve (drawn on a canvas), downloads.
// Everything talks to the FastAPI app under /api; the 3-D scene is viser in an iframe.
// A server with a token (exposed mode) wants it for controls, settings and uploads: the
// page takes it from ?token=... (then drops it from the address bar) or asks for it on
// the first refusal, keeps it for this tab (sessionStorage) and sends it as a header.
"use strict";

const $ = (id) => document.getElementById(id);
const NUMERIC = new Set(["alpha", "gamma"]);
const INTEGER = new Set(["dt", "seed", "fields"]);

const TOKEN_KEY = "lemsoccer-token";
let token = null;
let tokenRequired = false;
let lastStatus = null;
let knownSettings = null;
let formDirty = false;

function fmt(x, digits = 3) {
  if (x === null || x === undefined || Number.isNaN(x)) return "-";
  if (typeof x !== "number") return String(x);
  if (Number.isInteger(x)) return x.toLocaleString("en-US");
  return Number(x.toPrecision(digits)).toString();
}

function say(text, kind = "") {
  const m = $("message");
  m.textContent = text;
  m.className = "message " + kind;
}

// ------------------------------------------------------------------- token
function loadToken() {
  const url = new URL(location.href);
  const fromUrl = url.searchParams.get("token");
  if (fromUrl) {
    saveToken(fromUrl);
    url.searchParams.delete("token");  // not left in the address bar, a screenshot or a shared link
    history.replaceState(null, "", url.pathname + url.search + url.hash);
  } else {
    try { token = sessionStorage.getItem(TOKEN_KEY); } catch (e) { token = null; }
  }
}

function saveToken(t) {
  token = t ? t.trim() : null;
  try {
    if (token) sessionStorage.setItem(TOKEN_KEY, token); else sessionStorage.removeItem(TOKEN_KEY);
  } catch (e) { /* private mode: kept in memory only */ }
}

function askToken(reason) {
  const t = window.prompt(`${reason}\n\nThe server's token (the teacher's LEMSOCCER_TOKEN):`, "");
  if (!t) return false;
  saveToken(t);
  return true;
}

function showToken(state) {
  const pill = $("token-pill");
  pill.hidden = !tokenRequired;
  pill.textContent = { ok: "controls unlocked", bad: "wrong token: view only", none: "view only: enter token" }[state];
  pill.className = "pill " + (state === "ok" ? "ok" : state === "bad" ? "bad" : "");
}

async function checkToken() {
  if (!tokenRequired) return;
  if (!token) { showToken("none"); return; }
  const r = await fetch("/api/auth", { headers: { Authorization: `Bearer ${token}` } });
  if (r.ok) showToken("ok");
  else { saveToken(null); showToken("bad"); }
}

async function api(method, path, body, retried = false) {
  const headers = {};
  if (token) headers.Authorization = `Bearer ${token}`;
  const opts = { method, headers };
  if (body !== undefined) {
    if (body instanceof Blob || body instanceof ArrayBuffer) {
      opts.body = body;
      opts.headers["Content-Type"] = "application/octet-stream";
    } else {
      opts.body = JSON.stringify(body);
      opts.headers["Content-Type"] = "application/json";
    }
  }
  const r = await fetch(path, opts);
  let data = null;
  try { data = await r.json(); } catch (e) { data = null; }
  if (r.status === 401 && !retried) {
    tokenRequired = true;
    saveToken(null);
    showToken("none");
    if (askToken(data && data.detail ? data.detail : "This server needs its token.")) {
      await checkToken();
      return api(method, path, body, true);
    }
  }
  if (!r.ok) {
    let detail = data && data.detail !== undefined ? data.detail : r.statusText;
    if (Array.isArray(detail)) detail = detail.map((d) => `${(d.loc || []).slice(1).join(".")}: ${d.msg}`).join("; ");
    throw new Error(`${r.status}: ${detail}`);
  }
  return data;
}

// ------------------------------------------------------------------ status
function showStatus(s) {
  lastStatus = s;
  const lr = s.learner;
  $("s-run").textContent = s.run_state;
  $("s-mode").textContent = s.mode;
  $("s-tick").textContent = fmt(s.tick);
  $("s-driver").textContent = s.driver;
  $("s-steps").textContent = fmt(s.steps);
  $("s-rate").textContent = fmt(Math.round(s.steps_per_s));
  $("s-stage").textContent = `${lr.stage} / ${Math.max(lr.stages, 1)}${lr.converged ? " (converged)" : ""}`;
  $("s-success").textContent = s.success_recent === null ? "-" : `${(100 * s.success_recent).toFixed(1)}%`;
  $("s-attempts").textContent = fmt(s.attempts);
  $("s-goals").textContent = fmt(s.goals);
  $("s-dq").textContent = fmt(lr.delta_q);
  $("s-eps").textContent = fmt(lr.epsilon);
  $("s-state").textContent = `${s.field0.state} ${s.field0.state_label}`;
  const q = s.field0.q;
  $("s-action").textContent = s.field0.action_label
    ? `${s.field0.action_label}  (Q = ${fmt(q[s.field0.action])}, best ${fmt(Math.max(...q))})` : "-";
  $("btn-pause").disabled = s.run_state !== "running";
  $("btn-resume").disabled = s.run_state !== "paused";
  $("btn-start").disabled = s.run_state === "running";
  $("btn-step").disabled = s.run_state === "running";
  if (JSON.stringify(s.settings) !== JSON.stringify(knownSettings) && !formDirty) fillForm(s.settings);
  refreshCamera(s.version);
}

function connectStream() {
  const es = new EventSource("/api/stream?interval=0.2");
  es.addEventListener("status", (ev) => {
    $("connection").textContent = "live";
    $("connection").className = "pill ok";
    showStatus(JSON.parse(ev.data));
  });
  es.onerror = () => {
    $("connection").textContent = "reconnecting…";
    $("connection").className = "pill bad";
  };
}

// ------------------------------------------------------------------ camera
// In fast mode at most one frame every 400 ms: field 0 is one of thousands there, and a
// room of pages asking for every snapshot's frame costs the training (bench_viewers.py).
const FAST_CAMERA_MS = 400;
let cameraBusy = false;
let cameraVersion = -1;
let cameraAt = 0;

function refreshCamera(version) {
  if (cameraBusy || version === cameraVersion) return;
  const now = performance.now();
  if (lastStatus && lastStatus.mode === "fast" && now - cameraAt < FAST_CAMERA_MS) return;
  cameraAt = now;
  cameraBusy = true;
  const img = $("camera");
  const next = new Image();
  next.onload = () => { img.src = next.src; cameraVersion = version; cameraBusy = false; };
  next.onerror = () => { cameraBusy = false; };
  next.src = `/api/camera.png?v=${version}`;
}

// poll as well, in case the stream is down
setInterval(() => { if (lastStatus) refreshCamera(lastStatus.version); }, FAST_CAMERA_MS + 100);

// ---------------------------------------------------------------- controls
async function command(name, query = "") {
  try {
    const s = await api("POST", `/api/control/${name}${query}`);
    showStatus(s);
    say(`${name}: ok (tick ${s.tick})`, "ok");
  } catch (e) {
    say(`${name} refused: ${e.message}`, "bad");
  }
}

for (const b of document.querySelectorAll("button[data-command]")) {
  b.addEventListener("click", () => command(b.dataset.command));
}
$("btn-step").addEventListener("click", () => command("step", `?unit=${$("step-unit").value}`));

// ---------------------------------------------------------------- settings
// The choices (curricula, mappers, noise presets, modes, policies) are the server's: read
// from the enums of its settings schema, so the page never spells them out itself.
async function fillChoices() {
  const r = await fetch("/openapi.json");
  if (!r.ok) throw new Error(`openapi.json: ${r.status}`);
  const props = (await r.json()).components.schemas.TrainSettings.properties;
  for (const sel of $("settings-form").querySelectorAll("select[name]")) {
    const p = props[sel.name] || {};
    const values = p.enum || (p.anyOf || []).flatMap((x) => x.enum || []);
    sel.replaceChildren(...values.map((v) => new Option(v, v)));
  }
}

function fillForm(settings) {
  knownSettings = settings;
  const form = $("settings-form");
  for (const [k, v] of Object.entries(settings)) {
    const el = form.elements.namedItem(k);
    if (el) el.value = v;
  }
  formDirty = false;
}

$("settings-form").addEventListener("input", () => { formDirty = true; });
$("settings-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const form = ev.target;
  const body = {};
  for (const el of form.elements) {
    if (!el.name) continue;
    if (NUMERIC.has(el.name)) body[el.name] = Number(el.value);
    else if (INTEGER.has(el.name)) body[el.name] = Number.parseInt(el.value, 10);
    else body[el.name] = el.value;
  }
  try {
    const s = await api("PUT", "/api/settings", body);
    fillForm(s);
    say("settings applied", "ok");
  } catch (e) {
    say(`settings refused: ${e.message}`, "bad");
  }
});

// ------------------------------------------------------------------ upload
$("upload").addEventListener("change", async (ev) => {
  const f = ev.target.files[0];
  if (!f) return;
  try {
    const r = await api("PUT", "/api/qtable", new Blob([await f.arrayBuffer()]));
    say(`Q-table uploaded (sum max Q ${fmt(r.sum_max_q)})`, "ok");
  } catch (e) {
    say(`upload refused: ${e.message}`, "bad");
  }
  ev.target.value = "";
});

// ---------------------------------------------------------- learning curve
function drawCurve(data) {
  const c = $("curve");
  const ctx = c.getContext("2d");
  const W = c.width, H = c.height;
  const L = 48, R = 26, T = 10, B = 28;
  ctx.clearRect(0, 0, W, H);
  ctx.fillStyle = "#111418";
  ctx.fillRect(0, 0, W, H);
  const rows = data.metrics;
  ctx.font = "11px system-ui, sans-serif";
  ctx.fillStyle = "#9aa4b1";
  if (rows.length < 2) {
    ctx.fillText("no LEM checks yet (one every dt updates)", L, H / 2);
    return;
  }
  const xs = rows.map((r) => r.step / 1e6);
  const ys = rows.map((r) => r.sum_max_q);
  const x0 = Math.min(...xs), x1 = Math.max(...xs) || 1;
  const y1 = Math.max(...ys, 1e-9);
  const px = (x) => L + ((x - x0) / (x1 - x0 || 1)) * (W - L - R);
  const py = (y) => H - B - (y / y1) * (H - T - B);
  // axes and ticks
  ctx.strokeStyle = "#323943";
  ctx.beginPath();
  ctx.moveTo(L, T); ctx.lineTo(L, H - B); ctx.lineTo(W - R, H - B);
  ctx.stroke();
  for (let i = 0; i <= 4; i++) {
    const y = (y1 * i) / 4;
    ctx.fillText(fmt(y, 2), 4, py(y) + 4);
    const x = x0 + ((x1 - x0) * i) / 4;
    ctx.fillText(x.toFixed(2), px(x) - 10, H - B + 14);
  }
  ctx.fillText("time step (M, all fields)", W / 2 - 50, H - 3);
  // LEM shifts: dashed verticals (the paper's arrows)
  ctx.strokeStyle = "#d62728";
  ctx.setLineDash([4, 4]);
  data.shifts.forEach((s, i) => {
    const x = px(s.step / 1e6);
    ctx.beginPath(); ctx.moveTo(x, T); ctx.lineTo(x, H - B); ctx.stroke();
    ctx.fillStyle = "#ef6b6b";
    ctx.fillText(`to S${s.to_stage}`, x + 3, T + 10 + 13 * i);  // stacked: shifts can come close together
  });
  ctx.setLineDash([]);
  // the curve
  ctx.strokeStyle = "#4ea3ff";
  ctx.lineWidth = 2;
  ctx.beginPath();
  rows.forEach((r, i) => {
    const x = px(xs[i]), y = py(ys[i]);
    if (i === 0) ctx.moveTo(x, y); else ctx.lineTo(x, y);
  });
  ctx.stroke();
  ctx.lineWidth = 1;
}

async function refreshCurve() {
  try {
    drawCurve(await api("GET", "/api/metrics?max_points=400"));
  } catch (e) { /* the next round will try again */ }
}

// ------------------------------------------------------------------- start
async function init() {
  loadToken();
  $("token-pill").addEventListener("click", async () => {
    if (askToken("Controls, settings and uploads need the server's token.")) await checkToken();
  });
  try {
    const cfg = await api("GET", "/api/config");
    tokenRequired = Boolean(cfg.token_required);
    await checkToken();
    if (cfg.viser_port) {
      const url = `${location.protocol}//${location.hostname}:${cfg.viser_port}/`;
      $("viser").src = url;
      $("viser-link").href = url;
    } else {
      $("viser-link").textContent = "(viser is off)";
    }
  } catch (e) {
    say(`config: ${e.message}`, "bad");
  }
  try {
    await fillChoices();
    fillForm(await api("GET", "/api/settings"));
    showStatus(await api("GET", "/api/status"));
  } catch (e) {
    say(`status: ${e.message}`, "bad");
  }
  connectStream();
  refreshCurve();
  setInterval(refreshCurve, 2000);
}

init();
