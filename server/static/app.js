// The Avatar's live page: the plane P with the limb, the foil, the opponent's body and blade;
// joint readouts; the event log; sliders for low-level joint moves; the emergency stop.
// Plain JavaScript, no build step. Units are SI, as on the wire.
"use strict";

const api = (path) => new URL(`v1/${path}`, document.baseURI).href;
const state = { robot: null, telemetry: null, scene: null, events: [], dragging: new Set() };
const canvas = document.getElementById("plane");
const ctx = canvas.getContext("2d");
// the visible part of P, m
const VIEW = { x0: -0.45, x1: 1.15, y0: -1.5, y1: 0.55 };

function toPx([x, y]) {
  const s = Math.min(canvas.width / (VIEW.x1 - VIEW.x0), canvas.height / (VIEW.y1 - VIEW.y0));
  return [(x - VIEW.x0) * s, canvas.height - (y - VIEW.y0) * s];
}

async function request(method, path, body) {
  const headers = { "Content-Type": "application/json" };
  const token = new URLSearchParams(location.search).get("token");
  if (token) headers.Authorization = `Bearer ${token}`;
  const res = await fetch(api(path), { method, headers, body: body && JSON.stringify(body) });
  const data = await res.json().catch(() => ({}));
  if (!res.ok) throw new Error(data.message || `${res.status} ${res.statusText}`);
  return data;
}

function limbPoints() {
  const t = state.telemetry, r = state.robot;
  if (!t || !r) return null;
  const q = Object.fromEntries(t.joints.map((j) => [j.name, j.position_rad]));
  const elbow = [r.limb.upper_arm_m * Math.cos(q.shoulder), r.limb.upper_arm_m * Math.sin(q.shoulder)];
  return { shoulder: [0, 0], elbow, hand: t.hand_m, tip: t.tip_m };
}

function line(points, colour, width) {
  ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.beginPath();
  points.forEach((p, i) => { const [x, y] = toPx(p); i ? ctx.lineTo(x, y) : ctx.moveTo(x, y); });
  ctx.stroke();
}

function draw() {
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  line([[VIEW.x0, -1.4], [VIEW.x1, -1.4]], "#bbb", 1);  // the floor, for scale
  const sc = state.scene;
  if (sc && sc.body_m) {
    const [xf, xb, yf, yt] = sc.body_m;
    const [px, py] = toPx([xf, yt]), [qx, qy] = toPx([xb, yf]);
    ctx.fillStyle = "rgba(221,119,170,0.45)"; ctx.fillRect(px, py, qx - px, qy - py);
  }
  if (sc && sc.blade_m) line(sc.blade_m.length === 1 ? [sc.blade_m[0], sc.blade_m[0]] : sc.blade_m, "#2a2", 4);
  const L = limbPoints();
  if (L) {
    line([L.shoulder, L.elbow, L.hand], "#000", 6);
    line([L.hand, L.tip], "#1ab", 3);
    ctx.fillStyle = "#000";
    for (const p of [L.shoulder, L.elbow, L.hand]) { const [x, y] = toPx(p); ctx.beginPath(); ctx.arc(x, y, 4, 0, 7); ctx.fill(); }
  }
  requestAnimationFrame(draw);
}

function renderJoints() {
  const t = state.telemetry;
  if (!t) return;
  const body = document.querySelector("#joints tbody");
  body.innerHTML = t.joints.map((j) =>
    `<tr data-joint="${j.name}"><td>${j.name}</td><td class="pos">${j.position_rad.toFixed(3)}</td>` +
    `<td>${j.velocity_rad_s.toFixed(3)}</td></tr>`).join("");
  for (const j of t.joints) {
    const s = document.querySelector(`input[data-joint="${j.name}"]`);
    if (s && !state.dragging.has(j.name)) {
      s.value = j.position_rad;
      s.nextElementSibling.textContent = j.position_rad.toFixed(2);
    }
  }
}

function addEvents(events) {
  const list = document.getElementById("events");
  for (const e of events) {
    const li = document.createElement("li");
    li.className = `ev-${e.kind}`;
    const what = { defence: "parry", attack: "hit on the opponent", hit: "hit on the subject", block: "block" }[e.kind];
    let text = `t = ${e.t_s.toFixed(3)} s: ${what} (${e.link} on ${e.object})`;
    if (e.kind === "attack" && e.lethality !== null) text += `, height ${e.height_m.toFixed(2)} m, lethality ${e.lethality.toFixed(2)}`;
    li.textContent = text;
    list.prepend(li);
  }
}

function buildSliders() {
  const box = document.getElementById("sliders");
  box.innerHTML = "";
  for (const j of state.robot.joints) {
    const row = document.createElement("label");
    row.className = "slider";
    row.innerHTML = `<span>${j.name}</span><input type="range" data-joint="${j.name}" ` +
      `min="${j.lower_rad}" max="${j.upper_rad}" step="0.01" value="${j.home_rad}">` +
      `<output>${j.home_rad.toFixed(2)}</output>`;
    const input = row.querySelector("input"), out = row.querySelector("output");
    input.addEventListener("input", () => { state.dragging.add(j.name); out.textContent = Number(input.value).toFixed(2); });
    input.addEventListener("change", async () => {
      state.dragging.delete(j.name);
      try {
        await request("PUT", `joints/${j.name}`, { position_rad: Number(input.value) });
        status("");
      } catch (err) { status(`${j.name}: ${err.message}`); }
    });
    box.appendChild(row);
  }
}

function status(text) { document.getElementById("command-status").textContent = text; }

function connectTelemetry() {
  const url = api("ws/telemetry").replace(/^http/, "ws");
  const ws = new WebSocket(url);
  const badge = document.getElementById("link");
  ws.onopen = () => { badge.textContent = "telemetry: live"; badge.className = "badge on"; };
  ws.onmessage = (msg) => {
    const t = JSON.parse(msg.data);
    if (t.type !== "telemetry") return;
    state.telemetry = t;
    document.body.dataset.step = t.step;
    renderJoints();
    if (t.events && t.events.length) addEvents(t.events);
  };
  ws.onclose = () => {
    badge.textContent = "telemetry: reconnecting"; badge.className = "badge off";
    setTimeout(connectTelemetry, 1000);
  };
}

async function pollScene() {
  try {
    state.scene = await request("GET", "scene");
    document.getElementById("scene-t").textContent = state.scene.loaded ? state.scene.t_s.toFixed(2) : "–";
  } catch (err) { /* the next poll tries again */ }
  setTimeout(pollScene, 100);
}

async function main() {
  state.robot = await request("GET", "robot");
  document.getElementById("mode").textContent = `mode: ${state.robot.mode}`;
  buildSliders();
  document.getElementById("estop").addEventListener("click", async () => {
    try { await request("POST", "stop"); status("emergency stop engaged"); } catch (err) { status(err.message); }
  });
  document.getElementById("clear").addEventListener("click", async () => {
    try { await request("DELETE", "stop"); status(""); } catch (err) { status(err.message); }
  });
  connectTelemetry();
  pollScene();
  requestAnimationFrame(draw);
}

main().catch((err) => status(`cannot reach the Avatar: ${err.message}`));
