"""Suite-wide test settings: isolated user directories, no network, fresh secrets.

Every test runs with its own user directories (the harness's ``HARNESS_*_DIR`` and, for
anything that asks platformdirs, the XDG base directories), no API key and no developer
settings from the environment, and a socket guard that fails the test when anything opens a
connection to a non-loopback address (loopback, ``localhost`` and AF_UNIX are allowed). A test
that needs directories of its own sets them over these with ``monkeypatch``.
"""

from __future__ import annotations

import ipaddress
import os
import socket

# Before anything imports litellm (it reads this at import): its bundled cost map, never fetched.
os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")

import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

# Property tests check behaviour, not speed: no per-example deadline (CI machines are shared).
settings.register_profile("harness", deadline=None)
settings.load_profile("harness")

pytest_plugins = ["pytester"]  # tests/test_isolation.py runs the guard in a pytest of its own

#: The user directories of harness/paths.py, and what platformdirs reads on Linux.
USER_DIRS: dict[str, str] = {
    "HARNESS_DATA_DIR": "data", "HARNESS_RUNS_DIR": "runs", "HARNESS_CACHE_DIR": "cache",
    "XDG_DATA_HOME": "xdg-data", "XDG_CACHE_HOME": "xdg-cache", "XDG_CONFIG_HOME": "xdg-config",
    "XDG_STATE_HOME": "xdg-state",
}
#: Developer settings that would change what a test sees (registry, templates, cassettes,
#: event loop, Ray's local CPUs, a .env in the working directory).
CLEARED = ("HARNESS_MODELS", "HARNESS_TEMPLATES", "HARNESS_CASSETTE_DIR", "HARNESS_UVLOOP",
           "HARNESS_DEBUG", "HARNESS_WORKERS", "HARNESS_MP_START", "HARNESS_LITELLM_LEAN")
#: Set for every test: litellm's bundled cost map (never fetched), no .env read, no Ray
#: usage statistics.
FIXED = {"LITELLM_LOCAL_MODEL_COST_MAP": "True", "HARNESS_NO_DOTENV": "1",
         "RAY_USAGE_STATS_ENABLED": "0"}


def pytest_xdist_auto_num_workers(config) -> int:
    """``-n auto`` (pyproject.toml's addopts): one worker per CPU this process may run on
    (its affinity, not the host's count), at most 8."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cpus = os.cpu_count() or 1
    return max(1, min(cpus, 8))


def pytest_collection_modifyitems(session, config, items) -> None:
    """The browser tests (``tests/web``) last, as in a one-process run's file order: their
    session-scoped chromium (Playwright's sync API) keeps an event loop running in the process
    until the session ends, so a test after them in the same process (an xdist worker: files
    are handed out in this order) could not call ``asyncio.run``."""
    web = [i for i in items if "web" in i.path.parent.parts[-1:]]
    if web:
        keep = set(map(id, web))
        items[:] = [i for i in items if id(i) not in keep] + web


def _isolate(mp: pytest.MonkeyPatch, root) -> None:
    for var, sub in USER_DIRS.items():
        mp.setenv(var, str(root / sub))
    for var in CLEARED:
        mp.delenv(var, raising=False)
    for var in [v for v in os.environ if v.endswith(("_API_KEY", "_API_TOKEN"))]:
        mp.delenv(var)  # no real key reaches a test (tests plant their own)
    for var, value in FIXED.items():
        mp.setenv(var, value)


@pytest.fixture(scope="session", autouse=True)
def _session_user_dirs(tmp_path_factory):
    """Session- and module-scoped fixtures (built before any test's own isolation) get user
    directories of the session's, never the developer's."""
    with pytest.MonkeyPatch.context() as mp:
        _isolate(mp, tmp_path_factory.mktemp("user-session"))
        yield


@pytest.fixture(autouse=True)
def _user_dirs(tmp_path_factory, monkeypatch):
    """Each test its own user directories (data, runs, caches), apart from its ``tmp_path``."""
    _isolate(monkeypatch, tmp_path_factory.mktemp("user"))


@pytest.fixture(autouse=True)
def _fresh_secrets(monkeypatch):
    """Each test starts with no registered secrets: keys planted by one test must not mask
    text (e.g. temporary paths) in another (the scrubber is process-wide)."""
    from harness.providers import secrets

    monkeypatch.setattr(secrets, "SECRETS", secrets.Scrubber())


# -- the socket guard ------------------------------------------------------------------------


class NetworkBlocked(RuntimeError):
    """A test tried to reach a non-loopback address (raised before anything is sent)."""


def _loopback_host(host) -> bool:
    if isinstance(host, bytes):
        host = host.decode("ascii", "replace")
    if host is None or host in ("", "localhost") or str(host).endswith(".localhost"):
        return True
    try:
        return ipaddress.ip_address(str(host).split("%", 1)[0]).is_loopback
    except ValueError:
        return False  # a name to resolve: that is network traffic already


class SocketGuard:
    """Refuses non-loopback ``connect``/``connect_ex``/``sendto`` and name resolution;
    remembers every refusal, so a test that swallowed the exception still fails."""

    error = NetworkBlocked

    def __init__(self) -> None:
        self.blocked: list[str] = []

    def check(self, family, address, what: str) -> None:
        if family == getattr(socket, "AF_UNIX", None) or not isinstance(address, tuple):
            return
        if not _loopback_host(address[0]):
            self.blocked.append(f"{what} {address[0]}:{address[1]}")
            raise NetworkBlocked(f"test tried to reach {address[0]}:{address[1]} ({what}): "
                                 "tests may only use loopback (127.0.0.0/8, ::1, localhost)")

    def check_name(self, host, port) -> None:
        if _loopback_host(host):
            return
        try:
            ipaddress.ip_address(str(host).split("%", 1)[0])
            return  # numeric: nothing is resolved; connect() decides
        except ValueError:
            pass
        self.blocked.append(f"resolve {host}:{port}")
        raise NetworkBlocked(f"test tried to resolve {host!r}: tests may only use loopback "
                             "(127.0.0.0/8, ::1, localhost)")


@pytest.fixture(autouse=True)
def socket_guard(monkeypatch):
    """Fails any test that opens a connection to (or resolves) a non-loopback address."""
    guard = SocketGuard()
    real_connect, real_connect_ex = socket.socket.connect, socket.socket.connect_ex
    real_sendto, real_getaddrinfo = socket.socket.sendto, socket.getaddrinfo

    def connect(self, address):
        guard.check(self.family, address, "connect")
        return real_connect(self, address)

    def connect_ex(self, address):
        guard.check(self.family, address, "connect_ex")
        return real_connect_ex(self, address)

    def sendto(self, data, *args):
        guard.check(self.family, args[-1] if args else None, "sendto")
        return real_sendto(self, data, *args)

    def getaddrinfo(host, port, *args, **kwargs):
        guard.check_name(host, port)
        return real_getaddrinfo(host, port, *args, **kwargs)

    monkeypatch.setattr(socket.socket, "connect", connect)
    monkeypatch.setattr(socket.socket, "connect_ex", connect_ex)
    monkeypatch.setattr(socket.socket, "sendto", sendto)
    monkeypatch.setattr(socket, "getaddrinfo", getaddrinfo)
    yield guard
    if guard.blocked:
        pytest.fail("non-loopback network access: " + "; ".join(guard.blocked), pytrace=False)
