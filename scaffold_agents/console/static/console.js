// The scaffold console's page: polls /api/view, draws the top view and the tables, sends orders.
// No framework and nothing from the internet: one canvas, two tables, fetch().
"use strict";

const PERIOD_MS = 100;  // 10 Hz: the robots replan at 10 Hz, a faster view would show nothing new
const canvas = document.getElementById("map");
const ctx = canvas.getContext("2d");
const message = document.getElementById("message");
// What the page drew last, for an operator's tools and for the browser test (tests/console).
// freshFrames: frames in which some robot's mocap pose was newer than in the frame before.
const state = { arena: null, view: null, frames: 0, freshFrames: 0, frameTimes: [], drawn: {}, gotoRobot: null, errors: 0, orders: [] };
window.scaffoldConsole = state;

function toCanvas(x, y) {
  const a = state.arena.arena, s = state.scale;
  return [state.margin + (x - a.min[0]) * s, canvas.height - state.margin - (y - a.min[1]) * s];
}

function toWorld(px, py) {
  const a = state.arena.arena, s = state.scale;
  return [a.min[0] + (px - state.margin) / s, a.min[1] + (canvas.height - state.margin - py) / s];
}

function fit() {
  const a = state.arena.arena;
  state.margin = 20;
  const w = a.max[0] - a.min[0], h = a.max[1] - a.min[1];
  state.scale = Math.min((canvas.width - 2 * state.margin) / w, (canvas.height - 2 * state.margin) / h);
  canvas.height = Math.round(h * state.scale + 2 * state.margin);
}

function box(min, max, fill, stroke) {
  const [x0, y0] = toCanvas(min[0], min[1]), [x1, y1] = toCanvas(max[0], max[1]);
  ctx.fillStyle = fill; ctx.fillRect(x0, y1, x1 - x0, y0 - y1);
  if (stroke) { ctx.strokeStyle = stroke; ctx.strokeRect(x0, y1, x1 - x0, y0 - y1); }
}

function polyline(points, width, dash) {
  if (points.length < 2) return;
  ctx.lineWidth = width; ctx.setLineDash(dash);
  ctx.beginPath();
  points.forEach((p, i) => { const [x, y] = toCanvas(p[0], p[1]); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
  ctx.stroke(); ctx.setLineDash([]);
}

function drawRobot(r) {
  if (!r.position) return;
  const [x, y] = toCanvas(r.position[0], r.position[1]);
  const color = r.mode === "estopped" ? "#c62828" : "#1565c0";
  ctx.strokeStyle = color;
  polyline(r.rest, 1.5, [6, 4]);
  polyline(r.committed, 4, []);
  if (r.teb_m) {
    const tx = r.teb_m[0] * state.scale, ty = r.teb_m[1] * state.scale;
    ctx.lineWidth = 1; ctx.strokeRect(x - tx, y - ty, 2 * tx, 2 * ty);
  }
  ctx.fillStyle = color; ctx.beginPath(); ctx.arc(x, y, 5, 0, 2 * Math.PI); ctx.fill();
  if (r.goal) {
    const [gx, gy] = toCanvas(r.goal[0], r.goal[1]);
    ctx.lineWidth = 1; ctx.beginPath();
    ctx.moveTo(gx - 5, gy - 5); ctx.lineTo(gx + 5, gy + 5); ctx.moveTo(gx + 5, gy - 5); ctx.lineTo(gx - 5, gy + 5);
    ctx.stroke();
  }
  ctx.fillStyle = "#000"; ctx.font = "12px sans-serif";
  ctx.fillText(`${r.id} ${r.position[2].toFixed(2)} m`, x + 8, y - 8);
  state.drawn[r.id] = { x: r.position[0], y: r.position[1], z: r.position[2], pose_t: r.pose_t };
}

function drawHuman(h) {
  const [x, y] = toCanvas(h.position[0], h.position[1]);
  ctx.fillStyle = "rgba(239, 108, 0, 0.10)";
  ctx.beginPath(); ctx.arc(x, y, h.reach_m * state.scale, 0, 2 * Math.PI); ctx.fill();
  const horizon = state.arena.prediction_horizon_s;
  const [vx, vy] = toCanvas(h.position[0] + h.velocity[0] * horizon, h.position[1] + h.velocity[1] * horizon);
  ctx.strokeStyle = "#ef6c00"; ctx.lineWidth = 2; ctx.beginPath(); ctx.moveTo(x, y); ctx.lineTo(vx, vy); ctx.stroke();
  ctx.fillStyle = "#ef6c00"; ctx.beginPath(); ctx.arc(x, y, 6, 0, 2 * Math.PI); ctx.fill();
  ctx.fillStyle = "#000"; ctx.fillText(h.id, x + 8, y + 14);
  state.drawn[h.id] = { x: h.position[0], y: h.position[1], z: h.position[2], pose_t: h.pose_t };
}

function draw() {
  const a = state.arena;
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  box(a.arena.min, a.arena.max, "#fafafa", "#444");
  a.obstacles.forEach(o => box(o.min, o.max, "#9e9e9e", "#424242"));
  state.view.humans.forEach(drawHuman);
  state.view.robots.forEach(drawRobot);
  if (state.gotoRobot) {
    ctx.fillStyle = "#000"; ctx.fillText(`click the map: where ${state.gotoRobot} goes`, 10, 14);
  }
}

function button(label, target, action, cls) {
  const b = document.createElement("button");
  b.textContent = label; b.dataset.target = target; b.dataset.action = action;
  if (cls) b.className = cls;
  return b;
}

function fmt(v, digits, unit) { return v === undefined || v === null ? "-" : `${Number(v).toFixed(digits)}${unit}`; }

function robotCells(r) {
  const link = r.alive === false ? "lost" : (r.link_quality === undefined ? "-" : `${Math.round(100 * r.link_quality)} %`);
  const planner = r.plan_state ? `${r.plan_state}${r.plan_failures ? `, ${r.plan_failures} failed` : ""}${r.detail ? `: ${r.detail}` : ""}` : "-";
  return [r.id, r.mode || "-", fmt(r.battery_v, 2, " V"), link, fmt(r.replan_hz, 1, " Hz"), fmt(r.plan_age_s, 2, " s"),
    planner, r.teb_violations === undefined ? "-" : String(r.teb_violations)];
}

function humanCells(h) {
  const beta = Object.entries(h.beta).map(([r, b]) => `${r}: ${b}`).join(", ") || "-";
  return [h.id, `${Math.hypot(h.velocity[0], h.velocity[1]).toFixed(2)} m/s`, beta];
}

// A row is made once per body and its cells' text updated after: a button is never replaced under a click.
function row(tbody, id, count, withButtons) {
  let tr = document.getElementById(id);
  if (tr) return tr;
  tr = document.createElement("tr"); tr.id = id;
  for (let i = 0; i < count; i++) tr.appendChild(document.createElement("td"));
  if (withButtons) {
    const td = document.createElement("td"), target = id.replace(/^robot-/, "");
    if (state.arena.live) {  // a replay sends no orders
      [["take off", "takeoff"], ["land", "land"], ["go to", "goto"], ["e-stop", "estop", "estop"]]
        .forEach(([label, action, cls]) => td.appendChild(button(label, target, action, cls)));
    }
    tr.appendChild(td);
  }
  tbody.appendChild(tr);
  return tr;
}

function fill(tr, texts, stale) {
  texts.forEach((text, i) => {
    const td = tr.children[i];
    if (td.textContent !== text) td.textContent = text;
    td.className = stale && i > 0 ? "stale" : "";
  });
}

function tables() {
  const robots = document.querySelector("#robots tbody"), humans = document.querySelector("#humans tbody");
  state.view.robots.forEach(r => {
    const tr = row(robots, `robot-${r.id}`, 8, true);
    fill(tr, robotCells(r), !r.mode);
    tr.querySelector('button[data-action="goto"]')?.classList.toggle("armed", state.gotoRobot === r.id);
  });
  state.view.humans.forEach(h => fill(row(humans, `human-${h.id}`, 3, false), humanCells(h), false));
}

function say(text, error) { message.textContent = text; message.className = error ? "error" : ""; }

async function order(target, action, goal) {
  state.orders.push({ target, action, clicked_at: Date.now() / 1000 });  // wall clock, as the fleet's stamps
  const body = { target, action };
  if (goal) body.goal = goal;
  try {
    const response = await fetch("/api/command", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
    const answer = await response.json();
    if (response.ok) say(`sent ${answer.sent}`); else say(`not sent: ${answer.error}`, true);
  } catch (err) { say(`not sent: ${err}`, true); }
}

document.addEventListener("click", event => {
  const b = event.target.closest("button[data-action]");
  if (!b) return;
  if (b.dataset.action === "goto") {
    state.gotoRobot = state.gotoRobot === b.dataset.target ? null : b.dataset.target;
    if (state.view) tables();
    return;
  }
  order(b.dataset.target, b.dataset.action);
});

canvas.addEventListener("click", event => {
  if (!state.gotoRobot || !state.arena) return;
  const rect = canvas.getBoundingClientRect();
  const [x, y] = toWorld(event.clientX - rect.left, event.clientY - rect.top);
  const robot = state.gotoRobot; state.gotoRobot = null;
  order(robot, "goto", [Math.round(x * 100) / 100, Math.round(y * 100) / 100]);
});

// A recorded run (scaffold console --run): the page keeps the clock, the server the frames.
const replay = { t: 0, playing: true, last: 0 };
state.replay = replay;

function advanceReplay(now) {
  const a = state.arena;
  if (replay.playing) replay.t = Math.min(a.end, replay.t + (now - replay.last) / 1000);
  replay.last = now;
  if (replay.t >= a.end) { replay.playing = false; document.getElementById("play").textContent = "play"; }
  document.getElementById("scrub").value = Math.round(1000 * (replay.t - a.start) / Math.max(1e-9, a.end - a.start));
  document.getElementById("clock").textContent = `t = ${(replay.t - a.start).toFixed(1)} s of ${(a.end - a.start).toFixed(1)} s`;
}

function startReplay() {
  const a = state.arena;
  replay.t = a.start; replay.last = performance.now();
  document.getElementById("timeline").hidden = false;
  document.getElementById("fleet-buttons").hidden = true;  // a replay sends no orders
  document.getElementById("play").addEventListener("click", () => {
    if (!replay.playing && replay.t >= a.end) replay.t = a.start;
    replay.playing = !replay.playing;
    document.getElementById("play").textContent = replay.playing ? "pause" : "play";
  });
  document.getElementById("scrub").addEventListener("input", event => {
    replay.t = a.start + (a.end - a.start) * Number(event.target.value) / 1000;
  });
}

async function tick() {
  const started = performance.now();
  if (!state.arena.live) advanceReplay(started);
  try {
    const response = await fetch(state.arena.live ? "/api/view" : `/api/view?t=${replay.t}`, { cache: "no-store" });
    if (!response.ok) throw new Error(`HTTP ${response.status}`);
    state.view = await response.json();
    const before = Object.fromEntries(Object.entries(state.drawn).map(([id, d]) => [id, d.pose_t]));
    draw();
    // The tables at 2 Hz: rebuilding their rows is most of a frame's work, and text changing faster is unreadable.
    if (state.frames % 5 === 0) tables();
    if (state.view.robots.some(r => r.pose_t && r.pose_t !== before[r.id])) state.freshFrames += 1;
    state.frames += 1; state.frameTimes.push(performance.now());
    if (state.frameTimes.length > 100) state.frameTimes.shift();
    if (message.textContent === "connecting…" || message.textContent.startsWith("no data")) say(state.arena.live ? "live" : "replay of a recorded run");
  } catch (err) { state.errors += 1; say(`no data from the console: ${err}`, true); }
  // A fixed cadence: the time the fetch and the drawing took comes off the wait.
  setTimeout(tick, Math.max(0, PERIOD_MS - (performance.now() - started)));
}

async function start() {
  try {
    state.arena = await (await fetch("/api/arena")).json();
  } catch (err) { say(`no data from the console: ${err}`, true); setTimeout(start, 1000); return; }
  document.getElementById("fleet").textContent = `— fleet ${state.arena.fleet}`;
  fit();
  if (!state.arena.live) startReplay();
  tick();
}

start();
