// The admin dashboard: the progress API as a table (the admin token is in an HttpOnly
// cookie; every text goes on the page with textContent).
"use strict";
(() => {
  const $ = (id) => document.getElementById(id);

  function cell(text, className) {
    const td = document.createElement("td");
    td.textContent = text === undefined || text === null ? "" : String(text);
    if (className) td.className = className;
    return td;
  }

  // Episodes below pace, as 1-based numbers: `below_pace` is a list of flags per episode
  // (or of 0-based episode indices, or a count).
  function belowPace(g) {
    const b = g.below_pace;
    if (Array.isArray(b)) {
      if (b.every((x) => typeof x === "boolean")) return b.flatMap((x, i) => (x ? [i + 1] : []));
      return b.filter((x) => Number.isInteger(x)).map((x) => x + 1);
    }
    return typeof b === "number" && b > 0 ? b : [];
  }

  function consent(p) {
    if (p.declined) return "declined";
    return p.consented ? "yes" : "no";
  }

  function stage(p) {
    if (p.finished) return "finished";
    if (p.questionnaire_shown) return "questionnaire";
    return "";
  }

  async function refresh() {
    let data;
    try {
      const r = await fetch("/admin/api/progress", {cache: "no-store", credentials: "same-origin"});
      if (!r.ok) { $("status").textContent = "The server refused (" + r.status + "): open the admin link again."; return; }
      data = await r.json();
    } catch (e) {
      $("status").textContent = "The server cannot be reached.";
      return;
    }
    $("status").textContent = "";
    $("title").textContent = data.title + ": dashboard";
    document.title = data.title + ": dashboard";
    const n = data.participants.length;
    const fin = data.participants.filter((p) => p.finished).length;
    $("summary").textContent = n + " participants, " + fin + " finished";
    const rows = [];
    for (const p of data.participants) {
      for (const t of p.tasks) {
        const g = p.progress[t] || {};
        const slow = belowPace(g);
        const tr = document.createElement("tr");
        const who = cell(p.participant, "id");
        if (p.panel_id) who.append(Object.assign(document.createElement("span"),
                                                 {className: "panel", textContent: p.panel_id}));
        tr.append(cell(p.position + 1), who, cell(p.condition), cell(consent(p)), cell(t), cell(g.episodes || 0),
                  cell(g.corrections || 0), cell(g.green_light ? "yes" : ""),
                  cell(typeof g.reward === "number" ? g.reward.toFixed(2) : ""),
                  cell(Array.isArray(slow) ? (slow.length ? "episodes " + slow.join(", ") : "")
                                           : slow + " episodes", "flag"),
                  cell(stage(p)), cell(p.connected ? "live" : ""));
        rows.push(tr);
      }
    }
    document.querySelector("#table tbody").replaceChildren(...rows);
  }

  refresh();
  setInterval(refresh, 2000);
})();
