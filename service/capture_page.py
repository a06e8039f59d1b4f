"""The operator page of a live capture session (GET /capture): one HTML
file with inline CSS and script, no external assets. It reads the session
id and the API key from the URL fragment (``/capture#session=ID&token=KEY``;
a fragment never reaches the server or its logs), polls
GET /api/v1/sessions/{id} and draws the imager: the coverage grid, the
outline of the next pose to show, the verdict so far and "done"."""
from __future__ import annotations

PAGE = r"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>calsvc capture</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<link rel="icon" href="data:,">
<style>
body{font-family:system-ui,sans-serif;margin:1rem 2rem;background:#f6f6f4;color:#222}
h1{font-size:1.3rem;margin:.2rem 0 .8rem}
#layout{display:flex;gap:2rem;flex-wrap:wrap}
#imager{background:#333;border:1px solid #111;max-width:900px;width:100%;height:auto}
.cell{stroke:#555;stroke-width:.5}
#pose{fill:rgba(255,200,0,.25);stroke:#ffc800;stroke-width:3}
#words{font-size:1.4rem;font-weight:600;margin:.6rem 0}
#done{display:none;background:#1a7f37;color:#fff;padding:.6rem 1rem;font-size:1.4rem;border-radius:4px}
#status{color:#555}
table{border-collapse:collapse;margin-top:.5rem}td,th{padding:.2rem .6rem;border-bottom:1px solid #ccc;text-align:left}
.pass{color:#1a7f37}.fail{color:#b42318}
#error{color:#b42318}
</style></head>
<body>
<h1>Capture session <span id="sid"></span></h1>
<div id="done">Done: the verdict passes. Finish the session.</div>
<div id="error"></div>
<div id="layout">
 <div>
  <div id="words">waiting for the first frame</div>
  <svg id="imager" xmlns="http://www.w3.org/2000/svg" viewBox="0 0 640 480">
   <g id="cells"></g><polygon id="pose" points=""></polygon>
  </svg>
 </div>
 <div>
  <p id="status"></p>
  <p>views <b id="views">0</b> of <b id="frames">0</b> frames; coverage <b id="coverage">-</b>;
     MPE <b id="mpe">-</b> px; uncertainty <b id="unc">-</b> px</p>
  <table><thead><tr><th>gate</th><th>value</th><th>threshold</th><th></th></tr></thead>
   <tbody id="gates"></tbody></table>
  <p id="last"></p>
 </div>
</div>
<script>
"use strict";
const params = new URLSearchParams(location.hash.slice(1));
const sid = params.get("session") || "";
const token = params.get("token");
const NS = "http://www.w3.org/2000/svg";
document.getElementById("sid").textContent = sid;
function fmt(v, d) { return (v === null || v === undefined) ? "-" : Number(v).toFixed(d); }
function draw(s) {
  const st = s.state || {};
  document.getElementById("status").textContent = "status " + s.status;
  document.getElementById("views").textContent = st.views;
  document.getElementById("frames").textContent = st.frames;
  document.getElementById("coverage").textContent = st.coverage === null ? "-" : Math.round(100 * st.coverage) + " %";
  document.getElementById("mpe").textContent = fmt(st.mpe_px, 2);
  document.getElementById("unc").textContent = fmt(st.uncertainty_px, 2);
  document.getElementById("done").style.display = st.done ? "block" : "none";
  const cam = (st.cameras || [])[0] || {};
  const size = cam.imagersize || (st.frame_sizes || [])[0];
  const svg = document.getElementById("imager");
  if (size) svg.setAttribute("viewBox", "0 0 " + size[0] + " " + size[1]);
  const g = document.getElementById("cells");
  while (g.firstChild) g.removeChild(g.firstChild);
  const counts = cam.coverage_counts;
  if (counts && size) {
    const ny = counts.length, nx = counts[0].length, w = size[0] / nx, h = size[1] / ny;
    for (let iy = 0; iy < ny; iy++) for (let ix = 0; ix < nx; ix++) {
      const r = document.createElementNS(NS, "rect");
      r.setAttribute("x", ix * w); r.setAttribute("y", iy * h);
      r.setAttribute("width", w); r.setAttribute("height", h);
      r.setAttribute("class", "cell");
      r.setAttribute("fill", counts[iy][ix] > 0 ? "rgba(60,170,90," + Math.min(0.25 + counts[iy][ix] / 40, 0.9) + ")" : "none");
      g.appendChild(r);
    }
  }
  const pose = st.next_pose;
  const poly = document.getElementById("pose");
  poly.setAttribute("points", pose ? pose.outline_px.map(p => p[0].toFixed(1) + "," + p[1].toFixed(1)).join(" ") : "");
  document.getElementById("words").textContent = st.done ? "done" : (pose ? pose.words : "show the board to the camera");
  const tb = document.getElementById("gates");
  while (tb.firstChild) tb.removeChild(tb.firstChild);
  for (const gate of ((st.verdict || {}).gates || [])) {
    const tr = document.createElement("tr");
    for (const v of [gate.name, fmt(gate.value, 3), fmt(gate.threshold, 3), gate.pass ? "pass" : "fail"]) {
      const td = document.createElement("td"); td.textContent = v; tr.appendChild(td);
    }
    tr.className = gate.pass ? "pass" : "fail";
    tb.appendChild(tr);
  }
  document.body.dataset.version = String(s.version);
}
async function poll() {
  try {
    const r = await fetch("/api/v1/sessions/" + encodeURIComponent(sid),
                          {headers: token ? {"Authorization": "Bearer " + token} : {}, cache: "no-store"});
    const body = await r.json();
    if (!r.ok) { document.getElementById("error").textContent = body.error ? body.error.message : r.status; return; }
    document.getElementById("error").textContent = "";
    draw(body);
    if (body.status !== "open") return;
  } catch (e) { document.getElementById("error").textContent = String(e); }
  setTimeout(poll, 500);
}
if (sid) poll(); else document.getElementById("error").textContent = "open this page as /capture#session=ID&token=KEY";
</script>
</body></html>
"""
