"""``GET /``: a web page that shows the virtual scene and the telemetry live."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import HTMLResponse

router = APIRouter(tags=["page"])

PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>Fencing Avatar</title>
<style>
 body { font-family: system-ui, sans-serif; margin: 1.5em; color: #222; }
 main { display: flex; gap: 2em; flex-wrap: wrap; }
 table { border-collapse: collapse; } td, th { padding: 0.2em 0.8em; text-align: right; }
 th { text-align: left; } #events { font-family: monospace; white-space: pre; }
</style></head>
<body>
<h1>Fencing Avatar</h1>
<p><a href="/docs">API docs</a> · <span id="status">connecting…</span></p>
<main>
 <img id="scene" width="640" height="480" alt="the virtual scene, seen from the side">
 <div>
  <table><thead><tr><th>joint</th><th>position (rad)</th><th>velocity (rad/s)</th></tr>
  </thead><tbody id="joints"></tbody></table>
  <p>hand <span id="hand"></span> m · tip <span id="tip"></span> m</p>
  <p>control clock <span id="t"></span> s · scene clock <span id="scene_t"></span> s</p>
  <h2>Contact events</h2><div id="events"></div>
 </div>
</main>
<script>
const fmt = (v) => v.toFixed(3);
const pair = (p) => "(" + fmt(p[0]) + ", " + fmt(p[1]) + ")";
const scene = document.getElementById("scene");
function refresh() {
  const next = new Image();
  next.onload = () => { scene.src = next.src; setTimeout(refresh, 100); };
  next.onerror = () => setTimeout(refresh, 1000);
  next.src = "/v1/render.png?t=" + Date.now();
}
refresh();
const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host
                         + "/v1/ws/telemetry?rate_hz=20");
ws.onopen = () => { document.getElementById("status").textContent = "live"; };
ws.onclose = () => { document.getElementById("status").textContent = "disconnected"; };
ws.onmessage = (m) => {
  const f = JSON.parse(m.data);
  document.getElementById("joints").innerHTML = f.joints.map((j) =>
    "<tr><th>" + j.name + "</th><td>" + fmt(j.position_rad) + "</td><td>"
    + fmt(j.velocity_rad_s) + "</td></tr>").join("");
  document.getElementById("hand").textContent = pair(f.hand_m);
  document.getElementById("tip").textContent = pair(f.tip_m);
  document.getElementById("t").textContent = f.t_s.toFixed(2);
  document.getElementById("scene_t").textContent =
    f.scene_t_s === null ? "–" : f.scene_t_s.toFixed(2);
  const log = document.getElementById("events");
  for (const e of f.events) {
    log.textContent = e.t_s.toFixed(3) + " s  " + e.kind + "  " + e.link + " on " + e.object
      + (e.lethality === null ? "" : "  lethality " + e.lethality.toFixed(2)) + "\\n"
      + log.textContent;
  }
};
</script>
</body></html>
"""


@router.get("/", response_class=HTMLResponse, include_in_schema=False)
async def page() -> HTMLResponse:
    return HTMLResponse(PAGE)
