// One way to put data into a page (both pages): every value inserted into markup goes through
// `html` (a tagged template) and is escaped unless it is itself markup built by `html`; the
// only way to set markup is `setHTML(el, html`...`)`, which refuses a plain string. The
// server's Content-Security-Policy (script-src 'self') is the second wall: a missed escape
// still cannot run an inline script or handler. One number format for both pages: `fmt`.
"use strict";

class Safe { constructor(s) { this.s = s; } }
const ESC = { "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;", "`": "&#96;" };
const esc = v => String(v ?? "").replace(/[&<>"'`]/g, c => ESC[c]);
const fragment = v => v instanceof Safe ? v.s : Array.isArray(v) ? v.map(fragment).join("") : esc(v);

function html(strings, ...vals) {
  let out = strings[0];
  vals.forEach((v, i) => { out += fragment(v) + strings[i + 1]; });
  return new Safe(out);
}

function setHTML(el, markup) {
  if (!(markup instanceof Safe)) throw new TypeError("setHTML takes markup built by html``");
  el.innerHTML = markup.s;
  // widths of bars: set through the CSSOM (inline style attributes are not allowed by the CSP)
  el.querySelectorAll("[data-w]").forEach(x => { x.style.width = `${Number(x.dataset.w)}%`; });
}

// Numbers: a value of a run file or a message may be anything; it is shown as a number or "–".
const finite = v => v !== null && v !== undefined && v !== "" && Number.isFinite(Number(v));
const fmt = {
  num: (v, d = 4) => finite(v) ? Number(v).toFixed(d) : "–",
  score: v => fmt.num(v, 2),                                  // "50.00", "-14.37"
  diff: (v, d = 4) => finite(v) ? (Number(v) >= 0 ? "+" : "") + Number(v).toFixed(d) : "–",
  int: v => finite(v) ? String(Math.round(Number(v))) : "–",
  pct: v => finite(v) ? Number(v).toFixed(1) : "0",
};

// The access token of lab mode is read by the server from the first URL (it sets the cookie);
// it leaves the address bar and the history at once.
(() => {
  const u = new URL(location.href);
  if (u.searchParams.has("k")) {
    u.searchParams.delete("k");
    history.replaceState(history.state, "", u.pathname + u.search + u.hash);
  }
})();
