"""Input-to-screen latency of ``harness play`` on loopback (issue 12: target < 100 ms at the
95th percentile), and the servers' frame budget (issue 25: frame time p99 <= 50 ms with
student and RL opponents on the loaded 2-core machine; keyframe open time in the viewer),
printed, not asserted.

    python benchmarks/bench_web.py [--games 6] [--pages 1] [--opponent hold]
    python benchmarks/bench_web.py --frames [--games 2] [--at-once 3] [--load 2]
    python benchmarks/bench_web.py --flood [--pages 3] [--pings 20000] [--seconds 12]

``--flood`` (no browser; issue 32): a real server in its own process (real clock, solo games
against ``hold``), ``--pages`` scripted pages playing game after game over WebSockets, and
one more page that sends ``--pings`` pings as fast as it can, a few seconds in. Printed: the
other pages' frame inter-arrival times (within a game) before the flood and from its start on
(target: p99 <= 50 ms), and how the flooding connection ended.

``--frames`` (no browser): live games at the real clock against ``student:hum`` and
``rl:base``, ``--at-once`` games in one server at a time (a human-AI session plays three),
while ``--load`` processes spin on the CPU; torch at 2 threads (the default on 2 cores, before
issue 25) and at 1 (what ``harness play`` / ``harness view`` now set). Frame time = the wall
time of one 50-ms step, from reading the person's keys to sending the new state. Then the
viewer's keyframe page (``RunView.keyframe``: re-simulation plus the outcome model over the
40 frames) is opened for the keyframes of a 6-keyframe offline run, at 2 and at 1 thread.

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


class _Person:
    """A scripted player for the frame benchmark: random key changes every 80-400 ms; times
    each step from reading the keys to receiving the frame."""

    def __init__(self, seed: int) -> None:
        self.pid, self.seq = f"bench{seed}", 0
        self.rng = random.Random(seed)
        self.state, self.until = (False, False), 0.0
        self.t_read: float | None = None
        self.times: list[float] = []

    def action(self) -> int:
        from harness.web.live import key_action

        now = time.perf_counter()
        if now >= self.until:
            self.state = self.rng.choice([(True, False), (False, True), (False, False)])
            self.until = now + self.rng.uniform(0.08, 0.4)
            self.seq += 1
        self.t_read = now
        return key_action(*self.state)

    def send(self, msg) -> None:
        if msg.get("t") == "frame" and self.t_read is not None:
            self.times.append(1000 * (time.perf_counter() - self.t_read))
            self.t_read = None

    def show(self, screen) -> None:
        pass


def _spin(stop) -> None:  # a CPU hog: the machine under load
    while not stop.is_set():
        pass


def _frames(opponent: str, threads: int, games: int, at_once: int) -> np.ndarray:
    import asyncio

    import torch

    from harness.game import factorial_condition
    from harness.policies import resolve
    from harness.web.live import GameSpec, Timing, play_live

    torch.set_num_threads(threads)
    timing = Timing(1.0, 0.0, 0.0, 0.0)
    times: list[float] = []

    async def one(k: int) -> None:
        person = _Person(k)
        c = factorial_condition(("balanced", "pedestrian-advantaged", "vehicle-advantaged")[k % 3],
                                "balanced")
        spec = GameSpec(f"b{k}", (c.ped_x0, c.veh_y0, c.ped_v0, c.veh_v0), {"ped": person},
                        resolve(opponent), opponent, record=False)
        await play_live(spec, timing, seed=k)
        times.extend(person.times[1:])  # the first step also builds the opponent's state

    async def session() -> None:
        for g in range(games):
            await asyncio.gather(*(one(g * at_once + j) for j in range(at_once)))

    asyncio.run(session())
    return np.array(times)


def _keyframe_open(threads_list) -> dict[int, np.ndarray]:
    import torch

    import harness
    from harness.commands.web import build_view_app  # noqa: F401 - the viewer's own path
    from harness.data import load_dataset
    from harness.norms.outcome_model import load_outcome_model
    from harness.openloop import session as S
    from harness.prompts import load_registry
    from harness.web.viewdata import RunView

    demo = REPO / "cassettes" / "demo"
    tmp = Path(tempfile.mkdtemp(prefix="bench-view-"))
    out = harness.run(harness.RunConfig(models="mock-*", strategies="hsn", offline=True,
                                        data=str(demo / "data"), keyframes=6, quiet=True,
                                        keyframes_file=str(demo / "keyframes.csv"),
                                        run_dir=tmp / "run", workers=1))
    model = load_outcome_model()
    data = S.prepare_data(load_dataset(demo / "data"), model)
    rv = RunView(out.run_dir, data, S.make_predictor(model), load_registry())
    keys = [(r.agent, r.keyframe_id) for r in rv.results if r.agent not in ("human",)][:12]
    res = {}
    for th in threads_list:
        torch.set_num_threads(th)
        ts = []
        for agent, kf in keys:
            t0 = time.perf_counter()
            rv.keyframe(agent, kf)
            ts.append(time.perf_counter() - t0)
        res[th] = np.array(ts)
    return res


def frames_main(args) -> None:
    import multiprocessing as mp
    import os

    stop = mp.Event()
    hogs = [mp.Process(target=_spin, args=(stop,), daemon=True) for _ in range(args.load)]
    for h in hogs:
        h.start()
    try:
        print(f"frame time of live games (real clock), {args.at_once} game(s) at once x "
              f"{args.games}, {args.load} CPU-spinning processes, {os.cpu_count()} cores")
        for opponent in ("student:hum", "rl:base"):
            for th in (2, 1):
                a = _frames(opponent, th, args.games, args.at_once)
                p50, p95, p99 = np.percentile(a, [50, 95, 99])
                print(f"  {opponent:12s} torch {th} thread(s): n={a.size:5d}  p50 {p50:6.1f}  "
                      f"p95 {p95:6.1f}  p99 {p99:6.1f}  max {a.max():6.1f} ms  "
                      f"(> 50 ms: {int((a > 50).sum())})")
        print("  target: p99 <= 50 ms (one frame)")
        for th, ts in _keyframe_open((2, 1)).items():
            print(f"keyframe open (viewer), torch {th} thread(s): n={ts.size}  mean "
                  f"{ts.mean():.3f}  max {ts.max():.3f} s")
    finally:
        stop.set()
        for h in hogs:
            h.join(5)


def _flood_server(port_q, stop) -> None:
    """A solo server (the person is the vehicle, vs ``hold``) until ``stop`` is set."""
    import tempfile as _t

    from harness.web.live import Timing
    from harness.web.modes import PlayContext, SoloMode
    from harness.web.recorder import DataRecorder
    from harness.web.server import ServerThread, one_torch_thread, play_app

    one_torch_thread()
    ctx = PlayContext(DataRecorder(Path(_t.mkdtemp(prefix="bench-flood-")) / "d"),
                      Timing(1.0, 0.0, 0.3, 0.0), seed=0)
    with ServerThread(play_app(SoloMode(ctx, "hold", "veh"))) as srv:
        port_q.put(srv.port)
        stop.wait(600)
    ctx.recorder.close()


async def _flood_clients(port: int, n_pages: int, n_pings: int, seconds: float):
    import asyncio
    import json

    from websockets.asyncio.client import connect
    from websockets.exceptions import ConnectionClosed

    url, hdr = f"ws://127.0.0.1:{port}/ws", {"Origin": f"http://127.0.0.1:{port}"}
    gaps: list[tuple[float, float]] = []  # (arrival, gap since the previous frame), s
    flood: dict = {"sent": 0, "start": None, "end": "still open"}
    t_end = time.perf_counter() + seconds

    async def page(k: int) -> None:
        async with connect(url, additional_headers=hdr) as ws:
            await ws.send(json.dumps({"t": "hello", "token": None}))
            await ws.send(json.dumps({"t": "start", "name": f"p{k}", "consent": True}))
            last = None
            while time.perf_counter() < t_end:
                try:
                    m = json.loads(await asyncio.wait_for(ws.recv(), 1.0))
                except TimeoutError:
                    continue
                now = time.perf_counter()
                if m.get("t") == "frame":
                    if last is not None and m["f"] == last[1] + 1:
                        gaps.append((now, now - last[0]))
                    last = (now, m["f"])
                elif m.get("screen") == "home":
                    last = None
                    await ws.send(json.dumps({"t": "start", "name": f"p{k}", "consent": True}))

    async def flooder() -> None:
        await asyncio.sleep(seconds / 3)
        try:
            await asyncio.wait_for(flood_once(), max(0.1, t_end - time.perf_counter()))
        except TimeoutError:  # the server never closed it
            pass

    async def flood_once() -> None:
        async with connect(url, additional_headers=hdr) as ws:
            await ws.send(json.dumps({"t": "hello", "token": None}))
            flood["start"] = time.perf_counter()
            try:
                for k in range(n_pings):
                    await ws.send(json.dumps({"t": "ping", "ts": k}))
                    flood["sent"] = k + 1
                while True:
                    await ws.recv()
            except ConnectionClosed as exc:
                flood["end"] = f"closed by the server (code {exc.rcvd.code if exc.rcvd else '?'})"

    await asyncio.gather(*(page(k) for k in range(n_pages)), flooder())
    return gaps, flood


def flood_main(args) -> None:
    import asyncio
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    port_q, stop = ctx.Queue(), ctx.Event()
    proc = ctx.Process(target=_flood_server, args=(port_q, stop), daemon=True)
    proc.start()
    try:
        port = port_q.get(timeout=120)
        gaps, flood = asyncio.run(_flood_clients(port, args.pages, args.pings, args.seconds))
    finally:
        stop.set()
        proc.join(30)
    print(f"frame inter-arrival of {args.pages} page(s) in games (real clock), one more page "
          f"sending {args.pings} pings from {args.seconds / 3:.0f} s on; {len(gaps)} gaps")
    t0 = flood["start"] or float("inf")
    for name, sel in (("before the flood", [g for t, g in gaps if t < t0]),
                      ("from the flood on", [g for t, g in gaps if t >= t0])):
        a = 1000 * np.array(sel)
        if a.size == 0:
            print(f"  {name:18s} no samples")
            continue
        for what, v in (("interval", a), ("late by", a - 50.0)):
            p50, p95, p99 = np.percentile(v, [50, 95, 99])
            print(f"  {name:18s} {what:8s} n={v.size:5d}  p50 {p50:6.1f}  p95 {p95:6.1f}  "
                  f"p99 {p99:6.1f}  max {v.max():7.1f} ms")
    print(f"  the flooding page sent {flood['sent']} pings; its connection: {flood['end']}")
    print("  interval = time between two consecutive frames of a game (the clock: 50 ms); "
          "late by = interval - 50 ms.\n  target: the flood changes neither; late by p99 <= "
          "50 ms (no frame a period late)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--games", type=int, default=6, help="games per page")
    ap.add_argument("--pages", type=int, default=None, help="pages (games) played at once "
                    "(default 1; --flood: 3)")
    ap.add_argument("--opponent", default="hold")
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("--frames", action="store_true", help="the frame budget (no browser)")
    ap.add_argument("--at-once", type=int, default=3, help="--frames: games at once")
    ap.add_argument("--load", type=int, default=2, help="--frames: CPU-spinning processes")
    ap.add_argument("--flood", action="store_true", help="one page floods, the others play "
                    "(no browser)")
    ap.add_argument("--pings", type=int, default=20000, help="--flood: pings the page sends")
    ap.add_argument("--seconds", type=float, default=12.0, help="--flood: how long to measure")
    args = ap.parse_args()
    if args.flood:
        args.pages = args.pages or 3
        flood_main(args)
        return
    args.pages = args.pages or 1
    if args.frames:
        frames_main(args)
        return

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
