// The play page: draws what the server sends and sends key states; nothing is simulated here.
// Keys: + (or =, Numpad +, Arrow Up) accelerates, - (or _, Numpad -, Arrow Down) decelerates;
// nothing pressed (or both) holds the speed. docs/web.md describes the messages.
"use strict";

const app = document.getElementById("app");
const who = document.getElementById("who");
const ROLE = { ped: "pedestrian", veh: "vehicle" };
const OUTCOME = { ped_first: "pedestrian first", veh_first: "vehicle first", collision: "collision",
                  timeout: "time is up" };

let ws = null, token = sessionStorage.getItem("harness-token");
let screen = null, game = null, latest = null, drawPending = false;
let acc = false, dec = false, seq = 0;
let pending = null;              // {seq, t}: the last key change not yet seen on screen
window.__latency = [];           // input-to-drawn latencies, ms (benchmarks/bench_web.py)
window.__latency_present = [];   // input to the next animation frame (the drawn frame shown)
window.__frames = 0;

function send(obj) { if (ws && ws.readyState === 1) ws.send(JSON.stringify(obj)); }

// One score format everywhere (html.js): two decimals ("50.00", "79.17", "-14.37").
const fmtScore = fmt.score;

let lostTimer = null;
function connectionLost(lost) {
  // a "connection lost" state: shown when the server cannot be reached for more than 1 s
  clearTimeout(lostTimer);
  const el = document.getElementById("conn");
  if (!lost) { el.hidden = true; document.body.dataset.conn = "ok"; return; }
  lostTimer = setTimeout(() => { el.hidden = false; document.body.dataset.conn = "lost"; }, 1000);
}

function connect() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  ws = new WebSocket(`${proto}//${location.host}/ws`);
  ws.onopen = () => { connectionLost(false); send({ t: "hello", token }); };
  ws.onmessage = ev => onMessage(JSON.parse(ev.data));
  ws.onclose = () => { ws = null; connectionLost(true); probe(); };
}

// After a drop: is the server there but refusing this page (restarted: a new access token)?
// Then say that the new address is needed, and stop; otherwise try again in a second.
async function probe() {
  let refused = null;
  try {
    const r = await fetch("/api/status", { cache: "no-store" });
    if (r.status === 403) refused = (await r.text()).replace(/^refused: /, "").trim();
  } catch (e) { /* not reachable: keep trying */ }
  if (refused === null) { setTimeout(connect, 1000); return; }
  clearTimeout(lostTimer);
  document.getElementById("conn").hidden = true;
  document.body.dataset.conn = "restart";
  setScreen("restart");
  setHTML(app, html`<div class="card" id="restart"><h1>This address no longer works</h1>
    <p>The server was restarted (or this page's access has ended): every start gives a new
    address. Please ask the experimenter for the new address (URL) and open it; your games so far
    are recorded.</p><p class="muted">The server says: ${refused}</p></div>`);
}

let connects = 0;
function onMessage(m) {
  if (m.t === "hello") {
    token = m.token; sessionStorage.setItem("harness-token", token);
    document.body.dataset.connects = String(++connects);
    return;
  }
  if (m.t === "frame") { latest = m; window.__frames++; scheduleDraw(); return; }
  if (m.t === "pong") return;
  if (m.t === "game") { showGame(m); return; }
  if (m.t === "screen") { game = null; who.textContent = ""; show(m); }
}

// ---- keys ----------------------------------------------------------------------------------
const ACC_KEYS = new Set(["+", "=", "ArrowUp", "Add"]), DEC_KEYS = new Set(["-", "_", "ArrowDown", "Subtract"]);
function keyKind(e) {
  if (ACC_KEYS.has(e.key) || e.code === "NumpadAdd") return "acc";
  if (DEC_KEYS.has(e.key) || e.code === "NumpadSubtract") return "dec";
  return null;
}
function setKeys(a, d, t) {
  if (a === acc && d === dec) return;
  acc = a; dec = d; seq += 1;
  pending = { seq, t };
  send({ t: "keys", acc, dec, seq });
  const ka = document.getElementById("k-acc"), kd = document.getElementById("k-dec");
  if (ka) ka.classList.toggle("on", acc);
  if (kd) kd.classList.toggle("on", dec);
}
addEventListener("keydown", e => {
  const k = keyKind(e); if (!k) return;
  e.preventDefault();
  setKeys(k === "acc" ? true : acc, k === "dec" ? true : dec, e.timeStamp);
});
addEventListener("keyup", e => {
  const k = keyKind(e); if (!k) return;
  e.preventDefault();
  setKeys(k === "acc" ? false : acc, k === "dec" ? false : dec, e.timeStamp);
});
addEventListener("blur", () => setKeys(false, false, performance.now()));

// ---- screens -------------------------------------------------------------------------------
function setScreen(name, phase) {
  document.body.dataset.screen = name;
  document.body.dataset.phase = phase || "";
}

function show(m) {
  screen = m;
  setScreen(m.screen);
  const s = m.screen;
  if (s === "home") return home(m);
  if (s === "wait") { setHTML(app, html`<div class="card"><h2>Please wait</h2><p id="wait-text">${m.text}</p></div>`); return; }
  if (s === "register") return register(m);
  if (s === "instructions") return instructions(m);
  if (s === "break") return breakScreen(m);
  if (s === "done") return done(m);
  setHTML(app, html`<div class="card">Connecting…</div>`);
}

function lastLine(last) {
  if (!last) return "";
  return html`<p id="last">Last game: ${OUTCOME[last.outcome] || last.outcome}, your score
    <b id="last-score">${fmtScore(last.score)}</b>.</p>`;
}

function recordingNotice(m, withBox) {
  // every mode that records says so; free play asks for agreement before the first game
  if (!m.recording) return "";
  return html`<div class="notice" id="recording"><b>Recording.</b> ${m.recording}
    ${withBox ? html`<p><label><input type="checkbox" id="agree-record" ${m.consented ? html`checked` : ""}>
    I agree that my games and my name are recorded.</label></p>` : ""}</div>`;
}

function home(m) {
  const role = m.mode === "solo" && m.role !== "random" ? html`, always as the <b>${ROLE[m.role]}</b>`
    : html`; your role (pedestrian or vehicle) is drawn at random before each game`;
  const opp = m.mode === "solo" ? html`<p>You will play against <b>${m.opponent}</b>${role}.</p>`
    : html`<p>You will be paired with the next person who joins${role}.</p>`;
  const name = typeof m.name === "string" && !m.name.startsWith("guest-") ? m.name : "";
  setHTML(app, html`<div class="card"><h1>Pedestrian–vehicle game</h1>${opp}${rules(m.facts)}
    ${recordingNotice(m, true)}
    <p><label>Your name (optional) <input id="name" maxlength="32" value="${name}"></label></p>
    ${lastLine(m.last)}<p class="error" id="error">${m.error || ""}</p>
    <button id="start">${m.button}</button></div>`);
  document.getElementById("start").onclick = () => {
    const box = document.getElementById("agree-record");
    send({ t: "start", name: document.getElementById("name").value, consent: !!(box && box.checked) });
    document.getElementById("start").disabled = true;
  };
}

function rules(f) {
  // the goal, the time limit, the role assignment and the costs, from the server's constants
  if (!f) return controlsHelp();
  const pen = f.penalty || {};
  return html`<div id="rules"><p><b>Goal.</b> A pedestrian and a vehicle approach the same crossing.
    Reach your finish line without a collision, and with as many points as you can keep.</p>
    <p><b>Points.</b> You start with ${fmt.int(f.r_ini)} points. Changing speed costs points: every second
    you hold a key costs <b id="cost-rate">${fmt.num(f.cost_per_s, 1)}</b> points (at most
    ${fmt.int(f.cost_max)} in a game). Crossing first earns ${fmt.int(f.r_first)} more. A collision replaces your score
    with ${fmt.int(pen.ped)} (pedestrian) or ${fmt.int(pen.veh)} (vehicle).</p>
    <p><b>End.</b> <span id="game-end">A game ends as soon as one of the two players reaches their
    finish line (that player crossed first), or when they collide</span>; at the latest after
    <span id="time-limit">${fmt.int(f.time_limit_s)}</span> s.</p>${controlsHelp()}</div>`;
}

function controlsHelp() {
  return html`<p class="keys">Hold <kbd>+</kbd> to speed up and <kbd>−</kbd> to slow down; with no key
    pressed (or both) your speed stays the same.</p>`;
}

function register(m) {
  const members = m.members.map(x => html`<option value="${x.member}">${x.id}</option>`);
  const radios = (name, vals, labels) => vals.map((v, i) =>
    html`<label><input type="radio" name="${name}" value="${v}"> ${labels[i]}</label>`);
  setHTML(app, html`<div class="card"><h1>Registration</h1>
    <p class="muted">${m.protocol === "human-ai" ? "Human–AI" : "Human–human"} experiment, group ${m.group}</p>
    <p><label>Participant number <select id="member"><option value="">–</option>${members}</select></label></p>
    <p>Gender: ${radios("gender", m.genders, ["male", "female"])}</p>
    <p>Age: ${radios("age_group", m.age_groups, ["under 30", "30 or older"])}
       <label>years (optional) <input id="age" class="w-age" type="number" min="18" max="120"></label></p>
    <h3>Consent</h3><div class="consent" id="consent">${m.consent}</div>${recordingNotice(m, false)}
    <p><label><input type="checkbox" id="agree"> I have read the text above and agree to take part.</label></p>
    <p class="error" id="error">${m.error}</p><button id="register">Continue</button></div>`);
  document.getElementById("register").onclick = () => {
    const val = n => (document.querySelector(`input[name=${n}]:checked`) || {}).value;
    send({ t: "register", member: document.getElementById("member").value, gender: val("gender"),
           age_group: val("age_group"), age: document.getElementById("age").value,
           consent: document.getElementById("agree").checked });
  };
}

function instructions(m) {
  setHTML(app, html`<div class="card"><h1>Instructions</h1><p>You are <b>${m.id}</b>.</p>
    <p>${m.pairing}</p>${rules(m.facts)}${recordingNotice(m, false)}
    <p>Your role (pedestrian or vehicle) is assigned by the session's schedule and changes from
      trial to trial; before each trial you see your role and your starting speed.
      The session has ${fmt.int(m.trials)} trials${m.left < m.trials ? html` (${fmt.int(m.left)} left)` : ""} in
      ${fmt.int(m.blocks)} blocks, with a break of ${fmt.int(m.break_s)} s between blocks. After each trial
      you see its outcome and your score.</p>
    <button id="ready">I am ready</button></div>`);
  document.getElementById("ready").onclick = () => { send({ t: "ready" }); document.getElementById("ready").disabled = true; };
}

let timer = null;
function countdownTo(el, endsAt, fmt) {
  clearInterval(timer);
  const tick = () => { const s = Math.max(0, (endsAt - Date.now()) / 1000); el.textContent = fmt(s); };
  tick(); timer = setInterval(tick, 100);
}

function breakScreen(m) {
  setHTML(app, html`<div class="card"><h1>Break</h1><p>Block ${fmt.int(m.block)} of ${fmt.int(m.blocks)} is done.
    The next block starts in</p><p class="countdown" id="break-left"></p></div>`);
  countdownTo(document.getElementById("break-left"), m.ends_at_ms, s => `${Math.ceil(s)} s`);
}

function done(m) {
  setHTML(app, html`<div class="card"><h1>Thank you!</h1><p>The session is over, ${m.id}.</p>
    ${m.games ? html`<p>You played ${fmt.int(m.games)} games; your mean score was <b id="mean-score">${fmtScore(m.mean_score)}</b>
    (total <span id="total-score">${fmtScore(m.total_score)}</span>).</p>` : ""}<p>Please tell the experimenter that you have finished.</p></div>`);
}

// ---- the game ------------------------------------------------------------------------------
function showGame(m) {
  const fresh = !game || game.game_id !== m.game_id;
  game = m; screen = null;
  who.textContent = `— ${ROLE[m.role]}`;
  setScreen("game", m.phase);
  if (fresh || !document.getElementById("scene")) {
    setHTML(app, html`<div class="card"><h2 id="title">${m.title}</h2><div class="game">
      <canvas id="scene" class="scene" width="560" height="640"></canvas>
      <div class="hud" id="hud"></div></div></div>`);
    latest = null;
  }
  document.getElementById("title").textContent = m.title || `You are the ${ROLE[m.role]}`;
  hud();
  scheduleDraw();
}

function speedOf(s, role) { return role === "ped" ? s[1] : s[3]; }

function hud() {
  const m = game, el = document.getElementById("hud");
  if (!m || !el) return;
  const L = m.layout, role = m.role, other = role === "ped" ? "veh" : "ped";
  const s = latest ? latest.s : [m.initial[0], m.initial[2], m.initial[1], m.initial[3]];
  const v = speedOf(s, role), vmax = L[role].v_max;
  const f = latest ? latest.f : 0;
  if (m.phase === "countdown") {
    setHTML(el, html`<p>You are the <b>${ROLE[role]}</b>.</p><p>Starting speed</p>
      <div class="bar"><div data-w="${fmt.pct(100 * v / vmax)}"></div></div>
      <p class="big">${fmt.num(v, 1)} m/s</p><p>Starting in</p><p class="countdown" id="count"></p>`);
    countdownTo(document.getElementById("count"), m.ends_at_ms, x => `${Math.ceil(x)}`);
    return;
  }
  clearInterval(timer);
  if (m.phase === "feedback") {
    const fb = m.feedback, cls = fb.score < 0 ? "neg" : "pos";
    const detail = fb.collision ? html`Collision penalty` :
      html`${fmtScore(fb.remaining)} remaining points + ${fmtScore(fb.bonus)} priority reward`;
    setHTML(el, html`<div class="overlay"><p id="fb-headline"><b>${fb.headline}</b></p>
      <p>Your score</p><p class="score ${cls}" id="fb-score" data-score="${fb.score}">${fmtScore(fb.score)}</p>
      <p class="muted" id="fb-detail">${detail}</p></div>`);
    return;
  }
  const chg = latest ? latest.chg[role === "ped" ? 0 : 1] : 0;
  const points = Math.max(0, L.r_ini - Math.min(L.c_max, chg * L.dt * L.k));
  setHTML(el, html`<table><tr><td>Time</td><td class="big" id="time">${fmt.num(f * L.dt, 1)} s</td></tr>
    <tr><td>Your speed</td><td class="big" id="my-speed">${fmt.num(v, 2)} m/s</td></tr>
    <tr><td></td><td><div class="bar"><div data-w="${fmt.pct(100 * v / vmax)}"></div></div></td></tr>
    <tr><td>Other (${ROLE[other]})</td><td id="other-speed">${fmt.num(speedOf(s, other), 2)} m/s</td></tr>
    <tr><td>Points left</td><td id="points">${fmtScore(points)}</td></tr></table>
    <p class="keys"><kbd id="k-acc" class="${acc ? "on" : ""}">+</kbd> faster
      <kbd id="k-dec" class="${dec ? "on" : ""}">−</kbd> slower</p>`);
}

function scheduleDraw() {
  if (drawPending) return;
  drawPending = true;
  requestAnimationFrame(() => {
    drawPending = false;
    const canvas = document.getElementById("scene");
    if (!game || !canvas) return;
    const m = game, init = m.initial;
    const state = m.phase === "feedback" && m.final ? m.final :
      (latest ? latest.s : [init[0], init[2], init[1], init[3]]);
    Scene.draw(canvas, { layout: m.layout, state, initial: init, orientation: m.orientation, you: m.role });
    if (m.phase === "play") hud();
    canvas.dataset.frame = latest ? latest.f : 0;
    if (latest && pending && latest.ack >= pending.seq) {
      // input -> drawn; the next animation frame starts once this one is on screen
      const t0 = pending.t;
      window.__latency.push(performance.now() - t0);
      requestAnimationFrame(() => window.__latency_present.push(performance.now() - t0));
      pending = null;
    }
  });
}

connect();
