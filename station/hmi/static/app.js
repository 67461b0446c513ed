"use strict";
// The station page: one Server-Sent Events stream (/api/events) keeps `picture` current;
// commands are POSTs to /api/cmd/<name> with the session's CSRF token. The command table
// (which state accepts which command) and the role come from /api/session, never from here.
// Every text from the station is set with textContent (never parsed as HTML).

const $ = (id) => document.getElementById(id);
const SVGNS = "http://www.w3.org/2000/svg";
const ARROW_MAX_PX = 36;
let session = null;
let picture = null;
let ackedSeq = null; // "run_id#seq" of the prompt this page acknowledged
// {state, t_pub, t_hmi, t_page}: publication time, arrival in station-hmi, arrival in the page
window.hmiStateLog = [];

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  for (const c of children) e.append(c);
  return e;
}

function svg(tag, attrs = {}) {
  const e = document.createElementNS(SVGNS, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  return e;
}

const fmt = (x, n = 2) => (x === null || x === undefined ? "–" : Number(x).toFixed(n));
const norm = (v) => (v ? Math.hypot(...v) : null);

function age(iso) {
  if (!iso) return "–";
  const s = (Date.now() - Date.parse(iso)) / 1000;
  if (s < 90) return `${Math.max(0, Math.round(s))} s`;
  if (s < 5400) return `${Math.round(s / 60)} min`;
  if (s < 172800) return `${(s / 3600).toFixed(1)} h`;
  return `${(s / 86400).toFixed(1)} d`;
}

// ---- commands -------------------------------------------------------------------------
async function send(name, payload) {
  const msg = $("cmd-message");
  msg.hidden = false;
  msg.className = "message pending";
  msg.textContent = `${name}: sent…`;
  let d;
  try {
    const r = await fetch(`/api/cmd/${name}`, {
      method: "POST",
      headers: { "content-type": "application/json", "x-csrf-token": session.csrf },
      body: JSON.stringify(payload),
    });
    d = await r.json();
  } catch (e) {
    d = { ok: false, error: `HMI not reachable: ${e}` };
  }
  if (d.ok) {
    const { ok, schema, ...rest } = d.reply;
    msg.className = "message accepted";
    msg.textContent = `${name} accepted ${JSON.stringify(rest)}`;
  } else {
    msg.className = "message refused";
    msg.replaceChildren(el("b", {}, `${name} refused: `), el("span", { id: "cmd-error" }, d.error));
  }
  return d;
}

function on(id, fn) {
  const e = $(id);
  if (e) e.addEventListener("click", fn); // engineer-only elements are absent for operators
}

function bindCommands() {
  $("prompt-picture").addEventListener("error", pictureMissing);
  on("btn-measure", () => {
    const body = $("body-id").value.trim();
    send("measure", body ? { body_id: body } : {});
  });
  on("btn-abort", () => send("abort", {}));
  on("btn-reset", () => send("reset", {}));
  on("btn-calibrate", () => {
    const robots = [...document.querySelectorAll("#cal-robots input:checked")].map((i) => i.value);
    send("calibrate", { method: $("cal-method").value, robots });
  });
  on("btn-activate", () => send("activate", {
    robot: $("act-robot").value,
    calibration_id: Number($("act-id").value),
    reason: $("act-reason").value.trim(),
  }));
  for (const id of ["act-id", "act-reason"]) if ($(id)) $(id).addEventListener("input", renderButtons);
  on("btn-ack", async () => {
    const p = picture.prompt;
    const note = $("prompt-note").value.trim();
    const payload = { run_id: p.run_id, seq: p.seq };
    if (note) payload.note = note;
    const d = await send("ack", payload);
    if (d.ok) {
      ackedSeq = `${p.run_id}#${p.seq}`;
      renderPrompt();
    }
  });
  on("logout", async () => {
    await fetch("/logout", { method: "POST", headers: { "x-csrf-token": session.csrf } });
    window.location.assign("/login");
  });
}

function accepted(cmd) {
  const states = session.commands[cmd] || [];
  return picture !== null && states.includes(picture.state);
}

function renderButtons() {
  for (const b of document.querySelectorAll("button[data-cmd]")) {
    b.disabled = !accepted(b.dataset.cmd);
  }
  const p = picture && picture.prompt;
  const open = p && p.expects === "ack" && ackedSeq !== `${p.run_id}#${p.seq}`;
  $("btn-ack").disabled = !(open && accepted("ack"));
  if ($("btn-calibrate") && !document.querySelector("#cal-robots input:checked")) {
    $("btn-calibrate").disabled = true;
  }
  if ($("btn-activate") && !($("act-id").value && $("act-reason").value.trim())) {
    $("btn-activate").disabled = true;
  }
}

// ---- panels ---------------------------------------------------------------------------
function renderState() {
  const s = $("state");
  s.textContent = picture.state || "unknown";
  s.className = `state st-${picture.state || "unknown"}`;
  const since = picture.state_t ? ` · since ${new Date(picture.state_t).toLocaleTimeString()}` : "";
  $("reason").textContent = (picture.reason || "") + since;
  $("link").textContent = picture.link === "ok" ? "" : `station link: ${picture.link}`;
}

function actionText(a) {
  if (!a || typeof a !== "object") return String(a ?? "–");
  const { do: what, ...rest } = a;
  const args = Object.values(rest).map((v) => (Array.isArray(v) ? v.join(" ") : String(v)));
  return [what, ...args].join(" ");
}

// The open prompt's drawing (/static/pictures/<picture>.svg), shown large in the centre column.
function renderPicture(p) {
  const img = $("prompt-picture");
  $("picture-panel").hidden = !(p && p.picture);
  if (!p || !p.picture) return;
  const src = `/static/pictures/${encodeURIComponent(p.picture)}.svg`;
  $("picture-title").textContent = `${p.step} · #${p.seq}`;
  if (img.getAttribute("src") !== src) {
    img.hidden = false;
    $("picture-missing").hidden = true;
    img.alt = `picture ${p.picture}`;
    img.dataset.picture = p.picture;
    img.setAttribute("src", src);
  }
}

function pictureMissing() {
  const img = $("prompt-picture");
  img.hidden = true;
  $("picture-missing").hidden = false;
  $("picture-missing").textContent = `no picture "${img.dataset.picture}" in this HMI`;
}

function renderPrompt() {
  const p = picture.prompt;
  $("prompt").hidden = !p;
  $("prompt-none").hidden = !!p;
  if (p) {
    $("prompt-step").textContent = p.step;
    $("prompt-seq").textContent = p.seq;
    $("prompt-attempt").textContent = p.attempt > 1 ? `attempt ${p.attempt}` : "";
    $("prompt-text").textContent = p.text;
    $("prompt-action").textContent = actionText(p.action);
    $("prompt-instrument").textContent = p.instrument || "–";
    $("prompt-redo").hidden = !p.redo_reason;
    $("prompt-redo").textContent = p.redo_reason ? `redo: ${p.redo_reason}` : "";
    $("prompt-note").placeholder = p.redo_reason ? "reason for the redo" : "note (optional)";
    const acked = ackedSeq === `${p.run_id}#${p.seq}`;
    $("prompt-ack-row").hidden = p.expects !== "ack" || acked;
    $("prompt-acked").hidden = !(acked || p.expects !== "ack");
    $("prompt-acked").textContent = acked
      ? "acknowledged"
      : "the instrument answers this step (no acknowledgement)";
  }
  renderPicture(p);
  const ul = $("cal-events");
  ul.replaceChildren(
    ...picture.calibration_events.slice(-6).map((e) => {
      const ev = e.event || {};
      return el("li", {}, `${ev.kind || "?"} ${ev.step || ""}`);
    })
  );
  renderButtons();
}

function renderCycle() {
  const c = picture.cycle;
  const bars = $("cycle-bars");
  const chips = $("cycle-features");
  if (!c) {
    $("cycle-title").textContent = "– none since the HMI started";
    bars.replaceChildren();
    chips.replaceChildren();
    return;
  }
  $("cycle-title").textContent = `${c.cycle} · body ${c.body_id} · ${c.done}/${c.total}`;
  const done = {};
  const status = {};
  for (const f of c.features) {
    done[f.robot] = (done[f.robot] || 0) + 1;
    status[f.name] = f.status;
  }
  const plan = picture.plan || {};
  const robots = [...new Set([...Object.keys(plan), ...Object.keys(done)])].sort();
  const bar = (label, n, total) => {
    const pct = total ? Math.min(100, (100 * n) / total) : 0;
    const fill = el("div", { class: "fill" });
    fill.style.width = `${pct}%`;
    const track = el("div", { class: total ? "bar" : "bar unknown",
      title: total ? "" : "the robot's total is known after the first stored result" }, fill);
    return el("div", { class: "bar-row" }, el("span", { class: "bar-label" }, label), track, el("span", { class: "bar-n" }, total ? `${n}/${total}` : `${n} done`));
  };
  bars.replaceChildren(bar("all", c.done, c.total),
    ...robots.map((r) => bar(r, done[r] || 0, (plan[r] || []).length)));
  const names = robots.flatMap((r) => plan[r] || []);
  for (const f of c.features) if (!names.includes(f.name)) names.push(f.name);
  chips.replaceChildren(...names.map((n) =>
    el("span", { class: `chip s-${(status[n] || "pending").toLowerCase()}`, title: n }, n)));
}

function drawMap(result) {
  const slot = $("deviation-map");
  const feats = result.features.filter((f) => f.nominal_w_mm);
  if (!feats.length) {
    slot.replaceChildren();
    return;
  }
  const xs = feats.map((f) => f.nominal_w_mm[0]);
  const ys = feats.map((f) => f.nominal_w_mm[1]);
  const [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  const W = 420, H = 220, pad = 24;
  const k = Math.min((W - 2 * pad) / (x1 - x0 || 1), (H - 2 * pad) / (y1 - y0 || 1));
  const px = (x) => W / 2 + (x - (x0 + x1) / 2) * k;
  const py = (y) => H / 2 - (y - (y0 + y1) / 2) * k; // body y to the left: up on the screen
  const s = svg("svg", { viewBox: `0 0 ${W} ${H}`, class: "map", role: "img" });
  const bx0 = px(x0) - 14, bx1 = px(x1) + 14, by0 = py(y1) - 14, by1 = py(y0) + 14;
  const nose = Math.min(40, (bx1 - bx0) / 8);
  const outline = [[bx0 + nose, by0], [bx1 - nose, by0], [bx1, by0 + nose], [bx1, by1 - nose],
    [bx1 - nose, by1], [bx0 + nose, by1], [bx0, by1 - nose], [bx0, by0 + nose]];
  s.append(svg("polygon", { points: outline.map((p) => p.join(",")).join(" "), class: "outline" }));
  const t = s.appendChild(svg("text", { x: 6, y: H - 6, class: "map-note" }));
  t.textContent = "top view (x →, y ↑) · holes: in-plane deviation, 0.5 mm = 20 px " +
    `(longest drawn ${ARROW_MAX_PX} px)`;
  const arrowScale = 40; // px per mm
  for (const f of feats) {
    const cx = px(f.nominal_w_mm[0]), cy = py(f.nominal_w_mm[1]);
    const d = f.deviation_w_mm;
    if (d && f.kind === "hole") { // a surface point's in-plane offset is not a deviation
      const len = Math.hypot(d[0], d[1]) * arrowScale;
      const k = len > ARROW_MAX_PX ? ARROW_MAX_PX / len : 1;
      s.append(svg("line", { x1: cx, y1: cy, x2: cx + d[0] * arrowScale * k,
        y2: cy - d[1] * arrowScale * k, class: `dev s-${f.status.toLowerCase()}` }));
    }
    const c = s.appendChild(svg("circle", { cx, cy, r: 4.5, class: `pt s-${f.status.toLowerCase()}`,
      "data-feature": f.name }));
    const title = c.appendChild(svg("title"));
    title.textContent = `${f.name} ${f.status} |d| ${fmt(norm(d))} mm`;
  }
  slot.replaceChildren(s);
}

function renderResult() {
  const r = picture.result;
  const tbody = document.querySelector("#result-table tbody");
  if (!r) {
    $("result-title").textContent = "– no result stored yet";
    tbody.replaceChildren();
    return;
  }
  $("result-title").textContent = `${r.body_id} · cycle ${r.cycle} · ${r.finished || ""}`;
  const v = $("result-verdict");
  v.textContent = r.verdict;
  v.className = `verdict s-${r.verdict.toLowerCase()}`;
  const count = (st) => r.features.filter((f) => f.status === st).length;
  $("count-ok").textContent = count("OK");
  $("count-nok").textContent = count("NOK");
  $("count-nm").textContent = count("NOT_MEASURED");
  const order = { NOK: 0, NOT_MEASURED: 1, OK: 2 };
  const rows = [...r.features].sort((a, b) => (order[a.status] ?? 3) - (order[b.status] ?? 3));
  tbody.replaceChildren(...rows.map((f) => el("tr", { class: `s-${f.status.toLowerCase()}`,
    "data-feature": f.name }, el("td", {}, f.name), el("td", {}, f.kind), el("td", {}, f.robot),
    el("td", {}, f.status), el("td", {}, fmt(norm(f.deviation_w_mm))),
    el("td", {}, fmt(f.deviation_normal_mm)), el("td", {}, fmt(f.tolerance_mm)),
    el("td", { class: "note", title: f.reason || "" }, f.reason || ""))));
  drawMap(r);
}

function renderDevices() {
  const tbody = document.querySelector("#devices tbody");
  const errs = (h) => ["timeouts", "framing_errors", "checksum_errors", "device_errors",
    "protocol_errors", "stale_data"].reduce((a, k) => a + (h[k] || 0), 0);
  tbody.replaceChildren(...Object.entries(picture.devices).sort().flatMap(([name, h]) => {
    const cls = !h.connected ? "bad" : h.last_error ? "warn" : "good";
    const row = el("tr", { class: cls, "data-device": name }, el("td", {}, name),
      el("td", {}, h.connected ? "up" : "down"), el("td", {}, String(errs(h))));
    if (!h.last_error) return [row];
    return [row, el("tr", { class: `${cls} err`, "data-device-error": name },
      el("td", { class: "note", colspan: "3" }, h.last_error))];
  }));
}

function driftCell(robot, c) {
  // the robot's last drift check on its reference artefact (status.drift, docs/quality.md);
  // a robot without a reference artefact has no key in status.drift, one not yet checked null
  const all = picture.drift || {};
  const attrs = { "data-drift": robot };
  if (!(robot in all)) return el("td", { ...attrs, title: "no reference artefact" }, "–");
  const d = all[robot];
  if (!d) return el("td", { ...attrs, title: "no drift check yet" }, "–");
  const active = c ? `${c.method}#${c.id}` : "none";
  if (d.calibration !== active) {  // checked with an earlier calibration: not this one's drift
    return el("td", { ...attrs, class: "drift-warn",
      title: `last check (${age(d.t)} ago) with ${d.calibration}: a reference for ${active} is due` },
    "due");
  }
  const text = d.kind === "reference" ? "ref" : `${d.drift_mm.toFixed(3)} mm`;
  const title = `${d.kind} ${age(d.t)} ago (${d.trigger}): drift ${d.drift_mm.toFixed(3)}` +
    ` ± ${d.u_mm.toFixed(3)} mm, threshold ${d.threshold_mm.toFixed(3)} mm` +
    (d.ok ? "" : " — recalibrate");
  return el("td", { ...attrs, class: d.ok ? (d.beyond ? "drift-warn" : "") : "drift-bad", title },
    d.ok ? text : `${text} recal.`);
}

function sensorCell(robot) {
  // the robot's active sensor calibration (status.sensor_calibrations): id and age
  const s = (picture.sensor_calibrations || {})[robot];
  if (!s) {
    return el("td", { "data-sensor": robot, class: "muted",
      title: "no sensor calibration: the nominal sensor file" }, "nominal");
  }
  return el("td", { "data-sensor": robot, title: `sensor calibration ${s.id}, ${s.created_utc}` },
    `${s.id} · ${age(s.created_utc)}`);
}

function renderCalibrations() {
  const tbody = document.querySelector("#calibrations tbody");
  const robots = Object.keys(picture.calibrations).sort();
  tbody.replaceChildren(...robots.map((r) => {
    const c = picture.calibrations[r];
    return el("tr", { class: c ? "good" : "bad", "data-robot": r }, el("td", {}, r),
      el("td", {}, c ? String(c.id) : "none"), el("td", {}, c ? c.method : "–"),
      el("td", {}, c ? age(c.created_utc) : "–"), driftCell(r, c), sensorCell(r));
  }));
  $("calibration-warnings").replaceChildren(...(picture.warnings || []).map((w) =>
    el("li", { class: "warn", title: w }, w)));
  const sel = $("act-robot");
  if (sel && sel.options.length !== robots.length) {
    sel.replaceChildren(...robots.map((r) => el("option", { value: r }, r)));
  }
  const box = $("cal-robots");
  if (!box) return;
  const checked = new Set([...box.querySelectorAll("input:checked")].map((i) => i.value));
  box.replaceChildren(...robots.map((r) => {
    const i = el("input", { type: "checkbox", value: r, id: `cal-robot-${r}` });
    i.checked = checked.has(r);
    i.addEventListener("change", renderButtons);
    return el("label", {}, i, r);
  }));
}

function renderAlarms() {
  const a = picture.alarms;
  $("alarms").replaceChildren(...(a.length ? a.slice(-20).reverse().map((x) =>
    el("li", { class: "bad" }, `${x.t || ""} ${x.key}: ${x.text || x.message || JSON.stringify(x)}`))
    : [el("li", { class: "muted" }, "no alarms")]));
}

function renderAll() {
  $("station-id").textContent = picture.station;
  renderState();
  renderPrompt();
  renderCycle();
  renderResult();
  renderDevices();
  renderCalibrations();
  renderAlarms();
  renderButtons();
}

// ---- live events (mirror of station/hmi/link.py's picture updates) --------------------
function onEvent(type, ev) {
  const d = ev.data;
  if (picture === null) return;
  if (type === "state") {
    if (d.t) {
      window.hmiStateLog.push({ state: d.state, t_pub: d.t, t_hmi: ev.t_hmi, t_page: Date.now() });
    }
    if (window.hmiStateLog.length > 1000) window.hmiStateLog.shift();
    picture.state = d.state;
    picture.reason = d.reason;
    picture.state_t = d.t;
    if (d.state !== "calibrating") picture.prompt = null;
    renderState();
    renderPrompt();
  } else if (type === "prompt") {
    picture.prompt = d;
    renderPrompt();
  } else if (type === "progress" && d.kind === "feature") {
    if (!picture.cycle || picture.cycle.cycle !== d.cycle) {
      picture.cycle = { cycle: d.cycle, body_id: d.body_id, features: [] };
    }
    picture.cycle.done = d.done;
    picture.cycle.total = d.total;
    const f = d.feature || {};
    picture.cycle.features.push({ name: f.name, robot: f.robot, status: f.status, kind: f.kind });
    renderCycle();
  } else if (type === "progress" && d.kind === "calibration") {
    picture.calibration_events.push(d);
    picture.calibration_events.splice(0, picture.calibration_events.length - 20);
    renderPrompt();
  } else if (type === "result") {
    picture.result = d;
    picture.plan = {};
    for (const f of d.features) (picture.plan[f.robot] ||= []).push(f.name);
    renderResult();
    renderCycle();  // the per-robot totals are known now
  } else if (type === "calibration") {
    picture.calibrations[d.robot] = d.calibration;
    (picture.sensor_calibrations ||= {})[d.robot] = d.sensor_calibration || null;
    renderCalibrations();
  } else if (type === "sensor_calibrations") {
    picture.sensor_calibrations = d;
    renderCalibrations();
  } else if (type === "warnings") {
    picture.warnings = d;
    renderCalibrations();
  } else if (type === "calibrations") {
    picture.calibrations = d;
    renderCalibrations();
  } else if (type === "drift") {
    picture.drift = d;
    renderCalibrations();
  } else if (type === "devices") {
    picture.devices = d.devices;
    renderDevices();
  } else if (type === "alarm") {
    picture.alarms.push(d);
    picture.alarms.splice(0, picture.alarms.length - 50);
    renderAlarms();
  } else if (type === "link") {
    picture.link = d;
    renderState();
  }
  renderButtons();
}

function connect() {
  const es = new EventSource("/api/events");
  es.addEventListener("picture", (e) => {
    picture = JSON.parse(e.data);
    renderAll();
    document.body.dataset.ready = "1";
  });
  for (const t of ["state", "prompt", "progress", "result", "calibration", "calibrations",
    "drift", "devices", "alarm", "link"]) {
    es.addEventListener(t, (e) => onEvent(t, JSON.parse(e.data)));
  }
  es.onerror = () => {
    $("link").textContent = "HMI connection lost, reconnecting…";
  };
}

async function init() {
  const r = await fetch("/api/session");
  if (r.status === 401) {
    window.location.assign("/login");
    return;
  }
  session = await r.json();
  $("user").textContent = session.user;
  $("role").textContent = session.role;
  if (session.role !== "engineer") {
    for (const e of document.querySelectorAll(".engineer")) e.remove();
  } else {
    $("cal-method").replaceChildren(...session.methods.map((m) => el("option", { value: m }, m)));
  }
  bindCommands();
  connect();
  setInterval(() => picture && renderCalibrations(), 10000);
}

init();
