"""Fixtures for the data-stage tests."""

from __future__ import annotations

from pathlib import Path

import pytest
from data_helpers import write_dir


@pytest.fixture
def tiny_dir(tmp_path) -> Path:
    return write_dir(tmp_path / "tiny")
