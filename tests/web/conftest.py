"""Fixtures of the web tests: servers on free loopback ports (always stopped), and Debian's
chromium driven headless by Playwright (no browser download).

Without chromium the browser tests fail when ``CI`` (or ``HARNESS_REQUIRE_BROWSER``) is set —
.ci/run installs it — and are skipped with the reason otherwise.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from web_helpers import CHROMIUM, CHROMIUM_ARGS, DEMO_DATA, DEMO_KEYFRAMES, make_run


def _require() -> bool:
    return bool(os.environ.get("CI") or os.environ.get("HARNESS_REQUIRE_BROWSER"))


@pytest.fixture(scope="session")
def browser():
    """One headless chromium for the whole session."""
    problem = None
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:  # pragma: no cover - dev extra missing
        problem = f"playwright is not installed ({exc}); pip install -e '.[dev]'"
    if problem is None and not Path(CHROMIUM).exists():
        problem = (f"chromium not found at {CHROMIUM}: apt-get install -y chromium "
                   "(or set HARNESS_CHROMIUM)")
    if problem is not None:
        if _require():
            pytest.fail(f"browser tests cannot run: {problem}")
        pytest.skip(f"browser tests need a browser: {problem}")
    pw = sync_playwright().start()
    try:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
    except Exception as exc:
        pw.stop()
        pytest.fail(f"chromium at {CHROMIUM} did not start: {exc}")
    try:
        yield b
    finally:
        b.close()
        pw.stop()


@pytest.fixture
def pages(browser):
    """``new()`` opens a page in a fresh context (its own sessionStorage: another person);
    every context is closed at the end."""
    contexts = []

    class _Pages:
        def new(self, width: int = 1100, height: int = 820):
            ctx = browser.new_context(viewport={"width": width, "height": height})
            contexts.append(ctx)
            page = ctx.new_page()
            page.set_default_timeout(30_000)
            return page

    yield _Pages()
    for c in contexts:
        c.close()


@pytest.fixture
def serve():
    """``serve(app)`` starts a server on a free 127.0.0.1 port; all are stopped at the end."""
    from harness.web.server import ServerThread

    servers = []

    def _serve(app):
        s = ServerThread(app)
        servers.append(s)
        return s

    yield _serve
    for s in servers:
        s.stop()


@pytest.fixture(scope="session")
def small_run(tmp_path_factory):
    """A real run on the games of six demo keyframes (written as their own data set)."""
    import numpy as np

    from harness.data import load_dataset, read_keyframes, write_dataset

    root = tmp_path_factory.mktemp("view")
    ds = load_dataset(DEMO_DATA)
    kfs = read_keyframes(DEMO_KEYFRAMES, ds)[:6]
    idx = sorted({ds.index_of(k.game_id) for k in kfs})
    sub = ds.subset(np.array(idx))
    write_dataset(sub, root / "data")
    lines = DEMO_KEYFRAMES.read_text().splitlines()
    (root / "keyframes.csv").write_text("\n".join(lines[:7]) + "\n")
    run = make_run(root / "run", 6, data_dir=root / "data", keyframes=root / "keyframes.csv")
    return root, run




@pytest.fixture(scope="session")
def small_view_app(small_run):
    """The viewer of :func:`small_run` with its games (read-only: shared by the tests)."""
    from harness.commands.web import build_view_app

    root, run = small_run
    app, _ = build_view_app(run, data=root / "data", games=root / "data")
    return app
