"""Fixtures: a fake OpenAI-compatible server on loopback and clients wired to it."""

from __future__ import annotations

import os

os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")

import pytest
from provider_helpers import FAST_RETRY

from harness.providers.client import ProviderClient
from harness.testing.fake_server import FakeServer


@pytest.fixture
def server():
    with FakeServer() as srv:
        yield srv


@pytest.fixture
def make_client(tmp_path):
    clients = []

    def factory(registry, **kw):
        kw.setdefault("cassette_dir", tmp_path / "cassettes")
        kw.setdefault("cache_dir", tmp_path / "cache")
        kw.setdefault("retry", FAST_RETRY)
        kw.setdefault("fsync", False)
        c = ProviderClient(registry, **kw)
        clients.append(c)
        return c

    yield factory
    for c in clients:
        c.close()
