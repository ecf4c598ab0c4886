// The viewer page (harness view): leaderboard, keyframes with filters, one keyframe's animation
// (the agent's 40 frames beside the human's recorded continuation), its decisions (snapshot,
// prompt, raw answer, parsed target), and recorded games replayed. Read-only.
"use strict";

const app = document.getElementById("app");
// every value reaches the markup through html`` and a number through fmt (html.js)
const num = fmt.num;
const L = Scene.DEFAULT_LAYOUT;
let INFO = null, anim = null;

async function api(path) {
  const r = await fetch(path);
  const d = await r.json();
  if (!r.ok) throw new Error(d.error || r.statusText);
  return d;
}

function setView(name) { document.body.dataset.view = name; }
// the run's data set is synthetic: every page of the run says so
function runSynth() { return INFO.run && INFO.run.synthetic ? html` <span class="synthetic" title="synthetic data set">SYNTHETIC data</span>` : ""; }

function parseHash() {
  const p = new URLSearchParams(location.hash.slice(1));
  return Object.fromEntries(p.entries());
}
function go(params) { location.hash = new URLSearchParams(params).toString(); }

async function route() {
  stopAnim();
  const h = parseHash();
  try {
    if (h.view === "games" || (!INFO.run && !h.game)) return await gamesList(h);
    if (h.game) return await gameDetail(h.game);
    if (h.kf) return await keyframeDetail(h.agent, h.kf, h);
    if (h.view === "keyframes" || h.agent || h.model || h.strategy || h.kind || h.violation)
      return await keyframeList(h);
    return await leaderboard();
  } catch (e) {
    setHTML(app, html`<div class="card warn">Error: ${e.message}</div>`);
    setView("error");
  }
}

// ---- leaderboard -------------------------------------------------------------------------
async function leaderboard() {
  const d = await api("/api/leaderboard");
  // a Δ as the report prints it: signed, four decimals, then the significance mark
  const delta = (v, mark) => v === null ? "(baseline)" : `${fmt.diff(v)} ${mark ?? ""}`.trim();
  const rows = d.rows.map(r => html`<tr data-agent="${r.agent}"><td class="num">${r.rank}</td>
    <td class="num">${r.tier}</td><td>${r.agent}</td><td class="num">${r.n_keyframes}</td>
    <td class="num">${num(r.p_c)}</td><td class="num">${delta(r.p_c_diff, r.p_c_mark)}</td>
    <td class="num">${num(r.p_f)}</td><td class="num">${delta(r.p_f_diff, r.p_f_mark)}</td>
    <td class="num">${r.violation_rate === null ? "–" : num(100 * r.violation_rate, 1) + "%"}</td></tr>`);
  setHTML(app, html`<div class="card"><h1>Leaderboard${runSynth()}</h1>
    ${d.disclaimer ? html`<p class="warn">${d.disclaimer}</p>` : ""}
    <p class="muted">Lower p̄C is safer, higher p̄F more assertive; Δ against the human baseline
      (${d.test || "paired"} permutation tests, <span id="resamples">${d.n_resamples}</span> resamples).
      The run's own leaderboard: <span id="board-source">${d.source || ""}</span>.
      Click an agent to see its keyframes.</p>
    ${d.ranking_rule ? html`<p class="muted" id="ranking-rule">${d.ranking_rule}</p>` : ""}
    <table class="data" id="board"><thead><tr><th>rank</th><th>tier</th><th>agent</th><th>keyframes</th><th>p̄C</th>
    <th>Δ p̄C</th><th>p̄F</th><th>Δ p̄F</th><th>violations</th></tr></thead><tbody>${rows}</tbody></table></div>`);
  app.querySelectorAll("#board tbody tr").forEach(tr => tr.onclick = () => go({ agent: tr.dataset.agent }));
  setView("leaderboard");
}

// ---- keyframe list -----------------------------------------------------------------------
const FILTERS = ["agent", "model", "strategy", "kind", "role", "violation"];
async function keyframeList(h) {
  const q = new URLSearchParams();
  for (const f of FILTERS) if (h[f]) q.set(f, h[f]);
  const offset = Math.max(0, Math.floor(Number(h.offset) || 0));
  q.set("offset", offset); q.set("limit", 100);
  const d = await api("/api/keyframes?" + q);
  const facets = INFO.run.facets;
  const sel = f => html`<label>${f} <select data-f="${f}"><option value="">any</option>${facets[f].map(v =>
    html`<option ${h[f] === v ? html`selected` : ""}>${v}</option>`)}</select></label>`;
  const rows = d.rows.map(r => html`<tr data-agent="${r.agent}" data-kf="${r.keyframe_id}">
    <td>${r.agent}</td><td>${r.keyframe_id}</td><td>${r.kind}</td><td>${r.role}</td>
    <td class="num">${num(r.p_c)}</td><td class="num">${num(r.human_p_c)}</td>
    <td class="num">${num(r.p_f)}</td><td class="num">${num(r.human_p_f)}</td>
    <td>${r.outcome || ""}</td><td>${[].concat(r.violations || []).join(", ")}</td></tr>`);
  const total = fmt.int(d.total);
  setHTML(app, html`<div class="card"><h1>Keyframes${runSynth()}</h1><div class="filters">${FILTERS.map(sel)}</div>
    <p class="muted">${total} rows${d.total > 100 ? html`, showing ${offset + 1}–${Math.min(offset + 100, d.total)}` : ""}.
      p̄C / p̄F of the agent beside the human's at the same keyframe.
      ${offset > 0 ? html`<button class="secondary" id="prev">previous</button>` : ""}
      ${offset + 100 < d.total ? html`<button class="secondary" id="next">next</button>` : ""}</p>
    <div class="scroll tall"><table class="data" id="kflist"><thead><tr><th>agent</th><th>keyframe</th><th>kind</th>
    <th>role</th><th>p̄C</th><th>human p̄C</th><th>p̄F</th><th>human p̄F</th><th>outcome</th><th>violations</th></tr></thead>
    <tbody>${rows}</tbody></table></div></div>`);
  app.querySelectorAll("select[data-f]").forEach(s => s.onchange = () => {
    const p = { view: "keyframes" };
    app.querySelectorAll("select[data-f]").forEach(x => { if (x.value) p[x.dataset.f] = x.value; });
    go(p);
  });
  const nav = delta => () => go({ ...h, view: "keyframes", offset: Math.max(0, offset + delta) });
  if (document.getElementById("prev")) document.getElementById("prev").onclick = nav(-100);
  if (document.getElementById("next")) document.getElementById("next").onclick = nav(100);
  app.querySelectorAll("#kflist tbody tr").forEach(tr => tr.onclick = () =>
    go({ ...h, agent: tr.dataset.agent, kf: tr.dataset.kf }));
  setView("keyframes");
}

// ---- one keyframe ------------------------------------------------------------------------
function stopAnim() { if (anim) { clearInterval(anim.timer); anim = null; } }

function chart(canvas, d, upto) {
  const c = canvas.getContext("2d"), W = canvas.width, H = canvas.height, m = 34;
  c.fillStyle = "#fff"; c.fillRect(0, 0, W, H);
  c.strokeStyle = "#c9d1da"; c.lineWidth = 1; c.strokeRect(m, 8, W - m - 8, H - m - 8);
  c.fillStyle = "#333"; c.font = "13px system-ui, sans-serif";
  c.fillText("1", 18, 16); c.fillText("0", 18, H - m + 4); c.fillText("frames after the keyframe →", m + 4, H - 10);
  const n = d.agent_probs.length, xs = i => m + (W - m - 8) * i / (n - 1), ys = p => 8 + (H - m - 16) * (1 - p);
  const fi = d.role === "veh" ? 1 : 0;
  const series = [[d.agent_probs, 2, "#c62828", []], [d.human_probs, 2, "#c62828", [6, 4]],
                  [d.agent_probs, fi, "#1f6fd1", []], [d.human_probs, fi, "#1f6fd1", [6, 4]]];
  for (const [p, j, col, dash] of series) {
    c.strokeStyle = col; c.setLineDash(dash); c.lineWidth = 2; c.beginPath();
    p.forEach((v, i) => i === 0 ? c.moveTo(xs(i), ys(v[j])) : c.lineTo(xs(i), ys(v[j]))); c.stroke();
  }
  c.setLineDash([]);
  if (upto >= 0) { c.strokeStyle = "#888"; c.beginPath(); c.moveTo(xs(upto), 8); c.lineTo(xs(upto), H - m); c.stroke(); }
}

async function keyframeDetail(agent, kf, h) {
  const d = await api(`/api/keyframe?agent=${encodeURIComponent(agent)}&keyframe_id=${encodeURIComponent(kf)}`);
  const n = d.agent_states.length, take = d.takeover_index;
  const decs = d.decisions.map((x, i) => html`<button data-d="${i}" class="${i === 0 ? "active" : ""}">decision ${fmt.int(Number(x.decision_index) + 1)} (frame ${fmt.int(x.frame)})</button>`);
  const back = { ...h, view: "keyframes" }; delete back.kf;
  setHTML(app, html`<div class="card"><p><a id="back" href="#${new URLSearchParams(back).toString()}">← keyframes</a></p>
    <h1>${d.agent} at ${d.keyframe_id}${runSynth()}</h1>
    <div class="kv"><span>game / frame / role / kind</span><span>${d.game_id} / ${fmt.int(d.frame)} / ${d.role === "ped" ? "pedestrian" : "vehicle"} / ${d.kind}</span>
      <span>p̄C agent / human</span><span id="pc">${num(d.p_c)} / ${num(d.human_p_c)}</span>
      <span>p̄F agent / human</span><span id="pf">${num(d.p_f)} / ${num(d.human_p_f)}</span>
      <span>outcome in the window</span><span>${d.outcome || "still running"} (human: ${d.human_outcome || "still running"})</span></div>
    ${d.template_note ? html`<p class="warn">${d.template_note}</p>` : ""}
    <div class="pair mt">
      <figure><figcaption>Agent: ${d.agent} (re-simulated)</figcaption><canvas id="anim-agent" class="scene" width="420" height="520"></canvas></figure>
      <figure><figcaption>Human: the recorded continuation</figcaption><canvas id="anim-human" class="scene" width="420" height="520"></canvas></figure>
      <figure><figcaption>p_C (red) and p_F (blue): agent solid, human dashed</figcaption><canvas id="probs" class="chart" width="440" height="260"></canvas>
        <p><button id="playpause">Pause</button> <label>speed <select id="speed"><option value="0.25">0.25×</option>
          <option value="0.5" selected>0.5×</option><option value="1">1×</option><option value="2">2×</option></select></label>
          <input id="scrub" class="scrub" type="range" min="0" max="${n - 1}" value="0"></p>
        <p id="frame-label" class="muted"></p></figure></div>
    <h2 class="mt">Decisions</h2><div class="tabs" id="dtabs">${decs.length ? decs : html`<span class='muted'>no decisions logged</span>`}</div>
    <div id="decision"></div></div>`);
  const ca = document.getElementById("anim-agent"), ch = document.getElementById("anim-human");
  const pc = document.getElementById("probs"), scrub = document.getElementById("scrub");
  const label = document.getElementById("frame-label");
  const drawAt = i => {
    const rel = i - take, frameNo = d.first_frame + i;
    Scene.draw(ca, { layout: L, state: d.agent_states[i], initial: d.initial, orientation: d.orientation,
      you: d.role, trail: d.agent_states, upto: i, banner: rel < 0 ? `before the keyframe (${rel})` : `keyframe +${rel}` });
    Scene.draw(ch, { layout: L, state: d.human_states[i], initial: d.initial, orientation: d.orientation,
      you: d.role, trail: d.human_states, upto: i, banner: rel < 0 ? `before the keyframe (${rel})` : `keyframe +${rel}` });
    ca.dataset.frame = i; ch.dataset.frame = i;
    chart(pc, d, Math.max(-1, rel));
    scrub.value = i;
    label.textContent = `frame ${frameNo} (t = ${(frameNo * L.dt).toFixed(2)} s)`;
  };
  // 1x = the game's clock (20 frames per second); the default 0.5x as before
  anim = { i: take, timer: null, playing: true, speed: 0.5 };
  const tick = () => { drawAt(anim.i); anim.i = anim.i + 1 >= n ? take : anim.i + 1; };
  const run = () => { clearInterval(anim.timer); anim.timer = setInterval(tick, 1000 * L.dt / anim.speed); };
  run();
  tick();
  document.getElementById("playpause").onclick = e => {
    anim.playing = !anim.playing; e.target.textContent = anim.playing ? "Pause" : "Play";
    if (anim.playing) run(); else clearInterval(anim.timer);
  };
  document.getElementById("speed").onchange = e => { anim.speed = Number(e.target.value); if (anim.playing) run(); };
  scrub.oninput = () => { anim.playing = false; clearInterval(anim.timer);
    document.getElementById("playpause").textContent = "Play"; anim.i = Number(scrub.value); drawAt(anim.i); };
  const showDecision = i => {
    const x = d.decisions[i], el = document.getElementById("decision");
    if (!x) { setHTML(el, html``); return; }
    const snap = (x.snapshot || []).map(f => html`<tr><td class="num">${fmt.int(f.frame)}</td><td class="num">${num(f.t, 2)}</td>
      <td class="num">${num(f.ped_x, 2)}</td><td class="num">${num(f.ped_v, 2)}</td><td class="num">${num(f.ped_ttc, 2)}</td>
      <td class="num">${num(f.veh_y, 2)}</td><td class="num">${num(f.veh_v, 2)}</td><td class="num">${num(f.veh_ttc, 2)}</td>
      <td class="num">${num(f.cum_entropy, 2)}</td><td class="num">${num(f.svo_sum, 1)}</td></tr>`);
    const prompt = (x.prompt || []).map(msg => html`<h3>${msg.role}</h3><pre class="prompt">${msg.content}</pre>`);
    setHTML(el, html`<div class="kv mt">
      <span>current speed</span><span>${num(x.current_speed, 2)} m/s</span>
      <span>parsed target</span><span id="target">${x.target_speed === null ? "none (holds its speed)" : num(x.target_speed, 2) + " m/s"}</span>
      <span>action class agent / human</span><span>${x.agent_class} / ${x.human_class}</span>
      <span>violation</span><span>${x.violation || "none"}</span>
      <span>raw answer</span><span><code id="raw">${x.raw_answer ?? "–"}</code></span></div>
      ${snap.length ? html`<h3>Snapshot the agent saw</h3><div class="scroll"><table class="data"><thead><tr><th>frame</th><th>t</th><th>ped x</th>
      <th>ped v</th><th>ped TTC</th><th>veh y</th><th>veh v</th><th>veh TTC</th><th>cum. entropy</th><th>SVO sum</th></tr></thead><tbody>${snap}</tbody></table></div>` : ""}
      ${prompt.length ? html`<h3>Prompt</h3>${prompt}` : (x.prompt_error ? html`<p class="warn">${x.prompt_error}</p>` : "")}`);
  };
  document.querySelectorAll("#dtabs button").forEach(b => b.onclick = () => {
    document.querySelectorAll("#dtabs button").forEach(x => x.classList.remove("active"));
    b.classList.add("active"); showDecision(Number(b.dataset.d));
  });
  showDecision(0);
  setView("keyframe");
}

// ---- games ---------------------------------------------------------------------------------
const GAMES_PAGE = 100;
function synthLabel(note) { return note ? html`<p class="warn" id="synthetic-note">${note}</p>` : ""; }

async function gamesList(h) {
  if (!INFO.games) { setHTML(app, html`<div class="card">No games (harness view --games DIR).</div>`); setView("games"); return; }
  const offset = Math.max(0, Math.floor(Number(h.offset) || 0));
  const d = await api(`/api/games?offset=${offset}&limit=${GAMES_PAGE}`);
  const SYN = html` <span class="synthetic">SYNTHETIC</span>`;
  const rows = d.rows.map(r => html`<tr data-g="${r.game_id}"><td>${r.game_id}${r.synthetic ? SYN : ""}</td>
    <td>${r.ped_player || ""}</td><td>${r.veh_player || ""}</td><td>${r.outcome}</td><td class="num">${num(r.ped_score, 2)}</td>
    <td class="num">${num(r.veh_score, 2)}</td><td class="num">${num(r.duration_s, 2)}</td><td>${r.category}</td>
    <td>${r.abandoned ? html`<b class="abandoned">abandoned</b>` : ""}</td></tr>`);
  const last = Math.min(offset + GAMES_PAGE, d.total);
  setHTML(app, html`<div class="card"><h1>Games: ${d.name}${d.synthetic ? SYN : ""}</h1>
    ${synthLabel(d.note)}
    <p class="muted"><span id="games-range">${d.total ? offset + 1 : 0}–${last} of ${fmt.int(d.total)}</span> games. Click one to replay it.
      ${offset > 0 ? html`<button class="secondary" id="gprev">previous</button>` : ""}
      ${last < d.total ? html`<button class="secondary" id="gnext">next</button>` : ""}</p>
    <div class="scroll tall"><table class="data" id="games"><thead><tr><th>game</th><th>pedestrian</th><th>vehicle</th><th>outcome</th>
    <th>ped score</th><th>veh score</th><th>duration (s)</th><th>category</th><th>flag</th></tr></thead><tbody>${rows}</tbody></table></div></div>`);
  const nav = o => () => go({ view: "games", offset: o });
  if (document.getElementById("gprev")) document.getElementById("gprev").onclick = nav(Math.max(0, offset - GAMES_PAGE));
  if (document.getElementById("gnext")) document.getElementById("gnext").onclick = nav(offset + GAMES_PAGE);
  app.querySelectorAll("#games tbody tr").forEach(tr => tr.onclick = () => go({ game: tr.dataset.g, offset }));
  setView("games");
}

const ACT = { acc: "+", dec: "−", hold: "·" };
async function gameDetail(id) {
  const d = await api(`/api/game?game_id=${encodeURIComponent(id)}`);
  const n = d.states.length;
  const back = new URLSearchParams({ view: "games", offset: Math.max(0, Math.floor(Number(parseHash().offset) || 0)) });
  const same = d.identical === true ? html`<span id="identical">identical to the recording</span>` :
    d.identical === false ? html`<span id="identical" class="bad">not the recording</span>` : html`<span id="identical">no recorded states to compare</span>`;
  setHTML(app, html`<div class="card"><p><a id="back" href="#${back.toString()}">← games</a></p><h1>${id}${d.synthetic ? html` <span class="synthetic">SYNTHETIC</span>` : ""}</h1>
    ${synthLabel(INFO.games && INFO.games.note)}
    <div class="kv"><span>outcome</span><span>${d.outcome}${d.abandoned ? html` — <b class="abandoned">abandoned</b> (a player left)` : ""}</span><span>scores (ped / veh)</span>
    <span>${num(d.ped_score, 2)} / ${num(d.veh_score, 2)}</span><span>players</span>
    <span>${d.meta.ped_player || "?"} / ${d.meta.veh_player || "?"}</span>
    <span>replay</span><span>the recorded inputs re-simulated: ${same}</span></div>
    ${d.note ? html`<p class="warn" id="game-note">${d.note}</p>` : ""}
    <div class="pair mt"><canvas id="anim-game" class="scene" width="460" height="560"></canvas>
    <div><p><button id="playpause">Pause</button>
      <label>speed <select id="speed"><option value="0.25">0.25×</option><option value="0.5">0.5×</option>
      <option value="1" selected>1×</option><option value="2">2×</option><option value="4">4×</option></select></label></p>
      <p><input id="scrub" class="scrub wide" type="range" min="0" max="${n - 1}" value="0"></p>
      <p id="frame-label" class="muted"></p>
      <table class="data inputs"><tr><th></th><th>input</th><th>x / y (m)</th><th>speed (m/s)</th></tr>
        <tr><td>pedestrian</td><td id="in-ped"></td><td id="pos-ped"></td><td id="v-ped"></td></tr>
        <tr><td>vehicle</td><td id="in-veh"></td><td id="pos-veh"></td><td id="v-veh"></td></tr></table></div></div></div>`);
  const c = document.getElementById("anim-game"), scrub = document.getElementById("scrub"), label = document.getElementById("frame-label");
  const cell = (k, v) => { document.getElementById(k).textContent = v; };
  const drawAt = i => {
    const s = d.states[i];
    Scene.draw(c, { layout: L, state: s, initial: d.initial, orientation: d.orientation, trail: d.states, upto: i });
    c.dataset.frame = i; c.dataset.state = JSON.stringify(s); scrub.value = i;
    label.textContent = `frame ${i} of ${n - 1} (t = ${(i * L.dt).toFixed(2)} s)`;
    const pa = (d.ped_action || [])[i], va = (d.veh_action || [])[i];
    cell("in-ped", pa ? `${ACT[pa] || ""} ${pa}` : "–"); cell("in-veh", va ? `${ACT[va] || ""} ${va}` : "–");
    cell("pos-ped", s[0].toFixed(3)); cell("v-ped", s[1].toFixed(3)); cell("pos-veh", s[2].toFixed(3)); cell("v-veh", s[3].toFixed(3));
  };
  // the clock: 20 frames per second of recording at 1x (dt = 50 ms), scaled by the speed
  anim = { i: 0, timer: null, playing: true, speed: 1 };
  const step = () => { drawAt(anim.i); if (anim.i + 1 >= n) { pause(); return; } anim.i += 1; };
  const start = () => { clearInterval(anim.timer); anim.timer = setInterval(step, 1000 * L.dt / anim.speed); };
  const pause = () => { anim.playing = false; clearInterval(anim.timer); document.getElementById("playpause").textContent = "Play"; };
  document.getElementById("playpause").onclick = () => {
    if (anim.playing) { pause(); return; }
    if (anim.i + 1 >= n) anim.i = 0;
    anim.playing = true; document.getElementById("playpause").textContent = "Pause"; start();
  };
  document.getElementById("speed").onchange = e => { anim.speed = Number(e.target.value); if (anim.playing) start(); };
  scrub.oninput = () => { pause(); anim.i = Number(scrub.value); drawAt(anim.i); };
  drawAt(0); start();
  setView("game");
}

async function main() {
  INFO = await api("/api/info");
  const r = INFO.run;
  document.getElementById("runinfo").textContent = r ? `— ${r.name} · ${r.data_name}${r.synthetic ? " [SYNTHETIC]" : ""}` :
    (INFO.games ? `— ${INFO.games.name}${INFO.games.synthetic ? " [SYNTHETIC]" : ""}` : "");
  document.getElementById("tab-board").onclick = () => go({});
  document.getElementById("tab-kf").onclick = () => go({ view: "keyframes" });
  document.getElementById("tab-games").onclick = () => go({ view: "games" });
  if (!r) { document.getElementById("tab-board").style.display = "none"; document.getElementById("tab-kf").style.display = "none";
            document.getElementById("report-link").style.display = "none"; }
  if (!INFO.games) document.getElementById("tab-games").style.display = "none";
  addEventListener("hashchange", route);
  route();
}
main();
