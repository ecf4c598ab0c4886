"""Input-to-screen latency of ``harness play`` on loopback (issue 12: target < 100 ms at the
95th percentile), printed, not asserted.

    python benchmarks/bench_web.py [--games 6] [--pages 1] [--opponent hold]

A real server (real-time clock, 20 Hz) and Debian's chromium, headless, driven by Playwright:
during each game the page's + and - keys are pressed and released at random intervals
(80-400 ms), and the page records, for every key change, the time from the key event to

* **drawn**: the first animation frame that draws a state whose server step applied that key
  state (the frame's ``ack``), measured at the end of that draw;
* **shown**: the start of the following animation frame, by which the drawn frame has been
  handed to the screen (an upper bound of the presentation time, +1 display refresh).

By design a key change waits for the next 50 ms simulation step (on average 25 ms), then one
WebSocket message and one animation frame (up to 16.7 ms at 60 Hz). ``--pages N`` plays N
games at once (a protocol session runs 2-3). Also printed: the page's frame inter-arrival
times (the clock's regularity as the page sees it).
"""

from __future__ import annotations

import argparse
import random
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]


def _play(pages, n_games: int, records, seed: int = 0) -> None:
    """Play ``n_games`` per page; Playwright's sync API is single-threaded, so the pages'
    key presses are interleaved."""
    rng = random.Random(seed)
    keys = [None] * len(pages)
    names = [f"bench{k}" for k in range(len(pages))]

    def done(k):
        return sum(r.meta.get("veh_player") == names[k] for r in records) >= n_games

    for k, p in enumerate(pages):
        p.fill("#name", names[k])
        p.check("#agree-record")
    while not all(done(k) for k in range(len(pages))):
        for k, p in enumerate(pages):
            phase = p.get_attribute("body", "data-phase")
            if phase == "play":
                nxt = rng.choice(["+", "-", None])
                if keys[k] is not None:
                    p.keyboard.up(keys[k])
                if nxt is not None:
                    p.keyboard.down(nxt)
                keys[k] = nxt
            elif p.get_attribute("body", "data-screen") == "home" and not done(k):
                if p.locator("#start:not([disabled])").count():
                    p.click("#start")
        time.sleep(rng.uniform(0.08, 0.4) / len(pages))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--games", type=int, default=6, help="games per page")
    ap.add_argument("--pages", type=int, default=1, help="pages (games) played at once")
    ap.add_argument("--opponent", default="hold")
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    args = ap.parse_args()

    from playwright.sync_api import sync_playwright

    from harness.web.live import Timing
    from harness.web.modes import PlayContext, SoloMode
    from harness.web.recorder import DataRecorder
    from harness.web.server import ServerThread, play_app

    tmp = Path(tempfile.mkdtemp(prefix="bench-web-"))
    ctx = PlayContext(DataRecorder(tmp / "data"), Timing(1.0, 0.5, 0.3, 0.0), seed=0)
    # the person is the vehicle: a game lasts until someone crosses (~5-10 s)
    mode = SoloMode(ctx, args.opponent, "veh")
    lat, shown, gaps = [], [], []
    t0 = time.monotonic()
    with ServerThread(play_app(mode)) as srv, sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=args.chromium, args=CHROMIUM_ARGS)
        pages = []
        for _ in range(args.pages):
            page = browser.new_context(viewport={"width": 1100, "height": 800}).new_page()
            page.add_init_script("""
              window.__arrivals = [];
              const _WS = window.WebSocket;
              window.WebSocket = function (...a) {
                const ws = new _WS(...a);
                ws.addEventListener('message', ev => {
                  if (ev.data.startsWith('{"t":"frame"')) window.__arrivals.push(performance.now());
                });
                return ws;
              };
              window.WebSocket.prototype = _WS.prototype;
            """)
            page.goto(srv.url)
            pages.append(page)
        _play(pages, args.games, ctx.recorder.records)
        for page in pages:
            lat += page.evaluate("window.__latency")
            shown += page.evaluate("window.__latency_present")
            arr = np.array(page.evaluate("window.__arrivals"))
            if arr.size > 2:
                d = np.diff(arr)
                gaps += list(d[d < 500])  # drop the gaps between games
        browser.close()
    wall = time.monotonic() - t0
    n = len(ctx.recorder.records)
    print(f"harness play latency, loopback, {args.pages} page(s), {n} games, {wall:.0f} s")
    for name, v in (("input -> drawn", lat), ("input -> shown", shown),
                    ("frame inter-arrival", gaps)):
        a = np.array(v)
        if a.size == 0:
            print(f"  {name:22s} no samples")
            continue
        p50, p95, p99 = np.percentile(a, [50, 95, 99])
        print(f"  {name:22s} n={a.size:5d}  mean {a.mean():6.1f}  p50 {p50:6.1f}  "
              f"p95 {p95:6.1f}  p99 {p99:6.1f}  max {a.max():6.1f} ms")
    print("  target: input -> shown p95 < 100 ms")


if __name__ == "__main__":
    main()
