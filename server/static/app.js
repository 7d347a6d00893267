// The Avatar's live page: the plane P with the limb, the foil, the opponent's body and blade;
// joint readouts; the event log; sliders for low-level joint moves; the emergency stop; the
// bout as the brain fences it (GET /v1/bout: detection, decision latency, the predicted blade,
// the planned foil); and a person playing the opponent (a puppet blade: PUT /v1/scene/puppet).
// Plain JavaScript, no build step. Units are SI, as on the wire.
"use strict";

const api = (path) => new URL(`v1/${path}`, document.baseURI).href;
const state = { robot: null, telemetry: null, scene: null, events: [], dragging: new Set(),
                bout: null };

// The opponent a person plays: the shipped parry-riposte opponent's body where it stands after
// its step, and a 0.5 m blade held level at its hand (0.95, 0) m, pointing at the subject (its
// tip at 0.45 m); the blade moves only as the person moves it. start, speeds and lattice are
// the brain's business (the Avatar ignores them).
const PUPPET_SCENARIO = {
  name: "a person", description: "the live page's puppet opponent",
  start: { joints_rad: [-0.9, 2.0, 1.03] }, speeds: { hand_m_s: 0.3, wrist_rad_s: 2.0 },
  horizon_s: 10.0,  // a bout: press "play the opponent" again for the next
  objects: {
    body: { x_m: [0.68, 0.92], y_m: [-1.40, 0.35] },
    blade: { shape: "segment", points_m: [[0.95, 0.0], [0.45, 0.0]], window_s: [0.0, 10.0] },
  },
  after_parry: { blade_exit_s: 0.0 },
};
const DRAW_HZ = 25;
const POSE_PERIOD_MS = 20;  // poses are posted at 50 Hz, the telemetry's rate
const KEY_SPEED_M_S = 0.3, KEY_TURN_RAD_S = 1.0;
const HEARTBEAT_TICKS = 5;  // out of P, a null pose every 100 ms: the Avatar learns our clock
const puppet = {
  active: false, inPlane: false, busy: false, pointer: null, stamp: 0, sentStamp: -1, ticks: 0,
  grip: [0.95, 0.0], angle: Math.PI, length: 0.5, keys: new Set(),
};
const canvas = document.getElementById("plane");
const ctx = canvas.getContext("2d");
// the visible part of P, m
const VIEW = { x0: -0.45, x1: 1.15, y0: -1.5, y1: 0.55 };

function scale() {
  return Math.min(canvas.width / (VIEW.x1 - VIEW.x0), canvas.height / (VIEW.y1 - VIEW.y0));
}

function toPx([x, y]) {
  const s = scale();
  return [(x - VIEW.x0) * s, canvas.height - (y - VIEW.y0) * s];
}

// a pointer event's position on the plane, m
function toPlane(ev) {
  // the drawing area: inside the border, scaled if CSS shows the canvas at another size
  const r = canvas.getBoundingClientRect(), s = scale();
  const px = (ev.clientX - r.left - canvas.clientLeft) * canvas.width / canvas.clientWidth;
  const py = (ev.clientY - r.top - canvas.clientTop) * canvas.height / canvas.clientHeight;
  return [px / s + VIEW.x0, (canvas.height - py) / s + VIEW.y0];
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

function line(points, colour, width, dash) {
  ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.setLineDash(dash || []); ctx.beginPath();
  points.forEach((p, i) => { const [x, y] = toPx(p); i ? ctx.lineTo(x, y) : ctx.moveTo(x, y); });
  ctx.stroke();
  ctx.setLineDash([]);
}

const asLine = (blade) => (blade.length === 1 ? [blade[0], blade[0]] : blade);

function draw() {
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  line([[VIEW.x0, -1.4], [VIEW.x1, -1.4]], "#bbb", 1);  // the floor, for scale
  const sc = state.scene;
  if (sc && sc.body_m) {
    const [xf, xb, yf, yt] = sc.body_m;
    const [px, py] = toPx([xf, yt]), [qx, qy] = toPx([xb, yf]);
    ctx.fillStyle = "rgba(221,119,170,0.45)"; ctx.fillRect(px, py, qx - px, qy - py);
  }
  const b = state.bout;
  if (b) {  // what the brain predicted of the blade, and the foil of the chain it planned
    for (const p of b.predicted_blade) line(asLine(p.blade_m), "#8c8", 1.5, [6, 4]);
    for (const f of b.chain) line([f.hand_m, f.tip_m], "rgba(17,170,187,0.35)", 1);
  }
  if (puppet.active && puppet.inPlane) line(puppetBlade(), "#999", 1, [2, 3]);  // your hand
  // the blade as the sensor sees it (the telemetry's observation: what the brain sees), else
  // as the scene reports it
  const seen = state.telemetry && state.telemetry.opponent ? state.telemetry.opponent.blade_m
    : sc && sc.blade_m;
  if (seen) line(asLine(seen), "#2a2", 4);
  const L = limbPoints();
  if (L) {
    line([L.shoulder, L.elbow, L.hand], "#000", 6);
    line([L.hand, L.tip], "#1ab", 3);
    ctx.fillStyle = "#000";
    for (const p of [L.shoulder, L.elbow, L.hand]) { const [x, y] = toPx(p); ctx.beginPath(); ctx.arc(x, y, 4, 0, 7); ctx.fill(); }
  }
  // 25 frames a second: the telemetry comes at 50 Hz, and a page that redraws at the display's
  // rate takes a core's worth from the brain on a small machine
  setTimeout(() => requestAnimationFrame(draw), 1000 / DRAW_HZ);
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
  try {
    state.bout = await request("GET", "bout");
    renderBout();
  } catch (err) { /* likewise */ }
  setTimeout(pollScene, 100);
}

const sec = (v, digits = 3) => (v === null || v === undefined ? "–" : `${v.toFixed(digits)} s`);

function renderBout() {
  const b = state.bout;
  const set = (id, text) => { document.getElementById(id).textContent = text; };
  if (!b) {
    for (const id of ["bout-phase", "bout-detected", "latency", "bout-predicted", "bout-planned", "bout-happened"]) set(id, "–");
    return;
  }
  const phase = { watching: "on guard, watching", detected: "attack detected", streamed: "chain streamed",
                  late: "too late: no stale plan sent", over: "bout over" }[b.phase];
  set("bout-phase", `bout ${b.bout}: ${phase}` + (b.phase === "over" ? (b.ok ? " (as planned)" : " (not as planned)") : ""));
  set("bout-detected", sec(b.detection_t_s));
  set("latency", b.decision_latency_s === null ? "–"
    : `${(1000 * b.decision_latency_s).toFixed(0)} ms (budget ${(1000 * b.budget_s).toFixed(0)} ms)`);
  set("bout-predicted", b.predicted_kind || "–");
  set("bout-planned", `${sec(b.planned_parry_s)} / ${sec(b.planned_hit_s)}`);
  set("bout-happened", `${sec(b.parry_s)} / ${sec(b.hit_s)}`);
  document.getElementById("bout-problems").innerHTML = "";
  for (const p of b.problems) {
    const li = document.createElement("li"); li.textContent = p;
    document.getElementById("bout-problems").appendChild(li);
  }
}

// ---------------------------------------------------------------- a person plays the opponent

function puppetBlade() {
  const [x, y] = puppet.grip;
  return [[x, y], [x + puppet.length * Math.cos(puppet.angle), y + puppet.length * Math.sin(puppet.angle)]];
}

function puppetStatus(text) { document.getElementById("puppet-status").textContent = text; }

async function startPuppet() {
  try {
    await request("PUT", "scene?puppet=true", PUPPET_SCENARIO);
    await request("POST", "scene/start");
    const pts = PUPPET_SCENARIO.objects.blade.points_m;
    puppet.grip = [...pts[0]];
    puppet.angle = Math.atan2(pts[1][1] - pts[0][1], pts[1][0] - pts[0][0]);
    puppet.length = Math.hypot(pts[1][0] - pts[0][0], pts[1][1] - pts[0][1]);
    puppet.active = true; puppet.inPlane = false; puppet.sentStamp = -1; puppet.stamp = 0;
    puppetStatus("you are the opponent: drag the blade");
  } catch (err) { puppetStatus(err.message); }
}

// the pointer holds the blade's tip: the blade follows it rigidly, at its angle (Q and E turn it)
function aim(ev) {
  puppet.stamp = ev.timeStamp;  // when the person made the pose (the Avatar plays it then)
  const [x, y] = toPlane(ev);
  puppet.grip = [x - puppet.length * Math.cos(puppet.angle), y - puppet.length * Math.sin(puppet.angle)];
}

function bindPuppet() {
  canvas.addEventListener("pointerdown", (ev) => {
    if (!puppet.active) return;
    canvas.setPointerCapture(ev.pointerId);
    puppet.pointer = ev.pointerId;
    aim(ev);
    puppet.inPlane = true;
    ev.preventDefault();
  });
  canvas.addEventListener("pointermove", (ev) => {
    if (ev.pointerId !== puppet.pointer) return;
    // the browser may coalesce moves into one event per frame: take the latest of them, its
    // position with its own time stamp
    const all = ev.getCoalescedEvents ? ev.getCoalescedEvents() : [];
    aim(all.length ? all[all.length - 1] : ev);
  });
  const release = (ev) => {
    if (ev.pointerId !== puppet.pointer) return;
    puppet.pointer = null; puppet.inPlane = false; puppet.stamp = ev.timeStamp;
  };
  canvas.addEventListener("pointerup", release);
  canvas.addEventListener("pointercancel", release);
  document.addEventListener("keydown", (ev) => {
    if (!puppet.active || ev.target.tagName === "INPUT") return;
    if (ev.key === " ") {
      puppet.inPlane = !puppet.inPlane; puppet.stamp = ev.timeStamp; ev.preventDefault(); return;
    }
    if (["ArrowLeft", "ArrowRight", "ArrowUp", "ArrowDown", "q", "e"].includes(ev.key)) {
      puppet.keys.add(ev.key); ev.preventDefault();
    }
  });
  document.addEventListener("keyup", (ev) => puppet.keys.delete(ev.key));
  setInterval(postPose, POSE_PERIOD_MS);
}

// at a steady rate: move the hand and turn the blade for the keys held, then post the pose
// made since the last post, stamped with when it was made (one request at a time, so that they
// arrive in order); out of P, a null pose now and then
async function postPose() {
  if (!puppet.active) return;
  const dt = POSE_PERIOD_MS / 1000, k = puppet.keys, step = KEY_SPEED_M_S * dt;
  if (k.size) puppet.stamp = performance.now();
  if (k.has("ArrowLeft")) puppet.grip[0] -= step;
  if (k.has("ArrowRight")) puppet.grip[0] += step;
  if (k.has("ArrowUp")) puppet.grip[1] += step;
  if (k.has("ArrowDown")) puppet.grip[1] -= step;
  if (k.has("q")) puppet.angle += KEY_TURN_RAD_S * dt;
  if (k.has("e")) puppet.angle -= KEY_TURN_RAD_S * dt;
  puppet.ticks += 1;
  if (puppet.busy) return;
  const out = !puppet.inPlane;
  if (puppet.stamp <= puppet.sentStamp) {  // nothing new
    if (!out || puppet.ticks % HEARTBEAT_TICKS) return;
    puppet.stamp = performance.now();
  }
  const stamp = Math.max(puppet.stamp, puppet.sentStamp + 0.001);
  puppet.busy = true;
  puppet.sentStamp = stamp;  // sent or refused, this pose is done with
  try {
    const st = await request("PUT", "scene/puppet", { blade_m: out ? null : puppetBlade(), t_s: stamp / 1000 });
    // out of P the instruction stays (the first null pose comes 20 ms after the start: it used
    // to replace "you are the opponent" before a person, or a test, could read it)
    puppetStatus(st.parried ? "parried! let go, and attack again"
      : out ? "you are the opponent: drag the blade (it is out of the plane)" : "attacking");
  } catch (err) { puppetStatus(err.message); }
  puppet.busy = false;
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
  document.getElementById("fence").addEventListener("click", startPuppet);
  bindPuppet();
  connectTelemetry();
  pollScene();
  requestAnimationFrame(draw);
}

main().catch((err) => status(`cannot reach the Avatar: ${err.message}`));
