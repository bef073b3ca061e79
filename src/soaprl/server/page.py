"""The participant's page and the admin dashboard: plain HTML and JavaScript, no build step.

The page draws the cart-pole on a canvas from the state in each frame message (other tasks
from the JPEG each frame carries), sends every keydown/keyup with the id of the frame on
screen, and clears the screen when the socket drops (then reconnects).
"""
# ruff: noqa: E501 (the page's HTML and JavaScript keep their own line lengths)

from __future__ import annotations

_STYLE = """
body { font-family: system-ui, sans-serif; background: #1e2026; color: #ebebeb; margin: 0; }
main { max-width: 760px; margin: 24px auto; padding: 0 16px; }
button { font-size: 16px; padding: 8px 16px; margin: 4px; border-radius: 6px; border: 0;
         background: #ffc400; color: #1e2026; cursor: pointer; }
canvas { background: #f4f4f4; display: block; margin: 8px 0; }
#bar { font-family: monospace; font-size: 14px; min-height: 40px; }
#overlay { margin: 8px 0; min-height: 48px; }
#status { color: #ff8c69; min-height: 20px; }
table { border-collapse: collapse; } td, th { padding: 4px 10px; border-bottom: 1px solid #444; }
textarea { width: 100%; } .q { margin: 14px 0; } .arrow-on { color: #ffc400; }
"""

PARTICIPANT_HTML = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>soaprl study</title>
<style>""" + _STYLE + """</style></head>
<body><main>
<h1 id="title">soaprl study</h1>
<div id="status"></div>
<section id="content"></section>
<section id="teach" hidden>
  <div id="bar"></div>
  <canvas id="screen" width="600" height="400"></canvas>
  <div id="overlay"></div>
</section>
</main>
<script>
"use strict";
const token = location.pathname.split("/").pop();
const $ = (id) => document.getElementById(id);
let ws = null, task = null, frameId = -1, episode = -1, phase = "idle", done = false;
let corrections = 0, lastReward = null, paused = false;
const held = new Set();

function status(text) { $("status").textContent = text || ""; }
function esc(t) { const d = document.createElement("div"); d.textContent = t; return d.innerHTML; }
function paras(t) { return (t || "").split(/\\n\\s*\\n/).map((p) => "<p>" + esc(p) + "</p>").join(""); }

async function api(path, body) {
  const opts = body === undefined ? {} : {method: "POST", body: JSON.stringify(body),
                                          headers: {"content-type": "application/json"}};
  const r = await fetch("/api/p/" + token + path, opts);
  const data = await r.json();
  if (!r.ok) throw new Error(data.error || r.statusText);
  return data;
}

async function load() {
  let info;
  try { info = await api(""); } catch (e) { status(e.message); return; }
  $("title").textContent = info.title;
  const c = $("content");
  $("teach").hidden = true;
  if (info.phase === "consent") {
    c.innerHTML = "<h2>Consent</h2>" + paras(info.consent) +
      '<button id="agree">I agree</button>';
    $("agree").onclick = async () => { await api("/consent", {agree: true}); load(); };
  } else if (info.phase === "teach") {
    c.innerHTML = "<h2>Instructions</h2>" + paras(info.instructions) +
      "<p>Tasks: " + esc(info.tasks.join(", ")) + "</p>" +
      '<button id="begin">Start teaching</button>';
    $("begin").onclick = () => { c.innerHTML = ""; connect(); };
  } else if (info.phase === "questionnaire") {
    let html = "<h2>Questionnaire</h2>";
    for (const q of info.questions) {
      html += '<div class="q"><label for="q_' + q.id + '">' + esc(q.text) + "</label><br>";
      html += q.kind === "scale"
        ? '<input type="range" min="1" max="21" value="11" id="q_' + q.id + '"> <span id="v_' + q.id + '">11</span>'
        : '<textarea rows="3" id="q_' + q.id + '"></textarea>';
      html += "</div>";
    }
    html += '<button id="submit">Submit</button>';
    c.innerHTML = html;
    for (const q of info.questions) if (q.kind === "scale")
      $("q_" + q.id).oninput = (e) => { $("v_" + q.id).textContent = e.target.value; };
    $("submit").onclick = async () => {
      const answers = {};
      for (const q of info.questions) {
        const v = $("q_" + q.id).value;
        answers[q.id] = q.kind === "scale" ? parseInt(v, 10) : v;
      }
      try { await api("/questionnaire", answers); load(); } catch (e) { status(e.message); }
    };
  } else if (info.phase === "done") {
    c.innerHTML = "<h2>Thank you!</h2><p>Your completion code:</p><h2 id='code'>" +
      esc(info.completion_code) + "</h2>";
  }
}

function clearScreen(text) {
  const ctx = $("screen").getContext("2d");
  ctx.fillStyle = "#1e2026"; ctx.fillRect(0, 0, 600, 400);
  $("overlay").textContent = text || "";
}

function connect() {
  $("teach").hidden = false;
  clearScreen("Connecting...");
  const proto = location.protocol === "https:" ? "wss://" : "ws://";
  ws = new WebSocket(proto + location.host + "/ws/" + token);
  ws.onmessage = (ev) => handle(JSON.parse(ev.data));
  ws.onclose = () => {
    ws = null; held.clear();
    if (done) return;
    phase = "idle";
    clearScreen("Connection lost: reconnecting (finished episodes are kept)...");
    setTimeout(connect, 1000);
  };
}

function send(msg) { if (ws && ws.readyState === 1) ws.send(JSON.stringify(msg)); }

function buttons(list) {
  $("overlay").innerHTML = list.map(([id, label]) => '<button id="' + id + '">' + esc(label) + "</button>").join("");
  for (const [id, , fn] of list) $(id).onclick = fn;
}

function handle(m) {
  if (m.type === "error") { status(m.message); return; }
  status("");
  if (m.type === "task") {
    task = m; corrections = 0;
    $("screen").width = 600; $("screen").height = 400;
  } else if (m.type === "ready") {
    episode = m.episode; phase = "ready"; held.clear(); lastReward = null;
    clearScreen();
    buttons([["start-episode", "Start episode " + m.episode + " (Enter)", () => start()]]);
  } else if (m.type === "frame") {
    frameId = m.id; episode = m.episode; phase = "step";
    if (m.reward !== undefined) lastReward = m.reward;
    draw(m);
  } else if (m.type === "paused") {
    paused = m.paused;
    $("overlay").textContent = paused ? "Paused: Space resumes." : "";
  } else if (m.type === "prompt" && m.kind === "preference") {
    phase = "preference";
    $("overlay").innerHTML = "<p>Episode " + m.episode + ": " + esc(m.outcome) + " (previous: " +
      esc(m.previous) + "). Better or worse than the previous one?</p>";
    $("overlay").insertAdjacentHTML("beforeend", '<span id="choices"></span>');
    answerButtons([["better", "Better (B)", "better"], ["worse", "Worse (W)", "worse"],
                   ["cant_tell", "Can't tell (N)", "cant_tell"]], "preference");
  } else if (m.type === "prompt" && m.kind === "green_light") {
    phase = "green_light";
    $("overlay").innerHTML = "<p>Episode " + m.episode + ": " + esc(m.outcome) + ".</p>";
    answerButtons([["continue", "Teach another episode (Enter)", "continue"],
                   ["finish", "Finish: the policy is good enough (F)", "finish"]], "green_light");
  } else if (m.type === "committed") {
    $("overlay").textContent = "Episode " + m.episode + " saved.";
  } else if (m.type === "done") {
    done = true; ws.close(); load();
  }
}

function answerButtons(list, kind) {
  const html = list.map(([id, label]) => '<button id="' + id + '">' + esc(label) + "</button>").join("");
  $("overlay").insertAdjacentHTML("beforeend", html);
  for (const [id, , value] of list) $(id).onclick = () => answer(kind, value);
}

function answer(kind, value) {
  if (phase !== kind) return;
  phase = "wait"; $("overlay").textContent = "";
  send({type: kind, value: value});
}

function start() { if (phase === "ready") { phase = "wait"; $("overlay").textContent = ""; send({type: "start"}); } }

function draw(m) {
  const ctx = $("screen").getContext("2d");
  if (task.render === "canvas") {
    const p = task.params, s = m.state, W = 600, H = 400;
    const scale = W / (2 * p.x_threshold), trackY = H * 0.7;
    ctx.fillStyle = "#f4f4f4"; ctx.fillRect(0, 0, W, H);
    ctx.fillStyle = "#555"; ctx.fillRect(0, trackY, W, 2);
    const cx = s[0] * scale + W / 2;
    ctx.fillStyle = "#333"; ctx.fillRect(cx - 25, trackY - 30, 50, 30);
    const len = scale * 2 * p.half_length;
    ctx.strokeStyle = "#ca6a24"; ctx.lineWidth = 9; ctx.beginPath();
    ctx.moveTo(cx, trackY - 30);
    ctx.lineTo(cx + len * Math.sin(s[2]), trackY - 30 - len * Math.cos(s[2])); ctx.stroke();
    drawArrows(ctx, W, H);
  } else {
    const img = new Image();
    img.onload = () => { $("screen").width = img.width; $("screen").height = img.height; ctx.drawImage(img, 0, 0); };
    img.src = m.image;
  }
  const r = lastReward === null || !task.show_reward ? "" : "   SOAP reward w·φ(s) " + lastReward.toFixed(3);
  $("bar").textContent = "task " + task.task + "   episode " + m.episode + " of at most " + task.budget +
    "   step " + m.id + "   ←/→ push the cart, Space pauses" + r;
}

function drawArrows(ctx, W, H) {
  for (const [dir, [dim, sign]] of Object.entries(task.directions)) {
    if (dir !== "left" && dir !== "right") continue;
    ctx.fillStyle = held.has(dir) ? "#ffc400" : "#bbb";
    const x = dir === "left" ? 10 : W - 10, d = dir === "left" ? 1 : -1;
    ctx.beginPath(); ctx.moveTo(x, H / 2); ctx.lineTo(x + d * 18, H / 2 - 16);
    ctx.lineTo(x + d * 18, H / 2 + 16); ctx.fill();
  }
}

const DOM_KEYS = {ArrowLeft: "left", ArrowRight: "right", ArrowUp: "up", ArrowDown: "down",
                  " ": "space", Enter: "return", Escape: "escape"};
function keyName(e) { return DOM_KEYS[e.key] || (e.key.length === 1 ? e.key.toLowerCase() : null); }

function onKey(e, kind) {
  const name = keyName(e);
  if (!name || !task) return;
  const action = task.keys[name];
  if (action) e.preventDefault();
  if (e.repeat) return;
  if (phase === "step") {
    if (kind === "down") held.add(action); else held.delete(action);
    send({type: "key", kind: kind, key: name, frame: frameId, episode: episode});
  } else if (kind === "down") {
    if (phase === "ready" && action === "continue") start();
    else if (phase === "preference" && (action === "better" || action === "worse" || action === "cant_tell")) answer("preference", action);
    else if (phase === "green_light" && (action === "continue" || action === "finish")) answer("green_light", action);
  }
}
document.addEventListener("keydown", (e) => onKey(e, "down"));
document.addEventListener("keyup", (e) => onKey(e, "up"));
load();
</script></body></html>
"""

ADMIN_HTML = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>soaprl study dashboard</title>
<style>""" + _STYLE + """</style></head>
<body><main>
<h1 id="title">Study dashboard</h1>
<p><a id="csv" style="color:#ffc400">questionnaire answers (CSV)</a> &nbsp;
   <a id="zip" style="color:#ffc400">sessions (zip)</a></p>
<table id="table"><thead><tr><th>#</th><th>participant</th><th>condition</th><th>consent</th>
<th>task</th><th>episodes</th><th>corrections</th><th>green light</th><th>SOAP reward (last episode)</th>
<th>online</th></tr></thead><tbody></tbody></table>
<script>
"use strict";
const token = new URLSearchParams(location.search).get("token") || "";
document.getElementById("csv").href = "/admin/download/answers.csv?token=" + encodeURIComponent(token);
document.getElementById("zip").href = "/admin/download/sessions.zip?token=" + encodeURIComponent(token);
function esc(t) { const d = document.createElement("div"); d.textContent = String(t); return d.innerHTML; }
async function refresh() {
  const r = await fetch("/admin/api/progress", {headers: {authorization: "Bearer " + token}});
  const data = await r.json();
  document.getElementById("title").textContent = data.title + ": dashboard";
  const rows = [];
  for (const p of data.participants) {
    for (const t of p.tasks) {
      const g = p.progress[t] || {};
      rows.push("<tr><td>" + p.position + "</td><td>" + esc(p.participant) + "</td><td>" + esc(p.condition) +
        "</td><td>" + (p.consented ? "yes" : "no") + "</td><td>" + esc(t) + "</td><td>" + (g.episodes || 0) +
        "</td><td>" + (g.corrections || 0) + "</td><td>" + (g.green_light ? "yes" : "") + "</td><td>" +
        (g.reward === undefined || g.reward === null ? "" : g.reward.toFixed(2)) + "</td><td>" +
        (p.connected ? "live" : "") + "</td></tr>");
    }
  }
  document.querySelector("#table tbody").innerHTML = rows.join("");
}
refresh(); setInterval(refresh, 2000);
</script></main></body></html>
"""
