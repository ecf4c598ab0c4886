"""The suite's own isolation (tests/conftest.py): user directories and the socket guard."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest

CONFTEST = Path(__file__).with_name("conftest.py")


def test_user_directories_are_the_tests_own(tmp_path):
    import platformdirs

    from harness.paths import cache_dir, data_dir, runs_dir

    home = Path.home()
    for d in (data_dir(), runs_dir(), cache_dir(),
              Path(platformdirs.user_data_dir("harness")),
              Path(platformdirs.user_cache_dir("harness"))):
        assert not d.is_relative_to(home / ".local") and not d.is_relative_to(home / ".cache")
        assert not d.is_relative_to(tmp_path)  # apart from the test's own tmp_path
    assert data_dir().parent == runs_dir().parent == cache_dir().parent
    assert os.environ["LITELLM_LOCAL_MODEL_COST_MAP"] == "True"
    assert not [v for v in os.environ if v.endswith("_API_KEY")]


def test_the_guard_refuses_a_private_address_before_connecting(socket_guard):
    NetworkBlocked = socket_guard.error
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setblocking(False)  # a real connect would answer EINPROGRESS (and send a SYN)
    try:
        with pytest.raises(NetworkBlocked, match=r"10\.1\.2\.3:80"):
            s.connect(("10.1.2.3", 80))
        with pytest.raises(NetworkBlocked):
            s.connect_ex(("10.1.2.3", 443))
    finally:
        s.close()
    assert socket_guard.blocked == ["connect 10.1.2.3:80", "connect_ex 10.1.2.3:443"]
    with pytest.raises(NetworkBlocked, match="example.invalid"):
        socket.getaddrinfo("example.invalid", 80)
    with pytest.raises(NetworkBlocked):
        socket.create_connection(("10.1.2.3", 80), timeout=1)
    socket_guard.blocked.clear()  # refused as it should be: this test passes


def test_loopback_and_unix_sockets_are_allowed(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as srv:
        srv.bind(("127.0.0.1", 0))
        srv.listen(1)
        port = srv.getsockname()[1]
        for host in ("127.0.0.1", "localhost"):
            with socket.create_connection((host, port), timeout=5) as c:
                peer, _ = srv.accept()
                c.sendall(b"x")
                assert peer.recv(1) == b"x"
                peer.close()
    assert socket.getaddrinfo("localhost", 80)
    a, b = socket.socketpair()
    a.sendall(b"y")
    assert b.recv(1) == b"y"
    a.close()
    b.close()


def test_a_test_that_swallows_the_refusal_still_fails(pytester):
    """The guard remembers what it refused: catching the exception does not hide it."""
    pytester.makeconftest(CONFTEST.read_text())
    pytester.makepyfile(test_inner="""
        import socket

        def test_swallows():
            try:
                socket.create_connection(("10.1.2.3", 80), timeout=1)
            except Exception:
                pass
    """)
    res = pytester.runpytest_subprocess("-p", "no:cacheprovider", timeout=120)
    res.assert_outcomes(passed=1, errors=1)  # the call passed; the guard's teardown fails it
    res.stdout.fnmatch_lines(["*non-loopback network access: connect 10.1.2.3:80*"])
