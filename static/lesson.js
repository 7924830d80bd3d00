// The lesson panel (data-panel="lesson"): the paper's arguments as experiments to run.
// It lists the lessons (GET /api/lessons), starts one (POST /api/lessons/{id}/start, asking
// first when the run has learned something, as the settings form does), shows the lesson
// in progress (GET /api/lessons/current: its steps, what to see, the question and its
// answer, its comparison runs' numbers), overlays the comparison runs on the learning
// curve (dashboard.js's curveHooks), runs the lesson's evaluations one after the other
// (POST/GET /api/evaluate) and draws their trails on a top view of the field, where in a
// lesson with "place" the ball and the robot can be dragged (POST /api/place).
// /?lesson=ID opens lesson ID; without the token on a server that has one (class mode)
// the page shows that lesson read only and follows the teacher's lesson.
// Uses dashboard.js's globals (loaded before): api, el, fmt, pct, fmtSteps, say,
// confirmLoss, showStatus, syncForm, dirty, refreshRuns, refreshCurve, drawCurve,
// pollEvaluation, lastStatus, token, tokenRequired, statusHooks, curveHooks, dashboardReady.
"use strict";

(() => {
  const $ = (id) => document.getElementById(id);
  const COMPARISON_COLOURS = ["#ffe066", "#ff6f61", "#9ccc65"];  // comparison runs on the curve
  const TRAIL_COLOURS = ["#4ea3ff", "#ffe066", "#ff6f61", "#c792ea", "#5fd3a0", "#ff9f40", "#f06292", "#e0e0e0"];
  // the field (core/params.py): 3 m square centred at 0, the 0.9 m goal on y = +1.5, the robot
  // a 0.45 m (along its heading) x 0.31 m box, the ball 0.09 m across, the camera 36 degrees
  const F = { half: 1.5, goal: 0.9, goalDepth: 0.08, robotL: 0.45, robotW: 0.31, ballR: 0.045,
              fov: (36 * Math.PI) / 180, handle: 0.36 };
  const TOP = { size: 400, margin: 20 };
  TOP.scale = (TOP.size - 2 * TOP.margin) / (2 * F.half);

  const L = {
    list: [],            // GET /api/lessons: {id, title, section, summary}
    current: null,       // the server's lesson in progress (whole), or null
    comparisons: [],     // its comparison runs with their counters
    shown: null,         // the lesson on the panel: the current one, or one to read (preview)
    preview: false,      // shown is not the lesson in progress: read only
    note: "",            // why it is read only
    curves: new Map(),   // comparison label -> its metrics (the curve's overlay)
    results: new Map(),  // evaluation label -> its result (with trails)
    stale: new Set(),    // keys of evaluation results from before this page started the lesson
    evaluating: false,
    place: null,         // the placement being dragged or sent: {robot: [x, y, th], ball: [x, y]}
    drag: null,          // {what: "ball" | "robot" | "turn", dx, dy}
    minVersion: -1,      // status versions below it predate the last placement
    field0: null,
    statusLesson: undefined,
    loaded: false,       // the first look is over (results found then are this lesson's)
  };

  // ------------------------------------------------------------ helpers
  function lessonSay(text, kind = "") {
    const m = $("lesson-message");
    m.textContent = text;
    m.className = "message " + kind;
  }
  const canControl = () => !tokenRequired || Boolean(token);
  const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
  const isCurrent = () => Boolean(L.current && L.shown && !L.preview && L.shown.id === L.current.id);
  const placing = () => isCurrent() && L.shown.place && canControl();
  const deg = (rad) => Math.round((rad * 180) / Math.PI);
  const resultKey = (r) => [r.label, r.table, r.controller, r.at_steps, r.goals, r.episodes, r.mean_time_steps].join("|");

  function setUrlLesson(id) {
    const url = new URL(location.href);
    if (id) url.searchParams.set("lesson", id); else url.searchParams.delete("lesson");
    history.replaceState(null, "", url.pathname + url.search + url.hash);
  }

  function lessonPart(text) {
    // a step about this panel: its evaluations, or its top view, or the whole panel
    if (/evaluation/i.test(text) && !$("lesson-evals").hidden) return "lesson-evals";
    if (/top view|drag|place/i.test(text)) return "lesson-view";
    return "lesson";
  }

  function goToPanel(name) {
    // a step's panel: scrolled to and marked for a moment (lesson-evals, lesson-view: parts of this one)
    const target = name.startsWith("lesson-") ? $(name) : document.querySelector(`[data-panel="${name}"]`);
    if (!target) return;
    target.scrollIntoView({ behavior: "smooth", block: name === "lesson" ? "start" : "center" });
    target.classList.remove("flash");
    void target.offsetWidth;  // restart the animation
    target.classList.add("flash");
    setTimeout(() => target.classList.remove("flash"), 1800);
  }

  // ------------------------------------------------------------- the list
  async function loadList() {
    try {
      L.list = (await api("GET", "/api/lessons")).lessons;
    } catch (e) {
      lessonSay(`lessons: ${e.message}`, "bad");
      return;
    }
    const sel = $("lesson-select");
    const keep = sel.value;
    sel.replaceChildren(...L.list.map((x) => {
      const o = new Option(`${x.id} · ${x.title} (${x.section})`, x.id);
      o.title = x.summary;
      return o;
    }));
    if (keep && L.list.some((x) => x.id === keep)) sel.value = keep;
  }

  // ---------------------------------------------------------- the current
  async function refreshCurrent() {
    let cur;
    try { cur = await api("GET", "/api/lessons/current"); } catch (e) { return; }
    const before = L.current ? L.current.id : null;
    L.current = cur.lesson;
    L.comparisons = cur.comparisons || [];
    const now = L.current ? L.current.id : null;
    if (now !== before) {
      if (L.loaded && now) {  // started elsewhere (the teacher): earlier results of the same labels are not its
        const st = await api("GET", "/api/evaluate").catch(() => null);
        for (const r of st ? st.history : []) L.stale.add(resultKey(r));
      }
      for (const label of [...L.curves.keys()]) if (!L.comparisons.some((c) => c.label === label)) L.curves.delete(label);
      if (!L.preview || (L.shown && L.shown.id === now)) show(L.current, false);
      else render();  // a preview: its note names the teacher's lesson
      refreshCurves();
    } else {
      renderComparisons();
    }
    showPill();
  }

  function show(lesson, preview, note = "") {
    const changed = (L.shown ? L.shown.id : null) !== (lesson ? lesson.id : null) || L.preview !== preview;
    L.shown = lesson;
    L.preview = Boolean(lesson) && preview;
    L.note = note;
    if (changed) { L.results.clear(); $("lesson-answer").open = false; }
    if (lesson) $("lesson-select").value = lesson.id;
    render();
  }

  function showPill() {
    const pill = $("lesson-pill");
    pill.hidden = !L.current;
    if (L.current) {
      pill.textContent = `lesson ${L.current.id}: ${L.current.title}`;
      pill.title = `the lesson in progress (${L.current.section}): go to the lesson panel`;
    }
  }

  // -------------------------------------------------------------- render
  function render() {
    const x = L.shown;
    const panel = $("lesson-panel");
    panel.classList.toggle("has-lesson", Boolean(x));
    panel.classList.toggle("preview", L.preview);
    $("lesson-body").hidden = !x;
    $("lesson-empty").hidden = Boolean(x);
    const sel = $("lesson-select").value;
    $("btn-lesson-start").textContent = L.current && sel === L.current.id ? "restart lesson" : "start lesson";
    $("btn-lesson-end").disabled = !L.current;
    $("lesson-sub").textContent = L.current ? `in progress: lesson ${L.current.id}` : "none in progress";
    const note = $("lesson-note");
    note.hidden = !L.preview;
    note.replaceChildren();
    if (L.preview) {
      note.append(L.note || "Read only: this lesson is not in progress.");
      if (L.current) {
        const b = el("button", { type: "button", text: `show the lesson in progress (${L.current.id}: ${L.current.title})` });
        b.addEventListener("click", () => show(L.current, false));
        note.append(" ", b);
      } else {
        note.append(" No lesson is in progress now.");
      }
    }
    if (!x) { drawTop(); return; }
    $("lesson-title").textContent = `${x.id}. ${x.title}`;
    $("lesson-section").textContent = `paper ${x.section}`;
    $("lesson-summary").textContent = x.summary;
    $("lesson-steps").replaceChildren(...x.steps.map((st) => {
      const li = el("li", {}, el("span", { text: st.do }));
      if (st.panel) {
        const b = el("button", { type: "button", class: "goto", "data-goto": st.panel, text: `→ ${st.panel}`,
                                 title: `scroll to the ${st.panel} panel and mark it` });
        b.addEventListener("click", () => goToPanel(st.panel === "lesson" ? lessonPart(st.do) : st.panel));
        li.append(" ", b);
      }
      return li;
    }));
    $("lesson-see").textContent = x.see;
    $("lesson-question").textContent = x.question;
    $("lesson-answer-text").textContent = x.answer;
    renderComparisons();
    renderEvaluations();
    renderPlacing();
    drawTop();
  }

  function renderComparisons() {
    const box = $("lesson-comparisons");
    const x = L.shown;
    const comps = x ? x.comparisons : [];
    box.hidden = !comps.length;
    if (!comps.length) return;
    const live = isCurrent();
    const row = (colour, name, sub, lr) => el("tr", {},
      el("td", {}, swatch(colour), el("span", { text: name }), sub ? el("div", { class: "sub", text: sub }) : ""),
      el("td", { text: lr ? fmtSteps(lr.steps) : "-", title: lr ? `${fmt(lr.steps)} primitive steps, ${fmt(lr.updates)} Q-updates` : "" }),
      el("td", { text: lr ? (lr.stages ? `S${lr.stage}/${lr.stages}` : "none") : "-", title: "LEM stage of its stages" }),
      el("td", { text: lr ? pct(lr.success_recent) : "-", title: lr ? `${fmt(lr.goals)} goals of ${fmt(lr.attempts)} attempts; recent success, exploring` : "" }),
      el("td", { text: lr ? fmt(lr.sum_max_q) : "-", title: "sum of max Q (the learning curve's value)" }));
    const rows = [row(CURVE_COLOUR, "this run", "the lesson's settings", live && lastStatus ? lastStatus.learner : null)];
    comps.forEach((c, i) => {
      const got = live ? L.comparisons.find((k) => k.label === c.label) : null;
      const over = Object.entries(c.settings || {}).map(([k, v]) => `${k}=${v}`).join(", ");
      rows.push(row(COMPARISON_COLOURS[i % COMPARISON_COLOURS.length], c.label,
                    [c.note, over].filter(Boolean).join(" · "), got ? got.learner : null));
    });
    $("lesson-comp-table").tBodies[0].replaceChildren(...rows);
  }

  function evalColour(evs, i) {
    // an evaluation of a run's table has that run's colour (the curve's, the table's) when each
    // evaluation judges a table of its own; else (baselines, robot presets) one colour each
    const ev = evs[i];
    const tables = evs.map((e) => (e.controller === "learned" ? e.table : null));
    const own = tables.every((t) => t !== null) && new Set(tables).size === tables.length;
    if (!own) return TRAIL_COLOURS[i % TRAIL_COLOURS.length];
    if (ev.table === "learner") return CURVE_COLOUR;
    const k = ((L.shown && L.shown.comparisons) || []).findIndex((c) => c.label === ev.table);
    return k >= 0 ? COMPARISON_COLOURS[k % COMPARISON_COLOURS.length] : TRAIL_COLOURS[i % TRAIL_COLOURS.length];
  }

  function swatch(colour) {
    const s = el("span", { class: "lswatch" });
    s.style.background = colour;
    return s;
  }

  function renderEvaluations() {
    const x = L.shown;
    const evs = x ? x.evaluations : [];
    $("lesson-evals").hidden = !evs.length;
    if (!evs.length) return;
    const b = $("btn-lesson-evaluate");
    b.disabled = !isCurrent() || L.evaluating;
    b.title = !isCurrent() ? "only for the lesson in progress" : `runs ${evs.length} evaluations, one after the other (training goes on)`;
    $("lesson-eval-table").tBodies[0].replaceChildren(...evs.map((ev, i) => {
      const r = L.results.get(ev.label);
      const who = ev.controller === "learned" ? `learned (${ev.table === "learner" ? "this run" : ev.table})` : ev.controller;
      const sub = [who !== ev.label ? who : "", ev.robot ? `robot ${ev.robot}` : ""].filter(Boolean).join(" · ");
      const name = el("td", { title: `${who}, robot ${ev.robot || "the run's"}, ${ev.episodes} starts, ${ev.trajectories} trails drawn` },
        swatch(evalColour(evs, i)), el("span", { text: ev.label }), sub ? el("div", { class: "sub", text: sub }) : "");
      if (r && r.failed) return el("tr", {}, name, el("td", { colspan: "4", class: "bad", text: `failed: ${r.failed}` }));
      return el("tr", {}, name,
        el("td", { text: r ? `${pct(r.success_rate)} (${pct(r.ci95[0])}-${pct(r.ci95[1])})` : "-",
                   title: r ? `${r.goals} goals of ${r.episodes}; Wilson's 95% interval` : "not run yet" }),
        el("td", { text: r ? fmt(r.mean_steps) : "-", title: "mean state steps (actions) of the successful attempts (Table 2)" }),
        el("td", { text: r ? fmt(r.mean_time_steps) : "-", title: "mean primitives of 33 ms of the successful attempts" }),
        el("td", { text: r ? fmt(r.episodes) : fmt(ev.episodes), title: "attempts" }));
    }));
  }

  function renderPlacing() {
    const on = placing();
    const eye = Boolean(L.shown && L.shown.place);  // the robot's camera beside the top view
    $("lesson-body").classList.toggle("place", eye);
    $("lesson-eye").hidden = !eye;
    if (eye) copyCamera();
    $("topview").classList.toggle("placing", on);
    $("heading-row").hidden = !(L.shown && L.shown.place);
    $("robot-heading").disabled = !on;
    const hint = $("topview-hint");
    if (!L.shown || !L.shown.place) hint.textContent = "field 0 from above, live: the goal at the top";
    else if (!isCurrent()) hint.textContent = "placing works in the lesson in progress";
    else if (!canControl()) hint.textContent = "placing needs the server's token (the teacher places)";
    else hint.textContent = "drag the ball or the robot; drag the robot's white handle (or shift + drag) to turn it";
  }

  // --------------------------------------------------------- start / end
  async function startLesson(id, fromUrl = false) {
    const brief = L.list.find((x) => x.id === id);
    const name = brief ? `Lesson ${id} (${brief.title})` : `Lesson ${id}`;
    if (!confirmLoss(`${name} loads its own settings and starts a new experiment.`)) {
      lessonSay("cancelled: nothing changed, the current run goes on", "");
      if (fromUrl) await preview(id, "Not started (cancelled): read only. Press start lesson to start it.");
      return false;
    }
    lessonSay(`starting lesson ${id} …`);
    try {
      const r = await api("POST", `/api/lessons/${encodeURIComponent(id)}/start`);
      const before = await api("GET", "/api/evaluate").catch(() => null);
      L.stale = new Set((before ? before.history : []).map(resultKey));
      dirty.clear();
      syncForm(r.status.settings, true);
      showStatus(r.status);
      L.current = r.lesson;
      L.curves.clear();
      show(r.lesson, false);
      L.results.clear();
      setUrlLesson(id);
      lessonSay(`lesson ${id} loaded${r.status.message ? `: ${r.status.message}` : ""}; press start (Controls) when ready`, "ok");
      await refreshCurrent();
      refreshRuns();
      refreshCurve();
      return true;
    } catch (e) {
      if (e.status === 401) {
        await preview(id, "The teacher starts lessons (this server needs its token): read only.");
      } else {
        lessonSay(`lesson ${id} refused: ${e.message}`, "bad");
      }
      return false;
    }
  }

  async function preview(id, note) {
    try {
      const lesson = await api("GET", `/api/lessons/${encodeURIComponent(id)}`);
      show(lesson, !(L.current && L.current.id === id), note);
    } catch (e) {
      lessonSay(`lesson ${id}: ${e.message}`, "bad");
    }
  }

  async function endLesson() {
    if (!L.current) return;
    try {
      const s = await api("DELETE", "/api/lessons/current");
      showStatus(s);
      lessonSay(`lesson ${L.current.id} ended: its comparison runs are under saved runs${s.message ? ` (${s.message})` : ""}`, "ok");
      L.current = null;
      L.comparisons = [];
      L.curves.clear();
      setUrlLesson(null);
      show(null, false);
      showPill();
      refreshRuns();
      drawCurve();
    } catch (e) {
      lessonSay(`end lesson refused: ${e.message}`, "bad");
    }
  }

  // ----------------------------------------------------------- the curve
  async function refreshCurves() {
    if (!L.current) { if (L.curves.size) { L.curves.clear(); drawCurve(); } return; }
    let fetched = false;
    await Promise.all(L.current.comparisons.map(async (c) => {
      // a curve gains a record only with a LEM check: fetch it again only after the run's updates moved on
      const live = L.comparisons.find((k) => k.label === c.label);
      const mark = live ? live.learner.updates : null;
      const have = L.curves.get(c.label);
      if (have && mark !== null && have.mark === mark) return;
      try {
        const m = await api("GET", `/api/lessons/current/comparisons/${encodeURIComponent(c.label)}/metrics?max_points=300`);
        L.curves.set(c.label, { ...m, mark });
        fetched = true;
      } catch (e) { /* the next round */ }
    }));
    if (fetched) drawCurve();
  }

  curveHooks.push(() => {
    if (!L.current) return [];
    return L.current.comparisons.map((c, i) => {
      const m = L.curves.get(c.label);
      return { rows: m ? m.metrics : [], shifts: m ? m.shifts : [], colour: COMPARISON_COLOURS[i % COMPARISON_COLOURS.length],
               width: 1.5, label: `lesson comparison: ${c.label}${c.note ? ` (${c.note})` : ""}` };
    });
  });

  // ---------------------------------------------------------- evaluations
  async function waitEvaluation(progress) {
    for (;;) {
      const st = await api("GET", "/api/evaluate");
      if (st.state !== "running") return st;
      if (progress) progress(st);
      await sleep(400);
    }
  }

  async function runEvaluations() {
    const lesson = L.current;
    if (!lesson || L.evaluating || !isCurrent()) return;
    L.evaluating = true;
    L.results.clear();
    renderEvaluations();
    drawTop();
    const n = lesson.evaluations.length;
    try {
      for (const [i, ev] of lesson.evaluations.entries()) {
        if (!L.current || L.current.id !== lesson.id) { lessonSay("the lesson changed: evaluations stopped", "bad"); break; }
        const what = `${i + 1}/${n}: ${ev.label}`;
        await waitEvaluation((st) => lessonSay(`waiting for the evaluation already running (${fmt(st.seconds)} s) …`));
        lessonSay(`evaluating ${what} on ${fmt(ev.episodes)} starts …`);
        await api("POST", "/api/evaluate", { controller: ev.controller, episodes: ev.episodes, table: ev.table,
                                              robot: ev.robot ?? null, trajectories: ev.trajectories, label: ev.label });
        pollEvaluation();  // the Evaluate panel follows too
        const st = await waitEvaluation((s) => lessonSay(`evaluating ${what} on ${fmt(ev.episodes)} starts … ${fmt(s.seconds)} s`));
        if (st.state === "failed") L.results.set(ev.label, { failed: st.error || "failed" });
        else if (st.result) L.results.set(ev.label, st.result);
        renderEvaluations();
        drawTop();
      }
      if (L.current && L.current.id === lesson.id) lessonSay(`${n} evaluation${n === 1 ? "" : "s"} done: trails on the top view`, "ok");
    } catch (e) {
      lessonSay(`evaluations stopped: ${e.message}`, "bad");
    } finally {
      L.evaluating = false;
      renderEvaluations();
      pollEvaluation();
    }
  }

  async function followEvaluations() {
    // a page that is not running them itself (a student's) picks the lesson's results up
    if (L.evaluating || !isCurrent() || !L.shown.evaluations.length) return;
    let st;
    try { st = await api("GET", "/api/evaluate"); } catch (e) { return; }
    const labels = new Set(L.shown.evaluations.map((e) => e.label));
    let changed = false;
    for (const r of st.history || []) {
      if (!labels.has(r.label) || L.stale.has(resultKey(r))) continue;
      if (L.results.get(r.label) !== r && resultKey(L.results.get(r.label) || {}) !== resultKey(r)) { L.results.set(r.label, r); changed = true; }
    }
    if (changed) { renderEvaluations(); drawTop(); }
  }

  // ------------------------------------------------------------- top view
  const X = (x) => TOP.margin + (x + F.half) * TOP.scale;
  const Y = (y) => TOP.margin + (F.half - y) * TOP.scale;
  const toField = (px, py) => [(px - TOP.margin) / TOP.scale - F.half, F.half - (py - TOP.margin) / TOP.scale];

  function pose() {
    // the placement shown: the one being dragged or sent, else field 0's from the status
    if (L.place) return L.place;
    const f = L.field0;
    if (!f) return null;
    return { robot: [f.robot_xy[0], f.robot_xy[1], f.robot_theta], ball: [f.ball_xy[0], f.ball_xy[1]] };
  }

  function drawTop() {
    const c = $("topview");
    const ctx = c.getContext("2d");
    const S = TOP.scale;
    ctx.clearRect(0, 0, c.width, c.height);
    ctx.fillStyle = "#2b6a33";
    ctx.fillRect(X(-F.half), Y(F.half), 2 * F.half * S, 2 * F.half * S);
    ctx.strokeStyle = "#f4f4f4";
    ctx.lineWidth = 2;
    ctx.strokeRect(X(-F.half), Y(F.half), 2 * F.half * S, 2 * F.half * S);
    ctx.lineWidth = 1;
    ctx.strokeStyle = "#ffffff55";
    ctx.beginPath(); ctx.moveTo(X(-F.half), Y(0)); ctx.lineTo(X(F.half), Y(0)); ctx.stroke();
    ctx.fillStyle = "#2f5fe6";  // the goal, on the top line
    ctx.fillRect(X(-F.goal / 2), Y(F.half) - F.goalDepth * S * 1.6, F.goal * S, F.goalDepth * S * 1.6);
    ctx.fillStyle = "#c9d1db";
    ctx.font = "11px system-ui, sans-serif";
    ctx.fillText("goal", X(F.goal / 2) + 6, Y(F.half) - 4);
    const trails = drawTrails(ctx);
    const p = pose();
    if (!p) { ctx.fillStyle = "#c9d1db"; ctx.fillText("waiting for the status …", X(-0.5), Y(0)); return; }
    const [rx, ry, th] = p.robot;
    ctx.save();
    if (trails && !placing()) ctx.globalAlpha = 0.45;  // the trails first: field 0 now, faded
    // the camera's 36-degree wedge, clipped to the field
    ctx.save();
    ctx.beginPath(); ctx.rect(X(-F.half), Y(F.half), 2 * F.half * S, 2 * F.half * S); ctx.clip();
    ctx.fillStyle = "#ffffff22";
    ctx.strokeStyle = "#ffffff88";
    ctx.beginPath();
    ctx.moveTo(X(rx), Y(ry));
    for (const s of [-1, 1]) ctx.lineTo(X(rx + 4.5 * Math.cos(th + s * F.fov / 2)), Y(ry + 4.5 * Math.sin(th + s * F.fov / 2)));
    ctx.closePath(); ctx.fill();
    ctx.beginPath();
    for (const s of [-1, 1]) { ctx.moveTo(X(rx), Y(ry)); ctx.lineTo(X(rx + 4.5 * Math.cos(th + s * F.fov / 2)), Y(ry + 4.5 * Math.sin(th + s * F.fov / 2))); }
    ctx.stroke();
    ctx.restore();
    // the robot: a box with its heading
    const c0 = Math.cos(th), s0 = Math.sin(th), hl = F.robotL / 2, hw = F.robotW / 2;
    const pt = (dx, dy) => [X(rx + c0 * dx - s0 * dy), Y(ry + s0 * dx + c0 * dy)];
    ctx.fillStyle = L.drag && L.drag.what !== "ball" ? "#d7dbe0" : "#b4b9c0";
    ctx.strokeStyle = "#222";
    ctx.beginPath();
    [[-hl, -hw], [hl, -hw], [hl, hw], [-hl, hw]].forEach(([a, b], i) => { const [u, v] = pt(a, b); if (i) ctx.lineTo(u, v); else ctx.moveTo(u, v); });
    ctx.closePath(); ctx.fill(); ctx.stroke();
    ctx.strokeStyle = "#111"; ctx.lineWidth = 3;
    ctx.beginPath(); ctx.moveTo(...pt(0, 0)); ctx.lineTo(...pt(hl, 0)); ctx.stroke();
    ctx.lineWidth = 1;
    if (placing()) {  // the turning handle, ahead of the robot
      ctx.strokeStyle = "#ffffffaa";
      ctx.beginPath(); ctx.moveTo(...pt(hl, 0)); ctx.lineTo(...pt(F.handle, 0)); ctx.stroke();
      ctx.fillStyle = "#ffffff";
      ctx.beginPath(); ctx.arc(...pt(F.handle, 0), 6, 0, 2 * Math.PI); ctx.fill();
    }
    // the ball
    ctx.fillStyle = "#ff3b30";
    ctx.strokeStyle = "#fff";
    ctx.beginPath(); ctx.arc(X(p.ball[0]), Y(p.ball[1]), Math.max(5, F.ballR * S), 0, 2 * Math.PI); ctx.fill();
    if (L.drag && L.drag.what === "ball") ctx.stroke();
    ctx.restore();
  }

  function drawTrails(ctx) {
    // one colour an evaluation; the first drawn widest, so paths that coincide show every colour
    const evs = L.shown ? L.shown.evaluations : [];
    const legend = [];
    const n = evs.filter((ev) => ((L.results.get(ev.label) || {}).trails || []).length).length;
    let k = 0;
    evs.forEach((ev, i) => {
      const r = L.results.get(ev.label);
      if (!r || !r.trails || !r.trails.length) return;
      const colour = evalColour(evs, i);
      const outcomes = r.trails.map((t) => t.outcome);
      legend.push([colour, `${ev.label}: ${r.trails.length} trail${r.trails.length === 1 ? "" : "s"} (${outcomes.join(", ")})`]);
      const width = 1.6 + 1.3 * (n - 1 - k++);
      for (const t of r.trails) {
        line(ctx, t.robot, colour, width, []);
        line(ctx, t.ball, colour, 1.2, [4, 3]);
        const start = t.robot[0];
        if (start) { ctx.strokeStyle = colour; ctx.beginPath(); ctx.arc(X(start[0]), Y(start[1]), 4, 0, 2 * Math.PI); ctx.stroke(); }
        const end = t.ball[t.ball.length - 1];
        if (!end) continue;
        const ex = X(end[0]), ey = Y(end[1]);
        ctx.fillStyle = colour; ctx.strokeStyle = colour; ctx.lineWidth = 2;
        if (t.outcome === "goal") { ctx.beginPath(); ctx.arc(ex, ey, 4.5, 0, 2 * Math.PI); ctx.fill(); }
        else if (t.outcome === "out") { ctx.beginPath(); ctx.moveTo(ex - 5, ey - 5); ctx.lineTo(ex + 5, ey + 5); ctx.moveTo(ex + 5, ey - 5); ctx.lineTo(ex - 5, ey + 5); ctx.stroke(); }
        else ctx.fillRect(ex - 4, ey - 4, 8, 8);
        ctx.lineWidth = 1;
      }
    });
    const box = $("topview-legend");
    const key = JSON.stringify(legend);
    if (box.dataset.key === key) return legend.length;
    box.dataset.key = key;
    box.replaceChildren(...legend.map(([colour, text]) => { const e = el("span", { text }); e.style.setProperty("--c", colour); return e; }));
    if (legend.length) box.append(el("span", { class: "plain", text: "solid: robot, dashed: ball · ○ start · ● goal, × out, ■ time-out" }));
    return legend.length;
  }

  function line(ctx, pts, colour, width, dash) {
    if (!pts || pts.length < 2) return;
    ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.setLineDash(dash);
    ctx.beginPath();
    pts.forEach(([x, y], k) => (k ? ctx.lineTo(X(x), Y(y)) : ctx.moveTo(X(x), Y(y))));
    ctx.stroke();
    ctx.setLineDash([]); ctx.lineWidth = 1;
  }

  function showField0(s) {
    if (s.version < L.minVersion) return;
    L.field0 = s.field0;
    const f = s.field0;
    $("lesson-state").textContent = f.state_label;
    $("lesson-state").title = `field 0's state #${f.state}: (ball position, size) (goal position, size, orientation); see the legend`;
    $("lesson-pose").textContent = `robot (${f.robot_xy[0].toFixed(2)}, ${f.robot_xy[1].toFixed(2)}) m, heading ${deg(f.robot_theta)}° · `
      + `ball (${f.ball_xy[0].toFixed(2)}, ${f.ball_xy[1].toFixed(2)}) m`;
    const slider = $("robot-heading");
    if (!L.drag && !L.place && document.activeElement !== slider) {
      slider.value = String(wrapDeg(deg(f.robot_theta)));
      $("robot-heading-value").textContent = `${slider.value}°`;
    }
    if (!L.drag) drawTop();
  }
  const wrapDeg = (d) => ((((d + 180) % 360) + 360) % 360) - 180;

  function copyCamera() {
    // the Robot camera panel's frame, drawn again here (no second request for it)
    const img = $("camera");
    if ($("lesson-eye").hidden || !img.complete || !img.naturalWidth) return;
    const c = $("lesson-camera");
    if (c.width !== img.naturalWidth || c.height !== img.naturalHeight) { c.width = img.naturalWidth; c.height = img.naturalHeight; }
    c.getContext("2d").drawImage(img, 0, 0);
  }
  $("camera").addEventListener("load", copyCamera);

  // -------------------------------------------------------------- placing
  function eventField(ev) {
    const c = $("topview");
    const r = c.getBoundingClientRect();
    return toField(((ev.clientX - r.left) * c.width) / r.width, ((ev.clientY - r.top) * c.height) / r.height);
  }

  function hit(x, y, shift) {
    const p = pose();
    if (!p) return null;
    const [rx, ry, th] = p.robot;
    if (Math.hypot(x - p.ball[0], y - p.ball[1]) < 0.12) return { what: "ball", dx: p.ball[0] - x, dy: p.ball[1] - y };
    const hx = rx + F.handle * Math.cos(th), hy = ry + F.handle * Math.sin(th);
    if (Math.hypot(x - hx, y - hy) < 0.1) return { what: "turn", dx: 0, dy: 0 };
    const c0 = Math.cos(th), s0 = Math.sin(th), u = (x - rx) * c0 + (y - ry) * s0, v = -(x - rx) * s0 + (y - ry) * c0;
    if (Math.abs(u) <= F.robotL / 2 + 0.04 && Math.abs(v) <= F.robotW / 2 + 0.04) {
      return { what: shift ? "turn" : "robot", dx: rx - x, dy: ry - y };
    }
    return null;
  }

  const clamp = (v) => Math.max(-F.half, Math.min(F.half, v));

  const canvas = $("topview");
  canvas.addEventListener("pointerdown", (ev) => {
    if (!placing() || L.drag) return;
    const [x, y] = eventField(ev);
    const h = hit(x, y, ev.shiftKey);
    if (!h) return;
    ev.preventDefault();
    const p = pose();
    L.place = { robot: [...p.robot], ball: [...p.ball] };
    L.drag = h;
    canvas.setPointerCapture(ev.pointerId);
    canvas.style.cursor = "grabbing";
    drawTop();
  });
  canvas.addEventListener("pointermove", (ev) => {
    const [x, y] = eventField(ev);
    if (!L.drag) {
      const h = placing() ? hit(x, y, ev.shiftKey) : null;
      canvas.style.cursor = h ? (h.what === "turn" ? "alias" : "grab") : "default";
      return;
    }
    const p = L.place;
    if (L.drag.what === "ball") p.ball = [clamp(x + L.drag.dx), clamp(y + L.drag.dy)];
    else if (L.drag.what === "robot") p.robot = [clamp(x + L.drag.dx), clamp(y + L.drag.dy), p.robot[2]];
    else p.robot = [p.robot[0], p.robot[1], Math.atan2(y - p.robot[1], x - p.robot[0])];
    $("robot-heading").value = String(wrapDeg(deg(p.robot[2])));
    $("robot-heading-value").textContent = `${$("robot-heading").value}°`;
    drawTop();
  });
  const drop = (ev) => {
    if (!L.drag) return;
    L.drag = null;
    canvas.style.cursor = "default";
    if (ev.type === "pointercancel") { L.place = null; drawTop(); return; }
    sendPlace();
  };
  canvas.addEventListener("pointerup", drop);
  canvas.addEventListener("pointercancel", drop);

  $("robot-heading").addEventListener("input", (ev) => {
    const p = pose();
    if (!p || !placing()) return;
    L.place = { robot: [p.robot[0], p.robot[1], (Number(ev.target.value) * Math.PI) / 180], ball: [...p.ball] };
    $("robot-heading-value").textContent = `${ev.target.value}°`;
    drawTop();
  });
  $("robot-heading").addEventListener("change", () => { if (L.place) sendPlace(); });

  let placeBusy = false;
  let placeQueued = false;
  async function sendPlace() {
    // one placement at a time; one made while another is on its way follows it
    if (!L.place) return;
    if (placeBusy) { placeQueued = true; return; }
    placeBusy = true;
    const sent = L.place;
    const body = { robot: sent.robot.map((v) => Number(v.toFixed(4))), ball: sent.ball.map((v) => Number(v.toFixed(4))) };
    const before = L.field0 ? L.field0.state_label : null;
    const done = () => { if (L.place === sent && !L.drag) L.place = null; };
    try {
      const s = await api("POST", "/api/place", body);
      L.minVersion = s.version;
      done();
      showStatus(s);
      const now = s.field0.state_label;
      lessonSay(`placed: the robot at (${body.robot[0].toFixed(2)}, ${body.robot[1].toFixed(2)}) heading ${deg(body.robot[2])}°, `
        + `the ball at (${body.ball[0].toFixed(2)}, ${body.ball[1].toFixed(2)}); the state ${now === before ? `stays ${now}` : `is now ${now}`}`, "ok");
    } catch (e) {
      done();
      lessonSay(`placing refused: ${e.status === 409 || e.status === 400 ? ApiError.text(e.detail) : e.message}`, "bad");
    } finally {
      placeBusy = false;
      if (placeQueued && !L.drag) { placeQueued = false; sendPlace(); }
      drawTop();
    }
  }

  // ------------------------------------------------------------ the status
  statusHooks.push((s) => {
    showField0(s);
    const id = s.lesson === undefined ? null : s.lesson;
    if (L.statusLesson !== undefined && id !== L.statusLesson) refreshCurrent();  // started or ended elsewhere
    L.statusLesson = id;
    if (isCurrent() && !L.evaluating) renderPlacing();
  });

  // --------------------------------------------------------------- wiring
  $("btn-lesson-start").addEventListener("click", () => { const id = $("lesson-select").value; if (id) startLesson(id); });
  $("lesson-select").addEventListener("change", () => {
    const id = $("lesson-select").value;
    const brief = L.list.find((x) => x.id === id);
    $("lesson-select").title = brief ? brief.summary : "";
    render();
    if (L.current && id === L.current.id) show(L.current, false);
    else if (id) preview(id, "Read only: press start lesson to load it.");
  });
  $("btn-lesson-end").addEventListener("click", endLesson);
  $("btn-lesson-evaluate").addEventListener("click", runEvaluations);
  $("lesson-pill").addEventListener("click", (ev) => { ev.preventDefault(); if (L.current) show(L.current, false); goToPanel("lesson"); });

  window.lessonPanel = {  // for tests and the console: where a field point is on the top view's canvas
    toCanvas: (x, y) => [X(x), Y(y)], toField, state: L,
  };

  async function initLessons() {
    await dashboardReady;
    await loadList();
    await refreshCurrent();
    try {  // results of this lesson's evaluations already run (a reload, a student's page)
      if (L.current) await followEvaluations();
    } catch (e) { /* none */ }
    const want = new URL(location.href).searchParams.get("lesson");
    if (want) {
      if (!L.list.some((x) => x.id === want)) {
        lessonSay(`?lesson=${want}: no such lesson; the lessons are ${L.list.map((x) => x.id).join(", ")}`, "bad");
      } else if (L.current && L.current.id === want) {
        show(L.current, false);
      } else if (!canControl()) {
        await preview(want, "The teacher starts lessons (this server needs its token): you are reading this one.");
      } else {
        await startLesson(want, true);
      }
      goToPanel("lesson");
    }
    if (L.statusLesson === undefined && lastStatus) L.statusLesson = lastStatus.lesson ?? null;
    L.loaded = true;
    setInterval(refreshCurrentIfAny, 2000);
    setInterval(() => { if (L.current) refreshCurves(); }, 3000);
    setInterval(followEvaluations, 4000);
  }

  function refreshCurrentIfAny() {
    if (L.current || (lastStatus && lastStatus.lesson)) refreshCurrent();
  }

  render();
  initLessons();
})();
