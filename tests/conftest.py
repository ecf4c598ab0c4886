"""Suite-wide test settings."""

from hypothesis import settings

# Property tests check behaviour, not speed: no per-example deadline (CI machines are shared).
settings.register_profile("harness", deadline=None)
settings.load_profile("harness")


import pytest  # noqa: E402


@pytest.fixture(autouse=True)
def _fresh_secrets(monkeypatch):
    """Each test starts with no registered secrets: keys planted by one test must not mask
    text (e.g. temporary paths) in another (the scrubber is process-wide)."""
    from harness.providers import secrets

    monkeypatch.setattr(secrets, "SECRETS", secrets.Scrubber())
