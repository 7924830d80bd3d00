// The LEM soccer dashboard: status (server-sent events), controls, the settings form (built
// from the server's settings schema, following the server's values), camera frame (polled
// PNG), learning curve with saved runs beside it, the Q heatmap, the curriculum, an
// evaluation beside the learner, saved runs and downloads.
// Everything talks to the FastAPI app under /api; the 3-D scene is viser in an iframe.
// A server with a token (exposed mode) wants it for controls, settings and uploads: the
// page takes it from ?token=... (then drops it from the address bar) or asks for it on
// the first refusal, keeps it for this tab (sessionStorage) and sends it as a header.
"use strict";

const $ = (id) => document.getElementById(id);
const TOKEN_KEY = "lemsoccer-token";
const RUN_COLOURS = ["#f2a541", "#b07cf7", "#5fd3a0", "#f06292", "#c0ca33", "#4dd0e1"];
const CURVE_COLOUR = "#4ea3ff";

let token = null;
let tokenRequired = false;
let cfg = {};
let spaces = null;          // /api/spaces: labels, sub-states, LEM sets
let props = {};             // the settings schema's properties
let lastStatus = null;
let serverSettings = null;  // the server's settings, as last seen
const dirty = new Set();    // fields the user changed and has not applied
let metrics = null;         // /api/metrics of this run
let qtable = null;          // /api/qtable.json's q
let runs = [];              // /api/runs
const overlay = new Map();  // run id -> its metrics (drawn on the curve)
let lastMessage = null;

// ------------------------------------------------- hooks (static/lesson.js)
// Other scripts of the page follow the status and add series to the learning curve here;
// nothing in this file depends on them. A curve hook returns a list of series
// ({rows, shifts, colour, width, label}), drawn after the saved runs.
const statusHooks = [];     // f(status), after every status shown
const curveHooks = [];      // f() -> series to draw on the learning curve

class ApiError extends Error {
  constructor(status, detail) {
    super(`${status}: ${ApiError.text(detail)}`);
    this.status = status;
    this.detail = detail;
  }
  static text(detail) {
    if (Array.isArray(detail)) return detail.map((d) => `${(d.loc || []).slice(1).join(".")}: ${d.msg}`).join("; ");
    return typeof detail === "string" ? detail : JSON.stringify(detail);
  }
}

function fmt(x, digits = 3) {
  if (x === null || x === undefined || Number.isNaN(x)) return "-";
  if (typeof x !== "number") return String(x);
  if (Number.isInteger(x)) return x.toLocaleString("en-US");
  return Number(x.toPrecision(digits)).toString();
}
const pct = (x, d = 1) => (x === null || x === undefined ? "-" : `${(100 * x).toFixed(d)}%`);
function fmtSteps(n) {
  if (n >= 1e6) return `${(n / 1e6).toFixed(n >= 1e7 ? 1 : 2)} M`;
  if (n >= 1e4) return `${Math.round(n / 1e3)} k`;
  return fmt(Math.round(n));
}
function fmtTime(s) {
  if (!Number.isFinite(s)) return "-";
  if (s < 90) return `${Math.max(1, Math.round(s))} s`;
  if (s < 5400) return `${Math.round(s / 60)} min`;
  return `${(s / 3600).toFixed(1)} h`;
}
function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") e.className = v; else if (k === "text") e.textContent = v; else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c);
  return e;
}

function say(text, kind = "") {
  const m = $("message");
  m.textContent = text;
  m.className = "message " + kind;
}
function formSay(text, kind = "") {
  const m = $("form-message");
  m.textContent = text;
  m.className = "message " + kind;
  say(text, kind);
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
  if (!r.ok) throw new ApiError(r.status, data && data.detail !== undefined ? data.detail : r.statusText);
  return data;
}

// ------------------------------------------------------------------ status
// Every number in the table: its label says what it is (with its count), its title more.
const STATUS_ROWS = [
  { group: "run" },
  { id: "tick", label: () => "tick", title: "33 ms time steps of the run shown (one step of all its fields at once)",
    value: (s) => fmt(s.tick) },
  { id: "rate", label: (s) => (s.driver === "learner" ? "steps/s (learner, all fields)" : "steps/s (watched field)"),
    title: "primitive steps per second lately (0 while not running)", value: (s) => fmt(Math.round(s.steps_per_s)) },
  { id: "mode", label: () => "mode", title: "fast: all fields at full speed; watch: one field in real time", value: (s) => s.mode },
  { id: "driver", label: () => "driver", title: "who moves the robot shown: the learner, or a fixed policy in watch mode",
    value: (s) => s.driver },
  { group: (s) => `learner (${s.learner.fields} field${s.learner.fields === 1 ? "" : "s"}, exploring policy, learning)`,
    title: "the Q-learner: random actions from the LEM starts (paper step 4), learning by Eqn 3" },
  { id: "l-steps", label: () => "steps (all fields)", title: "primitive 33 ms steps of the learner, summed over its fields: the paper's time axis",
    value: (s) => fmt(s.learner.steps) },
  { id: "l-updates", label: () => "Q-updates", title: "Eqn 3 updates: one per state change (an action ended)", value: (s) => fmt(s.learner.updates) },
  { id: "l-attempts", label: () => "attempts", title: "attempts ended (goal, out or time-out), all fields", value: (s) => fmt(s.learner.attempts) },
  { id: "l-goals", label: () => "goals", title: "attempts that ended in a goal", value: (s) => fmt(s.learner.goals) },
  { id: "l-success", label: (s) => `success, last ${fmt(s.learner.recent_n || 0)} attempts (exploring)`,
    title: "goals / attempts over the learner's last attempts (at most 1,000), with its random exploration: not the greedy policy's score (Evaluate gives that)",
    value: (s) => pct(s.learner.success_recent) },
  { id: "l-stage", label: (s) => `LEM stage (of ${Math.max(s.learner.stages, 1)})`, title: "the current start set S_k (paper 5.2)",
    value: (s) => (s.learner.stages ? `S${s.learner.stage}${s.learner.converged ? " converged" : ""}` : "none") },
  { group: (s) => `watched field (${s.driver}, no learning)`, watched: true,
    title: "watch mode with a fixed policy: one field of its own on the evaluation starts; the learner above waits" },
  { id: "w-attempts", watched: true, label: () => "attempts", title: "the watched field's attempts ended", value: (s) => fmt(s.attempts) },
  { id: "w-goals", watched: true, label: () => "goals", title: "the watched field's goals", value: (s) => fmt(s.goals) },
  { id: "w-success", watched: true, label: (s) => `success, last ${fmt(s.recent_n || 0)} attempts (${s.driver})`,
    title: "goals / attempts over the watched field's last attempts (at most 1,000)", value: (s) => pct(s.success_recent) },
  { group: "field 0 now" },
  { id: "state", wide: true, label: () => "state", title: "field 0's image state (ball, goal): see the legend",
    value: (s) => `${s.field0.state_label}  (#${s.field0.state})` },
  { id: "action", wide: true, label: () => "action, Q", title: "the action in flight (left wheel, right wheel) with its Q-value and the best Q of this state",
    value: (s) => (s.field0.action_label ? `${s.field0.action_label}  Q ${fmt(s.field0.q[s.field0.action])}, best ${fmt(Math.max(...s.field0.q))}` : "-") },
];

function buildStatusTable() {
  const t = $("status");
  for (const row of STATUS_ROWS) {
    const tr = el("tr");
    if (row.group) {
      tr.className = "group" + (row.watched ? " watched" : "");
      tr.append(el("th", { colspan: "2", title: row.title || "" }));
    } else {
      tr.className = row.watched ? "watched" : "";
      tr.append(el("th", { title: row.title }), el("td", { id: `s-${row.id}`, title: row.title, class: row.wide ? "wide" : "" }));
    }
    row.tr = tr;
    t.append(tr);
  }
}

function showStatus(s) {
  lastStatus = s;
  const watching = s.driver !== "learner";
  for (const row of STATUS_ROWS) {
    row.tr.hidden = Boolean(row.watched) && !watching;
    if (row.tr.hidden) continue;
    const th = row.tr.firstChild;
    if (row.group) { th.textContent = typeof row.group === "function" ? row.group(s) : row.group; continue; }
    th.textContent = row.label(s);
    row.tr.lastChild.textContent = row.value(s);
  }
  const run = $("s-run");
  run.textContent = s.run_state;
  run.className = "runpill " + s.run_state;
  const lr = s.learner;
  $("s-headline").textContent = `${lr.stages ? `stage ${lr.stage}/${lr.stages} · ` : ""}${fmtSteps(lr.steps)} steps · `
    + `success ${pct(lr.success_recent, 0)} (last ${fmt(lr.recent_n || 0)}, exploring)`;
  $("s-headline").title = "LEM stage, the learner's steps, and its success over its last attempts (exploring policy)";
  $("btn-pause").disabled = s.run_state !== "running";
  $("btn-resume").disabled = s.run_state !== "paused";
  $("btn-start").disabled = s.run_state === "running";
  $("btn-step").disabled = s.run_state === "running";
  const replayable = s.mode === "watch" && s.settings.policy !== "learn";
  $("btn-replay").disabled = !replayable;
  $("btn-replay").title = replayable ? "the same start again" : "only in watch mode with a fixed policy (greedy, servo1, servo2, fuzzy, uploaded)";
  showPace(s);
  if (s.message && s.message !== lastMessage) {
    lastMessage = s.message;
    say(`server: ${s.message}`);
  }
  if (JSON.stringify(s.settings) !== JSON.stringify(serverSettings)) syncForm(s.settings);
  showCurriculum(s);
  refreshCamera(s.version);
  for (const f of statusHooks) f(s);  // hook: lesson.js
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

setInterval(() => { if (lastStatus) refreshCamera(lastStatus.version); }, FAST_CAMERA_MS + 100);

// ------------------------------------------------------- what would be lost
function hasLearned() {
  const lr = lastStatus && lastStatus.learner;
  return Boolean(lr && (lr.steps > 0 || lr.sum_max_q > 0));
}

function lossText(what) {
  const lr = lastStatus.learner;
  const checks = metrics ? metrics.total : 0;
  return `${what}\n\nThis replaces the current run's\n`
    + `  - learned Q-table (${fmt(lr.updates)} Q-updates, sum of max Q ${fmt(lr.sum_max_q)}),\n`
    + `  - learning curve (${fmt(checks)} LEM checks) and LEM stage ${lr.stage}/${Math.max(lr.stages, 1)},\n`
    + `  - counters (${fmt(lr.steps)} steps, ${fmt(lr.attempts)} attempts, ${fmt(lr.goals)} goals).\n\n`
    + `The current run is saved first, under "Files and saved runs" (qtable.npz, metrics.csv, settings.json).\n`
    + `OK: save it and go on.  Cancel: change nothing.`;
}

function confirmLoss(what) {
  if (!hasLearned()) return true;
  return window.confirm(lossText(what));
}

async function afterChange(prefix) {
  // the server's own message says what it changed (and where the run before was saved)
  try {
    const s = await api("GET", "/api/status");
    showStatus(s);
    formSay(`${prefix}: ${s.message || "ok"}`, "ok");
  } catch (e) { formSay(`${prefix}`, "ok"); }
  refreshRuns();
  refreshCurve();
}

// ---------------------------------------------------------------- controls
async function command(name, query = "") {
  if (name === "reset" && !confirmLoss("Reset starts a new experiment from the current settings.")) {
    say("reset cancelled: nothing changed", "");
    return;
  }
  try {
    const s = await api("POST", `/api/control/${name}${query}`);
    showStatus(s);
    if (name === "reset") await afterChange("reset");
    else say(`${name}: ok (tick ${fmt(s.tick)})`, "ok");
  } catch (e) {
    say(`${name} refused: ${e.message}`, "bad");
  }
}

for (const b of document.querySelectorAll("button[data-command]")) {
  b.addEventListener("click", () => command(b.dataset.command));
}
$("btn-step").addEventListener("click", () => command("step", `?unit=${$("step-unit").value}`));

function showPace(s) {
  const sel = $("pace");
  if (document.activeElement !== sel) {
    const hz = String(s.watch_hz ?? 30);
    if (![...sel.options].some((o) => o.value === hz)) sel.append(new Option(`${fmt(s.watch_hz / 30)}x`, hz));
    sel.value = hz;
  }
  $("pace-note").textContent = s.mode === "watch"
    ? `${fmt(s.watch_hz)} primitives/s` : "fast mode trains flat out (this is for watch mode)";
}

$("pace").addEventListener("change", async (ev) => {
  try {
    const s = await api("PUT", "/api/control/pace", { watch_hz: Number(ev.target.value) });
    showStatus(s);
    say(`server: ${s.message}`, "ok");
  } catch (e) { say(`speed refused: ${e.message}`, "bad"); }
});

// ---------------------------------------------------------------- settings
// The form is built from the server's settings schema: one field per setting, named as
// the setting; its choices are the schema's enums. A field the user has not touched
// follows the server (the stream, or a change made through the API); only the changed
// fields are sent; a refused value is shown beside its field, which returns to the
// server's value.
function kindOf(name) {
  if ((cfg.experiment_settings || []).includes(name)) return "experiment";
  if ((cfg.layout_settings || []).includes(name)) return "layout";
  if ((cfg.live_settings || []).includes(name)) return "live";
  return "";
}
const KIND_TEXT = { experiment: "new run", layout: "keeps", live: "live" };

function typeOf(p) {
  const opts = [p, ...(p.anyOf || [])];
  if (opts.some((o) => o.enum)) return "enum";
  if (opts.some((o) => o.type === "integer")) return "integer";
  if (opts.some((o) => o.type === "number")) return "number";
  return "string";
}
function enumOf(p) { return p.enum || (p.anyOf || []).flatMap((x) => x.enum || []); }
function rangeText(p) {
  const lo = p.exclusiveMinimum ?? p.minimum, hi = p.exclusiveMaximum ?? p.maximum;
  if (lo === undefined && hi === undefined) return "";
  const l = lo === undefined ? "" : `${p.exclusiveMinimum !== undefined ? "(" : "["}${fmt(lo)}`;
  const h = hi === undefined ? "" : `${fmt(hi)}${p.exclusiveMaximum !== undefined ? ")" : "]"}`;
  return `${l}, ${h}`;
}

function buildForm(properties) {
  props = properties;
  const box = $("settings-fields");
  box.replaceChildren();
  for (const [name, p] of Object.entries(properties)) {
    const kind = kindOf(name);
    const type = typeOf(p);
    let input;
    if (type === "enum") {
      input = el("select", { name });
      input.replaceChildren(...enumOf(p).map((v) => new Option(v, v)));
    } else {
      input = el("input", { name, type: "text", inputmode: type === "integer" ? "numeric" : "decimal", autocomplete: "off" });
    }
    const range = rangeText(p);
    const title = `${name}: ${p.description || ""}${range ? ` Range ${range}.` : ""}${kind === "experiment"
      ? " Changing it starts a new experiment (the run before is saved first)." : ""}`;
    input.title = title;
    const head = el("span", { class: "name" }, el("span", { text: name }));
    if (kind) head.append(el("span", { class: `kind ${kind}`, text: KIND_TEXT[kind] }));
    const label = el("label", { "data-setting": name, title }, head, input, el("span", { class: "field-error", "data-for": name }));
    box.append(label);
  }
}

function field(name) { return $("settings-form").elements.namedItem(name); }
function fieldLabel(name) { return $("settings-fields").querySelector(`label[data-setting="${name}"]`); }
function showFieldError(name, text) {
  const label = fieldLabel(name);
  if (!label) return;
  label.querySelector(".field-error").textContent = text;
  label.classList.toggle("refused", Boolean(text));
}
function shown(v) { return v === null || v === undefined ? "" : String(v); }

function syncForm(settings, force = false) {
  serverSettings = settings;
  for (const [k, v] of Object.entries(settings)) {
    const input = field(k);
    if (!input) continue;
    if (force || !dirty.has(k)) {
      input.value = shown(v);
      dirty.delete(k);
      fieldLabel(k).classList.remove("dirty");
    }
  }
}

function parseField(name) {
  // {value} or {error}: numbers are checked here so "abc" gets a clear message
  const input = field(name);
  const p = props[name] || {};
  const type = typeOf(p);
  const text = input.value.trim();
  if (type !== "integer" && type !== "number") return { value: input.value };
  const range = rangeText(p);
  const hint = `${name} takes ${type === "integer" ? "a whole number" : "a number"}${range ? ` in ${range}` : ""}`
    + (serverSettings ? `, e.g. ${shown(serverSettings[name])}` : "");
  if (text === "") return { error: `empty: ${hint}` };
  const v = Number(text);
  if (!Number.isFinite(v)) return { error: `"${text}" is not a number: ${hint}` };
  if (type === "integer" && !Number.isInteger(v)) return { error: `"${text}" is not a whole number: ${hint}` };
  return { value: v };
}

$("settings-form").addEventListener("input", (ev) => {
  const name = ev.target.name;
  if (!name || !serverSettings) return;
  const changed = ev.target.value.trim() !== shown(serverSettings[name]);
  if (changed) dirty.add(name); else dirty.delete(name);
  fieldLabel(name).classList.toggle("dirty", changed);
  showFieldError(name, "");
});

$("btn-revert").addEventListener("click", () => {
  dirty.clear();
  syncForm(serverSettings, true);
  for (const name of Object.keys(props)) showFieldError(name, "");
  formSay("the form shows the server's settings again");
});

$("settings-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  for (const name of Object.keys(props)) showFieldError(name, "");
  const body = {};
  let bad = false;
  for (const name of dirty) {
    const r = parseField(name);
    if (r.error) { showFieldError(name, r.error); bad = true; } else body[name] = r.value;
  }
  if (bad) { formSay("settings refused here: see the fields marked; nothing was sent", "bad"); return; }
  const names = Object.keys(body);
  if (!names.length) { formSay("nothing to apply: no field differs from the server's settings"); return; }
  const experiment = names.filter((n) => kindOf(n) === "experiment");
  if (experiment.length && !confirmLoss(`Changing ${experiment.join(", ")} starts a new experiment.`)) {
    dirty.clear();
    syncForm(serverSettings, true);
    formSay("cancelled: nothing changed, the current run goes on");
    return;
  }
  try {
    const s = await api("PUT", "/api/settings", body);
    dirty.clear();
    syncForm(s, true);
    await afterChange("settings applied");
  } catch (e) {
    // refused: each refused value beside its field, and every field back to the server's value
    const detail = e.detail;
    const marked = new Set();
    if (Array.isArray(detail)) {
      for (const d of detail) {
        const name = (d.loc || []).slice(-1)[0];
        if (name in body) { showFieldError(name, `${shown(body[name])} refused: ${d.msg}`); marked.add(name); }
      }
    } else if (names.length === 1) {
      showFieldError(names[0], `${shown(body[names[0]])} refused: ${ApiError.text(detail)}`);
      marked.add(names[0]);
    }
    dirty.clear();
    syncForm(serverSettings, true);
    for (const name of marked) fieldLabel(name).classList.add("refused");
    formSay(`settings refused: ${e.message}; nothing changed`, "bad");
  }
});

// ------------------------------------------------------------------ upload
$("upload").addEventListener("change", async (ev) => {
  const f = ev.target.files[0];
  if (!f) return;
  if (!confirmLoss("The uploaded table becomes the learner's Q-table.")) {
    say("upload cancelled: nothing changed");
    ev.target.value = "";
    return;
  }
  try {
    const r = await api("PUT", "/api/qtable", new Blob([await f.arrayBuffer()]));
    showStatus(r.status);
    await afterChange(`Q-table uploaded (sum max Q ${fmt(r.sum_max_q)})`);
  } catch (e) {
    say(`upload refused: ${e.message}`, "bad");
  }
  ev.target.value = "";
});

// ------------------------------------------------------------- curriculum
function setsOf(curriculum) { return (spaces && spaces.curricula[curriculum]) || []; }

function showCurriculum(s) {
  const lr = s.learner;
  const sets = setsOf(s.settings.curriculum);
  $("cur-name").textContent = `${s.settings.curriculum} (paper 5.2, 6.1${s.settings.curriculum === "lem-ball-position" ? ", Fig 9" : s.settings.curriculum === "lem-goal-size" ? ", Fig 8" : ""})`;
  const list = $("stage-list");
  const key = `${s.settings.curriculum}/${lr.stage}/${lr.converged}`;
  if (list.dataset.key !== key) {
    list.dataset.key = key;
    list.replaceChildren(...(sets.length ? sets.map((set, i) => el("li", {
      class: i + 1 < lr.stage ? "done" : i + 1 === lr.stage ? "current" : "",
      title: `${set.states.length} states`,
      text: `${set.name}: ${set.description} (${set.states.length} states)${i + 1 === lr.stage ? (lr.converged ? " · settled" : " · starts here now") : i + 1 < lr.stage ? " · done" : ""}`,
    })) : [el("li", { text: "none: attempts start anywhere, no shifts" })]));
  }
  $("c-dq").textContent = fmt(lr.delta_q);
  $("c-eps").textContent = fmt(lr.epsilon);
  const rule = lr.delta_q === null || lr.epsilon === null ? "waiting for the stage's second check"
    : lr.delta_q < lr.epsilon ? "Delta Q < epsilon: settled" : `Delta Q is ${fmt(lr.delta_q / Math.max(lr.epsilon, 1e-12), 2)}x epsilon: still learning`;
  $("c-rule").textContent = lr.stages ? rule : "no curriculum";
  $("c-shifts").textContent = lr.shifts.length ? lr.shifts.map((x) => `to S${x.to_stage} at ${fmtSteps(x.step)}`).join(", ") : "none yet";
  $("c-next").textContent = nextShift(s);
}

function nextShift(s) {
  const lr = s.learner;
  if (!lr.stages) return "no curriculum";
  if (lr.stage >= lr.stages) return lr.converged ? "the last set has settled" : "last set: no more shifts";
  const rows = (metrics ? metrics.metrics : []).filter((r) => r.stage === lr.stage && r.delta_q > 0 && r.epsilon > 0).slice(-8);
  if (rows.length < 3) return "needs 3 checks on this stage to estimate";
  const xs = rows.map((r) => r.step), ys = rows.map((r) => Math.log(r.delta_q));
  const mx = xs.reduce((a, b) => a + b) / xs.length, my = ys.reduce((a, b) => a + b) / ys.length;
  let sxy = 0, sxx = 0;
  xs.forEach((x, i) => { sxy += (x - mx) * (ys[i] - my); sxx += (x - mx) ** 2; });
  const slope = sxx > 0 ? sxy / sxx : 0;
  if (!(slope < 0)) return `Delta Q not falling over the last ${rows.length} checks: no estimate`;
  const eps = rows[rows.length - 1].epsilon;
  const cross = mx + (Math.log(eps) - my) / slope;
  const left = cross - lr.steps;
  const rate = s.driver === "learner" ? s.steps_per_s : 0;
  if (left <= 0) return "due at one of the next checks";
  const when = rate > 0 ? `, about ${fmtTime(left / rate)} at ${fmt(Math.round(rate))} steps/s` : " (the learner is not training now)";
  return `in about ${fmtSteps(left)} steps${when} (a straight line through log Delta Q of the last ${rows.length} checks)`;
}

function drawDq() {
  const c = $("dq-chart");
  const ctx = c.getContext("2d");
  const W = c.width, H = c.height, L = 44, R = 8, T = 8, B = 18;
  ctx.clearRect(0, 0, W, H);
  ctx.font = "10px system-ui, sans-serif";
  ctx.fillStyle = "#9aa4b1";
  const rows = (metrics ? metrics.metrics : []).filter((r) => r.delta_q > 0 && r.epsilon > 0);
  if (rows.length < 2) { ctx.fillText("Delta Q and epsilon: from the second check of a stage on", L, H / 2); return; }
  const xs = rows.map((r) => r.step);
  const all = rows.flatMap((r) => [r.delta_q, r.epsilon]).map(Math.log10);
  const y0 = Math.floor(Math.min(...all)), y1 = Math.ceil(Math.max(...all)) || y0 + 1;
  const x0 = Math.min(...xs), x1 = Math.max(...xs);
  const px = (x) => L + ((x - x0) / (x1 - x0 || 1)) * (W - L - R);
  const py = (v) => H - B - ((Math.log10(v) - y0) / (y1 - y0 || 1)) * (H - T - B);
  ctx.strokeStyle = "#323943";
  ctx.beginPath(); ctx.moveTo(L, T); ctx.lineTo(L, H - B); ctx.lineTo(W - R, H - B); ctx.stroke();
  for (let e = y0; e <= y1; e++) ctx.fillText(`1e${e}`, 4, py(10 ** e) + 3);
  ctx.fillText(`${fmtSteps(x0)} .. ${fmtSteps(x1)} steps`, L + 4, H - 4);
  for (const [key, colour] of [["delta_q", "#ff9f40"], ["epsilon", "#4cc97a"]]) {
    ctx.strokeStyle = colour; ctx.lineWidth = 1.5; ctx.beginPath();
    rows.forEach((r, i) => { const x = px(r.step), y = py(r[key]); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
    ctx.stroke();
  }
  ctx.lineWidth = 1;
  ctx.fillStyle = "#ff9f40"; ctx.fillText("Delta Q", W - 110, T + 8);
  ctx.fillStyle = "#4cc97a"; ctx.fillText("epsilon", W - 60, T + 8);
}

// ---------------------------------------------------------- learning curve
function curveTitle(curriculum, stages) {
  const over = stages >= 2 ? Array.from({ length: stages }, (_, i) => `S${i + 1}`).join("+") : "the 243 ball-and-goal-seen states";
  const fig = curriculum === "lem-goal-size" ? " (Fig 8)" : curriculum === "lem-ball-position" ? " (Fig 9)" : "";
  return `Learning curve: sum of max Q over ${over}${fig}`;
}

function drawCurve() {
  const c = $("curve");
  const ctx = c.getContext("2d");
  const W = c.width, H = c.height;
  const L = 50, R = 12, T = 12, B = 30;
  ctx.clearRect(0, 0, W, H);
  ctx.font = "11px system-ui, sans-serif";
  ctx.fillStyle = "#9aa4b1";
  const s = lastStatus;
  const curriculum = s ? s.settings.curriculum : "";
  const stages = metrics ? metrics.stages : 0;
  $("curve-title").textContent = curveTitle(curriculum, stages);
  const series = [];
  if (metrics && metrics.metrics.length) {
    series.push({ rows: metrics.metrics, shifts: metrics.shifts, colour: CURVE_COLOUR, width: 2,
                  label: `this run: ${curriculum}, seed ${s ? s.settings.seed : "?"}` });
  }
  let i = 0;
  for (const r of runs) {
    const data = overlay.get(r.id);
    if (!data) continue;
    series.push({ rows: data.metrics, shifts: data.shifts, colour: RUN_COLOURS[i++ % RUN_COLOURS.length], width: 1.5,
                  label: `${r.id}: ${r.label}` });
  }
  for (const f of curveHooks) series.push(...f());  // hook: lesson.js (a lesson's comparison runs)
  const legend = $("curve-legend");
  legend.replaceChildren(...series.map((x) => { const e = el("span", { text: x.label }); e.style.setProperty("--c", x.colour); return e; }));
  if (series.length) {
    const e = el("span", { text: "dashed: LEM shifts (to S2, S3 ...)" });
    e.style.setProperty("--c", "#d62728");
    legend.append(e);
  }
  const pts = series.flatMap((x) => x.rows.filter((r) => r.sum_max_q !== null));
  if (pts.length < 2) {
    ctx.fillText("no LEM checks yet (one every dt Q-updates)", L, H / 2);
    return;
  }
  const x1 = Math.max(...pts.map((r) => r.step)) || 1;
  const y1 = Math.max(...pts.map((r) => r.sum_max_q), 1e-9);
  const px = (x) => L + (x / x1) * (W - L - R);
  const py = (y) => H - B - (y / y1) * (H - T - B);
  ctx.strokeStyle = "#323943";
  ctx.beginPath(); ctx.moveTo(L, T); ctx.lineTo(L, H - B); ctx.lineTo(W - R, H - B); ctx.stroke();
  for (let k = 0; k <= 4; k++) {
    ctx.fillText(fmt((y1 * k) / 4, 2), 4, py((y1 * k) / 4) + 4);
    ctx.fillText(fmtSteps((x1 * k) / 4), px((x1 * k) / 4) - 12, H - B + 14);
  }
  ctx.fillText("primitive steps, all fields", W / 2 - 60, H - 3);
  ctx.save(); ctx.translate(11, T + 70); ctx.rotate(-Math.PI / 2); ctx.restore();
  for (const x of series.slice().reverse()) {
    ctx.strokeStyle = x.colour;
    ctx.setLineDash([4, 4]);
    (x.shifts || []).forEach((sh, k) => {
      const X = px(sh.step);
      ctx.beginPath(); ctx.moveTo(X, T); ctx.lineTo(X, H - B); ctx.stroke();
      if (x.colour === CURVE_COLOUR) { ctx.fillStyle = "#ef6b6b"; ctx.fillText(`to S${sh.to_stage}`, X + 3, T + 10 + 13 * k); }
    });
    ctx.setLineDash([]);
    ctx.lineWidth = x.width;
    ctx.beginPath();
    let started = false;
    for (const r of x.rows) {
      if (r.sum_max_q === null) continue;
      const X = px(r.step), Y = py(r.sum_max_q);
      if (started) ctx.lineTo(X, Y); else { ctx.moveTo(X, Y); started = true; }
    }
    ctx.stroke();
    ctx.lineWidth = 1;
  }
}

async function refreshCurve() {
  try {
    metrics = await api("GET", "/api/metrics?max_points=400");
    drawCurve();
    drawDq();
    if (lastStatus) $("c-next").textContent = nextShift(lastStatus);
  } catch (e) { /* the next round will try again */ }
}

// ---------------------------------------------------------------- heatmap
const HEAT = { L: 62, T: 50, cw: 16, ch: 20, barX: 0 };
HEAT.barX = HEAT.L + 29 * HEAT.cw + 22;
let heatChoice = "max";
let heatPinned = null;

function viridis(t) {
  const stops = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
  t = Math.min(1, Math.max(0, t)) * (stops.length - 1);
  const i = Math.min(stops.length - 2, Math.floor(t)), f = t - i;
  const c = stops[i].map((v, k) => Math.round(v + (stops[i + 1][k] - v) * f));
  return `rgb(${c[0]},${c[1]},${c[2]})`;
}

function heatValues() {
  if (!qtable) return null;
  const a = heatChoice === "max" ? -1 : spaces.actions.indexOf(heatChoice);
  return qtable.map((row) => (a < 0 ? Math.max(...row) : row[a]));
}

function currentSet() {
  if (!lastStatus || !spaces) return new Set();
  const sets = setsOf(lastStatus.settings.curriculum);
  const set = sets[lastStatus.learner.stage - 1];
  return new Set(set ? set.states : []);
}

function drawHeatmap() {
  const c = $("heatmap");
  const ctx = c.getContext("2d");
  const { L, T, cw, ch, barX } = HEAT;
  ctx.clearRect(0, 0, c.width, c.height);
  ctx.font = "10px system-ui, sans-serif";
  ctx.fillStyle = "#9aa4b1";
  if (!spaces) return;
  const v = heatValues();
  const lo = v ? Math.min(0, ...v) : 0, hi = v ? Math.max(...v, 1e-9) : 1;
  for (let b = 0; b < 11; b++) {
    for (let g = 0; g < 29; g++) {
      const s = b * 29 + g;
      ctx.fillStyle = v ? viridis((v[s] - lo) / (hi - lo || 1)) : "#222";
      ctx.fillRect(L + g * cw, T + b * ch, cw - 1, ch - 1);
    }
  }
  // axes: goal sub-states across (position, size, orientation), ball sub-states down
  ctx.fillStyle = "#c9d1db";
  ctx.textAlign = "center";
  ["goal L", "goal C", "goal R"].forEach((t, i) => ctx.fillText(t, L + (i * 9 + 4.5) * cw, T - 36));
  ctx.fillText("lost", L + 28 * cw, T - 36);
  ctx.fillStyle = "#9aa4b1";
  for (let i = 0; i < 9; i++) ctx.fillText(["N", "M", "F"][i % 3], L + (i * 3 + 1.5) * cw, T - 22);
  for (let g = 0; g < 27; g++) ctx.fillText(["l", "f", "r"][g % 3], L + (g + 0.5) * cw, T - 8);
  ctx.fillText("DL", L + 27.5 * cw, T - 8);
  ctx.fillText("DR", L + 28.5 * cw, T - 8);
  ctx.strokeStyle = "#55606e";
  for (const g of [9, 18, 27]) { ctx.beginPath(); ctx.moveTo(L + g * cw - 0.5, T - 40); ctx.lineTo(L + g * cw - 0.5, T + 11 * ch); ctx.stroke(); }
  ctx.textAlign = "right";
  spaces.ball.forEach((lab, b) => ctx.fillText(lab, L - 4, T + b * ch + ch / 2 + 3));
  ctx.textAlign = "left";
  ctx.fillText("ball (position, size) ↓   goal (position, size N/M/F, orientation l/f/r) →", 4, T + 11 * ch + 16);
  // the current LEM set: outlined in white
  const set = currentSet();
  ctx.strokeStyle = "#ffffff";
  ctx.lineWidth = 1.5;
  for (const s of set) {
    const b = Math.floor(s / 29), g = s % 29, x = L + g * cw - 0.5, y = T + b * ch - 0.5;
    const edge = (nb, ng) => nb < 0 || nb > 10 || ng < 0 || ng > 28 || !set.has(nb * 29 + ng);
    ctx.beginPath();
    if (edge(b - 1, g)) { ctx.moveTo(x, y); ctx.lineTo(x + cw, y); }
    if (edge(b + 1, g)) { ctx.moveTo(x, y + ch); ctx.lineTo(x + cw, y + ch); }
    if (edge(b, g - 1)) { ctx.moveTo(x, y); ctx.lineTo(x, y + ch); }
    if (edge(b, g + 1)) { ctx.moveTo(x + cw, y); ctx.lineTo(x + cw, y + ch); }
    ctx.stroke();
  }
  // the current state (magenta), the pinned one (orange)
  const box = (s, colour) => {
    const b = Math.floor(s / 29), g = s % 29;
    ctx.strokeStyle = colour; ctx.lineWidth = 2.5;
    ctx.strokeRect(L + g * cw - 1, T + b * ch - 1, cw + 1, ch + 1);
  };
  if (lastStatus) box(lastStatus.field0.state, "#ff3df5");
  if (heatPinned !== null) box(heatPinned, "#ffb347");
  ctx.lineWidth = 1;
  // colour bar
  for (let k = 0; k < 100; k++) {
    ctx.fillStyle = viridis(1 - k / 99);
    ctx.fillRect(barX, T + (k / 100) * 11 * ch, 12, (11 * ch) / 100 + 1);
  }
  ctx.fillStyle = "#c9d1db";
  ctx.fillText(fmt(hi), barX + 16, T + 8);
  ctx.fillText(fmt(lo), barX + 16, T + 11 * ch);
  ctx.fillText(heatChoice === "max" ? "max Q" : `Q(., ${heatChoice})`, barX - 6, T - 8);
}

function heatCell(ev) {
  const c = $("heatmap");
  const r = c.getBoundingClientRect();
  const x = ((ev.clientX - r.left) * c.width) / r.width, y = ((ev.clientY - r.top) * c.height) / r.height;
  const g = Math.floor((x - HEAT.L) / HEAT.cw), b = Math.floor((y - HEAT.T) / HEAT.ch);
  return g >= 0 && g < 29 && b >= 0 && b < 11 ? b * 29 + g : null;
}

function showCell(s) {
  const info = $("heat-info");
  if (s === null || !spaces) { info.textContent = "hover a cell: its state, label and its 9 Q-values"; return; }
  const q = qtable ? qtable[s] : new Array(9).fill(0);
  const best = q.indexOf(Math.max(...q));
  const sets = setsOf(lastStatus ? lastStatus.settings.curriculum : "");
  const inSet = sets.filter((x) => x.states.includes(s)).map((x) => x.name);
  info.replaceChildren(
    el("div", {}, el("code", { text: spaces.labels[s] }),
       ` state #${s} = ball ${Math.floor(s / 29)} x 29 + goal ${s % 29}${inSet.length ? ` · in ${inSet.join(", ")}` : " · in no start set"}`
       + `${lastStatus && lastStatus.field0.state === s ? " · field 0 is here" : ""}${heatPinned === s ? " · pinned (click again to unpin)" : ""}`),
    el("div", { class: "qrow" }, ...q.map((v, a) => el("div", { class: a === best ? "best" : "", title: `Q(s, ${spaces.actions[a]})` },
      el("b", { text: spaces.actions[a] }), fmt(v, 3)))),
  );
}

$("heatmap").addEventListener("mousemove", (ev) => { if (heatPinned === null) showCell(heatCell(ev)); });
$("heatmap").addEventListener("mouseleave", () => { if (heatPinned === null) showCell(null); });
$("heatmap").addEventListener("click", (ev) => {
  const s = heatCell(ev);
  heatPinned = s === heatPinned ? null : s;
  showCell(s);
  drawHeatmap();
});
$("heat-choice").addEventListener("change", (ev) => { heatChoice = ev.target.value; drawHeatmap(); });

async function refreshQ() {
  try {
    qtable = (await api("GET", "/api/qtable.json")).q;
    drawHeatmap();
    if (heatPinned !== null) showCell(heatPinned);
  } catch (e) { /* next round */ }
}

// --------------------------------------------------------------- evaluate
let evalTimer = null;

function showEvaluation(st) {
  const box = $("eval-state");
  const req = st.request;
  if (st.state === "running") {
    box.textContent = `evaluating ${req.controller} on ${fmt(req.episodes)} '${req.starts}' starts … ${fmt(st.seconds)} s (training goes on)`;
    box.className = "message";
  } else if (st.state === "failed") {
    box.textContent = `evaluation failed: ${st.error}`;
    box.className = "message bad";
  } else if (st.state === "done" && st.result) {
    const r = st.result;
    box.textContent = `${r.controller}: success ${pct(r.success_rate)} (95% CI ${pct(r.ci95[0])} to ${pct(r.ci95[1])}), `
      + `mean ${fmt(r.mean_steps)} steps to the goal, ${fmt(r.episodes)} attempts${r.controller === "learned" ? ` (table at step ${fmtSteps(r.at_steps)})` : ""}`;
    box.className = "message ok";
  }
  $("btn-evaluate").disabled = st.state === "running";
  const body = $("eval-table").tBodies[0];
  body.replaceChildren(...st.history.slice().reverse().map((r) => el("tr", {},
    el("td", { text: r.controller, title: `${r.mapper} mapper, noise ${r.noise}, robot ${r.robot}, seed ${r.seed}` }),
    el("td", { text: `${pct(r.success_rate)} (${pct(r.ci95[0])}-${pct(r.ci95[1])})`, title: `${r.goals} goals of ${r.episodes}; Wilson's 95% interval` }),
    el("td", { text: fmt(r.mean_steps), title: `state steps (actions) of the successful attempts; ${fmt(r.mean_time_steps)} primitives of 33 ms` }),
    el("td", { text: fmt(r.episodes), title: "attempts" }),
    el("td", { text: r.controller === "learned" ? fmtSteps(r.at_steps) : "-", title: "the learner's steps when its table was taken" }),
  )));
}

async function pollEvaluation() {
  clearTimeout(evalTimer);
  try {
    const st = await api("GET", "/api/evaluate");
    showEvaluation(st);
    if (st.state === "running") evalTimer = setTimeout(pollEvaluation, 400);
  } catch (e) { evalTimer = setTimeout(pollEvaluation, 2000); }
}

$("eval-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const text = $("eval-episodes").value.trim();
  const episodes = Number(text);
  if (!Number.isInteger(episodes) || episodes < 1 || episodes > 5000) {
    $("eval-state").textContent = `episodes: "${text}" is not a whole number from 1 to 5000`;
    $("eval-state").className = "message bad";
    return;
  }
  try {
    showEvaluation(await api("POST", "/api/evaluate", { controller: $("eval-controller").value, episodes }));
    pollEvaluation();
  } catch (e) {
    $("eval-state").textContent = `evaluate refused: ${e.message}`;
    $("eval-state").className = "message bad";
  }
});

// ------------------------------------------------------------- saved runs
async function refreshRuns() {
  try {
    runs = (await api("GET", "/api/runs")).runs;
  } catch (e) { return; }
  const body = $("runs-table").tBodies[0];
  const ids = runs.map((r) => r.id).join(",");
  if (body.dataset.ids !== ids) {
    body.dataset.ids = ids;
    body.replaceChildren(...runs.slice().reverse().map((r) => {
      const box = el("input", { type: "checkbox", title: "draw its learning curve beside this run's", "data-run": r.id });
      box.checked = overlay.has(r.id);
      box.addEventListener("change", () => toggleOverlay(r.id, box.checked));
      const files = el("td");
      r.files.forEach((f, i) => {
        if (i) files.append(" · ");
        files.append(el("a", { href: `/api/runs/${encodeURIComponent(r.id)}/${f}`, download: `${r.id}-${f}`, text: f }));
      });
      return el("tr", { "data-run": r.id },
        el("td", {}, box),
        el("td", { title: `saved ${r.saved} because: ${r.reason}` },
          el("div", { text: `${r.id} · stage ${r.stage}/${Math.max(r.stages, 1)}` }), el("div", { class: "sub", text: r.label }),
          el("div", { class: "sub", text: `replaced by: ${r.reason}` })),
        el("td", { text: fmtSteps(r.steps), title: `${fmt(r.steps)} primitive steps, ${fmt(r.updates)} Q-updates` }),
        files);
    }));
    if (!runs.length) body.append(el("tr", {}, el("td", { colspan: "4", class: "sub", text: "none yet" })));
  }
}

async function toggleOverlay(id, on) {
  if (!on) { overlay.delete(id); drawCurve(); return; }
  try {
    overlay.set(id, await api("GET", `/api/runs/${encodeURIComponent(id)}/metrics?max_points=300`));
  } catch (e) { say(`run ${id}: ${e.message}`, "bad"); }
  drawCurve();
}

// ------------------------------------------------------------------- start
async function init() {
  loadToken();
  buildStatusTable();
  $("token-pill").addEventListener("click", async () => {
    if (askToken("Controls, settings and uploads need the server's token.")) await checkToken();
  });
  if (window.matchMedia("(max-width: 1100px)").matches) $("status-details").open = false;
  try {
    cfg = await api("GET", "/api/config");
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
    const [schema, sp] = await Promise.all([fetch("/openapi.json").then((r) => r.json()), api("GET", "/api/spaces")]);
    spaces = sp;
    buildForm(schema.components.schemas.TrainSettings.properties);
    const ev = schema.components.schemas.EvaluateRequest.properties;
    $("eval-controller").replaceChildren(...enumOf(ev.controller).map((v) => new Option(v, v)));
    $("heat-choice").replaceChildren(new Option("max over actions", "max"), ...spaces.actions.map((a) => new Option(`Q(s, ${a})`, a)));
    syncForm(await api("GET", "/api/settings"), true);
    showStatus(await api("GET", "/api/status"));
  } catch (e) {
    say(`status: ${e.message}`, "bad");
  }
  connectStream();
  refreshCurve();
  refreshQ();
  refreshRuns();
  pollEvaluation();
  setInterval(refreshCurve, 2000);
  setInterval(refreshQ, 2000);
  setInterval(refreshRuns, 5000);
  setInterval(() => { if (lastStatus) drawHeatmap(); }, 500);
}

const dashboardReady = init();  // lesson.js waits for it (the config, the token, the first status)
