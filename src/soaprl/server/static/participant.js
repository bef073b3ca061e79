// The participant's page: consent, instructions, live teaching over the socket, questionnaire.
//
// Every text that comes from the study file arrives as JSON and is put on the page with
// textContent (never as HTML), so a study file cannot run script here; the page's
// Content-Security-Policy allows no inline script either. Keys are handled by phase: only
// while the teaching stage is on screen, never in a text field, a slider or a focused button
// (those always get their keys), and the task is forgotten when teaching is done.
"use strict";
(() => {
  const token = decodeURIComponent(location.pathname.split("/").pop() || "");
  const $ = (id) => document.getElementById(id);
  const STAGES = ["loading", "consent", "declined", "instructions", "teach", "takeover",
                  "questionnaire", "done"];
  // What the keys mean (the study's [keys] table decides which keys; the server says).
  const DESCRIBE = {
    pause: "Pause or resume the episode",
    continue: "Start the next episode / teach another one",
    better: "After an episode: it was better than the one before",
    worse: "After an episode: it was worse than the one before",
    cant_tell: "After an episode: you can't tell which was better",
    finish: "Finish: the robot is good enough now",
  };
  const DOM_KEYS = {ArrowLeft: "left", ArrowRight: "right", ArrowUp: "up", ArrowDown: "down",
                    " ": "space", Enter: "return", Escape: "escape"};
  const LABELS = {left: "←", right: "→", up: "↑", down: "↓", space: "Space", return: "Enter",
                  escape: "Esc"};

  let info = null;           // /api/p/TOKEN: where the participant is, the study's texts
  let ws = null;             // the live socket (null when there is none)
  let task = null;           // the `task` message of the task being taught, or null
  let phase = "idle";        // idle, connecting, ready, wait, step, preference, green_light
  let frameId = -1, episode = -1, corrections = 0, lastReward = null, lastFrame = null;
  let finished = false, takenOver = false, fatal = false, retries = 0, retryTimer = null;
  const held = new Map();    // action -> key name, the direction keys held now
  const early = new Map();   // direction keys pressed after `start`, before the first frame

  // --- stages ------------------------------------------------------------------------------

  function show(stage, focusHeading) {
    for (const s of STAGES) $("stage-" + s).hidden = s !== stage;
    if (focusHeading) {
      const h = $("stage-" + stage).querySelector("h2[tabindex]");
      if (h) h.focus();
    }
  }

  function status(text) { $("status").textContent = text || ""; }

  function paragraphs(el, text) {
    el.replaceChildren();
    for (const part of String(text || "").split(/\n\s*\n/)) {
      if (!part.trim()) continue;
      const p = document.createElement("p");
      p.textContent = part;
      el.append(p);
    }
  }

  function element(tag, props, children) {
    const el = document.createElement(tag);
    for (const [k, v] of Object.entries(props || {})) {
      if (k === "text") el.textContent = v;
      else if (k.startsWith("aria-") || k.startsWith("data-") || k === "for") el.setAttribute(k, v);
      else el[k] = v;
    }
    for (const c of children || []) el.append(c);
    return el;
  }

  async function api(path, body) {
    const opts = body === undefined ? {cache: "no-store"}
      : {method: "POST", cache: "no-store", body: JSON.stringify(body),
         headers: {"content-type": "application/json"}};
    let r;
    try {
      r = await fetch("/api/p/" + encodeURIComponent(token) + path, opts);
    } catch (e) {
      throw new Error("The study server cannot be reached; check your connection and reload the page.");
    }
    let data = {};
    try { data = await r.json(); } catch (e) { /* not JSON: the status says enough */ }
    if (!r.ok) throw new Error(data.error || "The server answered " + r.status + ".");
    return data;
  }

  async function load() {
    try {
      info = await api("");
    } catch (e) {
      show("loading");
      $("stage-loading").replaceChildren();
      status(e.message);
      return;
    }
    status("");
    document.title = info.title;
    $("title").textContent = info.title;
    if (info.phase === "consent") {
      paragraphs($("consent-text"), info.consent || "Your key presses and answers are recorded for research.");
      show("consent", false);
    } else if (info.phase === "declined") {
      show("declined", true);
    } else if (info.phase === "teach") {
      paragraphs($("instructions-text"), info.instructions);
      const names = info.tasks || [];
      $("task-list").textContent = names.length > 1
        ? "You will teach " + names.length + " tasks, one after the other: " + names.join(", ") + "."
        : "";
      legend();
      show("instructions", true);
    } else if (info.phase === "questionnaire") {
      questionnaire(info.questions || []);
      show("questionnaire", true);
    } else if (info.phase === "done") {
      done();
      show("done", true);
    }
  }

  // --- consent and instructions ------------------------------------------------------------

  function keysOf(labels) {
    const span = document.createElement("span");
    (labels || []).forEach((label, i) => {
      if (i) span.append(" or ");
      const arrow = {Left: "← Left", Right: "→ Right", Up: "↑ Up", Down: "↓ Down"}[label];
      span.append(element("kbd", {text: arrow || label}));
    });
    return span;
  }

  function legend() {
    const keys = info.keys || {};
    const body = $("legend").tBodies[0];
    body.replaceChildren();
    const row = (what, labels) => body.append(element("tr", {}, [
      element("td", {}, [labels]), element("td", {text: what})]));
    const dirs = document.createElement("span");
    for (const d of ["left", "right"]) {
      if (dirs.childNodes.length) dirs.append(" / ");
      dirs.append(keysOf(keys[d]));
    }
    row("Hold while the episode runs: the way the robot should push (left / right). Release when it does the right thing.", dirs);
    for (const action of Object.keys(DESCRIBE)) if (keys[action]) row(DESCRIBE[action], keysOf(keys[action]));
  }

  $("agree").addEventListener("click", async () => {
    try { await api("/consent", {consent: true}); load(); } catch (e) { status(e.message); }
  });
  $("decline").addEventListener("click", async () => {
    try { await api("/consent", {consent: false}); load(); } catch (e) { status(e.message); }
  });
  $("begin").addEventListener("click", () => connect());
  $("take-back").addEventListener("click", () => connect());

  // --- live teaching -----------------------------------------------------------------------

  function connect() {
    if (retryTimer !== null) { clearTimeout(retryTimer); retryTimer = null; }
    takenOver = false; fatal = false; status("");
    const wasTeaching = !$("stage-teach").hidden;
    show("teach", !wasTeaching);
    phase = "connecting";
    overlay([text("Connecting…")]);
    drawIdle();
    const proto = location.protocol === "https:" ? "wss://" : "ws://";
    const sock = new WebSocket(proto + location.host + "/ws/" + encodeURIComponent(token));
    ws = sock;
    sock.onopen = () => { retries = 0; };
    sock.onmessage = (ev) => {
      if (ws !== sock) return;
      let m;
      try { m = JSON.parse(ev.data); } catch (e) { return; }
      handle(m);
    };
    sock.onclose = (ev) => {
      if (ws !== sock) return;
      ws = null;
      held.clear();
      if (finished) return;
      if (ev.code === 4001 || takenOver) { takeover(); return; }
      phase = "idle";
      if (fatal) return;
      overlay([text("Connection lost: reconnecting… (finished episodes are kept)")]);
      const delay = Math.min(1000 * 2 ** retries, 10000);
      retries += 1;
      retryTimer = setTimeout(connect, delay);
    };
  }

  function takeover(message) {
    takenOver = true;
    phase = "idle";
    held.clear();
    if (message) $("takeover-h").textContent = message;
    show("takeover", true);
  }

  function send(msg) { if (ws && ws.readyState === 1) ws.send(JSON.stringify(msg)); }

  function text(t) { return element("p", {text: t}); }

  function overlay(children) { $("overlay").replaceChildren(...children); }

  function button(id, label, fn, secondary) {
    const b = element("button", {id: id, type: "button", text: label, className: secondary ? "secondary" : ""});
    b.addEventListener("click", fn);
    return b;
  }

  // The first key bound to an action, as the page shows it ("Enter", "B").
  function keyLabel(action) {
    for (const [name, act] of Object.entries(task ? task.keys : {})) {
      if (act === action) return LABELS[name] || (name.length === 1 ? name.toUpperCase() : name);
    }
    return null;
  }

  function withKey(label, action) {
    const k = keyLabel(action);
    return k ? label + " (" + k + ")" : label;
  }

  function number(m) { return Number.isInteger(m.number) ? m.number : m.episode + 1; }

  function outcome(m) { return m.outcome_text || m.outcome || ""; }

  function updateBar() {
    if (!task) return;
    const name = task.title || task.task;
    $("task-name").textContent = task.tasks > 1
      ? name + " (task " + (task.position + 1) + " of " + task.tasks + ")" : name;
    $("episode-count").textContent = episode >= 0
      ? "Episode " + (episode + 1) + " of up to " + task.budget : "";
    $("correction-count").textContent = "Corrections this episode: " + corrections;
    // Plain words for a participant who has never heard of a reward function.
    $("reward").textContent = task.show_reward && lastReward !== null
      ? "The robot's score for this moment: " + lastReward.toFixed(2) + " (higher is better)" : "";
  }

  function taskLegend() {
    if (!task) return;
    const parts = [];
    for (const dir of Object.keys(task.directions || {})) {
      const k = keyLabel(dir);
      if (k) parts.push(k + " " + dir);
    }
    const pause = keyLabel("pause");
    $("task-legend").textContent = "Hold " + parts.join(", ") + " to correct the robot" +
      (pause ? "; " + pause + " pauses." : ".");
  }

  function endOfSteps() {
    // The episode's steps are over: no key is held any more (nothing stays lit).
    held.clear();
    early.clear();
    if (lastFrame) draw(lastFrame);
  }

  function handle(m) {
    switch (m.type) {
      case "error":
        status(m.message);
        if (m.fatal) {
          fatal = true;
          overlay([text("The study cannot continue in this page: " + m.message)]);
        }
        return;
      case "task":
        task = m; lastFrame = null; lastReward = null; corrections = 0;
        episode = Number.isInteger(m.episodes_done) ? m.episodes_done : -1;
        updateBar(); taskLegend(); drawIdle();
        return;
      case "ready":
        status("");
        episode = m.episode; phase = "ready"; corrections = 0; lastReward = null;
        held.clear();
        updateBar(); drawIdle();
        overlay([text("Episode " + number(m) + " of up to " + task.budget + " is ready."),
                 button("start-episode", withKey("Start episode " + number(m), "continue"), start)]);
        return;
      case "frame":
        frameId = m.id; episode = m.episode;
        if (phase !== "step") {
          phase = "step"; overlay([]);
          // A key pressed between start and the first frame corrects from this frame on.
          for (const [action, name] of early) {
            held.set(action, name);
            send({type: "key", kind: "down", key: name, frame: frameId, episode: episode});
          }
          early.clear();
        }
        if (typeof m.corrections === "number") corrections = m.corrections;
        else if ([...held.keys()].some((a) => a in task.directions)) corrections += 1;
        if (typeof m.reward === "number") lastReward = m.reward;
        lastFrame = m;
        draw(m); updateBar();
        return;
      case "paused":
        overlay(m.paused ? [text("Paused. Press " + (keyLabel("pause") || "the pause key") + " to go on.")] : []);
        return;
      case "committed":
        endOfSteps();
        if (typeof m.corrections === "number") corrections = m.corrections;
        updateBar();
        if (phase === "step" || phase === "wait") {
          phase = "wait";
          overlay([text("Episode " + number(m) + " is saved." + (outcome(m) ? " " + outcome(m) : ""))]);
        }
        return;
      case "prompt":
        endOfSteps();
        episode = m.episode;
        if (typeof m.corrections === "number") corrections = m.corrections;
        updateBar();
        prompt(m);
        return;
      case "pace":
        $("pace-notice").hidden = !m.lagging;
        return;
      case "taken_over":
        takeover(m.message);
        return;
      case "done":
        finished = true; phase = "idle"; task = null; held.clear();
        if (ws) ws.close();
        load();
        return;
      default:
        return;  // key_ack, answer_saved: nothing to show
    }
  }

  function prompt(m) {
    const n = number(m);
    const said = outcome(m);
    if (m.kind === "preference") {
      phase = "preference";
      const prev = m.previous_text || m.previous;
      overlay([text("Episode " + n + " is over." + (said ? " " + said : "")),
               ...(prev ? [text("Episode " + (n - 1) + ": " + prev)] : []),
               text("Was episode " + n + " better or worse than episode " + (n - 1) + "?"),
               button("better", withKey("Better", "better"), () => answer("preference", "better")),
               button("worse", withKey("Worse", "worse"), () => answer("preference", "worse")),
               button("cant_tell", withKey("Can't tell", "cant_tell"), () => answer("preference", "cant_tell"), true)]);
    } else if (m.kind === "green_light") {
      phase = "green_light";
      overlay([text("Episode " + n + " is over." + (said ? " " + said : "")),
               text("Teach the robot another episode, or finish if it is good enough now."),
               button("continue", withKey("Teach another episode", "continue"), () => answer("green_light", "continue")),
               button("finish", withKey("Finish: the robot is good enough", "finish"), () => answer("green_light", "finish"), true)]);
    }
  }

  function answer(kind, value) {
    if (phase !== kind) return;
    phase = "wait";
    overlay([text("Saved.")]);
    send({type: kind, value: value});
  }

  function start() {
    if (phase !== "ready") return;
    phase = "wait";
    overlay([]);
    send({type: "start"});
  }

  // --- drawing -----------------------------------------------------------------------------

  function drawIdle() {
    const canvas = $("screen"), ctx = canvas.getContext("2d");
    if (lastFrame) { draw(lastFrame); return; }
    if (task && task.render === "canvas") {
      draw({state: [0, 0, 0, 0]});  // the task as it starts: the cart centred, the pole up
      return;
    }
    canvas.width = 600; canvas.height = 400;
    ctx.fillStyle = "#2a2d35"; ctx.fillRect(0, 0, 600, 400);
    ctx.fillStyle = "#b9bcc4"; ctx.font = "20px system-ui, sans-serif"; ctx.textAlign = "center";
    ctx.fillText(task ? "The picture appears when the episode starts." : "", 300, 200);
  }

  function draw(m) {
    const canvas = $("screen"), ctx = canvas.getContext("2d");
    if (task && task.render === "canvas") {
      const p = task.params || {}, s = m.state, W = 600, H = 400;
      if (canvas.width !== W) { canvas.width = W; canvas.height = H; }
      const scale = W / (2 * (p.x_threshold || 2.4)), trackY = H * 0.7;
      ctx.fillStyle = "#f4f4f4"; ctx.fillRect(0, 0, W, H);
      ctx.fillStyle = "#555"; ctx.fillRect(0, trackY, W, 2);
      const cx = s[0] * scale + W / 2;
      ctx.fillStyle = "#333"; ctx.fillRect(cx - 25, trackY - 30, 50, 30);
      const len = scale * 2 * (p.half_length || 0.5);
      ctx.strokeStyle = "#ca6a24"; ctx.lineWidth = 9; ctx.beginPath();
      ctx.moveTo(cx, trackY - 30);
      ctx.lineTo(cx + len * Math.sin(s[2]), trackY - 30 - len * Math.cos(s[2])); ctx.stroke();
      arrows(ctx, W, H);
    } else if (m.image) {
      const img = new Image();
      img.onload = () => {
        if (canvas.width !== img.width) { canvas.width = img.width; canvas.height = img.height; }
        ctx.drawImage(img, 0, 0);
      };
      img.src = m.image;
    }
  }

  function arrows(ctx, W, H) {
    for (const dir of Object.keys(task.directions || {})) {
      if (dir !== "left" && dir !== "right") continue;
      ctx.fillStyle = held.has(dir) ? "#ffc400" : "#bbb";
      const x = dir === "left" ? 10 : W - 10, d = dir === "left" ? 1 : -1;
      ctx.beginPath(); ctx.moveTo(x, H / 2); ctx.lineTo(x + d * 18, H / 2 - 16);
      ctx.lineTo(x + d * 18, H / 2 + 16); ctx.fill();
    }
  }

  // --- keys --------------------------------------------------------------------------------

  function keyName(e) {
    return DOM_KEYS[e.key] || (e.key && e.key.length === 1 ? e.key.toLowerCase() : null);
  }

  function ownsKeys(target) {
    // Text fields, sliders and the like always get their keys; a focused button gets
    // Enter and Space (a keyboard user chose it).
    if (!target || target === document.body) return false;
    if (target.isContentEditable) return true;
    const tag = target.tagName;
    return tag === "INPUT" || tag === "TEXTAREA" || tag === "SELECT";
  }

  function onKey(e, kind) {
    if (!task || $("stage-teach").hidden || ownsKeys(e.target) || e.ctrlKey || e.metaKey || e.altKey) return;
    const name = keyName(e);
    const action = name ? task.keys[name] : undefined;
    if (!action) return;
    const onButton = e.target && e.target.tagName === "BUTTON" && (name === "return" || name === "space");
    if (phase === "step") {
      const direction = action in (task.directions || {});
      if (!direction && action !== "pause") return;
      e.preventDefault();
      if (e.repeat) return;
      if (direction) {
        if (kind === "down") held.set(action, name); else held.delete(action);
        if (lastFrame) draw(lastFrame);
      } else if (kind === "up") {
        return;  // the pause toggles on the key going down
      }
      send({type: "key", kind: kind, key: name, frame: frameId, episode: episode});
      return;
    }
    if (phase === "wait" && action in (task.directions || {})) {
      e.preventDefault();
      if (kind === "down") early.set(action, name); else early.delete(action);
      return;
    }
    if (kind !== "down" || onButton) return;
    let used = true;
    if (phase === "ready" && action === "continue") start();
    else if (phase === "preference" && (action === "better" || action === "worse" || action === "cant_tell")) answer("preference", action);
    else if (phase === "green_light" && (action === "continue" || action === "finish")) answer("green_light", action);
    else used = false;
    if (used) e.preventDefault();
  }

  document.addEventListener("keydown", (e) => onKey(e, "down"));
  document.addEventListener("keyup", (e) => onKey(e, "up"));
  window.addEventListener("blur", () => {
    // A key released in another window never sends its keyup here: release it now.
    if (phase === "step") {
      for (const [, name] of held) send({type: "key", kind: "up", key: name, frame: frameId, episode: episode});
    }
    held.clear();
    early.clear();
  });

  // --- questionnaire -----------------------------------------------------------------------

  function shortName(q, i) {
    const head = String(q.text).split(":")[0];
    return head && head.length <= 40 && head !== q.text ? head : "question " + (i + 1);
  }

  function questionnaire(questions) {
    const list = $("question-list");
    list.replaceChildren();
    const answered = new Set();
    questions.forEach((q, i) => {
      const id = "q-" + i;
      const box = element("div", {className: "q", id: "qbox-" + i});
      box.append(element("label", {for: id, id: "ql-" + i, text: q.text}));
      if (q.kind === "scale") {
        const low = q.low || "Very low", high = q.high || "Very high";
        const input = element("input", {type: "range", min: 1, max: 21, step: 1, value: 11, id: id,
                                        className: "unset", "aria-describedby": "qv-" + i,
                                        "aria-valuetext": "not answered yet",
                                        "data-question": q.id});
        const value = element("div", {className: "value", id: "qv-" + i,
                                       text: "Not answered yet (1 = " + low + ", 21 = " + high + ")"});
        input.addEventListener("input", () => {
          answered.add(i);
          input.classList.remove("unset");
          box.classList.remove("missing");
          input.removeAttribute("aria-invalid");
          const v = input.value;
          input.setAttribute("aria-valuetext", v + " of 21 (1 = " + low + ", 21 = " + high + ")");
          value.textContent = "Your answer: " + v + " of 21";
        });
        box.append(element("div", {className: "scale"}, [
          element("span", {className: "anchor low", text: low, "aria-hidden": "true"}),
          input,
          element("span", {className: "anchor high", text: high, "aria-hidden": "true"})]), value);
      } else {
        box.append(element("textarea", {id: id, rows: 3, maxLength: 5000, "data-question": q.id}));
      }
      list.append(box);
    });
    const form = $("questions");
    form.onsubmit = async (e) => {
      e.preventDefault();
      const missing = [];
      const answers = {};
      questions.forEach((q, i) => {
        const input = $("q-" + i);
        if (q.kind === "scale") {
          if (!answered.has(i)) {
            missing.push(i);
            $("qbox-" + i).classList.add("missing");
            input.setAttribute("aria-invalid", "true");
          } else {
            answers[q.id] = parseInt(input.value, 10);
          }
        } else {
          answers[q.id] = input.value;
        }
      });
      if (missing.length) {
        $("missing").textContent = "Please answer " + (missing.length === 1 ? "this question" : "these questions") +
          " first: " + missing.map((i) => shortName(questions[i], i)).join(", ") + ".";
        $("q-" + missing[0]).focus();
        return;
      }
      $("missing").textContent = "";
      $("submit").disabled = true;
      try {
        await api("/questionnaire", answers);
        load();
      } catch (err) {
        status(err.message);
      } finally {
        $("submit").disabled = false;
      }
    };
  }

  // --- the end -----------------------------------------------------------------------------

  function done() {
    $("code-block").hidden = !info.completion_code;
    $("code").textContent = info.completion_code || "";
    const url = info.completion_url;
    const ok = typeof url === "string" && /^https?:\/\//i.test(url);
    $("return-block").hidden = !ok;
    if (ok) {
      $("return-link").href = url;
      $("return-note").textContent = "Taking you back in 10 seconds…";
      setTimeout(() => location.assign(url), 10000);
    }
  }

  // For tests and debugging: drop the live connection as a network failure would.
  window.soaprlPage = {drop: () => { if (ws) ws.close(); }, phase: () => phase};

  load();
})();
